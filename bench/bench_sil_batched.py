"""Benchmark: batched software-in-the-loop — instance-samples per second of M C instances per call against the array twin.

Run as ``python bench/bench_sil_batched.py`` (``--quick`` for a shorter
run). Prints figures; asserts nothing (a run that is not bit-exact is an
error, not a figure).

For the ARX model as plant (the paper's design, gain scheduled, float32)
and for the physical valve–clutch simulator (the identified design,
buffered, float32), in one single-threaded process (one core; ``--pin CPU`` pins it):

1. the scalar path, :func:`verify.sil.loop.run_sil` (one cffi call, one twin
   step, one struct comparison per sample): samples per second;
2. the batched path, :func:`verify.sil.batched.run_sil_batch`, for
   M = 1, 100, 1000, 10000 instances (M network seeds of the ``long``
   scenario: PRBS setpoint, uniform delays, 20 % loss each way): instance-
   samples per second of the loop (one ``<prefix>_step_many`` call, one
   batch-twin step, one byte equality of all M instance and output structs
   per sample), its speed-up over the scalar path, and the setup (network
   draws, links, arrays) separately;
3. where the time of the largest batch goes: plant, twin, C call,
   packing + comparison, network and bookkeeping.

The issue's targets: >= 5,000,000 instance-samples/s batched around the
ARX model, >= 1,000,000 around the physical simulator.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one thread everywhere, before numpy is imported

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_sil import _c_dir  # noqa: E402  (the same rendered folder as the scalar bench)
from codegen.base.config import load_config  # noqa: E402
from codegen.base.netspec import NetworkSpec
from codegen.network.links import realise
from verify.sil.batched import BatchBinding, build_batch_module, run_sil_batch, with_networks  # noqa: E402
from verify.sil.scenarios import default_scenarios  # noqa: E402
from verify.sil.loop import make_plant, prepare_links, run_sil  # noqa: E402
from verify.binding.twin import detect_variants, make_twin  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
MS = (1, 100, 1000, 10000)
TARGETS = {"arx": 5_000_000, "physical": 1_000_000}
# (scalar samples, batched instance-samples per run, fewest and most samples per batched run)
SIZES = {"arx": (60_000, 3_000_000, 300, 20_000), "physical": (20_000, 1_500_000, 150, 5_000)}
QUICK = {"arx": (20_000, 600_000, 100, 5_000), "physical": (5_000, 300_000, 60, 1_500)}


def _pin(cpu: int | None) -> str:
    if cpu is None:
        return "not pinned (--pin CPU to pin)"
    try:
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError) as exc:
        return f"not pinned ({exc})"
    return f"pinned to CPU {cpu}"


def _scenarios(cfg, n: int, m: int) -> list:
    """The verify ``long`` scenario of n samples, with the networks of m seeds (instance 0: its own)."""
    sc = default_scenarios(cfg, long_n=n, only=("long",))[0]
    net = cfg.network if cfg.network is not None else NetworkSpec()
    spec = dataclasses.replace(net, loss_sc=0.2, loss_ca=0.2)  # as default_scenarios draws "long"
    return with_networks(sc, [realise(spec, n, seed=net.seed + 99 + i) for i in range(m)])


def _scalar(cfg, bb, v, n: int, repeat: int) -> tuple[float, float]:
    """(samples per wall second, per CPU second) of run_sil, the fastest of ``repeat`` runs."""
    twin, plant = make_twin(cfg, v.method, v.numeric_type), make_plant(cfg)
    sc = _scenarios(cfg, n, 1)[0]
    links = prepare_links(sc)
    u0, y0 = cfg.model.u0, cfg.model.y0
    run_sil(bb.scalar, twin, plant, _scenarios(cfg, 2000, 1)[0], u0=u0, y0=y0)  # warm up
    wall = cpu = float("inf")
    for _ in range(repeat):
        c0 = time.process_time()
        run = run_sil(bb.scalar, twin, plant, sc, u0=u0, y0=y0, links=links)
        cpu = min(cpu, time.process_time() - c0)
        if not run.bit_exact:
            raise RuntimeError(f"scalar run not bit-exact: {run.mismatch.message() if run.mismatch else run.n}")
        wall = min(wall, run.seconds)
    return n / wall, n / cpu


def _batched(cfg, bb, v, m: int, n: int, repeat: int):
    """(fastest run, its CPU rate, seconds to draw the networks, profile at the largest M)."""
    t = time.perf_counter()
    scs = _scenarios(cfg, n, m)
    draw = time.perf_counter() - t
    twin, plant = make_twin(cfg, v.method, v.numeric_type), make_plant(cfg)
    u0, y0 = cfg.model.u0, cfg.model.y0
    best, cpu = None, float("inf")
    for _ in range(repeat):
        res = run_sil_batch(bb, twin, plant, scs, u0=u0, y0=y0)
        if not res.bit_exact:
            raise RuntimeError(f"batched run not bit-exact: {res.mismatch.message() if res.mismatch else res.samples}")
        cpu = min(cpu, res.cpu_seconds)
        if best is None or res.seconds < best.seconds:
            best = res
    prof = {}
    if m == MS[-1]:
        prof = run_sil_batch(bb, twin, plant, scs, u0=u0, y0=y0, profile=True).profile
    return best, best.instance_samples / cpu, draw, prof


def main(argv=None) -> None:
    """Print the benchmark figures (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer samples (about a quarter of the time)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per figure, the fastest is shown (default 2)")
    ap.add_argument("--pin", type=int, default=None, metavar="CPU", help="pin the process to this CPU")
    args = ap.parse_args(argv)
    sizes = QUICK if args.quick else SIZES
    pin = _pin(args.pin)
    paper = load_config(ROOT / "configs/dq250.toml")
    ident = load_config(ROOT / "configs/dq250_identified.toml")
    tmp = Path(tempfile.mkdtemp(prefix="bench_sil_batched-"))
    t_all = time.perf_counter()
    try:
        print("Batched SIL: M instances of the generated C per call (<prefix>_step_many), the array twin, one byte")
        print("equality of all M instance + output structs per sample; plant and network batched alongside.")
        print(f"One process, one thread, {pin}; scenario 'long' (PRBS setpoint, uniform delays, 20 % loss each way),")
        print(f"M network seeds; the fastest of {args.repeat} runs, in wall-clock and in CPU time of the loop (the")
        print("latter is what one core gives when others compete for it); every run bit-exact.")
        for cfg, kind in ((paper, "arx"), (ident, "physical")):
            n_scalar, per_run, n_min, n_max = sizes[kind]
            c_dir = _c_dir(cfg, tmp)
            v = detect_variants(c_dir, cfg)[0]
            bb = BatchBinding(build_batch_module(c_dir), v.prefix, v.numeric_type)
            label = "ARX model" if kind == "arx" else "physical simulator"
            print()
            print(f"{label} ({Path(cfg.source).name}: {v.method}, {v.numeric_type}); target "
                  f">= {TARGETS[kind]:,} instance-samples/s batched")
            scalar, scalar_cpu = _scalar(cfg, bb, v, n_scalar, args.repeat)
            print(f"  {'':<17} {'samples':>8} {'inst-samples':>13} {'inst-samples/s':>15} {'per CPU-s':>12} "
                  f"{'x scalar':>9} {'setup [s]':>10}")
            print(f"  {'scalar run_sil':<17} {n_scalar:>8} {n_scalar:>13,} {scalar:>15,.0f} {scalar_cpu:>12,.0f}")
            prof, last = {}, None
            for m in MS:
                n = int(min(n_max, max(n_min, per_run // m)))
                res, cpu_rate, draw, p = _batched(cfg, bb, v, m, n, args.repeat)
                rate = res.instance_samples / res.seconds
                print(f"  {f'batched M = {m}':<17} {n:>8} {res.instance_samples:>13,} {rate:>15,.0f} {cpu_rate:>12,.0f} "
                      f"{rate / scalar:>9.1f} {draw + res.setup_seconds:>10.2f}")
                prof, last = p or prof, (m, n)
            if prof:
                m, n = last
                split = ", ".join(f"{k} {t / n * 1e6:.0f}" for k, t in prof.items())
                print(f"  time per sample at M = {m} [µs] (profiled run): {split}")
                print(f"  = per instance-sample [ns]: "
                      + ", ".join(f"{k} {t / n / m * 1e9:.0f}" for k, t in prof.items()))
        print()
        print(f"total {time.perf_counter() - t_all:.0f} s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
