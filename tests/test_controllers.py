"""Tests for codegen.law.gpc: the scheduling index rule, the RST step, PI and the Smith predictor."""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen.study.closedloop import ArxPlant, make_controllers, pi_tuning, run_closed_loop
from codegen.base.config import load_config
from codegen.law.gpc import (
    STATUS_DELAY_CLAMPED,
    STATUS_MEASUREMENT_MISSING,
    STATUS_NONFINITE_INPUT,
    STATUS_SATURATED,
    DelayWindow,
    GpcController,
)
from codegen.law.baselines import PiController, SmithPredictor
from codegen.design.rst_table import RstTable, round_half_up_ratio
from codegen.design.methods import design_method
from codegen.base.netspec import NetworkSpec
from codegen.network.links import realise

CFG = load_config(Path(__file__).resolve().parents[1] / "configs/dq250.toml")
A, B = CFG.model.A, CFG.model.B
TABLE = design_method(CFG, "gain_scheduled", check=False, analyse=False).table


def scheduled(tau_source="message", window=10, d_min=None, d_max=None, u_max=12.0):
    return GpcController(TABLE, u_min=0.0, u_max=u_max, scheduled=True, window=window,
                         tau_source=tau_source, d_min=d_min, d_max=d_max)


# --- the scheduling index rule ----------------------------------------------------

@given(st.integers(0, 10**6), st.integers(1, 10**4))
def test_round_half_up_ratio_is_floor_of_ratio_plus_a_half(num, den):
    assert round_half_up_ratio(num, den) == math.floor(Fraction(num, den) + Fraction(1, 2))


def test_halves_round_up():
    w = DelayWindow(4, 0, 12)
    for tau in (1, 1, 1, 2):  # 2·5/4 = 2.5
        w.push(tau)
    assert w.estimate() == (3, False)
    w = DelayWindow(10, 0, 12)
    for tau in (0, 1):  # 2·1/2 = 1 exactly
        w.push(tau)
    assert w.estimate() == (1, False)


def test_before_any_tau_the_estimate_is_the_largest_delay():
    assert DelayWindow(10, 0, 12).estimate() == (12, False)
    assert DelayWindow(3, 2, 7).estimate() == (7, False)


def test_estimate_is_clamped_to_the_table_and_says_so():
    w = DelayWindow(2, 4, 9)
    w.push(0)
    assert w.estimate() == (4, True)
    for _ in range(2):
        w.push(6)
    assert w.estimate() == (9, True)


def test_only_the_last_n_values_count():
    w = DelayWindow(10, 0, 12)
    for _ in range(10):
        w.push(6)
    assert w.estimate() == (12, False)
    for _ in range(10):
        w.push(0)
    assert w.estimate() == (0, False)


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 12), st.integers(0, 5), st.integers(0, 8),
       st.lists(st.integers(0, 30), min_size=1, max_size=60))
def test_window_estimate_is_twice_the_rounded_mean_of_the_last_n(n, d_min, span, taus):
    d_max = d_min + span
    w = DelayWindow(n, d_min, d_max)
    for i, tau in enumerate(taus):
        w.push(tau)
        last = taus[max(0, i + 1 - n): i + 1]
        raw = math.floor(2 * Fraction(sum(last), len(last)) + Fraction(1, 2))
        assert w.estimate() == (min(max(raw, d_min), d_max), not d_min <= raw <= d_max)


def test_window_size_is_checked():
    with pytest.raises(ValueError, match="window N"):
        DelayWindow(0, 0, 12)


def test_scheduled_row_follows_the_window_and_status_bits():
    c = scheduled()
    c.reset()
    c.step(0.0, 0, False, 0.0)  # nothing received yet: assume the worst delay
    assert c.active_delay == 12 and c.status == STATUS_MEASUREMENT_MISSING
    c.step(0.0, 3, True, 0.0)
    assert c.active_delay == 6 and c.status == 0
    c.step(0.0, 4, True, 0.0)  # 2·7/2 = 7
    assert c.active_delay == 7
    c2 = scheduled(d_min=2, d_max=12)
    c2.reset()
    c2.step(0.0, 0, True, 0.0)
    assert c2.active_delay == 2 and c2.status & STATUS_DELAY_CLAMPED


def test_message_rule_pushes_received_frames_and_age_rule_every_tick_after_the_first():
    # (τ, new) per tick: nothing for two ticks, a frame of delay 2, two ticks
    # of ageing, then a frame of delay 1.
    ticks = [(0, False), (0, False), (2, True), (3, False), (4, False), (1, True)]
    expected = {"message": [12, 12, 4, 4, 4, 3],  # means of [2], [2, 1]: 2·1.5 = 3
                "age": [12, 12, 4, 5, 6, 5]}      # means of [2], [2,3], [2,3,4], [2,3,4,1]
    for rule, rows in expected.items():
        c = scheduled(tau_source=rule)
        c.reset()
        got = []
        for tau, new in ticks:
            c.step(0.0, tau, new, 0.0)
            got.append(c.active_delay)
        assert got == rows, rule


def test_age_rule_ignores_the_ticks_before_any_frame():
    c = scheduled(tau_source="age")
    c.reset()
    for _ in range(5):
        c.step(0.0, 0, False, 0.0)
    assert c.window.count == 0 and c.active_delay == 12


def test_bad_tau_source_and_gapped_table_are_refused():
    with pytest.raises(ValueError, match="tau_source"):
        scheduled(tau_source="mean")
    gapped = RstTable(d=(0, 2), R=TABLE.R[:2], S=TABLE.S[:2], T=TABLE.T[:2])
    with pytest.raises(ValueError, match="consecutive"):
        GpcController(gapped, u_min=0.0, u_max=1.0, scheduled=True)


