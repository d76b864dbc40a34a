"""Tests for codegen.model.simulator and its kernels, tables and reference: agreement with Radau, batches, chatter."""

import numpy as np
import pytest
import scipy.signal

from codegen.base.config import PlantParams
from codegen.model.plant import I_I, I_PR, I_X, N_STATES, Phase, PlantModel
from codegen.model.simulator import DEFAULT_N_SUB, SimulationResult, Simulator
from codegen.model.simulator_reference import reference_run
from codegen.model.simulator_tables import sub_step_tables

T = 1e-3
MODEL = PlantModel()
SIGNALS = ("x", "P_R", "P_L", "x_p", "Q_L", "i")
TOL = 1e-4


@pytest.fixture(scope="module")
def sim():
    return Simulator(MODEL, T)


def _rel_errors(res: SimulationResult, ref: SimulationResult) -> dict[str, float]:
    out = {}
    for name in SIGNALS:
        a, b = getattr(res, name), getattr(ref, name)
        out[name] = float(np.max(np.abs(a - b)) / (b.max() - b.min()))
    return out


def _prbs(bits: int, hold: int, lo: float, hi: float, lead: int = 10) -> np.ndarray:
    seq = scipy.signal.max_len_seq(bits)[0]
    return np.r_[np.full(lead, lo), np.repeat(np.where(seq, hi, lo), hold)]


@pytest.fixture(scope="module")
def step_case():
    # From a discharging equilibrium to a charging one.
    u = np.r_[np.full(10, 0.01), np.full(140, 0.06)]
    return u, reference_run(MODEL, T, u)


@pytest.fixture(scope="module")
def prbs_case():
    rng = MODEL.operating_range()
    lo, hi = 0.015, 0.045  # either side of the chatter band
    assert lo < rng.chatter_u[0] and hi > rng.chatter_u[1]
    u = _prbs(5, 6, lo, hi)
    return u, reference_run(MODEL, T, u)


@pytest.mark.slow
def test_voltage_step_matches_radau(sim, step_case):
    u, ref = step_case
    res = sim.run(u)
    assert res.phase[0] == Phase.DISCHARGING and res.phase[-1] == Phase.CHARGING
    assert ref.n_switches >= 1 and res.n_switches == ref.n_switches
    errs = _rel_errors(res, ref)
    assert max(errs.values()) <= TOL, errs


@pytest.mark.slow
def test_prbs_across_the_chatter_band_matches_radau(sim, prbs_case):
    u, ref = prbs_case
    res = sim.run(u)
    assert ref.n_switches >= 10
    assert res.n_switches == ref.n_switches
    errs = _rel_errors(res, ref)
    assert max(errs.values()) <= TOL, errs


@pytest.mark.slow
def test_held_current_input_matches_radau(sim):
    i_in = _prbs(4, 8, 0.075, 0.225)  # the currents of 0.015 V and 0.045 V
    res = sim.run(i_in, input_kind="current")
    ref = reference_run(MODEL, T, i_in, input_kind="current")
    # The solenoid equation is bypassed: the current is the one prescribed.
    np.testing.assert_array_equal(res.i[1:], i_in)
    assert ref.n_switches >= 4 and res.n_switches == ref.n_switches
    errs = _rel_errors(res, ref)
    errs.pop("i")
    assert max(errs.values()) <= TOL, errs


@pytest.mark.slow
def test_unequal_orifice_coefficients_match_radau():
    # K_C != K_D: the phases then differ in the P_R row of A as well.
    model = PlantModel(PlantParams(K_D=3 * PlantParams().K_C))
    u = np.r_[np.full(10, 0.01), np.full(50, 0.045), np.full(50, 0.015)]
    ref = reference_run(model, T, u)
    res = Simulator(model, T).run(u)
    assert ref.n_switches >= 4 and res.n_switches == ref.n_switches
    errs = _rel_errors(res, ref)
    assert max(errs.values()) <= TOL, errs


def test_batch_equals_single_runs_exactly(sim):
    u = np.stack([
        _prbs(4, 5, 0.015, 0.045)[:60],
        np.full(60, 0.028),  # chatter band
        np.linspace(0.0, 0.11, 60),
        np.r_[np.full(30, 0.08), np.full(30, 0.0)],
    ])
    batch = sim.run(u)
    assert batch.z.shape == (4, 61, N_STATES)
    assert batch.phase.shape == (4, 61) and batch.switches.shape == (4, 60)
    for k in range(u.shape[0]):
        single = sim.run(u[k])
        np.testing.assert_array_equal(batch.z[k], single.z)
        np.testing.assert_array_equal(batch.phase[k], single.phase)
        np.testing.assert_array_equal(batch.switches[k], single.switches)


def test_step_agrees_with_run(sim):
    u = _prbs(4, 5, 0.015, 0.045)
    res = sim.run(u)
    z = res.z[0].copy()
    for k, uk in enumerate(u):
        z = sim.step(z, uk)
        np.testing.assert_array_equal(z, res.z[k + 1])
    # A batch, in place.
    zb = np.stack([res.z[0], res.z[0]])
    for k, uk in enumerate(u):
        sim.step(zb, np.array([uk, uk]), out=zb)
    np.testing.assert_array_equal(zb[0], res.z[-1])
    np.testing.assert_array_equal(zb[1], res.z[-1])


