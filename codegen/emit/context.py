"""The design → render context, exact C number formatting, name validation and the Jinja templates.

Python decides and formats; the templates under ``templates/`` only loop and
substitute. Every real number reaches the C through one filter,
:func:`c_real`, which emits an exact C99 hexadecimal floating literal
(``0x1.8p+3f`` for float32, ``0x1.8p+3`` for float64). Single-precision
tables hold the float64 design value rounded once to float32
(``numpy.float32``), which is also what the Python reference
(:class:`codegen.law.gpc.GpcController` with ``dtype=np.float32``) uses.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import struct
from pathlib import Path
from typing import Iterable

import jinja2
import numpy as np

from codegen import __version__
from codegen.base.resources import package_path
from codegen.base.cnames import GENERATED_FILES, RenderError, file_names, generated_names
from codegen.law.gpc import TAU_MAX, WINDOW_MAX
from codegen.design.rst_table import RstTable
from codegen.emit.deviations import RULES, deviations

__all__ = [
    "RenderError",
    "TEMPLATE_DIR",
    "NUMERIC_TYPES",
    "UNROLL_LIMIT",
    "VARIANT_SUFFIXES",
    "c_real",
    "c_real_literal",
    "file_names",
    "render_context",
    "render_deviation_record",
    "render_variant",
]

# The Jinja templates: package data (the top-level templates/ folder, installed as codegen.emit.templates).
TEMPLATE_DIR = package_path("codegen.emit.templates")

# numeric_type -> (C type, bytes, literal suffix, numpy type)
NUMERIC_TYPES = {
    "float32": ("float", 4, "f", np.float32),
    "float64": ("double", 8, "", np.float64),
}

# Prefix suffixes of `codegen build --all` (one variant per delay method).
VARIANT_SUFFIXES = {"gain_scheduled": "gs", "average": "avg", "identification": "id", "buffered": "buf"}



# Steps with n_y + n_du up to this are emitted unrolled.
UNROLL_LIMIT = 48










# --- numbers ------------------------------------------------------------------

_F32 = struct.Struct("<f")
_INF = float("inf")


def c_real_literal(value: float, numeric_type: str, _pack=_F32.pack, _unpack=_F32.unpack) -> str:
    """The exact C99 hexadecimal floating literal of ``value`` in ``numeric_type``.

    float32 values are first rounded to binary32 (round to nearest even, as
    ``numpy.float32``) and carry the ``f`` suffix, so the C constant is the
    rounded value bit for bit. Trailing zero hex digits are dropped; the sign
    of zero is kept.

    Raises
    ------
    RenderError
        If the value is not finite, or overflows the type.

    Examples
    --------
    >>> c_real_literal(12.0, "float32"), c_real_literal(-0.1, "float64")
    ('0x1.8p+3f', '-0x1.999999999999ap-4')
    >>> c_real_literal(0.1, "float32")
    '0x1.99999ap-4f'
    """
    x = float(value)
    if not -_INF < x < _INF:
        raise RenderError(f"cannot emit the non-finite number {x!r} into C")
    if numeric_type == "float32":
        try:
            x = _unpack(_pack(x))[0]
        except OverflowError:
            raise RenderError(f"{x!r} overflows float32") from None
        suffix = "f"
    elif numeric_type == "float64":
        suffix = ""
    else:
        raise RenderError(f"numeric_type must be one of {', '.join(NUMERIC_TYPES)} (got {numeric_type!r})")
    if x == 0.0:  # half of a long delay table is zero padding
        return ("-0x0p+0" if math.copysign(1.0, x) < 0.0 else "0x0p+0") + suffix
    mantissa, _, exponent = x.hex().partition("p")
    mantissa = mantissa.rstrip("0")
    if mantissa[-1] == ".":
        mantissa = mantissa[:-1]
    return f"{mantissa}p{exponent}{suffix}"


def c_real(value, numeric_type: str) -> str:
    """The template filter: one number, or a sequence joined by ``", "`` (see :func:`c_real_literal`)."""
    if isinstance(value, (list, tuple)):
        return ", ".join(c_real_literal(v, numeric_type) for v in value)
    return c_real_literal(value, numeric_type)


# --- names --------------------------------------------------------------------









# --- context ------------------------------------------------------------------

def _lines(values: Iterable[float], per_line: int) -> list[list[float]]:
    values = list(values)
    return [values[i:i + per_line] for i in range(0, len(values), per_line)] or [[]]


def render_context(table: RstTable, *, method: str, scheduled: bool, prefix: str, numeric_type: str,
                   u_min: float, u_max: float, u0: float, y0: float, window: int, tau_source: str,
                   d_min: int, d_max: int, lam: float, buffer_delay: int | None = None,
                   unroll: bool | None = None) -> dict:
    """Everything the templates see, decided and rounded here.

    Parameters
    ----------
    table : RstTable
        The method's rows (from :func:`codegen.design.methods.design_method`).
    method : str
        ``gain_scheduled``, ``average`` or ``identification`` (for comments).
    scheduled : bool
        Select the row from d̂ each sample (gain scheduling); else row 0.
    prefix : str
        Prefix of every generated C name (validated).
    numeric_type : str
        ``float32`` or ``float64``.
    u_min, u_max, u0, y0 : float
        Saturation limits and the operating point ``_init`` resets to.
    window, tau_source, d_min, d_max : int, str, int, int
        Delay window N, ``message`` or ``age``, and the clamp range of d̂.
    lam : float
        Control weight (provenance only).
    buffer_delay : int or None
        d_b of the buffered method (its constant-delay receiver); None otherwise.
    unroll : bool or None
        Emit the step's sums unrolled (True) or as loops (False); None:
        unrolled when n_y + n_du <= :data:`UNROLL_LIMIT`. Both forms do the
        same operations in the same order.

    Returns
    -------
    dict
        The render context; ``ctx["sha256"]`` is the SHA-256 of its
        normalised design part (see :func:`_design_digest`).

    Raises
    ------
    RenderError
        On an invalid prefix or name, a non-finite number, or a table the C
        cannot represent.
    """
    if numeric_type not in NUMERIC_TYPES:
        raise RenderError(f"numeric_type must be one of {', '.join(NUMERIC_TYPES)} (got {numeric_type!r})")
    if method not in VARIANT_SUFFIXES:
        raise RenderError(f"method must be one of {', '.join(VARIANT_SUFFIXES)} (got {method!r})")
    names = generated_names(prefix)
    c_type, size, _, np_type = NUMERIC_TYPES[numeric_type]
    n_rows, n_y, n_du = len(table.d), table.n_y, table.n_du
    if n_y < 1 or n_du < 1:
        raise RenderError(f"the C needs n_y >= 1 and n_du >= 1 (got n_y = {n_y}, n_du = {n_du}): "
                          "C99 has no zero-length arrays")
    if not 1 <= window <= WINDOW_MAX:
        raise RenderError(f"window N must be in 1..{WINDOW_MAX} (got {window})")
    if tau_source not in ("message", "age"):
        raise RenderError(f"tau_source must be 'message' or 'age' (got {tau_source!r})")
    if not 0 <= d_min <= d_max <= 2 * TAU_MAX:
        raise RenderError(f"delay range must satisfy 0 <= d_min <= d_max <= {2 * TAU_MAX} "
                          f"(got {d_min}..{d_max})")
    if scheduled and tuple(table.d) != tuple(range(d_min, d_max + 1)):
        raise RenderError(f"a scheduled table needs one row per delay {d_min}..{d_max} (got d = {table.d})")
    if not scheduled and n_rows != 1:
        raise RenderError(f"an unscheduled method has one row (got {n_rows})")
    if (buffer_delay is not None) != (method == "buffered"):
        raise RenderError("buffer_delay is given exactly for the buffered method")
    if buffer_delay is not None and (scheduled or not 0 <= buffer_delay <= 1000):
        raise RenderError(f"the buffered method has one row and 0 <= d_b <= 1000 (got {buffer_delay})")
    for r, row in enumerate(table.R):
        if float(row[0]) != 1.0:
            raise RenderError(f"row {r}: R[0] must be 1 (got {row[0]!r})")

    # Round every coefficient once, as GpcController(dtype=...) does.
    def rounded(values) -> list[float]:
        arr = np.asarray(values, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            raise RenderError("the design holds a non-finite coefficient")
        out = arr.astype(np_type)
        if not np.all(np.isfinite(out)):
            raise RenderError(f"a coefficient overflows {numeric_type} (gains of order 1/B: a model gain "
                              f"or a lambda too small for this type)", field="model.B")
        return out.astype(np.float64).tolist()

    T = rounded(table.T)
    S = rounded(table.S)
    R = rounded([row[1:] for row in table.R])
    u_min_r, u_max_r, u0_r, y0_r = rounded([u_min, u_max, u0, y0])
    per_line = 4 if numeric_type == "float32" else 3
    rows = [{"d": int(d), "t": t, "s_lines": _lines(s, per_line), "r_lines": _lines(r, per_line)}
            for d, t, s, r in zip(table.d, T, S, R)]
    design = {
        "method": method,
        "numeric_type": numeric_type,
        "scheduled": bool(scheduled),
        "tau_source": tau_source,
        "window": int(window),
        "d_min": int(d_min),
        "d_max": int(d_max),
        "n_y": n_y,
        "n_du": n_du,
        "u_min": u_min_r,
        "u_max": u_max_r,
        "u0": u0_r,
        "y0": y0_r,
        "d": [int(d) for d in table.d],
        "T": T,
        "S": S,
        "R": R,
    }
    if buffer_delay is not None:
        design["buffer_delay"] = int(buffer_delay)
    real_max = float(np.finfo(np_type).max)
    # Short histories are unrolled (the loop overhead would double the step's
    # cost); long ones stay loops, with the shift fused into the sum.
    if unroll is None:
        unroll = n_y + n_du <= UNROLL_LIMIT
    unroll = bool(unroll)
    table_bytes = size * (4 + n_rows * (1 + n_y + n_du))
    return {
        "tool": f"codegen {__version__}",
        "sha256": _design_digest(design),
        "numeric_type": numeric_type,
        "method": method,
        "lam_text": c_real_literal(lam, "float64"),
        "prefix": prefix,
        "names": names,
        "files": dict(zip(("h", "c", "tables_h", "tables_c"), file_names(prefix))),
        "real": c_type,
        "real_bytes": size,
        "real_max": real_max,
        "scheduled": bool(scheduled),
        "tau_every_sample": tau_source == "age",
        "tau_source": tau_source,
        "n_delays": n_rows,
        "n_y": n_y,
        "n_du": n_du,
        "window": int(window),
        "d_min": int(d_min),
        "d_max": int(d_max),
        "clamp_low": d_min > 0,
        "d_row0": int(table.d[0]),
        "u_min": u_min_r,
        "u_max": u_max_r,
        "u0": u0_r,
        "y0": y0_r,
        "rows": rows,
        "unroll": unroll,
        "y_shift": [(i, i - 1) for i in range(n_y - 1, 0, -1)] if unroll else [],
        "du_shift": [(i, i - 1) for i in range(n_du - 1, 0, -1)] if unroll else [],
        "y_index": list(range(n_y)) if unroll else [],
        "du_index": list(range(n_du)) if unroll else [],
        "table_bytes": table_bytes,
        "buffered": buffer_delay is not None,
        "buffer_delay": -1 if buffer_delay is None else int(buffer_delay),
        "fixed": False,
    }


def _canonical(obj):
    """Floats as their exact float.hex() text, so the JSON is platform-independent."""
    if isinstance(obj, float):
        return obj.hex()
    if isinstance(obj, list):
        if obj and all(type(v) is float for v in obj):
            return [v.hex() for v in obj]
        return [_canonical(v) for v in obj]
    if isinstance(obj, dict):
        return {k: _canonical(v) for k, v in obj.items()}
    return obj


def _design_digest(design: dict) -> str:
    """SHA-256 of the normalised design.

    The canonical JSON of the scalar fields (sorted keys, no spaces, floats
    as ``float.hex()`` text), then for T, S and R (rows in order) their
    values as little-endian IEEE binary64 bytes: platform-independent, and
    fast for a table of a million coefficients.
    """
    arrays = ("T", "S", "R")
    head = {k: v for k, v in design.items() if k not in arrays}
    text = json.dumps(_canonical(head), sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    h = hashlib.sha256(text.encode("ascii"))
    for key in arrays:
        h.update(f"\n{key}=".encode("ascii"))
        h.update(np.asarray(design[key], dtype="<f8").tobytes())
    return h.hexdigest()


# --- templates ----------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _environment(numeric_type: str, template_dir: str) -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(template_dir),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )
    if numeric_type == "fixed":
        env.filters["c_real"] = c_int  # the fixed-point table holds counts
    else:
        env.filters["c_real"] = functools.partial(c_real, numeric_type=numeric_type)
    return env


def c_int(value) -> str:
    """An integer count, or a sequence joined by ``", "``, as C decimal literals (the fixed-point tables)."""
    if isinstance(value, (list, tuple)):
        return ", ".join(c_int(v) for v in value)
    if isinstance(value, float) and value != int(value):
        raise RenderError(f"a fixed-point table value must be an integer count (got {value!r})")
    return str(int(value))


def render_variant(ctx: dict, template_dir: Path | str = TEMPLATE_DIR) -> dict[str, str]:
    """Render the files of one context: ``{file name: text}`` in a fixed order.

    Raises
    ------
    RenderError
        If a template is missing or fails (jinja2 errors are wrapped).
    """
    env = _environment(ctx["numeric_type"], str(template_dir))
    out = {}
    for (template, _), name in zip(GENERATED_FILES, file_names(ctx["prefix"])):
        if ctx["fixed"] and template == "gpc.c.j2":
            template = "gpc_fixed.c.j2"
        try:
            text = env.get_template(template).render(ctx)
        except jinja2.TemplateError as exc:
            raise RenderError(f"template {template}: {exc}") from None
        out[name] = text
    return out


def render_deviation_record(variants: list[tuple[dict, dict[str, str]]],
                            template_dir: Path | str = TEMPLATE_DIR) -> str:
    """The MISRA deviation record of rendered variants, ``(context, {file name: text})`` each.

    The locations come from the rendered text (:func:`codegen.emit.deviations.deviations`);
    the rationale from :data:`codegen.emit.deviations.RULES`.

    Raises
    ------
    RenderError
        If the template is missing or fails.
    """
    found = deviations([files for _, files in variants])
    rules = [dict(RULES[rule], rule=rule, locations=[d for d in found if d.rule == rule])
             for rule in sorted({d.rule for d in found}, key=lambda r: tuple(int(x) for x in r.split(".")))]
    ctx = {
        "tool": f"codegen {__version__}",
        "variants": [{k: c[k] for k in ("prefix", "method", "numeric_type", "sha256")} for c, _ in variants],
        "rules": rules,
    }
    env = _environment("float64", str(template_dir))
    try:
        return env.get_template("misra_deviations.md.j2").render(ctx)
    except jinja2.TemplateError as exc:
        raise RenderError(f"template misra_deviations.md.j2: {exc}") from None
