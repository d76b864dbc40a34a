"""Tests for codegen.design.gpc: predictor, gains, RST form, closed loop and the delay table."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen.base.config import GpcSpec
from codegen.design.gpc import (
    DelayDesign,
    DesignError,
    characteristic_polynomial,
    closed_loop_arx,
    design_delay,
    design_table,
    diophantine,
)

A_PAPER = (1.0, -1.781, 0.8039)
B_PAPER = (3.312e-5, 1.22e-4)
# The identification method's B̃: 14 equal coefficients with B̃(1) = B(1).
B_TILDE = tuple([sum(B_PAPER) / 14] * 14)
HC, HI_A, HP_A = 3, 1, 3
T_S = 1e-3


def assert_rel(actual, expected, rtol=1e-9):
    """Agreement relative to the largest magnitude of ``expected``."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape
    scale = max(float(np.max(np.abs(expected))), 1e-300) if expected.size else 1.0
    np.testing.assert_allclose(actual, expected, rtol=0, atol=rtol * scale)


# --- an independent predictor --------------------------------------------------

def brute_force(A, B, d, hc, hi_a, hp_a, lam, alpha):
    """Predictor and gains built by iterating Ã y(k) = B Δu(k−d−1) as linear maps.

    Each y(k+t) is a vector of coefficients over the data
    [y(k), …, y(k−na), Δu(k−1), …, Δu(k−d−nb), Δu(k), …, Δu(k+hc−1)];
    Δu beyond the control horizon is zero.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    na, nb = A.size - 1, B.size - 1
    at = np.zeros(na + 2)
    at[: na + 1] += A
    at[1:] -= A
    ny, nu = na + 1, d + nb
    nz = ny + nu + hc
    y = {}
    for i in range(ny):
        v = np.zeros(nz)
        v[i] = 1.0
        y[-i] = v

    def du(m):
        v = np.zeros(nz)
        if m < 0:
            v[ny - m - 1] = 1.0
        elif m < hc:
            v[ny + nu + m] = 1.0
        return v

    for t in range(1, d + hp_a + 1):
        v = np.zeros(nz)
        for i in range(1, na + 2):
            v = v - at[i] * y[t - i]
        for s in range(nb + 1):
            v = v + B[s] * du(t - d - 1 - s)
        y[t] = v
    js = list(range(d + hi_a, d + hp_a + 1))
    F = np.array([y[j][:ny] for j in js])
    H = np.array([y[j][ny:ny + nu] for j in js])
    G = np.array([y[j][ny + nu:] for j in js])
    gamma = np.linalg.solve(G.T @ G + lam * np.eye(hc), G.T)[0]
    pw = np.array([alpha ** j for j in js])
    R = np.concatenate([[1.0], gamma @ H])
    Fm = F.copy()
    Fm[:, 0] -= pw
    S = gamma @ Fm
    T = np.array([gamma @ (1.0 - pw)])
    return dict(F=F, H=H, G=G, gamma=gamma, R=R, S=S, T=T)


@pytest.mark.parametrize("alpha", [0.0, 0.5])
@pytest.mark.parametrize("lam", [1e-6, 1e-4, 1e-2])
def test_recursion_equals_brute_force(lam, alpha):
    for d in range(13):
        got = design_delay(A_PAPER, B_PAPER, d, HC, HI_A, HP_A, lam, alpha, check=False,
                           analyse=False)
        ref = brute_force(A_PAPER, B_PAPER, d, HC, HI_A, HP_A, lam, alpha)
        for name in ("F", "H", "G", "gamma", "R", "S", "T"):
            assert_rel(getattr(got, name), ref[name])
        assert (got.hi, got.hp, got.hc) == (d + HI_A, d + HP_A, HC)
        assert len(got.R) == d + len(B_PAPER)
        assert len(got.S) == len(A_PAPER)


@pytest.mark.parametrize("d", [0, 1, 5, 12])
@pytest.mark.parametrize("horizons", [(3, 1, 3), (2, 2, 8), (5, 1, 4)])
def test_recursion_long_b_and_other_horizons(d, horizons):
    hc, hi_a, hp_a = horizons
    for B in (B_TILDE, B_PAPER):
        got = design_delay(A_PAPER, B, d, hc, hi_a, hp_a, 1e-4, 0.3, check=False,
                           analyse=False)
        ref = brute_force(A_PAPER, B, d, hc, hi_a, hp_a, 1e-4, 0.3)
        for name in ("F", "H", "G", "gamma", "R", "S", "T"):
            assert_rel(getattr(got, name), ref[name])
        assert len(got.H[0]) == d + len(B) - 1


def simulate_arx(A, B, d, u, y_init):
    """y(t) for the ARX plant A y = B u(t−1−d), given y at the first na samples."""
    na = len(A) - 1
    y = list(y_init)
    for t in range(na, len(u)):
        v = 0.0
        for i in range(1, na + 1):
            v -= A[i] * y[t - i]
        for s, b in enumerate(B):
            if t - 1 - d - s >= 0:
                v += b * u[t - 1 - d - s]
        y.append(v)
    return np.array(y)


@pytest.mark.parametrize("d", [0, 2, 7, 12])
@pytest.mark.parametrize("B", [B_PAPER, B_TILDE])
def test_predictor_equals_simulated_future(d, B):
    rng = np.random.default_rng(d)
    row = design_delay(A_PAPER, B, d, HC, HI_A, HP_A, 1e-4, analyse=False)
    na, nb = len(A_PAPER) - 1, len(B) - 1
    k = na + d + nb + 20  # enough history that every past sample is simulated
    n = k + row.hp + 1
    du_future = rng.normal(size=HC)
    u = list(rng.normal(size=k))
    for m in range(n - k):
        u.append(u[-1] + (du_future[m] if m < HC else 0.0))
    y = simulate_arx(A_PAPER, B, d, u, rng.normal(size=na) * 1e-3)
    y_past = [y[k - i] for i in range(na + 1)]
    du_past = [u[k - 1 - p] - u[k - 2 - p] for p in range(d + nb)]
    for r, j in enumerate(range(row.hi, row.hp + 1)):
        pred = (np.dot(row.F[r], y_past) + np.dot(row.H[r], du_past)
                + np.dot(row.G[r], du_future))
        assert abs(pred - y[k + j]) <= 1e-9 * np.max(np.abs(y))


def test_G_is_step_response():
    # G[j − hi, m] = s_(j−m), the step response of q^(−d−1)B/A.
    for d in (0, 4):
        row = design_delay(A_PAPER, B_PAPER, d, HC, HI_A, HP_A, 1e-4, analyse=False)
        # A unit step at sample 5 of a plant at rest: s_n = y(5 + n).
        y = simulate_arx(A_PAPER, B_PAPER, d, [0.0] * 5 + [1.0] * 40, [0.0, 0.0])
        s = y[5:]
        for r, j in enumerate(range(row.hi, row.hp + 1)):
            for m in range(HC):
                expected = s[j - m] if j >= m else 0.0
                assert row.G[r][m] == pytest.approx(expected, rel=1e-12, abs=1e-18)
        assert row.G[0][0] == pytest.approx(B_PAPER[0], rel=1e-15)


# --- invariants ------------------------------------------------------------------

@st.composite
def stable_monic(draw):
    """A monic polynomial of degree 1–3 with all roots inside |z| < 0.97."""
    n = draw(st.integers(1, 3))
    roots = []
    while len(roots) < n:
        if n - len(roots) >= 2 and draw(st.booleans()):
            rad = draw(st.floats(0.0, 0.97))
            ang = draw(st.floats(0.0, np.pi))
            roots += [rad * np.exp(1j * ang), rad * np.exp(-1j * ang)]
        else:
            roots.append(draw(st.floats(-0.97, 0.97)))
    return tuple(float(c) for c in np.real(np.poly(roots)))


@settings(max_examples=60, deadline=None)
@given(A=stable_monic(), j=st.integers(0, 20))
def test_diophantine_identity(A, j):
    e, F = diophantine(A, 20)
    at = np.convolve(A, [1.0, -1.0])
    lhs = np.zeros(j + len(A) + 1)
    prod = np.convolve(e[:j], at) if j else np.zeros(0)
    lhs[:prod.size] += prod
    lhs[j:j + len(A)] += F[j]
    rhs = np.zeros_like(lhs)
    rhs[0] = 1.0
    scale = 1.0 + np.sum(np.abs(e[:j])) * np.sum(np.abs(at)) + np.sum(np.abs(F[j]))
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-13 * scale)
    assert abs(np.sum(F[j]) - 1.0) <= 1e-13 * scale


@settings(max_examples=40, deadline=None)
@given(A=stable_monic(),
       B=st.lists(st.floats(0.1, 2.0), min_size=1, max_size=4),
       d=st.integers(0, 6),
       lam=st.floats(1e-6, 1.0),
       alpha=st.floats(0.0, 0.9))
def test_S_of_one_equals_T(A, B, d, lam, alpha):
    row = design_delay(A, B, d, 2, 1, 4, lam, alpha, check=False, analyse=False)
    assert row.R[0] == 1.0
    scale = sum(abs(g) for g in row.gamma) * (1.0 + max(abs(f) for F in row.F for f in F))
    assert abs(sum(row.S) - row.T[0]) <= 1e-12 * scale
    for F in row.F:
        assert abs(sum(F) - 1.0) <= 1e-12 * (1.0 + sum(abs(f) for f in F))


# --- closed loop ---------------------------------------------------------------

@pytest.mark.parametrize("d,alpha", [(0, 0.0), (3, 0.0), (12, 0.0), (3, 0.5), (12, 0.8)])
def test_step_has_no_steady_state_error(d, alpha):
    row = design_delay(A_PAPER, B_PAPER, d, HC, HI_A, HP_A, 1e-4, alpha)
    r = 1e-3
    y, u = closed_loop_arx(A_PAPER, B_PAPER, d, row, r, 1500)
    assert np.max(np.abs(y[-200:] - r)) < 1e-9 * r
    # The input settles at the DC-inverse of the setpoint.
    dc = sum(B_PAPER) / sum(A_PAPER)
    assert u[-1] == pytest.approx(r / dc, rel=1e-9)


def test_default_lambda_has_no_overshoot_for_every_delay():
    spec = GpcSpec()
    rows = design_table(A_PAPER, B_PAPER, spec, T_S)  # check=True: raises if unstable
    r = 1e-3
    for row in rows:
        assert row.spectral_radius < 1.0
        assert row.stability_margin == 1.0 - row.spectral_radius
        y, _ = closed_loop_arx(A_PAPER, B_PAPER, row.d, row, r, 600)
        assert np.max(y) < 1.005 * r, f"d={row.d}: overshoot {(np.max(y) / r - 1):.3%}"
        assert abs(y[-1] - r) < 1e-6 * r


def test_delay_only_shifts_the_step_response_when_alpha_is_zero():
    # The predictor cancels the delay: y_d(k) = y_0(k − d).
    r, n = 1e-3, 300
    y0, u0 = closed_loop_arx(A_PAPER, B_PAPER, 0, design_delay(
        A_PAPER, B_PAPER, 0, HC, HI_A, HP_A, 1e-4), r, n)
    for d in (1, 6, 12):
        yd, ud = closed_loop_arx(A_PAPER, B_PAPER, d, design_delay(
            A_PAPER, B_PAPER, d, HC, HI_A, HP_A, 1e-4), r, n)
        assert np.all(yd[:d] == 0.0)
        assert_rel(yd[d:], y0[:n - d], rtol=1e-9)
        assert_rel(ud, u0, rtol=1e-9)


@pytest.mark.parametrize("d", [0, 5])
def test_lambda_zero_inverts_the_plant_zero(d):
    with pytest.raises(DesignError) as exc:
        design_delay(A_PAPER, B_PAPER, d, HC, HI_A, HP_A, 0.0)
    msg = str(exc.value)
    assert f"d={d}" in msg and "lambda=0" in msg and "unstable" in msg
    assert "-3.68" in msg
    # Not a coincidence of formatting: the unstable pole is the plant zero −b1/b0.
    row = design_delay(A_PAPER, B_PAPER, d, HC, HI_A, HP_A, 0.0, check=False)
    worst = row.poles[0]
    assert worst.real == pytest.approx(-B_PAPER[1] / B_PAPER[0], rel=1e-6)
    assert row.spectral_radius > 1.0 and row.stability_margin < 0.0


@pytest.mark.parametrize("d,alpha", [(0, 0.0), (4, 0.0), (12, 0.0), (4, 0.6)])
def test_poles_agree_with_simulation(d, alpha):
    row = design_delay(A_PAPER, B_PAPER, d, HC, HI_A, HP_A, 1e-4, alpha, T_s=T_S)
    P = characteristic_polynomial(A_PAPER, B_PAPER, d, row.R, row.S)
    # The reported poles are the roots of P (P is monic).
    np.testing.assert_allclose(np.real(np.poly(row.poles)), P, rtol=0, atol=1e-10)
    assert row.spectral_radius == pytest.approx(max(abs(p) for p in row.poles), rel=0)
    # y = T·q^(−d−1)B / P · r, simulated by python-control.
    num = np.zeros(P.size)
    num[d + 1:d + 1 + len(B_PAPER)] = row.T[0] * np.asarray(B_PAPER)
    sys = control.tf(num, P, T_S)
    n = 800
    r = np.full(n, 1e-3)
    r[400:] = 2e-3
    t = np.arange(n) * T_S
    y_ref = control.forced_response(sys, T=t, U=r).outputs
    y, _ = closed_loop_arx(A_PAPER, B_PAPER, d, row, r, n)
    assert_rel(y, y_ref, rtol=1e-9)
    # The error after the setpoint change decays at the spectral radius.
    err = np.abs(y[400:] - 2e-3)
    rate = (err[300] / err[100]) ** (1 / 200)
    assert rate == pytest.approx(row.spectral_radius, rel=0.02)


def test_margins_of_the_paper_design():
    row = design_delay(A_PAPER, B_PAPER, 0, HC, HI_A, HP_A, 1e-4, T_s=T_S)
    # Reference: python-control's polynomial method, exact for this low order.
    from codegen.design.gpc import loop_transfer
    gm, pm, *_ = control.stability_margins(loop_transfer(A_PAPER, B_PAPER, 0, row.R, row.S,
                                                         T_S), method="poly")
    assert row.gain_margin == pytest.approx(gm, rel=1e-5)
    assert row.phase_margin_deg == pytest.approx(pm, rel=1e-5)


def _margins_exact(A, B, d, R, S):
    """Independent margins: exact L on a 10x finer grid, scipy's brentq, python-control's choice."""
    import scipy.optimize as so
    den = np.convolve(np.convolve(A, [1.0, -1.0]), R)
    num = np.concatenate([np.zeros(d + 1), np.convolve(B, S)])

    def L(w):
        x = np.exp(-1j * np.asarray(w))
        return np.polyval(num[::-1], x) / np.polyval(den[::-1], x)

    order = max(num.size, den.size)
    w = np.unique(np.concatenate([np.pi * np.logspace(-6.0, 0.0, 2000),
                                  np.linspace(0.0, np.pi, 50 * order + 3001)[1:]]))
    Lw = L(w)
    arg = np.angle(-Lw)
    i = np.nonzero(np.diff(np.sign(arg)))[0]
    i = i[np.real(Lw[i]) <= 0.0]
    GM = np.array([1.0 / abs(L(so.brentq(lambda x: np.angle(-L(x)), w[k], w[k + 1],
                                         xtol=1e-16))) for k in i])
    gm = float(GM[np.argmin(np.abs(np.log(GM)))]) if GM.size else np.inf
    i = np.nonzero(np.diff(np.sign(np.abs(Lw) - 1.0)))[0]
    PM = np.array([np.remainder(np.angle(L(so.brentq(lambda x: abs(L(x)) - 1.0, w[k],
                                                     w[k + 1], xtol=1e-16)), deg=True),
                                360.0) - 180.0 for k in i])
    pm = float(PM[np.argmin(np.abs(PM))]) if PM.size else np.inf
    return gm, pm


def _margin_cases():
    from pathlib import Path

    from codegen.base.config import load_config
    cases = [(A_PAPER, B_PAPER, d, 3, 1, 3, lam)
             for lam in (1e-6, 1e-4, 1e-2) for d in (0, 1, 5, 12, 50)]
    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "dq250_identified.toml")
    cases += [(cfg.model.A, cfg.model.B, d, 4, 1, 4, 10.0) for d in (0, 1, 5, 12, 50)]
    return cases


@pytest.mark.parametrize("A,B,d,hc,hi_a,hp_a,lam", _margin_cases())
def test_margins_match_the_python_control_reference(A, B, d, hc, hi_a, hp_a, lam):
    """The vectorised margins against the former python-control FRD computation.

    The reference interpolates L between its grid points by a spline, which
    is off the exact L by up to ~7e-5 (relative) in the margins here (the
    identified model; ~1e-5 on the paper's model): agreement with it is
    asserted at 2e-4.  The new margins refine on the exact L, so they are
    held to 1e-7 of an independent exact computation, and never further
    from it than the reference (beyond the ~1e-11 rounding of L itself).
    """
    from codegen.design.margins import loop_transfer, margins_reference
    row = design_delay(A, B, d, hc, hi_a, hp_a, lam, T_s=T_S)
    new = (row.gain_margin, row.phase_margin_deg)
    ref = margins_reference(loop_transfer(A, B, d, row.R, row.S, T_S), T_S)
    exact = _margins_exact(np.asarray(A, float), np.asarray(B, float), d,
                           np.asarray(row.R), np.asarray(row.S))
    for n, r, e in zip(new, ref, exact):
        assert np.isfinite(n) and np.isfinite(r)
        assert n == pytest.approx(r, rel=2e-4)
        assert n == pytest.approx(e, rel=1e-7)
        assert abs(n - e) <= abs(r - e) + 1e-9 * abs(e)  # 1e-9: rounding in L itself


def test_phase_margin_is_inf_without_gain_crossing():
    from codegen.design.margins import loop_transfer, margins_reference, stability_margins
    # L = 10 z⁻² / (1 − z⁻¹): |L| >= 5 everywhere, phase −90° − 1.5·ωT crosses
    # −180° once, at ωT = π/3, where |L| = 10.
    A, B, R, S = np.array([1.0]), np.array([0.0, 1.0]), [1.0], [10.0]
    gm, pm = stability_margins(A, B, 0, R, S)
    gm_ref, pm_ref = margins_reference(loop_transfer(A, B, 0, R, S, T_S), T_S)
    assert pm == pm_ref == np.inf
    assert gm == pytest.approx(0.1, rel=1e-12)
    assert gm == pytest.approx(gm_ref, rel=1e-6)


def test_closed_loop_arx_starts_at_rest():
    row = design_delay(A_PAPER, B_PAPER, 2, HC, HI_A, HP_A, 1e-4)
    u0 = 0.08
    y0 = sum(B_PAPER) / sum(A_PAPER) * u0
    y, u = closed_loop_arx(A_PAPER, B_PAPER, 2, row, y0, 50, u0=u0)
    assert_rel(y, np.full(50, y0), rtol=1e-12)
    assert_rel(u, np.full(50, u0), rtol=1e-12)


# --- the table -----------------------------------------------------------------

@pytest.mark.parametrize("B,alpha,analyse", [(B_PAPER, 0.0, True), (B_PAPER, 0.5, True),
                                             (B_TILDE, 0.0, False)])
def test_table_rows_equal_single_designs(B, alpha, analyse):
    spec = GpcSpec(d_min=0, d_max=12, lam=1e-4, reference_alpha=alpha)
    rows = design_table(A_PAPER, B, spec, T_S, analyse=analyse)
    assert [r.d for r in rows] == list(range(13))
    for row in rows:
        single = design_delay(A_PAPER, B, row.d, spec.hc, spec.hi_after_delay,
                              spec.hp_after_delay, spec.lam, alpha, T_s=T_S, analyse=analyse)
        assert row == single
    sub = design_table(A_PAPER, B, dataclasses.replace(spec, d_min=5, d_max=7), T_S,
                       analyse=analyse)
    assert sub == rows[5:8]


def test_table_without_analysis_leaves_analysis_empty():
    rows = design_table(A_PAPER, B_PAPER, GpcSpec(d_max=40), T_S, analyse=False)
    assert len(rows) == 41
    assert all(r.poles is None and r.gain_margin is None for r in rows)
    # The gains do not depend on the table size.
    assert rows[:13] == design_table(A_PAPER, B_PAPER, GpcSpec(), T_S, analyse=False)


def test_large_delay_has_exact_zero_poles():
    # P = z^d·P_0(z) for alpha = 0; rounding must not split the d-fold root at 0.
    row = design_delay(A_PAPER, B_PAPER, 200, HC, HI_A, HP_A, 1e-4, T_s=T_S)
    small = design_delay(A_PAPER, B_PAPER, 0, HC, HI_A, HP_A, 1e-4, T_s=T_S)
    assert sum(p == 0 for p in row.poles) >= 200
    assert row.spectral_radius == pytest.approx(small.spectral_radius, rel=1e-9)


def test_delay_design_is_frozen_and_plain():
    row = design_delay(A_PAPER, B_PAPER, 1, HC, HI_A, HP_A, 1e-4)
    assert isinstance(row, DelayDesign)
    with pytest.raises(dataclasses.FrozenInstanceError):
        row.d = 2  # type: ignore[misc]
    for name in ("gamma", "R", "S", "T", "t_filter"):
        assert all(type(v) is float for v in getattr(row, name))
    assert all(type(p) is complex for p in row.poles)
    assert row.t_filter == (1.0,)  # no T-filter unless asked for (tests/test_gpc_tfilter.py)


@pytest.mark.parametrize("kwargs,match", [
    (dict(A=(2.0, -1.0)), "monic"),
    (dict(B=(0.0, 0.0)), "non-zero"),
    (dict(hp_after_delay=0), "hp_after_delay"),
    (dict(hi_after_delay=0), "hi_after_delay"),
    (dict(hc=0), "hc"),
    (dict(lam=-1.0), "lambda"),
    (dict(alpha=1.0), "alpha"),
    (dict(d=-1), "delays"),
])
def test_invalid_input_raises_design_error(kwargs, match):
    args = dict(A=A_PAPER, B=B_PAPER, d=0, hc=HC, hi_after_delay=HI_A, hp_after_delay=HP_A,
                lam=1e-4)
    args.update(kwargs)
    with pytest.raises(DesignError, match=match):
        design_delay(**args)


def test_singular_problem_raises_design_error():
    # hc beyond the predictions leaves columns of G empty: GᵀG is singular at λ = 0.
    with pytest.raises(DesignError, match="singular"):
        design_delay(A_PAPER, B_PAPER, 0, 5, 1, 3, 0.0)
