"""Tests for verify.sil.loop and verify.sil.scenarios: the closed loop, its agreement with codegen.study.closedloop, and mismatch reports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tools import need_tool

from codegen.study.closedloop import ArxPlant, run_closed_loop
from codegen.base.config import load_config
from codegen.law.gpc import GpcController
from codegen.design.methods import design_method
from verify.binding.cbuild import build_module
from verify.sil.scenarios import LONG_RUN, default_scenarios, scenario_names
from verify.sil.loop import make_plant, prepare_links, run_sil
from verify.binding.twin import CBinding, detect_variants, make_twin

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "dq250.toml"
IDENT = ROOT / "configs" / "dq250_identified.toml"
BUILD_ROOT = ROOT / "build" / "cffi"


@pytest.fixture(scope="module")
def paper():
    return load_config(PAPER)


@pytest.fixture(scope="module")
def binding(paper, tmp_path_factory):
    """The default config's C (rendered, float32, gain scheduled) and its twin."""
    from codegen.emit.build import render_files

    need_tool()
    d = tmp_path_factory.mktemp("c")
    for name, text in render_files(paper, analyse=False).items():
        (d / name).write_text(text)
    v = detect_variants(d, paper)[0]
    return CBinding(build_module(d, build_root=BUILD_ROOT), v.prefix, v.numeric_type), v


def test_each_column_of_the_batched_arx_plant_is_the_scalar_arx_plant_bit_for_bit():
    rng = np.random.default_rng(3)
    A, B = (1.0, -1.781, 0.8039), (3.312e-5, 1.22e-4)
    scalar, batch = [ArxPlant(A, B, 0.3, 0.01) for _ in range(3)], ArxPlant(A, B, 0.3, 0.01).batch(3)
    for u in rng.uniform(-2, 12, (2000, 3)):
        assert np.array_equal(np.array([p.output() for p in scalar]).view(np.uint64), batch.output().view(np.uint64))
        for p, v in zip(scalar, u):
            p.advance(float(v))
        batch.advance(u)
    assert np.array_equal(np.array([p.output() for p in scalar]).view(np.uint64), batch.output().view(np.uint64))


def test_scenarios_cover_what_the_issue_asks(paper):
    scs = {s.name: s for s in default_scenarios(paper)}
    assert tuple(scs) == scenario_names()
    assert scs["long"].n >= 100_000 == LONG_RUN
    zero, top = scs["delays_zero"].net, scs["delays_max"].net
    assert not zero.sc_delay.any() and not zero.ca_delay.any()
    assert set(top.sc_delay) == {paper.network.sc_delay[1]} and set(top.ca_delay) == {paper.network.ca_delay[1]}
    for name, p in (("loss_10", 0.1), ("loss_30", 0.3)):
        lost = scs[name].net.sc_lost.mean(), scs[name].net.ca_lost.mean()
        assert all(abs(x - p) < 0.03 for x in lost)
    f = scs["faults"]
    vals = list(f.y_frames.values())
    assert any(np.isnan(vals)) and np.inf in vals and -np.inf in vals and 1e300 in vals and 3e38 in vals
    assert max(f.tau_faults.values()) == 65535 and min(f.tau_faults.values()) > paper.gpc.d_max
    assert np.isnan(list(f.r_faults.values())).any()


def test_sil_loop_is_the_projects_closed_loop(paper, binding):
    """run_sil's plant/network/controller tick order equals codegen.study.closedloop.run_closed_loop bit for bit."""
    b, v = binding
    sc = default_scenarios(paper, only=("loss_30",), scale=0.3)[0]
    run = run_sil(b, make_twin(paper, v.method, v.numeric_type), make_plant(paper), sc, u0=0.0, y0=0.0)
    assert run.bit_exact and run.n == sc.n
    ref = run_closed_loop(ArxPlant(paper.model.A, paper.model.B), make_twin(paper, v.method, v.numeric_type),
                          sc.net, sc.r, 0.0, 0.0)
    assert np.array_equal(run.y.view(np.uint64), ref.y.view(np.uint64))
    assert np.array_equal(run.outputs["u"].astype(np.float64).view(np.uint64), ref.u.view(np.uint64))
    assert np.array_equal(run.u_applied, ref.u_applied)
    assert np.array_equal(run.outputs["delay"], ref.d_hat)


def test_a_difference_is_reported_at_its_first_sample_with_inputs_hex_and_state_fields(paper, binding):
    b, v = binding
    sc = default_scenarios(paper, only=("saturation",), scale=0.5)[0]
    good = run_sil(b, make_twin(paper, v.method, v.numeric_type), make_plant(paper), sc, u0=0.0, y0=0.0)
    assert good.bit_exact
    # A twin whose upper limit is 6 V: the first difference is where the C's u first exceeds 6 V.
    md = design_method(paper, v.method, check=False, analyse=False)
    g = paper.gpc
    low = GpcController(md.table, u_min=0.0, u_max=6.0, scheduled=True, window=g.schedule_window,
                        tau_source=g.schedule_tau, dtype=np.float32)
    expected = int(np.argmax(good.outputs["u"] > 6.0))
    assert good.outputs["u"][expected] > 6.0
    bad = run_sil(b, low, make_plant(paper), sc, u0=0.0, y0=0.0)
    m = bad.mismatch
    assert not bad.bit_exact and m.sample == expected and bad.n == expected + 1
    fields = {name for name, _, _ in m.outputs}
    assert fields == {"u", "status"} or fields == {"u"}
    assert {name for name, _, _ in m.state} >= {"u_prev", "duh"}
    text = m.message()
    assert text.startswith(f"sample {expected}: inputs y=")
    assert "0x40c00000" in text  # 6.0f, the twin's u, in hex
    assert m.to_dict()["sample"] == expected


def test_the_faults_scenario_sets_every_status_bit(paper, binding):
    b, v = binding
    sc = default_scenarios(paper, only=("faults",))[0]
    run = run_sil(b, make_twin(paper, v.method, v.numeric_type), make_plant(paper), sc, u0=0.0, y0=0.0)
    assert run.bit_exact and run.status_seen == 1 | 2 | 4 | 8
    assert np.isnan(run.y_in).any() and np.isinf(run.y_in).any()
    assert np.all(np.isfinite(run.outputs["u"])) and np.all(np.isfinite(run.u_applied))


def test_physical_plant_scenarios_run_bit_exact(tmp_path):
    from codegen.emit.build import render_files

    need_tool()
    cfg = load_config(IDENT)
    for name, text in render_files(cfg, analyse=False).items():
        (tmp_path / name).write_text(text)
    v = detect_variants(tmp_path, cfg)[0]
    b = CBinding(build_module(tmp_path, build_root=BUILD_ROOT), v.prefix, v.numeric_type)
    plant = make_plant(cfg)
    assert plant.kind == "physical"
    sc = default_scenarios(cfg, only=("step_up",), scale=0.3)[0]
    run = run_sil(b, make_twin(cfg, v.method, v.numeric_type), plant, sc, u0=cfg.model.u0, y0=cfg.model.y0,
                  links=prepare_links(sc))
    assert run.bit_exact
    # The piston follows the step (the identified loop is slow: half of it within 0.5 s).
    assert 0.5 * cfg.compare.step < run.y[-1] - cfg.model.y0 < 1.1 * cfg.compare.step
