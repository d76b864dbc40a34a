"""Regression of the C against the design, per step: the design-level float64 GPC in matrix form, and error bounds derived from the arithmetic.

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
from dataclasses import dataclass

import numpy as np

from verify.regression.design_law import UNIT_ROUNDOFF, RowTables, clamp_voltage, gamma_n, matrix_form, rst_form

__all__ = ["PerStep", "c_history", "c_side_terms", "per_step"]

_U64 = UNIT_ROUNDOFF["float64"]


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


def c_history(states: np.ndarray, init_state: np.ndarray):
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


def c_side_terms(tab: RowTables, numeric_type: str, row, yh, duh_before, u_before, r):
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
    yh, duh_before, u_before, r, row, u_c = c_history(states, init_state)
    with np.errstate(over="ignore", invalid="ignore"):
        if tab.filtered:
            bound, u_d = _per_step_rst(tab, numeric_type, row, yh, duh_before, u_before, r, u_min, u_max)
        else:
            du_d, mag_d = matrix_form(tab, row, yh, duh_before, r)
            u_d = clamp_voltage(u_before + du_d, u_min, u_max)
            A, coef, e_eval, e_add, ur, *_ = c_side_terms(tab, numeric_type, row, yh, duh_before, u_before, r)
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
