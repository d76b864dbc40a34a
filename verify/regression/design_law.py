"""The design-level float64 GPC, the regression's reference: stepped like the controller (:class:`DesignGpc`) and vectorised over recorded histories (:class:`RowTables`).

The law and the error bounds it is compared with are derived in :mod:`verify.regression.bounds`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from codegen.base.config import Config
from codegen.law.gpc import TAU_MAX, DelayWindow
from codegen.design.methods import MethodDesign, design_method
from codegen.design.gpc import DelayDesign
from codegen.network.receiver import MeasurementBuffer

__all__ = ["UNIT_ROUNDOFF", "DesignGpc", "RowTables", "clamp_voltage", "design_controller", "gamma_n", "matrix_form",
           "rst_form"]

UNIT_ROUNDOFF = {"float32": 2.0 ** -24, "float64": 2.0 ** -53}
_U64 = UNIT_ROUNDOFF["float64"]


def gamma_n(m: int, u: float) -> float:
    """γ_m = m·u / (1 − m·u): the relative forward error of m successive roundings."""
    return m * u / (1.0 - m * u)


def _filter_push(t, hist: list, x: float) -> float:
    """One step of T x_f = x (t = T's coefficients after the leading 1): push x_f into ``hist``.

    Returns the sum of the magnitudes that formed x_f (the scale of its rounding error).
    """
    xf, mag = x, abs(x)
    for ti, h in zip(t, hist):
        p = ti * h
        xf -= p
        mag += abs(p)
    hist.pop()
    hist.insert(0, xf)
    return mag


class DesignGpc:
    """The design-level float64 GPC in matrix form (:mod:`verify.regression.bounds`), on the controller step interface.

    It keeps y(k)…y(k−na) and the applied Δu(k−1)…Δu(k−n_H), selects the
    row from the same delay window as the C (integer logic shared with the
    twin), rejects non-finite inputs, saturates and stores the applied
    increment. ``step`` returns (u, saturated, row) and records the history
    used, for the closed-loop bound. With a T-filter it runs the filtered
    law of :mod:`verify.regression.bounds` and records its own error bound ε_D(k)
    (``finish()[0]["eps"]``).
    """

    def __init__(self, rows: Sequence[DelayDesign], *, u_min: float, u_max: float, scheduled: bool,
                 window: int, tau_source: str, d_min: int, d_max: int, buffer_delay: int | None = None):
        self.scheduled, self.tau_source = scheduled, tau_source
        # The buffered receiver's integer logic and interpolation, in float64 (shared with the twin).
        self.buffer = None if buffer_delay is None else MeasurementBuffer(buffer_delay, float)
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.d0 = rows[0].d
        self.n_y = max(len(r.F[0]) for r in rows)
        self.n_h = max(len(h) for r in rows for h in r.H)
        self.terms = []
        for r in rows:
            t = []
            for idx, g in enumerate(r.gamma):
                j = r.hi + idx
                pw = r.alpha ** j
                t.append((float(g), pw, 1.0 - pw, tuple(float(v) for v in r.F[idx]),
                          tuple(float(v) for v in r.H[idx])))
            self.terms.append(t)
        self.window = DelayWindow(window, rows[0].d if scheduled else d_min, rows[-1].d if scheduled else d_max,
                                  tau_source)
        tf = tuple(float(v) for v in rows[0].t_filter)
        if any(tuple(float(v) for v in r.t_filter) != tf for r in rows):
            raise ValueError("every row of a table must have the same t_filter")
        self.tf = tf if len(tf) > 1 else None
        if self.tf is not None:
            self._init_filtered(rows)
        self.reset()

    def _init_filtered(self, rows: Sequence[DelayDesign]) -> None:
        """Per-row magnitudes for the error bound of the filtered law (see :meth:`_step_filtered`)."""
        tf = self.tf
        self.nt = len(tf) - 1
        self.t_tail = tf[1:]                       # t_1 … t_nt
        self.t_abs = [abs(v) for v in self.t_tail]
        self.t1 = float(sum(tf))                   # T(1), computed as codegen.design.gpc does
        self.n_f = self.n_y                        # F_j: max(na, nt) + 1 coefficients
        self.n_g = self.n_h                        # Γ_j: at most max(d_M + nb, nt)
        # c̄ per row: Σ_j |γ_j||F_j,m|, Σ_j |γ_j||Γ_j,m|, Σ_j |γ_j||α^j|, |T(1)|·Σ_j |γ_j||1 − α^j|,
        # and |R_i| <= |t_i| + Σ_j |γ_j||Γ_j,i−1| (i >= 1).
        self.c_f, self.c_g, self.c_pw, self.c_q, self.c_r = [], [], [], [], []
        for terms in self.terms:
            cf, cg = [0.0] * self.n_f, [0.0] * self.n_g
            cpw = cq = 0.0
            for g, pw, qw, F, H in terms:
                ag = abs(g)
                for m, f in enumerate(F):
                    cf[m] += ag * abs(f)
                for m, h in enumerate(H):
                    cg[m] += ag * abs(h)
                cpw += ag * abs(pw)
                cq += ag * abs(qw)
            n_r = max(self.nt, self.n_g)
            cr = [(self.t_abs[i] if i < self.nt else 0.0) + (cg[i] if i < self.n_g else 0.0) for i in range(n_r)]
            self.c_f.append(cf)
            self.c_g.append(cg)
            self.c_pw.append(cpw)
            self.c_q.append(abs(self.t1) * cq)
            self.c_r.append(cr)
        self.g_rec = gamma_n(self.nt + 1, _U64)                              # one filter recursion
        self.g_law = gamma_n(5 + self.n_f + self.n_g + len(self.terms[0]), _U64)  # Σ_j γ_j (w − f_j)
        self.g_corr = gamma_n(self.nt + 3, _U64)                             # v + Σ t_i (v_i − Δu_i)

    def reset(self, u0: float = 0.0, y0: float = 0.0) -> None:
        self.u_prev = float(u0)
        self.yh = [float(y0)] * self.n_y
        self.duh = [0.0] * self.n_h
        self.r_prev = float(y0)
        self.window.reset()
        if self.buffer is not None:
            self.buffer.reset()
        self.row = len(self.terms) - 1 if self.scheduled else 0
        self._rec_y: list = []
        self._rec_du: list = []
        self._rec_u: list = []
        self._rec_r: list = []
        self._u0, self._y0 = float(u0), float(y0)
        if self.tf is not None:
            self._reset_filtered(float(y0))

    def _reset_filtered(self, y0: float) -> None:
        """At rest at the operating point: y_f = r_f = y0/T(1), Δu_f = 0, no filtered-law value yet."""
        nt = self.nt
        c = y0 / self.t1
        self.yfh = [c] * (self.n_f + nt)           # y_f(k), y_f(k−1), … (after the shift)
        self.rfh = [c] * (nt + 1)                  # r_f(k), …
        self.dufh = [0.0] * (self.n_g + nt)        # Δu_f(k−1), Δu_f(k−2), … (before the step's update)
        self.vh = [(-1, 0.0, 0.0)] * nt            # (row, v, D̄) of k−1 … k−nt; row −1: recompute
        # Residual of T·y_f = y before k = 0: |fl(y0/T(1))·T(1)_exact − y0| <= |c| γ_nt Σ|t_i| + u |y0|.
        pre = abs(c) * gamma_n(nt, _U64) * (1.0 + sum(self.t_abs)) + _U64 * abs(y0)
        self.dyh = [pre] * self.n_f                # bound of the residual of y_f(k), y_f(k−1), …
        self.ddh = [0.0] * self.n_g                # of Δu_f(k−1), …
        self._rec_eps: list = []

    # the loop interface of verify.sil.loop.run_loop
    def start(self) -> None:
        self.reset(self._u0, self._y0)

    def step(self, y, tau: int, new: bool, r):
        y, r = float(y), float(r)
        finite = math.isfinite(y) and math.isfinite(r)
        if not finite:
            y, r = self.yh[0], self.r_prev
        if not 0 <= tau <= TAU_MAX:
            raise ValueError(f"tau must be in 0..{TAU_MAX} (got {tau})")
        if self.buffer is not None:
            y, _ = self.buffer.read(y, tau, new and finite, self.yh[0])
        else:
            self.window.observe(tau, new)
        if self.scheduled:
            self.row = self.window.estimate()[0] - self.d0
        if self.tf is not None:
            return self._step_filtered(y, r)
        yh = self.yh
        yh.pop()
        yh.insert(0, y)
        duh = self.duh
        self._rec_u.append(self.u_prev)
        self._rec_du.append(tuple(duh))
        du = 0.0
        for g, pw, qw, F, H in self.terms[self.row]:
            inner = pw * y + qw * r
            for f, v in zip(F, yh):
                inner -= f * v
            for h, v in zip(H, duh):
                inner -= h * v
            du += g * inner
        u = self.u_prev + du
        sat = False
        if u > self.u_max:
            u, sat = self.u_max, True
        elif not u >= self.u_min:
            u, sat = self.u_min, True
        duh.pop()
        duh.insert(0, u - self.u_prev)
        self._rec_y.append(tuple(yh))
        self._rec_r.append(r)
        self.u_prev = u
        self.r_prev = r
        return u, sat, self.row

    def finish(self):
        """The recorded history: y used, Δu before the step, u(k−1), r used (arrays)."""
        rec = {"yh": np.asarray(self._rec_y).reshape(-1, self.n_y),
               "duh_before": np.asarray(self._rec_du).reshape(-1, self.n_h),
               "u_before": np.asarray(self._rec_u), "r": np.asarray(self._rec_r)}
        if self.tf is not None:
            rec["eps"] = np.asarray(self._rec_eps, dtype=np.float64)
        return rec, None

    # --- with a T-filter ---------------------------------------------------------------

    def _law(self, row: int, i: int) -> tuple[float, float]:
        """The filtered predictive law of ``row`` at sample k − i, and D̄ (the magnitudes it sums).

        v = Σ_j γ_j (α^j y + (1 − α^j)·T(1)·r_f − F_j·[y_f(k−i), …] − Γ_j·[Δu_f(k−i−1), …]).
        """
        y, trf = self.yh[i], self.t1 * self.rfh[i]
        yf, duf = self.yfh[i:i + self.n_f], self.dufh[i:i + self.n_g]
        v = 0.0
        for g, pw, qw, F, H in self.terms[row]:
            inner = pw * y + qw * trf
            for f, x in zip(F, yf):
                inner -= f * x
            for h, x in zip(H, duf):
                inner -= h * x
            v += g * inner
        mag = self.c_pw[row] * abs(y) + self.c_q[row] * abs(self.rfh[i])
        for c, x in zip(self.c_f[row], yf):
            mag += c * abs(x)
        for c, x in zip(self.c_g[row], duf):
            mag += c * abs(x)
        return v, mag

    def _step_filtered(self, y: float, r: float):
        """One sample of the filtered law (module docstring, "With a T-filter"), and its error bound ε_D(k)."""
        t, row = self.t_tail, self.row
        yh = self.yh
        yh.pop()
        yh.insert(0, y)
        duh = self.duh
        self._rec_u.append(self.u_prev)
        self._rec_du.append(tuple(duh))
        # T y_f = y and T r_f = r, one step of each recursion; δ bounds its residual.
        my = _filter_push(t, self.yfh, y)
        mr = _filter_push(t, self.rfh, r)
        dyh = self.dyh
        dyh.pop()
        dyh.insert(0, self.g_rec * my)
        # v(k), and the RST law's anti-windup in filtered form:
        # Δu(k) = v(k) + Σ_i t_i (v(k−i) − Δu_applied(k−i)), every v of the current row.
        v0, m0 = self._law(row, 0)
        corr, mc, ml = 0.0, 0.0, 0.0
        for i, ti in enumerate(t, start=1):
            rw, vi, mi = self.vh[i - 1]
            if rw != row:
                vi, mi = self._law(row, i)
            corr += ti * (vi - duh[i - 1])
            a = abs(ti)
            mc += a * (abs(vi) + abs(duh[i - 1]))
            ml += a * mi
        du = v0 + corr
        u = self.u_prev + du
        sat = False
        if u > self.u_max:
            u, sat = self.u_max, True
        elif not u >= self.u_min:
            u, sat = self.u_min, True
        # ε_D(k): the error this step adds to R·Δu = T_ref·r − S·y (module docstring).
        eps = self.c_q[row] * self.g_rec * mr
        for c, e in zip(self.c_f[row], dyh):
            eps += c * e
        for c, e in zip(self.c_g[row], self.ddh):
            eps += c * e
        eps += self.g_law * (m0 + ml) + self.g_corr * (abs(v0) + mc)
        eps += _U64 * (abs(self.u_prev) + abs(du))
        for c, x in zip(self.c_r[row], duh):       # the stored increments Δu(k−1), … are rounded
            eps += _U64 * c * abs(x)
        s_app = u - self.u_prev
        duh.pop()
        duh.insert(0, s_app)
        # T Δu_f = Δu (applied).
        md = _filter_push(t, self.dufh, s_app)
        self.ddh.pop()
        self.ddh.insert(0, self.g_rec * md)
        self.vh.pop()
        self.vh.insert(0, (row, v0, m0))
        self._rec_eps.append(eps)
        self._rec_y.append(tuple(yh))
        self._rec_r.append(r)
        self.u_prev = u
        self.r_prev = r
        return u, sat, self.row


def design_controller(cfg: Config, method: str, md: MethodDesign | None = None) -> DesignGpc:
    """The design-level GPC of ``method`` for ``cfg`` (starts at the operating point)."""
    md = md or design_method(cfg, method, check=False, analyse=False)
    g, a = cfg.gpc, cfg.actuator
    c = DesignGpc(md.rows, u_min=a.u_min, u_max=a.u_max, scheduled=md.scheduled, window=g.schedule_window,
                  tau_source=g.schedule_tau, d_min=g.d_min, d_max=g.d_max, buffer_delay=md.buffer_delay)
    c.reset(cfg.model.u0, cfg.model.y0)
    return c


# --- tables for the vectorised evaluation ------------------------------------------------

@dataclass(frozen=True)
class RowTables:
    """Per row: γ_j, a^j, 1 − a^j, F_j, H_j (zero-padded), the RST coefficients and their magnitudes c̄."""

    G: np.ndarray       # (rows, nj)
    PW: np.ndarray      # (rows, nj)
    QW: np.ndarray      # (rows, nj)
    F: np.ndarray       # (rows, nj, n_y)
    H: np.ndarray       # (rows, nj, n_du)
    T64: np.ndarray     # (rows,)
    S64: np.ndarray     # (rows, n_y)
    R64: np.ndarray     # (rows, n_du)   R[1..]
    cT: np.ndarray      # c̄ of T (rows,)
    cS: np.ndarray      # (rows, n_y)
    cR: np.ndarray      # (rows, n_du)
    nj: int
    n_y: int
    n_du: int
    filtered: bool = False  # the rows have a T-filter: F, H hold F_j, Γ_j of the filtered signals

    @classmethod
    def of(cls, md: MethodDesign) -> "RowTables":
        rows = md.rows
        table = md.table
        nj = max(len(r.gamma) for r in rows)
        n_y, n_du = table.n_y, table.n_du
        nr = len(rows)
        G, PW, QW = np.zeros((nr, nj)), np.zeros((nr, nj)), np.zeros((nr, nj))
        F, H = np.zeros((nr, nj, n_y)), np.zeros((nr, nj, n_du))
        for i, r in enumerate(rows):
            for j, g in enumerate(r.gamma):
                pw = r.alpha ** (r.hi + j)
                G[i, j], PW[i, j], QW[i, j] = g, pw, 1.0 - pw
                F[i, j, :len(r.F[j])] = r.F[j]
                H[i, j, :len(r.H[j])] = r.H[j]
        aG = np.abs(G)
        T64 = np.asarray(table.T, dtype=np.float64)
        S64 = np.asarray(table.S, dtype=np.float64)
        R64 = np.asarray(table.R, dtype=np.float64)[:, 1:]
        tf = rows[0].t_filter
        if len(tf) > 1:
            # R = T + q⁻¹ Σ γ_j Γ_j, S = Σ γ_j (F_j − a^j T), T_ref = T(1) Σ γ_j (1 − a^j):
            # c̄ is the sum of the magnitudes each coefficient is formed from.
            ta = np.abs(np.asarray(tf, dtype=np.float64))
            t_s, t_r = np.zeros(n_y), np.zeros(n_du)
            t_s[:ta.size] = ta
            t_r[:ta.size - 1] = ta[1:]
            cS = np.einsum("rj,rji->ri", aG, np.abs(F)) + np.sum(aG * np.abs(PW), axis=1)[:, None] * t_s
            cR = np.einsum("rj,rji->ri", aG, np.abs(H)) + t_r
            cT = abs(float(sum(tf))) * np.sum(aG * np.abs(QW), axis=1)
            return cls(G, PW, QW, F, H, T64, S64, R64, cT, cS, cR, nj, n_y, n_du, True)
        cS = np.einsum("rj,rji->ri", aG, np.abs(F))
        cS[:, 0] += np.sum(aG * np.abs(PW), axis=1)
        cR = np.einsum("rj,rji->ri", aG, np.abs(H))
        cT = np.sum(aG * np.abs(QW), axis=1)
        return cls(G, PW, QW, F, H, T64, S64, R64, cT, cS, cR, nj, n_y, n_du)

    def rounded(self, numeric_type: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """T, S, R[1..] rounded once to the C's type (as the tables file holds them), as float64."""
        t = np.float32 if numeric_type == "float32" else np.float64
        return tuple(a.astype(t).astype(np.float64) for a in (self.T64, self.S64, self.R64))


def rst_form(tab: RowTables, row: np.ndarray, yh: np.ndarray, du: np.ndarray, r: np.ndarray):
    """Δu of the design's float64 RST law per sample, and Σ|c^64 x|.

    Its own fixed order, not the C's: T·r − (Σ S_i y_i) − (Σ R_i Δu_i), so
    that a float64 C is not compared with the same arithmetic twice.

    Parameters
    ----------
    tab : RowTables
        The design's rows.
    row : ndarray of int
        The table row of each sample.
    yh, du : ndarray
        Per sample, the output history and the Δu history before the step.
    r : ndarray
        The setpoint of each sample.

    Returns
    -------
    tuple of ndarray
        (Δu, Σ|c^64 x|), one value per sample each.
    """
    T, S, R = tab.T64[row], tab.S64[row], tab.R64[row]
    s_y = S[:, 0] * yh[:, 0]
    m_y = np.abs(s_y)
    for i in range(1, tab.n_y):
        p = S[:, i] * yh[:, i]
        s_y = s_y + p
        m_y = m_y + np.abs(p)
    s_d = np.zeros(row.size)
    m_d = np.zeros(row.size)
    for i in range(tab.n_du):
        p = R[:, i] * du[:, i]
        s_d = s_d + p
        m_d = m_d + np.abs(p)
    t_r = T * r
    return (t_r - s_y) - s_d, np.abs(t_r) + m_y + m_d


def matrix_form(tab: RowTables, row: np.ndarray, yh: np.ndarray, du: np.ndarray, r: np.ndarray):
    """Δu of the matrix form per sample (fixed elementwise order), and D̄ (the sum of the term magnitudes).

    Arguments as :func:`rst_form`.

    Raises
    ------
    ValueError
        For a design with a T-filter (its matrix form needs the filtered history).
    """
    if tab.filtered:
        raise ValueError("the matrix form on the raw history is not the law of a design with a T-filter")
    out = np.zeros(row.size)
    mag = np.zeros(row.size)
    y0 = yh[:, 0]
    for j in range(tab.nj):
        g, pw, qw = tab.G[row, j], tab.PW[row, j], tab.QW[row, j]
        inner = pw * y0 + qw * r
        im = np.abs(pw * y0) + np.abs(qw * r)
        for i in range(tab.n_y):
            p = tab.F[row, j, i] * yh[:, i]
            inner = inner - p
            im = im + np.abs(p)
        for i in range(tab.n_du):
            p = tab.H[row, j, i] * du[:, i]
            inner = inner - p
            im = im + np.abs(p)
        out = out + g * inner
        mag = mag + np.abs(g) * im
    return out, mag


def clamp_voltage(u: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``u`` clamped to [lo, hi] with the C's comparisons, so that a NaN becomes ``lo`` as it does there."""
    out = np.where(u > hi, hi, u)
    return np.where(out >= lo, out, lo)  # a NaN goes to u_min, as in the C
