"""Tests for codegen.study.compare and ``codegen compare``: scenarios, metrics, the batch loop, files and bad input."""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from pathlib import Path

import numpy as np
import pytest

from codegen.cli import main
from codegen.study.closedloop import (
    CONTROLLER_NAMES,
    ArxPlant,
    PhysicalPlant,
    make_controllers,
    run_closed_loop,
)
from codegen.study.compare_figures import moving_average_delay
from codegen.study.compare import (
    METRICS,
    CompareError,
    check_options,
    compare,
    make_scenario,
    metrics_csv,
    metrics_markdown,
    run_batch,
    run_metrics,
)
from codegen.design.step_check import step_metrics
from codegen.base.config import ModelSpec, load_config
from codegen.base.config_toml import config_to_toml
from codegen.law.gpc import GpcController
from codegen.design.methods import design_method
from codegen.network.links import realise

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "configs/dq250.toml"
CFG = load_config(DEFAULT)
A, B = CFG.model.A, CFG.model.B
SIGNALS = ("y", "u", "u_applied", "tau", "fresh", "d_hat")


def bits_equal(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind == "f":
        return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))
    return np.array_equal(a, b)


@pytest.fixture(scope="module")
def both_rules():
    """The six controllers plus gpc_scheduled with the other τ rule."""
    out = dict(make_controllers(CFG))
    age = dataclasses.replace(CFG, gpc=dataclasses.replace(CFG.gpc, schedule_tau="age"))
    out["gpc_scheduled_age"] = make_controllers(age)["gpc_scheduled"]
    out["smith_age"] = make_controllers(age)["smith"]
    return out


@pytest.fixture(scope="module")
def phys():
    return physical_design(CFG)


def physical_design(cfg):
    """A stand-in for the identified design: the paper's A with B scaled to the simulator's DC gain."""
    from codegen.model.plant import PlantModel
    from codegen.model.simulator import Simulator

    sim = Simulator(PlantModel(cfg.plant), cfg.T)
    x0, x1 = float(sim.initial_state(0.08)[7]), float(sim.initial_state(0.085)[7])
    scale = (x1 - x0) / 0.005 / (sum(cfg.model.B) / sum(cfg.model.A))
    model = ModelSpec(source="identified", A=cfg.model.A, B=tuple(b * scale for b in cfg.model.B),
                      u0=0.08, y0=x0)
    return dataclasses.replace(cfg, model=model, gpc=dataclasses.replace(cfg.gpc, lam=cfg.gpc.lam * scale**2),
                               actuator=dataclasses.replace(cfg.actuator, u_min=0.0, u_max=0.114))


# --- scenarios and metrics -----------------------------------------------------------

def test_scenarios():
    s = make_scenario("step", 0.01, 0.3, 1e-3, y0=0.2)
    assert s.n == 300 and np.all(s.r == 0.2 + 0.01) and s.segments == ((0, 300, 0.2 + 0.01),)
    ramp = make_scenario("ramp", 0.01, 0.3, 1e-3)
    assert ramp.r[0] == pytest.approx(0.01 / 100) and ramp.r[99] == 0.01 and np.all(ramp.r[99:] == 0.01)
    assert np.all(np.diff(ramp.r[:100]) > 0)
    seq = make_scenario("sequence", 0.01, 0.1, 1e-3)
    assert seq.n == 400 and [t for _, _, t in seq.segments] == [0.01, 0.02, 0.01, 0.0]
    assert seq.r[99] == 0.01 and seq.r[100] == 0.02 and seq.r[399] == 0.0
    with pytest.raises(CompareError, match="scenario"):
        make_scenario("chirp", 0.01, 0.3, 1e-3)


def test_step_metrics_of_a_first_order_response():
    T, tau = 1e-4, 0.01
    t = np.arange(2000) * T
    y = 0.3 + 0.002 * (1 - np.exp(-t / tau))  # from 0.3 towards 0.302
    rise, over, settle = step_metrics(y, 0.302, T)
    assert rise == pytest.approx(tau * math.log(9), abs=2 * T)
    assert over == 0.0
    assert settle == pytest.approx(tau * math.log(50), abs=2 * T)


