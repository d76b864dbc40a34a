"""Benchmark: rows per second of ``codegen verify --log`` on a 10^6-sample log, with the twin and with the C.

Run as ``python bench/bench_log_check.py [N]``. Prints figures; asserts nothing but agreement.

The log is written by the generated C (the stand-in ECU, generated_c/ through cffi) in closed
loop with the config's plant over the long scenario, then written as CSV (C99 hex floats).
Measured, one core, best of a few runs:

1. the replay and bit comparison with the scalar twin (:class:`codegen.law.gpc.GpcController`,
   one Python step per row: the one-log case; the array form pays off over many instances, not
   over the rows of one log, whose steps depend on each other);
2. the same with the generated C through cffi (``--log-c``);
3. the array twin :class:`codegen.law.gpc_batch.BatchGpcController` with m = 1 (on the first
   10^5 rows), to show why the scalar twin is the one used;
4. reading the CSV (parse and checks).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from codegen.base.config import load_config  # noqa: E402
from codegen.law.gpc_batch import BatchGpcController  # noqa: E402
from verify.binding.cbuild import build_module  # noqa: E402
from verify.binding.numeric import codec_of  # noqa: E402
from verify.binding.twin import CBinding, make_twin  # noqa: E402
from verify.replay.check import CLogStepper, TwinStepper, differing, replay  # noqa: E402
from verify.replay.log import log_csv_text, read_log  # noqa: E402
from verify.replay.record import record_log  # noqa: E402
from verify.sil.scenarios import default_scenarios  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]


def _rate(label: str, n: int, fn, repeat: int = 2) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    print(f"{label:<44} {best:8.3f} s   {n / best:12,.0f} rows/s")
    return result


def _batch_m1(twin, log, m: int) -> None:
    # The array form with one instance: numpy per row costs more than it saves; checked bit for bit all the same.
    b = BatchGpcController(twin, 1)
    b.reset()
    y, r = log.y[:m].reshape(m, 1), log.r[:m].reshape(m, 1)
    tau, new = log.tau[:m].astype(np.uint16).reshape(m, 1), log.new[:m].reshape(m, 1)
    u = np.empty(m, dtype=log.u.dtype)
    st = np.empty(m, dtype=np.int64)
    for i in range(m):
        u[i] = b.step(y[i], tau[i], new[i], r[i])[0]
        st[i] = b.out_status[0]
    assert np.array_equal(u.view(np.uint32), log.u[:m].view(np.uint32)) and np.array_equal(st, log.status[:m])


def main(n: int = 1_000_000) -> None:
    cfg = load_config(ROOT / "configs" / "dq250.toml")
    twin = make_twin(cfg, "gain_scheduled", "float32")
    binding = CBinding(build_module(ROOT / "generated_c"), "clutch_gpc", "float32")
    sc = default_scenarios(cfg, long_n=n, only=("long",))[0]
    t0 = time.perf_counter()
    log = record_log(cfg, CLogStepper(binding), sc, codec_of(twin))
    print(f"log of the C in closed loop: {log.n} rows in {time.perf_counter() - t0:.1f} s")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.csv"
        path.write_text(log_csv_text(log))
        print(f"CSV: {path.stat().st_size / 1e6:.1f} MB")
        log = _rate("read the CSV (parse, checks)", log.n, lambda: read_log(path, "float32"), repeat=1)

    def check(stepper):
        u, status = replay(stepper, log)
        diff = differing(log, u, status)
        assert not diff.any(), "the log must agree"
        return diff

    _rate("replay + compare, scalar twin (GpcController)", log.n, lambda: check(TwinStepper(twin)))
    _rate("replay + compare, generated C (cffi)", log.n, lambda: check(CLogStepper(binding)))
    m = min(log.n, 100_000)
    _rate(f"array twin BatchGpcController, m = 1 ({m} rows)", m, lambda: _batch_m1(twin, log, m), repeat=1)
    print(f"numpy {np.__version__}, {log.n} rows agree bit for bit")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000)
