"""Regression of a fixed-point C against the float64 design, with error bounds derived from its formats.

The integer sum of the fixed-point law is exact (:mod:`codegen.design.fixed_formats`), so
on its own history the C differs from the design only by its coefficients
and its one rounding. With the history decoded from counts (exact in
float64: y = y_q·2^−f_y, Δu = Δu_q·2^−f_u), per step:

    |u_C − u_D| ≤ |T_q 2^−f_S − T| |r| + Σ |S_q,i 2^−f_S − S_i| |y_i| + Σ |R_q,i 2^−f_R − R_i| |Δu_i|
                                                  the coefficients, each error computed exactly
                + γ_{n_j+2}(u) (c̄_T |r| + Σ c̄_S,i |y_i| + Σ c̄_R,i |Δu_i|)
                                                  the design's float64 RST coefficients vs its matrix form
                + ρ                               the rescaling: 2^−f_u / 2 (nearest-even), 2^−f_u (floor)
                + γ_{m_D}(u) D̄ + u (|u(k−1)| + |Δu_D|)   the matrix form in float64 (as verify.regression.bounds)

(u = 2⁻⁵³; clamping is 1-Lipschitz). In its own closed loop the C also
sees y and r quantised by the sensor: ε adds (Σ|S_i| + |T|)·2^−f_y/2, and
the LTI bound of :func:`verify.regression.closed_loop.closed_loop` follows from the
same superposition. Nothing is tuned: every term comes from the formats
and the table.
"""

from __future__ import annotations

import numpy as np

from codegen.design.fixed_formats import FixedFormats, FixedTable

from verify.regression import bounds as rg
from verify.regression import design_law as dl

__all__ = ["real_states", "per_step_fixed", "eps_of_fixed_run", "coefficient_errors"]

_U64 = dl.UNIT_ROUNDOFF["float64"]


def real_states(states: np.ndarray, fmt: FixedFormats) -> dict:
    """The fields the regression reads, decoded from counts to float64 (exact)."""
    ly, lu = fmt.y.lsb, fmt.u.lsb
    return {"yh": np.asarray(states["yh"], dtype=np.float64) * ly,
            "duh": np.asarray(states["duh"], dtype=np.float64) * lu,
            "u_prev": np.asarray(states["u_prev"], dtype=np.float64) * lu,
            "r_prev": np.asarray(states["r_prev"], dtype=np.float64) * ly,
            "row": np.asarray(states["row"], dtype=np.int64)}


def coefficient_errors(tab: dl.RowTables, fmt: FixedFormats, qt: FixedTable):
    """|T_q 2^−f_S − T|, |S_q 2^−f_S − S|, |R_q 2^−f_R − R| per row (float64; the differences are exact)."""
    ls, lr = fmt.s.lsb, fmt.r.lsb
    eT = np.abs(np.asarray(qt.T, dtype=np.float64) * ls - tab.T64)
    eS = np.abs(np.asarray(qt.S, dtype=np.float64) * ls - tab.S64)
    eR = np.abs(np.asarray(qt.R, dtype=np.float64) * lr - tab.R64)
    return eT, eS, eR


def _history(states, init_state, fmt):
    s, s0 = real_states(states, fmt), real_states(init_state, fmt)
    n = len(states)
    yh = s["yh"].reshape(n, -1)
    duh = s["duh"].reshape(n, -1)
    duh_before = np.concatenate([s0["duh"].reshape(1, -1), duh[:-1]]) if n else duh
    up = s["u_prev"].reshape(-1)
    u_before = np.concatenate([s0["u_prev"].reshape(-1), up[:-1]]) if n else up
    return yh, duh_before, u_before, s["r_prev"].reshape(-1), s["row"].reshape(-1), up


def _c_error(tab, fmt, qt, row, yh, duh_before, r):
    """The fixed-point C's error against the design's float64 RST coefficients, per sample."""
    eT, eS, eR = coefficient_errors(tab, fmt, qt)
    gc = dl.gamma_n(tab.nj + 2, _U64)
    coef = ((eT[row] + gc * tab.cT[row]) * np.abs(r)
            + np.sum((eS[row] + gc * tab.cS[row]) * np.abs(yh), axis=1)
            + np.sum((eR[row] + gc * tab.cR[row]) * np.abs(duh_before), axis=1))
    rho = fmt.u.lsb / 2.0 if fmt.rounding == "nearest-even" else fmt.u.lsb
    return coef + rho


def per_step_fixed(tab: dl.RowTables, fmt: FixedFormats, qt: FixedTable, states: np.ndarray,
                   init_state: np.ndarray, u_min: float, u_max: float) -> rg.PerStep:
    """The C's u at each sample against the design on the C's own history, with the bound above."""
    n = len(states)
    if n == 0:
        return rg.PerStep(0, 0.0, 0.0, 0.0, 0.0, 0, 0, None)
    yh, duh_before, u_before, r, row, u_c = _history(states, init_state, fmt)
    with np.errstate(over="ignore", invalid="ignore"):
        if tab.filtered:
            du_d, mag_d = dl.rst_form(tab, row, yh, duh_before, r)
            g_d = dl.gamma_n(1 + tab.n_y + tab.n_du, _U64)
        else:
            du_d, mag_d = dl.matrix_form(tab, row, yh, duh_before, r)
            g_d = dl.gamma_n(4 + tab.n_y + tab.n_du + tab.nj, _U64)
        u_d = dl.clamp_voltage(u_before + du_d, u_min, u_max)
        bound = (_c_error(tab, fmt, qt, row, yh, duh_before, r) + g_d * mag_d
                 + _U64 * (np.abs(u_before) + mag_d * (1.0 + g_d)))
        dev = np.abs(u_c - u_d)
    viol = ~(dev <= bound)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(bound > 0, dev / bound, np.where(dev > 0, np.inf, 0.0))
    k = int(np.argmax(dev))
    return rg.PerStep(n=n, worst_abs=float(dev[k]), bound_at_worst=float(bound[k]), worst_ratio=float(np.max(ratio)),
                      max_bound=float(np.max(bound)), excluded=0, violations=int(np.count_nonzero(viol)),
                      first_violation=int(np.argmax(viol)) if viol.any() else None)


def eps_of_fixed_run(tab: dl.RowTables, fmt: FixedFormats, qt: FixedTable, states, init_state) -> np.ndarray:
    """Per-sample bound of the error the fixed-point C injects into the law in its own loop (incl. the sensor's)."""
    yh, duh_before, u_before, r, row, _ = _history(states, init_state, fmt)
    with np.errstate(over="ignore", invalid="ignore"):
        e_in = (np.sum(np.abs(tab.S64[row]), axis=1) + np.abs(tab.T64[row])) * (fmt.y.lsb / 2.0)
        return _c_error(tab, fmt, qt, row, yh, duh_before, r) + e_in
