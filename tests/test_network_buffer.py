"""Tests for the buffered (constant-delay) receiver: codegen.network.receiver.MeasurementBuffer, its batch form, the
buffered GpcController, and its generated C (bit-exact, and a fault in the C's interpolation is caught)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from tools import have_tool, need_tool

from codegen.emit.build import render_files
from codegen.study.closedloop import ArxPlant, run_closed_loop
from codegen.study.compare import make_scenario, run_batch
from codegen.base.config import load_config
from codegen.law.gpc import STATUS_BUFFER_GAP, STATUS_MEASUREMENT_MISSING
from codegen.design.methods import buffer_settings, design_method
from codegen.law.gpc import gpc_controller
from codegen.network.receiver import MeasurementBuffer
from codegen.base.netspec import NetworkSpec
from codegen.network.links import realise
from verify.binding.cbuild import build_module
from verify.suite import VerifyOptions, verify_c_dir
from verify.binding.twin import REAL, CBinding, compare_steps

ROOT = Path(__file__).resolve().parents[1]
IDENT = ROOT / "configs" / "dq250_identified.toml"
BUILD_ROOT = ROOT / "build" / "cffi"


def _buffered_cfg(numeric_type: str = "float32", **gpc):
    cfg = load_config(IDENT)
    # The automatic d_b and d unless a test sets them.
    g = dataclasses.replace(cfg.gpc, **{"buffer_delay": -1, "buffered_design_delay": -1, **gpc})
    return dataclasses.replace(cfg, gpc=g, codegen=dataclasses.replace(cfg.codegen, method="buffered",
                                                                         numeric_type=numeric_type))


def _deliver(buf: MeasurementBuffer, frames: dict[int, list[tuple[int, float]]], n: int):
    """Step the buffer n samples; frames[k] lists (tau, y) arriving at k (the newest one is delivered)."""
    out, gaps, prev = [], [], 0.0
    for k in range(n):
        got = frames.get(k, [])
        tau, y = min(got) if got else (0, 0.0)
        v, gap = buf.read(y, tau, bool(got), prev)
        out.append(v)
        gaps.append(gap)
        prev = v
    return out, gaps


# --- the receiver ---------------------------------------------------------------

def test_every_sample_is_read_exactly_d_b_samples_after_it_was_taken():
    rng = np.random.default_rng(3)
    d_b, n = 6, 400
    y = rng.normal(size=n)
    # Frame s arrives at s + τ_s; with at most one arrival per tick nothing is superseded.
    frames: dict[int, list] = {}
    for s in range(n):
        frames.setdefault(s + int(rng.integers(0, d_b + 1)), []).append((None, s))
    delivered = {}
    for k, items in frames.items():
        newest = max(s for _, s in items)
        delivered[k] = [(k - newest, float(y[newest]))]
    # Fill the superseded samples' ticks with nothing: they become gaps.
    out, gaps = _deliver(MeasurementBuffer(d_b), delivered, n)
    received = {k - tau for k, v in delivered.items() for tau, _ in v}
    for k in range(d_b, n):
        if k - d_b in received:
            assert not gaps[k] and out[k] == y[k - d_b]
        else:
            assert gaps[k]


def test_a_missing_sample_is_interpolated_towards_the_next_received_one():
    d_b = 4
    ys = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    lost = {2, 3}
    frames = {s: [(0, ys[s])] for s in range(len(ys)) if s not in lost}  # τ = 0, lost ones never arrive
    out, gaps = _deliver(MeasurementBuffer(d_b), frames, len(ys) + d_b)
    # Sample 2 is read at k = 6: prev = y(1) = 1, the oldest newer one received is y(4) = 4, age 2:
    # 1 + (4 − 1)/3 = 2; sample 3 then from prev = 2 towards y(4): 2 + (4 − 2)/2 = 3.
    assert out[6] == 2.0 and out[7] == 3.0 and gaps[6] and gaps[7]
    assert out[5] == 1.0 and not gaps[5] and out[8] == 4.0 and not gaps[8]


def test_without_a_newer_sample_the_last_value_is_held_and_late_frames_are_dropped():
    d_b = 3
    # Sample 0 arrives on time; sample 1 arrives too late (τ = 5 > d_b); nothing newer arrives.
    frames = {0: [(0, 2.5)], 6: [(5, 9.0)]}
    out, gaps = _deliver(MeasurementBuffer(d_b), frames, 10)
    assert out[3] == 2.5 and not gaps[3]
    assert out[4:] == [2.5] * 6 and all(gaps[4:])


# --- the method -------------------------------------------------------------------

def test_buffered_settings_follow_the_network_bounds():
    cfg = _buffered_cfg()
    assert buffer_settings(cfg) == (6, 9)  # d_b = τ_sc bound; d = d_b + 6/2
    net = dataclasses.replace(cfg.network, sc_delay=(0, 4), ca_delay=(1, 4))
    assert buffer_settings(dataclasses.replace(cfg, network=net)) == (4, 7)  # 4 + (1 + 4)/2 rounded up
    assert buffer_settings(_buffered_cfg(buffer_delay=2, buffered_design_delay=5)) == (2, 5)
    md = design_method(_buffered_cfg(), "buffered", check=False, analyse=False)
    assert md.buffer_delay == 6 and [r.d for r in md.rows] == [9] and not md.scheduled


def test_buffered_controller_flags_gaps_and_batch_loop_is_bit_identical():
    cfg = _buffered_cfg(horizon_rule="free", hc=2, hp_after_delay=30, lam=1.0)
    ctrl = gpc_controller(cfg, design_method(cfg, "buffered"))
    spec = NetworkSpec(sc_delay=(0, 6), ca_delay=(0, 6), loss_sc=0.2, loss_ca=0.1)
    sc = make_scenario("step", 0.01, 0.2, cfg.T, cfg.model.y0)
    plant = ArxPlant(cfg.model.A, cfg.model.B, cfg.model.u0, cfg.model.y0)
    nets = [realise(spec, sc.n, seed=s) for s in range(4)]
    batch = run_batch(plant, ctrl, nets, sc.r, cfg.model.u0, cfg.model.y0)
    statuses = set()
    for i, net in enumerate(nets):
        one = run_closed_loop(plant, ctrl, net, sc.r, cfg.model.u0, cfg.model.y0)
        assert np.array_equal(one.u.view(np.uint64), batch.u[i].view(np.uint64))
        ctrl.reset(cfg.model.u0, cfg.model.y0)
        s_net, _ = net.links()
        for k in range(sc.n):
            ctrl.step(one.y[s_net.held[k]] if s_net.held[k] >= 0 else cfg.model.y0, int(one.tau[k]),
                      bool(one.fresh[k]), float(sc.r[k]))
            statuses.add(ctrl.status)
    assert any(s & STATUS_BUFFER_GAP for s in statuses)
    assert any(s & STATUS_MEASUREMENT_MISSING for s in statuses)


# --- the generated C ------------------------------------------------------------------

def _inputs(numeric_type: str, n: int, seed: int):
    rng = np.random.default_rng(seed)
    real = REAL[numeric_type]
    y = (0.44 + rng.normal(0.0, 0.01, n)).astype(real)
    r = np.full(n, 0.45, dtype=real)
    y[rng.integers(0, n, 5)] = np.nan
    tau = rng.integers(0, 9, n)
    new = rng.random(n) < 0.6
    return [(y[i], int(tau[i]), bool(new[i]), r[i]) for i in range(n)]


def _c_dir(tmp_path: Path, cfg) -> Path:
    out = tmp_path / cfg.codegen.numeric_type
    out.mkdir(parents=True)
    for name, text in render_files(cfg, analyse=False).items():
        (out / name).write_text(text)
    return out


@pytest.mark.parametrize("numeric_type", ["float32", "float64"])
def test_buffered_c_equals_the_twin_and_an_interpolation_fault_is_caught(tmp_path, numeric_type):
    need_tool("cc")
    cfg = _buffered_cfg(numeric_type)
    c_dir = _c_dir(tmp_path, cfg)
    twin = gpc_controller(cfg, design_method(cfg, "buffered", check=False, analyse=False),
                          dtype=REAL[numeric_type])
    inputs = _inputs(numeric_type, 3000, 11)
    u0, y0 = cfg.model.u0, cfg.model.y0
    b = CBinding(build_module(c_dir, build_root=BUILD_ROOT), "clutch_gpc", numeric_type)
    assert compare_steps(b, twin, inputs, u0=u0, y0=y0) is None
    # Fault: hold instead of interpolating across a gap.
    src = (c_dir / "clutch_gpc.c").read_text()
    faulty = src.replace("                found = true;\n", "                value = prev;\n                found = true;\n")
    assert faulty != src
    bad = tmp_path / "bad"
    bad.mkdir()
    for p in c_dir.iterdir():
        (bad / p.name).write_text(p.read_text())
    (bad / "clutch_gpc.c").write_text(faulty)
    fb = CBinding(build_module(bad, build_root=BUILD_ROOT), "clutch_gpc", numeric_type)
    m = compare_steps(fb, twin, inputs, u0=u0, y0=y0)
    assert m is not None and m.sample >= 0
    assert any(name == "yh" for name, _, _ in m.state) or m.outputs


def test_codegen_verify_passes_the_buffered_c_in_closed_loop_on_the_physical_plant(tmp_path):
    need_tool("cc")
    arm = "require" if have_tool("arm-linux-gnueabihf-gcc") and have_tool("qemu-arm") else "off"
    cfg = _buffered_cfg()
    c_dir = _c_dir(tmp_path, cfg)
    rep = verify_c_dir(cfg, c_dir, VerifyOptions(arm=arm, long_n=0, scale=0.2, build_root=BUILD_ROOT))
    (v,) = rep.variants
    assert v.variant.method == "buffered" and not v.problems
    assert v.scenarios and all(s.bit_exact and s.ok for s in v.scenarios)
    assert any(s.status_seen & STATUS_BUFFER_GAP for s in v.scenarios)
    if arm == "require":
        assert all(s.checked_on == "host+ARM" for s in v.scenarios)
