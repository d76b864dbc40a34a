"""Tests for codegen.study.campaign.requirements and ``codegen compare --require``: the checks, the verdict table, the warning."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from tools import paper_identified

from codegen.cli import main
from codegen.base.config import RequirementsSpec, load_config
from codegen.base.config_toml import config_to_toml
from codegen.study.campaign.requirements import (
    out_of_reach,
    REQUIREMENTS,
    failure_message,
    judge,
    requirements_markdown,
    summary_line,
    verdict_markdown,
)
from codegen.design.step_check import design_rise_warning
from codegen.study.campaign.validation import validate

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "configs/dq250.toml")
IDENT = paper_identified(ROOT / "configs/dq250_identified.toml")
KEYS = [r.key for r in REQUIREMENTS]
LOOSE = RequirementsSpec(rise_time_max=1e9, overshoot_max_pct=1e9, settling_time_max=1e9, error_time=0.02,
                         error_max_pct=1e9, saturated_max_pct=100.0, robust_overshoot_max_pct=1e9,
                         robust_settling_max=1e9, speedup_min=0.0)
NOT_CHECKED = RequirementsSpec(**{f.name: (0.02 if f.name == "error_time" else math.inf)
                                  for f in dataclasses.fields(RequirementsSpec)})


def tiny(cfg=CFG, duration=0.2, requirements=LOOSE):
    return dataclasses.replace(
        cfg,
        compare=dataclasses.replace(cfg.compare, steps=(0.01,), scenario_duration=duration, runs=2, duration=0.02,
                                    identified_config=""),
        spread=dataclasses.replace(cfg.spread, parameters=("K",), runs=2),
        requirements=requirements)


@pytest.fixture(scope="module")
def val():
    return validate(tiny(), IDENT)


def by_key(checks):
    return {c.key: c for c in checks}


# --- the checks -------------------------------------------------------------------------

def test_rows_in_order_and_measured_values_by_hand(val):
    rep = judge(val, LOOSE)
    assert set(rep.checks) == set(val.controllers)
    for name, checks in rep.checks.items():
        assert [c.key for c in checks] == KEYS
    c = by_key(rep.checks["pi"])
    nom = val.nominal["pi"]
    # Worst over the setpoint steps (the ramp excluded) of the mean over runs.
    rises = [np.mean(s.rise_time_s[:, j]) for s in nom.scenarios if s.scenario.kind != "ramp"
             for j in range(len(s.segments))]
    assert c["rise_time_max"].value == max(rises) and c["rise_time_max"].status == "pass"
    # Worst run over every segment, the ramp included.
    assert c["overshoot_max_pct"].value == max(float(np.max(s.overshoot_pct)) for s in nom.scenarios)
    assert c["saturated_max_pct"].value == max(float(np.max(s.saturated_pct)) for s in nom.scenarios)
    assert c["error_max_pct"].value == max(float(np.max(s.error_pct)) for s in nom.scenarios)
    # PI against the best of PI and Smith: at most 1.
    # PI and Smith against the best of the two (here neither settles within 200 ms: 0).
    assert 0 <= c["speedup_min"].value <= 1.0 and by_key(rep.checks["smith"])["speedup_min"].value <= 1.0
    # The spread: 2 plants + nominal judged for stability; robust rows only for the spread set.
    assert (c["stability"].value, c["stability"].of, c["stability"].status) == (0.0, 3, "pass")
    robust = c["robust_overshoot_max_pct"]
    assert robust.status == "pass" and robust.worst.split(" / ")[0] in ("K-20%", "K+20%")
    assert robust.value == max(float(np.max(s.overshoot_pct)) for p in val.spread["pi"] for s in p.scenarios)
    avg = by_key(rep.checks["gpc_average"])
    assert avg["robust_settling_max"].status == "not run" and avg["stability"].of == 1


def with_settling(val, values):
    """``val`` with the settling times of the step scenarios set: {controller: [per-step-scenario value]}."""
    nominal = dict(val.nominal)
    for name, per in values.items():
        steps = iter(per)
        scen = []
        for sm in nominal[name].scenarios:
            if sm.scenario.kind == "step":
                sm = dataclasses.replace(sm, settling_time_s=np.full_like(sm.settling_time_s, next(steps)))
            scen.append(sm)
        nominal[name] = dataclasses.replace(nominal[name], scenarios=tuple(scen))
    return dataclasses.replace(val, nominal=nominal)


def test_speedup_over_the_best_baseline_worst_step(val):
    spec = dataclasses.replace(NOT_CHECKED, speedup_min=2.5)
    # Two step scenarios (up, down): best baseline 0.2 and 0.3 s; the GPC 0.05 and 0.1 s.
    v = with_settling(val, {"pi": [0.3, 0.3], "smith": [0.2, math.nan], "gpc_scheduled": [0.05, 0.1]})
    c = by_key(judge(v, spec).checks["gpc_scheduled"])["speedup_min"]
    assert (c.value, c.worst, c.status) == (pytest.approx(3.0), "step_down_0.01", "pass")
    v = with_settling(val, {"pi": [0.3, 0.3], "smith": [0.2, 0.2], "gpc_scheduled": [0.05, 0.1]})
    c = by_key(judge(v, spec).checks["gpc_scheduled"])["speedup_min"]
    assert (c.value, c.status) == (pytest.approx(2.0), "fail")
    assert failure_message(judge(v, spec)) == ("gpc_scheduled misses requirements.speedup_min: settling speed-up "
                                               "over best of PI, Smith 2× < 2.5× (worst: step_down_0.01)")
    v = with_settling(val, {"pi": [math.nan] * 2, "smith": [math.nan] * 2, "gpc_scheduled": [0.05, math.nan]})
    c = by_key(judge(v, spec).checks["gpc_scheduled"])["speedup_min"]
    assert (c.value, c.worst, c.status) == (0.0, "step_down_0.01", "fail")  # never settles: 0; vs none: ∞


def test_settling_that_never_happens_fails_whatever_the_bound(val):
    # In 200 ms the identified GPC never settles: its mean settling is undefined.
    rep = judge(val, LOOSE)
    c = by_key(rep.checks["gpc_scheduled"])
    assert math.isnan(c["settling_time_max"].value) and c["settling_time_max"].status == "fail"
    assert c["speedup_min"].value == 0.0 and c["speedup_min"].status == "pass"  # speedup_min = 0
    assert rep.failed()[0].key == "rise_time_max"  # it does not reach 90 % either
    msg = failure_message(rep)
    assert msg == ("gpc_scheduled misses requirements.rise_time_max: rise 10–90 % (mean) is undefined, "
                   "a run never reaches 90 % (worst: step_up_0.01)")


def test_an_impossible_requirement_fails_for_every_controller(val):
    spec = dataclasses.replace(NOT_CHECKED, saturated_max_pct=-1.0)
    rep = judge(val, spec)
    for name in val.controllers:
        failed = rep.failed(name)
        assert [c.key for c in failed] == ["saturated_max_pct"], name
    msg = failure_message(rep)
    assert msg.startswith("gpc_scheduled misses requirements.saturated_max_pct: at a voltage limit (worst run) 0 ")
    assert "(worst: step_up_0.01)" in msg


def test_inf_is_not_checked(val):
    rep = judge(val, NOT_CHECKED)
    for name, checks in rep.checks.items():
        status = {c.key: c.status for c in checks}
        assert status.pop("stability") == "pass"
        assert set(status.values()) <= {"not checked", "not run"}, name
    assert failure_message(rep) is None
    assert "meets 1 of 1 checked" in summary_line(rep)


def test_verdict_table(val):
    rep = judge(val, LOOSE)
    md = verdict_markdown(rep)
    lines = md.splitlines()
    assert len(lines) == 2 + len(REQUIREMENTS)
    head = [h.strip() for h in lines[0].strip("|").split("|")]
    assert head == ["requirement", "bound", *[n + (" (configured)" if n == "gpc_scheduled" else "")
                                              for n in val.controllers]]
    assert "✓" in md and "✗" in md and "—" in md  # pass, fail, and not run
    assert all(line.count("|") == len(head) + 1 for line in lines)
    assert summary_line(rep).startswith("requirements: gpc_scheduled (configured) meets ")
    full = requirements_markdown(rep)
    # One section per controller, the configured one per scenario, the spread plants.
    assert full.count("## ") == len(val.controllers) + 2 and "## Spread plants" in full
    assert "## gpc_scheduled per scenario (nominal plant)" in full
    assert "| K-20% |" in full and "| K+20% |" in full


def test_an_unstable_controller_fails_the_stability_requirement():
    wild = dataclasses.replace(IDENT, pi=dataclasses.replace(IDENT.pi, kp=1e4, ti=1e-3))
    rep = judge(validate(tiny(), wild), LOOSE)
    c = by_key(rep.checks["pi"])["stability"]
    assert (c.status, c.value, c.of) == ("fail", 3.0, 3) and c.worst == "nominal, K-20%, K+20%"
    assert by_key(rep.checks["gpc_scheduled"])["stability"].status == "pass"


# --- the warning for slow designs ---------------------------------------------------------

def test_design_rise_warning():
    msg = design_rise_warning(IDENT)
    assert msg.startswith("gpc: nominal rise ") and "\n" not in msg
    assert 'exceeds requirements.rise_time_max = 35 ms with horizon_rule = "paper" (hc = 4, hp = d + 4); ' \
           'try horizon_rule = "free" with a longer hp_after_delay' in msg
    rise_ms = float(msg.split("nominal rise ")[1].split(" ms")[0])
    assert 500 < rise_ms < 900
    # Fast enough: the paper's design rises in 25 samples.
    assert design_rise_warning(CFG) is None
    tight = dataclasses.replace(CFG, requirements=dataclasses.replace(CFG.requirements, rise_time_max=0.02))
    assert "nominal rise 25 ms" in design_rise_warning(tight)
    free = dataclasses.replace(IDENT, gpc=dataclasses.replace(IDENT.gpc, horizon_rule="free"))
    assert 'horizon_rule = "free" (hc = 4, hi = d + 1, hp = d + 4); try a longer hp_after_delay' in \
        design_rise_warning(free)
    off = dataclasses.replace(IDENT, requirements=dataclasses.replace(IDENT.requirements, rise_time_max=math.inf))
    assert design_rise_warning(off) is None


# --- the command ------------------------------------------------------------------------------

def write(tmp_path, cfg, name) -> Path:
    path = tmp_path / name
    path.write_text(config_to_toml(cfg))
    return path


def test_require_exits_1_on_a_missed_requirement_and_0_when_met(tmp_path, capsys):
    write(tmp_path, IDENT, "x_identified.toml")
    strict = write(tmp_path, tiny(requirements=dataclasses.replace(LOOSE, rise_time_max=0.035)), "x.toml")
    out = tmp_path / "out"
    assert main(["compare", "--config", str(strict), "--runs", "2", "--out", str(out), "--require"]) == 1
    cap = capsys.readouterr()
    err = [line for line in cap.err.splitlines() if "warning" not in line]
    assert err == ["codegen: requirement not met: gpc_scheduled misses requirements.rise_time_max: rise 10–90 % "
                   "(mean) is undefined, a run never reaches 90 % (worst: step_up_0.01)"]
    names = {p.name for p in out.iterdir()}
    assert {"requirements.md", "validation.csv", "fig7_physical.png", "fig8_physical.png", "metrics.md"} <= names
    assert "| requirement | bound | pi_no_delay |" in cap.out
    assert "codegen: warning: x_identified.toml: gpc: nominal rise " in cap.err

    # Without --require the same misses exit 0; the files are the same bytes.
    again = tmp_path / "again"
    assert main(["compare", "--config", str(strict), "--runs", "2", "--out", str(again)]) == 0
    capsys.readouterr()
    for name in ("requirements.md", "validation.csv", "fig7_physical.png", "fig8_physical.png"):
        assert (out / name).read_bytes() == (again / name).read_bytes(), name


def test_require_without_a_physical_plant_judges_the_arx_model(tmp_path, capsys):
    cfg = write(tmp_path, tiny(requirements=dataclasses.replace(LOOSE, rise_time_max=1e-6)), "y.toml")
    out = tmp_path / "out"
    assert main(["compare", "--config", str(cfg), "--runs", "1", "--out", str(out), "--require"]) == 1
    err = capsys.readouterr().err
    assert "codegen: requirement not met: gpc_scheduled misses requirements.rise_time_max" in err
    md = (out / "requirements.md").read_text()
    assert "ARX model of the design config" in md and "Plant spread: not run." in md
    assert not (out / "fig7_physical.png").exists()


@pytest.mark.parametrize("edit, msg", [
    (dict(requirements=dataclasses.replace(LOOSE, error_time=0.5)), "requirements.error_time: 0.5 s"),
    ("w", "compare.spread.parameters: 'w' does not enter the simulated plant"),
])
def test_bad_validation_options_one_line_exit_2_nothing_written(tmp_path, capsys, edit, msg):
    cfg = tiny()
    if edit == "w":
        cfg = dataclasses.replace(cfg, spread=dataclasses.replace(cfg.spread, parameters=("w",)))
    else:
        cfg = dataclasses.replace(cfg, **edit)
    write(tmp_path, IDENT, "z_identified.toml")
    path = write(tmp_path, cfg, "z.toml")
    out = tmp_path / "out"
    assert main(["compare", "--config", str(path), "--out", str(out), "--require"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "warning" not in line]
    assert len(err) == 1 and err[0].startswith("codegen: error: ") and msg in err[0]
    assert not out.exists()


def test_speedup_is_not_run_without_the_baselines(val):
    from codegen.study.campaign.requirements import judge_controller

    only = dataclasses.replace(val, controllers=("gpc_scheduled",),
                               nominal={"gpc_scheduled": val.nominal["gpc_scheduled"]})
    c = by_key(judge_controller(only, "gpc_scheduled", LOOSE))
    assert c["speedup_min"].status == "not run" and c["robust_settling_max"].status == "fail"


def test_the_voltage_at_the_limit_response_is_reported_and_bounds_the_closed_loop(val):
    """The physical floor: no controller in the validation reaches 90 % of a step before the limit response."""
    from codegen.study.campaign.feasibility import limit_responses

    cfg = tiny()
    lim = limit_responses(cfg, IDENT)
    assert set(lim) == {s.name for s in val.scenarios if s.kind == "step"}
    for name, resp in lim.items():
        assert 0 < resp.t10 < resp.t90 < math.inf
    for sm in val.nominal["pi"].scenarios:
        if sm.scenario.name in lim:
            rise_end = np.nanmin(sm.rise_time_s[:, 0])
            assert rise_end > 0
    rep = dataclasses.replace(judge(val, LOOSE), limits=lim)
    assert "voltage at the limit: rise / 90 % at [ms]" in requirements_markdown(rep)
    # A rise bound below every limit response is out of reach for every step; an inf bound for none.
    fast = dataclasses.replace(LOOSE, rise_time_max=1e-3, settling_time_max=math.inf)
    reach = out_of_reach(dataclasses.replace(judge(val, fast), limits=lim))
    assert len(reach) == 1 and reach[0].startswith("requirements.rise_time_max ≤ 1 ms for ")
    assert all(name in reach[0] for name in lim)
    assert out_of_reach(dataclasses.replace(judge(val, LOOSE), limits=lim)) == []
