"""Tests for codegen.study.tune and `codegen tune`: the staged search on the physical simulator, tiny search spaces."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from codegen.cli import main
from codegen.base.config import TuneSpec, load_config
from codegen.base.config_toml import config_to_toml
from codegen.design.methods import design_method
from codegen.study.tune import Candidate, TuneError, apply_candidate, t_filter_of, tune

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "configs" / "dq250.toml")
IDENT = load_config(ROOT / "configs" / "dq250_identified.toml")

SPACE = TuneSpec(hc=(2.0,), hp_after_delay=(50.0,), lam=(0.1, 10.0), t_root=(0.9,), t_order=(2.0,),
                 buffer_delay=(-1.0,), design_delay_offset=(2.0, 1.0), screen_runs=2, neighbourhood=1,
                 finalists=2)


def tiny(space: TuneSpec = SPACE):
    """Short scenarios, two step sizes, few seeds, one spread parameter: seconds, not minutes."""
    c = dataclasses.replace(CFG.compare, runs=2, steps=(0.01, 0.05), scenario_duration=0.35, identified_config="")
    s = dataclasses.replace(CFG.spread, parameters=("K",), runs=2, corners=False)
    r = dataclasses.replace(CFG.requirements, error_time=0.1)
    return dataclasses.replace(CFG, compare=c, spread=s, requirements=r, tune=space)


def test_t_filter_is_the_binomial_product():
    assert t_filter_of(0.9, 2) == (1.0, -1.8, 0.81)
    assert t_filter_of(0.5, 0) == (1.0,)
    assert t_filter_of(0.8, 3) == pytest.approx((1.0, -2.4, 1.92, -0.512), rel=0, abs=1e-15)


def test_a_candidate_becomes_a_free_horizon_buffered_config_that_keeps_the_paper_lambdas():
    c = Candidate(hc=2, hp_after_delay=50, lam=0.1, t_root=0.9, t_order=2, buffer_delay=6, design_delay_offset=2)
    cfg = apply_candidate(IDENT, c)
    g = cfg.gpc
    assert cfg.codegen.method == "buffered" and g.horizon_rule == "free"
    assert (g.hc, g.hp_after_delay, g.lam, g.t_filter) == (2, 50, 0.1, (1.0, -1.8, 0.81))
    assert (g.buffer_delay, g.buffered_design_delay) == (6, 8)
    # The paper's rows keep the identified design's λ (its per-method one, else the common one).
    paper_lam = IDENT.gpc.lambda_scheduled if IDENT.gpc.lambda_scheduled >= 0 else IDENT.gpc.lam
    assert g.lambda_scheduled == g.lambda_average == g.lambda_identification == paper_lam
    md = design_method(cfg, "buffered", check=False, analyse=False)
    assert md.rows[0].d == 8 and md.buffer_delay == 6 and md.rows[0].t_filter == (1.0, -1.8, 0.81)
    # The written config reads back as the same design.
    path_text = config_to_toml(cfg)
    assert "t_filter = [1.0, -1.8, 0.81]" in path_text and 'method = "buffered"' in path_text


def test_tune_is_deterministic_and_picks_the_better_candidate():
    cfg = tiny()
    a = tune(cfg, IDENT)
    b = tune(cfg, IDENT)
    assert a.best == b.best and a.screened == b.screened
    # λ = 10 with hp = d + 50 is an order of magnitude slower than λ = 0.1 on this plant.
    assert a.best.candidate.lam == 0.1
    slow = [s for s in a.screened if s.candidate.lam == 10.0]
    assert slow and all(s.key > a.best.key or s.settling > a.best.settling for s in slow)
    assert len(a.finals) == 2 and a.report.validation.configured == "gpc_tuned"
    assert {"gpc_tuned", "pi", "smith"} <= set(a.report.checks)
    # The stages: the whole grid, then the neighbourhood of the best (hc, d_b, offset).
    assert {s.stage for s in a.screened} == {"screen", "refine"}


def test_no_stable_candidate_is_a_clear_error():
    # λ = 0 with hp = d + 1 and hc = 3 inverts the plant's zeros: no design.
    bad = dataclasses.replace(SPACE, hc=(3.0,), hp_after_delay=(1.0,), lam=(0.0,), t_order=(0.0,),
                              design_delay_offset=(0.0,))
    with pytest.raises(TuneError, match="no candidate"):
        tune(tiny(bad), IDENT)


def test_cli_writes_the_tuned_config_atomically(tmp_path, capsys):
    cfg_path = tmp_path / "mine.toml"
    cfg_path.write_text(config_to_toml(tiny()))
    ident_path = tmp_path / "mine_identified.toml"
    ident_path.write_text(config_to_toml(IDENT))
    out = tmp_path / "tuned.toml"
    assert main(["tune", "--config", str(cfg_path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "tuned: buffered method" in text and "| requirement |" in text
    tuned = load_config(out)
    assert tuned.codegen.method == "buffered" and tuned.gpc.horizon_rule == "free"
    assert out.read_text().startswith("# Tuned by codegen tune")
    # A bad search space: one line, exit 2, nothing written.
    bad = tmp_path / "bad.toml"
    bad.write_text(config_to_toml(tiny()).replace("t_root = [0.9]", "t_root = [1.5]"))
    (tmp_path / "bad_identified.toml").write_text(config_to_toml(IDENT))
    before = out.read_bytes()
    assert main(["tune", "--config", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("codegen: error: ") and "tune.t_root" in err[-1]
    assert out.read_bytes() == before


def test_a_bound_of_inf_is_not_checked_by_the_search():
    from codegen.study.tune import _excess

    assert _excess(float("nan"), float("inf")) == 0.0 and _excess(5.0, float("inf")) == 0.0
    assert _excess(float("nan"), 1.0) == 100.0 and _excess(2.0, 1.0) == 1.0 and _excess(0.5, 1.0) == 0.0
