"""Tests for verify.targets.arm: the generated C on ARMv7-A under qemu-arm equals the twin bit for bit, and its Cortex-M4F report."""

from __future__ import annotations

import functools
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from codegen.emit.build import render_files
from codegen.base.config import load_config
from codegen.law.gpc import (
    STATUS_DELAY_CLAMPED,
    STATUS_MEASUREMENT_MISSING,
    STATUS_NONFINITE_INPUT,
    STATUS_SATURATED,
    GpcController,
)
from codegen.design.methods import design_method
from codegen.emit.context import c_real_literal
from verify.targets import arm, cortex_m4, expected, runner_io
from verify.binding.cbuild import CBuildError

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
METHOD = "gain_scheduled"
N = 4000
REAL = {"float32": np.float32, "float64": np.float64}
NUMERIC_TYPES = ("float32", "float64")
# The FMA build of the issue: NEON/VFPv4 has fused multiply-add and -ffp-contract=fast lets gcc use it.
FMA_FPU = ("-march=armv7-a", "-mfpu=neon-vfpv4", "-mfloat-abi=hard")
FMA_EXTRA = ("-ffp-contract=fast",)


def need_tool(name: str) -> str:
    """The tool's path; a test failure under CI=true when it is missing, else a skip."""
    try:
        return arm.find_tool(name)
    except arm.ToolNotFoundError as exc:
        if os.environ.get("CI") == "true":
            pytest.fail(f"required under CI=true: {exc}")
        pytest.skip(str(exc))


@functools.lru_cache(maxsize=None)
def _cfg():
    return load_config(CONFIG)


def _twin(numeric_type: str) -> GpcController:
    cfg = _cfg()
    md = design_method(cfg, METHOD, check=False, analyse=False)
    return GpcController(md.table, u_min=cfg.actuator.u_min, u_max=cfg.actuator.u_max, scheduled=True,
                         window=cfg.gpc.schedule_window, tau_source=cfg.gpc.schedule_tau,
                         dtype=REAL[numeric_type])


