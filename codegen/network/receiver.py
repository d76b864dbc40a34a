"""The buffered receiver: measurements stored by sample index and read at a constant delay d_b (the scalar form; the array twin reads its own ring in the C's layout)."""

from __future__ import annotations

import numpy as np


__all__ = [
    "MeasurementBuffer",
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




