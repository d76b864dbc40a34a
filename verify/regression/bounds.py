"""Regression of the C against the design: the design-level float64 GPC in matrix form, and error bounds derived from the arithmetic.

The reference is the GPC as designed, not its RST rewriting: for the row
of delay d, with j over hi..hp,

    Δu(k) = Σ_j γ_j · ( a^j y(k) + (1 − a^j) r(k) − F_j · [y(k), …, y(k−na)]
                                                   − H_j · [Δu(k−1), …, Δu(k−d−nb)] )

evaluated in float64 from :class:`codegen.design.gpc.DelayDesign`'s ``gamma``,
``F`` and ``H`` (:class:`DesignGpc`; the delay window, saturation and
anti-windup follow the controller's specification, README "Controller step,
exactly").

Two comparisons, both with a bound derived from the arithmetic (nothing is
tuned; u is the unit roundoff, 2⁻²⁴ for float32 and 2⁻⁵³ for float64, and
γ_m = m·u / (1 − m·u), Higham, *Accuracy and Stability of Numerical
Algorithms*, §3.1):

**Per step** (:func:`per_step`). At each sample the matrix form is
evaluated on the C's own history (its y history, Δu history before the
step, accepted r and u(k−1), read from the recorded instance state) and
compared with the C's u. Let x be that history, c^C the C's coefficients
(the design's float64 RST coefficients c^64, rounded once to the C's type),
and c* = Σ_j γ_j (F_j, H_j, 1 − a^j) the exact coefficients of the matrix
form. Then

    |u_C − u_D| ≤ γ_{n_C}(u_C)·Σ_i |c^C_i x_i|                 C's dot product, n_C = 1 + n_y + n_du terms
                + Σ_i (u_r |c^64_i| + γ_{n_j+2}(u) c̄_i) |x_i|   coefficients: rounding to the C's type, and the
                                                               design's float64 sums Σ_j (n_j terms, one more
                                                               rounding for F_j0 − a^j), c̄_i = Σ_j |γ_j||coef_ji|
                + γ_{m_D}(u)·D̄                                 the matrix form itself, m_D = 4 + n_y + n_H + n_j,
                                                               D̄ = Σ_j |γ_j| (|a^j y| + |(1−a^j) r| + Σ|F_j y| + Σ|H_j Δu|)
                + u_C (|u(k−1)| + |acc_C|) + u (|u(k−1)| + |Δu_D|)  the two additions u(k−1) + Δu
                + u_r max(|u_min|, |u_max|)                    the limits rounded to the C's type

(u_r = u_C for float32, 0 for float64; clamping is 1-Lipschitz, so the
bound holds saturated or not). A sample whose history holds values so large
that the bound overflows or exceeds u_max − u_min (the injected 1e30, 3e38,
1e300) is counted as excluded, not compared: there the bound says nothing.

**Closed loop** (:func:`closed_loop`). Two controllers (C float32, C float64,
the design) each in their own loop on the same scenario. Each deviates from
the exact-arithmetic loop by an error ε(k) that enters the law additively,
R·Δu = T r − S y + ε, bounded per sample by the C-side terms above plus the
rounding of y and r to the C's type (Σ u_r |S_i y_i| + u_r |T r|) and of the
stored increments (Σ u_C |R_i Δu_i|), and the plant's float64 recursion by
ε_p (γ_{na+nb+1}(u)·(Σ|b_i Δu_i| + Σ|a_i y_i|)). Where the loop is linear
and time-invariant — ARX plant, constant delays d_sc, d_ca and no loss, one
row throughout, no saturation, no faults — superposition gives, with
P = AΔR + q^(−1−d) B S (d = d_sc + d_ca, R and S of the row),

    |u_a − u_b| ≤ ‖A/P‖₁ (max ε_a + max ε_b) + ‖S/P‖₁ (max ε_p,a + max ε_p,b)
    |y_a − y_b| ≤ ‖B/P‖₁ (max ε_a + max ε_b) + ‖RΔ/P‖₁ (max ε_p,a + max ε_p,b)

(‖·‖₁ the ℓ1 norm of the impulse response, summed until it has decayed
below 1e-18 of its peak). Other scenarios report the deviation without a
bound: delay switching, losses and saturation make the loop time-varying
and no such bound follows from the arithmetic alone.

**With a T-filter** (``t_filter`` ≠ 1; T = 1 takes exactly the paths above).
The reference is the filtered predictive law: y_f, r_f, Δu_f from
T y_f = y, T r_f = r, T Δu_f = Δu (applied), from rest y_f = r_f = y0/T(1),
Δu_f = 0, and, with F_j, Γ_j of :class:`codegen.design.gpc.DelayDesign`,

    v(k)  = Σ_j γ_j ( a^j y(k) + (1 − a^j)·T(1)·r_f(k) − F_j·[y_f(k), …] − Γ_j·[Δu_f(k−1), …] )
    Δu(k) = v(k) + Σ_(i=1..nt) t_i (v(k−i) − Δu(k−i))            (every v of the current row)

Multiplied by T this is R Δu = T_ref r − S y with R = T + q⁻¹Σγ_jΓ_j,
S = Σγ_j(F_j − a^j T), T_ref = T(1)Σγ_j(1 − a^j), for any history: the
correction term is zero until an increment is clamped or the row changes,
and Δu = v alone is another anti-windup (it differs from the C after
either). Its error in that form, from the residuals δ of the three
recursions (|δ| <= γ_(nt+1)(|x| + Σ|t_i x_f(k−i)|)) and of the sums, is

    ε_D(k) <= c̄_T|δ_r(k)| + Σ_m c̄F_m|δ_y(k−m)| + Σ_m c̄Γ_m|δ_Δu(k−1−m)|
              + γ_(m_D)(u) Σ_i |t_i| D̄(k−i)
              + γ_(nt+3)(u)(|v(k)| + Σ_i |t_i|(|v(k−i)| + |Δu(k−i)|)) + the addition and storage terms above

(m_D = 5 + n_F + n_Γ + n_j; c̄ as below; before k = 0 the residual of
fl(y0/T(1)) is <= |y0/T(1)|·γ_nt·Σ|t_i| + u|y0|). The error of y_f itself
accumulates, bounded by ‖1/T‖₁·max|δ_y| for a stable T, but it cancels in
Σ_i t_i v(k−i): only the per-step residuals enter. The ℓ1 bound applies
unchanged: it uses only R Δu = T_ref r − S y + ε and the plant, and
P = AΔR + q^(−1−d)BS with the longer R and S is T·P_c, so ‖A/P‖₁ etc.
include 1/T. The coefficient terms use c̄S_i = Σ_j|γ_j|(|F_ji| + |a^j||t_i|),
c̄R_i = |t_i| + Σ_j|γ_j||Γ_j,i−1|, c̄_T = |T(1)|Σ_j|γ_j||1 − a^j|.

*Per step* the C is compared with the design's float64 RST law (R, S,
T_ref of the row) on the C's own history, evaluated in its own order, with
the bound above less the matrix-form terms: the C's dot product, the
coefficients rounded to its type, the reference's float64 sum γ_(n_C)(u)Σ|c x|,
the two additions and the limits. The filtered histories are not rebuilt
from the C's recorded signals: they are not in the C's state (they depend
on the whole past, so a check of any recorded state is impossible); v alone
on them is not the C's law (the C's own past rounding enters through 1/T,
‖1/T‖₁ = 100 for (1 − 0.9q⁻¹)², and every clamp would be reported); and a
huge injected input stays in y_f for hundreds of samples, not n_S. The
independent composition of R, S and T_ref from γ_j, F_j, Γ_j and T is
checked by the closed-loop comparison of the float64 C with the filtered
law (bounded where the loop is LTI).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import scipy.signal

from codegen.base.config import Config
from codegen.law.gpc import TAU_MAX, DelayWindow
from codegen.design.methods import MethodDesign, design_method
from codegen.design.gpc import DelayDesign
from codegen.network.receiver import MeasurementBuffer

from verify.sil.scenarios import Scenario

__all__ = ["UNIT_ROUNDOFF", "gamma_n", "DesignGpc", "RowTables", "PerStep", "per_step", "ClosedLoop",
           "closed_loop", "design_controller", "eps_of_c_run", "eps_of_design_run", "rst_form", "matrix_form",
           "clamp_voltage"]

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
    """The design-level float64 GPC in matrix form (see the module docstring), on the controller step interface.

    It keeps y(k)…y(k−na) and the applied Δu(k−1)…Δu(k−n_H), selects the
    row from the same delay window as the C (integer logic shared with the
    twin), rejects non-finite inputs, saturates and stores the applied
    increment. ``step`` returns (u, saturated, row) and records the history
    used, for the closed-loop bound. With a T-filter it runs the filtered
    law of the module docstring and records its own error bound ε_D(k)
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


