"""Tests for the fixed-point variant on the targets: ARMv7 (qemu-user) and the Cortex-M PIL bit-exact with the
integer twin, integer code only on a Cortex-M0+ (verify.coverage.objects), and a one-count fault caught.

Real tools only (arm-linux-gnueabihf-gcc + qemu-arm, arm-none-eabi-gcc + qemu-system-arm, the host cc):
under CI=true a missing one is a failure, else the test is skipped.
"""

from __future__ import annotations

import functools
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen.emit.build import render_files
from codegen.base.config import load_config
from codegen.law.gpc import STATUS_DELAY_CLAMPED, STATUS_MEASUREMENT_MISSING, STATUS_SATURATED
from codegen.law.gpc_fixed import STATUS_INPUT_RANGE
from verify.targets import arm, cortex_m4, expected, pil, runner_io
from verify.binding.cbuild import STRICT_FLAGS, build_module
from verify.binding.numeric import codec_of
from verify.coverage.objects import FLOAT_HELPER, check_objects
from verify.targets.pil import build as pbuild
from verify.sil.scenarios import default_scenarios
from verify.sil.loop import make_plant, run_sil
from verify.binding.twin import CBinding, make_twin

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
BUILD_ROOT = ROOT / "build" / "cffi"
METHOD = "gain_scheduled"
SCENARIOS = ("step_up", "prbs", "saturation", "loss_30", "faults")
SCALE = 0.3
N_EXTREME = 1500
M0PLUS = ("-mcpu=cortex-m0plus", "-mthumb", "-mfloat-abi=soft", "-std=c99", "-ffp-contract=off")


def need_tool(name: str) -> str:
    """The tool's path; a test failure under CI=true when it is missing, else a skip."""
    try:
        return arm.find_tool(name)
    except arm.ToolNotFoundError as exc:
        if os.environ.get("CI") == "true":
            pytest.fail(f"required under CI=true: {exc}")
        pytest.skip(str(exc))


def _need_pil() -> None:
    for tool in (pbuild.BARE_CC, pbuild.BARE_NM, pbuild.BARE_OBJDUMP, pbuild.BARE_SIZE, pbuild.QEMU_SYSTEM_ARM,
                 pbuild.HOST_CC):
        need_tool(tool)


@functools.lru_cache(maxsize=None)
def _cfg():
    return load_config(CONFIG)


def _twin():
    return make_twin(_cfg(), METHOD, "fixed")


def _reset() -> dict[str, int]:
    """The reset of the SIL loop, in counts (the twin's codec)."""
    codec = codec_of(_twin())
    return {"u0": codec.u_arg(_cfg().model.u0), "y0": codec.y_arg(_cfg().model.y0)}


