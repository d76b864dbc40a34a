"""Benchmark: campaign throughput on the physical simulator, serial vs local processes vs a Dask LocalCluster.

One run of the shipped spec (``configs/campaign_dq250.toml``, its draws cut
to ``--runs``): the design time, then the same campaign serially (in this
process), on ``--workers`` local processes and on a Dask LocalCluster of as
many single-threaded workers, each into its own folder (the files must be
byte-identical; checked). Each executor is warmed first with a one-chunk
campaign per worker (worker start, imports, compiled kernels loaded), timed
apart. Printed: closed-loop runs per second, the speed-up and parallel
efficiency over serial, where the time goes (simulator tables, network
draws, stepping, metrics, encoding, and what the workers did not spend in
chunks: scheduling, transfer, writing, imbalance), the per-run-sample cost
against ``codegen compare``'s batched loop on the same controllers and
scenarios, and the time for 10^6 physical runs on N workers from the
measured per-chunk cost.

    python bench/bench_campaign.py [--runs 100] [--chunk-runs N] [--workers 2] [--skip-dask]
"""

from __future__ import annotations

import argparse
import dataclasses
import filecmp
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from codegen.study.campaign.chunks import run_chunk  # noqa: E402
from codegen.study.campaign.executors import ChunkExecutor, InlineExecutor, open_executor  # noqa: E402
from codegen.study.campaign.plan import make_plan  # noqa: E402
from codegen.study.campaign.run import run_campaign  # noqa: E402
from codegen.study.campaign.spec import load_spec  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
_PHASES = ("tables_s", "networks_s", "stepping_s", "metrics_s", "encode_s")


def _same_files(a: Path, b: Path) -> bool:
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    fb = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    return fa == fb and all(filecmp.cmp(a / p, b / p, shallow=False) for p in fa)


def _warm(ex: ChunkExecutor, spec, tmp: Path) -> float:
    """A campaign of one small chunk per worker, so that every worker has imported and loaded its kernels."""
    small = dataclasses.replace(spec, runs=ex.workers, chunk_runs=1, scenarios=spec.scenarios[:1])
    t0 = time.perf_counter()
    run_campaign(make_plan(small), tmp / "warm", ex)
    return time.perf_counter() - t0


def _loop(n: int) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i * i
    return time.perf_counter() - t0


def cpu_ceiling(workers: int, n: int = 10**7) -> float:
    """The speed-up ``workers`` processes of a pure-Python loop get on this machine now (its other load included)."""
    import concurrent.futures as cf

    one = _loop(n)
    with cf.ProcessPoolExecutor(workers) as pool:
        list(pool.map(_loop, [1000] * workers))  # started
        t0 = time.perf_counter()
        list(pool.map(_loop, [n] * workers))
        wall = time.perf_counter() - t0
    return workers * one / wall


