"""From a bench recording to a checked ECU log: the loop closed on data, each step one command of the tool.

    python examples/bench_to_ecu/run.py              # into examples/bench_to_ecu/ (the committed outputs)
    python examples/bench_to_ecu/run.py --out DIR    # into another folder (tests/test_bench_to_ecu.py)

1. ``bench.csv``: a bench recording of the physical simulator (identify's PRBS experiment, two periods,
   100 samples at rest first) with sensor noise (3e-5 m) and quantisation (1e-5 m), as
   tests/test_identify_data.py makes them;
2. ``codegen identify --data bench.csv``: the identified design config ``dq250_bench.toml`` and
   ``identify_report/``;
3. ``codegen build``: the C of that design into ``generated_c/``;
4. ``codegen verify --target host --static off``: the C against its twin on the host (``verify_report/``);
5. ``ecu_log.csv``: the generated C (compiled through cffi, as the stand-in ECU) in closed loop with the
   physical simulator through the ``loss_10`` network (10 % of the frames lost), its log written as an
   ECU writes it (hex floats; :func:`verify.replay.record.record_log`). Not examples/ecu_task: its plant
   is the paper's ARX model around 10 mm, and its CAN signal holds |y| <= 0.125 m, while this design's
   operating point is the simulator's (y0 = 0.44 m);
6. ``codegen verify --log ecu_log.csv --log-c``: the log back to back against the twin and the C
   (``log_check/``).

Every command runs in the output folder with relative paths (``dq250.toml`` is a copy of
configs/dq250.toml, the base of identify), so the reports name the same files wherever the folder
is: the outputs are byte-identical from run to run (the test checks it) except the replay's speed in
log_report.md. ``codegen verify`` (step 4) is reported and the run goes on: on this design it is
bit-exact in every scenario but its coverage is incomplete (see README.md). Exit status: 1 when a
step other than step 4 fails, else 0.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

# codegen before numpy: its init chooses the OpenBLAS kernels (docs/decisions.md#reproducible-blas).
from codegen.base.config import load_config
from codegen.model.arx import prbs
from codegen.model.plant import PlantModel
from codegen.model.simulator import Simulator

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
BASE = ROOT / "configs" / "dq250.toml"
REST = 100          # samples at rest before the experiment: identify's default --op-window
PERIODS = 2         # PRBS periods: the first half estimates, the second validates (split 0.5)
NOISE = 3e-5        # m, sensor noise (standard deviation)
RESOLUTION = 1e-5   # m, sensor quantisation
SEED = 0            # of the noise


def bench_recording(out: Path) -> None:
    """identify's experiment on the simulator as a bench would record it: t, u, y at T, noisy, quantised."""
    cfg = load_config(BASE)
    spec = cfg.identification
    plant = PlantModel(cfg.plant)
    length = (2 ** spec.prbs_bits - 1) * spec.bit_hold * PERIODS
    settle = int(round(spec.settle_time / cfg.T))
    u = np.concatenate([np.full(settle, spec.u0), spec.u0 + spec.amplitude * prbs(spec.prbs_bits, spec.bit_hold,
                                                                                  length, seed=1)])
    y = Simulator(plant, cfg.T).run(u, z0=plant.equilibrium(spec.u0)).x_p[settle:-1]  # y(k) at the start of k
    u_rec = np.concatenate([np.full(REST, spec.u0), u[settle:]])
    y_rec = np.concatenate([np.full(REST, y[0]), y])
    y_rec = np.round((y_rec + np.random.default_rng(SEED).normal(0.0, NOISE, y_rec.size)) / RESOLUTION) * RESOLUTION
    t = np.arange(u_rec.size) * cfg.T
    # repr: the shortest decimal that reads back to the same double, so the CSV is exact.
    rows = "\n".join(f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), u_rec.tolist(), y_rec.tolist()))
    (out / "bench.csv").write_text("t,u,y\n" + rows + "\n", encoding="utf-8")


def ecu_log(out: Path) -> None:
    """The generated C in closed loop with the config's plant (the simulator) over ``loss_10``, logged."""
    from codegen.base.config import load_config as load
    from verify.binding.cbuild import build_module
    from verify.binding.numeric import codec_of
    from verify.binding.twin import CBinding, make_twin
    from verify.replay.check import CLogStepper
    from verify.replay.log import log_csv_text
    from verify.replay.record import record_log
    from verify.sil.scenarios import default_scenarios

    cfg = load(out / "dq250_bench.toml")
    numeric = cfg.codegen.numeric_type
    sc = default_scenarios(cfg, only=("loss_10",))[0]
    module = build_module(out / "generated_c", build_root=out / "build" / "cffi")
    stepper = CLogStepper(CBinding(module, cfg.codegen.prefix, numeric))
    log = record_log(cfg, stepper, sc, codec_of(make_twin(cfg, cfg.codegen.method, numeric)))
    (out / "ecu_log.csv").write_text(log_csv_text(log, with_reset=False), encoding="utf-8")


def steps(out: Path) -> list:
    """The steps, run in ``out``: a command, or a (description, function) written in Python."""
    return [
        ("bench.csv: the simulator's PRBS run with sensor noise", bench_recording),
        ["codegen", "identify", "--config", "dq250.toml", "--data", "bench.csv", "--out", "dq250_bench.toml",
         "--report", "identify_report"],
        ["codegen", "build", "--config", "dq250_bench.toml", "--out", "generated_c"],
        ["codegen", "verify", "--config", "dq250_bench.toml", "--c-dir", "generated_c", "--target", "host",
         "--static", "off", "--out", "verify_report"],
        ("ecu_log.csv: the generated C in closed loop with the simulator (loss_10), logged", ecu_log),
        ["codegen", "verify", "--config", "dq250_bench.toml", "--c-dir", "generated_c", "--log", "ecu_log.csv",
         "--log-c", "--out", "log_check"],
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE, help="output folder (default: this example's)")
    args = ap.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    # A stale report folder would mix with the new one; the committed outputs are rewritten whole.
    for sub in ("identify_report", "generated_c", "verify_report", "log_check", "build"):
        shutil.rmtree(out / sub, ignore_errors=True)
    shutil.copyfile(BASE, out / "dq250.toml")
    for step in steps(out):
        if isinstance(step, tuple):
            print(f"# (python) {step[0]}", flush=True)
            step[1](out)
            continue
        print("$ " + " ".join(shlex.quote(c) for c in step), flush=True)
        proc = subprocess.run(step, cwd=out)
        if proc.returncode != 0 and step[1] == "verify" and "--log" not in step:
            print(f"run.py: codegen verify exit {proc.returncode} (see verify_report/verify_report.md); going on",
                  flush=True)
        elif proc.returncode != 0:
            print(f"run.py: exit {proc.returncode}: {' '.join(step[:2])}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
