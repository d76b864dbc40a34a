"""Traceability: each table value to its design entry and its C lines, each block of the step to its specification and the vectors that run it."""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass

from verify.html.ctrace import CLiteral, coefficient_uses, step_blocks, table_literals
from verify.html.evidence import VariantEvidence

__all__ = ["Coefficient", "Block", "VariantTrace", "trace_variant", "coefficient_id"]

_STATUS_SET = re.compile(r"status \|= (\w+_STATUS_(\w+))")
_MACRO = re.compile(r"#define (\w+)\s+\(?(0x[0-9a-fA-F]+|\d+)u?\)?")


def coefficient_id(prefix: str, row: int, kind: str, index: int) -> str:
    """The anchor of one coefficient, the same on every page (``clutch_gpc-r3-R2``)."""
    return f"{prefix}-r{row}-{kind}{index}"


@dataclass(frozen=True)
class Coefficient:
    """One coefficient of the table: where it comes from, where the C defines it, where the C reads it."""

    anchor: str
    row: int
    d: int
    kind: str               # "T", "S" or "R"
    index: int              # S_i from 0, R_j from 1, T 0
    literal: str
    line: int               # the tables file's line defining it
    stored: float | int     # the value the C should hold (the render context)
    design: float           # the float64 design value
    matches: bool           # the literal is exactly ``stored``
    uses: tuple[int, ...]   # the step file's lines reading it


@dataclass(frozen=True)
class Block:
    """A numbered block of the step function."""

    anchor: str
    steps: tuple[int, ...]
    title: str
    first: int
    last: int
    status_bits: tuple[str, ...]        # the status flags the block sets
    scenarios: tuple[str, ...]          # the scenarios whose outputs show one of them (all, if it sets none)
    uncovered: tuple[int, ...]          # its lines no vector executed (structural coverage)


@dataclass(frozen=True)
class VariantTrace:
    coefficients: tuple[Coefficient, ...]
    scalars: tuple[tuple[str, int, str], ...]   # (name, line, literal) of u_min, u_max, u0, y0
    scalar_uses: dict
    blocks: tuple[Block, ...]
    problems: tuple[str, ...]                   # literals that differ from the design, layout surprises


def _literal_value(text: str, fixed: bool):
    t = text.rstrip("fFuUlL")
    if fixed:
        return int(t)
    return float.fromhex(t) if "x" in t.lower() else float(t)


def _same(a, b, fixed: bool) -> bool:
    if fixed:
        return int(a) == int(b)
    return struct.pack("<d", float(a)) == struct.pack("<d", float(b)) or (math.isnan(a) and math.isnan(b))


def _stored(ctx: dict) -> dict[tuple, float | int]:
    out = {(n,): ctx[n] for n in ("u_min", "u_max", "u0", "y0")}
    for r, row in enumerate(ctx["rows"]):
        out[(r, "T", 0)] = row["t"]
        for i, v in enumerate(x for line in row["s_lines"] for x in line):
            out[(r, "S", i)] = v
        for j, v in enumerate((x for line in row["r_lines"] for x in line), start=1):
            out[(r, "R", j)] = v
    return out


def _design_value(ev: VariantEvidence, row: int, kind: str, index: int) -> float:
    d = ev.rows[row]
    seq = {"T": d.T, "S": d.S, "R": d.R}[kind]
    return float(seq[index]) if index < len(seq) else 0.0


def trace_variant(ev: VariantEvidence) -> VariantTrace:
    """The traceability of one variant, every literal checked against the design it claims."""
    fixed = ev.numeric_type == "fixed"
    literals, row_d = table_literals(ev.texts[ev.files["tables_c"]])
    step = ev.texts[ev.files["c"]]
    uses = coefficient_uses(step)
    stored = _stored(ev.ctx)
    problems = []
    coefs, scalars = [], []
    seen = set()
    for lit in literals:
        seen.add(lit.key)
        if lit.key not in stored:
            problems.append(f"{ev.files['tables_c']}:{lit.line}: a value {lit.text} the design has no place for")
            continue
        value = _literal_value(lit.text, fixed)
        ok = _same(value, stored[lit.key], fixed)
        if not ok:
            problems.append(f"{ev.files['tables_c']}:{lit.line}: {_name(lit)} is {lit.text}, the design stores "
                            f"{stored[lit.key]!r}")
        if len(lit.key) == 1:
            scalars.append((lit.key[0], lit.line, lit.text))
            continue
        row, kind, index = lit.key
        lines = sorted(set(uses.get((kind, index), []) + uses.get((kind, None), [])))
        coefs.append(Coefficient(coefficient_id(ev.prefix, row, kind, index), row, row_d.get(row, -1), kind, index,
                                 lit.text, lit.line, stored[lit.key], _design_value(ev, row, kind, index), ok,
                                 tuple(lines)))
    problems += [f"{ev.files['tables_c']}: no literal for {k}" for k in stored if k not in seen]
    return VariantTrace(tuple(coefs), tuple(scalars), {k: v for k, v in uses.items() if len(k) == 1},
                        _blocks(ev, step), tuple(problems))


def _name(lit: CLiteral) -> str:
    if len(lit.key) == 1:
        return lit.key[0]
    row, kind, index = lit.key
    return f"row {row} {kind}{index if kind != 'T' else ''}"


def _blocks(ev: VariantEvidence, step: str) -> tuple[Block, ...]:
    bits = {m.group(1): int(m.group(2), 0) for m in _MACRO.finditer(ev.texts[ev.files["h"]])}
    lines = step.splitlines()
    st = ev.verify.get("structural") or {}
    uncovered = {int(u["line"]) for u in st.get("uncovered_lines", []) if u.get("file") == ev.files["c"]}
    scenarios = ev.verify.get("scenarios", [])
    out = []
    for b in step_blocks(step, f"{ev.prefix}_step"):
        flags = []
        for ln in lines[b.first - 1:b.last]:
            flags += [m.group(1) for m in _STATUS_SET.finditer(ln)]
        flags = tuple(dict.fromkeys(flags))
        mask = sum(bits.get(f, 0) for f in flags)
        ran = tuple(s["scenario"] for s in scenarios
                    if s.get("ran") and (not flags or int(s.get("status_bits_seen") or 0) & mask))
        out.append(Block(f"{ev.prefix}-step{'-'.join(map(str, b.steps))}", b.steps, b.title, b.first, b.last,
                         tuple(f.split("_STATUS_")[-1] for f in flags), ran,
                         tuple(sorted(n for n in uncovered if b.first <= n <= b.last))))
    return tuple(out)
