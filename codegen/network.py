"""Sample-synchronous CAN network model: delays, losses and newest-message receivers."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CodegenError
from .inputs import read_text_strict
from .limits import limit

__all__ = [
    "NetworkError",
    "NetworkSpec",
    "Realisation",
    "Link",
    "parse_network_table",
    "realise",
    "newest_received",
    "read_trace",
    "MeasurementBuffer",
    "BatchMeasurementBuffer",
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


@dataclass(frozen=True)
class Realisation:
    """One draw of the network over n samples, replayable for every controller.

    ``sc_delay[k]`` is the delay of the measurement sampled at k, ``ca_delay[k]``
    that of the command computed at k; ``*_lost[k]`` marks dropped frames.
    """

    sc_delay: np.ndarray
    ca_delay: np.ndarray
    sc_lost: np.ndarray
    ca_lost: np.ndarray

    @property
    def n(self) -> int:
        return int(self.sc_delay.size)

    def links(self) -> tuple["Link", "Link"]:
        """The sensor→controller and controller→actuator receivers."""
        return Link.of(self.sc_delay, self.sc_lost), Link.of(self.ca_delay, self.ca_lost)


@dataclass(frozen=True)
class Link:
    """What a newest-message receiver holds at each tick.

    ``held[k]`` is the sample index of the newest frame received by tick k
    (-1 before the first), ``fresh[k]`` whether a newer frame arrived at k,
    and ``age[k] = k - held[k]`` the age of the held value (the τ_sc the
    controller measures from the frame's sample index).
    """

    held: np.ndarray
    fresh: np.ndarray
    age: np.ndarray

    @classmethod
    def of(cls, delay: np.ndarray, lost: np.ndarray) -> "Link":
        held = newest_received(delay, lost)
        fresh = np.zeros(held.size, dtype=bool)
        fresh[0] = held[0] >= 0
        fresh[1:] = held[1:] > held[:-1]
        age = np.where(held >= 0, np.arange(held.size) - held, -1)
        return cls(held=held, fresh=fresh, age=age)


def newest_received(delay: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """Index of the newest frame a receiver holds at each tick.

    Frame j, sent at tick j, arrives at tick j + delay[j] unless lost. A
    receiver keeps the newest frame by its sender index, so an older frame
    arriving after a newer one is dropped.
    """
    n = delay.size
    arrival = np.arange(n) + delay
    ok = (~lost) & (arrival < n)
    best = np.full(n, -1, dtype=np.int64)
    # Several frames may arrive at the same tick: the newest index wins.
    np.maximum.at(best, arrival[ok], np.arange(n)[ok])
    return np.maximum.accumulate(best)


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


def realise(spec: NetworkSpec, n: int, seed: int | None = None) -> Realisation:
    """Draw the delays and losses for n samples (seeded, reproducible)."""
    rng = np.random.default_rng(spec.seed if seed is None else seed)
    if spec.distribution == "uniform":
        sc = rng.integers(spec.sc_delay[0], spec.sc_delay[1] + 1, size=n)
        ca = rng.integers(spec.ca_delay[0], spec.ca_delay[1] + 1, size=n)
    elif spec.distribution == "constant":
        sc = np.full(n, spec.sc_delay[1])
        ca = np.full(n, spec.ca_delay[1])
    else:
        reps = -(-n // len(spec.trace_sc))
        sc = np.tile(np.array(spec.trace_sc), reps)[:n]
        ca = np.tile(np.array(spec.trace_ca), reps)[:n]
    sc_lost = rng.random(n) < spec.loss_sc
    ca_lost = rng.random(n) < spec.loss_ca
    return Realisation(sc_delay=sc.astype(np.int64), ca_delay=ca.astype(np.int64),
                       sc_lost=sc_lost, ca_lost=ca_lost)


# --- the buffered (constant-delay) receiver of the controller ---------------------

class MeasurementBuffer:
    """Measurements kept by sample index; each sample the one of k − d_b is read.

    A ring of d_b + 1 slots indexed by age: after :meth:`read` has aged it,
    age a is slot (pos + a) mod (d_b + 1), holding y of sample k − a and
    whether it was received (aging moves ``pos`` back one slot and clears
    the new age-0 slot: O(1), no data moves). A new frame of age τ <= d_b
    goes into the slot of age τ (an older one is too late and dropped). The
    value read is age d_b; when that sample was not received (lost, or
    superseded at the newest-message receiver), it is interpolated on the
    line from the value read last sample (sample k − d_b − 1) to the oldest
    received newer sample, of age a < d_b::

        y = prev + (y_a − prev) / (d_b + 1 − a)

    or held (y = prev) when no newer sample is there either, or when that
    value overflows (finite inputs of opposite signs near the type's
    maximum), so the state stays finite. Interpolation
    and not hold: a newest-message receiver supersedes about half the
    frames under the default jitter, and holding them would put a
    staircase on the signal the RST law differentiates. The operations are
    those of the generated C, in the controller's real type (``cast``).
    """

    def __init__(self, delay: int, cast=float):
        if not 0 <= delay <= 1000:
            raise ValueError(f"buffer delay must be in 0..1000 (got {delay})")
        self.delay, self.cast = int(delay), cast
        self._max = cast(np.finfo(np.float32 if cast is np.float32 else np.float64).max)
        self.reset()

    # What an empty slot holds (never read: ``have`` is false); the fixed-point receiver uses a value in range.
    empty = 0.0

    def reset(self) -> None:
        zero = self.cast(self.empty)
        self.y = [zero] * (self.delay + 1)
        self.have = [False] * (self.delay + 1)
        self.pos = 0

    def _slot(self, age: int) -> int:
        i = self.pos + age
        return i - (self.delay + 1) if i > self.delay else i

    def read(self, y, tau: int, store: bool, prev) -> tuple[object, bool]:
        """Age the ring, store the frame (when ``store`` and τ <= d_b), return (y of k − d_b, gap)."""
        c, d = self.cast, self.delay
        self.pos = d if self.pos == 0 else self.pos - 1
        self.y[self.pos] = c(self.empty)
        self.have[self.pos] = False
        if store and tau <= d:
            i = self._slot(tau)
            self.y[i] = y
            self.have[i] = True
        i = self._slot(d)
        if self.have[i]:
            return self.y[i], False
        for a in range(d - 1, -1, -1):
            i = self._slot(a)
            if self.have[i]:
                return self._interpolate(prev, self.y[i], d + 1 - a), True
        return prev, True

    def _interpolate(self, prev, y_a, span: int):
        """The value on the line from prev towards y_a, 1/span of the way (the fixed-point receiver divides in integers)."""
        v = prev + (y_a - prev) / self.cast(span)
        # Finite inputs of opposite signs near the type's maximum overflow: hold then.
        return v if -self._max <= v <= self._max else prev


_F64_MAX = float(np.finfo(np.float64).max)


class BatchMeasurementBuffer:
    """:class:`MeasurementBuffer` over arrays of runs: the same float64 operations per run.

    Kept as a delay line (lists shifted by one each sample) rather than a
    ring: only the values read are compared with the scalar form, not the
    layout.
    """

    def __init__(self, delay: int, runs: int):
        self.delay, self.runs = int(delay), int(runs)
        self.reset()

    def reset(self) -> None:
        self.y = [np.zeros(self.runs)] * (self.delay + 1)
        self.have = [np.zeros(self.runs, dtype=bool)] * (self.delay + 1)

    def read(self, y: np.ndarray, tau: np.ndarray, store: np.ndarray,
             prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self.delay
        self.y = [np.zeros(self.runs)] + self.y[:-1]
        self.have = [np.zeros(self.runs, dtype=bool)] + self.have[:-1]
        store = store & (tau <= d)
        if store.any():
            for a in np.unique(tau[store]).tolist():
                m = store & (tau == a)
                self.y[a] = np.where(m, y, self.y[a])
                self.have[a] = self.have[a] | m
        gap = ~self.have[d]
        out = np.where(gap, prev, self.y[d])
        pending = gap.copy()
        for a in range(d - 1, -1, -1):
            if not pending.any():
                break
            m = pending & self.have[a]
            if m.any():
                with np.errstate(over="ignore", invalid="ignore"):
                    v = prev + (self.y[a] - prev) / float(d + 1 - a)
                v = np.where(np.abs(v) <= _F64_MAX, v, prev)  # overflow: hold, as the scalar form
                out = np.where(m, v, out)
                pending &= ~m
        return out, gap
