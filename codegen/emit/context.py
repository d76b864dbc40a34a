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
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import jinja2
import numpy as np

from codegen import __version__
from codegen.base.resources import package_path
from codegen.base.cnames import GENERATED_FILES, RenderError, file_names, generated_names
from codegen.law.gpc import (STATUS_BUFFER_GAP, STATUS_DELAY_CLAMPED, STATUS_MEASUREMENT_MISSING,
                             STATUS_NONFINITE_INPUT, STATUS_RESET_FALLBACK, STATUS_SATURATED, TAU_MAX, WINDOW_MAX)
from codegen.law.gpc_fixed import STATUS_INPUT_RANGE
from codegen.design.rst_table import RstTable, r_terms
from codegen.emit.deviations import RULES, deviations

__all__ = [
    "RenderError",
    "TEMPLATE_DIR",
    "template_environment",
    "NUMERIC_TYPES",
    "UNROLL_LIMIT",
    "VARIANT_SUFFIXES",
    "c_real",
    "c_real_literal",
    "file_names",
    "CField",
    "HeaderLayout",
    "VariantDesign",
    "coefficient_lines",
    "design_digest",
    "design_part",
    "header_layout",
    "render_context",
    "render_deviation_record",
    "render_variant",
    "r_term_keys",
    "delay_reciprocals",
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

@dataclass(frozen=True)
class VariantDesign:
    """One variant to render: the designed table and everything the C fixes besides it.

    Attributes
    ----------
    table : RstTable
        The method's rows (from :func:`codegen.design.methods.design_method`).
    method : str
        ``gain_scheduled``, ``average``, ``identification`` or ``buffered`` (for comments).
    scheduled : bool
        Select the row from d̂ each sample (gain scheduling); else row 0.
    prefix : str
        Prefix of every generated C name (validated when rendered).
    numeric_type : str
        ``float32``, ``float64`` or ``fixed`` (see :func:`codegen.emit.fixed_context.fixed_render_context`).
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
    """

    table: RstTable
    method: str
    scheduled: bool
    prefix: str
    numeric_type: str
    u_min: float
    u_max: float
    u0: float
    y0: float
    window: int
    tau_source: str
    d_min: int
    d_max: int
    lam: float
    buffer_delay: int | None = None
    unroll: bool | None = None


@dataclass(frozen=True)
class CField:
    """One member of a generated struct, as the header declares it."""

    name: str
    ctype: str          # "real" (the variant's <prefix>_real_t), "uint16_t", "uint32_t" or "bool"
    count: int | None   # array length; None: a scalar
    doc: str            # the header's /**< ... */ comment


@dataclass(frozen=True)
class HeaderLayout:
    """What the rendered header declares for the application and the calibration tools.

    ``constants`` are the integer macros ``#define <NAME> <value>u`` in header
    order (full C names), ``status_bits`` the ``(value, bit name)`` of every
    ``<PREFIX>_STATUS_<bit>`` in order of value, ``instance`` and ``outputs`` the
    members of ``<prefix>_instance_t`` and ``<prefix>_out_t`` in order.
    """

    constants: tuple[tuple[str, int], ...]
    status_bits: tuple[tuple[int, str], ...]
    instance: tuple[CField, ...]
    outputs: tuple[CField, ...]


def coefficient_lines(values: Iterable[float], per_line: int) -> list[list[float]]:
    """``values`` in lines of ``per_line`` (the tables' initialiser layout); one empty line for no values."""
    values = list(values)
    return [values[i:i + per_line] for i in range(0, len(values), per_line)] or [[]]


def _check_design(v: VariantDesign) -> None:
    """Refuse a variant the templates cannot render (RenderError, one line)."""
    if v.numeric_type not in NUMERIC_TYPES:
        raise RenderError(f"numeric_type must be one of {', '.join(NUMERIC_TYPES)} (got {v.numeric_type!r})")
    if v.method not in VARIANT_SUFFIXES:
        raise RenderError(f"method must be one of {', '.join(VARIANT_SUFFIXES)} (got {v.method!r})")
    generated_names(v.prefix)  # validates the prefix
    table, window, d_min, d_max, buffer_delay = v.table, v.window, v.d_min, v.d_max, v.buffer_delay
    n_rows, n_y, n_du = len(table.d), table.n_y, table.n_du
    if n_y < 1 or n_du < 1:
        raise RenderError(f"the C needs n_y >= 1 and n_du >= 1 (got n_y = {n_y}, n_du = {n_du}): "
                          "C99 has no zero-length arrays")
    if not 1 <= window <= WINDOW_MAX:
        raise RenderError(f"window N must be in 1..{WINDOW_MAX} (got {window})")
    if v.tau_source not in ("message", "age"):
        raise RenderError(f"tau_source must be 'message' or 'age' (got {v.tau_source!r})")
    if not 0 <= d_min <= d_max <= 2 * TAU_MAX:
        raise RenderError(f"delay range must satisfy 0 <= d_min <= d_max <= {2 * TAU_MAX} "
                          f"(got {d_min}..{d_max})")
    if v.scheduled and tuple(table.d) != tuple(range(d_min, d_max + 1)):
        raise RenderError(f"a scheduled table needs one row per delay {d_min}..{d_max} (got d = {table.d})")
    if not v.scheduled and n_rows != 1:
        raise RenderError(f"an unscheduled method has one row (got {n_rows})")
    if (buffer_delay is not None) != (v.method == "buffered"):
        raise RenderError("buffer_delay is given exactly for the buffered method")
    if buffer_delay is not None and (v.scheduled or not 0 <= buffer_delay <= 1000):
        raise RenderError(f"the buffered method has one row and 0 <= d_b <= 1000 (got {buffer_delay})")
    for r, row in enumerate(table.R):
        if float(row[0]) != 1.0:
            raise RenderError(f"row {r}: R[0] must be 1 (got {row[0]!r})")


def _rounded(values, numeric_type: str) -> list[float]:
    """Every coefficient rounded once to the C's type, as GpcController(dtype=...) does."""
    arr = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise RenderError("the design holds a non-finite coefficient")
    out = arr.astype(NUMERIC_TYPES[numeric_type][3])
    if not np.all(np.isfinite(out)):
        raise RenderError(f"a coefficient overflows {numeric_type} (gains of order 1/B: a model gain "
                          f"or a lambda too small for this type)", field="model.B")
    return out.astype(np.float64).tolist()


def design_part(v: VariantDesign, numbers: dict) -> dict:
    """The part of a variant that :func:`design_digest` hashes: its scalars, then ``numbers``.

    ``numbers`` holds the values as the C stores them: ``u_min``, ``u_max``,
    ``u0``, ``y0``, ``T``, ``S``, ``R`` (the float variant's rounded reals, the
    fixed-point variant's counts, which also adds its ``fixed`` formats). The
    digest sorts the keys, so their order here is not part of it.
    """
    t = v.table
    design = {"method": v.method, "numeric_type": v.numeric_type, "scheduled": bool(v.scheduled),
              "tau_source": v.tau_source, "window": int(v.window), "d_min": int(v.d_min), "d_max": int(v.d_max),
              "n_y": t.n_y, "n_du": t.n_du, "d": [int(d) for d in t.d], **numbers}
    if v.buffer_delay is not None:
        design["buffer_delay"] = int(v.buffer_delay)
    return design


def r_term_keys(r_rows, scheduled: bool) -> dict:
    """The context keys of the R terms: ``r_terms`` per row, ``r_always`` and ``r_most`` for the unrolled step.

    ``r_rows`` are the rows' R[1..] as the C stores them (rounded, or counts);
    :func:`codegen.design.rst_table.r_terms` gives each row's count. The unrolled
    step multiplies the first ``r_always`` terms (the fewest any row has)
    unconditionally and term i of the others under ``n_r > i``, up to ``r_most``.
    An unscheduled step, or one whose rows all have the same count, has no guard.
    """
    counts = list(r_terms(r_rows))
    if not scheduled:
        counts = counts[:1]
    return {"r_terms": counts, "r_always": min(counts), "r_most": max(counts)}


def delay_reciprocals(window: int, d_max: int) -> tuple[int, list[int]] | None:
    """The delay estimate without a division: (K, M) with M[c - 1] = ceil(2^K / (2c)), or None.

    The window's estimate is d̂ = floor(x / (2c)), x = 4·Σ + c, for the count
    c = 1..N, clamped to d_max. The C computes min(x, top) · M[c - 1] >> K with
    top = (d_max + 1)·2c instead: for 0 <= x <= top it is floor(x / (2c))
    exactly (with e = M·2c − 2^K < 2c, x·e < 2^K when top·2c <= 2^K), and
    x >= top gives d_max + 1, which the clamp takes to d_max as before. K is the
    smallest with (d_max + 1)·(2N)² <= 2^K. The table is used only when every
    product fits 32 bits for any count and any table entry together,
    (d_max + 1)·2N·M[0] < 2^32, so that an interval analysis proves no wrap
    (verify/static/proof.py); otherwise None: the C divides (long windows,
    large delays). ``tests/test_delay_estimate.py`` checks the C exhaustively.

    Examples
    --------
    >>> k, m = delay_reciprocals(10, 12)
    >>> k, m[:3], all(((min(4 * s + c, 26 * c) * m[c - 1]) >> k) == min((4 * s + c) // (2 * c), 13)
    ...               for c in range(1, 11) for s in range(0, 200))
    (13, [4096, 2048, 1366], True)
    """
    n, top = int(window), int(d_max) + 1
    k = max(1, (top * (2 * n) ** 2 - 1).bit_length())
    m = [-(-(1 << k) // (2 * c)) for c in range(1, n + 1)]
    if top * 2 * n * m[0] >= 1 << 32:
        return None
    return k, m


def render_context(v: VariantDesign) -> dict:
    """Everything the templates see for a float variant, decided and rounded here.

    Parameters
    ----------
    v : VariantDesign
        The variant; ``numeric_type`` ``float32`` or ``float64``.

    Returns
    -------
    dict
        The render context; ``ctx["sha256"]`` is the SHA-256 of its
        normalised design part (see :func:`design_digest`), ``ctx["layout"]``
        the :class:`HeaderLayout` the header declares.

    Raises
    ------
    RenderError
        On an invalid prefix or name, a non-finite number, or a table the C
        cannot represent.
    """
    _check_design(v)
    table, numeric_type = v.table, v.numeric_type
    T, S = _rounded(table.T, numeric_type), _rounded(table.S, numeric_type)
    R = _rounded([row[1:] for row in table.R], numeric_type)
    u_min, u_max, u0, y0 = _rounded([v.u_min, v.u_max, v.u0, v.y0], numeric_type)
    per_line = 4 if numeric_type == "float32" else 3
    rows = [{"d": int(d), "t": t, "s_lines": coefficient_lines(s, per_line),
             "r_lines": coefficient_lines(r, per_line)} for d, t, s, r in zip(table.d, T, S, R)]
    ctx = _shape_context(v)
    c_type, size, _, np_type = NUMERIC_TYPES[numeric_type]
    ctx.update({
        "sha256": design_digest(design_part(v, {"u_min": u_min, "u_max": u_max, "u0": u0, "y0": y0,
                                                "T": T, "S": S, "R": R})),
        "u_min": u_min,
        "u_max": u_max,
        "u0": u0,
        "y0": y0,
        "real": c_type,
        "real_bytes": size,
        "real_max": float(np.finfo(np_type).max),
        "rows": rows,
        "table_bytes": size * (4 + len(table.d) * (1 + table.n_y + table.n_du)),
        **r_term_keys(R, v.scheduled),
    })
    ctx["layout"] = header_layout(ctx)
    return ctx


def _shape_context(v: VariantDesign) -> dict:
    """The keys of the context that do not depend on the numbers' type: names, sizes, flags, unrolling."""
    names = generated_names(v.prefix)
    table = v.table
    n_rows, n_y, n_du = len(table.d), table.n_y, table.n_du
    # Short histories are unrolled (the loop overhead would double the step's
    # cost); long ones stay loops, with the shift fused into the sum.
    unroll = bool(n_y + n_du <= UNROLL_LIMIT if v.unroll is None else v.unroll)
    return {
        "tool": f"codegen {__version__}",
        "numeric_type": v.numeric_type,
        "method": v.method,
        "lam_text": c_real_literal(v.lam, "float64"),
        "prefix": v.prefix,
        "names": names,
        "files": dict(zip(("h", "c", "tables_h", "tables_c"), file_names(v.prefix))),
        "scheduled": bool(v.scheduled),
        "tau_every_sample": v.tau_source == "age",
        "tau_source": v.tau_source,
        "n_delays": n_rows,
        "n_y": n_y,
        "n_du": n_du,
        "window": int(v.window),
        "d_min": int(v.d_min),
        "d_max": int(v.d_max),
        "clamp_low": v.d_min > 0,
        "recip": _recip_keys(v) if v.scheduled else None,
        "d_row0": int(table.d[0]),
        "unroll": unroll,
        "y_shift": [(i, i - 1) for i in range(n_y - 1, 0, -1)] if unroll else [],
        "du_shift": [(i, i - 1) for i in range(n_du - 1, 0, -1)] if unroll else [],
        "y_index": list(range(n_y)) if unroll else [],
        "buffered": v.buffer_delay is not None,
        "buffer_delay": -1 if v.buffer_delay is None else int(v.buffer_delay),
        "fixed": False,
    }


def _recip_keys(v: VariantDesign) -> dict | None:
    found = delay_reciprocals(v.window, v.d_max)
    if found is None:
        return None
    k, m = found
    return {"shift": k, "lines": [", ".join(f"{x}u" for x in m[i:i + 8]) for i in range(0, len(m), 8)]}


def header_layout(ctx: dict) -> HeaderLayout:
    """The macros, status bits and struct members the header of context ``ctx`` declares.

    The templates write the C; this is the same declaration as data, for
    :mod:`codegen.emit.a2l` (tests/test_render.py checks the two agree for every variant).
    """
    names, fixed, buffered = ctx["names"], ctx["fixed"], ctx["buffered"]
    input_bit = ("STATUS_INPUT_RANGE", STATUS_INPUT_RANGE) if fixed else \
        ("STATUS_NONFINITE_INPUT", STATUS_NONFINITE_INPUT)
    bits = [("STATUS_SATURATED", STATUS_SATURATED), ("STATUS_MEASUREMENT_MISSING", STATUS_MEASUREMENT_MISSING),
            ("STATUS_DELAY_CLAMPED", STATUS_DELAY_CLAMPED), input_bit,
            *((("STATUS_BUFFER_GAP", STATUS_BUFFER_GAP),) if buffered else ()),
            ("STATUS_RESET_FALLBACK", STATUS_RESET_FALLBACK)]
    constants = [("N_DELAYS", ctx["n_delays"]), ("N_Y", ctx["n_y"]), ("N_DU", ctx["n_du"]),
                 ("WINDOW", ctx["window"]), ("D_MIN", ctx["d_min"]), ("D_MAX", ctx["d_max"]),
                 ("D_ROW0", ctx["d_row0"]), ("SCHEDULED", int(ctx["scheduled"])),
                 ("TAU_EVERY_SAMPLE", int(ctx["tau_every_sample"])), *bits]
    if buffered:
        constants += [("BUFFER_DELAY", ctx["buffer_delay"]), ("N_BUF", ctx["buffer_delay"] + 1)]
    if fixed:
        frac = ctx["fixed_frac"]
        constants += [("FRAC_Y", frac["y"]), ("FRAC_U", frac["u"]), ("FRAC_S", frac["s"]), ("FRAC_R", frac["r"]),
                      ("FRAC_ACC", frac["acc"]), ("ACC_SHIFT", ctx["fixed_shift"])]
    return HeaderLayout(
        constants=tuple((names[k], int(n)) for k, n in constants),
        status_bits=tuple(sorted((n, k[len("STATUS_"):]) for k, n in bits)),
        instance=_instance_fields(ctx),
        outputs=_output_fields(fixed),
    )


def _instance_fields(ctx: dict) -> tuple[CField, ...]:
    """The members of <prefix>_instance_t, with the header's comments (templates/gpc.h.j2)."""
    fields = [CField("yh", "real", ctx["n_y"], "y(k), y(k-1), ... (after the step)"),
              CField("duh", "real", ctx["n_du"], "applied du(k), du(k-1), ... (after the step)"),
              CField("u_prev", "real", None, "last applied voltage"),
              CField("r_prev", "real", None, "last accepted setpoint")]
    if ctx["buffered"]:
        n_buf = ctx["buffer_delay"] + 1
        fields += [CField("yb", "real", n_buf, "receive ring: age a is slot (yb_pos + a) mod N_BUF"),
                   CField("yb_have", "bool", n_buf, "that slot's sample was received"),
                   CField("yb_pos", "uint16_t", None, "ring slot of age 0 (the current sample)")]
    else:
        fields += [CField("tau_ring", "uint16_t", ctx["window"], "the last N values of tau (ring buffer)"),
                   CField("tau_sum", "uint32_t", None, "running sum of tau_ring"),
                   CField("tau_pos", "uint16_t", None, "next ring slot to overwrite"),
                   CField("tau_count", "uint16_t", None, "values in the ring, up to N")]
    fields += [CField("seen", "bool", None, "a frame has arrived since the reset"),
               CField("row", "uint32_t", None, "active table row"),
               CField("status", "uint32_t", None, "status of the last step; after a reset, RESET_FALLBACK or 0")]
    return tuple(fields)


def _output_fields(fixed: bool) -> tuple[CField, ...]:
    """The members of <prefix>_out_t, with the header's comments (templates/gpc.h.j2)."""
    counts = ", counts of 2^-FRAC_U" if fixed else ""
    return (CField("u", "real", None, f"voltage to apply, within [u_min, u_max] of the design{counts}"),
            CField("delay", "uint32_t", None, "delay [samples] of the table row used (D_ROW0 + row)"),
            CField("row", "uint32_t", None, "index of the table row used"),
            CField("status", "uint32_t", None, "OR of the STATUS_* bits of this sample (the first after a reset: "
                                               "and its RESET_FALLBACK)"))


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


def design_digest(design: dict) -> str:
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

def template_environment(template_dir: str) -> jinja2.Environment:
    """A new environment for the generator's templates: strict names, kept newlines, no escaping."""
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(template_dir),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )


@functools.lru_cache(maxsize=None)
def _environment(numeric_type: str, template_dir: str) -> jinja2.Environment:
    env = template_environment(template_dir)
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
