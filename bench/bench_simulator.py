"""Benchmark of the exponential-integrator simulator: speed, and accuracy and speed against Radau.

Run as ``python bench/bench_simulator.py``.  Prints figures only; the targets
are reported, never asserted (benchmarks do not fail builds).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import scipy.signal

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _timing import best_of  # noqa: E402  (bench/ is on sys.path when run as a script)

from codegen.model.plant import PlantModel  # noqa: E402
from codegen.model.simulator import Simulator  # noqa: E402
from codegen.model.simulator_reference import reference_run  # noqa: E402

T = 1e-3
SIGNALS = ("x", "P_R", "P_L", "x_p", "Q_L", "i")




def prbs(bits: int, hold: int, lo: float, hi: float, lead: int = 10) -> np.ndarray:
    seq = scipy.signal.max_len_seq(bits)[0]
    return np.r_[np.full(lead, lo), np.repeat(np.where(seq, hi, lo), hold)]


def main() -> None:
    model = PlantModel()
    rng_op = model.operating_range()
    t0 = time.perf_counter()
    sim = Simulator(model, T)
    t_build = time.perf_counter() - t0
    # Compile (or load from numba's cache) every kernel before timing.
    t0 = time.perf_counter()
    sim.run(np.full(3, 0.05))
    sim.run(np.full((2, 3), 0.05))
    sim.step(sim.initial_state(0.05), 0.05)
    sim.step(np.zeros((2, 9)), np.zeros(2))
    t_jit = time.perf_counter() - t0

    print(f"Simulator(T={T:g} s, n_sub={sim.n_sub}, n_grid={sim.n_grid}, n_fine={sim.n_fine})")
    print(f"  tables built in {t_build * 1e3:.1f} ms; numba compile/cache load {t_jit:.1f} s "
          "(excluded from all timings below: kernels warmed up first)")
    print(f"  operating range u = [{rng_op.u_min:.4f}, {rng_op.u_max:.4f}] V, "
          f"chatter band u = ({rng_op.chatter_u[0]:.4f}, {rng_op.chatter_u[1]:.4f}) V")

    # One trajectory: random held voltages over the operating range, which
    # cross the chatter band (and switch phase) now and then.
    gen = np.random.default_rng(1)
    n1 = 200_000
    u1 = np.repeat(gen.uniform(0.0, rng_op.u_max, n1 // 20), 20)
    t1 = best_of(lambda: sim.run(u1))
    sw1 = sim.run(u1).n_switches
    print(f"\none trajectory: {n1} samples in {t1 * 1e3:.1f} ms = {n1 / t1:,.0f} steps/s "
          f"({sw1} phase switches)  [target >= 20,000]")

    runs, nb = 1000, 1000
    ub = np.repeat(gen.uniform(0.0, rng_op.u_max, (runs, nb // 20)), 20, axis=1)
    tb = best_of(lambda: sim.run(ub), repeat=2)
    print(f"batch: {runs} x {nb} samples in {tb:.2f} s = {runs * nb / tb:,.0f} trajectory-steps/s "
          "(one core)  [target >= 1,000,000]")

    z = sim.initial_state(0.05)
    ns = 20_000

    def stepping():
        zz = z.copy()
        for _ in range(ns):
            sim.step(zz, 0.06, out=zz)

    ts = best_of(stepping)
    print(f"step(): {ns / ts:,.0f} calls/s for one state ({ts / ns * 1e6:.1f} us per call, "
          "Python call overhead included)")

    # Accuracy and speed against Radau on a PRBS across the chatter band.
    lo, hi = 0.015, 0.045
    u = prbs(6, 5, lo, hi)
    t0 = time.perf_counter()
    ref = reference_run(model, T, u)
    t_ref = time.perf_counter() - t0
    res = sim.run(u)
    t_sim = best_of(lambda: sim.run(u), repeat=5)
    print(f"\nPRBS {lo:g}/{hi:g} V, {u.size} samples of {T * 1e3:g} ms, "
          f"{ref.n_switches} phase switches (simulator: {res.n_switches})")
    worst = 0.0
    for name in SIGNALS:
        a, b = getattr(res, name), getattr(ref, name)
        err = float(np.max(np.abs(a - b)) / (b.max() - b.min()))
        worst = max(worst, err)
        print(f"  max |sim - ref| / range({name:>3}) = {err:.2e}")
    print(f"  worst {worst:.2e}  [target <= 1e-4]")
    print(f"  solve_ivp(Radau, rtol=1e-10, atol=1e-10 x state scales, restarted at each switch): "
          f"{t_ref:.2f} s")
    print(f"  simulator: {t_sim * 1e3:.3f} ms  ->  {t_ref / t_sim:,.0f}x faster  [target >= 50x]")


if __name__ == "__main__":
    main()
