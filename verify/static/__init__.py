"""Static assurance of the generated C: MISRA C:2012 (cppcheck's addon), clang-tidy and gcc -fanalyzer.

Each check runs a real analyzer on a snapshot of a C folder and returns a
:class:`ToolResult`: the tool, its version, the flags it ran with, the files
and every finding (rule, file, line, message), findings in the folder's
deviation record marked as documented. One shape for every tool, so that a
report can print an assurance section (tool, version, flags, counts) without
knowing the tool.

Modules: :mod:`.misra` (:func:`~.misra.run_misra`), :mod:`.analyzers`
(:func:`~.analyzers.run_clang_tidy`, :func:`~.analyzers.run_gcc_analyzer`).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

from verify.targets.arm import ToolNotFoundError
from verify.targets.arm import find_tool as _find_tool

__all__ = ["Finding", "ToolResult", "StaticToolError", "ToolNotFoundError", "find_tool", "tool_version",
           "snapshot", "run"]


class StaticToolError(RuntimeError):
    """An analyzer could not analyse the folder (it failed, timed out or answered unreadably)."""


@dataclass(frozen=True, order=True)
class Finding:
    """One diagnostic: ``rule`` (MISRA ``"15.5"``, a clang-tidy check, a gcc option) at ``file``:``line``."""

    file: str
    line: int
    rule: str
    message: str
    column: int = 0
    documented: bool = False  # listed in the folder's deviation record (MISRA only)

    @property
    def location(self) -> str:
        return f"{self.file}:{self.line}"

    def text(self) -> str:
        mark = " (documented deviation)" if self.documented else ""
        return f"{self.file}:{self.line}:{self.column}: [{self.rule}] {self.message}{mark}"

    def to_dict(self) -> dict:
        return {"file": self.file, "line": self.line, "column": self.column, "rule": self.rule,
                "message": self.message, "documented": self.documented}


@dataclass(frozen=True)
class ToolResult:
    """What one analyzer found in one folder.

    ``flags`` are the options it ran with (the files excluded), ``files``
    the analysed files by name, ``stale`` the deviation-record entries
    (``"rule file:line"``) that no finding matched. The check passes when
    every finding is documented and nothing in the record is stale.
    """

    tool: str
    version: str
    flags: tuple[str, ...]
    files: tuple[str, ...]
    findings: tuple[Finding, ...]
    stale: tuple[str, ...] = field(default=())

    @property
    def documented(self) -> tuple[Finding, ...]:
        return tuple(f for f in self.findings if f.documented)

    @property
    def undocumented(self) -> tuple[Finding, ...]:
        return tuple(f for f in self.findings if not f.documented)

    @property
    def passed(self) -> bool:
        return not self.undocumented and not self.stale

    def counts(self) -> dict[str, int]:
        return {"findings": len(self.findings), "documented": len(self.documented),
                "undocumented": len(self.undocumented), "stale": len(self.stale)}

    def summary(self) -> str:
        """One line: tool, version, flags and counts."""
        c = self.counts()
        stale = f", {c['stale']} stale record entries" if c["stale"] else ""
        return (f"{self.tool} ({self.version}; {' '.join(self.flags)}): {len(self.files)} files, "
                f"{c['findings']} findings, {c['documented']} documented, {c['undocumented']} undocumented{stale}")

    def to_dict(self) -> dict:
        return {"tool": self.tool, "version": self.version, "flags": list(self.flags), "files": list(self.files),
                "counts": self.counts(), "passed": self.passed,
                "findings": [f.to_dict() for f in self.findings], "stale": list(self.stale)}


def find_tool(name: str) -> str:
    """The path of ``name`` on PATH; :class:`ToolNotFoundError` (naming the package) when missing."""
    return _find_tool(name)


def run(cmd: Sequence[str], cwd: Path, what: str, timeout: float) -> subprocess.CompletedProcess:
    """Run an analyzer; its exit status is for the caller to judge (analyzers exit 1 on findings)."""
    try:
        return subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        raise StaticToolError(f"{cmd[0]} ({what}) did not finish within {timeout:g} s") from None
    except OSError as exc:
        raise StaticToolError(f"cannot run {cmd[0]!r} ({what}): {exc.strerror or exc}") from None


def tool_version(path: str) -> str:
    """The line of ``path --version`` that names the version (e.g. ``Cppcheck 2.10``)."""
    proc = run([path, "--version"], Path.cwd(), "asking its version", 60)
    lines = [ln.strip() for ln in (proc.stdout or proc.stderr).splitlines() if ln.strip()]
    named = [ln for ln in lines if "version" in ln.lower()]
    return (named or lines or ["unknown"])[0]


@contextmanager
def snapshot(c_dir: Path | str) -> Iterator[tuple[Path, tuple[str, ...]]]:
    """A private copy of the folder's ``.c`` and ``.h`` files: (folder, sorted ``.c`` names).

    The analyzers see one consistent set even if the folder is rewritten
    meanwhile, and cppcheck's dump files never land beside the user's C.
    """
    c_dir = Path(c_dir)
    if not c_dir.is_dir():
        raise StaticToolError(f"{c_dir}: no such folder")
    sources = sorted(p for p in c_dir.iterdir() if p.suffix in (".c", ".h") and p.is_file())
    if not any(p.suffix == ".c" for p in sources):
        raise StaticToolError(f"{c_dir}: no .c files to analyse")
    with tempfile.TemporaryDirectory(prefix="static-") as tmp:
        work = Path(tmp)
        for p in sources:
            shutil.copyfile(p, work / p.name)
        yield work, tuple(p.name for p in sources if p.suffix == ".c")
