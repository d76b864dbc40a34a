"""The upper bound of every size a config, flag or input file can set, checked before any work.

Each bound comes from what the ECU or the machine can hold (see the "Limits" table
of docs/configuration.md, which :func:`limits_markdown` renders): the gain table must
fit a calibration sector, a run's arrays must fit in memory, a design must
finish in seconds. Over a bound is the usual one-line error naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["Limit", "LIMITS", "LimitError", "limit", "check_config_limits", "check_flag", "check_nesting",
           "table_bytes_estimate", "limits_markdown"]

from codegen.base.errors import CodegenError


class LimitError(CodegenError):
    """A size is over its stated bound."""


@dataclass(frozen=True)
class Limit:
    """One bound: the field or flag it applies to, the largest value, and why that value."""

    field: str
    bound: int
    unit: str
    why: str


_MIB = 1 << 20

LIMITS: tuple[Limit, ...] = (
    Limit("config file", _MIB, "bytes", "a design config is a few KiB; read with this cap, so a device "
          "(/dev/zero) cannot fill memory"),
    Limit("delay trace, input CSV", 64 * _MIB, "bytes", "2.5 million rows of 'sc, ca' or 't, value'"),
    Limit("DBC file", 16 * _MIB, "bytes", "a vehicle's full message set is well under 1 MiB"),
    Limit("CAN messages", 100, "messages", "of a DBC or [can] table: the response-time analysis grows faster "
          "than linearly in the message count"),
    Limit("TOML nesting", 8, "levels", "a config nests at most 3 (a list in a table in a table); deeper input "
          "would exhaust the parser's stack"),
    Limit("gain table", 64 * 1024, "bytes", "rows x (2 + na + nb + d_max) x sizeof(real) must fit one 64 KiB "
          "calibration sector of the Cortex-M4F ECU (sets gpc.d_max: 125 for float32, 87 for float64 with the "
          "paper's model)"),
    Limit("gpc.d_max", 1000, "samples", "1 s of network delay at T = 1 ms; the buffered receiver's ring has "
          "the same bound"),
    Limit("gpc.hc", 200, "samples", "control horizon; the prediction matrices are hp x hc per delay"),
    Limit("gpc.hp_after_delay", 2000, "samples", "prediction horizon beyond the delay: the design's matrices are hp x hc "
          "per delay row, so hc, hp and d_max together bound its time and memory"),
    Limit("gpc.buffered_design_delay", 1000, "samples", "as gpc.d_max"),
    Limit("model.A, model.B", 21, "coefficients", "orders up to 20; identification fits 2-4"),
    Limit("identification.na, nb", 20, "", "the ARX orders the identification fits (as model.A, model.B)"),
    Limit("trace entries", 1_000_000, "samples", "1000 s of recorded delays at 1 ms"),
    Limit("simulate.duration", 1_000_000, "samples", "duration / T: the open-loop CSV is about 250 bytes a "
          "sample (250 MB at the bound)"),
    Limit("identification experiment", 1_000_000, "samples", "settle_time / T + (2^prbs_bits - 1) x bit_hold"),
    Limit("recording samples", 10_000_000, "samples", "of a bench recording (codegen identify --data): 2.8 hours "
          "at 1 kHz; a CSV is read with a cap of 64 bytes a sample"),
    Limit("compare.runs, --runs", 10_000, "runs", "Monte Carlo seeds; 1000 runs with the validation and "
          "spread took 3 minutes here"),
    Limit("compare.duration", 100_000, "samples", "duration / T of one comparison run"),
    Limit("compare run-samples", 10_000_000, "samples", "runs x duration / T of the Monte Carlo (stepped 250 "
          "runs at a time, so memory stays flat): at the 25,000 run-samples/s of the physical cases, 7 minutes"),
    Limit("compare.scenario_duration", 100_000, "samples", "scenario_duration / T of one validation setpoint"),
    Limit("compare.spread.runs", 10_000, "runs", "seeds per spread plant (up to 2^8 + 16 plants)"),
    Limit("tune grid", 10_000, "candidates", "product of the [tune] list lengths; each is one closed-loop screen"),
    Limit("campaign.runs", 1_000_000, "draws", "plant draws per cell; each draw is one closed-loop run of every "
          "variant, network case and scenario"),
    Limit("campaign closed-loop runs", 10_000_000, "runs", "draws x variants x network cases x scenarios: the "
          "report holds every row in memory (about 200 bytes a row, 2 GB at the bound)"),
    Limit("campaign.chunk_runs", 1000, "draws", "a chunk keeps one simulator table set per draw (100 KiB each) "
          "and is the unit of resuming"),
    Limit("campaign batch", 4_000_000, "run-samples", "chunk_runs x network cases x the samples of the scenarios "
          "of one length, stepped as one array batch: about 64 bytes a run-sample, 256 MB at the bound"),
    Limit("campaign variants", 200, "variants", "after the grids are expanded; each is designed once (about "
          "0.1 s each)"),
    Limit("campaign network cases", 20, "cases", "every case multiplies the runs of every variant"),
    Limit("campaign --workers", 256, "workers", "local processes or LocalCluster workers on one machine"),
    Limit("verify --long", 2_000_000, "samples", "the long SIL run keeps every sample's record: 1.5 GB peak "
          "measured at 1,000,000 (3 GB at the bound), about 20 s per million samples"),
    Limit("verify --batch", 100_000, "instances", "instances per scenario; they run in groups of at most "
          "20 million instance-samples (about 0.8 GB), so the bound is one of time: 7 million instance-samples "
          "per second around the ARX model"),
)


def limit(name: str) -> int:
    """The bound of ``name`` (a field of :data:`LIMITS`)."""
    for lim in LIMITS:
        if lim.field == name:
            return lim.bound
    raise KeyError(name)


def _over(where: str, key: str, value: Any, name: str, what: str = "") -> LimitError:
    lim = limit(name)
    return LimitError(f"{where}: {key}: {what or value} is over the limit of {lim:,} {_unit(name)} "
                      f"(README, Limits)")


def _unit(name: str) -> str:
    return next(lim.unit for lim in LIMITS if lim.field == name)


def check_flag(flag: str, value: int, name: str) -> None:
    """Raise when a command-line count is over its bound: ``--flag: N is over the limit ...``."""
    if value > limit(name):
        raise LimitError(f"{flag}: {value:,} is over the limit of {limit(name):,} {_unit(name)} (README, Limits)")


def check_nesting(data: Any, where: str, depth: int = 0, key: str = "") -> None:
    """Raise when tables and arrays nest deeper than the stated bound."""
    if depth > limit("TOML nesting"):
        raise LimitError(f"{where}: {key or 'document'}: nested deeper than {limit('TOML nesting')} levels")
    if isinstance(data, dict):
        for k, v in data.items():
            check_nesting(v, where, depth + 1, f"{key}.{k}" if key else str(k))
    elif isinstance(data, list):
        for v in data:
            check_nesting(v, where, depth + 1, key)


def table_bytes_estimate(n_rows: int, na: int, nb: int, d_max: int, real_size: int) -> int:
    """Bytes of the gain table at least: each row holds T, S (na + 1) and R (nb + d_max) coefficients."""
    return n_rows * (2 + na + nb + d_max) * real_size


def check_config_limits(cfg, where: str) -> None:
    """Raise :class:`LimitError` for the first size of ``cfg`` over its bound (before any design or run)."""
    g, m = cfg.gpc, cfg.model
    for key in ("A", "B"):
        n = len(getattr(m, key))
        if n > limit("model.A, model.B"):
            raise _over(where, f"model.{key}", n, "model.A, model.B", f"{n} coefficients")
    for key in ("na", "nb"):
        v = getattr(cfg.identification, key)
        if v > limit("identification.na, nb"):
            raise _over(where, f"identification.{key}", v, "identification.na, nb")
    for key, name in (("d_max", "gpc.d_max"), ("hc", "gpc.hc"), ("hp_after_delay", "gpc.hp_after_delay"),
                      ("buffered_design_delay", "gpc.buffered_design_delay")):
        if getattr(g, key) > limit(name):
            raise _over(where, f"gpc.{key}", getattr(g, key), name)
    size = 8 if cfg.codegen.numeric_type == "float64" else 4
    table = table_bytes_estimate(g.d_max - g.d_min + 1, m.na, m.nb, g.d_max, size)
    if table > limit("gain table"):
        raise _over(where, "gpc.d_max", g.d_max, "gain table",
                    f"d = {g.d_min}..{g.d_max} gives a gain table of at least {table:,} bytes, which")
    T = cfg.T
    s = cfg.simulate
    _samples(where, "simulate.duration", s.duration, T, "simulate.duration")
    ident = cfg.identification
    n_ident = ident.settle_time / T + (2 ** ident.prbs_bits - 1) * ident.bit_hold
    if n_ident > limit("identification experiment"):
        raise _over(where, "identification.bit_hold", ident.bit_hold, "identification experiment",
                    f"the experiment of {n_ident:,.0f} samples")
    c = cfg.compare
    if c.runs > limit("compare.runs, --runs"):
        raise _over(where, "compare.runs", c.runs, "compare.runs, --runs")
    _samples(where, "compare.duration", c.duration, T, "compare.duration")
    _samples(where, "compare.scenario_duration", c.scenario_duration, T, "compare.scenario_duration")
    check_run_samples(where, "compare.runs", c.runs, c.duration, T)
    if cfg.spread.runs > limit("compare.spread.runs"):
        raise _over(where, "compare.spread.runs", cfg.spread.runs, "compare.spread.runs")
    tu = cfg.tune
    grid = (len(tu.hc) * len(tu.hp_after_delay) * len(tu.lam) * len(tu.t_root) * len(tu.t_order)
            * len(tu.buffer_delay) * len(tu.design_delay_offset))
    if grid > limit("tune grid"):
        raise _over(where, "tune", grid, "tune grid", f"a grid of {grid:,} candidates")


def check_run_samples(where: str, key: str, runs: int, duration: float, T: float) -> None:
    """Raise when ``runs`` Monte Carlo runs of ``duration`` s exceed the run-sample bound."""
    total = runs * (duration / T)
    if total > limit("compare run-samples"):
        raise _over(where, key, runs, "compare run-samples",
                    f"{runs:,} runs x {duration / T:,.0f} samples = {total:,.0f} run-samples")


def _samples(where: str, key: str, duration: float, T: float, name: str) -> None:
    n = duration / T
    if not math.isfinite(n) or n > limit(name):
        raise _over(where, key, duration, name, f"{duration!r} s = {n:,.0f} samples")


def limits_markdown() -> str:
    """The "Limits" table of docs/configuration.md."""
    rows = ["| what | limit | why |", "| --- | --- | --- |"]
    for lim in LIMITS:
        rows.append(f"| {lim.field} | {lim.bound:,} {lim.unit} | {lim.why} |")
    return "\n".join(rows) + "\n"
