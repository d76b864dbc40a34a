"""Regression of the C against the design in closed loop: two controllers each in their own loop, and the ℓ1 bound where the loop is LTI.

The derivation (the loop's ε, the plant's ε_p, the norms of A/P, S/P, B/P,
RΔ/P) is in :mod:`verify.regression.bounds`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.signal

from codegen.base.config import Config
from codegen.design.methods import MethodDesign

from verify.regression.bounds import c_history, c_side_terms
from verify.regression.design_law import UNIT_ROUNDOFF, RowTables, gamma_n, matrix_form
from verify.sil.scenarios import Scenario

__all__ = ["ClosedLoop", "closed_loop", "eps_of_c_run", "eps_of_design_run"]

_U64 = UNIT_ROUNDOFF["float64"]


def _loop_eps_c(tab: RowTables, numeric_type: str, states, init_state, y_true_meas=None, r_true=None):
    """Per-sample bound of the error a C loop injects into the law (C-side terms + input and storage rounding)."""
    yh, duh_before, u_before, r, row, _ = c_history(states, init_state)
    A, coef, e_eval, e_add, ur, Tc, Sc, Rc = c_side_terms(tab, numeric_type, row, yh, duh_before, u_before, r)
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