def test_step_metrics_of_overshoot_and_of_a_response_that_never_arrives():
    y = np.array([0.0, 0.5, 1.2, 1.05, 1.0, 1.0, 1.0, 1.0])
    rise, over, settle = step_metrics(y, 1.0, 1.0)
    assert (rise, settle) == (1.0, 4.0) and over == pytest.approx(20.0)
    assert step_metrics(np.linspace(0, 0.5, 20), 1.0, 1.0) == (pytest.approx(math.nan, nan_ok=True), 0.0,
                                                               pytest.approx(math.nan, nan_ok=True))
    assert all(math.isnan(v) for v in step_metrics(np.array([0.0, np.inf, 1.0]), 1.0, 1.0))
    # Downward steps are measured the same way.
    assert step_metrics(1.0 - y, 0.0, 1.0)[1] == pytest.approx(20.0)


def test_run_metrics_by_hand():
    scen = make_scenario("step", 1.0, 0.004, 1e-3)  # four samples, r = 1
    y = np.array([0.0, 0.5, 1.2, 1.0])
    u = np.array([2.0, 1.0, 3.0, 3.0])
    m = run_metrics(y, u, scen, u0=0.5, u_min=0.0, u_max=3.0)
    assert tuple(m) == METRICS
    assert m["iae_m_s"] == pytest.approx((1.0 + 0.5 + 0.2) * 1e-3)
    assert m["ise_m2_s"] == pytest.approx((1.0 + 0.25 + 0.04) * 1e-3)
    assert m["tv_u_V"] == 1.5 + 1.0 + 2.0
    assert m["max_abs_u_V"] == 3.0 and m["saturated_pct"] == 50.0 and m["final_error_pct"] == 0.0
    assert m["overshoot_pct"] == pytest.approx(20.0)


def test_sequence_metrics_average_the_segments():
    scen = make_scenario("sequence", 1.0, 0.004, 1e-3)  # levels 1, 2, 1, 0 for 4 samples each
    y = np.concatenate([[0.0, 0.5, 1.0, 1.0], [1.0, 1.5, 2.0, 2.0], [2.0, 1.5, 1.0, 1.0], [1.0, 0.5, -0.1, 0.0]])
    m = run_metrics(y, np.zeros(16), scen, 0.0, -1.0, 1.0)
    assert m["rise_time_s"] == pytest.approx(1e-3)  # 10 % to 90 % takes one sample in each segment
    assert m["overshoot_pct"] == pytest.approx(10.0 / 4)  # only the last segment overshoots, by 10 %


def test_check_options():
    assert check_options(CFG, None, None) == (CFG.compare.runs, CFG.compare.scenario)
    assert check_options(CFG, "7", "ramp") == (7, "ramp")
    for bad in ("0", "-3", "x", "2.5", 0, True):
        with pytest.raises(CompareError, match=r"^--runs: must be an integer >= 1"):
            check_options(CFG, bad, None)
    with pytest.raises(CompareError, match=r"^--scenario: must be one of step, ramp, sequence"):
        check_options(CFG, None, "impulse")


# --- the batch loop equals the scalar loop ------------------------------------------------

def test_batch_loop_equals_the_scalar_loop_bit_for_bit_on_the_model(both_rules):
    spec = dataclasses.replace(CFG.network, loss_sc=0.15, loss_ca=0.1)
    r = make_scenario("sequence", 0.01, 0.03, 1e-3).r
    nets = [realise(spec, r.size, seed=s) for s in range(4)]
    plant = ArxPlant(A, B, 0.1, 0.001)
    for name, c in both_rules.items():
        batch = run_batch(plant, c, nets, r, 0.1, 0.001)
        for i, net in enumerate(nets):
            ref = run_closed_loop(plant, c, net, r, 0.1, 0.001)
            for f in SIGNALS:
                assert bits_equal(getattr(batch, f)[i], getattr(ref, f)), (name, i, f)


def test_batch_loop_equals_the_scalar_loop_on_the_simulator(both_rules, phys):
    from codegen.model.plant import PlantModel
    from codegen.model.simulator import Simulator

    sim = Simulator(PlantModel(CFG.plant), CFG.T)
    y0 = float(sim.initial_state(0.08)[7])
    nets = [realise(CFG.network, 25, seed=s) for s in range(2)]
    r = np.full(25, y0 + 0.01)
    ident = make_controllers(phys)
    for name in ("pi", "smith", "gpc_scheduled"):
        for c in (both_rules[name], ident[name]):
            batch = run_batch(PhysicalPlant(sim, 0.08), c, nets, r, 0.08, y0)
            for i, net in enumerate(nets):
                ref = run_closed_loop(PhysicalPlant(sim, 0.08), c, net, r, 0.08, y0)
                for f in ("y", "u", "u_applied"):
                    assert bits_equal(getattr(batch, f)[i], getattr(ref, f)), (name, i, f)


