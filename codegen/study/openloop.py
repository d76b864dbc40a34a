"""Open-loop experiments on the simulator (``codegen simulate``): input, run, CSV and figures."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.base.config import Config, ConfigError
from codegen.model.arx import prbs
from codegen.base.inputs import read_text_strict
from codegen.base.limits import limit
from codegen.model.plant import PlantModel
from codegen.model.simulator import Simulator

__all__ = ["OpenLoopRun", "open_loop_input", "read_input_csv", "run_open_loop", "open_loop_files"]

SIGNALS = ("i", "x", "v", "P_C", "P_D", "P_R", "P_L", "x_p", "v_p")


@dataclass(frozen=True)
class OpenLoopRun:
    """Input and every simulated signal at the sample instants."""

    t: np.ndarray
    u: np.ndarray
    input_kind: str
    states: np.ndarray  # (n + 1, 9)
    Q_L: np.ndarray
    phase: np.ndarray
    description: str

    def summary(self) -> str:
        s = self.states
        switches = int(np.count_nonzero(np.diff(self.phase.astype(int))))
        return (
            f"{self.description}: {self.t.size - 1} samples; "
            f"P_R {s[:, 5].min():.4g}..{s[:, 5].max():.4g} Pa, "
            f"x {s[:, 1].min():.3g}..{s[:, 1].max():.3g} m, "
            f"x_p {s[:, 7].min():.4g}..{s[:, 7].max():.4g} m, {switches} phase switches"
        )


def read_input_csv(path: Path, T: float, value_range: tuple[float, float] | None = None,
                   unit: str = "V") -> np.ndarray:
    """Read a CSV of (t, value) rows, resampled to T by zero-order hold.

    Raises
    ------
    ConfigError
        When the file is missing, has no numeric rows, time is not
        increasing, a value lies outside ``value_range``, or the resampled
        input is longer than the simulate limit.
    """
    text = read_text_strict(path, limit("delay trace, input CSV"))
    rows = []
    for lineno, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        if not row or row[0].strip().startswith("#"):
            continue
        try:
            rows.append((float(row[0]), float(row[1])))
        except (ValueError, IndexError):
            if rows or lineno > 1:
                raise ConfigError(f"{path}: line {lineno}: expected two numbers 't, value'") from None
    if len(rows) < 2:
        raise ConfigError(f"{path}: needs at least two rows of 't, value'")
    t, v = np.array(rows).T
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0) and np.all(np.isfinite(v))):
        raise ConfigError(f"{path}: time must increase strictly and values must be finite")
    if value_range is not None:
        lo, hi = value_range
        bad = np.flatnonzero((v < lo) | (v > hi))
        if bad.size:
            raise ConfigError(f"{path}: row {int(bad[0]) + 1} of data: {float(v[bad[0]])!r} {unit} is outside the "
                              f"plant's input range [{lo:g}, {hi:g}] {unit}")
    n = (t[-1] - t[0]) / T
    if n > limit("simulate.duration"):
        raise ConfigError(f"{path}: spans {n:,.0f} samples of T = {T:g} s, over the limit of "
                          f"{limit('simulate.duration'):,} (README, Limits)")
    grid = np.arange(t[0], t[-1], T)
    idx = np.searchsorted(t, grid + 1e-12 * T, side="right") - 1
    return v[np.clip(idx, 0, v.size - 1)]


def open_loop_input(cfg: Config, input_kind: str | None = None, csv_path: Path | None = None):
    """The input sequence the ``[simulate]`` table describes: (u, kind, description)."""
    s = cfg.simulate
    kind = input_kind or s.input
    n = int(round(s.duration / cfg.T))
    if kind == "step":
        k = np.arange(n)
        u = np.where(k * cfg.T >= s.step_time, s.u_final, s.u_initial)
        return u, "voltage", f"voltage step {s.u_initial:g} -> {s.u_final:g} V at {s.step_time:g} s"
    if kind == "prbs":
        u = s.prbs_low + (s.prbs_high - s.prbs_low) * (prbs(s.prbs_bits, s.bit_hold, n) + 1.0) / 2.0
        return u, "voltage", f"PRBS {s.prbs_low:g}/{s.prbs_high:g} V, {s.prbs_bits} bits held {s.bit_hold} samples"
    path = csv_path or (Path(cfg.source).parent / s.csv if s.csv else None)
    if path is None:
        raise ConfigError(f"{cfg.source}: simulate.csv: must name a file when simulate.input = \"csv\"")
    a = cfg.actuator
    # The coil current at rest is u / R, so the voltage range bounds the current too.
    lo, hi, unit = ((a.u_min, a.u_max, "V") if s.csv_signal == "voltage"
                    else (a.u_min / cfg.plant.R, a.u_max / cfg.plant.R, "A"))
    u = read_input_csv(path, cfg.T, (lo, hi), unit)
    return u, s.csv_signal, f"{s.csv_signal} from {path}"


def run_open_loop(cfg: Config, input_kind: str | None = None, csv_path: Path | None = None) -> OpenLoopRun:
    """Run the configured open-loop experiment on the physical simulator."""
    u, kind, description = open_loop_input(cfg, input_kind, csv_path)
    plant = PlantModel(cfg.plant)
    sim = Simulator(plant, cfg.T)
    res = sim.run(u, input_kind=kind)
    states = np.asarray(res.z)
    if not np.all(np.isfinite(states)):
        k = int(np.argmax(~np.all(np.isfinite(states), axis=1)))
        raise ConfigError(f"{cfg.source}: plant: the simulation left the finite range at sample {k} "
                          f"(t = {k * cfg.T:g} s); the plant parameters or T are outside what it can integrate")
    t = np.arange(states.shape[0]) * cfg.T
    return OpenLoopRun(t=t, u=u, input_kind=kind, states=states, Q_L=np.asarray(res.Q_L),
                       phase=np.asarray(res.phase), description=description)


def _csv_text(run: OpenLoopRun) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["t", "u" if run.input_kind == "voltage" else "i_in", *SIGNALS, "Q_L", "phase"])
    u = np.append(run.u, run.u[-1])  # the last input is held past the end
    for k in range(run.t.size):
        w.writerow([repr(float(run.t[k])), repr(float(u[k])),
                    *(repr(float(v)) for v in run.states[k]), repr(float(run.Q_L[k])),
                    "charging" if run.phase[k] else "discharging"])
    return out.getvalue()


def open_loop_files(run: OpenLoopRun, out_dir: Path) -> dict[Path, bytes | str]:
    """The CSV and the two figures (Fig. 4b and Fig. 5 style), as bytes to write."""
    from codegen.study.figures import fig4b_pressures, fig5_valve_clutch

    return {
        out_dir / "open_loop.csv": _csv_text(run),
        out_dir / "fig4b_pressures.png": fig4b_pressures(run),
        out_dir / "fig5_valve_clutch.png": fig5_valve_clutch(run),
    }
