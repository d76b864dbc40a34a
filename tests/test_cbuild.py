"""Tests for verify.binding.cbuild: cdef from the header, the cached cffi build, and bit-exact agreement with GpcController."""

from __future__ import annotations

import dataclasses
import functools
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from tools import need_tool

from codegen.emit.build import render_all
from codegen.base.config import load_config
from codegen.law.gpc import GpcController
from codegen.design.methods import design_method
from codegen.law.gpc import gpc_controller
from codegen.emit.context import VARIANT_SUFFIXES, c_real_literal
from verify.binding.cbuild import CBuildError, build_module, cdef_from_header
from verify.binding.twin import CBinding, compare_steps

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
# Reused between runs (keyed by the sources' hash); /build/ is git-ignored.
BUILD_ROOT = ROOT / "build" / "cffi"
N_STEPS = 3000
REAL = {"float32": np.float32, "float64": np.float64}


@functools.lru_cache(maxsize=None)
def _cfg(numeric_type: str, variant: str = "paper"):
    cfg = load_config(CONFIG)
    cg = dataclasses.replace(cfg.codegen, numeric_type=numeric_type)
    if variant == "age":
        # A lower delay bound > 0 (both clamps), the age of the held
        # measurement as τ, and a short window.
        g = dataclasses.replace(cfg.gpc, d_min=2, d_max=6, schedule_window=3, schedule_tau="age")
        return dataclasses.replace(cfg, codegen=cg, gpc=g)
    if variant == "long":
        # n_y + n_du > UNROLL_LIMIT: the step is emitted with loops.
        g = dataclasses.replace(cfg.gpc, d_min=0, d_max=50, schedule_window=5)
        return dataclasses.replace(cfg, codegen=cg, gpc=g)
    return dataclasses.replace(cfg, codegen=cg)


