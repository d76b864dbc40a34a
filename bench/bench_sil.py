"""Benchmark: software-in-the-loop throughput of ``codegen verify`` — closed-loop samples per second with C + twin + network + plant.

Run as ``python bench/bench_sil.py``. Prints figures; asserts nothing.

1. Samples per second of :func:`verify.sil.loop.run_sil` (the C step through
   cffi, the twin stepped alongside, every output and state field
   compared, the network links and the plant) around the ARX model
   (paper's design) and around the physical simulator (identified design),
   one core.
2. The time per sample split into plant, twin, C call, comparison and the
   rest (network lookups, recording), from a profiled run.
3. What a batched C step would gain: the cost of one step inside C (a C
   loop timing the generated step), against one cffi call per sample, and
   the cost of a twin vectorised over M instances (numpy elementwise
   float32 operations in the C's order are still bit-exact: no reductions).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from codegen.emit.build import render_files  # noqa: E402
from codegen.base.config import load_config  # noqa: E402
from verify.binding.cbuild import OPT_FLAGS, build_module  # noqa: E402
from verify.sil.scenarios import default_scenarios  # noqa: E402
from verify.sil.loop import make_plant, prepare_links, run_sil  # noqa: E402
from verify.binding.twin import CBinding, detect_variants, make_twin  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
N_ARX = 200_000
N_PHYS = 100_000
TARGETS = {"arx": 30_000, "physical": 10_000}

_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "P.h"
#define M 2000000L
int main(void)
{
    static P_instance_t inst;
    P_in_t in;
    P_out_t out;
    struct timespec t0, t1;
    volatile P_real_t sink = 0;
    long k;
    P_init(&inst);
    in.r = (P_real_t)0.01;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < M; ++k) {
        in.y = (P_real_t)(k % 1000) * (P_real_t)1e-5;
        in.tau = (uint16_t)(k % 7);
        in.new_measurement = (k % 10) < 7;
        P_step(&inst, &in, &out);
        sink = out.u;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    (void)sink;
    printf("%.3f\n", ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / (double)M);
    return 0;
}
"""


def _c_dir(cfg, tmp: Path) -> Path:
    out = tmp / Path(cfg.source).stem
    out.mkdir(parents=True, exist_ok=True)
    for name, text in render_files(cfg, analyse=False).items():
        (out / name).write_text(text)
    return out


def _sil(cfg, c_dir: Path, n: int):
    v = detect_variants(c_dir, cfg)[0]
    b = CBinding(build_module(c_dir), v.prefix, v.numeric_type)
    twin = make_twin(cfg, v.method, v.numeric_type)
    plant = make_plant(cfg)
    sc = default_scenarios(cfg, long_n=n, only=("long",))[0]
    links = prepare_links(sc)
    u0, y0 = cfg.model.u0, cfg.model.y0
    run_sil(b, twin, plant, default_scenarios(cfg, long_n=2000, only=("long",))[0], u0=u0, y0=y0)  # warm up
    best = None
    for _ in range(2):
        run = run_sil(b, twin, plant, sc, u0=u0, y0=y0, links=links)
        if not run.bit_exact:
            raise RuntimeError(f"not bit-exact: {run.mismatch.message() if run.mismatch else run.n}")
        best = run.seconds if best is None else min(best, run.seconds)
    prof = run_sil(b, twin, plant, sc, u0=u0, y0=y0, links=links, profile=True)
    return v, n / best, prof


def _c_step_ns(c_dir: Path, prefix: str, tmp: Path) -> float | None:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    src = tmp / "drv.c"
    src.write_text(_DRIVER.replace("P_", f"{prefix}_").replace('"P.h"', f'"{prefix}.h"'))
    exe = tmp / "drv"
    subprocess.run([cc, *OPT_FLAGS, "-I", str(c_dir), str(src), str(c_dir / f"{prefix}.c"),
                    str(c_dir / f"{prefix}_tables.c"), "-o", str(exe)], check=True)
    return min(float(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout)
               for _ in range(3))


def _cffi_call_us(cfg, c_dir: Path) -> float:
    v = detect_variants(c_dir, cfg)[0]
    b = CBinding(build_module(c_dir), v.prefix, v.numeric_type)
    b.init()
    x, inst, out, step = b.x, b.inst, b.out, b.step_fn
    n = 200_000
    t = time.perf_counter()
    for k in range(n):
        x.y = 0.001
        x.tau = 3
        x.new_measurement = True
        x.r = 0.01
        step(inst, x, out)
        out.u
    return (time.perf_counter() - t) / n * 1e6


