"""The MISRA C:2012 deviation record of rendered C: which rule each remaining finding breaks, where, and why it is safe.

The templates are written to comply with every rule cppcheck's MISRA addon
checks; what remains is listed here, decided in Python and rendered through
``templates/misra_deviations.md.j2`` into ``MISRA_DEVIATIONS.md`` beside the
C (``codegen build``). Each location is found in the rendered text itself,
so the record cannot drift from the files it describes, and its content is
deterministic (no dates, variants in build order, locations in line order).
:mod:`verify.static.misra` reads the table back and reports every finding
that is not in it.

A rule's entry in :data:`RULES` holds its rationale and why it is safe as
they read for float variants (``rationale``, ``safe``) and, where a
fixed-point variant adds locations of another kind, as they read for a
record that covers one (``rationale_fixed``, ``safe_fixed``: the record's
template uses them when a variant of the record is fixed point).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["RECORD_NAME", "RULES", "Deviation", "deviations", "unused_macros"]

RECORD_NAME = "MISRA_DEVIATIONS.md"

# Rule -> what the record says about it. Only rules the generated C deviates from on purpose.
RULES = {
    "2.5": {
        "category": "Advisory",
        "title": "A project should not contain unused macro declarations",
        "rationale": (
            "The public header of every variant defines the same interface macros: dimensions, the design's "
            "delay range, the method flags SCHEDULED and TAU_EVERY_SAMPLE, and every status bit. Application "
            "code, and the verifier's interface check (`verify.twin.expected_macros`), read any variant the "
            "same way, e.g. decode `out.status` with `STATUS_DELAY_CLAMPED` although an average-delay "
            "controller never sets it. The library's own translation units need only some of them; the "
            "others are used by the application, which the analysis of the library alone does not see."),
        "safe": (
            "Each is an object-like macro holding one unsigned integer constant, carrying the variant's "
            "prefix (no clash with another variant or the application); unused, it generates no code. "
            "`codegen verify` checks every value against the design."),
        # A fixed-point variant's header adds its formats and two function-like conversion macros.
        "rationale_fixed": (
            "The public header of every variant defines the same interface macros: dimensions, the design's "
            "delay range, the method flags SCHEDULED and TAU_EVERY_SAMPLE, and every status bit; a fixed-point "
            "variant adds its number formats (FRAC_Y, FRAC_U, FRAC_S, FRAC_R, FRAC_ACC: the fractional bits of "
            "y and r, of u and du, of the coefficients S and T, of R and of the accumulator) and two conversion "
            "macros for the application, Y_TO_COUNTS(y) (a measurement in the unit of y to counts) and "
            "U_FROM_COUNTS(c) (a command in counts to the unit of u). Application code, and the verifier's "
            "interface check (`verify.twin.expected_macros`, which checks the formats too), read any variant "
            "the same way, e.g. decode `out.status` with `STATUS_DELAY_CLAMPED` although an average-delay "
            "controller never sets it, or scale its sensor with `FRAC_Y`. The library's own translation units "
            "need only some of them; the others are used by the application, which the analysis of the "
            "library alone does not see. The conversion macros are never used by the library: the fixed-point "
            "controller computes in integers only."),
        "safe_fixed": (
            "Each object-like one holds one unsigned integer constant, carrying the variant's prefix (no clash "
            "with another variant or the application); unused, it generates no code. `codegen verify` checks "
            "every value against the design. Each conversion macro carries the prefix too and is one "
            "parenthesised expression in which its parameter occurs once, parenthesised (Rule 20.7; no double "
            "evaluation), with one constant: the exact hexadecimal floating literal of 2^-FRAC_Y or 2^-FRAC_U. "
            "Unexpanded it generates no code; a macro rather than a function (Directive 4.9) because a function "
            "in the header would put floating-point operations into every translation unit that includes it, "
            "the controller's own. An application that expands Y_TO_COUNTS takes on the conditions its "
            "comment states: the conversion truncates toward zero and is undefined for a value outside the "
            "word (C99 6.3.1.4), so the value is clamped to the stated range and rounded first; and the "
            "expansion casts a composite floating-point expression to an integer type (Rule 10.8), to be "
            "documented with the application's own deviations."),
    },
}


@dataclass(frozen=True, order=True)
class Deviation:
    """One documented location: ``rule`` broken at ``file``:``line`` by ``symbol``."""

    rule: str
    file: str
    line: int
    symbol: str


_COMMENT_OR_STRING = re.compile(r'/\*.*?\*/|//[^\n]*|"(?:\\.|[^"\\\n])*"', re.S)
# Object-like and function-like macros alike (cppcheck's Rule 2.5 check reports both).
_DEFINE = re.compile(r"^[ \t]*#[ \t]*define[ \t]+([A-Za-z_]\w*)", re.M)
_WORD = re.compile(r"[A-Za-z_]\w*")


def _code(text: str) -> str:
    """``text`` with comments and string literals blanked (newlines kept, so line numbers stay)."""
    return _COMMENT_OR_STRING.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), text)


def unused_macros(files: dict[str, str]) -> list[tuple[str, int, str]]:
    """(file, line, name) of each macro of ``files`` (object-like or function-like) that nothing else in them uses.

    ``files`` are the four files of one variant (a macro is used when its
    name occurs in code, outside comments and strings, anywhere but in its
    own ``#define``), as cppcheck's Rule 2.5 check counts it.
    """
    code = {name: _code(text) for name, text in files.items()}
    uses: dict[str, int] = {}
    for text in code.values():
        for word in _WORD.findall(text):
            uses[word] = uses.get(word, 0) + 1
    out = []
    for name, text in code.items():
        for m in _DEFINE.finditer(text):
            if uses.get(m.group(1), 0) <= 1:  # the #define itself is the only occurrence
                out.append((name, text.count("\n", 0, m.start()) + 1, m.group(1)))
    return sorted(out)


def deviations(variants: list[dict[str, str]]) -> list[Deviation]:
    """Every deviation of the rendered ``variants`` (each ``{file name: text}`` of one prefix), in order."""
    out: list[Deviation] = []
    for files in variants:
        out.extend(Deviation("2.5", f, line, sym) for f, line, sym in unused_macros(files))
    return out

