"""Benchmark: time to compute the GPC gain table, with and without closed-loop analysis.

Run as ``python bench/bench_design.py``.  Prints figures; asserts nothing.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from _timing import best_of  # noqa: E402  (bench/ is on sys.path when run as a script)

from codegen.design import gpc  # noqa: E402
from codegen.design.margins import margins_reference, stability_margins  # noqa: E402
from codegen.base.config import GpcSpec, ModelSpec  # noqa: E402

__all__ = ["main"]

T_S = 1e-3
# The former python-control margins are timed for comparison up to this delay.
OLD_MARGINS_MAX_D = 100




def _fmt(t: float) -> str:
    return f"{t * 1e3:9.2f} ms" if t < 1.0 else f"{t:9.2f} s "


def main() -> None:
    """Print the benchmark figures."""
    m = ModelSpec()
    A, B = m.A, m.B
    spec = GpcSpec()
    print(f"model: A = {A}, B = {B}; hc = {spec.hc}, hi = d + {spec.hi_after_delay}, "
          f"hp = d + {spec.hp_after_delay}, lambda = {spec.lam:g}, alpha = {spec.reference_alpha}")
    print()
    print("gains only (analyse=False)")
    print(f"  {'delays':>10}  {'best time':>12}  {'per delay':>10}")
    prev = None
    for d_max in (12, 50, 100, 200, 500, 1000, 2000):
        s = dataclasses.replace(spec, d_max=d_max)
        repeat = 50 if d_max <= 100 else 5
        t = best_of(lambda: gpc.design_table(A, B, s, T_S, analyse=False), repeat)
        growth = "" if prev is None else f"   x{t / prev[1]:.1f} for x{(d_max + 1) / (prev[0] + 1):.1f} delays"
        print(f"  {'0..' + str(d_max):>10}  {_fmt(t)}  {t / (d_max + 1) * 1e6:7.1f} us{growth}")
        prev = (d_max, t)
    print("  targets: 0..12 < 10 ms, 0..1000 < 1 s")

    print()
    t = best_of(lambda: gpc.design_table(A, B, spec, T_S, analyse=True), 3)
    print(f"with analysis (poles + margins), d = 0..12: {_fmt(t).strip()}  "
          f"({t / 13 * 1e3:.1f} ms per delay)")

    print()
    print("analysis cost per delay (poles: roots of P; margins: numpy grid + refinement on the "
          "exact L)")
    print(f"  {'d':>5}  {'poles':>12}  {'margins':>12}  {'old margins':>12}")
    table = gpc.design_table(A, B, dataclasses.replace(spec, d_max=1000), T_S, analyse=False)
    Aa, Ba = np.asarray(A), np.asarray(B)
    sample_d = [0, 12, 50, 100, 200, 400, 1000]
    for d in sample_d:
        row = table[d]

        def poles(row=row):
            P = gpc.characteristic_polynomial(A, B, row.d, row.R, row.S)
            n0 = gpc._trim_noise(P, gpc._abs_bounds(Aa, Ba, row))
            return np.roots(P[:P.size - n0])

        def margins(row=row):
            return stability_margins(Aa, Ba, row.d, row.R, row.S)

        def old_margins(row=row):
            return margins_reference(gpc.loop_transfer(A, B, row.d, row.R, row.S, T_S), T_S)

        tp = best_of(poles, 3)
        tm = best_of(margins, 5)
        # The former python-control FRD computation, for comparison (small d only: it is slow).
        old = _fmt(best_of(old_margins, 1)) if d <= OLD_MARGINS_MAX_D else f"{'-':>12}"
        print(f"  {d:>5}  {_fmt(tp)}  {_fmt(tm)}  {old}")
    t = best_of(lambda: gpc.design_table(A, B, dataclasses.replace(spec, d_max=1000), T_S), 1)
    print(f"with analysis, d = 0..1000: {_fmt(t).strip()} (measured; "
          f"{t / 1001 * 1e3:.1f} ms per delay on average)")

if __name__ == "__main__":
    main()
