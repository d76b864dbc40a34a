"""C source as HTML: syntax highlighted by Pygments, one anchored table row per line, with notes that link elsewhere."""

from __future__ import annotations

from html import escape

from pygments.lexers.c_cpp import CLexer
from pygments.token import STANDARD_TYPES

__all__ = ["highlighted_lines", "source_table"]


def _css_class(ttype) -> str:
    # The short class Pygments' HtmlFormatter would give (k, n, c1, ...), walking up to a known parent.
    while ttype not in STANDARD_TYPES:
        ttype = ttype.parent
    return STANDARD_TYPES[ttype]


def highlighted_lines(text: str) -> list[str]:
    """One HTML fragment per source line (token spans closed at each line end)."""
    lines, current = [], []
    for ttype, value in CLexer(stripnl=False, ensurenl=False).get_tokens(text):
        cls = _css_class(ttype)
        parts = value.split("\n")
        for k, part in enumerate(parts):
            if k:
                lines.append("".join(current))
                current = []
            if part:
                current.append(f'<span class="{cls}">{escape(part)}</span>' if cls else escape(part))
    if current or not text.endswith("\n"):
        lines.append("".join(current))
    return lines


def source_table(text: str, notes: dict[int, list[str]], line_class: dict[int, str]) -> str:
    """The ``<table>`` of a source file: line number (an anchor ``L<n>``), the code, the notes.

    ``notes`` holds HTML fragments (already escaped) per 1-based line;
    ``line_class`` a CSS class per line (coverage, a finding).
    """
    rows = []
    for n, code in enumerate(highlighted_lines(text), start=1):
        cls = line_class.get(n, "")
        note = " ".join(notes.get(n, []))
        rows.append(f'<tr id="L{n}"{f" class={chr(34)}{cls}{chr(34)}" if cls else ""}>'
                    f'<td class="ln"><a href="#L{n}">{n}</a></td>'
                    f'<td class="code"><pre>{code or " "}</pre></td><td class="notes">{note}</td></tr>')
    return '<table class="source">\n' + "\n".join(rows) + "\n</table>"