def _write(files: dict[str, str], out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (out / name).write_text(text)
    return out


@pytest.fixture(scope="module")
def c_dirs(tmp_path_factory):
    """{(numeric_type, variant): folder with all three methods rendered side by side}."""
    base = tmp_path_factory.mktemp("gen")
    return {(nt, v): _write(render_all(_cfg(nt, v), True, analyse=False), base / f"{nt}_{v}")
            for nt in ("float32", "float64") for v in ("paper", "age", "long")}


# --- the twin comparison -------------------------------------------------------

def _inputs(numeric_type: str, n: int, seed: int):
    """Random y, tau, new, r: saturation both ways, τ beyond the table, NaN/inf and huge finite values."""
    rng = np.random.default_rng(seed)
    real = REAL[numeric_type]
    y = (rng.normal(0.0, 0.01, n)).astype(real)
    r = rng.uniform(0.0, 0.02, n).astype(real)
    r[rng.random(n) < 0.05] = real(1.0)       # drives u to u_max
    r[rng.random(n) < 0.05] = real(-1.0)      # drives u to u_min
    huge = np.finfo(real).max
    for arr in (y, r):
        k = rng.integers(0, n, 12)
        arr[k[:4]] = np.nan
        arr[k[4:6]] = np.inf
        arr[k[6:8]] = -np.inf
        arr[k[8:10]] = huge                   # finite: products overflow, the sum can be NaN
        arr[k[10:]] = -huge
    k = rng.integers(0, n - 1, 2)
    y[k[0]: k[0] + 2] = huge                  # two in the history: S0·y − S1·y is inf − inf = NaN
    y[k[1]: k[1] + 2] = -huge
    tau = rng.integers(0, 16, n)
    tau[rng.random(n) < 0.01] = 65535
    new = rng.random(n) < 0.7
    return [(y[i], int(tau[i]), bool(new[i]), r[i]) for i in range(n)]


def compare(lib, ffi, prefix: str, twin: GpcController, numeric_type: str, inputs, u0=0.0, y0=0.0):
    """Step C and twin on the same inputs; the first difference as a message, or None.

    The comparison itself is verify.binding.twin.compare_steps (u as raw bits,
    status, row and delay as integers, every state field, reals as bits).
    """
    class _Module:  # the (ffi, lib) pair CBinding takes
        pass

    mod = _Module()
    mod.ffi, mod.lib = ffi, lib
    m = compare_steps(CBinding(mod, prefix, numeric_type), twin, inputs, u0=u0, y0=y0)
    return None if m is None else m.message()


def _twin(cfg, method: str, numeric_type: str) -> GpcController:
    md = design_method(cfg, method, check=False, analyse=False)
    return gpc_controller(cfg, md, dtype=REAL[numeric_type])


# --- cdef -----------------------------------------------------------------------

def test_cdef_strips_comments_preprocessor_and_cplusplus_blocks():
    header = """/* c */
#ifndef X_H
#define X_H
#include <stdint.h>
#if defined(__FLT_EVAL_METHOD__) && (__FLT_EVAL_METHOD__ != 0)
#error "no"
#endif
#ifdef __cplusplus
extern "C" {
#endif
/** N. */
#define X_N 3u  /* trailing */
#define X_F(a) ((a) + 1)
typedef float x_real_t;  // line comment
typedef struct { x_real_t v[X_N]; uint32_t s; } x_t;
void x_step(x_t *inst) __attribute__((nonnull));
#ifdef __cplusplus
}
#endif
#endif
"""
    cdef = cdef_from_header(header)
    assert cdef.splitlines() == [
        "#define X_N ...",
        "typedef float x_real_t;",
        "typedef struct { x_real_t v[...]; uint32_t s; } x_t;",
        "void x_step(x_t *inst) ;",
    ]


def test_cdef_of_the_generated_header_has_every_public_name(c_dirs):
    text = (c_dirs["float32", "paper"] / "clutch_gpc_gs.h").read_text()
    cdef = cdef_from_header(text)
    for name in ("clutch_gpc_gs_step", "clutch_gpc_gs_reset", "clutch_gpc_gs_init", "clutch_gpc_gs_in_t",
                 "clutch_gpc_gs_out_t", "clutch_gpc_gs_instance_t", "#define CLUTCH_GPC_GS_N_DU ...",
                 "#define CLUTCH_GPC_GS_STATUS_NONFINITE_INPUT ..."):
        assert name in cdef
    assert "extern \"C\"" not in cdef and "#error" not in cdef and "/*" not in cdef


# --- the build -------------------------------------------------------------------

def test_build_is_cached_by_content_and_keeps_the_working_directory(c_dirs, tmp_path):
    need_tool("gcc")
    src = shutil.copytree(c_dirs["float32", "paper"], tmp_path / "c")
    cwd = os.getcwd()
    m1 = build_module(src, prefixes=["clutch_gpc_avg"], build_root=tmp_path / "b")
    assert os.getcwd() == cwd
    dirs = [p for p in (tmp_path / "b").iterdir()]
    assert len(dirs) == 1 and re.fullmatch(r"[0-9a-f]{64}", dirs[0].name)
    m2 = build_module(src, prefixes=["clutch_gpc_avg"], build_root=tmp_path / "b")
    assert m2 is m1 and len(list((tmp_path / "b").iterdir())) == 1
    assert m1.lib.CLUTCH_GPC_AVG_N_DELAYS == 1 and m1.lib.CLUTCH_GPC_AVG_D_ROW0 == 6
    # A changed source is a new build.
    p = src / "clutch_gpc_avg.c"
    p.write_text(p.read_text() + "\n")
    build_module(src, prefixes=["clutch_gpc_avg"], build_root=tmp_path / "b")
    assert len(list((tmp_path / "b").iterdir())) == 2


def test_compiler_errors_and_warnings_are_clear_failures(c_dirs, tmp_path):
    need_tool("gcc")
    src = shutil.copytree(c_dirs["float32", "paper"], tmp_path / "c")
    p = src / "clutch_gpc_avg.c"
    # An implicit double -> float conversion: a warning, hence an error.
    p.write_text(p.read_text() + "\nfloat clutch_gpc_avg_x(double v);\nfloat clutch_gpc_avg_x(double v) { return v; }\n")
    with pytest.raises(CBuildError, match=r"failed with exit status [1-9].*compiling .*clutch_gpc_avg\.c"):
        build_module(src, prefixes=["clutch_gpc_avg"], build_root=tmp_path / "b")
    with pytest.raises(CBuildError, match="not found"):
        build_module(src, prefixes=["clutch_gpc_id"], build_root=tmp_path / "b", cc="no-such-cc-xyz")
    with pytest.raises(FileNotFoundError):
        build_module(tmp_path, build_root=tmp_path / "b")


# --- bit-exact agreement ----------------------------------------------------------

@pytest.mark.parametrize("variant", ["paper", "age", "long"])
@pytest.mark.parametrize("numeric_type", ["float32", "float64"])
def test_c_step_equals_the_python_reference_bit_for_bit(c_dirs, numeric_type, variant):
    need_tool("gcc")
    c_dir = c_dirs[numeric_type, variant]
    unrolled = "loops unrolled by the generator" in (c_dir / "clutch_gpc_gs.c").read_text()
    assert unrolled == (variant != "long")
    mod = build_module(c_dir, build_root=BUILD_ROOT)
    cfg = _cfg(numeric_type, variant)
    inputs = _inputs(numeric_type, {"paper": N_STEPS, "age": N_STEPS // 2, "long": N_STEPS // 3}[variant], seed=11)
    for method, suffix in VARIANT_SUFFIXES.items():
        prefix = f"clutch_gpc_{suffix}"
        twin = _twin(cfg, method, numeric_type)
        assert compare(mod.lib, mod.ffi, prefix, twin, numeric_type, inputs, u0=0.5, y0=0.001) is None


def test_the_inputs_exercise_every_status_bit():
    cfg = _cfg("float32", "age")
    twin = _twin(cfg, "gain_scheduled", "float32")
    seen = 0
    for y, tau, new, r in _inputs("float32", N_STEPS // 2, seed=11):
        with np.errstate(over="ignore", invalid="ignore"):
            twin.step(y, tau, new, r)
        seen |= twin.status
    assert seen == 1 | 2 | 4 | 8


def test_init_resets_to_the_design_operating_point(c_dirs):
    need_tool("gcc")
    mod = build_module(c_dirs["float64", "paper"], build_root=BUILD_ROOT)
    ffi, lib = mod.ffi, mod.lib
    a = ffi.new("clutch_gpc_gs_instance_t *")
    b = ffi.new("clutch_gpc_gs_instance_t *")
    lib.clutch_gpc_gs_init(a)
    cfg = _cfg("float64")
    lib.clutch_gpc_gs_reset(b, cfg.model.u0, cfg.model.y0)
    assert bytes(ffi.buffer(a)) == bytes(ffi.buffer(b))
    assert a.row == lib.CLUTCH_GPC_GS_N_DELAYS - 1


def test_two_instances_are_independent(c_dirs):
    need_tool("gcc")
    mod = build_module(c_dirs["float32", "paper"], build_root=BUILD_ROOT)
    ffi, lib = mod.ffi, mod.lib
    a, b, c = (ffi.new("clutch_gpc_gs_instance_t *") for _ in range(3))
    for inst in (a, b, c):
        lib.clutch_gpc_gs_reset(inst, 0.0, 0.0)
    out = ffi.new("clutch_gpc_gs_out_t *")
    x = ffi.new("clutch_gpc_gs_in_t *")
    for k, (y, tau, new, r) in enumerate(_inputs("float32", 200, seed=3)):
        x.y, x.tau, x.new_measurement, x.r = float(y), tau, new, float(r)
        lib.clutch_gpc_gs_step(a, x, out)
        lib.clutch_gpc_gs_step(c, x, out)
        if k % 2:
            lib.clutch_gpc_gs_step(b, x, out)
    assert bytes(ffi.buffer(a)) == bytes(ffi.buffer(c)) != bytes(ffi.buffer(b))


@pytest.mark.parametrize("numeric_type", ["float32", "float64"])
def test_the_comparison_fails_on_a_one_ulp_coefficient_change(c_dirs, tmp_path, numeric_type):
    need_tool("gcc")
    src = shutil.copytree(c_dirs[numeric_type, "paper"], tmp_path / "c")
    path = src / "clutch_gpc_avg_tables.c"
    text = path.read_text()
    # S[0] of the only row: the first literal after "/* S */".
    m = re.search(r"/\* S \*/\s*(-?0x[0-9a-f.]+p[+-]\d+f?)", text)
    lit = m.group(1)
    real = REAL[numeric_type]
    value = real(float.fromhex(lit.rstrip("f")))
    bumped = np.nextafter(value, real(np.inf))
    new_lit = c_real_literal(float(bumped), numeric_type)
    assert new_lit != lit
    path.write_text(text[: m.start(1)] + new_lit + text[m.end(1):])
    mod = build_module(src, prefixes=["clutch_gpc_avg"], build_root=BUILD_ROOT)
    twin = _twin(_cfg(numeric_type), "average", numeric_type)
    inputs = _inputs(numeric_type, N_STEPS, seed=11)
    msg = compare(mod.lib, mod.ffi, "clutch_gpc_avg", twin, numeric_type, inputs, u0=0.5, y0=0.001)
    assert msg is not None and msg.startswith("sample ")


@pytest.mark.parametrize("numeric_type", ["float32", "float64"])
def test_a_nan_sum_from_huge_finite_inputs_saturates_to_u_min(c_dirs, numeric_type):
    need_tool("gcc")
    mod = build_module(c_dirs[numeric_type, "paper"], build_root=BUILD_ROOT)
    ffi, lib = mod.ffi, mod.lib
    inst = ffi.new("clutch_gpc_gs_instance_t *")
    x = ffi.new("clutch_gpc_gs_in_t *")
    out = ffi.new("clutch_gpc_gs_out_t *")
    lib.clutch_gpc_gs_reset(inst, 1.0, 0.0)
    huge = float(np.finfo(REAL[numeric_type]).max)
    for _ in range(2):  # S0·y − S1·y with both y huge: inf − inf
        x.y, x.tau, x.new_measurement, x.r = huge, 1, True, 0.0
        lib.clutch_gpc_gs_step(inst, x, out)
    assert out.u == 0.0 and out.status & lib.CLUTCH_GPC_GS_STATUS_SATURATED
    assert not out.status & lib.CLUTCH_GPC_GS_STATUS_NONFINITE_INPUT
    assert all(np.isfinite(v) for v in list(inst.duh) + [inst.u_prev])