def _vector_twin_us(n_ops: int, m: int) -> float:
    """Time of n_ops elementwise float32 operations on arrays of m instances (a batched twin's arithmetic)."""
    rng = np.random.default_rng(0)
    a = rng.random(m, dtype=np.float32)
    c = rng.random(m, dtype=np.float32)
    acc = np.empty(m, dtype=np.float32)
    tmp = np.empty(m, dtype=np.float32)
    reps = 2000
    for _ in range(200):  # warm up
        np.multiply(a, c, out=tmp)
    t = time.perf_counter()
    for _ in range(reps):
        for _ in range(n_ops // 2):
            np.multiply(a, c, out=tmp)
            np.subtract(acc, tmp, out=acc)
    return (time.perf_counter() - t) / reps * 1e6


def main() -> None:
    """Print the benchmark figures (see the module docstring)."""
    paper = load_config(ROOT / "configs/dq250.toml")
    ident = load_config(ROOT / "configs/dq250_identified.toml")
    tmp = Path(tempfile.mkdtemp(prefix="bench_sil-"))
    try:
        print("SIL throughput: C step via cffi + twin + every output/state field compared + network + plant,")
        print("one process, one thread; scenario 'long' (PRBS setpoint, uniform delays, 20 % loss each way)")
        print()
        print(f"  {'plant':<34} {'samples':>8} {'samples/s':>10} {'target':>8}   time per sample [µs]")
        rows = []
        for cfg, n, kind in ((paper, N_ARX, "arx"), (ident, N_PHYS, "physical")):
            c_dir = _c_dir(cfg, tmp)
            v, rate, prof = _sil(cfg, c_dir, n)
            split = ", ".join(f"{k} {t / n * 1e6:.2f}" for k, t in prof.profile.items())
            label = f"{'ARX model' if kind == 'arx' else 'physical simulator'} ({Path(cfg.source).stem})"
            print(f"  {label:<34} {n:>8} {rate:>10,.0f} {TARGETS[kind]:>8,}   {split}")
            rows.append((cfg, c_dir, v, rate, prof, n))
        print("  (the profiled run adds ~6 timer calls per sample; its total is "
              f"{rows[0][4].seconds / rows[0][5] * 1e6:.2f} µs for ARX against {1e6 / rows[0][3]:.2f} µs unprofiled)")
        print()
        cfg, c_dir, v, rate, prof, n = rows[0]
        c_ns = _c_step_ns(c_dir, v.prefix, tmp)
        call_us = _cffi_call_us(cfg, c_dir)
        n_ops = 2 * (1 + 3 + 13)  # T r, 3 S terms, 13 R terms: a multiply and a subtract each
        print("What limits it, and a batched C step:")
        if c_ns is not None:
            print(f"  one {v.prefix}_step inside C (-O2, a C loop of 2e6 steps): {c_ns:.1f} ns")
        print(f"  one step through cffi (4 field writes, the call, reading u): {call_us:.2f} µs "
              f"= {call_us * 1e3 / (c_ns or float('nan')):.0f}x the step itself")
        for m in (1, 100, 1000, 10000):
            vt = _vector_twin_us(n_ops, m)
            print(f"  batched twin arithmetic over M = {m:>5} instances ({n_ops} elementwise float32 ops): "
                  f"{vt:8.1f} µs per sample = {vt / m:.3f} µs per instance-sample")
        per = {k: t / n * 1e6 for k, t in prof.profile.items()}
        twin_cmp = per["twin"] + per["comparison"]
        print(f"  scalar loop now: twin + comparison {twin_cmp:.2f} µs, C call {per['C call']:.2f} µs, plant "
              f"{per['plant']:.2f} µs, rest {per['network + bookkeeping']:.2f} µs per sample")
        print("  A batched C step (M instances per call, e.g. M network/seed realisations in lockstep) makes the")
        print(f"  C side ~{(c_ns or 0) / 1e3:.3f} µs + {call_us:.2f}/M µs per instance-sample; the Python twin then")
        print("  bounds the rate unless it is batched too (numpy, same op order, elementwise: bit-exact), and the")
        print("  comparison becomes one array equality on the struct bytes per sample.")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