# --- per step -----------------------------------------------------------------------------

@dataclass
class PerStep:
    """The per-step regression of one run: worst |u_C − u_D|, its bound there, and the worst ratio."""

    n: int
    worst_abs: float
    bound_at_worst: float
    worst_ratio: float
    max_bound: float
    excluded: int            # samples whose bound overflowed or spans the actuator range (huge inputs)
    violations: int
    first_violation: int | None

    @property
    def ok(self) -> bool:
        return self.violations == 0

    def to_dict(self) -> dict:
        return {"samples": self.n, "worst_abs_du": self.worst_abs, "bound_at_worst": self.bound_at_worst,
                "worst_ratio_to_bound": self.worst_ratio, "max_bound": self.max_bound,
                "excluded_overflow": self.excluded, "violations": self.violations,
                "first_violation": self.first_violation}


def _c_history(states: np.ndarray, init_state: np.ndarray):
    """From recorded C states after each step: the history each step used."""
    duh = np.asarray(states["duh"], dtype=np.float64).reshape(len(states), -1)
    duh0 = np.asarray(init_state["duh"], dtype=np.float64).reshape(1, -1)
    duh_before = np.concatenate([duh0, duh[:-1]]) if len(states) else duh
    up = np.asarray(states["u_prev"], dtype=np.float64).reshape(-1)
    up0 = np.asarray(init_state["u_prev"], dtype=np.float64).reshape(-1)
    u_before = np.concatenate([up0, up[:-1]]) if len(states) else up
    yh = np.asarray(states["yh"], dtype=np.float64).reshape(len(states), -1)
    r = np.asarray(states["r_prev"], dtype=np.float64).reshape(-1)
    row = np.asarray(states["row"], dtype=np.int64).reshape(-1)
    return yh, duh_before, u_before, r, row, up