def test_the_bit_comparison_sees_a_one_ulp_change():
    table = design_method(CFG, "gain_scheduled", check=False, analyse=False).table
    make = lambda tb: GpcController(tb, u_min=0.0, u_max=12.0, scheduled=True)  # noqa: E731
    net = realise(CFG.network, 60, seed=3)
    r = np.full(60, 0.01)
    ref = run_closed_loop(ArxPlant(A, B), make(table), net, r, 0.0, 0.0)
    same = run_batch(ArxPlant(A, B), make(table), [net], r, 0.0, 0.0).u[0]
    assert bits_equal(same, ref.u)
    nudged = same.copy()
    nudged[30] = np.nextafter(nudged[30], np.inf)
    assert not bits_equal(nudged, ref.u)
    # Through the loop: S[0] of every row one ulp up.
    S = tuple((float(np.nextafter(row[0], np.inf)),) + row[1:] for row in table.S)
    off = run_batch(ArxPlant(A, B), make(dataclasses.replace(table, S=S)), [net], r, 0.0, 0.0).u[0]
    assert not bits_equal(off, ref.u)
    assert np.allclose(off, ref.u, rtol=1e-12, atol=0)


def test_moving_average_rounded_is_the_row_the_gpc_uses(both_rules):
    net = realise(dataclasses.replace(CFG.network, loss_sc=0.2), 200, seed=8)
    r = np.full(200, 0.01)
    for name, rule in (("gpc_scheduled", "message"), ("gpc_scheduled_age", "age")):
        res = run_closed_loop(ArxPlant(A, B), both_rules[name], net, r, 0.0, 0.0)
        avg = moving_average_delay(res.tau, res.fresh, CFG.gpc.schedule_window, rule)
        rows = np.where(np.isnan(avg), 12, np.clip(np.floor(np.nan_to_num(avg) + 0.5), 0, 12))
        assert np.array_equal(rows.astype(int), res.d_hat), rule


# --- the comparison end to end ---------------------------------------------------------

def small(cfg, duration=0.06):
    """Short runs; with a physical case also a tiny validation (one step size, 50 ms, one spread parameter)."""
    return dataclasses.replace(
        cfg, compare=dataclasses.replace(cfg.compare, duration=duration, steps=(0.01,), scenario_duration=0.05),
        spread=dataclasses.replace(cfg.spread, parameters=("K",), runs=1),
        requirements=dataclasses.replace(cfg.requirements, error_time=0.02))


def test_compare_rows_and_determinism():
    cfg = small(CFG)
    a = compare(cfg, runs=3)
    b = compare(cfg, runs=3)
    assert metrics_csv(a) == metrics_csv(b) and metrics_markdown(a) == metrics_markdown(b)
    rows = list(csv.DictReader(io.StringIO(metrics_csv(a))))
    assert [r["controller"] for r in rows] == [*CONTROLLER_NAMES, "gpc_scheduled_age"]
    assert {r["case"] for r in rows} == {"arx"} and all(r["runs"] == "3" for r in rows)
    assert list(rows[0])[:7] == ["case", "plant", "design", "scenario", "controller", "schedule_tau", "runs"]
    assert list(rows[0])[7:10] == ["rise_time_s_mean", "rise_time_s_std", "rise_time_s_n"]
    by = {r["controller"]: r for r in rows}
    assert by["pi_no_delay"]["tv_u_V_std"] == "0.0"  # the same zero-delay network every run
    assert by["gpc_scheduled_age"]["schedule_tau"] == "age"
    # Seeds differ, so the delayed loops differ between runs.
    assert float(by["pi"]["iae_m_s_std"]) > 0
    md = metrics_markdown(a)
    assert "## arx:" in md and "| gpc_scheduled_age |" in md and "not run" not in md


def test_an_identified_design_with_another_sample_time_is_refused(phys):
    with pytest.raises(CompareError, match="sampling.T"):
        compare(CFG, dataclasses.replace(phys, T=2e-3), runs=1)


# --- the command ------------------------------------------------------------------------

def write_config(tmp_path, cfg, name="c.toml") -> Path:
    path = tmp_path / name
    path.write_text(config_to_toml(cfg))
    return path


