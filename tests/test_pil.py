"""Tests for verify.targets.pil: the generated C bare-metal on Cortex-M0/M3/M4F/M7 under qemu-system-arm equals the twin bit for bit."""

from __future__ import annotations

import functools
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
)
from codegen.emit.context import c_real_literal
from verify.targets import arm, expected, pil, runner_io
from verify.targets.pil import build as pbuild
from verify.binding.twin import make_twin

from tools import need_tool

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
METHOD = "gain_scheduled"
N = 2000
REAL = {"float32": np.float32, "float64": np.float64}
TARGETS = pil.DEFAULT_TARGETS  # cortex-m4f, cortex-m7, cortex-m3, cortex-m0
CASES = [(t, "float32") for t in TARGETS] + [(t, "float64") for t in TARGETS]


def _need_tools(count: bool = False) -> None:
    for tool in (pbuild.BARE_CC, pbuild.BARE_NM, pbuild.BARE_OBJDUMP, pbuild.BARE_SIZE, pbuild.QEMU_SYSTEM_ARM):
        need_tool(tool)
    if count:
        need_tool(pbuild.HOST_CC)


@functools.lru_cache(maxsize=None)
def _cfg():
    return load_config(CONFIG)


def _reset_point() -> dict[str, float]:
    m = _cfg().model
    return {"u0": m.u0, "y0": m.y0}


