"""The `[network]` table: delay distributions, losses, recorded delay traces."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from codegen.base.errors import CodegenError
from codegen.base.inputs import read_text_strict
from codegen.base.limits import limit

__all__ = [
    "NetworkError",
    "NetworkSpec",
    "read_trace",
    "parse_network_table",
]


class NetworkError(CodegenError):
    """A network description is malformed or does not fit the design's delay table."""


@dataclass(frozen=True)
class NetworkSpec:
    """How delays (in samples of T) and losses are drawn for each direction.

    ``distribution``: ``"uniform"`` draws each delay uniformly from the
    integer range of that direction; ``"constant"`` uses the upper end;
    ``"trace"`` replays measured delays from a CSV file (columns ``sc, ca``
    in samples, repeated cyclically).
    """

    distribution: str = "uniform"
    sc_delay: tuple[int, int] = (0, 6)
    ca_delay: tuple[int, int] = (0, 6)
    loss_sc: float = 0.0
    loss_ca: float = 0.0
    seed: int = 1
    trace: str = ""
    trace_sc: tuple[int, ...] = ()
    trace_ca: tuple[int, ...] = ()

    @property
    def max_round_trip(self) -> int:
        if self.distribution == "trace":
            return max(a + b for a, b in zip(self.trace_sc, self.trace_ca))
        return self.sc_delay[1] + self.ca_delay[1]

    @property
    def min_round_trip(self) -> int:
        if self.distribution == "trace":
            return min(a + b for a, b in zip(self.trace_sc, self.trace_ca))
        if self.distribution == "constant":
            return self.max_round_trip
        return self.sc_delay[0] + self.ca_delay[0]


def read_trace(path: Path) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Read a CSV of measured delays ``sc, ca`` (integer samples, header optional)."""
    text = read_text_strict(path, limit("delay trace, input CSV"))
    sc, ca = [], []
    for lineno, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        if not row or row[0].strip().startswith("#"):
            continue
        try:
            a, b = int(row[0]), int(row[1])
        except (ValueError, IndexError):
            if lineno == 1:
                continue  # header
            raise NetworkError(f"{path}: line {lineno}: expected two integers 'sc, ca'") from None
        if a < 0 or b < 0:
            raise NetworkError(f"{path}: line {lineno}: delays must be >= 0")
        sc.append(a)
        ca.append(b)
        if len(sc) > limit("trace entries"):
            raise NetworkError(f"{path}: line {lineno}: more than {limit('trace entries'):,} delays "
                               f"(README, Limits)")
    if not sc:
        raise NetworkError(f"{path}: no delays")
    return tuple(sc), tuple(ca)


def _int_range(where: str, key: str, value: Any) -> tuple[int, int]:
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        raise NetworkError(f"{where}: network.{key}: must be [low, high] integers of samples (got {value!r})")
    lo, hi = value
    if lo < 0 or hi < lo:
        raise NetworkError(f"{where}: network.{key}: need 0 <= low <= high (got {value!r})")
    return lo, hi


def _probability(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
        raise NetworkError(f"{where}: network.{key}: must be a probability in [0, 1) (got {value!r})")
    return float(value)


def parse_network_table(table: Any, where: str, d_min: int, d_max: int,
                        base_dir: Path | None = None) -> NetworkSpec:
    """Validate the ``[network]`` table against the design's delay range.

    The default splits d_M evenly: each direction uniform in [0, d_M/2],
    so the round trip lies in [0, d_M] as in the paper.

    Raises
    ------
    NetworkError
        For unknown keys, bad types, probabilities outside [0, 1), or a
        distribution whose round trip can leave the table d_min..d_max.
    """
    if not isinstance(table, dict):
        raise NetworkError(f"{where}: network: must be a table")
    known = {"distribution", "sc_delay", "ca_delay", "loss_sc", "loss_ca", "seed", "trace"}
    for key in table:
        if key not in known:
            raise NetworkError(f"{where}: network.{key}: unknown key")
    half = (d_max // 2, d_max - d_max // 2)
    dist = table.get("distribution", "uniform")
    if dist not in ("uniform", "constant", "trace"):
        raise NetworkError(f"{where}: network.distribution: must be \"uniform\", \"constant\" or \"trace\" (got {dist!r})")
    sc = _int_range(where, "sc_delay", table["sc_delay"]) if "sc_delay" in table else (0, half[0])
    ca = _int_range(where, "ca_delay", table["ca_delay"]) if "ca_delay" in table else (0, half[1])
    seed = table.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise NetworkError(f"{where}: network.seed: must be a non-negative integer (got {seed!r})")
    trace = table.get("trace", "")
    if not isinstance(trace, str):
        raise NetworkError(f"{where}: network.trace: must be a file name (got {trace!r})")
    trace_sc: tuple[int, ...] = ()
    trace_ca: tuple[int, ...] = ()
    if dist == "trace":
        if not trace:
            raise NetworkError(f"{where}: network.trace: must name a CSV file when distribution = \"trace\"")
        trace_sc, trace_ca = read_trace((base_dir or Path(".")) / trace)
    spec = NetworkSpec(distribution=dist, sc_delay=sc, ca_delay=ca,
                       loss_sc=_probability(where, "loss_sc", table.get("loss_sc", 0.0)),
                       loss_ca=_probability(where, "loss_ca", table.get("loss_ca", 0.0)),
                       seed=seed, trace=trace, trace_sc=trace_sc, trace_ca=trace_ca)
    key = "trace" if dist == "trace" else "sc_delay"
    if spec.max_round_trip > d_max:
        raise NetworkError(f"{where}: network.{key}: round-trip delay up to {spec.max_round_trip} samples "
                           f"is outside the design's table d = {d_min}..{d_max}")
    if spec.min_round_trip < d_min:
        raise NetworkError(f"{where}: network.{key}: round-trip delay down to {spec.min_round_trip} samples "
                           f"is outside the design's table d = {d_min}..{d_max}")
    return spec
