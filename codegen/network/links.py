"""Sample-synchronous CAN network model: delays, losses and newest-message receivers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from codegen.base.netspec import NetworkSpec

__all__ = [
    "NetworkSpec",
    "Realisation",
    "Link",
    "realise",
    "newest_received",
]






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