def test_step_with_held_current_agrees_with_run(sim):
    i_in = np.r_[np.full(5, 0.1), np.full(20, 0.3)]
    res = sim.run(i_in, input_kind="current")
    z = res.z[0].copy()
    for ik in i_in:
        z = sim.step(z, ik, input_kind="current")
    np.testing.assert_array_equal(z, res.z[-1])


def test_chatter_band_input_finishes_and_stays_bounded(sim):
    rng = MODEL.operating_range()
    u0 = 0.5 * (rng.chatter_u[0] + rng.chatter_u[1])
    assert MODEL.equilibrium(u0) is None
    res = sim.run(np.full(3000, u0))
    assert np.all(np.isfinite(res.z))
    # The valve keeps crossing x = alpha, a bounded number of times per sample...
    late = res.switches[1000:]
    assert late.sum() > 100
    assert late.max() <= 4 * DEFAULT_N_SUB
    # ...about it, with the pressure between the equilibria on either side.
    a = MODEL.params.alpha
    assert np.all(np.abs(res.x[1000:] - a) < 0.2 * a)
    plo, phi = rng.chatter_P_R
    assert 0.5 * plo < res.P_R[1000:].min() and res.P_R[1000:].max() < 1.5 * phi


def test_default_initial_state_is_the_equilibrium(sim):
    res = sim.run(np.full(200, 0.08))
    z_eq = MODEL.equilibrium(0.08)
    np.testing.assert_array_equal(res.z[0], z_eq)
    drift = np.abs(res.z - z_eq).max(axis=0) / MODEL.state_scales
    assert drift.max() < 1e-10
    # In the chatter band there is none: zeros.
    np.testing.assert_array_equal(sim.run(np.full(2, 0.028)).z[0], np.zeros(N_STATES))


def test_result_accessors(sim):
    res = sim.run(np.full(5, 0.05))
    assert res.t.shape == (6,) and res.t[-1] == pytest.approx(5 * T)
    np.testing.assert_array_equal(res.x, res.z[:, I_X])
    np.testing.assert_array_equal(res.P_R, res.z[:, I_PR])
    np.testing.assert_array_equal(res.i, res.z[:, I_I])
    np.testing.assert_array_equal(res.Q_L, MODEL.params.K_3 * (res.P_R - res.P_L))
    assert res.x_p.shape == (6,)


def test_literal_reading_diverges_in_discharging(sim):
    sim_lit = Simulator(PlantParams(clutch_flow="literal"), T)
    z0 = np.zeros(N_STATES)
    z0[I_PR] = 1e3  # a small pressure in the main chamber, valve closed
    lit = sim_lit.run(np.zeros(100), z0=z0)
    ok = sim.run(np.zeros(100), z0=z0)
    # +239 s⁻¹ grows the disturbance until the valve opens; the default decays.
    assert np.abs(lit.P_R).max() > 100 * z0[I_PR]
    assert np.abs(ok.P_R[50:]).max() < 1e-2 * z0[I_PR]


def test_tables_are_consistent():
    # e^{A h} = (e^{A h/2})², and Γ0 = A⁻¹ (Φ − I) on the voltage and affine inputs.
    h, m = T / DEFAULT_N_SUB, 8
    PHI, G = sub_step_tables(MODEL, h, m)
    S = MODEL.state_scales
    for p in Phase:
        full = PHI[p, m] / S[:, None] * S[None, :]
        half = PHI[p, m // 2] / S[:, None] * S[None, :]
        np.testing.assert_allclose(full, half @ half, rtol=0, atol=1e-10 * np.abs(full).max())
        A = MODEL.A_matrix(p)
        for k, vec in ((0, MODEL.input_vector), (1, MODEL.affine(p))):
            lhs = A @ G[p, m, k]
            rhs = (PHI[p, m] - np.eye(N_STATES)) @ vec
            scale = np.abs(A) @ np.abs(G[p, m, k]) + np.abs(PHI[p, m]) @ np.abs(vec) + np.abs(vec)
            assert np.all(np.abs(lhs - rhs) <= 1e-12 * scale)


@pytest.mark.parametrize("bad", [np.zeros((2, 2, 2)), np.array([0.1, np.nan])])
def test_run_rejects_bad_input(sim, bad):
    with pytest.raises(ValueError):
        sim.run(bad)


def test_rejects_bad_arguments(sim):
    with pytest.raises(ValueError):
        sim.run(np.zeros(3), input_kind="amps")
    with pytest.raises(ValueError):
        sim.run(np.zeros((2, 3)), z0=np.zeros((3, N_STATES)))
    with pytest.raises(ValueError):
        sim.step(np.zeros(N_STATES), 0.0, out=np.zeros(N_STATES, dtype=np.float32))
    with pytest.raises(ValueError):
        sim.step(np.zeros(5), 0.0)
    with pytest.raises(ValueError):
        Simulator(MODEL, T=0.0)
    with pytest.raises(ValueError):
        Simulator(MODEL, T, n_sub=0)
    with pytest.raises(TypeError):
        Simulator("plant", T)