@pytest.fixture(scope="module")
def gen(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("fixed_gen")
    for name, text in render_files(_cfg(), METHOD, _cfg().codegen.prefix, numeric_type="fixed",
                                   analyse=False).items():
        (d / name).write_text(text)
    assert "typedef int32_t clutch_gpc_real_t;" in (d / "clutch_gpc.h").read_text()
    return d


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fixed_build")


@pytest.fixture(scope="module")
def sil(gen):
    """{scenario: SilRun} of the fixed-point C on the host, bit-exact with the twin (the recorded runs)."""
    need_tool(os.environ.get("CC") or "cc")
    prefix = _cfg().codegen.prefix
    b = CBinding(build_module(gen, prefixes=[prefix], build_root=BUILD_ROOT), prefix, "fixed")
    m = _cfg().model
    runs = {}
    for sc in default_scenarios(_cfg(), long_n=0, only=SCENARIOS, scale=SCALE):
        run = run_sil(b, _twin(), make_plant(_cfg()), sc, u0=m.u0, y0=m.y0)
        assert run.bit_exact, (sc.name, run.mismatch and run.mismatch.message())
        assert run.y_in.dtype == np.int32 and run.outputs["u"].dtype.kind == "i"
        runs[sc.name] = run
    return runs


def _vectors(run) -> dict[str, np.ndarray]:
    return {"y": run.y_in, "tau": run.tau, "new": run.new, "r": run.r_in}


def _recorded(run) -> runner_io.RunnerOutputs:
    """The recorded twin outputs and states of a SIL run in the runner's form (as verify.suite does)."""
    o = run.outputs
    return runner_io.RunnerOutputs("fixed", o["u"], o["delay"], o["row"], o["status"], run.states)


@pytest.fixture(scope="module")
def extreme() -> dict[str, np.ndarray]:
    """Counts over the whole word: inside and outside the stated y/r ranges (INPUT_RANGE), both signs at full
    scale (every sign case of the products), tau in 0..15 under a moving bound and 65535 (clamped delays),
    20 % lost frames."""
    fmt = _twin().fmt
    rng = np.random.default_rng(13)
    n = N_EXTREME
    k = np.arange(n)
    hi = fmt.y_max
    level = np.array([0.02, -0.02, 0.3, -0.3, 0.9, -0.9, 0.05, 0.0])[(k // 100) % 8]
    y = np.clip(np.round(level * hi + rng.normal(0.0, 0.002 * hi, n)), -2**31, 2**31 - 1).astype(np.int64)
    r = np.round(np.array([0.03, -0.02, 0.6, -0.6, 0.01, 1.0, -1.0, 0.0])[(k // 150) % 8] * hi).astype(np.int64)
    y[[50, 700, 1200]] = [2**31 - 1, -2**31, hi + 1]
    r[[300, 900]] = [fmt.r_max + 1, -2**31]
    tau_max = np.array([0, 3, 6, 15, 2, 9, 5, 12])[(k // 180) % 8]  # a bound that moves: many table rows
    tau = (rng.integers(0, 16, n) % (tau_max + 1)).astype(np.uint16)
    tau[[400, 401, 1000]] = 65535
    new = rng.random(n) >= 0.2
    return {"y": y.astype(np.int32), "tau": tau, "new": new, "r": r.astype(np.int32)}


@pytest.fixture(scope="module")
def extreme_want(extreme):
    want = expected.twin_outputs(_twin(), **extreme, **_reset(), state=True)
    seen = int(np.bitwise_or.reduce(want.status))
    for bit in (STATUS_SATURATED, STATUS_MEASUREMENT_MISSING, STATUS_DELAY_CLAMPED, STATUS_INPUT_RANGE):
        assert seen & bit, bit
    assert (want.u == _twin().u_max).any() and (want.u == _twin().u_min).any()
    assert len(np.unique(want.row)) >= 10
    return want


# --- ARMv7 under qemu-user ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def armv7(gen, work) -> Path:
    need_tool(arm.ARM_LINUX_CC)
    need_tool(arm.QEMU_ARM)
    return arm.cross_build(gen, _cfg().codegen.prefix, "fixed", work)


def test_armv7_replays_the_recorded_runs_and_extreme_counts_bit_for_bit(armv7, sil, extreme, extreme_want):
    for name, run in sil.items():
        got = arm.run_vectors(armv7, **_vectors(run), **_reset(), real="fixed", state=True)
        assert got.real == "fixed" and got.u.dtype == np.int32 and got.state is not None
        assert expected.first_mismatch(got, _recorded(run), _vectors(run), names=("ARM", "twin")) is None, name
    got = arm.run_vectors(armv7, **extreme, **_reset(), real="fixed", state=True)
    assert expected.first_mismatch(got, extreme_want, extreme) is None
    assert np.array_equal(got.u_bits, extreme_want.u_bits)


def test_host_runner_agrees_and_the_runner_refuses_the_other_kind_of_values(gen, work, extreme, extreme_want):
    need_tool(os.environ.get("CC") or "cc")
    prefix = _cfg().codegen.prefix
    host = arm.host_build(gen, prefix, "fixed", work)
    got = arm.run_vectors(host, **extreme, **_reset(), real="fixed", state=True, emulator=None)
    assert expected.first_mismatch(got, extreme_want) is None
    # A float32 stimulus has the same value size; the fixed-point flag keeps them apart, both ways.
    with pytest.raises(runner_io.RunnerError, match="exit status 2.*not in fixed-point counts"):
        arm.run_on_host(host, runner_io.encode_stimulus([0.0], [0], [True], [0.0], real="float32"))
    float_dir = gen.parent / "float32_for_flags"
    if not float_dir.exists():
        float_dir.mkdir()
        for name, text in render_files(_cfg(), METHOD, prefix, numeric_type="float32", analyse=False).items():
            (float_dir / name).write_text(text)
    float_host = arm.host_build(float_dir, prefix, "float32", work)
    with pytest.raises(runner_io.RunnerError, match="exit status 2.*unknown stimulus flags"):
        arm.run_on_host(float_host, runner_io.encode_stimulus([0], [0], [True], [0], real="fixed"))
    with pytest.raises(ValueError, match="declares fixed"):
        arm.cross_build(gen, prefix, "float32", work)


def test_fixed_stimulus_layout_and_refusals():
    stim = runner_io.encode_stimulus(np.array([-5, 7], np.int32), [3, 0], [True, False], [2**31 - 1, -2**31],
                               u0=-1, y0=2, real="fixed")
    head = np.frombuffer(stim[:16], dtype=[("m", "S4"), ("v", "<u2"), ("size", "<u2"), ("flags", "<u4"),
                                           ("res", "<u4")])[0]
    assert head["m"] == b"GPCI" and head["size"] == 4 and head["flags"] == 4 and len(stim) == 16 + 3 * 12
    assert np.frombuffer(stim[20:28], "<i4").tolist() == [-1, 2]      # the reset, in counts
    assert np.frombuffer(stim[32:40], "<i4").tolist() == [-5, 2**31 - 1]
    assert np.frombuffer(stim[44:52], "<i4").tolist() == [7, -2**31]
    short = runner_io.encode_stimulus(np.array([1], np.int16), [0], [True], np.array([-1], np.int16), real="fixed")
    assert np.frombuffer(short[:16], "<u2")[3] == 2 and len(short) == 16 + 2 * 8
    with pytest.raises(ValueError, match="integer count"):
        runner_io.encode_stimulus([0], [0], [True], [0], u0=0.0, real="fixed")   # volts are never taken for counts
    with pytest.raises(ValueError, match="integer counts"):
        runner_io.encode_stimulus([0.5], [0], [True], [0], real="fixed")
    with pytest.raises(ValueError, match="outside the 32-bit word"):
        runner_io.encode_stimulus([2**31], [0], [True], [0], real="fixed")
    with pytest.raises(ValueError, match="outside the 16-bit word"):
        runner_io.encode_stimulus([40000], [0], [True], [0], real="fixed", word=16)


# --- Cortex-M under qemu-system-arm ------------------------------------------------------------------

@pytest.mark.parametrize("target", ["cortex-m0", "cortex-m3"])
def test_pil_replays_the_recorded_runs_bit_for_bit_with_figures(gen, work, sil, target):
    _need_pil()
    prefix = _cfg().codegen.prefix
    for name, run in sil.items():
        rep = pil.pil_report(gen, prefix, "fixed", [target], vectors=_vectors(run), expected=_recorded(run),
                             **_reset(), work_dir=work, count=name == "prbs")
        t = rep[target]
        assert rep.ok and t.bit_exact, (name, t.error, t.mismatch)
        assert t.samples == run.n and t.numeric_type == "fixed"
        assert t.sizes.text > 0 and t.sizes.rodata > 0 and t.sizes.data == 0 and t.sizes.bss == 0
        assert t.step_stack > 0 and t.step_stack_kind == "static" and 0 < t.step_stack_measured < 1024
        callees = {c.rsplit(":", 1)[-1] for c in t.step_callees}  # a static callee is named file:function
        assert not any(FLOAT_HELPER.fullmatch(c) for c in callees), callees
        if name == "prbs":
            lo, mean, hi = t.instructions
            assert 0 < lo <= mean <= hi
            text = rep.format()
            assert f"| {target} |" in text and "bit-exact" in text and f"{mean:.1f}" in text
    if target == "cortex-m0":
        # The Thumb-1 multiply-subtract is inline there: no call of libgcc's 64 x 64-bit multiply, nor any other.
        assert "__aeabi_lmul" not in callees and f"{prefix}_mul" not in callees, callees


def test_every_pil_target_equals_the_twin_on_extreme_counts(gen, work, extreme, extreme_want):
    _need_pil()
    prefix = _cfg().codegen.prefix
    rep = pil.pil_report(gen, prefix, "fixed", pil.DEFAULT_TARGETS, vectors=extreme, twin=_twin(), **_reset(),
                         work_dir=work)
    print(rep.format())
    assert [t.target for t in rep.targets] == list(pil.DEFAULT_TARGETS)
    for t in rep.targets:
        assert t.bit_exact, (t.target, t.error, t.mismatch)
        assert t.instructions is not None and t.sizes is not None and t.step_stack_measured is not None
    # The whole M0 image (runner, newlib-nano, controller) holds no floating-point routine.
    b = pil.build_pil(gen, prefix, "cortex-m0", "fixed", work)
    out = subprocess.run([pbuild.find_tool(pbuild.BARE_NM), str(b.elf)], capture_output=True, text=True,
                         check=True).stdout
    names = [line.split()[-1] for line in out.splitlines() if line.strip()]
    assert "__aeabi_uidiv" in names and not [n for n in names if FLOAT_HELPER.fullmatch(n)]


def _bump_s0(tables_c: Path, row: int) -> None:
    """S[0] of table row ``row`` plus one count, in the generated tables file."""
    text = tables_c.read_text()
    m = re.search(rf"/\* row {row}: d = \d+ \*/.*?/\* S \*/\s*(-?\d+)", text, re.S)
    assert m is not None, f"no S of row {row} in {tables_c}"
    tables_c.write_text(text[:m.start(1)] + str(int(m.group(1)) + 1) + text[m.end(1):])


def test_one_count_change_of_a_coefficient_is_caught_on_the_targets(gen, work, tmp_path, sil, armv7):
    _need_pil()
    prefix = _cfg().codegen.prefix
    run = sil["prbs"]
    want = _recorded(run)
    row = int(np.bincount(want.row).argmax())
    c_dir = tmp_path / "mutated"
    shutil.copytree(gen, c_dir)
    _bump_s0(c_dir / f"{prefix}_tables.c", row)
    got = pil.run_pil(c_dir, prefix, "cortex-m0", **_vectors(run), **_reset(), work_dir=work)
    msg = expected.first_mismatch(got, want, _vectors(run), names=("cortex-m0", "twin"))
    assert msg is not None and "u:" in msg
    k = int(re.match(r"sample (\d+)", msg).group(1))
    assert want.row[k] == row
    mutated_arm = arm.cross_build(c_dir, prefix, "fixed", work)
    got = arm.run_vectors(mutated_arm, **_vectors(run), **_reset(), real="fixed", state=True)
    assert expected.first_mismatch(got, want) is not None


# --- integer code only -----------------------------------------------------------------------------

@pytest.mark.parametrize("opt", ["-O2", "-Os"])
def test_cortex_m0plus_build_is_warning_free_and_references_no_float_helper(gen, tmp_path, opt):
    cc, nm = need_tool(pbuild.BARE_CC), need_tool(pbuild.BARE_NM)
    prefix = _cfg().codegen.prefix
    undefined = set()
    for name in (f"{prefix}.c", f"{prefix}_tables.c"):
        obj = tmp_path / (Path(name).stem + ".o")
        proc = subprocess.run([cc, *M0PLUS, opt, *STRICT_FLAGS, "-I", str(gen), "-c", str(gen / name), "-o", str(obj)],
                              capture_output=True, text=True)
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr
        out = subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True, check=True).stdout
        undefined |= {line.split()[-1] for line in out.splitlines() if line.strip()}
    assert not [n for n in undefined if n.startswith(("__aeabi_f", "__aeabi_d")) or FLOAT_HELPER.fullmatch(n)]
    # __gnu_thumb1_case_*: libgcc's table jump of a switch (Thumb-1 has no tbb); integer only.
    assert {n for n in undefined if not n.startswith("__gnu_thumb1_case_")} <= \
        {"__aeabi_uidiv", "memset", "memcpy", f"{prefix}_tables"}, undefined


def _inject_float(src: Path, dst: Path) -> None:
    shutil.copytree(src, dst)
    c = dst / f"{_cfg().codegen.prefix}.c"
    text = c.read_text()
    old = "    out->u = u;\n"
    assert text.count(old) == 1
    c.write_text(text.replace(old, f"    out->u = ({_cfg().codegen.prefix}_real_t)((float)u * 0.75f);\n"))


def test_object_rules_pass_the_fixed_c_and_catch_an_injected_float_multiply(gen, tmp_path):
    need_tool("cc")
    targets = ["host"]
    if shutil.which(pbuild.BARE_CC) or os.environ.get("CI") == "true":
        for tool in (pbuild.BARE_CC, pbuild.BARE_NM, pbuild.BARE_OBJDUMP, pbuild.BARE_SIZE):
            need_tool(tool)
        targets += ["cortex-m4f", "cortex-m0plus"]
    prefix = _cfg().codegen.prefix
    for target in targets:
        rep = check_objects(gen, prefix, target)
        assert rep.ok and rep.numeric_type == "fixed", (target, rep.violations)
        assert rep.float_helpers == () and rep.fpu_instructions == ()
    bad = tmp_path / "float_injected"
    _inject_float(gen, bad)
    for target in targets:
        rep = check_objects(bad, prefix, target)
        assert not rep.ok, target
        if target == "cortex-m0plus":   # soft float: helpers
            assert "__aeabi_fmul" in rep.float_helpers and "floating-point helper" in " ".join(rep.violations)
        else:                           # an FPU: its instructions
            assert rep.fpu_instructions and "FPU instruction" in " ".join(rep.violations), rep.violations
            assert all(f"{prefix}.c: {prefix}_step)" in f for f in rep.fpu_instructions), rep.fpu_instructions
    # The rule is the fixed point's: the float32 C calls soft-float helpers on the M0+ and passes.
    if "cortex-m0plus" in targets:
        f32 = tmp_path / "float32"
        f32.mkdir()
        for name, text in render_files(_cfg(), METHOD, prefix, numeric_type="float32", analyse=False).items():
            (f32 / name).write_text(text)
        rep = check_objects(f32, prefix, "cortex-m0plus")
        assert rep.ok and rep.numeric_type == "float32" and "__aeabi_fmul" in rep.undefined


def test_cortex_m4_report_of_the_fixed_variant(gen, tmp_path):
    need_tool(cortex_m4.CORTEX_M4_CC)
    need_tool("arm-none-eabi-size")
    prefix = _cfg().codegen.prefix
    rep = cortex_m4.cortex_m4_report(gen, prefix, tmp_path)
    assert rep.total.text > 0 and rep.total.rodata > 0 and rep.total.data == 0 and rep.total.bss == 0
    assert rep.step_stack > 0 and rep.step_stack_kind == "static" and rep.instance_bytes > 0
    assert not any(FLOAT_HELPER.fullmatch(c.rsplit(":", 1)[-1]) for c in rep.step_callees)