def _c_side_terms(tab: RowTables, numeric_type: str, row, yh, duh_before, u_before, r):
    """|terms| of the C's dot product, its evaluation and coefficient error bounds (per sample)."""
    uc = UNIT_ROUNDOFF[numeric_type]
    ur = uc if numeric_type == "float32" else 0.0
    Tc, Sc, Rc = tab.rounded(numeric_type)
    with np.errstate(over="ignore", invalid="ignore"):
        A = np.abs(Tc[row] * r) + np.sum(np.abs(Sc[row] * yh), axis=1) + np.sum(np.abs(Rc[row] * duh_before), axis=1)
        gc = gamma_n(tab.nj + 2, _U64)
        coef = ((ur * np.abs(tab.T64[row]) + gc * tab.cT[row]) * np.abs(r)
                + np.sum((ur * np.abs(tab.S64[row]) + gc * tab.cS[row]) * np.abs(yh), axis=1)
                + np.sum((ur * np.abs(tab.R64[row]) + gc * tab.cR[row]) * np.abs(duh_before), axis=1))
        n_c = 1 + tab.n_y + tab.n_du
        g_c = gamma_n(n_c, uc)
        e_eval = g_c * A
        e_add = uc * (np.abs(u_before) + A * (1.0 + g_c))
    return A, coef, e_eval, e_add, ur, Tc, Sc, Rc


