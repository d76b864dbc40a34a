"""clang-tidy and gcc's static analyzer (-fanalyzer) on a C folder, each a :class:`verify.static.ToolResult`.

Every ``.c`` of the folder is analysed as its own translation unit with the
flags below (at most ``jobs`` analyzer processes at once); a diagnostic in a
header is reported once however many files include it. Compiler warnings
count as findings too: both tools run the front end with the warnings of
:data:`verify.binding.cbuild.STRICT_FLAGS` (less ``-Werror``, so that each warning is
reported rather than stopping the run).

gcc compiles each file twice, at ``-O0`` and at the shipped ``-O2``: the
analyzer sees the operations as written only before optimisation (at -O2 a
dead null dereference is gone before it looks), while the range-based
warnings (``-Warray-bounds``, ``-Waggressive-loop-optimizations``) need the
optimiser's value ranges. gcc 12's analyzer has no out-of-bounds check of
its own; those two warnings and cppcheck's ``arrayIndexOutOfBounds`` (in the
MISRA run) cover constant and loop indices.

The clang-tidy checks: ``bugprone-*``, ``cert-*``, ``clang-analyzer-*``, and
``readability-*`` except three whose advice the generated C declines on
purpose:

- ``readability-identifier-length``: the names are the paper's symbols
  (``u``, ``y``, ``r``, ``acc``) and loop indices; longer names would hide
  the correspondence with the equations the README cites;
- ``readability-magic-numbers``: the numbers are the design (coefficients,
  limits, dimensions), each emitted once as an exact hex-float literal or a
  named macro; naming every literal would only rename the table;
- ``readability-uppercase-literal-suffix``: MISRA C:2012 Rule 7.3 forbids
  only the lower-case ``l`` (it reads as ``1``); ``u`` and ``f`` are
  unambiguous, and the literals keep C99's ``%a`` form.

The remaining readability checks (braces around statements, misleading
indentation, parameter names consistent between declaration and
definition, redundant declarations, const-correct pointer parameters, one
declaration per statement, implicit boolean conversions, parentheses in
mixed arithmetic, function complexity, ...) each match a MISRA rule or the
project's style and pass as they are.
"""

from __future__ import annotations

import json
import re
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from verify.binding.cbuild import OPT_FLAGS, STRICT_FLAGS

from verify.static import Finding, StaticToolError, ToolResult, find_tool, run, snapshot, tool_version

__all__ = ["TIDY_CHECKS", "TIDY_FLAGS", "GCC_ANALYZER_FLAGS", "GCC_OPT_LEVELS", "run_clang_tidy", "run_gcc_analyzer",
           "parse_clang_tidy", "parse_gcc_json"]

# clang-diagnostic-*: the compiler's warnings (the -W flags below), which "-*" would otherwise drop.
TIDY_CHECKS = ("-*", "clang-diagnostic-*", "bugprone-*", "cert-*", "clang-analyzer-*", "readability-*",
               "-readability-identifier-length", "-readability-magic-numbers",
               "-readability-uppercase-literal-suffix")
_WARNINGS = tuple(f for f in STRICT_FLAGS if f != "-Werror")
# The language and float semantics of the build (C99, no contraction) and its warnings.
_COMPILE = ("-std=c99", "-ffp-contract=off", *_WARNINGS)
TIDY_FLAGS = (f"--checks={','.join(TIDY_CHECKS)}", "--header-filter=.*", "--quiet")
# One compile per level; the other flags are those of the build (verify.binding.cbuild.OPT_FLAGS less its -O2).
GCC_OPT_LEVELS = ("-O0", "-O2")
GCC_ANALYZER_FLAGS = (*(f for f in OPT_FLAGS if not f.startswith("-O")), *_WARNINGS, "-fanalyzer")
# Machine-readable diagnostics; not part of what is checked.
_GCC_OUTPUT = ("-fdiagnostics-format=json",)

_TIDY_LINE = re.compile(r"^(?P<file>[^\n:]+):(?P<line>\d+):(?P<col>\d+): (?P<sev>warning|error): "
                        r"(?P<msg>.*?)(?: \[(?P<check>[^\]\s]+)\])?$", re.M)


def _relative(file: str, work: Path) -> str:
    p = Path(file)
    try:
        return p.resolve().relative_to(work.resolve()).as_posix()
    except ValueError:
        return p.as_posix()


def parse_clang_tidy(text: str, work: Path) -> list[Finding]:
    """The warnings and errors of clang-tidy's output (notes belong to them and are dropped)."""
    out = []
    for m in _TIDY_LINE.finditer(text):
        rule = m["check"] or ("clang-diagnostic-error" if m["sev"] == "error" else "clang-diagnostic-warning")
        out.append(Finding(file=_relative(m["file"], work), line=int(m["line"]), rule=rule, message=m["msg"],
                           column=int(m["col"])))
    return out


