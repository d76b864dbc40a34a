"""The MISRA C:2012 deviation record of rendered C: which rule each remaining finding breaks, where, and why it is safe.

The templates are written to comply with every rule cppcheck's MISRA addon
checks; what remains is listed here, decided in Python and rendered through
``templates/misra_deviations.md.j2`` into ``MISRA_DEVIATIONS.md`` beside the
C (``codegen build``). Each location is found in the rendered text itself,
so the record cannot drift from the files it describes, and its content is
deterministic (no dates, variants in build order, locations in line order).
:mod:`verify.static.misra` reads the table back and reports every finding
that is not in it.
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
_DEFINE = re.compile(r"^[ \t]*#[ \t]*define[ \t]+([A-Za-z_]\w*)(?![\w(])", re.M)
_WORD = re.compile(r"[A-Za-z_]\w*")


def _code(text: str) -> str:
    """``text`` with comments and string literals blanked (newlines kept, so line numbers stay)."""
    return _COMMENT_OR_STRING.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), text)


def unused_macros(files: dict[str, str]) -> list[tuple[str, int, str]]:
    """(file, line, name) of each object-like macro of ``files`` that no other line of them uses.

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