def per_step(tab: RowTables, numeric_type: str, states: np.ndarray, init_state: np.ndarray,
             u_min: float, u_max: float) -> PerStep:
    """The C's u at each sample against the matrix form on the C's own history, with the bound above."""
    n = len(states)
    if n == 0:
        return PerStep(0, 0.0, 0.0, 0.0, 0.0, 0, 0, None)
    yh, duh_before, u_before, r, row, u_c = _c_history(states, init_state)
    with np.errstate(over="ignore", invalid="ignore"):
        if tab.filtered:
            bound, u_d = _per_step_rst(tab, numeric_type, row, yh, duh_before, u_before, r, u_min, u_max)
        else:
            du_d, mag_d = matrix_form(tab, row, yh, duh_before, r)
            u_d = clamp_voltage(u_before + du_d, u_min, u_max)
            A, coef, e_eval, e_add, ur, *_ = _c_side_terms(tab, numeric_type, row, yh, duh_before, u_before, r)
            m_d = 4 + tab.n_y + tab.n_du + tab.nj
            g_d = gamma_n(m_d, _U64)
            bound = (e_eval + coef + g_d * mag_d + e_add + _U64 * (np.abs(u_before) + mag_d * (1.0 + g_d))
                     + ur * max(abs(u_min), abs(u_max)))
        dev = np.abs(u_c - u_d)
    # A bound of the actuator's whole range or more (the history holds the
    # injected 1e30 or 3e38, or it overflowed) says nothing: counted, not compared.
    finite = np.isfinite(bound) & (bound < (u_max - u_min))
    excluded = int(n - np.count_nonzero(finite))
    ok_dev = np.where(finite, dev, 0.0)
    viol = finite & ~(dev <= bound)
    k = int(np.argmax(ok_dev))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(finite & (bound > 0), ok_dev / bound, np.where(ok_dev > 0, np.inf, 0.0))
    return PerStep(n=n, worst_abs=float(ok_dev[k]), bound_at_worst=float(bound[k]) if finite[k] else math.nan,
                   worst_ratio=float(np.max(ratio)), max_bound=float(np.max(np.where(finite, bound, 0.0))),
                   excluded=excluded, violations=int(np.count_nonzero(viol)),
                   first_violation=int(np.argmax(viol)) if viol.any() else None)


def _per_step_rst(tab: RowTables, numeric_type: str, row, yh, duh_before, u_before, r, u_min: float,
                  u_max: float):
    """With a T-filter: (bound, u_D) of the C against the design's float64 RST law on the C's own history."""
    uc = UNIT_ROUNDOFF[numeric_type]
    ur = uc if numeric_type == "float32" else 0.0
    Tc, Sc, Rc = tab.rounded(numeric_type)
    du_d, mag_d = rst_form(tab, row, yh, duh_before, r)
    u_d = clamp_voltage(u_before + du_d, u_min, u_max)
    n_c = 1 + tab.n_y + tab.n_du
    A = np.abs(Tc[row] * r) + np.sum(np.abs(Sc[row] * yh), axis=1) + np.sum(np.abs(Rc[row] * duh_before), axis=1)
    g_c, g_d = gamma_n(n_c, uc), gamma_n(n_c, _U64)
    bound = (g_c * A                                                     # the C's dot product
             + ur * mag_d                                                # c^64 rounded to float32
             + g_d * mag_d                                               # the reference's float64 sum
             + uc * (np.abs(u_before) + A * (1.0 + g_c))                 # u(k−1) + Δu in the C
             + _U64 * (np.abs(u_before) + mag_d * (1.0 + g_d))           # and in the reference
             + ur * max(abs(u_min), abs(u_max)))                         # the limits in the C's type
    return bound, u_d


# --- closed loop ----------------------------------------------------------------------------

def _loop_eps_c(tab: RowTables, numeric_type: str, states, init_state, y_true_meas=None, r_true=None):
    """Per-sample bound of the error a C loop injects into the law (C-side terms + input and storage rounding)."""
    yh, duh_before, u_before, r, row, _ = _c_history(states, init_state)
    A, coef, e_eval, e_add, ur, Tc, Sc, Rc = _c_side_terms(tab, numeric_type, row, yh, duh_before, u_before, r)
    uc = UNIT_ROUNDOFF[numeric_type]
    with np.errstate(over="ignore", invalid="ignore"):
        e_in = ur * (np.sum(np.abs(Sc[row] * yh), axis=1) + np.abs(Tc[row] * r))
        e_store = uc * np.sum(np.abs(Rc[row] * duh_before), axis=1)
    return e_eval + coef + e_add + e_in + e_store


