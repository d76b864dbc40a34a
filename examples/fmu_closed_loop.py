"""The controller's FMU in closed loop through FMPy, against the SIL of the same C: the figure of docs/fmu.md.

    python examples/fmu_closed_loop.py                  # writes docs/img/fmu_closed_loop.png
    python examples/fmu_closed_loop.py --out FILE.png   # elsewhere (tests/test_fmu.py checks the bytes)

``codegen fmu`` (FMI 2.0, the float32 variant of configs/dq250.toml) in a scratch folder; FMPy
loads it and steps it sample by sample in the SIL's loop (:func:`verify.sil.fmu.run_fmu_loop`:
the plant of the config, the ``step_up`` network with its delays) while the C inside it runs in
:func:`verify.sil.loop.run_sil` against its twin; the two loops are compared bit for bit and the
figure shows the FMU's run with the verdict. The same inputs give the same PNG bytes.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from codegen.base.config import load_config
from codegen.base.files import write_files_atomic
from codegen.emit.fmu.build import build_fmu
from codegen.study.figures import png_bytes
from verify.binding.cbuild import build_module
from verify.binding.twin import CBinding, detect_variants, make_twin
from verify.sil.fmu import compare_fmu_sil, run_fmu_loop
from verify.sil.loop import make_plant, run_sil
from verify.sil.scenarios import default_scenarios

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
FIGURE = ROOT / "docs" / "img" / "fmu_closed_loop.png"
SCENARIO = "step_up"
SHOWN = 500  # samples in the figure: the step at 0.1 s and its settling (the run is compared over all of it)
# The matplotlib the committed figure was drawn with: another version may draw other bytes (tests/test_fmu.py).
MATPLOTLIB = "3.11.2"


def run(tmp: Path):
    """The FMU's closed loop and the SIL's, and their comparison."""
    cfg = load_config(CONFIG)
    fmu = build_fmu(cfg, tmp / "clutch_gpc.fmu", fmi=2)
    c_dir = tmp / "c"
    c_dir.mkdir()
    with zipfile.ZipFile(fmu.path) as zf:  # the SIL runs the C inside the FMU, not a fresh render
        for name in zf.namelist():
            if name.startswith("sources/clutch_gpc") and name.endswith((".c", ".h")) and "_fmi" not in name:
                (c_dir / name.removeprefix("sources/")).write_bytes(zf.read(name))
    v = detect_variants(c_dir, cfg)[0]
    binding = CBinding(build_module(c_dir, build_root=tmp / "cffi"), v.prefix, v.numeric_type)
    sc = default_scenarios(cfg, only=(SCENARIO,))[0]
    sil = run_sil(binding, make_twin(cfg, v.method, v.numeric_type), make_plant(cfg), sc,
                  u0=cfg.model.u0, y0=cfg.model.y0)
    loop = run_fmu_loop(fmu.path, tmp / "unzipped", cfg, sc, real=np.float32)
    return cfg, fmu, sc, loop, compare_fmu_sil(loop, sil)


def figure(cfg, fmu, sc, loop, cmp) -> bytes:
    import matplotlib.pyplot as plt

    n = min(sc.n, SHOWN)
    t = np.arange(n) * cfg.T
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    md = fmu.interface
    verdict = "bit for bit the SIL" if cmp.bit_exact else "DIFFERS from the SIL"
    axes[0].set_title(f"{md.model_identifier}.fmu (FMI {md.fmi}.0, {md.numeric_type}) stepped by FMPy in closed loop\n"
                      f"scenario {sc.name} (first {n} of {sc.n} samples): {verdict}", fontsize=9)
    axes[0].plot(t, sc.r[:n] * 1e3, "k--", lw=1, label="r (setpoint)")
    axes[0].plot(t, loop.y[:n] * 1e3, lw=1.2, label="y (plant)")
    axes[0].set_ylabel("displacement [mm]")
    axes[0].legend(loc="lower right", fontsize=8)
    axes[1].step(t, loop.u[:n], where="post", lw=1, label="u (FMU output)")
    axes[1].step(t, loop.u_applied[:n], where="post", lw=1, alpha=0.7, label="u applied (after the network)")
    axes[1].set_ylabel("u [V]")
    axes[1].legend(loc="lower right", fontsize=8)
    axes[2].step(t, loop.rows[:n], where="post", lw=1, color="tab:green", label="row (FMU output)")
    axes[2].yaxis.get_major_locator().set_params(integer=True)
    axes[2].set_ylabel("gain-table row")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(loc="upper right", fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return png_bytes(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=FIGURE, help=f"the PNG (default: {FIGURE.relative_to(ROOT)})")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="fmu-closed-loop-") as tmp:
        cfg, fmu, sc, loop, cmp = run(Path(tmp))
        print(f"{fmu.path.name}: {fmu.size:,} bytes, {fmu.binary}")
        print(cmp.text())
        write_files_atomic({args.out: figure(cfg, fmu, sc, loop, cmp)})
    print(f"wrote {args.out}")
    return 0 if cmp.bit_exact else 1


if __name__ == "__main__":
    sys.exit(main())
