"""The render context of a fixed-point variant: the float context's shape, with formats and counts.

The shape, names and checks are those of :func:`codegen.emit.context.render_context`
(the same table, window, buffer and unrolling); the numbers are the
quantised table of :mod:`codegen.design.fixed_formats`, and the design hash covers the
formats and the counts, so a change of format is a new design.
"""

from __future__ import annotations

import dataclasses
import math

from codegen.design.fixed_formats import FixedDesign
from codegen.emit.context import (VariantDesign, coefficient_lines, design_digest, design_part, header_layout,
                                  r_term_keys, render_context)

__all__ = ["fixed_render_context", "C_TYPES"]

# word -> (value type, accumulator type by accumulator bits, unsigned accumulator)
C_TYPES = {16: "int16_t", 32: "int32_t"}
_ACC_TYPES = {32: ("int32_t", "uint32_t"), 64: ("int64_t", "uint64_t")}


def _hex_double(x: float) -> str:
    mantissa, _, exponent = float(x).hex().partition("p")
    mantissa = mantissa.rstrip("0").rstrip(".")
    return f"{mantissa}p{exponent}"


def fixed_render_context(v: VariantDesign, fixed: FixedDesign, *, y_unit: str, u_unit: str) -> dict:
    """The context of the fixed-point C of variant ``v`` (see the module docstring).

    Parameters
    ----------
    v : VariantDesign
        The variant (its ``numeric_type`` is ``fixed``); shape, names and checks as a float variant's.
    fixed : FixedDesign
        Its formats and quantised table (:func:`codegen.design.fixed_formats.fixed_design` of ``v.table``).
    y_unit, u_unit : str
        Units of y and u, for the header's comments.

    Returns
    -------
    dict
        The render context (``ctx["fixed"]`` True; ``ctx["layout"]`` with the format macros).

    Raises
    ------
    codegen.base.cnames.RenderError
        As :func:`codegen.emit.context.render_context`.
    """
    base = render_context(dataclasses.replace(v, numeric_type="float64"))  # the shape and its checks
    fmt, qt, table = fixed.formats, fixed.table, v.table
    rows = [{"d": int(d), "t": t, "s_lines": coefficient_lines(s, 4), "r_lines": coefficient_lines(r, 4)}
            for d, t, s, r in zip(qt.d, qt.T, qt.S, qt.R)]
    counts = {"u_min": qt.u_min, "u_max": qt.u_max, "u0": qt.u0, "y0": qt.y0}
    design = design_part(dataclasses.replace(v, numeric_type="fixed"), {
        "fixed": {k: val for k, val in fmt.as_dict().items() if k != "derivation"}, **counts,
        "T": [float(x) for x in qt.T], "S": [[float(x) for x in r] for r in qt.S],
        "R": [[float(x) for x in r] for r in qt.R]})
    word_bytes = fmt.word // 8
    ctx = dict(base)
    ctx.update(counts)
    ctx.update({
        "sha256": design_digest(design),
        "numeric_type": "fixed",
        "fixed": True,
        # acc - a b, the fixed-point step's multiply-subtract (one inline sequence on Thumb-1 cores)
        "names": {**base["names"], "msub": f"{base['prefix']}_msub"},
        "real": C_TYPES[fmt.word],
        "real_bytes": word_bytes,
        "rows": rows,
        "table_bytes": word_bytes * (4 + len(qt.d) * (1 + table.n_y + table.n_du)),
        **r_term_keys(qt.R, v.scheduled),  # the counts' last nonzero R, not the float table's
        **_format_keys(fixed, y_unit, u_unit),
    })
    ctx["layout"] = header_layout(ctx)
    return ctx


def _format_keys(fixed: FixedDesign, y_unit: str, u_unit: str) -> dict:
    """The keys only the fixed-point templates read: formats, counts, ranges and the derivation."""
    fmt = fixed.formats
    acc_t, uacc_t = _ACC_TYPES[fmt.acc]
    return {
        "fixed_word": fmt.word,
        "fixed_acc": fmt.acc,
        "fixed_rounding": fmt.rounding,
        "fixed_shift": fmt.shift,
        "fixed_bound": fmt.acc_bound,
        "fixed_q": {"y": fmt.y.text, "u": fmt.u.text, "s": fmt.s.text, "r": fmt.r.text},
        "fixed_frac": {"y": fmt.y.frac, "u": fmt.u.frac, "s": fmt.s.frac, "r": fmt.r.frac, "acc": fmt.acc_frac},
        "fixed_counts": {"y_min": fmt.y_min, "y_max": fmt.y_max, "r_min": fmt.r_min, "r_max": fmt.r_max},
        "fixed_range_text": {
            "y": f"{math.ldexp(fmt.y_min, -fmt.y.frac):.6g} .. {math.ldexp(fmt.y_max, -fmt.y.frac):.6g} {y_unit}",
            "r": f"{math.ldexp(fmt.r_min, -fmt.y.frac):.6g} .. {math.ldexp(fmt.r_max, -fmt.y.frac):.6g} {y_unit}"},
        "fixed_lsb": {"y": _hex_double(fmt.y.lsb), "u": _hex_double(fmt.u.lsb)},
        "fixed_derivation": list(fixed.derivation),
        "y_unit": y_unit,
        "u_unit": u_unit,
        "acc_type": acc_t,
        "uacc_type": uacc_t,
    }