def _loop_eps_design(tab: RowTables, rec: dict, row: np.ndarray):
    if tab.filtered:
        # The filtered law's ε_D(k) is formed from its filter residuals and sums as it runs (DesignGpc).
        return np.asarray(rec["eps"], dtype=np.float64)
    yh, duh, ub, r = rec["yh"], rec["duh_before"], rec["u_before"], rec["r"]
    with np.errstate(over="ignore", invalid="ignore"):
        du_d, mag = matrix_form(tab, row, yh, duh, r)
        m_d = 4 + tab.n_y + tab.n_du + tab.nj
        g = gamma_n(m_d, _U64)
        e = g * mag + _U64 * (np.abs(ub) + mag * (1.0 + g))
        e_store = _U64 * np.sum(tab.cR[row] * np.abs(duh), axis=1)
    return e + e_store


def _plant_eps(cfg: Config, y: np.ndarray, ua: np.ndarray) -> np.ndarray:
    """Bound of the ARX plant's float64 rounding per sample: γ_m (Σ|b_i Δu_i| + Σ|a_i Δy_i|) (u0 = y0 = 0)."""
    A, B = np.asarray(cfg.model.A[1:]), np.asarray(cfg.model.B)
    u0, y0 = cfg.model.u0, cfg.model.y0
    n = y.size
    dy = y - y0
    du = ua - u0
    acc = np.zeros(n)
    # The plant computed y(k+1) from Δu(k), Δu(k-1), … and Δy(k), Δy(k-1), …; attribute it to k.
    for i, b in enumerate(B):
        acc[i:] += abs(b) * np.abs(du[: n - i])
    for i, a in enumerate(A):
        acc[i:] += abs(a) * np.abs(dy[: n - i])
    return gamma_n(len(A) + len(B), _U64) * acc


def _l1(num: np.ndarray, den: np.ndarray) -> float:
    """ℓ1 norm of the impulse response of num(q⁻¹)/den(q⁻¹) (den[0] ≠ 0), inf if unstable."""
    z = np.roots(den) if den.size > 1 else np.zeros(0)
    rho = float(np.max(np.abs(z))) if z.size else 0.0
    if not rho < 1.0:
        return math.inf
    n = int(min(2_000_000, max(64, math.ceil(math.log(1e-18) / math.log(max(rho, 1e-3))) + 8 * den.size)))
    imp = np.zeros(n)
    imp[0] = 1.0
    h = scipy.signal.lfilter(num, den, imp)
    return float(np.sum(np.abs(h)))


@dataclass
class ClosedLoop:
    """Two loops of one scenario compared: worst |Δu|, |Δy|, IAE of each, and the LTI bound where it applies."""

    a: str
    b: str
    worst_du: float
    worst_dy: float
    iae_a: float
    iae_b: float
    bound_du: float | None = None
    bound_dy: float | None = None
    why_no_bound: str = ""
    detail: dict = field(default_factory=dict)

    @property
    def iae_ratio(self) -> float:
        return self.iae_a / self.iae_b if self.iae_b > 0 else math.nan

    @property
    def ok(self) -> bool:
        if self.bound_du is None:
            return True
        return self.worst_du <= self.bound_du and self.worst_dy <= self.bound_dy

    def to_dict(self) -> dict:
        return {"a": self.a, "b": self.b, "worst_abs_du": self.worst_du, "worst_abs_dy": self.worst_dy,
                "iae_a": self.iae_a, "iae_b": self.iae_b, "iae_ratio": self.iae_ratio,
                "bound_du": self.bound_du, "bound_dy": self.bound_dy, "why_no_bound": self.why_no_bound,
                "ok": self.ok, **self.detail}


