"""Benchmark: closed-loop steps per second of the controllers, and the Monte Carlo of ``codegen compare``."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from _timing import best_of  # noqa: E402  (bench/ is on sys.path when run as a script)

from codegen.study.closedloop import (  # noqa: E402
    ArxPlant,
    PhysicalPlant,
    make_controllers,
    run_closed_loop,
)
from codegen.study.compare import compare, run_batch  # noqa: E402
from codegen.base.config import ModelSpec, load_config  # noqa: E402
from codegen.network.links import realise  # noqa: E402
from codegen.model.plant import PlantModel  # noqa: E402
from codegen.model.simulator import Simulator  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
N = 300  # samples: a 0.3 s step at T = 1 ms
BATCH = 1000


def _identified(cfg, sim):
    """configs/dq250_identified.toml, or a stand-in of the same size (paper's A, B scaled to the simulator)."""
    path = ROOT / "configs/dq250_identified.toml"
    if path.exists():
        return load_config(path), path.name
    x0, x1 = float(sim.initial_state(0.08)[7]), float(sim.initial_state(0.085)[7])
    scale = (x1 - x0) / 0.005 / (sum(cfg.model.B) / sum(cfg.model.A))
    model = ModelSpec(source="identified", A=cfg.model.A, B=tuple(b * scale for b in cfg.model.B), u0=0.08, y0=x0)
    stand_in = dataclasses.replace(cfg, model=model, gpc=dataclasses.replace(cfg.gpc, lam=cfg.gpc.lam * scale**2),
                                   actuator=dataclasses.replace(cfg.actuator, u_min=0.0, u_max=0.114))
    return stand_in, "stand-in (dq250_identified.toml missing: paper's A, B scaled to the simulator's gain)"




def _steps_table(title, plant, ctrls, u0, y0, scalar_runs, batch_runs, spec):
    r = np.full(N, y0 + 0.01)
    nets = [realise(spec, N, seed=s) for s in range(batch_runs)]
    print(title)
    print(f"  {'controller':<20} {'scalar [steps/s]':>17} {'batch of ' + str(batch_runs) + ' [steps/s]':>24} {'speed-up':>9}")
    for name, c in ctrls.items():
        run_closed_loop(plant, c, nets[0], r, u0, y0)  # warm-up (numba, caches)
        ts = best_of(lambda: [run_closed_loop(plant, c, nets[i], r, u0, y0) for i in range(scalar_runs)], 1)
        tb = best_of(lambda: run_batch(plant, c, nets, r, u0, y0), 1)
        s_rate = scalar_runs * N / ts
        b_rate = batch_runs * N / tb
        print(f"  {name:<20} {s_rate:>17,.0f} {b_rate:>24,.0f} {b_rate / s_rate:>8.0f}x")
    print()


def main() -> None:
    """Print the benchmark figures.

    Run as ``python bench/bench_closed_loop.py``; asserts nothing.

    1. Steps per second per controller with the scalar loop
       (:func:`codegen.study.closedloop.run_closed_loop`, one run at a time) and
       with the batch loop (:func:`codegen.study.compare.run_batch`, all runs in
       lockstep), on the ARX model and on the physical simulator.
    2. The time of a Monte Carlo of a 0.3 s step (300 samples) for all
       controllers as :func:`codegen.study.compare.compare` runs it (loops,
       metrics, statistics; no figures) for 10, 100 and 1000 runs.
    """
    base = load_config(ROOT / "configs/dq250.toml")
    cfg = dataclasses.replace(base, compare=dataclasses.replace(base.compare, scenario="step", duration=N * base.T))
    sim = Simulator(PlantModel(cfg.plant), cfg.T)
    ident, ident_name = _identified(cfg, sim)
    paper = make_controllers(cfg)
    print(f"closed loop, {N} samples per run, network {cfg.network.distribution} "
          f"τ_sc {cfg.network.sc_delay}, τ_ca {cfg.network.ca_delay}; one process, single thread")
    print(f"physical design: {ident_name}")
    print()
    _steps_table("ARX model (paper's design)", ArxPlant(cfg.model.A, cfg.model.B), paper, 0.0, 0.0, 20, BATCH,
                 cfg.network)
    u0, y0 = ident.model.u0, ident.model.y0
    _steps_table("physical simulator (identified design)", PhysicalPlant(sim, u0), make_controllers(ident),
                 u0, y0, 5, 200, cfg.network)

    print("Monte Carlo of codegen compare: every controller of each case (the paper's 6, gpc_scheduled with the")
    print("other τ rule, and gpc_tuned where the design config is not the paper's: 7 on ARX, 8 + 7 physical),")
    print("loops + step_info metrics + statistics, no figures; includes designing the controllers (~0.35 s per design)")
    print(f"  {'runs':>6} {'ARX only':>10} {'per run':>9} {'ARX + 2 physical':>17} {'per run':>9}")
    rows = []
    for runs in (10, 100, 1000):
        ta = best_of(lambda: compare(cfg, runs=runs), 1)
        tp = best_of(lambda: compare(cfg, ident, runs=runs), 1)
        rows.append((runs, ta, tp))
        print(f"  {runs:>6} {ta:>9.2f}s {ta / runs * 1e3:>7.2f}ms {tp:>16.2f}s {tp / runs * 1e3:>7.2f}ms")
    (r1, a1, p1), (r2, a2, p2) = rows[-2], rows[-1]
    print(f"  marginal cost per run (100 -> 1000): ARX {(a2 - a1) / (r2 - r1) * 1e3:.2f} ms, "
          f"with physical {(p2 - p1) / (r2 - r1) * 1e3:.2f} ms; time = fixed + runs x marginal (linear)")
    print("  target: 1000 runs of a 0.3 s step for all controllers < 60 s on one core")


if __name__ == "__main__":
    main()
