"""Benchmark: Cortex-M4F sizes and stack use of the generated C, and runner throughput on the host and under qemu-arm.

Run as ``python bench/bench_cortex_m4.py [C_DIR]`` (default ``generated_c/``).
Prints figures; asserts nothing. Needs arm-none-eabi-gcc, arm-linux-gnueabihf-gcc
and qemu-arm (a missing tool is reported and its part skipped).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from verify.targets import arm, cortex_m4, runner_io
from verify.binding.cbuild import CBuildError, find_prefixes  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
N = 200_000


def _throughput(binary: Path, real: str, emulator: str | None) -> float:
    rng = np.random.default_rng(0)
    y = rng.normal(0.01, 0.001, N)
    r = np.full(N, 0.01)
    tau = rng.integers(0, 8, N).astype(np.uint16)
    new = rng.random(N) >= 0.2
    stim = runner_io.encode_stimulus(y, tau, new, r, real=real)
    t0 = time.perf_counter()
    out = (arm.run_on_qemu(binary, stim) if emulator else arm.run_on_host(binary, stim))
    dt = time.perf_counter() - t0
    if len(out) != N:
        raise runner_io.RunnerError(f"{binary}: {len(out)} samples for {N}")
    return N / dt


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    c_dir = Path(argv[0]) if argv else ROOT / "generated_c"
    prefixes = find_prefixes(c_dir)
    if not prefixes:
        print(f"{c_dir}: no generated C")
        return 1
    with tempfile.TemporaryDirectory(prefix="bench-arm-") as work:
        for prefix in prefixes:
            real = arm.header_real_type(c_dir, prefix)
            try:
                rep = cortex_m4.cortex_m4_report(c_dir, prefix)
            except CBuildError as exc:
                print(f"{prefix}: Cortex-M4F report skipped: {exc}")
            else:
                print(rep.format())
                t = rep.total
                print(f"{prefix} ({real}): flash {t.flash} B (text {t.text} + rodata {t.rodata} + data {t.data}), "
                      f"static RAM {t.ram} B, instance {rep.instance_bytes} B, "
                      f"step stack {rep.step_stack} B ({rep.step_stack_kind}"
                      f"{', plus callees ' + ', '.join(rep.step_callees) if rep.step_callees else ''})\n")
            for name, build, emulator in (("host", arm.host_build, None), ("qemu-arm", arm.cross_build, "qemu")):
                try:
                    binary = build(c_dir, prefix, real, work)
                    rate = _throughput(binary, real, emulator)
                except (CBuildError, runner_io.RunnerError) as exc:
                    print(f"{prefix}: {name} runner skipped: {exc}")
                    continue
                print(f"{prefix}: {name} runner: {rate:,.0f} samples/s over {N:,} samples (process start, "
                      f"I/O and decoding included)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
