"""Benchmark: the wall time of `codegen verify` on the default config, split by what it runs.

The split comes from runs with parts switched off (each a fresh call of
verify_c_dir on the committed generated_c/, builds cached by the first run):
host checks alone (closed loop, regression, golden; no coverage, no ARM), the
added cost of the coverage (directed vectors, observability, structural
coverage), and of the targets (ARMv7 under qemu-user, the Cortex-M4F report,
the object rules, PIL on four Cortex-M machines).

    python bench/bench_verify.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from codegen.base.config import load_config  # noqa: E402
from verify.suite import VerifyOptions, verify_c_dir  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]


def _time(**kw) -> float:
    t0 = time.perf_counter()
    rep = verify_c_dir(load_config(ROOT / "configs/dq250.toml"), ROOT / "generated_c", VerifyOptions(**kw))
    if not rep.ok:
        raise SystemExit("verify failed: the benchmark needs a passing default config")
    return time.perf_counter() - t0


def main() -> int:
    _time()  # warm the build caches
    host = _time(arm="off", coverage=False)
    with_cov = _time(arm="off", coverage=True)
    full = _time(arm="auto", coverage=True)
    print(f"codegen verify, default config (generated_c/), 11 scenarios incl. the 100,000-sample run:")
    print(f"  host checks (child process start, closed loop, regression, golden): {host:5.1f} s")
    print(f"  + coverage (directed vectors, observability, statements/branches/MC-DC): {with_cov - host:5.1f} s")
    print(f"  + targets (ARMv7 qemu-user, Cortex-M4F report, object rules, PIL on 4 Cortex-M): {full - with_cov:5.1f} s")
    print(f"  total: {full:5.1f} s (target < 60 s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
