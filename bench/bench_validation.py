"""Benchmark: the shipped tuned design against the requirements on the physical simulator, and `codegen tune`'s time.

Runs the validation of ``codegen compare`` (steps up and down of every size
of ``compare.steps``, a ramp and a sequence, on the nominal plant and the
±20 % spread) with ``--runs`` network seeds (default 200), prints the verdict
table of every controller, the settling speed-up of the configured
controller over the best of PI and Smith per step scenario, and with
``--tune`` the wall time of the tuner on the default search space.

    python bench/bench_validation.py [--runs N] [--spread-runs N] [--tune]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from codegen.base.config import load_config  # noqa: E402
from codegen.study.campaign.requirements import evaluate, summary_line, verdict_markdown  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]


def _speedups(rep) -> list[str]:
    val = rep.validation
    name = val.configured
    lines = []
    for i, sc in enumerate(val.scenarios):
        if not sc.step_like or len(val.nominal[name].scenarios[i].segments) != 1:
            continue
        mean = {n: float(np.mean(val.nominal[n].scenarios[i].settling_time_s[:, 0])) for n in (name, "pi", "smith")}
        best = min(mean["pi"], mean["smith"])
        lines.append(f"  {sc.name:>16}: {name} {mean[name] * 1e3:7.1f} ms, best of PI/Smith {best * 1e3:7.1f} ms, "
                     f"speed-up {best / mean[name]:.2f}x")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--spread-runs", type=int, default=50)
    ap.add_argument("--tune", action="store_true", help="also time codegen tune on the default search space")
    args = ap.parse_args(argv)
    cfg = load_config(ROOT / "configs/dq250.toml")
    design = load_config(ROOT / "configs/dq250_identified.toml")
    cfg = dataclasses.replace(cfg, spread=dataclasses.replace(cfg.spread, runs=args.spread_runs))
    t0 = time.perf_counter()
    rep = evaluate(cfg, design, runs=args.runs)
    seconds = time.perf_counter() - t0
    print(f"validation: {args.runs} seeds nominal, {args.spread_runs} per spread plant "
          f"({len(rep.validation.spread_labels)} plants), {seconds:.1f} s")
    sys.stdout.write(verdict_markdown(rep))
    print(summary_line(rep))
    print("settling speed-up per step scenario (nominal plant, mean over the seeds):")
    print("\n".join(_speedups(rep)))
    if args.tune:
        from codegen.study.tune import tune

        t0 = time.perf_counter()
        res = tune(load_config(ROOT / "configs/dq250.toml"), design)
        print(f"codegen tune (default [tune], {len(res.screened)} candidates screened, {len(res.finals)} finalists): "
              f"{time.perf_counter() - t0:.0f} s; best {res.best.candidate.text()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
