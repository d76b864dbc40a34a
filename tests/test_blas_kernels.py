"""The OpenBLAS kernels codegen asks for: AVX2 on every x86-64 CPU that has it, a user's choice kept."""

import json
import os
import subprocess
import sys

import pytest

from codegen.base import blas_kernels

PROBE = ("import json, os, sys; import codegen, numpy; from threadpoolctl import threadpool_info; "
         "blas = [i for i in threadpool_info() if i['internal_api'] == 'openblas']; "
         "print(json.dumps({'env': os.environ.get('OPENBLAS_CORETYPE'), "
         "'kernels': sorted({i['architecture'] for i in blas})}))")
HAS_AVX2 = sys.platform == "linux" and blas_kernels._NEEDED_FLAGS <= blas_kernels._cpu_flags()


def _probe(env_value: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    if env_value is not None:
        env["OPENBLAS_CORETYPE"] = env_value
    proc = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.skipif(not HAS_AVX2, reason="the pin applies to x86-64 CPUs with AVX2 and FMA only")
def test_importing_codegen_loads_the_avx2_kernels():
    seen = _probe(None)
    assert seen["env"] == "Haswell"
    # numpy's and scipy's OpenBLAS both took them (on an AVX-512 CPU they would say SkylakeX).
    assert seen["kernels"] == ["Haswell"], seen


def test_a_value_the_user_set_is_kept():
    # The empty string is OpenBLAS's own choice by CPU: kept, not replaced by the pin.
    assert _probe("")["env"] == ""
    env = {"OPENBLAS_CORETYPE": "Zen"}
    assert blas_kernels.pin_openblas_kernels(env) == "Zen" and env == {"OPENBLAS_CORETYPE": "Zen"}


def test_nothing_is_set_once_numpy_is_loaded():
    # In this process numpy is loaded: too late to choose, so the environment is left alone.
    import numpy  # noqa: F401
    env: dict = {}
    assert blas_kernels.pin_openblas_kernels(env) is None and env == {}


def test_a_cpu_without_avx2_is_left_to_openblas(tmp_path, monkeypatch):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nflags\t\t: fpu sse sse2 ssse3 sse4_1 sse4_2 avx\n")
    assert blas_kernels._cpu_flags(str(cpuinfo)) == frozenset("fpu sse sse2 ssse3 sse4_1 sse4_2 avx".split())
    assert blas_kernels._cpu_flags(str(tmp_path / "absent")) == frozenset()
    monkeypatch.setattr(blas_kernels, "_cpu_flags", lambda: frozenset({"sse2", "avx"}))
    monkeypatch.delitem(sys.modules, "numpy", raising=False)
    env: dict = {}
    if sys.platform == "linux" and blas_kernels.platform.machine() in ("x86_64", "AMD64"):
        assert blas_kernels.pin_openblas_kernels(env) is None and env == {}
