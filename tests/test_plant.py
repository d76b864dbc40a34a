"""Tests for codegen.model.plant: structure, stability, oil balance, equilibria, operating range."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen.base.config import PlantParams
from codegen.model.plant import (
    I_I,
    I_PC,
    I_PD,
    I_PL,
    I_PR,
    I_V,
    I_X,
    I_XP,
    N_STATES,
    STATE_NAMES,
    Phase,
    PlantError,
    PlantModel,
)

MODEL = PlantModel()
LITERAL = PlantModel(PlantParams(clutch_flow="literal"))
P = MODEL.params


def _terms_scale(model, z, u, phase):
    """Magnitude of the individual terms of dz/dt (what 'zero' is relative to)."""
    A = model.A_matrix(phase)
    F = model.magnetic_force(z[I_I], z[I_X])
    return (np.abs(A) @ np.abs(z) + np.abs(model.affine(phase)) + np.abs(model.input_vector * u)
            + np.abs(model.force_vector * F))


def test_state_names_and_structure():
    assert MODEL.state_names == STATE_NAMES == ("i", "x", "v", "P_C", "P_D", "P_R", "P_L", "x_p", "v_p")
    assert N_STATES == 9
    for ph in Phase:
        assert MODEL.A_matrix(ph).shape == (9, 9)
        assert not MODEL.A_matrix(ph).flags.writeable
    assert MODEL.input_vector[I_I] == 1 / P.L and np.count_nonzero(MODEL.input_vector) == 1
    assert MODEL.force_vector[I_V] == 1 / P.M_v and np.count_nonzero(MODEL.force_vector) == 1
    assert MODEL.affine(Phase.CHARGING)[I_PR] == pytest.approx(P.beta_e / P.V_t * P.K_C * P.P_S)
    assert MODEL.affine(Phase.DISCHARGING)[I_PR] == pytest.approx(P.beta_e / P.V_t * P.K_D * P.P_T)


def test_phase_threshold_on_plunger_displacement():
    assert MODEL.phase_of(P.alpha) == Phase.DISCHARGING
    assert MODEL.phase_of(np.nextafter(P.alpha, 1.0)) == Phase.CHARGING
    assert MODEL.phase_of(-1e-3) == Phase.DISCHARGING


def test_both_phases_stable_with_default_convention():
    expected = np.array([-5.42e7, -1.17e7, -8.67e5, -9.06e3, -305, -305, -108.5, -20, -16.8])
    for ph in Phase:
        lam = MODEL.eigenvalues(ph)
        assert lam.real.max() < 0
        np.testing.assert_allclose(np.sort(lam.real), np.sort(expected), rtol=3e-3)
        assert np.max(np.abs(lam.imag)) == pytest.approx(851, rel=1e-2)


def test_literal_reading_is_unstable_in_discharging():
    lam = LITERAL.eigenvalues(Phase.DISCHARGING)
    worst = lam[np.argmax(lam.real)]
    assert worst.real == pytest.approx(239, rel=1e-2)
    assert abs(worst.imag) == pytest.approx(814, rel=1e-2)
    # Only eq. (6) is read differently: charging is the default model.
    assert LITERAL.eigenvalues(Phase.CHARGING).real.max() < 0
    np.testing.assert_array_equal(LITERAL.A_matrix(Phase.CHARGING), MODEL.A_matrix(Phase.CHARGING))


def test_K_C_different_from_K_D_gives_one_matrix_per_phase():
    model = PlantModel(dataclasses.replace(P, K_D=2 * P.K_C))
    diff = model.A_matrix(Phase.CHARGING) - model.A_matrix(Phase.DISCHARGING)
    assert np.count_nonzero(diff) == 1 and diff[I_PR, I_PR] == pytest.approx(P.beta_e / P.V_t * P.K_C)


def test_bad_clutch_flow_is_a_plant_error():
    with pytest.raises(PlantError):
        PlantModel(PlantParams(clutch_flow="sideways"))
    assert issubclass(PlantError, ValueError)


def _grad_stored_oil(model):
    """stored_oil is linear: its gradient, by evaluating unit states."""
    base = model.stored_oil(np.zeros(N_STATES))
    return np.array([model.stored_oil(np.eye(N_STATES)[k]) - base for k in range(N_STATES)])


state_strategy = st.lists(st.floats(-2.0, 2.0, allow_nan=False), min_size=N_STATES + 1,
                          max_size=N_STATES + 1)


@settings(max_examples=200, deadline=None)
@given(state_strategy, st.sampled_from(list(Phase)))
def test_oil_conservation_identity(vals, phase):
    # Random states at the nominal scales, the phase imposed (an identity of
    # each phase's equations, so x need not match it).
    z = np.array(vals[:N_STATES]) * MODEL.state_scales
    u = vals[N_STATES] * 0.1
    w = _grad_stored_oil(MODEL)
    f = MODEL.derivative_in_phase(z, u, phase)
    lhs = w @ f
    rhs = MODEL.external_flow(z, phase)
    scale = np.abs(w) @ _terms_scale(MODEL, z, u, phase) + 1e-30
    assert abs(lhs - rhs) <= 1e-12 * scale


@settings(max_examples=50, deadline=None)
@given(state_strategy)
def test_literal_reading_creates_twice_the_clutch_flow(vals):
    z = np.array(vals[:N_STATES]) * LITERAL.state_scales
    w = _grad_stored_oil(LITERAL)
    for phase, extra in ((Phase.CHARGING, 0.0), (Phase.DISCHARGING, 2.0)):
        f = LITERAL.derivative_in_phase(z, 0.05, phase)
        residual = w @ f - LITERAL.external_flow(z, phase)
        scale = np.abs(w) @ _terms_scale(LITERAL, z, 0.05, phase) + 1e-30
        assert abs(residual - extra * LITERAL.clutch_flow(z)) <= 1e-12 * scale


def test_stored_oil_definition():
    z = np.arange(1.0, 10.0) * MODEL.state_scales
    V_C, V_D, V_t = P.effective_volumes()
    b = P.beta_e
    expect = (V_t / b * z[I_PR] + V_C / b * z[I_PC] - P.C * z[I_X] + V_D / b * z[I_PD] + P.D * z[I_X]
              + P.V_L / b * z[I_PL] + P.A_t * z[I_XP])
    assert MODEL.stored_oil(z) == pytest.approx(expect, rel=1e-14)


def test_phase_switch_does_not_make_the_state_jump():
    # The model has no reset map: across x = alpha only dP_R/dt changes, by
    # the main-orifice flow (supply in charging, tank in discharging).
    z = MODEL.equilibrium(0.05)
    z[I_X] = P.alpha
    d_dis = MODEL.derivative_in_phase(z, 0.05, Phase.DISCHARGING)
    d_chg = MODEL.derivative_in_phase(z, 0.05, Phase.CHARGING)
    jump = d_chg - d_dis
    assert np.count_nonzero(jump) == 1
    expect = P.beta_e / P.V_t * (P.K_C * (P.P_S - z[I_PR]) + P.K_D * (z[I_PR] - P.P_T))
    assert jump[I_PR] == pytest.approx(expect, rel=1e-12)
    # The derivative picks the phase from x and is finite on both sides.
    below = z.copy()
    above = z.copy()
    above[I_X] = np.nextafter(P.alpha, 1.0)
    np.testing.assert_array_equal(MODEL.derivative(below, 0.05), d_dis)
    assert np.all(np.isfinite(MODEL.derivative(above, 0.05)))
    assert MODEL.stored_oil(above) == pytest.approx(MODEL.stored_oil(below), rel=1e-12)


def test_derivative_batches_over_states():
    zs = np.stack([MODEL.equilibrium(u) for u in (0.01, 0.05, 0.08)])
    zs[:, I_V] = [1e-3, -2e-3, 3e-3]
    d = MODEL.derivative(zs, 0.04)
    for k in range(3):
        # Same terms, summed by BLAS in another order for a batch.
        scale = _terms_scale(MODEL, zs[k], 0.04, MODEL.phase_of(zs[k, I_X]))
        assert np.all(np.abs(d[k] - MODEL.derivative(zs[k], 0.04)) <= 1e-14 * scale)


def test_jacobian_matches_finite_differences():
    z = MODEL.equilibrium(0.08)
    z[I_V] = 1e-3
    J = MODEL.jacobian(z, Phase.CHARGING)
    S = MODEL.state_scales
    for k in (I_I, I_X):
        dz = np.zeros(N_STATES)
        dz[k] = 1e-6 * S[k]
        up = MODEL.derivative_in_phase(z + dz, 0.08, Phase.CHARGING)
        down = MODEL.derivative_in_phase(z - dz, 0.08, Phase.CHARGING)
        fd = (up - down) / (2 * dz[k])
        np.testing.assert_allclose(J[I_V, k], fd[I_V], rtol=1e-6)


def test_omega_warnings_list_omega_1_and_omega_3():
    msgs = P.omega_warnings()
    assert len(msgs) == 2
    assert "omega_1" in msgs[0] and "omega_3" in msgs[1]
    assert not any("omega_2" in m for m in msgs)


def test_listed_omegas_rescale_volumes():
    listed = PlantModel(PlantParams(omega_source="listed"))
    V_C, V_D, V_t = listed.params.effective_volumes()
    assert P.beta_e * P.K_1 / V_C == pytest.approx(P.omega_1)
    assert P.beta_e * P.K_ce / V_t == pytest.approx(P.omega_3)
    assert listed.A_matrix(1)[I_PC, I_PC] == pytest.approx(-P.omega_1)


@pytest.mark.parametrize("u", [0.0, 0.005, 0.02, 0.025, 0.035, 0.05, 0.08, 0.11, 0.114])
def test_equilibrium_is_steady(u):
    z = MODEL.equilibrium(u)
    assert z is not None
    ph = MODEL.phase_of(z[I_X])
    f = MODEL.derivative(z, u)
    assert np.all(np.abs(f) <= 1e-11 * _terms_scale(MODEL, z, u, ph) + 1e-300)
    # The closed forms of the steady state.
    assert z[I_PC] == z[I_PD] == z[I_PR] == z[I_PL]
    assert z[I_I] == pytest.approx(u / P.R)
    F = MODEL.magnetic_force(z[I_I], z[I_X])
    assert F == pytest.approx(P.K_e * z[I_X] + (P.C - P.D) * z[I_PR], rel=1e-9, abs=1e-12)
    if ph == Phase.CHARGING:
        assert z[I_X] == pytest.approx((P.K_ce * z[I_PR] - P.K_C * P.P_S) / P.K_q, rel=1e-9)
    else:
        x_dis = ((P.K_D + P.K_l) * z[I_PR] - P.K_D * P.P_T) / P.K_q
        assert z[I_X] == pytest.approx(x_dis, rel=1e-9, abs=1e-20)


def test_equilibrium_at_zero_voltage_is_the_empty_clutch():
    np.testing.assert_array_equal(MODEL.equilibrium(0.0), np.zeros(N_STATES))


def test_equilibrium_for_a_held_current():
    np.testing.assert_allclose(MODEL.equilibrium(0.3, input_kind="current"), MODEL.equilibrium(0.3 * P.R),
                               rtol=1e-12)
    with pytest.raises(ValueError):
        MODEL.equilibrium(0.3, input_kind="amps")


def test_operating_range_and_chatter_band():
    rng = MODEL.operating_range()
    assert rng.u_min == pytest.approx(0.0, abs=1e-12)
    assert rng.u_max == pytest.approx(0.1142, rel=1e-3)
    assert (rng.P_R_min, rng.P_R_max) == (P.P_T, P.P_S)
    lo, hi = rng.chatter_u
    assert 0.0250 < lo < hi < 0.0325
    assert lo == pytest.approx(0.02505, rel=1e-3) and hi == pytest.approx(0.03240, rel=1e-3)
    plo, phi = rng.chatter_P_R
    assert P.P_T < plo < phi < P.P_S
    # The ends of the range hold P_T and P_S.
    assert MODEL.equilibrium(rng.u_max)[I_PR] == pytest.approx(P.P_S, rel=1e-9)
    # No equilibrium inside the chatter band; one on either side of it.
    for u in np.linspace(lo, hi, 7)[1:-1]:
        assert MODEL.equilibrium(u) is None
    z_lo = MODEL.equilibrium(lo * (1 - 1e-6))
    z_hi = MODEL.equilibrium(hi * (1 + 1e-6))
    assert MODEL.phase_of(z_lo[I_X]) == Phase.DISCHARGING
    assert MODEL.phase_of(z_hi[I_X]) == Phase.CHARGING
    assert z_lo[I_PR] == pytest.approx(plo, rel=1e-4) and z_hi[I_PR] == pytest.approx(phi, rel=1e-4)
    # Forcing a phase: the inconsistent one has no equilibrium.
    assert MODEL.equilibrium(0.08, phase=Phase.DISCHARGING) is None
    assert MODEL.equilibrium(0.08, phase=Phase.CHARGING) is not None


def test_operating_range_needs_pressure_feedback():
    with pytest.raises(PlantError):
        PlantModel(dataclasses.replace(P, C=P.D / 2)).operating_range()
