"""Benchmark: instructions per call of the generated ``<prefix>_step``, measured with callgrind.

Run as ``python bench/bench_step_cost.py``.  Prints figures; asserts nothing.

A small C driver calls the step M times on precomputed inputs; the cost per
step is (Ir of the driver with M steps − Ir of the same driver without the
steps) / M, so it includes the call itself. Beside it: the floor, the number
of multiply-adds the RST law needs per sample (n_y + n_du + 1), and the
step's own inclusive cost (callgrind ``--toggle-collect``). The delay window
is O(1) per sample: the cost does not change with its length N.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from codegen.emit.build import render_files  # noqa: E402
from codegen.base.config import load_config  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
M = 20000
FLAGS = ["-O2", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror"]

_DRIVER = r"""
#include <stdlib.h>
#include "P.h"

#define M %(m)du

static P_in_t inputs[M];

int main(int argc, char **argv)
{
    static P_instance_t inst;
    P_out_t out;
    volatile P_real_t sink;
    unsigned long s = 12345u;
    unsigned k;
    int steps = (argc > 1) && (atoi(argv[1]) != 0);
    for (k = 0u; k < M; ++k) {
        s = s * 1103515245u + 12345u;
        inputs[k].y = (P_real_t)(int)((s >> 16) %% 2001u - 1000u) * (P_real_t)1e-5;
        inputs[k].tau = (uint16_t)((s >> 8) %% 7u);
        inputs[k].new_measurement = ((s >> 4) %% 10u) < 7u;
        inputs[k].r = (P_real_t)0.01;
    }
    P_init(&inst);
    out.u = (P_real_t)0;
    for (k = 0u; k < M; ++k) {
        if (steps) {
            P_step(&inst, &inputs[k], &out);
        } else {
            out.u = inputs[k].y;
        }
        sink = out.u;
    }
    (void)sink;
    return 0;
}
"""


def _callgrind(exe: Path, args: list[str], work: Path, toggle: str | None = None) -> int:
    out = work / "callgrind.out"
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"]
    if toggle:
        cmd.append(f"--toggle-collect={toggle}")
    proc = subprocess.run(cmd + [str(exe), *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr)
    text = out.read_text()
    m = re.search(r"^(?:summary|totals):\s*(\d+)", text, re.M)
    return int(m.group(1))


def measure(cfg, method: str, numeric_type: str, cc: str, work: Path) -> dict:
    """Ir per step for one variant, plus the floor and the step's inclusive Ir."""
    prefix = "bench_gpc"
    files = render_files(cfg, method, prefix, numeric_type=numeric_type, analyse=False)
    src = work / f"{method}_{numeric_type}_{cc}"
    src.mkdir()
    for name, text in files.items():
        (src / name).write_text(text)
    driver = _DRIVER.replace("P_", f"{prefix}_").replace('"P.h"', f'"{prefix}.h"') % {"m": M}
    (src / "driver.c").write_text(driver)
    exe = src / "driver"
    # Separate translation units and no LTO: the step is a real call, as on an ECU.
    subprocess.run([cc, *FLAGS, "-I", str(src), str(src / "driver.c"), str(src / f"{prefix}.c"),
                    str(src / f"{prefix}_tables.c"), "-o", str(exe)], check=True)
    with_steps = _callgrind(exe, ["1"], src)
    baseline = _callgrind(exe, ["0"], src)
    inclusive = _callgrind(exe, ["1"], src, toggle=f"{prefix}_step")
    n_y = int(re.search(r"_N_Y (\d+)u", files[f"{prefix}.h"]).group(1))
    n_du = int(re.search(r"_N_DU (\d+)u", files[f"{prefix}.h"]).group(1))
    return {"per_step": (with_steps - baseline) / M, "inclusive": inclusive / M,
            "floor": n_y + n_du + 1, "n_y": n_y, "n_du": n_du}


def main() -> None:
    """Print the benchmark figures."""
    if not shutil.which("valgrind"):
        print("valgrind is not installed; nothing measured")
        return
    cfg = load_config(ROOT / "configs" / "dq250.toml")
    compilers = [c for c in ("gcc", "clang") if shutil.which(c)]
    print(f"instructions per {cfg.codegen.prefix}_step call (callgrind Ir, M = {M} calls, "
          f"d = {cfg.gpc.d_min}..{cfg.gpc.d_max}, N = {cfg.gpc.schedule_window}, {' '.join(FLAGS[:3])})")
    print(f"  {'method':<15} {'type':<8} {'cc':<6} {'Ir/step':>8} {'in step':>8} {'floor':>6} {'ratio':>6}")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for method in ("gain_scheduled", "average", "identification"):
            for numeric_type in ("float32", "float64"):
                for cc in compilers:
                    r = measure(cfg, method, numeric_type, cc, work)
                    print(f"  {method:<15} {numeric_type:<8} {cc:<6} {r['per_step']:8.1f} {r['inclusive']:8.1f} "
                          f"{r['floor']:6d} {r['per_step'] / r['floor']:6.2f}")
        print()
        print("delay window O(1): gain_scheduled, float32, gcc, window length N")
        for n in (1, 10, 100, 1000):
            c = dataclasses.replace(cfg, gpc=dataclasses.replace(cfg.gpc, schedule_window=n))
            sub = work / f"n{n}"
            sub.mkdir()
            r = measure(c, "gain_scheduled", "float32", compilers[0], sub)
            print(f"  N = {n:5d}: {r['per_step']:8.1f} Ir/step")
    print()
    print("floor = n_y + n_du + 1 multiply-adds (T r, S y, R du); without fused multiply-add each is a")
    print("multiply and a subtract, plus the loads, so about 3 instructions per multiply-add is the least")
    print("a scalar x86-64 step can do before the history shifts, the delay window and the saturation.")


if __name__ == "__main__":
    main()
