"""Tests of codegen.study.campaign.spec and codegen.study.campaign.draws: the spec's checks, its bounds, the seeded draws."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from codegen.study.campaign.draws import draw, plant_of
from codegen.study.campaign.executors import check_options
from codegen.study.campaign.spec import Distribution, SpecError, load_spec, parse_spec
from codegen.study.campaign.spread import spread_base
from codegen.cli import main
from codegen.base.config import ConfigError, PlantParams
from codegen.base.errors import CodegenError

ROOT = Path(__file__).resolve().parents[1]

TINY = {
    "campaign": {"config": str(ROOT / "configs/dq250.toml"), "design": str(ROOT / "configs/dq250_identified.toml"),
                 "runs": 3, "chunk_runs": 1, "seed": 5, "scenarios": ["step_up_0.01", "sequence_0.01"],
                 "scenario_duration": 0.03},
    "requirements": {"error_time": 0.02, "final_error_max_pct": 50.0},
    "parameters": {"beta_e": {"uniform": 20}, "K": {"normal": 5}, "A_t": {"values": [7.0e-4, 8.5e-4]}},
    "network": [{"name": "light", "sc_delay": [0, 2], "ca_delay": [0, 2]},
                {"name": "lossy", "sc_delay": [0, 6], "ca_delay": [0, 6], "loss_sc": 0.1}],
    "variant": [{"name": "tuned"}, {"name": "sched", "controller": "gpc_scheduled"},
                {"name": "smith", "controller": "smith"}, {"name": "pind", "controller": "pi_no_delay"}],
}
"""A campaign of 48 closed-loop runs of 30 and 120 samples: 3 draws x 4 variants x 2 network cases x 2 scenarios."""


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f'"{k}" = {_toml(x)}' for k, x in v.items()) + " }"
    raise TypeError(type(v))


def spec_text(doc: dict) -> str:
    """TOML of a spec document (tables, arrays of tables, inline tables)."""
    lines = []
    for name, body in doc.items():
        if isinstance(body, list):
            for item in body:
                lines.append(f"[[{name}]]")
                lines += [f'"{k}" = {_toml(v)}' for k, v in item.items()]
        else:
            lines.append(f"[{name}]")
            lines += [f'"{k}" = {_toml(v)}' for k, v in body.items()]
        lines.append("")
    return "\n".join(lines)


def tiny_doc(**tables) -> dict:
    """TINY with tables merged in (a value None removes a key)."""
    doc = copy.deepcopy(TINY)
    for name, body in tables.items():
        if isinstance(body, dict) and isinstance(doc.get(name), dict):
            for k, v in body.items():
                if v is None:
                    doc[name].pop(k, None)
                else:
                    doc[name][k] = v
        else:
            doc[name] = body
    return doc


def write_spec(folder: Path, doc: dict | None = None, name: str = "spec.toml") -> Path:
    p = Path(folder) / name
    p.write_text(spec_text(doc or TINY), encoding="utf-8")
    return p


def test_the_tiny_spec_reads_back_as_written(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    assert tomllib.loads(spec_text(TINY)) == TINY
    assert (spec.runs, spec.chunk_runs, spec.n_chunks, spec.rows) == (3, 1, 3, 48)
    assert [v.name for v in spec.variants] == ["tuned", "sched", "smith", "pind"]
    assert [v.controller for v in spec.variants] == ["gpc_tuned", "gpc_scheduled", "smith", "pi_no_delay"]
    assert [s.name for s in spec.scenarios] == ["step_up_0.01", "sequence_0.01"]
    assert spec.base.compare.scenario_duration == 0.03 and spec.requirements.error_time == 0.02
    assert spec.requirements.final_error_max_pct == 50.0
    assert spec.requirements.rise_time_max == spec.base.requirements.rise_time_max
    assert [c.network.loss_sc for c in spec.networks] == [0.0, 0.1]


def test_the_shipped_campaign_is_the_issue_s_example():
    spec = load_spec(ROOT / "configs/campaign_dq250.toml")
    assert [c.name for c in spec.networks] == ["light", "nominal", "heavy"]
    assert [v.controller for v in spec.variants] == ["gpc_average", "gpc_identification", "gpc_scheduled",
                                                     "gpc_tuned", "pi", "smith"]
    hydraulic = [d for d in spec.parameters if d.kind == "uniform"]
    assert {d.name for d in hydraulic} >= {"beta_e", "K_q", "K_1", "K_2"} and all(d.value == 20 for d in hydraulic)
    assert spec.rows == 100 * 6 * 3 * 10


def test_a_grid_expands_to_named_variants_with_their_overrides(tmp_path):
    doc = tiny_doc(variant=[{"name": "t", "grid": {"gpc.lambda": [0.01, 0.1], "gpc.hp_after_delay": [30, 80]}}])
    spec = load_spec(write_spec(tmp_path, doc))
    names = [v.name for v in spec.variants]
    assert names == ["t[lambda=0.01,hp_after_delay=30]", "t[lambda=0.01,hp_after_delay=80]",
                     "t[lambda=0.1,hp_after_delay=30]", "t[lambda=0.1,hp_after_delay=80]"]
    assert [(v.config.gpc.lam, v.config.gpc.hp_after_delay) for v in spec.variants] == [
        (0.01, 30), (0.01, 80), (0.1, 30), (0.1, 80)]
    assert {v.controller for v in spec.variants} == {"gpc_tuned"}


# (tables merged into TINY, a fragment of the one-line message after "spec.toml: ")
BAD = [
    ({"extra": {"a": 1}}, "extra: unknown table"),
    ({"campaign": {"workers": 2}}, "campaign.workers: unknown key"),
    ({"campaign": {"runs": 0}}, "campaign.runs: must be an integer >= 1"),
    ({"campaign": {"scenarios": ["nope"]}}, "campaign.scenarios: no scenario 'nope'"),
    ({"campaign": {"design": "missing.toml"}}, "missing.toml not found (run codegen identify"),
    ({"parameters": {"omega_1": {"uniform": 5}}}, "parameters.omega_1: does not enter the simulated plant"),
    ({"parameters": {"nope": {"uniform": 5}}}, "parameters.nope: is not a numeric Table 1 parameter"),
    ({"parameters": {"K": {"triangle": 5}}}, "parameters.K.triangle: unknown distribution"),
    ({"parameters": {"K": {"uniform": 5, "normal": 1}}}, "parameters.K: must be a table of exactly one"),
    ({"parameters": {"K": {"uniform": 51}}}, "parameters.K.uniform: must be >= 0 and reach at most ±50 %"),
    ({"parameters": {"K": {"normal": 17}}}, "parameters.K.normal: must be >= 0 and reach at most ±50 % (3 sigma)"),
    ({"parameters": {"K": {"values": [900.0, -1.0]}}}, "parameters.K.values: must be > 0"),
    ({"parameters": {"B_f": {"uniform": 10}}}, "parameters.B_f.uniform: the nominal value is 0"),
    ({"network": [{"name": "x", "sc_delay": [3, 1]}]}, "network case x: network.sc_delay: need 0 <= low <= high"),
    ({"network": [{"name": "x", "sc_delay": [0, 7], "ca_delay": [0, 6]}]},
     "network case x: network.sc_delay: round-trip delay up to 13 samples is outside the design's table d = 0..12"),
    ({"variant": [{"name": "v", "gpc": {"d_max": 6}}]},
     "variant.v: network.sc_delay: round-trip delay up to 12 samples is outside the design's table d = 0..6"),
    ({"network": [{"name": "x", "seed": 3}]}, "network.x.seed: the seed of run i is campaign.seed + i"),
    ({"network": [{"name": "a/b"}]}, "network[0].name: must be a name"),
    ({"network": [{"name": "x"}, {"name": "x"}]}, "network[1].name: 'x' names a case twice"),
    ({"variant": [{"name": "v", "controller": "lqr"}]}, "variant.v.controller: no controller 'lqr'"),
    ({"variant": [{"name": "v", "gpc": {"lambda": -1.0}}]}, "variant.v: gpc.lambda: must be >= 0"),
    ({"variant": [{"name": "v", "plant": {"K": 1.0}}]}, "variant.v.plant: unknown key"),
    ({"variant": [{"name": "v", "grid": {"plant.K": [1.0]}}]}, "variant.v.grid.plant.K: must name a key of"),
    ({"variant": [{"name": "v"}, {"name": "v"}]}, "variant.v.name: 'v' names a variant twice"),
    ({"requirements": {"speedup_min": 2.0}}, "requirements.speedup_min: judged over plants and runs"),
    ({"requirements": {"error_time": 0.05}}, "requirements.error_time: 0.05 s after the setpoint change falls after"),
    ({"report": {"map": ["K", "K"]}}, "report.map: must name two different drawn parameters"),
    ({"report": {"metrics": ["speed"]}}, "report.metrics: must be a list of metric names"),
]


@pytest.mark.parametrize("tables, message", BAD)
def test_a_bad_spec_is_one_line_naming_file_and_field(tmp_path, tables, message):
    path = write_spec(tmp_path, tiny_doc(**tables))
    with pytest.raises((SpecError, ConfigError)) as err:
        load_spec(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text, text


# Each bound accepted at its value and refused one past it.
EDGES = [
    ({"campaign": {"runs": 1_000_000, "scenarios": ["step_up_0.01"]}, "network": [{"name": "a"}],
      "variant": [{"name": "t"}]},
     {"campaign": {"runs": 1_000_001, "scenarios": ["step_up_0.01"]}, "network": [{"name": "a"}],
      "variant": [{"name": "t"}]}, "campaign.runs: 1,000,001 is over the limit of 1,000,000 draws"),
    ({"campaign": {"runs": 1_000_000, "scenarios": ["step_up_0.01"]}, "network": [{"name": "a"}],
      "variant": [{"name": f"v{i}", "controller": "pi"} for i in range(10)]},
     {"campaign": {"runs": 1_000_000, "scenarios": ["step_up_0.01"]}, "network": [{"name": "a"}],
      "variant": [{"name": f"v{i}", "controller": "pi"} for i in range(11)]},
     "campaign.runs: 1,000,000 draws x 11 variants x 1 network cases x 1 scenarios = 11,000,000 closed-loop runs"),
    ({"campaign": {"chunk_runs": 1000, "runs": 1000}}, {"campaign": {"chunk_runs": 1001, "runs": 1001}},
     "campaign.chunk_runs: 1,001 is over the limit of 1,000 draws"),
    ({"campaign": {"chunk_runs": 1000, "runs": 1000, "scenario_duration": 2.0, "scenarios": ["step_up_0.01"]}},
     {"campaign": {"chunk_runs": 1000, "runs": 1000, "scenario_duration": 2.001, "scenarios": ["step_up_0.01"]}},
     "campaign.chunk_runs: 1,000 draws x 2 network cases x 2,001 samples = a batch of 4,002,000 run-samples"),
    ({"variant": [{"name": "g", "grid": {"gpc.lambda": [0.01 * (i + 1) for i in range(200)]}}]},
     {"variant": [{"name": "g", "grid": {"gpc.lambda": [0.01 * (i + 1) for i in range(201)]}}]},
     "variant: 201 is over the limit of 200 variants"),
    ({"network": [{"name": f"n{i}"} for i in range(20)]}, {"network": [{"name": f"n{i}"} for i in range(21)]},
     "network: 21 is over the limit of 20 cases"),
]


@pytest.mark.parametrize("ok, bad, message", EDGES)
def test_each_campaign_bound_is_accepted_at_its_value_and_refused_past_it(tmp_path, ok, bad, message):
    parse_spec(tiny_doc(**ok), str(tmp_path / "spec.toml"))
    with pytest.raises(SpecError) as err:
        parse_spec(tiny_doc(**bad), str(tmp_path / "spec.toml"))
    assert message in str(err.value) and "(README, Limits)" in str(err.value), str(err.value)


def test_worker_counts_are_bounded_and_a_scheduler_needs_dask():
    assert check_options("local", 256, None) == 256
    for args, message in ((("local", 257, None), "--workers: 257 is over the limit of 256"),
                          (("local", 0, None), "--workers: must be an integer >= 1"),
                          (("local", 2, "tcp://x:1"), "--scheduler: only with --executor dask"),
                          (("ray", 2, None), "--executor: must be one of local, dask")):
        with pytest.raises(CodegenError, match=message.replace("(", r"\(")):
            check_options(*args)


def test_the_cli_reports_a_bad_spec_in_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = write_spec(tmp_path, tiny_doc(parameters={"nope": {"uniform": 1}}))
    assert main(["campaign", "--spec", str(path), "--out", "o"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"codegen: error: {path}: parameters.nope: is not a numeric Table 1 parameter"]
    assert main(["campaign", "--spec", str(write_spec(tmp_path)), "--out", "o", "--workers", "300"]) == 2
    assert "--workers: 300 is over the limit of 256 workers" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# --- draws ----------------------------------------------------------------------------

def test_a_draw_depends_on_seed_run_and_name_only():
    p = PlantParams()
    a = (Distribution("K", "uniform", 20.0), Distribution("beta_e", "normal", 5.0))
    b = (Distribution("beta_e", "normal", 5.0),)
    assert draw(a, p, 1, 7) == draw(a, p, 1, 7)
    assert draw(a, p, 1, 7)[1] == draw(b, p, 1, 7)[0]  # other parameters and their order do not matter
    assert draw(a, p, 1, 7) != draw(a, p, 1, 8) and draw(a, p, 1, 7) != draw(a, p, 2, 7)


def test_draws_stay_in_their_ranges_and_lists():
    p = PlantParams()
    base = spread_base(p)
    dists = (Distribution("K", "uniform", 20.0), Distribution("beta_e", "normal", 10.0),
             Distribution("A_t", "values", values=(7e-4, 8e-4)))
    got = np.array([draw(dists, p, 3, i) for i in range(2000)])
    assert np.all(np.abs(got[:, 0] / base.K - 1) <= 0.2) and np.ptp(got[:, 0]) > 0.7 * 0.4 * base.K
    z = (got[:, 1] / base.beta_e - 1) / 0.10
    assert np.all(np.abs(z) <= 3.0 + 1e-12) and abs(np.mean(z)) < 0.1 and 0.9 < np.std(z) < 1.1
    assert set(got[:, 2]) == {7e-4, 8e-4}
    plant = plant_of(dists, p, tuple(got[0]))
    assert plant.K == got[0, 0] and plant.omega_source == "derived" and plant.V_C == base.V_C
    assert dataclasses.replace(plant, K=base.K, beta_e=base.beta_e, A_t=base.A_t) == base
