"""Fixed-point formats derived from the design, the quantised gain table, and the integer rounding rules.

The fixed-point law is the float law on integers (docs/fixed-point.md):
y and r are counts of one Q format, u and Δu of another, the coefficients
S and T share one, R another, and every product lands in one accumulator
format without shifting::

    acc = T_q r_q − Σ S_q[i] yh_q[i] − Σ R_q[i] Δuh_q[i]      exact, in the accumulator
    Δu_q = rescale(acc) = acc / 2^SHIFT, rounded               (nearest-even or floor)
    u_q = clamp(u_prev + Δu_q, u_min_q, u_max_q)

The formats are derived here, not chosen by hand (:func:`derive_formats`):

1. Signals (y, r share one format; u and Δu another) get the most
   fractional bits that keep their stated range within ±(2^(W−2) − 1): one
   guard bit, so the difference of two in-range values (Δu, the buffered
   receiver's interpolation) fits the word too.
2. Coefficients get the most fractional bits that keep every |S|, |T_q|
   and |R| within 2^(W−1) − 1.
3. The accumulator's fractional bits are F = min(f_S + f_y, f_R + f_u), and
   the family with more bits gives some up (f_S = F − f_y, f_R = F − f_u), so
   both products land on 2^−F with no shift.
4. F is lowered until the worst sum, Σ over one row of |coefficient| × the
   largest count each signal can hold (r: the setpoint's or the y range's,
   since a reset's y0 stands in for r until the first accepted setpoint),
   plus |u_prev|, stays below
   2^(A−1): the accumulator cannot overflow for any input the law accepts
   (inputs outside their ranges are rejected before the sum).

T_q is Σ S_q (not T rounded): then acc = T_q (r − y) at rest, and zero
steady-state error holds exactly, in integers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from codegen.design.rst_table import RstTable
from codegen.base.errors import CodegenError

__all__ = [
    "FixedError",
    "ROUNDINGS",
    "QFormat",
    "FixedFormats",
    "FixedTable",
    "FixedDesign",
    "derive_formats",
    "fixed_design",
    "quantise_table",
    "rescale",
    "div_round",
    "to_counts",
    "sensor_counts",
    "signal_ranges",
]

ROUNDINGS = ("nearest-even", "floor")
WORDS = (16, 32)
ACCUMULATORS = (32, 64)


class FixedError(CodegenError):
    """The design cannot be put into the requested fixed-point word and accumulator."""


# --- integer rounding: what the C does, exactly ---------------------------------

def rescale(v: int, shift: int, rounding: str) -> int:
    """v / 2^shift rounded: ``nearest-even`` (ties to even, symmetric) or ``floor``.

    Done on the magnitude in the C (no right shift of a negative value);
    the same result here with Python's exact integers.
    """
    if shift == 0:
        return v
    if rounding == "floor":
        return v >> shift  # Python's >> is floor division by 2^shift
    mag = -v if v < 0 else v
    q = mag >> shift
    rem = mag & ((1 << shift) - 1)
    half = 1 << (shift - 1)
    if rem > half or (rem == half and q & 1):
        q += 1
    return -q if v < 0 else q


def div_round(num: int, den: int, rounding: str) -> int:
    """num / den (den > 0) rounded as :func:`rescale` rounds."""
    if rounding == "floor":
        return num // den
    mag = -num if num < 0 else num
    q, rem = divmod(mag, den)
    if 2 * rem > den or (2 * rem == den and q & 1):
        q += 1
    return -q if num < 0 else q


def to_counts(x: float, frac: int) -> int:
    """round(x · 2^frac), ties to even (exact: the scaling is a power of two)."""
    return int(round(math.ldexp(float(x), frac)))


def sensor_counts(x: float, frac: int, word: int) -> int:
    """The sensor's conversion of a real y (or r) to counts: nearest, saturated to the word.

    NaN becomes the most negative count, a value no stated range holds
    (one guard bit): the controller rejects it as out of range.
    """
    lo, hi = -(1 << (word - 1)), (1 << (word - 1)) - 1
    if x != x:
        return lo
    if x >= math.ldexp(hi, -frac):
        return hi
    if x <= math.ldexp(lo, -frac):
        return lo
    return to_counts(x, frac)


# --- formats -----------------------------------------------------------------------

@dataclass(frozen=True)
class QFormat:
    """Signed W-bit counts of 2^−frac (Qm.f with m + f + 1 = W; frac may exceed W − 1)."""

    name: str
    word: int
    frac: int

    @property
    def lsb(self) -> float:
        return math.ldexp(1.0, -self.frac)

    @property
    def text(self) -> str:
        return f"Q{self.word - 1 - self.frac}.{self.frac}"


@dataclass(frozen=True)
class FixedFormats:
    """Every format of the fixed-point law, the ranges in counts, and how they were derived."""

    word: int
    acc: int
    rounding: str
    y: QFormat            # y and r
    u: QFormat            # u and Δu
    s: QFormat            # S and T
    r: QFormat            # R[1..]
    acc_frac: int
    shift: int            # acc_frac − u.frac
    y_min: int            # counts of the stated ranges (inclusive)
    y_max: int
    r_min: int
    r_max: int
    acc_bound: int        # the largest |u_prev + acc| any accepted input can give (< 2^(acc−1))
    derivation: tuple[str, ...]

    @property
    def word_max(self) -> int:
        return (1 << (self.word - 1)) - 1

    @property
    def signal_max(self) -> int:
        return (1 << (self.word - 2)) - 1

    def as_dict(self) -> dict:
        return {
            "word_length": self.word, "accumulator": self.acc, "rounding": self.rounding, "overflow": "saturate",
            "formats": {f.name: {"q": f.text, "frac_bits": f.frac, "lsb": f.lsb} for f in (self.y, self.u, self.s, self.r)},
            "accumulator_frac_bits": self.acc_frac, "shift": self.shift,
            "y_range_counts": [self.y_min, self.y_max], "r_range_counts": [self.r_min, self.r_max],
            "accumulator_bound": self.acc_bound, "derivation": list(self.derivation),
        }


@dataclass(frozen=True)
class FixedTable:
    """The quantised gain table: counts per row (T_q = Σ S_q), limits and operating point in counts."""

    d: tuple[int, ...]
    T: tuple[int, ...]
    S: tuple[tuple[int, ...], ...]
    R: tuple[tuple[int, ...], ...]   # R[1..] of each row
    u_min: int
    u_max: int
    u0: int
    y0: int


def _max_frac(magnitude: float, limit: int, cap: int = 62) -> int:
    """The largest f <= cap with magnitude · 2^f <= limit (cap when magnitude is 0)."""
    if magnitude == 0.0:
        return cap
    f = math.floor(math.log2(limit / magnitude))
    while f > -cap and magnitude * math.ldexp(1.0, f) > limit:
        f -= 1
    while f < cap and magnitude * math.ldexp(1.0, f + 1) <= limit:
        f += 1
    return min(f, cap)


def _quantise(table: RstTable, fs: int, fr: int) -> tuple[list[list[int]], list[int], list[list[int]]]:
    S = [[to_counts(v, fs) for v in row] for row in table.S]
    T = [sum(row) for row in S]
    R = [[to_counts(v, fr) for v in row[1:]] for row in table.R]
    return S, T, R


def derive_formats(table: RstTable, *, word: int, acc: int, rounding: str, y_range: tuple[float, float],
                   r_range: tuple[float, float], u_min: float, u_max: float) -> FixedFormats:
    """The formats of the fixed-point law for ``table`` (see the module docstring), with the derivation.

    Raises
    ------
    FixedError
        With the setting that cannot work (``codegen.fixed.…``): a word or
        accumulator not offered, a 32-bit accumulator with 32-bit words, a
        range that leaves no fractional bit, or a table whose sum cannot fit.
    """
    if word not in WORDS:
        raise FixedError(f"must be 16 or 32 (got {word})", field="codegen.fixed.word_length")
    if acc not in ACCUMULATORS:
        raise FixedError(f"must be 32 or 64 (got {acc})", field="codegen.fixed.accumulator")
    if acc < 2 * word:
        raise FixedError(f"a {acc}-bit accumulator cannot hold the exact product of two {word}-bit words; "
                         f"use accumulator = {2 * word}", field="codegen.fixed.accumulator")
    if rounding not in ROUNDINGS:
        raise FixedError(f"must be \"nearest-even\" or \"floor\" (got {rounding!r})", field="codegen.fixed.rounding")
    lines: list[str] = []
    sig_max = (1 << (word - 2)) - 1
    coef_max = (1 << (word - 1)) - 1
    y_abs = max(abs(y_range[0]), abs(y_range[1]), abs(r_range[0]), abs(r_range[1]))
    fy = _max_frac(y_abs, sig_max)
    lines.append(f"y, r: |y| <= {y_abs:g} (y_range, r_range) within +-(2^{word - 2} - 1) counts "
                 f"(one guard bit): {fy} fractional bits, lsb {math.ldexp(1.0, -fy):.3g}")
    u_abs = max(abs(u_min), abs(u_max))
    fu = _max_frac(u_abs, sig_max)
    lines.append(f"u, du: |u| <= {u_abs:g} (actuator limits) within +-(2^{word - 2} - 1): {fu} fractional bits, "
                 f"lsb {math.ldexp(1.0, -fu):.3g}")
    s_abs = max(max(abs(v) for row in table.S for v in row), max(abs(sum(row)) for row in table.S))
    fs_max = _max_frac(s_abs, coef_max)
    while fs_max > -62 and max(abs(t) for t in _quantise(table, fs_max, 0)[1]) > coef_max:
        fs_max -= 1  # T_q = sum of the rounded S can exceed the rounded maximum
    r_vals = [abs(v) for row in table.R for v in row[1:]]
    r_abs = max(r_vals) if r_vals else 0.0
    fr_max = _max_frac(r_abs, coef_max)
    lines.append(f"S, T: max |S|, |T| = {s_abs:.6g} within 2^{word - 1} - 1: at most {fs_max} fractional bits; "
                 f"R: max |R| = {r_abs:.6g}: at most {fr_max}")
    F = min(fs_max + fy, fr_max + fu)
    lines.append(f"accumulator: products S y at 2^-{fs_max + fy}, R du at 2^-{fr_max + fu}: "
                 f"aligned at F = {F} fractional bits")
    y_min_c, y_max_c = to_counts(y_range[0], fy), to_counts(y_range[1], fy)
    r_min_c, r_max_c = to_counts(r_range[0], fy), to_counts(r_range[1], fy)
    y_c = max(abs(y_min_c), abs(y_max_c))
    # r is the previous accepted setpoint when an input is rejected, and that is y0 (any y in range)
    # right after a reset: T's term must cover the y range too.
    r_c = max(abs(r_min_c), abs(r_max_c), y_c)
    du_c = 2 * sig_max           # |u - u_prev| of two in-format values
    limit = (1 << (acc - 1)) - 1
    start = F
    while True:
        if F - fu < 0:
            raise FixedError(f"no accumulator format fits: the sums of the table need fewer than {fu} "
                             f"fractional bits (the voltage's); lower the coefficients' range or use "
                             f"accumulator = 64", field="codegen.fixed.accumulator")
        S, T, R = _quantise(table, F - fy, F - fu)
        bound = max(abs(t) * r_c + sum(abs(v) for v in s) * y_c + sum(abs(v) for v in rr) * du_c
                    for t, s, rr in zip(T, S, R)) + sig_max
        if bound <= limit:
            break
        F -= 1
    if F < start:
        lines.append(f"lowered to F = {F}: the worst row sum |T| r + sum |S| y + sum |R| du + |u_prev| "
                     f"must stay below 2^{acc - 1}")
    lines.append(f"worst |u_prev + acc| = {bound} <= 2^{acc - 1} - 1 = {limit} "
                 f"({bound / (limit + 1):.3g} of the range): the sum cannot overflow")
    fs, fr = F - fy, F - fu
    lines.append(f"S, T in Q{word - 1 - fs}.{fs}, R in Q{word - 1 - fr}.{fr}; T_q = sum S_q (exact zero "
                 f"steady-state error); du = acc / 2^{F - fu}, {rounding}")
    return FixedFormats(
        word=word, acc=acc, rounding=rounding, y=QFormat("y", word, fy), u=QFormat("u", word, fu),
        s=QFormat("S", word, fs), r=QFormat("R", word, fr), acc_frac=F, shift=F - fu,
        y_min=y_min_c, y_max=y_max_c, r_min=r_min_c, r_max=r_max_c, acc_bound=bound, derivation=tuple(lines))


def quantise_table(table: RstTable, fmt: FixedFormats, *, u_min: float, u_max: float, u0: float,
                   y0: float) -> FixedTable:
    """The table in counts of ``fmt`` (coefficients rounded to nearest, ties to even; T_q = Σ S_q)."""
    S, T, R = _quantise(table, fmt.s.frac, fmt.r.frac)
    return FixedTable(d=tuple(int(d) for d in table.d), T=tuple(T), S=tuple(tuple(r) for r in S),
                      R=tuple(tuple(r) for r in R), u_min=to_counts(u_min, fmt.u.frac),
                      u_max=to_counts(u_max, fmt.u.frac), u0=to_counts(u0, fmt.u.frac),
                      y0=to_counts(y0, fmt.y.frac))


def signal_ranges(cfg) -> tuple[tuple[float, float], tuple[float, float], str]:
    """(y_range, r_range, how) of ``cfg``: as stated in ``[codegen.fixed]``, else derived.

    Derived: y0 ± 2·|g|·(u_max − u_min) with g = B(1)/A(1), the model's DC
    gain (twice what the whole actuator range moves y: room for overshoot
    and for setpoints the actuator cannot reach, which drive the limits).
    """
    fx, m, a = cfg.fixed, cfg.model, cfg.actuator
    a_sum = sum(m.A)
    if fx.y_range and fx.r_range:
        return tuple(fx.y_range), tuple(fx.r_range), "stated"
    if a_sum == 0.0:
        raise FixedError("the model integrates (A(1) = 0): state y_range and r_range",
                         field="codegen.fixed.y_range")
    reach = 2.0 * abs(sum(m.B) / a_sum) * (a.u_max - a.u_min)
    derived = (m.y0 - reach, m.y0 + reach)
    y = tuple(fx.y_range) if fx.y_range else derived
    r = tuple(fx.r_range) if fx.r_range else derived
    how = "stated" if fx.y_range and fx.r_range else f"derived: y0 -+ 2 |B(1)/A(1)| (u_max - u_min) = {m.y0:g} -+ {reach:.4g}"
    return y, r, how


@dataclass(frozen=True)
class FixedDesign:
    """The fixed-point design of one table: its formats, its quantised table, and how the formats were derived."""

    formats: FixedFormats
    table: FixedTable
    derivation: tuple[str, ...]  # one line each: the signal ranges used, then the steps of derive_formats


def fixed_design(cfg, table: RstTable) -> FixedDesign:
    """The formats, quantised table and derivation lines of ``table`` under ``cfg``'s ``[codegen.fixed]``.

    Parameters
    ----------
    cfg : Config
        Its ``fixed``, ``actuator`` and ``model`` sections are read.
    table : RstTable
        The float design's rows.

    Returns
    -------
    FixedDesign

    Raises
    ------
    FixedError
        When no formats fit (see :func:`derive_formats`, :func:`signal_ranges`).
    """
    fx, a, m = cfg.fixed, cfg.actuator, cfg.model
    y_range, r_range, how = signal_ranges(cfg)
    fmt = derive_formats(table, word=fx.word_length, acc=fx.accumulator, rounding=fx.rounding,
                         y_range=y_range, r_range=r_range, u_min=a.u_min, u_max=a.u_max)
    qt = quantise_table(table, fmt, u_min=a.u_min, u_max=a.u_max, u0=m.u0, y0=m.y0)
    lines = (f"y_range {list(y_range)}, r_range {list(r_range)} ({how})",) + fmt.derivation
    return FixedDesign(fmt, qt, lines)
