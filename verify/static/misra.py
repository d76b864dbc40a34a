"""MISRA C:2012 of a C folder with cppcheck's MISRA addon, findings checked against the folder's deviation record.

``cppcheck --addon=misra --std=c99`` analyses every ``.c`` of the folder in
one run (so the cross-file rules, 2.5 unused macros and 8.7 linkage, see the
whole folder). Without the rules text (``--rule-texts``, MISRA's copyrighted
headlines) the addon still reports each violation under its rule number
(``misra-c2012-15.5``). cppcheck's own diagnostics (syntax errors, a failed
addon, its bug checks) are findings too, under ``cppcheck:<id>``.

A finding is *documented* when the deviation record beside the C
(``MISRA_DEVIATIONS.md``, written by ``codegen build``, see
:mod:`codegen.emit.deviations`) lists its rule and ``file:line``; a listed
location without a finding is *stale*. The check passes with neither an
undocumented finding nor a stale entry.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

from codegen.emit.deviations import RECORD_NAME

from verify.static import Finding, StaticToolError, ToolResult, find_tool, run, snapshot, tool_version

__all__ = ["MISRA_FLAGS", "read_record", "parse_xml", "run_misra"]

MISRA_FLAGS = ("--addon=misra", "--std=c99")
# Machine-readable output and no progress lines; not part of what is checked.
_OUTPUT_FLAGS = ("--xml", "--quiet")

_ROW = re.compile(r"^\|\s*(\d+\.\d+)\s*\|\s*([^|\s:]+):(\d+)\s*\|", re.M)
_MISRA_ID = re.compile(r"misra-c2012-(\d+\.\d+)\Z")


def read_record(path: Path | str) -> frozenset[tuple[str, str, int]]:
    """The (rule, file, line) locations a deviation record lists (its table rows ``| 2.5 | x.h:47 | ...``).

    Raises
    ------
    StaticToolError
        If the record cannot be read.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise StaticToolError(f"{path}: cannot read the deviation record: {exc}") from None
    return frozenset((rule, file, int(line)) for rule, file, line in _ROW.findall(text))


def parse_xml(text: str) -> list[Finding]:
    """The findings of cppcheck's ``--xml`` (version 2) output, file names as cppcheck gave them.

    Raises
    ------
    StaticToolError
        If the text is not cppcheck's XML.
    """
    start = text.find("<?xml")
    try:
        root = ET.fromstring(text[start:] if start >= 0 else text)
    except ET.ParseError as exc:
        raise StaticToolError(f"cppcheck's XML output cannot be read: {exc}") from None
    errors = root.find("errors")
    if root.tag != "results" or errors is None:
        raise StaticToolError("cppcheck's output has no <results><errors> element")
    out = []
    for e in errors.iter("error"):
        ident = e.get("id", "")
        m = _MISRA_ID.match(ident)
        rule = m.group(1) if m else f"cppcheck:{ident}"
        loc = e.find("location")
        file, line, col = "", 0, 0
        if loc is not None:
            file, line, col = loc.get("file", ""), int(loc.get("line", "0")), int(loc.get("column", "0"))
        out.append(Finding(file=file, line=line, rule=rule, message=e.get("msg", ""), column=col))
    return out


def run_misra(c_dir: Path | str, *, record: Path | str | None = None, rule_texts: Path | str | None = None,
              cppcheck: str = "cppcheck", timeout: float = 600.0) -> ToolResult:
    """Run the MISRA addon on every ``.c`` of ``c_dir``; findings marked against the deviation record.

    Parameters
    ----------
    c_dir : path
        Folder of generated C (its ``.c`` and ``.h`` files are analysed in a private copy).
    record : path, optional
        Deviation record (default ``c_dir/MISRA_DEVIATIONS.md``; none there: no deviations).
    rule_texts : path, optional
        MISRA's rules text for the addon, for messages with the rule headlines.
    cppcheck : str
        The cppcheck executable.
    timeout : float
        Seconds before the run counts as failed.

    Returns
    -------
    ToolResult
        ``tool = "cppcheck-misra"``; rules as MISRA numbers (``"2.5"``).

    Raises
    ------
    verify.targets.arm.ToolNotFoundError
        When cppcheck is not installed.
    StaticToolError
        When cppcheck fails or its output cannot be read.
    """
    exe = find_tool(cppcheck)
    c_dir = Path(c_dir)
    record_path = Path(record) if record is not None else c_dir / RECORD_NAME
    listed = read_record(record_path) if record is not None or record_path.is_file() else frozenset()
    flags = MISRA_FLAGS + ((f"--rule-texts={Path(rule_texts).resolve()}",) if rule_texts is not None else ())
    with snapshot(c_dir) as (work, sources):
        proc = run([exe, *flags, *_OUTPUT_FLAGS, *sources], work, "MISRA addon", timeout)
        if proc.returncode != 0:
            raise StaticToolError(f"cppcheck exited with status {proc.returncode}: {proc.stderr.strip()[-2000:]}")
        raw = parse_xml(proc.stderr)
    findings = []
    for f in raw:
        name = Path(f.file).name if f.file else ""
        documented = (f.rule, name, f.line) in listed
        findings.append(Finding(file=name, line=f.line, rule=f.rule, message=f.message, column=f.column,
                                documented=documented))
    found = {(f.rule, f.file, f.line) for f in findings}
    stale = tuple(f"{rule} {file}:{line}" for rule, file, line in sorted(listed - found))
    return ToolResult(tool="cppcheck-misra", version=tool_version(exe), flags=flags, files=sources,
                      findings=tuple(sorted(set(findings))), stale=stale)