def parse_gcc_json(text: str, work: Path) -> list[Finding]:
    """The diagnostics of gcc's ``-fdiagnostics-format=json`` (one array per translation unit).

    Raises
    ------
    StaticToolError
        If the text is not gcc's JSON.
    """
    out = []
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            diags = json.loads(line)
        except json.JSONDecodeError:
            raise StaticToolError(f"gcc's diagnostics are not JSON: {line[:200]}") from None
        for d in diags:
            if d.get("kind") == "note":
                continue
            locs = d.get("locations") or [{}]
            caret = locs[0].get("caret", {})
            rule = d.get("option") or d.get("kind", "error")
            out.append(Finding(file=_relative(caret.get("file", ""), work) if caret.get("file") else "",
                               line=int(caret.get("line", 0)), rule=rule, message=d.get("message", ""),
                               column=int(caret.get("column", 0))))
    return out


def _each(items: tuple, jobs: int, fn):
    with ThreadPoolExecutor(max_workers=max(1, min(jobs, len(items)))) as pool:
        return list(pool.map(fn, items))


def run_clang_tidy(c_dir: Path | str, *, clang_tidy: str = "clang-tidy-19", jobs: int = 2,
                   timeout: float = 600.0) -> ToolResult:
    """clang-tidy with :data:`TIDY_CHECKS` on every ``.c`` of ``c_dir``.

    Returns
    -------
    ToolResult
        ``tool = "clang-tidy"``; rules are check names (compiler warnings as ``clang-diagnostic-*``).

    Raises
    ------
    verify.targets.arm.ToolNotFoundError
        When clang-tidy is not installed.
    StaticToolError
        When a run fails without a diagnostic or times out.
    """
    exe = find_tool(clang_tidy)
    flags = (*TIDY_FLAGS, "--", *_COMPILE, "-I.")
    with snapshot(c_dir) as (work, sources):
        def one(src: str) -> list[Finding]:
            proc = run([exe, *TIDY_FLAGS, src, "--", *_COMPILE, f"-I{work}"], work, "clang-tidy", timeout)
            found = parse_clang_tidy(proc.stdout, work)
            if proc.returncode != 0 and not found:
                raise StaticToolError(f"clang-tidy {src} exited with status {proc.returncode}: "
                                      f"{(proc.stderr or proc.stdout).strip()[-2000:]}")
            return found

        findings = sorted({f for fs in _each(sources, jobs, one) for f in fs})
    return ToolResult(tool="clang-tidy", version=tool_version(exe), flags=flags, files=sources,
                      findings=tuple(findings))


def run_gcc_analyzer(c_dir: Path | str, *, gcc: str = "gcc", jobs: int = 2, timeout: float = 600.0) -> ToolResult:
    """``gcc -fanalyzer`` with :data:`GCC_ANALYZER_FLAGS` on every ``.c`` of ``c_dir`` (compiled, not linked).

    Each file is compiled once per level of :data:`GCC_OPT_LEVELS`.

    Returns
    -------
    ToolResult
        ``tool = "gcc-fanalyzer"``; ``flags`` start with the levels; rules are gcc's
        warning options (``-Wanalyzer-null-dereference``).

    Raises
    ------
    verify.targets.arm.ToolNotFoundError
        When gcc is not installed.
    StaticToolError
        When a compile fails without a diagnostic or times out.
    """
    exe = find_tool(gcc)
    with snapshot(c_dir) as (work, sources):
        def one(job: tuple[str, str]) -> list[Finding]:
            level, src = job
            proc = run([exe, level, *GCC_ANALYZER_FLAGS, *_GCC_OUTPUT, f"-I{work}", "-c", src, "-o", "/dev/null"],
                       work, "gcc -fanalyzer", timeout)
            found = parse_gcc_json(proc.stderr, work)
            if proc.returncode != 0 and not found:
                raise StaticToolError(f"gcc {level} -fanalyzer {src} exited with status {proc.returncode}: "
                                      f"{proc.stderr.strip()[-2000:]}")
            return found

        jobs_list = tuple((level, src) for src in sources for level in GCC_OPT_LEVELS)
        findings = sorted({f for fs in _each(jobs_list, jobs, one) for f in fs})
    return ToolResult(tool="gcc-fanalyzer", version=tool_version(exe), flags=(*GCC_OPT_LEVELS, *GCC_ANALYZER_FLAGS),
                      files=sources, findings=tuple(findings))