def test_compare_command_writes_the_table_and_plots_deterministically(tmp_path, capsys):
    cfg_path = write_config(tmp_path, small(CFG, 0.05))
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        assert main(["compare", "--config", str(cfg_path), "--runs", "2", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "physical simulator skipped" in err
    names = sorted(p.name for p in outs[0].iterdir())
    assert names == sorted(["metrics.md", "metrics.csv", "fig6a_delays.png", "fig6b_moving_average.png",
                            "fig7a_arx.png", "fig7b_arx.png", "fig8a_arx.png", "fig8b_arx.png"])
    for name in names:
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name
    assert (outs[0] / "fig7a_arx.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "not run" in (outs[0] / "metrics.md").read_text()


def test_compare_command_uses_the_identified_config_beside_the_config(tmp_path, phys):
    base = small(CFG, 0.02)
    # No compare.identified_config: the rule's fallback, <stem>_identified.toml beside the config.
    base = dataclasses.replace(base, compare=dataclasses.replace(base.compare, identified_config=""))
    cfg_path = write_config(tmp_path, base, "x.toml")
    write_config(tmp_path, small(phys, 0.02), "x_identified.toml")
    out = tmp_path / "out"
    assert main(["compare", "--config", str(cfg_path), "--runs", "2", "--scenario", "ramp", "--out", str(out)]) == 0
    rows = list(csv.DictReader(io.StringIO((out / "metrics.csv").read_text())))
    assert [r["case"] for r in rows] == ["arx"] * 7 + ["physical"] * 7 + ["physical_paper"] * 7
    assert {r["design"] for r in rows if r["case"] == "physical"} == {"identified"}
    assert {r["design"] for r in rows if r["case"] == "physical_paper"} == {"paper"}
    assert {r["scenario"] for r in rows} == {"ramp"}
    assert all(math.isfinite(float(r["iae_m_s_mean"])) for r in rows)
    assert (out / "fig7b_physical_paper.png").exists()
    assert "x_identified.toml" in (out / "metrics.md").read_text()
    # The physical case also runs the validation set and judges the requirements of x.toml.
    for name in ("requirements.md", "validation.csv", "fig7_physical.png", "fig8_physical.png"):
        assert (out / name).exists(), name
    md = (out / "requirements.md").read_text()
    assert "Requirements of `x.toml`; controllers of `x_identified.toml`" in md and "K-20%" in md


@pytest.mark.parametrize("args, msg", [
    (["--runs", "0"], "--runs: must be an integer >= 1"),
    (["--runs", "many"], "--runs: must be an integer >= 1"),
    (["--scenario", "impulse"], "--scenario: must be one of"),
    (["--identified", "missing.toml"], "missing.toml: cannot read"),
])
def test_compare_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, args, msg):
    cfg_path = write_config(tmp_path, small(CFG, 0.02))
    out = tmp_path / "out"
    assert main(["compare", "--config", str(cfg_path), "--out", str(out), *args]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "warning" not in line]
    assert len(err) == 1 and err[0].startswith("codegen: error: ") and msg in err[0]
    assert not out.exists()


def test_can_bound_prints_both_analyses_and_the_design_d_max(tmp_path, capsys):
    assert main(["can-bound", "--config", str(DEFAULT)]) == 0
    text = capsys.readouterr().out
    assert "d_M (eq. 12)" in text and "d_M (RTA)" in text and "design uses d_M" in text
    assert "config: gpc.d_max = 12" in text and "default" in text
    cfg = tmp_path / "can.toml"
    cfg.write_text(DEFAULT.read_text() + """
[can]
sensor = "S"
actuator = "A"
messages = [
  { name = "S", id = 0x10, dlc = 2, period = 1e-3 },
  { name = "A", id = 0x20, dlc = 2, period = 1e-3 },
]
""")
    assert main(["can-bound", "--config", str(cfg)]) == 0
    text = capsys.readouterr().out
    assert f"[can] of {cfg}" in text and "S" in text


def test_the_other_tau_rule_controller_has_the_same_gains():
    from codegen.study.compare import _controllers

    ctrls, alt = _controllers(CFG)
    age = dataclasses.replace(CFG, gpc=dataclasses.replace(CFG.gpc, schedule_tau="age"))
    ref = make_controllers(age)["gpc_scheduled"]
    got = ctrls["gpc_scheduled_age"]
    assert alt == "age" and got.tau_source == "age"
    assert (got.R, got.S, got.T, got.d) == (ref.R, ref.S, ref.T, ref.d)
    assert (got.u_min, got.u_max, got.window.n, got.window.d_min, got.window.d_max) == \
        (ref.u_min, ref.u_max, ref.window.n, ref.window.d_min, ref.window.d_max)
