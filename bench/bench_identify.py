"""Benchmark: ``codegen identify --data`` on a 10-minute recording at 1 kHz (600,000 samples).

The recording is a PRBS run of the physical simulator with sensor noise and quantisation, written
as CSV and MDF4. Prints the time to read and check it and the time of the 48-candidate order search
(target: under 10 s). Run as ``python bench/bench_identify.py``. Prints figures; asserts nothing.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from codegen.base.config import load_config  # noqa: E402
from codegen.model.arx import prbs  # noqa: E402
from codegen.model.data_ident import (DataIdentOptions, prepare_segments, residual_tests,  # noqa: E402
                                      search_orders)
from codegen.model.plant import PlantModel  # noqa: E402
from codegen.model.recording import check_recording, read_recording  # noqa: E402
from codegen.model.simulator import Simulator  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = 600_000
REST = 100


def _recording(cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    spec = cfg.identification
    plant = PlantModel(cfg.plant)
    du = spec.amplitude * prbs(spec.prbs_bits, spec.bit_hold, SAMPLES - REST, seed=1)
    u = np.concatenate([np.full(REST, spec.u0), spec.u0 + du])
    y = Simulator(plant, cfg.T).run(u, z0=plant.equilibrium(spec.u0)).x_p[:-1]
    rng = np.random.default_rng(0)
    y = np.round((y + rng.normal(0.0, 3e-5, y.size)) / 1e-5) * 1e-5
    return np.arange(SAMPLES) * cfg.T, u, y


def _write(folder: Path, t, u, y) -> tuple[Path, Path]:
    from asammdf import MDF, Signal

    csv = folder / "bench.csv"
    with open(csv, "w") as fh:
        fh.write("t,u,y\n")
        np.savetxt(fh, np.column_stack([t, u, y]), delimiter=",", fmt="%.17g")
    mf4 = folder / "bench.mf4"
    mdf = MDF(version="4.10")
    mdf.append([Signal(u, t, name="u", unit="V"), Signal(y, t, name="y", unit="m")], acq_name="bench")
    mdf.save(mf4, overwrite=True)
    mdf.close()
    return csv, mf4


def main() -> None:
    """Print the benchmark figures."""
    cfg = load_config(ROOT / "configs/dq250.toml")
    t0 = time.perf_counter()
    t, u, y = _recording(cfg)
    print(f"recording: {SAMPLES:,} samples at T = {cfg.T:g} s ({SAMPLES * cfg.T / 60:.0f} min), simulated in "
          f"{time.perf_counter() - t0:.2f} s")
    with tempfile.TemporaryDirectory() as tmp:
        paths = _write(Path(tmp), t, u, y)
        for path in paths:
            opts = DataIdentOptions(data=(str(path),))
            t0 = time.perf_counter()
            rec = read_recording(path, opts.names)
            check_recording(rec, cfg.T, opts.names)
            t_read = time.perf_counter() - t0
            print(f"{path.suffix}: {path.stat().st_size / 1e6:.1f} MB read and checked in {t_read:.2f} s")
    est, val = prepare_segments([rec], opts)
    t0 = time.perf_counter()
    candidates, chosen = search_orders(est, val, opts)
    t_search = time.perf_counter() - t0
    t0 = time.perf_counter()
    tests = residual_tests(chosen.model, val)
    t_resid = time.perf_counter() - t0
    print(f"order search: {len(candidates)} candidates on {est.u.size:,} + {val.u.size:,} samples in "
          f"{t_search:.2f} s (target < 10 s); chose ARX{chosen.orders}, validation fit "
          f"{chosen.fit_validation:.2f} %")
    print(f"residual tests: {t_resid:.3f} s; {100 * tests.auto_inside:.0f} % (auto), "
          f"{100 * tests.cross_inside:.0f} % (cross) of the lags inside the 99 % band")


if __name__ == "__main__":
    main()
