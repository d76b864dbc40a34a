"""reset with a non-finite u0/y0, or u0 outside the limits: the C and the twin fall back alike, bit for bit.

Every method in both real types is reset with NaN and ±inf in u0 and in y0
and with u0 beyond either limit, then stepped; verify.binding.twin.compare_steps
compares the instance struct after the reset and outputs and struct after
every step as raw bits. Faults injected into the rendered C (the fallback
removed, the clamp removed, the once-only report removed) make the same
comparison fail.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from tools import need_tool

from codegen.emit.build import render_files, render_output
from codegen.base.config import load_config
from codegen.law.gpc import STATUS_RESET_FALLBACK
from verify.binding.cbuild import build_module
from verify.binding.twin import REAL, CBinding, compare_steps, make_twin

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
METHODS = {"gain_scheduled": "clutch_gpc_gs", "average": "clutch_gpc_avg", "identification": "clutch_gpc_id",
           "buffered": "clutch_gpc_buf"}
NAN, INF = math.nan, math.inf


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG)


@pytest.fixture(scope="module")
def modules(cfg, tmp_path_factory):
    """One cffi module per real type holding the four methods."""
    need_tool()
    out = {}
    for nt in ("float32", "float64"):
        c_dir = tmp_path_factory.mktemp(nt)
        for name, text in render_output(cfg, True, analyse=False, numeric_type=nt).items():
            (c_dir / name).write_text(text)
        out[nt] = build_module(c_dir, build_root=tmp_path_factory.mktemp("cffi"))
    return out


def _cases(cfg):
    u0, y0 = cfg.model.u0, cfg.model.y0
    lo, hi = cfg.actuator.u_min, cfg.actuator.u_max
    return [  # (u0, y0, fallback?)
        (NAN, y0, True), (u0, NAN, True), (INF, y0, True), (-INF, y0, True), (u0, INF, True), (u0, -INF, True),
        (NAN, INF, True), (hi + 1.0, y0, True), (lo - 1.0, 0.25, True), (hi, y0, False), (lo, y0, False),
        (u0, y0, False),
    ]


def _inputs(n: int = 40):
    rng = np.random.default_rng(7)
    return [(float(rng.normal(0.0, 1e-3)), int(rng.integers(0, 8)), bool(rng.random() < 0.8), 2e-3)
            for _ in range(n)]


@pytest.mark.parametrize("nt", ["float32", "float64"])
@pytest.mark.parametrize("method", list(METHODS))
def test_c_and_twin_fall_back_alike_bit_for_bit(cfg, modules, method, nt):
    b = CBinding(modules[nt], METHODS[method], nt)
    twin = make_twin(cfg, method, nt)
    real = REAL[nt]
    for u0, y0, fallback in _cases(cfg):
        m = compare_steps(b, twin, _inputs(), u0=u0, y0=y0)
        assert m is None, f"reset({u0}, {y0}): {m.message()}"
        # What the header promises, read from the C itself.
        b.reset(u0, y0)
        assert b.inst.status == (STATUS_RESET_FALLBACK if fallback else 0)
        assert all(math.isfinite(v) for v in (b.inst.u_prev, b.inst.r_prev, *b.inst.yh))
        assert cfg.actuator.u_min <= b.inst.u_prev <= cfg.actuator.u_max
        if not (math.isfinite(u0) and math.isfinite(y0)):
            assert real(b.inst.u_prev) == real(cfg.model.u0) and real(b.inst.yh[0]) == real(cfg.model.y0)
        b.x.y, b.x.tau, b.x.new_measurement, b.x.r = 0.0, 1, True, 0.0
        b.step_fn(b.inst, b.x, b.out)
        assert bool(b.out.status & STATUS_RESET_FALLBACK) == fallback  # reported by the first step ...
        assert not b.inst.status & STATUS_RESET_FALLBACK
        b.step_fn(b.inst, b.x, b.out)
        assert not b.out.status & STATUS_RESET_FALLBACK  # ... and by no later one


def test_init_is_a_reset_to_the_operating_point(cfg, modules):
    b = CBinding(modules["float32"], METHODS["gain_scheduled"], "float32")
    b.reset(NAN, NAN)
    after_fallback = b.inst_buf[:]
    b.init()
    assert b.inst.status == 0
    b.inst.status = STATUS_RESET_FALLBACK  # the only field the fallback sets differently
    assert b.inst_buf[:] == after_fallback


def test_twin_reset_without_arguments_is_the_operating_point(cfg):
    twin = make_twin(cfg, "gain_scheduled", "float64")
    twin.reset()
    assert (twin.u_prev, twin.yh[0], twin.status) == (cfg.model.u0, cfg.model.y0, 0)
    twin.reset(NAN, 1.0)
    assert (twin.u_prev, twin.yh[0], twin.r_prev, twin.status) == (cfg.model.u0, cfg.model.y0, cfg.model.y0,
                                                                   STATUS_RESET_FALLBACK)
    twin.reset(cfg.actuator.u_max * 2.0, 1.0)
    assert (twin.u_prev, twin.yh[0], twin.status) == (cfg.actuator.u_max, 1.0, STATUS_RESET_FALLBACK)


# --- the comparison fails when the C's fallback is broken ------------------------------

_PREFIX = "clutch_gpc"


def _faults():
    p = _PREFIX
    return {
        "fallback removed": (f"        u_start = {p}_tables.u0;\n        y_start = {p}_tables.y0;\n", ""),
        "clamp at u_max removed": (f"        u_start = {p}_tables.u_max;\n", ""),
        "report once removed": ("    out->status = status | reported;\n",
                                "    out->status = status;\n    (void)reported;\n"),
    }


@pytest.mark.parametrize("fault", list(_faults()))
def test_the_comparison_fails_when_the_c_fallback_is_broken(cfg, tmp_path, fault):
    need_tool()
    files = render_files(cfg, "gain_scheduled", _PREFIX, numeric_type="float32", analyse=False)
    old, new = _faults()[fault]
    c = files[f"{_PREFIX}.c"]
    assert c.count(old) == 1, fault
    files[f"{_PREFIX}.c"] = c.replace(old, new)
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    b = CBinding(build_module(tmp_path, build_root=tmp_path / "cffi"), _PREFIX, "float32")
    twin = make_twin(cfg, "gain_scheduled", "float32")
    # The fault is invisible from a reset inside the limits ...
    assert compare_steps(b, twin, _inputs(), u0=cfg.model.u0, y0=cfg.model.y0) is None
    # ... and shows from the resets it breaks.
    bad = {"fallback removed": (NAN, INF), "clamp at u_max removed": (cfg.actuator.u_max + 1.0, cfg.model.y0),
           "report once removed": (NAN, cfg.model.y0)}[fault]
    m = compare_steps(b, twin, _inputs(), u0=bad[0], y0=bad[1])
    assert m is not None, fault
    if fault == "report once removed":
        assert m.sample == 0 and [f for f, _, _ in m.outputs] == ["status"] and not m.state
    else:
        assert m.sample == -1 and "after reset" in m.message() and "u_prev" in [f for f, _, _ in m.state]
