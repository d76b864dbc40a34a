"""Tests of codegen.study.campaign.report and .replay, and of `codegen campaign` end to end."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest

from test_campaign_spec import tiny_doc, write_spec

from codegen.study.campaign.plan import make_plan
from codegen.study.campaign.replay import parse_run_id, replay
from codegen.study.campaign.report import REQUIREMENTS, judge_rows, summary_csv
from codegen.study.campaign.results import load_rows
from codegen.study.campaign.run import CampaignError
from codegen.study.campaign.spec import load_spec
from codegen.cli import main


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """`codegen campaign` of the tiny spec, in this process, and its folder's bytes."""
    root = tmp_path_factory.mktemp("cli")
    spec = write_spec(root)
    out = root / "out"
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--workers", "1"]) == 0
    plan = make_plan(load_spec(spec))
    return spec, out, plan, load_rows(plan, out)


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_the_command_writes_the_report_and_a_rerun_the_same_bytes(done, capsys):
    spec, out, plan, rows = done
    first = files_of(out)
    assert {"report.md", "summary.csv", "manifest.json", "fig_passmap.png", "fig_settling_time_s_vs_parameters.png",
            "fig_overshoot_pct_vs_parameters.png"} <= set(first)
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--workers", "1"]) == 0
    assert files_of(out) == first
    text = capsys.readouterr().out
    assert "48 closed-loop runs in 3 chunks on this process: 3 run, 0 kept" in text
    assert "tuned on light: " in text and "draws in every scenario" in text
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--resume", "--workers", "1"]) == 0
    assert "0 run, 3 kept" in capsys.readouterr().out and files_of(out) == first


def test_the_shares_are_the_rows_meeting_each_bound(done):
    _, _, plan, rows = done
    req = plan.spec.requirements
    judged = judge_rows(plan, rows)
    step = np.array([s != "ramp_0.01" for s in rows["scenario"]])  # the sequence's segments are steps too
    assert step.all()
    with np.errstate(invalid="ignore"):
        expect_overshoot = rows["overshoot_pct"] <= req.overshoot_max_pct
        expect_settling = step & (rows["settling_time_s"] <= req.settling_time_max)
    assert np.array_equal(judged["overshoot"][1], expect_overshoot)
    assert np.array_equal(judged["settling"][0], step) and np.array_equal(judged["settling"][1], expect_settling)
    assert np.array_equal(judged["stable"][1], rows["stable"] & rows["equilibrium"])
    every = np.ones(len(rows["run"]), dtype=bool)
    for r in REQUIREMENTS:
        app, ok = judged[r.key]
        every &= ok | ~app
    assert np.array_equal(judged["all"][1], every)
    table = list(csv.DictReader(io.StringIO(summary_csv(plan, rows))))
    assert len(table) == 4 * 2 * 2
    first = table[0]
    assert (first["variant"], first["network"], first["scenario"], first["runs"]) == ("tuned", "light",
                                                                                      "step_up_0.01", "3")
    # The first group's rows (chunk by chunk: draw 0 of every cell, then draw 1, ...).
    idx = np.flatnonzero((rows["variant"] == "tuned") & (rows["network"] == "light")
                         & (rows["scenario"] == "step_up_0.01"))
    assert list(rows["run"][idx]) == [0, 1, 2]
    assert float(first["share_overshoot"]) == np.count_nonzero(expect_overshoot[idx]) / 3
    assert float(first["overshoot_pct_mean"]) == float(np.mean(rows["overshoot_pct"][idx]))


def test_the_report_lists_every_variant_and_case_with_worst_runs_that_replay(done):
    _, out, plan, rows = done
    text = (out / "report.md").read_text()
    for v in ("tuned", "sched", "smith", "pind"):
        for c in ("light", "lossy"):
            assert f"| {v} | {c} | 6 |" in text
    ids = {line.split("`")[1] for line in text.splitlines() if line.startswith("| ") and line.count("`") == 2
           and line.split("`")[1].count("/") == 3}
    assert ids, "worst runs are named by their ids"
    rid = sorted(ids)[0]
    parse_run_id(plan, rid)
    rep = replay(plan, rid, out)
    assert rep.recorded == "equal"
    k = list(rows["run_id"]).index(rid)
    for m in ("settling_time_s", "iae_m_s", "final_error_pct"):
        a, b = rep.row[m], float(rows[m][k])
        assert (math.isnan(a) and math.isnan(b)) or a == b


def test_replay_writes_its_signals_and_names_a_bad_id(done, capsys):
    spec, out, plan, rows = done
    rid = "smith/lossy/sequence_0.01/2"
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--replay", rid]) == 0
    assert "replayed smith/lossy/sequence_0.01/2: equal to the recorded row" in capsys.readouterr().out
    folder = out / "replay" / "smith_lossy_sequence_0.01_2"
    assert {p.name for p in folder.iterdir()} == {"replay.md", "signals.csv", "replay.png"}
    sig = (folder / "signals.csv").read_text().splitlines()
    assert sig[0].startswith("k,t_s,r_m,y_m,u_V") and len(sig) == 1 + 120
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--replay", "smith/heavy/sequence_0.01/2"]) == 2
    assert "no network 'heavy'" in capsys.readouterr().err
    with pytest.raises(CampaignError, match="draw must be an integer in 0..2"):
        parse_run_id(plan, "smith/lossy/sequence_0.01/3")


def test_a_variant_whose_design_fails_is_named(tmp_path, capsys):
    doc = tiny_doc(variant=[{"name": "bad", "controller": "gpc_tuned", "gpc": {"lambda": 0.0, "hp_after_delay": 1,
                                                                               "hi_after_delay": 1, "hc": 1}}])
    spec = write_spec(tmp_path, doc)
    code = main(["campaign", "--spec", str(spec), "--out", str(tmp_path / "o"), "--workers", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"codegen: error: {spec}: variant bad: ") and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


def test_the_example_output_is_of_the_example_spec():
    # A drift check at the digest: configs or code version changed -> rerun the command in the spec's header.
    root = Path(__file__).resolve().parents[1] / "examples/campaign"
    plan = make_plan(load_spec(root / "campaign_small.toml"))
    manifest = (root / "out/manifest.json").read_text()
    assert plan.digest in manifest, "regenerate examples/campaign/out (see campaign_small.toml)"
    assert [v.name for v in plan.spec.variants] == ["buffered[lambda=0.01]", "buffered[lambda=0.03]", "pi"]
    rows = load_rows(plan, root / "out")
    assert len(rows["run_id"]) == plan.spec.rows == 480
