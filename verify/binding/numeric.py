"""How the verifier's real-valued world meets a controller's numbers: the sensor and command conversions.

A float variant sees y and r rounded once to its real type and returns
volts. A fixed-point variant sees counts, converted by the sensor model of
:func:`codegen.design.fixed_formats.sensor_counts` (nearest, saturated to the word, NaN to
the most negative count), and returns counts of u, which the actuator turns
into volts exactly (u = counts · 2^−FRAC_U). The same conversion feeds the C
and its twin, so the comparison stays bit for bit; the regression against
the float64 design sees the conversions as the quantisation they are.
"""

from __future__ import annotations

import math

import numpy as np

from codegen.design.fixed_formats import sensor_counts

__all__ = ["FloatCodec", "FixedCodec", "codec_of"]


class FloatCodec:
    """float32 / float64: y and r rounded to the real type, u in volts."""

    fixed = False

    def __init__(self, dtype):
        self.real = np.dtype(dtype).type
        self.dtype = np.dtype(self.real)

    def signal(self, x):
        return self.real(x) if self.real is np.float32 else float(x)

    def signals(self, xs) -> list:
        with np.errstate(over="ignore", invalid="ignore"):
            arr = np.asarray(xs, dtype=np.float64).astype(self.real)
        return list(arr) if self.real is np.float32 else arr.tolist()

    def volts(self, u) -> float:
        return float(u)

    def u_arg(self, u0: float):
        return self.signal(u0)

    def y_arg(self, y0: float):
        return self.signal(y0)


class FixedCodec:
    """Fixed point: y and r as counts of the y format, u as counts of the u format."""

    fixed = True

    def __init__(self, fmt):
        self.fmt = fmt
        self.dtype = np.dtype(np.int16 if fmt.word == 16 else np.int32)
        self._fy, self._fu, self._w = fmt.y.frac, fmt.u.frac, fmt.word

    def signal(self, x) -> int:
        return sensor_counts(x, self._fy, self._w)

    def signals(self, xs) -> list:
        return [sensor_counts(float(x), self._fy, self._w) for x in xs]

    def volts(self, u) -> float:
        return math.ldexp(int(u), -self._fu)

    def u_arg(self, u0: float) -> int:
        return sensor_counts(u0, self._fu, self._w)

    def y_arg(self, y0: float) -> int:
        return sensor_counts(y0, self._fy, self._w)


def codec_of(twin):
    """The codec of a twin: fixed point when it has formats, else its real type."""
    fmt = getattr(twin, "fmt", None)
    return FixedCodec(fmt) if fmt is not None else FloatCodec(twin.dtype)
