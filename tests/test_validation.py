"""Tests for codegen.study.campaign.validation and codegen.study.campaign.spread: scenarios, the plant spread, stability and the batched runs."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from tools import paper_identified

from codegen.study.closedloop import PhysicalPlant, make_controllers, run_closed_loop
from codegen.study.batch_loop import run_links, stack_links
from codegen.study.compare import CompareError, make_scenario
from codegen.base.config import PlantParams, SpreadSpec, load_config
from codegen.network.links import realise
from codegen.model.plant import I_PC, I_PD, I_PL, I_PR, I_XP, PlantModel
from codegen.model.simulator import Simulator
from codegen.study.campaign.spread import SpreadError, spread_base, spread_plants
from codegen.study.campaign.validation import check_validation, validate, validation_csv, validation_scenarios

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "configs/dq250.toml")
IDENT = paper_identified(ROOT / "configs/dq250_identified.toml")


def tiny(cfg=CFG, *, percent=20.0, parameters=("K",), spread_runs=2, runs=2, duration=0.05, error_time=0.02,
         **spread):
    """Few runs, 50-sample scenarios, one step size, one spread parameter."""
    return dataclasses.replace(
        cfg,
        compare=dataclasses.replace(cfg.compare, steps=(0.01,), scenario_duration=duration, runs=runs),
        spread=dataclasses.replace(cfg.spread, parameters=parameters, percent=percent, runs=spread_runs, **spread),
        requirements=dataclasses.replace(cfg.requirements, error_time=error_time))


def bits_equal(a, b) -> bool:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


# --- the plant spread ------------------------------------------------------------------

def test_one_at_a_time_then_corners_in_a_fixed_order():
    spec = SpreadSpec(parameters=("K_q", "beta_e"), percent=20.0)
    got = spread_plants(PlantParams(), spec)
    labels = [label for label, _ in got]
    assert labels == ["K_q-20%", "K_q+20%", "beta_e-20%", "beta_e+20%",
                      "corner K_q- beta_e-", "corner K_q- beta_e+", "corner K_q+ beta_e-", "corner K_q+ beta_e+"]
    p = dict(got)
    nominal = PlantParams()
    assert p["K_q-20%"].K_q == nominal.K_q * 0.8 and p["K_q-20%"].beta_e == nominal.beta_e
    assert p["corner K_q+ beta_e-"].K_q == nominal.K_q * 1.2 and p["corner K_q+ beta_e-"].beta_e == nominal.beta_e * 0.8
    assert len(set(p.values())) == len(p)
    assert spread_plants(PlantParams(), spec) == got  # deterministic


@pytest.mark.parametrize("n", [1, 2, 3])
def test_corners_count_two_to_the_n(n):
    names = ("K_q", "K", "A_t")[:n]
    corners = spread_plants(PlantParams(), SpreadSpec(parameters=names, one_at_a_time=False))
    assert len(corners) == 2 ** n and all(label.startswith("corner ") for label, _ in corners)
    both = spread_plants(PlantParams(), SpreadSpec(parameters=names))
    # For one parameter the corners are the one-at-a-time plants: kept once.
    assert len(both) == (2 if n == 1 else 2 * n + 2 ** n)


def test_no_family_or_no_parameter_gives_no_plant():
    assert spread_plants(PlantParams(), SpreadSpec(one_at_a_time=False, corners=False)) == []
    assert spread_plants(PlantParams(), SpreadSpec(parameters=())) == []


def test_zero_percent_is_the_nominal_plant_once():
    got = spread_plants(PlantParams(), SpreadSpec(percent=0.0))
    assert len(got) == 1 and got[0][1] == spread_base(PlantParams())


@pytest.mark.parametrize("name", ["w", "omega_1", "omega_3", "nope", "omega_source"])
def test_parameters_that_cannot_be_spread_are_refused(name):
    with pytest.raises(SpreadError, match=rf"^compare.spread.parameters: '{name}'"):
        spread_plants(PlantParams(), SpreadSpec(parameters=(name,)))


def test_beta_e_scales_every_chamber_stiffness_also_with_listed_omegas():
    listed = PlantParams(omega_source="listed")
    base = spread_base(listed)
    assert base.omega_source == "derived" and base.effective_volumes() == listed.effective_volumes()
    for ph in (0, 1):  # the nominal plant the spread scales is the same model, bit for bit
        assert bits_equal(PlantModel(base).A_matrix(ph), PlantModel(listed).A_matrix(ph))
    high = dict(spread_plants(listed, SpreadSpec(parameters=("beta_e",), corners=False)))["beta_e+20%"]
    A0, A1 = PlantModel(listed).A_matrix(1), PlantModel(high).A_matrix(1)
    for row in (I_PC, I_PD, I_PR, I_PL):  # the four oil chambers
        nz = A0[row] != 0
        assert np.allclose(A1[row][nz] / A0[row][nz], 1.2, rtol=1e-14, atol=0), row
    assert np.array_equal(A1[I_XP], A0[I_XP])
    # Scaling beta_e alone on the listed plant would miss the three chambers whose volume follows ω.
    naive = PlantModel(dataclasses.replace(listed, beta_e=listed.beta_e * 1.2)).A_matrix(1)
    assert np.allclose(naive[I_PC], A0[I_PC], rtol=1e-12, atol=0)
    assert np.allclose(naive[I_PR], A0[I_PR], rtol=1e-12, atol=0)


# --- scenarios ------------------------------------------------------------------------

def test_validation_scenarios():
    cfg = dataclasses.replace(CFG, compare=dataclasses.replace(CFG.compare, steps=(0.01, 0.05),
                                                               scenario_duration=0.2))
    scen = validation_scenarios(cfg)
    assert [s.name for s in scen] == ["step_up_0.01", "step_down_0.01", "step_up_0.05", "step_down_0.05",
                                      "ramp_0.01", "sequence_0.01"]
    built = [s.build(cfg.T, 0.4) for s in scen]
    assert [b.n for b in built] == [200] * 5 + [800]
    assert np.all(built[1].r == 0.4 - 0.01) and built[4].r[-1] == 0.4 + 0.01


def test_error_time_after_the_end_of_a_scenario_is_an_error():
    check_validation(tiny())
    with pytest.raises(CompareError, match=r"requirements.error_time: 0.04 s .* scenario ramp_0.01"):
        check_validation(tiny(error_time=0.04))  # the ramp completes at 16 ms of 50
    check_validation(tiny(error_time=math.inf))  # not checked: nothing to fit
    with pytest.raises(CompareError, match="sampling.T"):
        check_validation(tiny(), dataclasses.replace(IDENT, T=2e-3))
    with pytest.raises(SpreadError):
        check_validation(tiny(parameters=("w",)), IDENT)


# --- the batch with one setpoint per run ----------------------------------------------

def test_per_run_setpoints_equal_scalar_runs_bit_for_bit():
    sim = Simulator(PlantModel(CFG.plant), CFG.T)
    u0 = IDENT.model.u0
    y0 = float(sim.initial_state(u0)[I_XP])
    scen = [make_scenario("step", s, 0.03, CFG.T, y0) for s in (0.01, -0.02)] + \
        [make_scenario("ramp", 0.01, 0.03, CFG.T, y0)]
    nets = [realise(CFG.network, 30, seed=s) for s in (4, 5)]
    cols = [(j, i) for j in range(3) for i in range(2)]
    r2 = np.stack([scen[j].r for j, _ in cols], axis=1)
    ctrls = make_controllers(IDENT)
    for name in ("pi", "smith", "gpc_scheduled"):
        res = run_links(PhysicalPlant(sim, u0).batch(len(cols)), ctrls[name], stack_links([nets[i] for _, i in cols]),
                        r2, u0, y0)
        for c, (j, i) in enumerate(cols):
            ref = run_closed_loop(PhysicalPlant(sim, u0), ctrls[name], nets[i], scen[j].r, u0, y0)
            assert bits_equal(res.y[c], ref.y) and bits_equal(res.u[c], ref.u), (name, j, i)
            assert bits_equal(res.r[c], scen[j].r)


# --- the validation runs ------------------------------------------------------------------

@pytest.fixture(scope="module")
def zero_spread():
    return validate(tiny(percent=0.0), IDENT)


def test_a_zero_percent_spread_reproduces_the_nominal_metrics_bit_for_bit(zero_spread):
    val = zero_spread
    assert val.spread_labels == ("K-0%",) and val.spread_seeds == val.seeds
    assert val.spread_controllers == ("pi", "smith", "gpc_scheduled") and val.configured == "gpc_scheduled"
    for name in val.spread_controllers:
        nom, spr = val.nominal[name], val.spread[name][0]
        assert spr.y0 == nom.y0
        for a, b in zip(nom.scenarios, spr.scenarios):
            for f in ("rise_time_s", "overshoot_pct", "settling_time_s", "error_pct", "saturated_pct"):
                assert bits_equal(getattr(a, f), getattr(b, f)), (name, a.scenario.name, f)
            assert np.array_equal(a.stable, b.stable)


def test_nominal_runs_cover_every_controller_scenario_and_seed(zero_spread):
    val = zero_spread
    assert val.controllers == tuple(make_controllers(IDENT)) and val.plant_kind == "physical"
    pr = val.nominal["pi"]
    assert [s.scenario.name for s in pr.scenarios] == ["step_up_0.01", "step_down_0.01", "ramp_0.01",
                                                       "sequence_0.01"]
    seq = pr.scenarios[-1]
    assert seq.rise_time_s.shape == (2, 4) and seq.saturated_pct.shape == (2,)
    assert seq.delta == pytest.approx((0.01, 0.01, -0.01, -0.01))
    ramp = pr.scenarios[2]
    assert ramp.change_at == (16,)  # r reaches its final value at the last sample of the first third
    # The error 20 ms after the change, by hand from the example signals (first seed of step_up_0.01).
    ex = val.example["pi"]
    step = pr.scenarios[0]
    assert step.error_pct[0, 0] == pytest.approx(100 * abs(ex.r[0, 20] - ex.y[0, 20]) / 0.01, rel=1e-9)
    # Seeds differ, so the delayed loops differ.
    assert step.error_pct[0, 0] != step.error_pct[1, 0]
    assert np.all(np.isnan(step.rise_time_s))  # PI has not reached 90 % after 50 ms
    assert all(p.stable for p in val.nominal.values())
    text = validation_csv(val)
    lines = text.splitlines()
    assert lines[0].startswith("plant,controller,scenario,segment,setpoint_change_m,runs,")
    # 6 controllers × (3 + 4 segments) nominal, 3 × 7 on the one spread plant.
    assert len(lines) == 1 + 6 * 7 + 3 * 7
    assert validation_csv(validate(tiny(percent=0.0), IDENT)) == text  # deterministic


def test_an_absurd_gain_is_reported_unstable_on_every_plant():
    wild = dataclasses.replace(IDENT, pi=dataclasses.replace(IDENT.pi, kp=1e4, ti=1e-3))
    val = validate(tiny(), wild)
    assert len(val.spread_labels) == 2  # K-20%, K+20%
    for name in ("pi", "smith"):
        plants = [val.nominal[name], *val.spread[name]]
        assert not any(p.stable for p in plants), name
        assert all(p.unstable_runs == 2 * 4 for p in plants)  # every seed of every scenario
    worst = max(float(np.max(s.saturated_pct)) for s in val.nominal["pi"].scenarios)
    assert worst > 50
    # The GPC is not affected by the PI's gain.
    assert val.nominal["gpc_scheduled"].stable and all(p.stable for p in val.spread["gpc_scheduled"])


def test_without_a_physical_plant_the_arx_model_runs_without_spread():
    val = validate(tiny(), None, runs=1)
    assert val.plant_kind == "arx" and val.spread_labels == () and val.spread_controllers == ()
    pr = val.nominal["gpc_scheduled"]
    assert pr.y0 == CFG.model.y0
    up, down, ramp, seq = pr.scenarios
    assert up.stable.all() and ramp.stable.all() and seq.stable.all()
    # The paper's model starts at u0 = 0 = u_min: a step down is out of reach, the loop ends at the
    # limit, and that counts as unstable.
    assert CFG.model.u0 == CFG.actuator.u_min and down.saturated_pct[0] == 100.0 and not down.stable.any()


def test_separate_runs_of_some_controllers_merge_into_the_full_validation(zero_spread):
    from codegen.study.campaign.validation import merge_validations

    cfg = tiny(percent=0.0)
    a = validate(cfg, IDENT, names=("gpc_scheduled",))
    b = validate(cfg, IDENT, names=("smith", "pi"))
    assert a.controllers == ("gpc_scheduled",) and b.controllers == ("pi", "smith")
    assert a.spread_controllers == ("gpc_scheduled",) and b.spread_controllers == ("pi", "smith")
    merged = merge_validations(a, b)
    assert merged.controllers == ("gpc_scheduled", "pi", "smith") and merged.configured == "gpc_scheduled"
    full = zero_spread
    for name in merged.controllers:
        for x, y in zip(merged.nominal[name].scenarios, full.nominal[name].scenarios):
            assert bits_equal(x.overshoot_pct, y.overshoot_pct) and bits_equal(x.error_pct, y.error_pct)
        assert bits_equal(merged.spread[name][0].scenarios[0].error_pct, full.spread[name][0].scenarios[0].error_pct)
    assert validate(cfg, IDENT, names=("pi",), spread=False).spread_labels == ()
    with pytest.raises(CompareError, match="no controller 'gpc_tuned'"):
        validate(cfg, IDENT, names=("gpc_tuned",))
    with pytest.raises(CompareError, match="seeds"):
        merge_validations(a, validate(tiny(percent=0.0, runs=1), IDENT, names=("pi",)))
