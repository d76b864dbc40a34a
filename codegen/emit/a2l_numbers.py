"""How the A2L describes a variant's numbers: IEEE floats as they are, fixed-point counts through linear conversions.

A float variant's ECU value is the physical value (COMPU_METHOD IDENTICAL).
A fixed-point variant stores counts: y and r of 2^−FRAC_Y, u and Δu of
2^−FRAC_U, S and T of 2^−FRAC_S, R of 2^−FRAC_R (:mod:`codegen.design.fixed_formats`), so
each family gets a LINEAR conversion, physical = 2^−f · counts, and its
ranges are the word's, scaled. The integer fields of the instance and the
outputs (bool, uint16_t, uint32_t) are :data:`INT_TYPES`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["A2lNumbers", "INT_TYPES", "numbers_of"]

_DW_ATE_BOOLEAN, _DW_ATE_FLOAT, _DW_ATE_SIGNED, _DW_ATE_UNSIGNED = 0x02, 0x04, 0x05, 0x07
# C type of a header field -> (A2L data type, bytes, DWARF base-type encoding)
INT_TYPES = {"uint16_t": ("UWORD", 2, _DW_ATE_UNSIGNED), "uint32_t": ("ULONG", 4, _DW_ATE_UNSIGNED),
             "bool": ("UBYTE", 1, _DW_ATE_BOOLEAN)}
_FLOAT = {"float32": ("FLOAT32_IEEE", "%15.9"), "float64": ("FLOAT64_IEEE", "%23.17")}
_FIXED = {2: "SWORD", 4: "SLONG"}


@dataclass(frozen=True)
class A2lNumbers:
    """The A2L datatype and DWARF encoding of the value type, and per family (y, u, gain, ratio) its scale."""

    datatype: str
    encoding: int
    scale: dict            # family -> physical value of one ECU unit (1.0 for floats)
    word_max: float        # the largest ECU value magnitude
    fmt: str
    linear: bool           # fixed point: LINEAR conversions (COEFFS_LINEAR scale 0)

    def physical_max(self, family: str) -> float:
        return self.word_max * self.scale[family]


def numbers_of(ctx: dict) -> A2lNumbers:
    """The numbers of a render context (float or fixed point)."""
    if not ctx["fixed"]:
        datatype, fmt = _FLOAT[ctx["numeric_type"]]
        return A2lNumbers(datatype, _DW_ATE_FLOAT, {k: 1.0 for k in ("y", "u", "gain", "ratio")},
                          float(ctx["real_max"]), fmt, False)
    frac = ctx["fixed_frac"]
    scale = {"y": math.ldexp(1.0, -frac["y"]), "u": math.ldexp(1.0, -frac["u"]),
             "gain": math.ldexp(1.0, -frac["s"]), "ratio": math.ldexp(1.0, -frac["r"])}
    size = ctx["real_bytes"]
    return A2lNumbers(_FIXED[size], _DW_ATE_SIGNED, scale, float((1 << (8 * size - 1)) - 1), "%15.9", True)
