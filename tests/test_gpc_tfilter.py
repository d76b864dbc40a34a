"""Tests for the T-filter (observer polynomial) of codegen.design.gpc: predictor, RST law, poles, table, JSON.

The independent references here use neither the Camacho–Bordons recursion
nor the design's convolutions: E_j and the step response come from
``numpy.polydiv`` (series division), F_j and Γ_j from the Diophantine
identities by direct convolution, γ from its own least squares; the law is
simulated with explicitly filtered signals y/T, Δu/T and r/T run as
recursions.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen.design import gpc
from codegen.design.arx_model import checked_model
from codegen.design.margins import margins_reference
from codegen.base.config import GpcSpec, load_config
from codegen.design.design_json import build_design, design_to_dict, design_to_json
from codegen.design.gpc import (
    DesignError,
    characteristic_polynomial,
    closed_loop_arx,
    design_delay,
    design_table,
    diophantine,
)

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "configs" / "dq250.toml")
CFG_ID = load_config(ROOT / "configs" / "dq250_identified.toml")
EPS = float(np.finfo(float).eps)
T_S = 1e-3

# Models with the horizons they are designed with: (A, B, hc, hi_after_delay, hp_after_delay, λ).
PAPER = (CFG.model.A, CFG.model.B, 3, 1, 3, 1e-4)
IDENT = (CFG_ID.model.A, CFG_ID.model.B, 4, 1, 4, 10.0)
IDENT_FREE = (CFG_ID.model.A, CFG_ID.model.B, 2, 1, 50, 0.1)   # non-paper horizons
CASES = {"paper": PAPER, "identified": IDENT, "identified_free": IDENT_FREE}

T_1 = (1.0, -0.8)
T_2 = tuple(float(c) for c in np.poly([0.9, 0.9]))          # (1 − 0.9 q⁻¹)²
T_5 = tuple(float(c) for c in np.poly([0.8] * 5))           # (1 − 0.8 q⁻¹)^5
T_MIX = tuple(float(c) for c in np.real(np.poly([0.6, 0.5 + 0.3j, 0.5 - 0.3j])))
T_FILTERS = {"1-0.8q": T_1, "(1-0.9q)^2": T_2, "(1-0.8q)^5": T_5, "mixed": T_MIX}

FIELDS = ("d", "hi", "hp", "hc", "lam", "alpha", "gamma", "F", "H", "G", "R", "S", "T",
          "poles", "spectral_radius", "stability_margin", "gain_margin", "phase_margin_deg",
          "t_filter")


def design(case, d, t_filter=(1.0,), alpha=0.0, **kw):
    A, B, hc, hi_a, hp_a, lam = CASES[case]
    return design_delay(A, B, d, hc, hi_a, hp_a, lam, alpha, T_s=T_S, t_filter=t_filter, **kw)


def bits(x) -> list:
    """A field as comparable bit patterns (floats, complex, nested tuples, None)."""
    if x is None or isinstance(x, (int, str)):
        return [x]
    a = np.asarray(x)
    if a.dtype == complex:
        return np.ascontiguousarray(a).view(np.uint64).ravel().tolist()
    return [a.shape] + np.asarray(a, dtype=float).view(np.uint64).ravel().tolist()


def padded(*arrays):
    n = max(a.size for a in arrays)
    return [np.pad(a, (0, n - a.size)) for a in arrays]


# --- independent predictor polynomials ---------------------------------------------

def series(N, D, k):
    """First k coefficients (ascending powers of q⁻¹) of N/D, D(0) = 1, by numpy.polydiv.

    polydiv divides in descending powers; read in ascending powers of q⁻¹,
    its quotient of a numerator padded to k + deg D + 1 coefficients is
    the first k terms of the series.
    """
    N = np.asarray(N, dtype=float)
    D = np.asarray(D, dtype=float)
    n = max(N.size, k + D.size - 1)
    q, _ = np.polydiv(np.pad(N, (0, n - N.size)), D)
    return np.asarray(q, dtype=float)[:k]


def shift_out(p, j, what):
    """p / q^(−j) after checking that its first j coefficients vanish (round-off aside)."""
    scale = 1.0 + float(np.max(np.abs(p)))
    assert np.max(np.abs(p[:j]), initial=0.0) <= 1e-11 * scale, f"{what}: remainder not divisible"
    return p[j:]


def predictor(A, B, T, d, hc, hi_a, hp_a, lam):
    """E_j, F_j, Γ_j, G and γ by series division and convolution (no recursion)."""
    A, B, T = (np.asarray(v, dtype=float) for v in (A, B, T))
    At = np.convolve(A, [1.0, -1.0])
    js = list(range(d + hi_a, d + hp_a + 1))
    g = series(B, At, d + hp_a + 1)
    E, F, Gam = [], [], []
    for j in js:
        ja = j - d
        Ej = series(T, At, j)
        lhs, rhs = padded(T, np.convolve(Ej, At))
        F.append(shift_out(lhs - rhs, j, "F"))
        a, b = padded(np.convolve(Ej, B), np.convolve(g[:ja], T))
        Gam.append(shift_out(a - b, ja, "Gamma"))
        E.append(Ej)
    G = np.zeros((len(js), hc))
    for r, j in enumerate(js):
        for m in range(min(hc, j - d)):
            G[r, m] = g[j - d - 1 - m]
    gamma = np.linalg.solve(G.T @ G + lam * np.eye(hc), G.T)[0]
    return dict(js=js, E=E, F=F, Gam=Gam, G=G, gamma=gamma)


def filtered_law_loop(A, B, T, d, hc, hi_a, hp_a, lam, alpha, r, n, u0, y0):
    """Closed loop of Δu(k) = Σ γ_j (w(k+j) − f_j(k)) with explicitly filtered signals.

    f_j(k) = F_j y_f(k) + Γ_j Δu_f(k−1), y_f = y/T, Δu_f = Δu/T, and the
    reference w(k+j) = α^j y(k) + (1 − α^j)·T(1)·r_f(k), r_f = r/T (the
    setpoint as the RST law's scalar T_ref sees it).  Before k = 0 the loop
    rests at y0 with the setpoint y0: y_f = r_f = y0/T(1), Δu_f = 0.
    Plain loops, the plant A y(k) = B u(k−1−d) as in closed_loop_arx.
    """
    p = predictor(A, B, T, d, hc, hi_a, hp_a, lam)
    a, b, t = list(map(float, A)), list(map(float, B)), list(map(float, T))
    t1 = sum(t)
    F = [list(map(float, f)) for f in p["F"]]
    Gam = [list(map(float, h)) for h in p["Gam"]]
    gam = list(map(float, p["gamma"]))
    pw = [alpha ** j for j in p["js"]]
    y, u, du, yf, duf, rf = ([0.0] * n for _ in range(6))

    def past(seq, k, rest):
        return seq[k] if k >= 0 else rest

    for k in range(n):
        v = 0.0
        for i in range(1, len(a)):
            v -= a[i] * past(y, k - i, y0)
        for s in range(len(b)):
            v += b[s] * past(u, k - 1 - d - s, u0)
        y[k] = v
        yf[k] = y[k] - sum(t[i] * past(yf, k - i, y0 / t1) for i in range(1, len(t)))
        rf[k] = r[k] - sum(t[i] * past(rf, k - i, y0 / t1) for i in range(1, len(t)))
        dv = 0.0
        for q in range(len(gam)):
            f = sum(F[q][i] * past(yf, k - i, y0 / t1) for i in range(len(F[q])))
            f += sum(Gam[q][i] * past(duf, k - 1 - i, 0.0) for i in range(len(Gam[q])))
            w = pw[q] * y[k] + (1.0 - pw[q]) * t1 * rf[k]
            dv += gam[q] * (w - f)
        du[k] = dv
        duf[k] = dv - sum(t[i] * past(duf, k - i, 0.0) for i in range(1, len(t)))
        u[k] = past(u, k - 1, u0) + dv
    return np.array(y), np.array(u)


# --- T = 1 is the paper's design, bit for bit ---------------------------------------

def test_diophantine_default_is_the_plain_recursion_bit_for_bit():
    # The recursion as it was before the T-filter: F_0 = 1, rows of na + 1.
    for A in (CFG.model.A, CFG_ID.model.A):
        at = np.convolve(A, [1.0, -1.0]).tolist()
        m = len(A)
        f = [1.0] + [0.0] * (m - 1)
        rows = [f]
        for _ in range(60):
            f = [(f[i + 1] if i + 1 < m else 0.0) - f[0] * at[i + 1] for i in range(m)]
            rows.append(f)
        e, F = diophantine(A, 60)
        e1, F1 = diophantine(A, 60, T=(1.0,))
        assert bits(F) == bits(F1) == bits(np.array(rows))
        assert bits(e) == bits(e1) == bits(np.array(rows)[:-1, 0])


@pytest.mark.parametrize("case", ["paper", "identified"])
@pytest.mark.parametrize("alpha", [0.0, 0.5])
def test_default_t_filter_is_the_t_free_design_bit_for_bit(case, alpha):
    A, B, hc, hi_a, hp_a, lam = CASES[case]
    spec = GpcSpec(d_max=12, hc=hc, hi_after_delay=hi_a, hp_after_delay=hp_a, lam=lam,
                   reference_alpha=alpha, horizon_rule="free")
    rows = design_table(A, B, spec, T_S, check=False)
    for t in ((1.0,), [1.0], np.array([1.0])):
        again = design_table(A, B, dataclasses.replace(spec, t_filter=tuple(t)), T_S, check=False)
        for row, other in zip(rows, again):
            single = design_delay(A, B, row.d, hc, hi_a, hp_a, lam, alpha, T_s=T_S, check=False,
                                  t_filter=t)
            for f in FIELDS:
                assert bits(getattr(row, f)) == bits(getattr(other, f)) == bits(getattr(single, f)), f
            assert row.t_filter == (1.0,) and type(row.t_filter[0]) is float
            assert len(row.R) == row.d + len(B) and len(row.S) == len(A)


@pytest.mark.parametrize("case", ["paper", "identified", "identified_free"])
@pytest.mark.parametrize("alpha", [0.0, 0.6])
def test_general_path_at_t_equal_1_agrees_with_the_fast_path(case, alpha):
    A, B, hc, hi_a, hp_a, lam = CASES[case]
    A_, B_ = checked_model(A, B)
    sh = gpc._shared(A_, B_, hc, hi_a, hp_a, lam, 12)
    slow = gpc._designs_filtered(A_, B_, np.array([1.0]), sh, 0, 12, hc, hi_a, hp_a, lam, alpha,
                                 T_S, False, True)
    fast = design_table(A, B, GpcSpec(d_max=12, hc=hc, hi_after_delay=hi_a, hp_after_delay=hp_a,
                                      lam=lam, reference_alpha=alpha, horizon_rule="free"),
                        T_S, check=False)
    for s, f in zip(slow, fast):
        for name in ("gamma", "F", "H", "G", "R", "S", "T"):
            a, b = np.asarray(getattr(s, name)), np.asarray(getattr(f, name))
            assert a.shape == b.shape, name
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.max(np.abs(b)), err_msg=name)
        assert s.R[0] == 1.0
        assert s.spectral_radius == pytest.approx(f.spectral_radius, rel=1e-9)
        # The margin search is held to 1e-7 of an exact computation (tests/test_gpc.py):
        # round-off in R and S moves a flat gain crossing by ~1e-8.
        assert s.gain_margin == pytest.approx(f.gain_margin, rel=1e-7)
        assert s.phase_margin_deg == pytest.approx(f.phase_margin_deg, rel=1e-7)


# --- the closed-loop polynomial is T·P_c --------------------------------------------

def assert_char_poly_is_t_times_pc(case, d, T, alpha=0.0):
    A, B = CASES[case][:2]
    row = design(case, d, T, alpha, check=False, analyse=False)
    plain = design(case, d, (1.0,), alpha, check=False, analyse=False)
    P = characteristic_polynomial(A, B, d, row.R, row.S)
    Pc = characteristic_polynomial(A, B, d, plain.R, plain.S)
    got, want = padded(P, np.convolve(T, Pc))
    # Rounding scale: the sum of the magnitudes forming each coefficient of P
    # (R, S, Γ_j from E_j·B − G_j·T), and |T|·that of P_c.  Both sides are a
    # few hundred roundings of those terms: 1e3 ulps of the scale is the
    # bound, still ~1e-13 of it (a wrong coefficient is off by O(1) of it).
    b_t, b_c = padded(gpc._abs_bounds(np.asarray(A, float), np.asarray(B, float), row),
                      np.convolve(np.abs(T), gpc._abs_bounds(np.asarray(A, float),
                                                             np.asarray(B, float), plain)))
    tol = 1e3 * EPS * float(np.max(b_t + b_c))
    assert np.max(np.abs(got - want)) <= tol, (np.max(np.abs(got - want)), tol)
    assert P[0] == 1.0
    assert_s_of_one_is_t_ref(row)


def assert_s_of_one_is_t_ref(row):
    """S(1) = T_ref (no steady-state error) and F_j(1) = T(1), to the rounding of the sums.

    With long horizons on the identified model |F_j| reaches ~1e4 while
    F_j(1) = T(1) <= 2: the scale of the rounding is Σ|F_j|, not F_j(1).
    """
    t1 = sum(row.t_filter)
    f_abs = [sum(abs(v) for v in f) for f in row.F]
    for f, fa in zip(row.F, f_abs):
        assert abs(sum(f) - t1) <= 1e3 * EPS * (fa + abs(t1))
    scale = sum(abs(g) * (fa + sum(abs(t) for t in row.t_filter))
                for g, fa in zip(row.gamma, f_abs))
    assert abs(sum(row.S) - row.T[0]) <= 1e3 * EPS * scale


@pytest.mark.parametrize("case", ["paper", "identified", "identified_free"])
@pytest.mark.parametrize("tname", list(T_FILTERS))
def test_characteristic_polynomial_is_t_times_that_of_t_equal_1(case, tname):
    for d in range(13):
        for alpha in (0.0, 0.5):
            assert_char_poly_is_t_times_pc(case, d, T_FILTERS[tname], alpha)


@st.composite
def stable_t(draw):
    """A monic T of degree 1–5 with real or complex-pair roots of modulus <= 0.95."""
    n = draw(st.integers(1, 5))
    roots = []
    while len(roots) < n:
        if n - len(roots) >= 2 and draw(st.booleans()):
            rad, ang = draw(st.floats(0.0, 0.95)), draw(st.floats(0.0, np.pi))
            roots += [rad * np.exp(1j * ang), rad * np.exp(-1j * ang)]
        else:
            roots.append(draw(st.floats(-0.95, 0.95)))
    t = tuple(float(c) for c in np.real(np.poly(roots)))
    return (1.0,) + t[1:]


@settings(max_examples=60, deadline=None)
@given(T=stable_t(), d=st.integers(0, 12), case=st.sampled_from(sorted(CASES)),
       alpha=st.floats(0.0, 0.9))
def test_characteristic_polynomial_property(T, d, case, alpha):
    assert_char_poly_is_t_times_pc(case, d, T, alpha)


# --- the RST law is the filtered-signal predictive law ------------------------------

@pytest.mark.parametrize("case", ["paper", "identified", "identified_free"])
@pytest.mark.parametrize("tname", ["1-0.8q", "(1-0.9q)^2", "mixed"])
def test_rst_law_equals_brute_force_filtered_predictor(case, tname):
    A, B, hc, hi_a, hp_a, lam = CASES[case]
    T = T_FILTERS[tname]
    n = 300
    rng = np.random.default_rng(3)
    # Piecewise-constant setpoint with random levels, and a loop started off rest
    # (y0 is not the DC output of u0), so both the tracking and the regulation act.
    r = np.repeat(rng.uniform(-1e-3, 1e-3, size=6), n // 6)
    y0, u0 = 2e-4, 0.0
    for d in range(13):
        alpha = 0.0 if d % 2 else 0.4
        row = design(case, d, T, alpha)
        assert row.t_filter == T
        y, u = closed_loop_arx(A, B, d, row, r, n, u0=u0, y0=y0)
        yb, ub = filtered_law_loop(A, B, T, d, hc, hi_a, hp_a, lam, alpha, r, n, u0, y0)
        # The loop is stable: rounding differences of the two forms stay at the
        # level of one evaluation.  1e-9 of the signal's range.
        assert np.max(np.abs(y - yb)) <= 1e-9 * np.max(np.abs(yb)), f"d={d}"
        assert np.max(np.abs(u - ub)) <= 1e-9 * np.max(np.abs(ub - u0)), f"d={d}"


@pytest.mark.parametrize("case", ["paper", "identified", "identified_free"])
@pytest.mark.parametrize("tname", list(T_FILTERS))
def test_design_polynomials_equal_the_independent_ones(case, tname):
    A, B, hc, hi_a, hp_a, lam = CASES[case]
    T = T_FILTERS[tname]
    for d in range(13):
        row = design(case, d, T, 0.3, check=False, analyse=False)
        ref = predictor(A, B, T, d, hc, hi_a, hp_a, lam)
        n_s = max(len(A), len(T))
        n_h = max(d + len(B) - 1, len(T) - 1)
        assert len(row.S) == n_s and len(row.R) == n_h + 1 and len(row.T) == 1
        for r in range(len(ref["js"])):
            f, h = padded(np.asarray(ref["F"][r]), np.zeros(n_s)), padded(ref["Gam"][r], np.zeros(n_h))
            np.testing.assert_allclose(row.F[r], f[0], rtol=0, atol=1e-11 * np.max(np.abs(f[0])))
            np.testing.assert_allclose(row.H[r], h[0], rtol=0, atol=1e-11 * np.max(np.abs(h[0])))
        assert_s_of_one_is_t_ref(row)
        np.testing.assert_allclose(row.G, ref["G"], rtol=0, atol=1e-12 * np.max(np.abs(ref["G"])))
        np.testing.assert_allclose(row.gamma, ref["gamma"], rtol=1e-9)
        # G and γ do not depend on T.
        plain = design(case, d, (1.0,), 0.3, check=False, analyse=False)
        assert bits(row.G) == bits(plain.G) and bits(row.gamma) == bits(plain.gamma)


@pytest.mark.parametrize("case", ["paper", "identified"])
@pytest.mark.parametrize("d", [0, 3, 12])
def test_prediction_error_is_the_future_noise(case, d):
    """On the CARIMA plant Ã y = B Δu(k−d−1) + T e, y(k+j) − ŷ(k+j|k) = E_j e(k+j)."""
    A, B, hc, hi_a, hp_a, lam = CASES[case]
    T = T_MIX
    row = design(case, d, T, check=False, analyse=False)
    At = np.convolve(A, [1.0, -1.0]).tolist()
    rng = np.random.default_rng(d)
    k0, n = 80, 80 + row.hp + 1
    e = rng.normal(scale=1e-5, size=n)
    du = rng.normal(size=n)
    du[k0 + hc:] = 0.0                 # no move beyond the control horizon
    y = [0.0] * n                      # at rest (zero) before k = 0

    def at(seq, k):
        return seq[k] if k >= 0 else 0.0

    for k in range(n):
        v = sum(T[i] * at(e, k - i) for i in range(len(T)))
        v -= sum(At[i] * at(y, k - i) for i in range(1, len(At)))
        v += sum(B[s] * at(du, k - d - 1 - s) for s in range(len(B)))
        y[k] = v
    yf, duf = [0.0] * n, [0.0] * n
    for k in range(n):
        yf[k] = y[k] - sum(T[i] * at(yf, k - i) for i in range(1, len(T)))
        duf[k] = du[k] - sum(T[i] * at(duf, k - i) for i in range(1, len(T)))
    ref = predictor(A, B, T, d, hc, hi_a, hp_a, lam)
    scale = max(abs(v) for v in y)
    for r, j in enumerate(range(row.hi, row.hp + 1)):
        pred = sum(row.F[r][i] * at(yf, k0 - i) for i in range(len(row.F[r])))
        pred += sum(row.H[r][i] * at(duf, k0 - 1 - i) for i in range(len(row.H[r])))
        pred += sum(row.G[r][m] * du[k0 + m] for m in range(hc))
        noise = sum(ref["E"][r][i] * e[k0 + j - i] for i in range(j))
        assert abs((y[k0 + j] - pred) - noise) <= 1e-9 * scale, f"j={j}"


# --- closed loop, poles, margins -----------------------------------------------------

@pytest.mark.parametrize("d", [0, 5, 12])
def test_setpoint_response_is_t_ref_b_over_t_pc(d):
    """y/r = T_ref·q^(−d−1)B / (T·P_c): the T-filter's poles shape the setpoint response."""
    A, B = PAPER[:2]
    row = design("paper", d, T_1)
    P = characteristic_polynomial(A, B, d, row.R, row.S)
    num = np.zeros(P.size)
    num[d + 1:d + 1 + len(B)] = row.T[0] * np.asarray(B)
    n = 600
    r = np.full(n, 1e-3)
    r[300:] = 2e-3
    y_ref = control.forced_response(control.tf(num, P, T_S), T=np.arange(n) * T_S, U=r).outputs
    y, u = closed_loop_arx(A, B, d, row, r, n)
    np.testing.assert_allclose(y, y_ref, rtol=0, atol=1e-9 * np.max(np.abs(y_ref)))
    assert abs(y[-1] - 2e-3) < 1e-9 * 2e-3               # S(1) = T_ref: no steady-state error
    assert u[-1] == pytest.approx(2e-3 * sum(A) / sum(B), rel=1e-9)
    # Not the T = 1 response: the filter slows the step.
    y1, _ = closed_loop_arx(A, B, d, design("paper", d), r, n)
    assert np.max(np.abs(y - y1)) > 1e-2 * 1e-3


@pytest.mark.parametrize("case", ["paper", "identified"])
@pytest.mark.parametrize("T", [T_1, T_MIX, (1.0, -0.97)])
def test_poles_are_those_of_t_equal_1_and_the_roots_of_t(case, T):
    t_roots = np.roots(T)
    for d in (0, 4, 12):
        for alpha in (0.0, 0.5):
            row = design(case, d, T, alpha)
            plain = design(case, d, (1.0,), alpha)
            P = characteristic_polynomial(*CASES[case][:2], d, row.R, row.S)
            np.testing.assert_allclose(np.real(np.poly(row.poles)), P, rtol=0, atol=1e-10)
            want = np.concatenate([t_roots, [p for p in plain.poles if p != 0]])
            got = np.array([p for p in row.poles if p != 0])
            assert got.size == want.size
            # Matched by sorting both (distinct roots; 1e-6 for the cluster named below).
            key = lambda z: (round(abs(z), 6), round(z.real, 6), round(z.imag, 6))  # noqa: E731
            for a, b in zip(sorted(got, key=key), sorted(want, key=key)):
                assert abs(a - b) <= 1e-6
            # The identified loop has poles at 0.9953 and 0.9944 beside T's 0.97: in so
            # tight a cluster np.roots is good to ~1e-7, on either design.
            rho = max(plain.spectral_radius, float(np.max(np.abs(t_roots))))
            assert row.spectral_radius == pytest.approx(rho, rel=1e-6)
            assert row.stability_margin == 1.0 - row.spectral_radius
            assert np.isfinite(row.gain_margin) and np.isfinite(row.phase_margin_deg)


@pytest.mark.parametrize("T", [T_1, T_2, T_MIX])
@pytest.mark.parametrize("d", [50, 200])
def test_large_delay_keeps_its_exact_zero_poles(T, d):
    # alpha = 0: P = T·z^d·P_0 in exact arithmetic; _abs_bounds with T must
    # trim exactly the vanishing trailing coefficients, no fewer and no more.
    A, B = PAPER[:2]
    row = design("paper", d, T)
    plain = design("paper", d)
    P = characteristic_polynomial(A, B, d, row.R, row.S)
    nonzero_plain = sum(p != 0 for p in plain.poles)
    expected_zeros = (P.size - 1) - nonzero_plain - (len(T) - 1)
    assert sum(p == 0 for p in row.poles) == expected_zeros >= d - len(T) + 1
    assert row.spectral_radius == pytest.approx(plain.spectral_radius, rel=1e-8)


@pytest.mark.parametrize("case", ["paper", "identified", "identified_free"])
@pytest.mark.parametrize("T", [(1.0,), T_1, T_5, T_MIX])
def test_abs_bounds_dominate_the_polynomial_and_include_t(case, T):
    A, B = (np.asarray(v, dtype=float) for v in CASES[case][:2])
    for d in (0, 7, 12):
        row = design(case, d, T, 0.5, check=False, analyse=False)
        P = characteristic_polynomial(A, B, d, row.R, row.S)
        bound = gpc._abs_bounds(A, B, row)
        assert bound.shape == P.shape
        # Every coefficient of P is a sum of the terms the bound adds up in magnitude.
        assert np.all(np.abs(P) <= bound * (1.0 + 1e-12))
        # The T-free bound on the same row would miss |T| in R's leading terms.
        assert bound[0] >= 1.0 and bound[len(T) - 1] >= abs(T[-1])


@pytest.mark.parametrize("d", [0, 5, 12])
def test_margins_with_t_filter_match_the_python_control_reference(d):
    A, B = PAPER[:2]
    for T in (T_1, T_MIX):
        row = design("paper", d, T)
        ref = margins_reference(gpc.loop_transfer(A, B, d, row.R, row.S, T_S), T_S)
        assert row.gain_margin == pytest.approx(ref[0], rel=2e-4)
        assert row.phase_margin_deg == pytest.approx(ref[1], rel=2e-4)


def test_unstable_design_with_t_filter_still_names_the_plant_zero():
    with pytest.raises(DesignError, match=r"d=3, lambda=0: closed loop unstable.*-3\.68"):
        design_delay(*PAPER[:2], 3, 3, 1, 3, 0.0, t_filter=T_1)


@pytest.mark.parametrize("t,match", [
    ((0.5, 0.1), "monic"),
    ((), "monic"),
    ((1.0, float("nan")), "finite"),
    ((1.0, -1.0), "unit circle"),
    ((1.0, -2.5, 1.0), "unit circle"),
])
def test_invalid_t_filter_raises_design_error(t, match):
    with pytest.raises(DesignError, match=match):
        design_delay(*PAPER[:2], 0, 3, 1, 3, 1e-4, t_filter=t)
    with pytest.raises(DesignError, match=match):
        design_table(*PAPER[:2], dataclasses.replace(GpcSpec(), t_filter=t), T_S)


# --- the table, the method designs and design.json -----------------------------------

@pytest.mark.parametrize("analyse", [True, False])
def test_table_rows_equal_single_designs_with_t_filter(analyse):
    A, B = PAPER[:2]
    spec = GpcSpec(d_max=12, reference_alpha=0.3, t_filter=T_2)
    rows = design_table(A, B, spec, T_S, analyse=analyse)
    assert [r.d for r in rows] == list(range(13))
    for row in rows:
        single = design_delay(A, B, row.d, 3, 1, 3, 1e-4, 0.3, T_s=T_S, analyse=analyse,
                              t_filter=T_2)
        assert all(bits(getattr(row, f)) == bits(getattr(single, f)) for f in FIELDS)
        assert row.t_filter == T_2 and all(type(v) is float for v in row.t_filter)
        assert all(type(v) is float for v in row.R + row.S + row.T)
    sub = design_table(A, B, dataclasses.replace(spec, d_min=5, d_max=7), T_S, analyse=analyse)
    assert sub == rows[5:8]
    with pytest.raises(dataclasses.FrozenInstanceError):
        rows[0].t_filter = (1.0,)  # type: ignore[misc]


def test_design_json_has_t_filter_and_horizon_rule():
    cfg = dataclasses.replace(CFG, gpc=dataclasses.replace(CFG.gpc, t_filter=T_1))
    d = build_design(cfg)
    assert d.t_filter == T_1 and d.horizon_rule == "paper"
    assert all(r.t_filter == T_1 for r in d.delays)
    data = design_to_dict(d)
    keys = list(data)
    assert keys[keys.index("reference_alpha") + 1] == "t_filter"
    assert data["t_filter"] == [1.0, -0.8]
    assert data["horizons"]["horizon_rule"] == "paper"
    assert json.loads(design_to_json(d))["t_filter"] == [1.0, -0.8]
    # R and S grow to cover T; S(1) = T holds for every row.
    for row in data["delays"]:
        assert len(row["R"]) == row["d"] + 2 and len(row["S"]) == 3
        assert sum(row["S"]) == pytest.approx(row["T"][0], rel=1e-12)
    default = design_to_dict(build_design(CFG))
    assert default["t_filter"] == [1.0] and default["horizons"]["horizon_rule"] == "paper"
    assert [r["R"] for r in default["delays"]] == [list(r.R) for r in design_table(
        CFG.model.A, CFG.model.B, CFG.gpc, CFG.T)]
