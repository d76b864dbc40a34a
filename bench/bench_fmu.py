"""Benchmark: the FMUs of ``codegen fmu`` stepped by FMPy over every verify scenario, against the SIL of their C.

Run as ``python bench/bench_fmu.py``. Prints figures; asserts nothing.

For FMI 2.0 and 3.0, float32 and fixed point: the FMU of configs/dq250.toml is built, the C inside
it runs in :func:`verify.sil.loop.run_sil` against its twin, and FMPy steps the FMU sample by sample
in the same loop (:func:`verify.sil.fmu.run_fmu_loop`) over the eleven scenarios of ``codegen
verify`` (128,000 samples, the long run of 100,000 included). Printed: whether every sample
agreed bit for bit (u, status, row and the plant's y), the time to build the FMU and the FMPy
loop's samples per second (one core; six FMI calls per sample through ctypes).
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from codegen.base.config import load_config
from codegen.emit.fmu.build import build_fmu
from verify.binding.cbuild import build_module
from verify.binding.twin import CBinding, detect_variants, make_twin
from verify.sil.fmu import compare_fmu_sil, run_fmu_loop
from verify.sil.loop import make_plant, run_sil
from verify.sil.scenarios import default_scenarios

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="bench-fmu-") as name:
        tmp = Path(name)
        for fmi, nt in ((2, "float32"), (3, "float32"), (2, "fixed"), (3, "fixed")):
            cfg = load_config(ROOT / "configs" / "dq250.toml")
            cfg = dataclasses.replace(cfg, codegen=dataclasses.replace(cfg.codegen, numeric_type=nt))
            t0 = time.perf_counter()
            fmu = build_fmu(cfg, tmp / f"gpc{fmi}{nt}.fmu", fmi=fmi)
            built = time.perf_counter() - t0
            c_dir = tmp / f"c{fmi}{nt}"
            c_dir.mkdir()
            with zipfile.ZipFile(fmu.path) as zf:
                for entry in zf.namelist():
                    if entry.startswith("sources/") and entry.endswith((".c", ".h")) and "_fmi" not in entry:
                        (c_dir / entry.removeprefix("sources/")).write_bytes(zf.read(entry))
            v = detect_variants(c_dir, cfg)[0]
            b = CBinding(build_module(c_dir, build_root=tmp / "cffi"), v.prefix, v.numeric_type)
            samples, exact, seconds, scenarios = 0, True, 0.0, default_scenarios(cfg)
            for sc in scenarios:
                twin = make_twin(cfg, v.method, v.numeric_type)
                sil = run_sil(b, twin, make_plant(cfg), sc, u0=cfg.model.u0, y0=cfg.model.y0)
                t0 = time.perf_counter()
                loop = run_fmu_loop(fmu.path, tmp / f"x{fmi}{nt}{sc.name}", cfg, sc,
                                    real=np.float32 if nt == "float32" else np.float64)
                seconds += time.perf_counter() - t0
                cmp = compare_fmu_sil(loop, sil, twin.fmt.u.frac if nt == "fixed" else None)
                exact &= sil.bit_exact and cmp.bit_exact
                samples += sc.n
            print(f"FMI {fmi}.0 {nt:7}: {fmu.size:,} bytes built in {built:.2f} s; {len(scenarios)} scenarios, "
                  f"{samples:,} samples, bit for bit the SIL: {'yes' if exact else 'NO'}; FMPy loop {seconds:.1f} s "
                  f"({samples / seconds:,.0f} samples/s)")


if __name__ == "__main__":
    main()
