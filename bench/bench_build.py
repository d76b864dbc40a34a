"""Benchmark: wall time of `codegen build` (design + render + write) and the gain-table size.

Run as ``python bench/bench_build.py``.  Prints figures; asserts nothing.

For the default config (d = 0..12) the build runs as the CLI does, with the
closed-loop analysis that refuses an unstable design; for d_M = 1000 the
gains alone (``analyse=False``), since the analysis of 1001 delays is a
separate cost (see bench_design.py). Also the end-to-end `codegen build`
process (interpreter start and imports included).
"""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

t_import = time.perf_counter()
from _timing import best_of  # noqa: E402  (bench/ is on sys.path when run as a script)

from codegen.emit.build import build, render_all  # noqa: E402
from codegen.base.config import load_config  # noqa: E402

t_import = time.perf_counter() - t_import

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]




def _table_bytes(files: dict[str, str]) -> int:
    total = 0
    for name, text in files.items():
        if name.endswith("_tables.h"):
            total += int(re.search(r"gain table \((\d+) bytes\)", text).group(1))
    return total


def main() -> None:
    """Print the benchmark figures."""
    cfg = load_config(ROOT / "configs" / "dq250.toml")
    big = dataclasses.replace(cfg, gpc=dataclasses.replace(cfg.gpc, d_max=1000))
    print(f"import of codegen.emit.build (python-control, scipy; once per process): {t_import:.2f} s")
    print()
    print(f"  {'case':<44} {'best time':>10} {'C text':>10} {'table':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        cases = [
            ("d = 0..12, analysed (the CLI path)", cfg, True, 5),
            ("d = 0..12, gains only", cfg, False, 5),
            ("d = 0..1000, gains only", big, False, 2),
        ]
        for label, c, analyse, repeat in cases:
            for nt in ("float32", "float64"):
                cn = dataclasses.replace(c, codegen=dataclasses.replace(c.codegen, numeric_type=nt))
                out = Path(tmp) / f"{label[:12]}{nt}".replace(" ", "_")
                t = best_of(lambda: build(cn, out, analyse=analyse), repeat)
                files = render_all(cn, analyse=False)
                size = sum(len(v) for v in files.values())
                print(f"  {label + ', ' + nt:<44} {t:9.3f}s {size / 1e6:8.2f}MB {_table_bytes(files):10d} B")
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "codegen", "build", "--out", str(Path(tmp) / "cli")],
                              cwd=ROOT, capture_output=True, text=True, env=dict(os.environ))
        t_cli = time.perf_counter() - t0
    status = "ok" if proc.returncode == 0 else f"exit {proc.returncode}"
    print()
    print(f"`codegen build` end to end, default config (new process): {t_cli:.2f} s ({status})")
    print("table = sizeof(<prefix>_tables_t): (4 + rows x (1 + n_y + n_du)) reals; the rows are padded to")
    print("the longest R, as the reference steps every padded coefficient.")


if __name__ == "__main__":
    main()