def _vectors(n: int = N, seed: int = 5) -> dict[str, np.ndarray]:
    """Recorded-like inputs: y around the operating range (ARX gain ~6.8 mm/V, u in 0..12 V),
    setpoint steps (some far enough to saturate both ways), tau in 0..15 with a bound that
    changes every 500 samples (so many table rows are used), 20 % lost frames, NaN and inf."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    levels = np.array([0.004, 0.012, 0.008, 0.018, 0.5, 0.010, -0.5, 0.015])
    r = levels[(k // 250) % len(levels)].astype(np.float64)
    y = np.clip(r, 0.0, 0.03) + rng.normal(0.0, 0.001, n)
    y = np.convolve(y, np.ones(5) / 5, mode="same")  # a smooth, measurement-like signal
    tau_max = np.array([0, 3, 6, 15, 2, 9, 5, 12])[(k // 500) % 8]
    tau = (rng.integers(0, 16, n) % (tau_max + 1)).astype(np.uint16)
    new = rng.random(n) >= 0.2
    for i in (97, 1203):
        y[i] = np.nan
    y[2111] = np.inf
    r[3001] = -np.inf
    r[3500] = np.nan
    return {"y": y, "tau": tau, "new": new, "r": r}


@pytest.fixture(scope="module")
def vectors() -> dict[str, np.ndarray]:
    return _vectors()


@pytest.fixture(scope="module")
def gen(tmp_path_factory) -> dict[str, Path]:
    """{numeric_type: folder with the default config's gain-scheduled C}."""
    cfg = _cfg()
    out = {}
    for nt in NUMERIC_TYPES:
        d = tmp_path_factory.mktemp(f"gen_{nt}")
        for name, text in render_files(cfg, METHOD, numeric_type=nt, analyse=False).items():
            (d / name).write_text(text)
        out[nt] = d
    return out


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("arm_build")


def _reset_point() -> dict[str, float]:
    m = _cfg().model
    return {"u0": m.u0, "y0": m.y0}


@pytest.fixture(scope="module")
def twin_out(vectors):
    return {nt: expected.twin_outputs(_twin(nt), **vectors, **_reset_point(), state=True) for nt in NUMERIC_TYPES}


def _arm_run(c_dir: Path, numeric_type: str, work: Path, vectors, **build) -> runner_io.RunnerOutputs:
    need_tool(arm.ARM_LINUX_CC)
    need_tool(arm.QEMU_ARM)
    binary = arm.cross_build(c_dir, _cfg().codegen.prefix, numeric_type, work, **build)
    return arm.run_vectors(binary, **vectors, **_reset_point(), real=numeric_type, state=True)


@pytest.fixture(scope="module")
def arm_out(gen, work, vectors):
    return {nt: _arm_run(gen[nt], nt, work, vectors) for nt in NUMERIC_TYPES}


# --- (a) ARM under qemu equals the twin ---------------------------------------

@pytest.mark.parametrize("numeric_type", NUMERIC_TYPES)
def test_arm_outputs_and_state_equal_the_twin_bit_for_bit(arm_out, twin_out, vectors, numeric_type):
    got, want = arm_out[numeric_type], twin_out[numeric_type]
    assert len(got) == N and got.real == numeric_type
    assert got.u.dtype == REAL[numeric_type] and got.state is not None
    assert expected.first_mismatch(got, want, vectors, names=("ARM", "twin")) is None
    assert np.array_equal(got.u_bits, want.u_bits)
    # The vectors reach what they are meant to: both limits, lost frames, non-finite inputs,
    # the clamp of the delay estimate and most rows of the table.
    u_min, u_max = REAL[numeric_type](_cfg().actuator.u_min), REAL[numeric_type](_cfg().actuator.u_max)
    assert (got.u == u_max).any() and (got.u == u_min).any()
    for bit in (STATUS_SATURATED, STATUS_MEASUREMENT_MISSING, STATUS_NONFINITE_INPUT, STATUS_DELAY_CLAMPED):
        assert (got.status & bit).any(), bit
    assert 0.15 < np.mean(got.status & STATUS_MEASUREMENT_MISSING != 0) < 0.25
    assert len(np.unique(got.row)) >= 10
    assert np.isfinite(got.u).all()


# --- (b) host runner equals ARM runner --------------------------------------------

@pytest.mark.parametrize("cc", ["cc", "clang"])
@pytest.mark.parametrize("numeric_type", NUMERIC_TYPES)
def test_host_runner_equals_arm_runner(gen, work, arm_out, vectors, numeric_type, cc):
    need_tool(cc)
    binary = arm.host_build(gen[numeric_type], _cfg().codegen.prefix, numeric_type, work, cc=cc)
    host = arm.run_vectors(binary, **vectors, **_reset_point(), real=numeric_type, state=True, emulator=None)
    assert expected.first_mismatch(host, arm_out[numeric_type], vectors, names=(f"host {cc}", "ARM")) is None


def test_toolchain_default_fpu_gives_the_same_bits(gen, work, arm_out, vectors):
    """Debian's default target (armv7-a+fp, -mfpu=auto) is the explicit -mfpu=vfpv3-d16."""
    out = _arm_run(gen["float32"], "float32", work, vectors, fpu_flags=("-mfloat-abi=hard",))
    assert expected.first_mismatch(out, arm_out["float32"], names=("default FPU", "vfpv3-d16")) is None


def test_cross_build_is_cached_by_content(gen, work):
    need_tool(arm.ARM_LINUX_CC)
    prefix = _cfg().codegen.prefix
    a = arm.cross_build(gen["float32"], prefix, "float32", work)
    assert arm.cross_build(gen["float32"], prefix, "float32", work) == a
    assert arm.cross_build(gen["float32"], prefix, "float32", work, extra_flags=("-DUNUSED_X=1",)) != a


# --- (c) the check can fail ---------------------------------------------------------

def _bump_s0(tables_c: Path, row: int, numeric_type: str) -> None:
    """Change S[0] of table row ``row`` by one ulp (towards +inf) in the generated tables file."""
    text = tables_c.read_text()
    pat = re.compile(rf"(/\* row {row}: d = \d+ \*/.*?/\* S \*/\s*)(-?0x[0-9a-fA-F.]+p[+-]?\d+)(f?)", re.S)
    m = pat.search(text)
    assert m is not None, f"no S of row {row} in {tables_c}"
    real = REAL[numeric_type]
    old = real(float.fromhex(m.group(2)))
    new = np.nextafter(old, real(np.inf))
    assert np.asarray(new).view(f"u{old.itemsize}") - np.asarray(old).view(f"u{old.itemsize}") == 1
    tables_c.write_text(text[:m.start(2)] + c_real_literal(float(new), numeric_type) + text[m.end(3):])


@pytest.mark.parametrize("numeric_type", NUMERIC_TYPES)
def test_one_ulp_change_of_a_coefficient_is_caught(gen, work, tmp_path, twin_out, vectors, numeric_type):
    want = twin_out[numeric_type]
    row = int(np.bincount(want.row).argmax())
    c_dir = tmp_path / "mutated"
    shutil.copytree(gen[numeric_type], c_dir)
    prefix = _cfg().codegen.prefix
    before = (c_dir / f"{prefix}_tables.c").read_text()
    _bump_s0(c_dir / f"{prefix}_tables.c", row, numeric_type)
    assert (c_dir / f"{prefix}_tables.c").read_text() != before
    got = _arm_run(c_dir, numeric_type, work, vectors)
    msg = expected.first_mismatch(got, want, vectors)
    assert msg is not None
    k = int(re.match(r"sample (\d+)", msg).group(1))
    # Not before the mutated row is first used, and u is among what differs.
    assert k >= int(np.argmax(want.row == row))
    assert want.row[k] == row and "u:" in msg


@pytest.mark.parametrize("numeric_type", NUMERIC_TYPES)
def test_fused_multiply_add_build_changes_the_bits(gen, work, twin_out, vectors, numeric_type):
    """-mfpu=neon-vfpv4 -ffp-contract=fast: gcc fuses acc - s*y into vfms, so u differs from the twin.

    This is why -ffp-contract=off is part of the contract (docs/controller-step.md, Compiler requirements).
    """
    got = _arm_run(gen[numeric_type], numeric_type, work, vectors, fpu_flags=FMA_FPU, extra_flags=FMA_EXTRA)
    msg = expected.first_mismatch(got, twin_out[numeric_type], vectors, names=("ARM FMA", "twin"))
    print(f"{numeric_type} FMA build: {msg}")
    assert msg is not None and "u:" in msg


def test_first_mismatch_reports_sample_inputs_and_hex(twin_out, vectors):
    want = twin_out["float32"]
    u = want.u.copy()
    u[7] = np.nextafter(u[7], np.float32(np.inf))
    got = runner_io.RunnerOutputs("float32", u, want.delay, want.row, want.status, want.state)
    msg = expected.first_mismatch(got, want, vectors)
    assert msg.startswith("sample 7 (y=") and "[1 of 4000 samples differ]" in msg
    assert f"twin 0x{int(want.u_bits[7]):08x}" in msg
    nan = want.u.copy()
    nan[:] = np.nan
    same = runner_io.RunnerOutputs("float32", nan, want.delay, want.row, want.status)
    assert expected.first_mismatch(same, same) is None  # the same NaN bits agree


# --- errors are clear ------------------------------------------------------------

def test_find_tool_names_the_debian_package(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(arm.ToolNotFoundError, match="apt-get install gcc-arm-linux-gnueabihf"):
        arm.find_tool(arm.ARM_LINUX_CC)


def test_cross_build_reports_compiler_failure_and_type_mismatch(gen, work):
    need_tool(arm.ARM_LINUX_CC)
    prefix = _cfg().codegen.prefix
    with pytest.raises(CBuildError, match="exit status"):
        arm.cross_build(gen["float32"], prefix, "float32", work, extra_flags=("-mfpu=no-such-fpu",))
    with pytest.raises(ValueError, match="declares float32"):
        arm.cross_build(gen["float32"], prefix, "float64", work)
    with pytest.raises(FileNotFoundError):
        arm.cross_build(gen["float32"], "no_such_prefix", None, work)
    with pytest.raises(ValueError, match="not a C identifier"):
        arm.cross_build(gen["float32"], "bad-name", None, work)


def test_runner_rejects_a_stimulus_of_the_other_real_type(gen, work, vectors):
    need_tool(os.environ.get("CC") or "cc")
    binary = arm.host_build(gen["float32"], _cfg().codegen.prefix, "float32", work)
    stim = runner_io.encode_stimulus(**vectors, real="float64")
    with pytest.raises(runner_io.RunnerError, match="exit status 2.*real size"):
        arm.run_on_host(binary, stim)
    with pytest.raises(runner_io.RunnerError, match="exit status 2.*inside a record"):
        arm.run_on_host(binary, runner_io.encode_stimulus(**vectors, real="float32")[:-3])
    with pytest.raises(runner_io.RunnerError, match="not an ARM"):
        arm.run_on_qemu(binary, stim)


def test_stimulus_and_response_layout():
    stim = runner_io.encode_stimulus([1.5], [3], [True], [2.0], u0=0.25, y0=0.5, real="float32")
    assert stim[:4] == b"GPCI" and len(stim) == 16 + 2 * 12
    assert stim[16:20] == bytes([1, 0, 0, 0])  # reset record: kind 1
    assert stim[28:32] == bytes([0, 1, 3, 0])  # step record: kind 0, new, tau = 3 little-endian
    assert np.frombuffer(stim[32:40], "<f4").tolist() == [1.5, 2.0]
    with pytest.raises(ValueError, match="one length"):
        runner_io.encode_stimulus([1.0, 2.0], [0], [True], [0.0])
    with pytest.raises(ValueError, match="0..65535"):
        runner_io.encode_stimulus([1.0], [70000], [True], [0.0])
    with pytest.raises(runner_io.RunnerError, match="whole number"):
        runner_io.decode_outputs(b"GPCO" + bytes([1, 0, 4, 0]) + bytes(16) + bytes(5))
    with pytest.raises(runner_io.RunnerError, match="magic"):
        runner_io.decode_outputs(b"XXXX" + bytes(20))


# --- (d) Cortex-M4F report ------------------------------------------------------

@pytest.mark.parametrize("numeric_type", NUMERIC_TYPES)
def test_cortex_m4_report_has_sizes_and_step_stack(gen, tmp_path, numeric_type):
    need_tool(cortex_m4.CORTEX_M4_CC)
    need_tool("arm-none-eabi-size")
    prefix = _cfg().codegen.prefix
    rep = cortex_m4.cortex_m4_report(gen[numeric_type], prefix, tmp_path)
    print(rep.format())
    code, tables = rep.objects[f"{prefix}.o"], rep.objects[f"{prefix}_tables.o"]
    assert code.text > 0
    assert tables.rodata > 0 and tables.text == 0
    assert rep.total.data == 0 and rep.total.bss == 0  # no global mutable state
    assert rep.step_stack > 0 and rep.step_stack_kind == "static"
    assert f"{prefix}_step" in rep.format()
    assert rep.instance_bytes is not None and rep.instance_bytes > 0
    if numeric_type == "float32":
        # Single precision in the FPU: no soft-float call. At -Os GCC may keep is_finite out of line
        # (four call sites); it is a leaf without a frame, so the figure is still the whole stack.
        assert {c.rsplit(":", 1)[-1] for c in rep.step_callees} <= {f"{prefix}_is_finite"}
        assert all(rep.stack[c.rsplit(":", 1)[-1]] == (0, "static") for c in rep.step_callees)
