"""The buffered receiver: measurements stored by sample index and read at a constant delay d_b (scalar and batched)."""

from __future__ import annotations

import numpy as np

_F64_MAX = float(np.finfo(np.float64).max)

__all__ = [
    "MeasurementBuffer",
    "BatchMeasurementBuffer",
]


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