def _vectors(n: int = N, seed: int = 11) -> dict[str, np.ndarray]:
    """Closed-loop-like inputs: a smooth y around the setpoint (ARX gain ~6.8 mm/V), setpoint steps of
    which some saturate the command both ways, tau in 0..15 with a bound that changes every 250 samples
    (many table rows), 20 % lost frames, NaN, ±inf, a float32 overflow and a saturated tau (65535)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    levels = np.array([0.004, 0.012, 0.008, 0.018, 0.5, 0.010, -0.5, 0.015])
    r = levels[(k // 125) % len(levels)].astype(np.float64)
    y = np.clip(r, 0.0, 0.03) + rng.normal(0.0, 0.001, n)
    y = np.convolve(y, np.ones(5) / 5, mode="same")
    tau_max = np.array([0, 3, 6, 15, 2, 9, 5, 12])[(k // 250) % 8]
    tau = (rng.integers(0, 16, n) % (tau_max + 1)).astype(np.uint16)
    new = rng.random(n) >= 0.2
    y[[97, 1203]] = np.nan
    y[1511] = np.inf
    y[1777] = 1e39  # finite in float64, inf in float32
    r[1301] = -np.inf
    r[1650] = np.nan
    tau[1900] = 65535
    return {"y": y, "tau": tau, "new": new, "r": r}


@pytest.fixture(scope="module")
def vectors() -> dict[str, np.ndarray]:
    return _vectors()


@pytest.fixture(scope="module")
def gen(tmp_path_factory) -> dict[str, Path]:
    """{numeric_type: folder with the default config's gain-scheduled C}."""
    out = {}
    for nt in REAL:
        d = tmp_path_factory.mktemp(f"pil_gen_{nt}")
        for name, text in render_files(_cfg(), METHOD, numeric_type=nt, analyse=False).items():
            (d / name).write_text(text)
        out[nt] = d
    return out


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("pil_build")


@pytest.fixture(scope="module")
def twin_out(vectors):
    return {nt: expected.twin_outputs(make_twin(_cfg(), METHOD, nt), **vectors, **_reset_point(), state=True)
            for nt in REAL}


@pytest.fixture(scope="module")
def runs(gen, work, vectors):
    """{(target, numeric_type): PilRun} with instruction counts, computed once each."""
    cache: dict[tuple[str, str], pil.PilRun] = {}

    def get(target: str, nt: str) -> pil.PilRun:
        if (target, nt) not in cache:
            _need_tools(count=True)
            cache[target, nt] = pil.run_pil_measured(gen[nt], _cfg().codegen.prefix, target, **vectors,
                                                     **_reset_point(), real=nt, work_dir=work)
        return cache[target, nt]

    return get


# --- (a) every target equals the twin, outputs and state ------------------------------

@pytest.mark.parametrize(("target", "numeric_type"), CASES)
def test_pil_outputs_and_state_equal_the_twin_bit_for_bit(runs, twin_out, vectors, target, numeric_type):
    run = runs(target, numeric_type)
    got, want = run.outputs, twin_out[numeric_type]
    assert len(got) == N and got.real == numeric_type and got.state is not None
    assert expected.first_mismatch(got, want, vectors, names=(target, "twin")) is None
    assert np.array_equal(got.u_bits, want.u_bits)
    # The vectors reach what they are meant to on this target too.
    u_min, u_max = REAL[numeric_type](_cfg().actuator.u_min), REAL[numeric_type](_cfg().actuator.u_max)
    assert (got.u == u_max).any() and (got.u == u_min).any()
    for bit in (STATUS_SATURATED, STATUS_MEASUREMENT_MISSING, STATUS_NONFINITE_INPUT, STATUS_DELAY_CLAMPED):
        assert (got.status & bit).any(), bit
    assert len(np.unique(got.row)) >= 10
    assert np.isfinite(got.u).all()


def test_run_pil_returns_the_runner_outputs_of_verify_arm(gen, work, vectors, runs):
    _need_tools()
    got = pil.run_pil(gen["float32"], _cfg().codegen.prefix, "mps2-an386", **vectors, **_reset_point(),
                      work_dir=work)
    assert isinstance(got, runner_io.RunnerOutputs)
    assert expected.first_mismatch(got, runs("cortex-m4f", "float32").outputs) is None


# --- (b) a one-ulp change and a contracted build are caught -----------------------------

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


@pytest.mark.parametrize("target", ["cortex-m4f", "cortex-m0"])
def test_one_ulp_change_of_a_coefficient_is_caught(gen, work, tmp_path, twin_out, vectors, target):
    _need_tools()
    want = twin_out["float32"]
    row = int(np.bincount(want.row).argmax())
    c_dir = tmp_path / "mutated"
    shutil.copytree(gen["float32"], c_dir)
    prefix = _cfg().codegen.prefix
    _bump_s0(c_dir / f"{prefix}_tables.c", row, "float32")
    got = pil.run_pil(c_dir, prefix, target, **vectors, **_reset_point(), work_dir=work)
    msg = expected.first_mismatch(got, want, vectors, names=(target, "twin"))
    assert msg is not None
    k = int(re.match(r"sample (\d+)", msg).group(1))
    assert want.row[k] == row and "u:" in msg


def test_fused_multiply_add_on_the_m4f_changes_the_bits(gen, work, twin_out, vectors):
    """-ffp-contract=fast lets gcc fuse acc - s*y into the FPv4's vfms: the C no longer is the twin."""
    _need_tools()
    got = pil.run_pil(gen["float32"], _cfg().codegen.prefix, "cortex-m4f", **vectors, **_reset_point(),
                      work_dir=work, extra_flags=("-ffp-contract=fast",))
    msg = expected.first_mismatch(got, twin_out["float32"], vectors, names=("M4F FMA", "twin"))
    assert msg is not None and "u:" in msg


# --- (c) instructions per step, sizes, stack ----------------------------------------------

def test_instruction_counts_are_positive_and_the_fpu_is_far_cheaper(runs):
    stats = {(t, nt): runs(t, nt).instruction_stats for t, nt in CASES}
    for key, (lo, mean, hi) in stats.items():
        assert 0 < lo <= mean <= hi, key
        assert len(runs(*key).instructions) == N
    m4, m0 = stats["cortex-m4f", "float32"], stats["cortex-m0", "float32"]
    assert 5 * m4[2] < m0[0], (m4, m0)  # the slowest hard-float step beats the fastest soft-float one
    # float64 is hardware on the M7 (FPv5-D16), libgcc's soft double on the M4F (FPv4-SP).
    assert 5 * stats["cortex-m7", "float64"][2] < stats["cortex-m4f", "float64"][0]


def test_instruction_counter_agrees_with_qemus_single_step_trace(gen, work, tmp_path, vectors):
    """An independent count: -singlestep -d exec logs every instruction; count from the step's entry to its return."""
    _need_tools(count=True)
    b = pil.build_pil(gen["float32"], _cfg().codegen.prefix, "cortex-m4f", "float32", work)
    short = {k: v[:6] for k, v in vectors.items()}
    stim = runner_io.encode_stimulus(**short, **_reset_point(), real="float32", state=True)
    log = tmp_path / "exec.log"
    traced = pil.run_image(b, stim, count=True, work_dir=work,
                           extra_args=("-singlestep", "-d", "exec,nochain", "-D", str(log)))
    plain = pil.run_image(b, stim, count=True, work_dir=work)
    pcs = [int(m.group(1), 16) for m in re.finditer(r"Trace [^\[]*\[[0-9a-f]+/([0-9a-f]+)/", log.read_text())]
    counts, i = [], 0
    while i < len(pcs):
        if pcs[i] == b.step_address:
            j = pcs.index(b.return_address, i)
            counts.append(j - i)
            i = j
        i += 1
    assert len(counts) == 6
    assert counts == traced.instructions.tolist() == plain.instructions.tolist()


def test_sizes_and_stack_of_the_controller_objects(runs):
    prefix = _cfg().codegen.prefix
    for t, nt in CASES:
        run = runs(t, nt)
        b = run.build
        assert set(b.objects) == {f"{prefix}.o", f"{prefix}_tables.o"}
        s = b.controller
        assert s.text > 0 and s.rodata > 0 and s.data == 0 and s.bss == 0, (t, nt, s)
        assert b.step_stack > 0 and b.step_stack_kind == "static"
        # The measured high-water mark holds the step's own frame and its callees' (soft-float) frames.
        assert run.step_stack_measured is not None and not run.step_stack_overflowed
        assert b.step_stack <= run.step_stack_measured < 1024, (t, nt, b.step_stack, run.step_stack_measured)
    callees = {(t, nt): runs(t, nt).build.step_callees for t, nt in CASES}
    assert not any(c.startswith("__aeabi_f") for c in callees["cortex-m4f", "float32"])
    assert not any(c.startswith("__aeabi_d") for c in callees["cortex-m7", "float64"])
    assert "__aeabi_fmul" in callees["cortex-m0", "float32"] and "__aeabi_fmul" in callees["cortex-m3", "float32"]
    assert "__aeabi_dmul" in callees["cortex-m4f", "float64"]
    # The float64 table is twice the float32 one.
    t32 = runs("cortex-m4f", "float32").build.objects[f"{prefix}_tables.o"].rodata
    assert runs("cortex-m4f", "float64").build.objects[f"{prefix}_tables.o"].rodata == 2 * t32


def test_build_is_cached_by_content(gen, work, runs):
    _need_tools()
    prefix = _cfg().codegen.prefix
    a = runs("cortex-m3", "float32").build
    again = pil.build_pil(gen["float32"], prefix, "cortex-m3", "float32", work)
    assert again.elf == a.elf and again == a
    other = pil.build_pil(gen["float32"], prefix, "cortex-m3", "float32", work, extra_flags=("-DUNUSED_X=1",))
    assert other.elf != a.elf
    assert pil.build_plugin(work) == pil.build_plugin(work)


# --- (d) failures are clear ------------------------------------------------------------

def _mutate_step(src: Path, dst: Path, statement: str) -> None:
    shutil.copytree(src, dst)
    c = dst / f"{_cfg().codegen.prefix}.c"
    text = c.read_text()
    m = re.search(rf"void {_cfg().codegen.prefix}_step\([^)]*\)\s*\{{", text)
    assert m is not None
    c.write_text(text[:m.end()] + f"\n    {statement}\n" + text[m.end():])


def test_a_hang_is_a_failure_naming_the_timeout(gen, work, tmp_path, vectors):
    _need_tools()
    _mutate_step(gen["float32"], tmp_path / "hang", "for (;;) { __asm__ volatile(\"\"); }")
    with pytest.raises(runner_io.RunnerError, match=r"did not finish within 2 s"):
        pil.run_pil(tmp_path / "hang", _cfg().codegen.prefix, "cortex-m0", **vectors, **_reset_point(),
                    work_dir=work, timeout=2.0)


def test_a_fault_on_the_target_is_reported(gen, work, tmp_path, vectors):
    _need_tools()
    _mutate_step(gen["float32"], tmp_path / "fault", "__asm__ volatile(\"udf #0\");")
    with pytest.raises(runner_io.RunnerError, match=r"exit status 73 \(fault on the target: exception 3, HardFault\)"):
        pil.run_pil(tmp_path / "fault", _cfg().codegen.prefix, "cortex-m4f", **vectors, **_reset_point(),
                    work_dir=work)


def test_a_malformed_stimulus_is_the_runners_exit_status(gen, work, runs):
    b = runs("cortex-m4f", "float32").build
    with pytest.raises(runner_io.RunnerError, match=r"exit status 2 \(runner: malformed stimulus\).*ends inside a record"):
        pil.run_image(b, runner_io.encode_stimulus([0.0], [0], [True], [0.0])[:-3])


def test_missing_qemu_names_the_debian_package(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(arm.ToolNotFoundError, match="apt-get install qemu-system-arm"):
        pbuild.find_tool(pbuild.QEMU_SYSTEM_ARM)


def test_unknown_target_is_a_value_error():
    with pytest.raises(ValueError, match="unknown PIL target 'cortex-m55'"):
        pil.get_target("cortex-m55")


# --- (e) the report ------------------------------------------------------------------

def test_pil_report_per_target(gen, work, vectors, twin_out, runs):
    _need_tools(count=True)
    prefix = _cfg().codegen.prefix
    rep = pil.pil_report(gen["float32"], prefix, "float32", vectors=vectors, expected=twin_out["float32"],
                         **_reset_point(), work_dir=work)
    assert rep.ok and [t.target for t in rep.targets] == list(TARGETS)
    for t in rep.targets:
        run = runs(t.target, "float32")
        assert t.bit_exact and t.instructions == run.instruction_stats
        assert t.sizes == run.build.controller and t.step_stack == run.build.step_stack
        assert t.step_stack_measured == run.step_stack_measured
    text = rep.format()
    print(text)
    assert "| cortex-m4f | mps2-an386 | fpv4-sp-d16 | bit-exact |" in text
    d = rep.as_dict()
    assert d["ok"] and d["targets"][0]["sizes"]["rodata"] > 0

    # A mismatch is that target's row, not an exception; the twin can be passed instead of its outputs.
    c_dir = gen["float32"].parent / "report_mutated"
    if not c_dir.exists():
        shutil.copytree(gen["float32"], c_dir)
        _bump_s0(c_dir / f"{prefix}_tables.c", int(np.bincount(twin_out["float32"].row).argmax()), "float32")
    bad = pil.pil_report(c_dir, prefix, "float32", ["cortex-m3"], vectors=vectors,
                         twin=make_twin(_cfg(), METHOD, "float32"), **_reset_point(), work_dir=work, count=False)
    assert not bad.ok and bad["cortex-m3"].mismatch.startswith("sample ")
    assert bad["cortex-m3"].instructions is None and "MISMATCH: sample" in bad.format()
    with pytest.raises(ValueError, match="exactly one of twin and expected"):
        pil.pil_report(gen["float32"], prefix, "float32", vectors=vectors, work_dir=work)
