"""Source lines of a bare-metal image: which lines of a C file have instructions (its DWARF line table) and which of those a traced run executed."""

from __future__ import annotations

import bisect
from pathlib import Path

from elftools.elf.elffile import ELFFile

__all__ = ["line_rows", "lines_run"]


def line_rows(elf: Path | str, file_name: str) -> list[tuple[int, int, bool]]:
    """``(address, line, is_of_file)`` of every row of the image's line table, sorted by address.

    Rows of other files are kept (``is_of_file`` False) so that an address is attributed to the row
    that covers it, not to the nearest row of ``file_name``; an end of sequence is a row of no line (0).
    """
    rows = []
    with open(elf, "rb") as f:
        dwarf = ELFFile(f).get_dwarf_info()
        for cu in dwarf.iter_CUs():
            prog = dwarf.line_program_for_CU(cu)
            if prog is None:
                continue
            names = {}
            entries = prog["file_entry"]
            base = 1 if prog.header["version"] < 5 else 0
            for k, fe in enumerate(entries):
                names[k + base] = fe.name.decode("utf-8", errors="replace")
            for entry in prog.get_entries():
                st = entry.state
                if st is None:
                    continue
                if st.end_sequence:
                    rows.append((st.address, 0, False))
                else:
                    rows.append((st.address, st.line, Path(names.get(st.file, "")).name == file_name))
    rows.sort(key=lambda r: (r[0], not r[2]))
    return rows


def lines_run(elf: Path | str, file_name: str, executed: frozenset[int]) -> tuple[frozenset[int], frozenset[int]]:
    """(the lines of ``file_name`` that have instructions, those of them an executed address belongs to)."""
    rows = line_rows(elf, file_name)
    code = frozenset(line for _, line, own in rows if own and line)
    # Rows at one address share the range up to the next address: an address runs all their lines.
    groups: dict[int, set[int]] = {}
    for addr, line, own in rows:
        groups.setdefault(addr, set())
        if own and line:
            groups[addr].add(line)
    starts = sorted(groups)
    ran: set[int] = set()
    for a in executed:
        k = bisect.bisect_right(starts, a) - 1
        if k >= 0:
            ran |= groups[starts[k]]
    return code, frozenset(ran)
