"""The speed/overshoot/saturation trade-off of the buffered GPC on the physical simulator.

For a few designs (hc, hp − d, λ, T = (1 − root·q⁻¹)^order, d; d_b = 6) and a
reference that enters through β + (1 − β)·T(q⁻¹)/T(1) (β = 1: the scalar
T_ref the C implements; β < 1 partly cancels T in the setpoint response, the
r history it needs is not in the C), steps of ±0.01 m and ±0.2 m, 20 network
seeds, 0.5 s: mean rise and settling, worst overshoot, share of samples at a
voltage limit.

    python examples/buffered_tradeoff_study.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.signal import lfilter

from codegen.study.closedloop import PhysicalPlant
from codegen.study.compare import make_scenario, run_batch
from codegen.design.step_check import step_metrics
from codegen.base.config import load_config
from codegen.design.methods import design_method
from codegen.law.gpc import gpc_controller
from codegen.network.links import realise
from codegen.model.plant import PlantModel
from codegen.model.simulator import Simulator
from codegen.study.tune import Candidate, apply_candidate

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = [  # (hc, hp − d, λ, root, order, d − d_b)
    (3, 80, 0.01, 0.9, 3, 2),   # the shipped tuned design
    (2, 50, 0.1, 0.9, 2, 2),    # fastest small steps of the grid that stays stable at 0.2 m
    (2, 80, 0.3, 0.85, 3, 1),   # fast small steps, unstable against the limits at 0.2 m
    (3, 30, 0.1, 0.93, 2, 2),
]
BETAS = (1.0, 0.6)
STEPS = (0.01, -0.01, 0.2, -0.2)
RUNS, DURATION = 20, 0.5


def main() -> None:
    base = load_config(ROOT / "configs/dq250_identified.toml")
    plant = PhysicalPlant(Simulator(PlantModel(base.plant), base.T), base.model.u0)
    n = int(round(DURATION / base.T))
    nets = [realise(base.network, n, seed=s) for s in range(1, RUNS + 1)]
    lo, hi = base.actuator.u_min, base.actuator.u_max
    for hc, hp, lam, root, order, off in DESIGNS:
        cand = Candidate(hc, hp, lam, root, order, 6, off)
        cfg = apply_candidate(base, cand)
        ctrl = gpc_controller(cfg, design_method(cfg, "buffered"))
        t = np.asarray(cfg.gpc.t_filter)
        for beta in BETAS:
            fir = (1.0 - beta) * t / t.sum()
            fir[0] += beta
            cells = []
            for step in STEPS:
                sc = make_scenario("step", step, DURATION, base.T, base.model.y0)
                r = lfilter(fir, [1.0], np.concatenate([np.full(t.size, base.model.y0), sc.r]))[t.size:]
                res = run_batch(plant, ctrl, nets, r, base.model.u0, base.model.y0)
                m = np.array([step_metrics(res.y[i], sc.r[0], base.T) for i in range(RUNS)])
                sat = 100.0 * np.mean((res.u <= lo) | (res.u >= hi))
                with np.errstate(all="ignore"):
                    cells.append(f"{step:+.2f} m: rise {np.mean(m[:, 0]) * 1e3:5.1f} ms, overshoot "
                                 f"{np.max(m[:, 1]):5.2f} %, settling {np.mean(m[:, 2]) * 1e3:5.1f} ms, "
                                 f"at a limit {sat:4.1f} %")
            print(f"{cand.text()}, beta = {beta:g}")
            for c in cells:
                print("   " + c)


if __name__ == "__main__":
    main()