# --- the RST step ---------------------------------------------------------------------

def test_rst_step_matches_the_law_written_out():
    c = scheduled()
    c.reset(u0=0.5, y0=0.001)
    u = c.step(0.002, 1, True, 0.01)
    row = c.active_delay  # 2
    S, T = TABLE.S[row], TABLE.T[row]
    acc = T * 0.01 - S[0] * 0.002 - S[1] * 0.001 - S[2] * 0.001  # Δu history is zero
    assert row == 2 and u == 0.5 + acc


def test_saturation_and_anti_windup_keep_the_applied_increment():
    c = scheduled(u_max=1.0)
    c.reset()
    u = c.step(0.0, 0, True, 1.0)  # far away setpoint: clamps
    assert u == 1.0 and c.status & STATUS_SATURATED
    assert c.duh[0] == 1.0  # the history holds what was applied, not the unclamped move
    u2 = c.step(0.0, 0, True, 1.0)
    assert u2 == 1.0 and c.duh[0] == 0.0
    # The setpoint drops below the output: the law leaves the upper limit at once.
    u3 = c.step(0.02, 0, True, 0.0)
    assert u3 < 1.0 and c.duh[0] == u3 - 1.0


def test_nonfinite_measurement_reuses_the_previous_one():
    a, b = scheduled(), scheduled()
    a.reset()
    b.reset()
    a.step(0.001, 1, True, 0.01)
    b.step(0.001, 1, True, 0.01)
    ua = a.step(float("nan"), 1, True, 0.01)
    ub = b.step(0.001, 1, True, 0.01)
    assert ua == ub and a.status & STATUS_NONFINITE_INPUT
    with pytest.raises(ValueError, match="tau"):
        a.step(0.0, -1, True, 0.0)


def test_float32_controller_rounds_every_coefficient_once():
    c = GpcController(TABLE, u_min=0.0, u_max=12.0, scheduled=True, dtype=np.float32)
    c.reset()
    u = c.step(0.0, 0, True, 0.01)
    assert isinstance(u, np.float32)
    assert c.T[0] == np.float32(TABLE.T[0])


# --- PI -----------------------------------------------------------------------------

def test_pi_tuning_is_lambda_tuning_on_the_slowest_pole():
    kp, ki = pi_tuning(A, B, 1e-3)
    tau = -1e-3 / math.log(max(abs(np.roots(A))))
    K = sum(B) / sum(A)
    assert kp == pytest.approx(1.0 / K) and ki == pytest.approx(kp / tau)
    kp2, ki2 = pi_tuning(A, B, 1e-3, tau_cl_factor=2.0)
    assert kp2 == pytest.approx(kp / 2) and ki2 == pytest.approx(ki / 2)
    assert pi_tuning(A, B, 1e-3, kp=3.0, ti=0.5) == (3.0, 6.0)


def test_pi_velocity_form_equals_the_positional_form_without_saturation():
    kp, ki, T = 2.0, 30.0, 1e-3
    pi = PiController(kp, ki, T, u_min=-1e9, u_max=1e9)
    pi.reset(u0=0.3)
    rng = np.random.default_rng(4)
    errors = rng.normal(size=200)
    total = 0.0
    for e in errors:
        total += e
        u = pi.control(-e, 0.0)  # e = r - y
        assert u == pytest.approx(0.3 + kp * e + ki * T * total, rel=1e-9, abs=1e-9)


def test_pi_anti_windup_leaves_the_limit_as_soon_as_the_error_turns():
    pi = PiController(0.01, 1.0, 1e-3, u_min=0.0, u_max=1.0)
    pi.reset()
    for _ in range(500):  # a positional PI would have integrated 5 V here
        u = pi.control(0.0, 10.0)
    assert u == 1.0
    u = pi.control(10.5, 10.0)  # a small negative error
    assert u == 1.0 + 0.01 * (-0.5 - 10.0) + 1e-3 * -0.5
    assert 0.0 < u < 1.0


# --- Smith --------------------------------------------------------------------------

def test_smith_on_its_own_model_with_symmetric_delay_equals_the_delay_free_pi():
    # Exact model, τ_sc = τ_ca = 3: the measured round trip 2·τ_sc is the true
    # one, the prediction cancels the delay, and the sent voltage is the one
    # the delay-free PI sends (up to rounding in y + ŷ(k) − ŷ(k − d)).
    ctrls = make_controllers(CFG)
    net = realise(NetworkSpec(distribution="constant", sc_delay=(0, 3), ca_delay=(0, 3)), 300)
    zero = realise(NetworkSpec(distribution="constant", sc_delay=(0, 0), ca_delay=(0, 0)), 300)
    r = np.full(300, 0.01)
    plant = ArxPlant(A, B)
    smith = run_closed_loop(plant, ctrls["smith"], net, r, 0.0, 0.0)
    pi = run_closed_loop(plant, ctrls["pi_no_delay"], zero, r, 0.0, 0.0)
    np.testing.assert_allclose(smith.u, pi.u, rtol=0, atol=1e-9 * np.max(np.abs(pi.u)))
    # …and the output is the delay-free one, late by the actuator delay.
    np.testing.assert_allclose(smith.y[3:], pi.y[:-3], rtol=0, atol=1e-9 * 0.01)
    # The plain PI on the same network is clearly worse.
    pid = run_closed_loop(plant, ctrls["pi"], net, r, 0.0, 0.0)
    assert np.max(pid.y) > np.max(smith.y) + 1e-3


def test_smith_model_delay_follows_the_measured_round_trip():
    ctrls = make_controllers(CFG)
    smith = ctrls["smith"]
    assert isinstance(smith, SmithPredictor)
    smith.reset()
    smith.step(0.0, 2, True, 0.0)
    assert smith.window.estimate() == (4, False)
