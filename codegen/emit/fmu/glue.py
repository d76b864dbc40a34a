"""The FMI glue C of an FMU: the standard's functions around the generated step, rendered from templates/fmu/."""

from __future__ import annotations

import math

from codegen import __version__
from codegen.emit.context import c_real_literal
from codegen.emit.fmu.interface import FmuInterface, FmuVariable
from codegen.emit.fmu.render import render_template

__all__ = ["FMI2_TYPES", "FMI3_TYPES", "H_TOLERANCE", "glue_name", "glue_context", "render_glue"]

# Every Get/Set pair of each version, with or without variables of that type.
FMI2_TYPES = ("Real", "Integer", "Boolean", "String")
FMI3_TYPES = ("Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
              "Boolean", "String")

# Relative tolerance on the communication step size: a master's rounding of T (1e-10 of T at
# t = 1000 s), and far from any other step size.
H_TOLERANCE = 1e-6


def glue_name(prefix: str, fmi: int) -> str:
    """The glue's file name in ``sources/``: ``<prefix>_fmi2.c`` or ``<prefix>_fmi3.c``."""
    return f"{prefix}_fmi{fmi}.c"


def _ctype(md: FmuInterface, v: FmuVariable) -> str:
    return f"fmi{md.fmi}{md.fmi_type(v)}"


def _start_c(md: FmuInterface, v: FmuVariable) -> str | None:
    if v.start is None:
        return None
    if isinstance(v.start, bool):
        if md.fmi == 2:
            return "fmi2True" if v.start else "fmi2False"
        return "true" if v.start else "false"
    if isinstance(v.start, int):
        return f"{v.start}"
    return c_real_literal(v.start, "float32" if md.fmi_type(v) == "Float32" else "float64")


def glue_context(md: FmuInterface, ctx: dict) -> dict:
    """What the glue templates see: the interface's variables as C members, the conversions' constants.

    Parameters
    ----------
    md : FmuInterface
        The FMU's interface (:func:`codegen.emit.fmu.interface.fmu_interface`).
    ctx : dict
        The variant's render context (the one its C was rendered from).
    """
    stored = []
    by_type: dict[str, list[dict]] = {}
    for v in md.variables:
        entry = {"name": v.name, "vr": v.vr, "ctype": _ctype(md, v), "start_c": _start_c(md, v),
                 "settable": v.causality in ("input", "parameter"),
                 "range": (0, 65535) if md.fmi == 2 and v.role == "tau" else None}
        if v.role != "time":
            stored.append(entry)
        by_type.setdefault(md.fmi_type(v), []).append(entry)
    names = FMI2_TYPES if md.fmi == 2 else FMI3_TYPES
    out = {
        "file": glue_name(md.model_identifier, md.fmi),
        "tool": f"codegen {__version__}",
        "sha256": md.sha256,
        "method": md.method,
        "numeric_type": md.numeric_type,
        "prefix": md.model_identifier,
        "P": md.model_identifier.upper(),
        "T": md.T,
        "h_tol": H_TOLERANCE,
        "token": md.token,
        "token_word": md.token[1:9],
        "fixed": bool(ctx["fixed"]),
        "conversion": md.conversion,
        "vars": stored,
        "types": [{"name": t, "vars": by_type.get(t, [])} for t in names],
        "u_ctype": _ctype(md, md.variable("u")),
        "word_ctype": _ctype(md, md.variable("status")),
        "y_unit": md.variable("y").unit,
        "u_unit": md.variable("u").unit,
    }
    if ctx["fixed"]:
        frac, word = ctx["fixed_frac"], ctx["fixed_word"]
        out.update({"y_scale": math.ldexp(1.0, frac["y"]), "y_lsb": math.ldexp(1.0, -frac["y"]),
                    "u_scale": math.ldexp(1.0, frac["u"]),
                    "count_lo": float(-(1 << (word - 1))), "count_hi": float((1 << (word - 1)) - 1)})
    return out


def render_glue(md: FmuInterface, ctx: dict) -> str:
    """The glue C of the FMU, rendered from ``fmi2.c.j2`` or ``fmi3.c.j2`` (named :func:`glue_name`)."""
    return render_template(f"fmi{md.fmi}.c.j2", glue_context(md, ctx))