def _compare_reference(plan) -> float:
    """Seconds per run-sample of codegen compare's batch loop and metrics on one chunk's columns.

    The same controllers, scenarios and batches as a chunk (per variant and
    scenario length, chunk_runs x network cases x scenarios columns), all
    on the nominal plant: what the campaign costs without per-draw plants.
    """
    from codegen.study.batch_loop import run_links, stack_links
    from codegen.study.campaign.validation import error_samples, geometry, segment_metrics
    from codegen.study.plants import PhysicalPlant
    from codegen.network.links import realise
    from codegen.model.plant import PlantModel
    from codegen.model.simulator import Simulator

    spec = plan.spec
    sim = Simulator(PlantModel(spec.base.plant), spec.base.T)
    y0 = float(sim.initial_state(plan.u0)[7])
    n_err = error_samples(spec.base)
    by_len: dict[int, list] = {}
    for sc in spec.scenarios:
        b = sc.build(spec.base.T, y0)
        by_len.setdefault(b.n, []).append(b)
    t0 = time.perf_counter()
    samples = 0
    for n, built in by_len.items():
        per = spec.chunk_runs * len(spec.networks)
        nets = [realise(spec.networks[0].network, n, seed=s) for s in range(per)]
        cols = [(b, i) for b in built for i in range(per)]
        links = stack_links([nets[i] for _, i in cols])
        r2 = np.ascontiguousarray(np.stack([b.r for b, _ in cols], axis=1))
        for ctrl in plan.controllers:
            res = run_links(PhysicalPlant(sim, plan.u0).batch(len(cols)), ctrl, links, r2, plan.u0, y0)
            for k, (b, _) in enumerate(cols):
                segment_metrics(b, geometry(b, y0), res.y[k:k + 1], res.u[k:k + 1], n_err, plan.u_limits)
            samples += len(cols) * n
    return (time.perf_counter() - t0) / samples


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", type=Path, default=ROOT / "configs/campaign_dq250.toml")
    ap.add_argument("--runs", type=int, default=100, help="plant draws (default 100)")
    ap.add_argument("--chunk-runs", type=int, default=None, help="draws per chunk (default: the spec's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-dask", action="store_true")
    args = ap.parse_args(argv)

    spec = load_spec(args.spec)
    spec = dataclasses.replace(spec, runs=args.runs, chunk_runs=min(args.chunk_runs or spec.chunk_runs, args.runs))
    t0 = time.perf_counter()
    plan = make_plan(spec)
    design_s = time.perf_counter() - t0
    samples_per_draw = spec.scenario_samples() * len(spec.variants) * len(spec.networks)
    run_samples = samples_per_draw * spec.runs
    per_chunk = spec.rows // plan.n_chunks
    print(f"spec {args.spec.name}: {spec.runs} draws x {len(spec.variants)} variants x {len(spec.networks)} network "
          f"cases x {len(spec.scenarios)} scenarios = {spec.rows:,} closed-loop runs ({run_samples:,} run-samples), "
          f"{plan.n_chunks} chunks of {per_chunk:,} runs")
    print(f"design of {len(spec.variants)} variants: {design_s:.2f} s (once, in the parent); "
          f"load average before the runs {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")

    ceiling = cpu_ceiling(args.workers)
    print(f"CPU ceiling: {args.workers} processes of a pure-Python loop run {ceiling:.2f}x as fast as one, now "
          f"(what any {args.workers}-worker speed-up below is bounded by on this machine)")
    results = {}
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        # Serial reference: this process, kernels loaded by a warm-up chunk first.
        ex = ChunkExecutor(InlineExecutor(), 1, "this process")
        warm = _warm(ex, spec, tmp / "serial")
        run = run_campaign(plan, tmp / "serial" / "out", ex)
        results["serial"] = (run, warm, 0.0)
        kinds = [("local", f"{args.workers} local processes")]
        if not args.skip_dask:
            kinds.append(("dask", f"Dask LocalCluster, {args.workers} workers"))
        for kind, label in kinds:
            t0 = time.perf_counter()
            with open_executor(kind, args.workers) as ex:
                start = time.perf_counter() - t0
                warm = _warm(ex, spec, tmp / kind)
                run = run_campaign(plan, tmp / kind / "out", ex)
            results[label] = (run, warm, start)
            same = _same_files(tmp / "serial" / "out", tmp / kind / "out")
            print(f"{label}: files byte-identical to serial: {same}")
            if not same:
                return 1

    base = results["serial"][0]
    print()
    print("| executor | start [s] | warm-up [s] | campaign [s] | runs/s | speed-up | efficiency | "
          "in chunks [worker·s] | not in chunks [worker·s] |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for label, (run, warm, start) in results.items():
        workers = 1 if label == "serial" else args.workers
        speed = base.wall_s / run.wall_s
        busy = run.timing["total_s"]
        idle = workers * run.wall_s - busy
        print(f"| {label} | {start:.1f} | {warm:.1f} | {run.wall_s:.1f} | {spec.rows / run.wall_s:,.0f} | "
              f"{speed:.2f}x | {100 * speed / workers:.0f} % | {busy:.1f} | {idle:.1f} |")
    print()
    print("where a chunk's time goes (summed over chunks, worker·s):")
    print("| executor | " + " | ".join(p[:-2] for p in _PHASES) + " |")
    print("| --- |" + " ---: |" * len(_PHASES))
    for label, (run, _, _) in results.items():
        print(f"| {label} | " + " | ".join(f"{run.timing.get(p, 0.0):.1f}" for p in _PHASES) + " |")

    # One chunk and compare's loop on the same columns, back to back, twice (the machine may be shared).
    chunk_samples = samples_per_draw * len(plan.chunk_runs(0))
    ours = no_tables = ref = float("inf")
    for _ in range(2):
        t = run_chunk(plan, 0).timing
        ours = min(ours, t["total_s"] / chunk_samples)
        no_tables = min(no_tables, (t["total_s"] - t["tables_s"]) / chunk_samples)
        ref = min(ref, _compare_reference(plan))
    print()
    print(f"per run-sample, one chunk and compare's batch loop on the same controllers, scenarios and batches, "
          f"back to back: campaign {ours * 1e6:.2f} us ({no_tables * 1e6:.2f} us without the per-draw simulator "
          f"tables), compare {ref * 1e6:.2f} us: {ours / ref:.2f}x ({no_tables / ref:.2f}x without tables)")
    t = base.timing
    per_run = t["total_s"] / spec.rows
    par = results.get(f"{args.workers} local processes", (base,))[0]
    eff = base.wall_s / par.wall_s / args.workers
    print(f"per closed-loop run (this spec's scenario mix, {spec.scenario_samples() / len(spec.scenarios):,.0f} "
          f"samples on average): {per_run * 1e3:.2f} ms serial")
    print("10^6 physical runs, from the measured per-chunk cost and the measured parallel efficiency "
          f"({100 * eff:.0f} % on {args.workers} workers, assumed beyond):")
    for n in (1, 2, 8, 32, 128):
        e = 1.0 if n == 1 else eff
        print(f"  {n:>4} workers: {1e6 * per_run / (n * e) / 3600:6.2f} h")
    return 0


if __name__ == "__main__":
    sys.exit(main())
