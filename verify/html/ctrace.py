"""Where things are in the generated C: each table literal's line, the lines that read a coefficient, the step's numbered blocks, the functions."""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["CLiteral", "StepBlock", "TableLayoutError", "table_literals", "coefficient_uses", "step_blocks",
           "function_lines"]

# A C literal of the table: a C99 hex float, a decimal real or an integer count (fixed point).
_LITERAL = re.compile(r"-?(?:0[xX][0-9a-fA-F]*\.?[0-9a-fA-F]*[pP][+-]?\d+|\d+\.\d*(?:[eE][+-]?\d+)?|\d+)[fFuUlL]*")
_NAMED = re.compile(r"^\s*(\S+),\s*/\* (u_min|u_max|u0|y0|T) \*/\s*$")
_ROW = re.compile(r"/\* row (\d+): d = (\d+) \*/")
_SECTION = re.compile(r"\{\s*/\* (S|R\[1\.\.\]) \*/")
# The step reads its row through the pointer `coef` (templates/gpc.c.j2).
_USE = re.compile(r"\bcoef->(t|s|r)\b(?:\[\s*(\w+)\s*\])?")
_SCALAR_USE = re.compile(r"_tables\.(u_min|u_max|u0|y0)\b")
_BLOCK = re.compile(r"^\s*/\* (\d+)\.(?:-(\d+)\.)? (.*?)(?:\*/)?\s*$")
_FUNCTION = re.compile(r"^(?:static\s+)?(?:inline\s+)?[A-Za-z_][\w\s\*]*?\b([A-Za-z_]\w*)\s*\([^;]*$")


class TableLayoutError(ValueError):
    """The tables file does not have the layout the generator writes (edited by hand, or another tool's)."""


@dataclass(frozen=True)
class CLiteral:
    """One value of the gain table as the C defines it: its key, 1-based line, and the literal's text.

    ``key``: ``("u_min",)``, ``("u_max",)``, ``("u0",)``, ``("y0",)``, or
    ``(row, "T", 0)``, ``(row, "S", i)`` (S_i), ``(row, "R", j)`` (R_j, j ≥ 1:
    the C's ``r[j - 1]``).
    """

    key: tuple
    line: int
    text: str


def table_literals(text: str) -> tuple[list[CLiteral], dict[int, int]]:
    """The table's literals in file order, and ``{row: d}`` from the row comments.

    Raises
    ------
    TableLayoutError
        When a literal stands outside a known place of the layout.
    """
    out: list[CLiteral] = []
    rows: dict[int, int] = {}
    row, section, index = None, None, 0
    for n, line in enumerate(text.splitlines(), start=1):
        m = _ROW.search(line)
        if m:
            row, section = int(m.group(1)), None
            rows[row] = int(m.group(2))
            continue
        m = _SECTION.search(line)
        if m:
            section, index = m.group(1)[0], (0 if m.group(1) == "S" else 1)
            continue
        m = _NAMED.match(line)
        if m:
            name = m.group(2)
            if name == "T":
                if row is None:
                    raise TableLayoutError(f"line {n}: a T outside a row")
                out.append(CLiteral((row, "T", 0), n, m.group(1)))
            else:
                out.append(CLiteral((name,), n, m.group(1)))
            continue
        if line.strip().startswith("}"):
            if line.strip().startswith("},") or line.strip() == "}":
                section = None
            continue
        if section is not None and row is not None:
            for lit in _LITERAL.findall(line.split("/*")[0]):
                out.append(CLiteral((row, section, index), n, lit))
                index += 1
    if not rows:
        raise TableLayoutError("no row comments (/* row N: d = D */) found")
    return out, rows


def coefficient_uses(text: str) -> dict[tuple, list[int]]:
    """``{("T"|"S"|"R", index | None): [lines]}`` and ``{(scalar,): [lines]}`` of the lines that read the table.

    ``index`` is the design's (S_i: i; R_j: j, the C's ``r[j - 1]``); ``None``
    where the C indexes with a variable (a loop reads every element).
    """
    uses: dict[tuple, list[int]] = {}
    for n, line in enumerate(text.splitlines(), start=1):
        code = line.split("/*")[0].split("//")[0]
        for field, idx in _USE.findall(code):
            kind = field.upper()
            if idx.isdigit():
                key = (kind, int(idx) + (1 if kind == "R" else 0))
            else:
                key = (kind, None if kind != "T" else 0)
            uses.setdefault(key, []).append(n)
        for name in _SCALAR_USE.findall(code):
            uses.setdefault((name,), []).append(n)
    return uses


@dataclass(frozen=True)
class StepBlock:
    """A numbered block of the step function: the steps it implements, its title and its lines."""

    steps: tuple[int, ...]
    title: str
    first: int
    last: int


def step_blocks(text: str, step_function: str) -> list[StepBlock]:
    """The numbered blocks (``/* 3. ... */``) of ``step_function`` with the lines each spans."""
    lines = text.splitlines()
    start = next((i for i, ln in enumerate(lines) if re.match(rf"^\w.*\b{step_function}\s*\(", ln)), None)
    if start is None:
        return []
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("}")), len(lines) - 1)
    heads = []
    for i in range(start, end):
        m = _BLOCK.match(lines[i])
        if m:
            a = int(m.group(1))
            b = int(m.group(2)) if m.group(2) else a
            heads.append((i, tuple(range(a, b + 1)), m.group(3).strip()))
    blocks = []
    for k, (i, steps, title) in enumerate(heads):
        stop = heads[k + 1][0] - 1 if k + 1 < len(heads) else end - 1
        while stop > i and not lines[stop].strip():
            stop -= 1
        blocks.append(StepBlock(steps, title, i + 1, stop + 1))
    return blocks


def function_lines(text: str) -> dict[str, int]:
    """``{function name: 1-based line of its definition}`` (a line that opens a definition, not a prototype)."""
    lines = text.splitlines()
    out = {}
    for i, ln in enumerate(lines):
        if ln[:1].isspace() or ln.startswith(("#", "/", "*", "}")):
            continue
        m = _FUNCTION.match(ln)
        if m and i + 1 < len(lines) and lines[i + 1].startswith("{"):
            out.setdefault(m.group(1), i + 1)
    return out