def closed_loop(cfg: Config, md: MethodDesign, tab: RowTables, sc: Scenario, plant_kind: str,
                a: dict, b: dict) -> ClosedLoop:
    """Compare two loops of ``sc``.

    ``a`` and ``b`` are dicts with ``name``, ``run`` (a LoopRun-like object
    with y, u, u_applied, r, saturated, rows) and ``eps`` (per-sample bound
    of the error the controller injects into the law).
    """
    ra, rb = a["run"], b["run"]
    with np.errstate(invalid="ignore"):
        du = np.abs(ra.u - rb.u)
        dy = np.abs(ra.y - rb.y)
    worst_du = float(np.nanmax(du)) if du.size else 0.0
    worst_dy = float(np.nanmax(dy)) if dy.size else 0.0
    T = cfg.T
    res = ClosedLoop(a["name"], b["name"], worst_du, worst_dy, ra.iae(T), rb.iae(T))
    why = _why_not_lti(cfg, sc, plant_kind, ra, rb)
    if why:
        res.why_no_bound = why
        return res
    k0 = _first_change(sc.r, cfg.model.y0)
    row = int(ra.rows[k0])
    d_plant = int(sc.net.sc_delay[0] + sc.net.ca_delay[0])
    rowd = md.rows[row]
    Am = np.asarray(cfg.model.A)
    Bm = np.asarray(cfg.model.B)
    R = np.asarray(rowd.R)
    S = np.asarray(rowd.S)
    ad = np.convolve(Am, [1.0, -1.0])
    den = np.convolve(ad, R)
    num = np.concatenate([np.zeros(d_plant + 1), np.convolve(Bm, S)])
    m = max(den.size, num.size)
    P = np.pad(den, (0, m - den.size)) + np.pad(num, (0, m - num.size))
    l1_A, l1_S = _l1(Am, P), _l1(S, P)
    l1_B, l1_RD = _l1(Bm, P), _l1(np.convolve(R, [1.0, -1.0]), P)
    ea = float(np.max(a["eps"][k0:]))
    eb = float(np.max(b["eps"][k0:]))
    pa = float(np.max(_plant_eps(cfg, ra.y, ra.u_applied)))
    pb = float(np.max(_plant_eps(cfg, rb.y, rb.u_applied)))
    res.bound_du = l1_A * (ea + eb) + l1_S * (pa + pb)
    res.bound_dy = l1_B * (ea + eb) + l1_RD * (pa + pb)
    res.detail = {"lti": {"row_delay": rowd.d, "plant_delay": d_plant, "l1_A_over_P": l1_A,
                          "l1_S_over_P": l1_S, "l1_B_over_P": l1_B, "l1_RDelta_over_P": l1_RD,
                          "max_eps_a": ea, "max_eps_b": eb, "max_eps_plant_a": pa, "max_eps_plant_b": pb}}
    return res


def _first_change(r: np.ndarray, y0: float) -> int:
    idx = np.flatnonzero(r != y0)
    return int(idx[0]) if idx.size else int(r.size)


def _why_not_lti(cfg: Config, sc: Scenario, plant_kind: str, ra, rb) -> str:
    if plant_kind != "arx":
        return "nonlinear plant"
    if cfg.model.u0 != 0.0 or cfg.model.y0 != 0.0:
        return "operating point offsets (the bound is derived for u0 = y0 = 0)"
    if sc.has_faults:
        return "injected faults"
    if not sc.constant_network:
        return "time-varying delays or losses"
    if ra.saturated.any() or rb.saturated.any():
        return "saturation"
    k0 = _first_change(sc.r, cfg.model.y0)
    if k0 >= sc.n:
        return "no excitation"
    for run in (ra, rb):
        if np.any(run.rows[k0:] != run.rows[k0]):
            return "row changes"
        if np.any(run.u[:k0] != cfg.model.u0) or np.any(run.y[:k0] != cfg.model.y0):
            return "not at rest before the first setpoint change"
    if ra.rows[k0] != rb.rows[k0]:
        return "rows differ"
    return ""


def eps_of_c_run(tab: RowTables, numeric_type: str, states, init_state) -> np.ndarray:
    """Per-sample bound of the error the C injects into the law in its own loop."""
    return _loop_eps_c(tab, numeric_type, states, init_state)


def eps_of_design_run(tab: RowTables, rec: dict, rows: np.ndarray) -> np.ndarray:
    """Per-sample bound of the error the design-level GPC injects into the law in its own loop."""
    return _loop_eps_design(tab, rec, rows)
