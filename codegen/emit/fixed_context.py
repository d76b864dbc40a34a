"""The render context of a fixed-point variant: the float context's shape, with formats and counts.

The shape, names and checks are those of :func:`codegen.emit.context.render_context`
(the same table, window, buffer and unrolling); the numbers are the
quantised table of :mod:`codegen.design.fixed_formats`, and the design hash covers the
formats and the counts, so a change of format is a new design.
"""

from __future__ import annotations

import math

from codegen.design.fixed_formats import fixed_design
from codegen.emit.context import _design_digest, _lines, render_context

__all__ = ["fixed_design", "fixed_render_context", "C_TYPES"]

# word -> (value type, accumulator type by accumulator bits, unsigned accumulator)
C_TYPES = {16: "int16_t", 32: "int32_t"}
_ACC_TYPES = {32: ("int32_t", "uint32_t"), 64: ("int64_t", "uint64_t")}




def _hex_double(x: float) -> str:
    mantissa, _, exponent = float(x).hex().partition("p")
    mantissa = mantissa.rstrip("0").rstrip(".")
    return f"{mantissa}p{exponent}"


def fixed_render_context(cfg, md, *, method: str, prefix: str, unroll: bool | None = None) -> dict:
    """The context of the fixed-point C of method design ``md`` (see the module docstring)."""
    g, a, m = cfg.gpc, cfg.actuator, cfg.model
    table = md.table
    base = render_context(
        table, method=method, scheduled=md.scheduled, prefix=prefix, numeric_type="float64",
        u_min=a.u_min, u_max=a.u_max, u0=m.u0, y0=m.y0, window=g.schedule_window, tau_source=g.schedule_tau,
        d_min=g.d_min, d_max=g.d_max, lam=md.lam, buffer_delay=md.buffer_delay, unroll=unroll)
    fmt, qt, lines = fixed_design(cfg, table)
    acc_t, uacc_t = _ACC_TYPES[fmt.acc]
    per_line = 4
    rows = [{"d": int(d), "t": t, "s_lines": _lines(s, per_line), "r_lines": _lines(r, per_line)}
            for d, t, s, r in zip(qt.d, qt.T, qt.S, qt.R)]
    design = {
        "method": method, "numeric_type": "fixed", "scheduled": bool(md.scheduled), "tau_source": g.schedule_tau,
        "window": int(g.schedule_window), "d_min": int(g.d_min), "d_max": int(g.d_max),
        "n_y": table.n_y, "n_du": table.n_du, "d": list(qt.d),
        "fixed": {k: v for k, v in fmt.as_dict().items() if k != "derivation"},
        "u_min": qt.u_min, "u_max": qt.u_max, "u0": qt.u0, "y0": qt.y0,
        "T": [float(v) for v in qt.T], "S": [[float(v) for v in r] for r in qt.S],
        "R": [[float(v) for v in r] for r in qt.R],
    }
    if md.buffer_delay is not None:
        design["buffer_delay"] = int(md.buffer_delay)
    word_bytes = fmt.word // 8
    ctx = dict(base)
    names = dict(base["names"])
    ctx.update({
        "sha256": _design_digest(design),
        "numeric_type": "fixed",
        "fixed": True,
        "names": names,
        "real": C_TYPES[fmt.word],
        "real_bytes": word_bytes,
        "u_min": qt.u_min, "u_max": qt.u_max, "u0": qt.u0, "y0": qt.y0,
        "rows": rows,
        "table_bytes": word_bytes * (4 + len(qt.d) * (1 + table.n_y + table.n_du)),
        "fixed_word": fmt.word,
        "fixed_acc": fmt.acc,
        "fixed_rounding": fmt.rounding,
        "fixed_shift": fmt.shift,
        "fixed_bound": fmt.acc_bound,
        "fixed_q": {"y": fmt.y.text, "u": fmt.u.text, "s": fmt.s.text, "r": fmt.r.text},
        "fixed_frac": {"y": fmt.y.frac, "u": fmt.u.frac, "s": fmt.s.frac, "r": fmt.r.frac, "acc": fmt.acc_frac},
        "fixed_counts": {"y_min": fmt.y_min, "y_max": fmt.y_max, "r_min": fmt.r_min, "r_max": fmt.r_max},
        "fixed_range_text": {
            "y": f"{math.ldexp(fmt.y_min, -fmt.y.frac):.6g} .. {math.ldexp(fmt.y_max, -fmt.y.frac):.6g} {m.y_unit}",
            "r": f"{math.ldexp(fmt.r_min, -fmt.y.frac):.6g} .. {math.ldexp(fmt.r_max, -fmt.y.frac):.6g} {m.y_unit}"},
        "fixed_lsb": {"y": _hex_double(fmt.y.lsb), "u": _hex_double(fmt.u.lsb)},
        "fixed_derivation": list(lines),
        "y_unit": m.y_unit,
        "u_unit": m.u_unit,
        "acc_type": acc_t,
        "uacc_type": uacc_t,
    })
    return ctx
