"""Target-only code: the preprocessor branches of the generated C, and which target compiles each, asked of each target's own preprocessor.

A branch is the code between one ``#if``/``#ifdef``/``#ifndef``/``#elif``/``#else``
and the next directive of its group. Only branches holding code count (a
branch of ``#pragma`` or ``#error`` lines has nothing to run). A branch is
target-only when some target's preprocessor drops it: then it is exercised
only by a run on a target that compiles it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from verify.binding.cbuild import OPT_FLAGS
from verify.targets.arm import ARM_FPU_FLAGS, ARM_LINUX_CC, ARM_LINUX_FLAGS
from verify.targets.pil.build import BARE_CC
from verify.targets.pil.targets import TARGETS

__all__ = ["Branch", "BranchMap", "TARGET_ORDER", "target_commands", "code_branches", "compiled_lines", "branch_map"]

TARGET_ORDER = ("host", "armv7", *TARGETS)
_DIRECTIVE = re.compile(r"^\s*#\s*(if|ifdef|ifndef|elif|else|endif)\b(.*)$")
_MARKER = re.compile(r'^# (\d+) "([^"]*)"')
_FUNCTION = re.compile(r"^(?:static\s+)?(?:inline\s+)?[A-Za-z_][\w\s\*]*?\b([A-Za-z_]\w*)\s*\([^;]*$")


def target_commands() -> dict[str, tuple[str, ...]]:
    """The compiler and flags each target's C is built with (the preprocessor sees the same defines)."""
    cmds = {"host": (os.environ.get("CC") or "cc", *OPT_FLAGS),
            "armv7": (ARM_LINUX_CC, *ARM_LINUX_FLAGS, *ARM_FPU_FLAGS)}
    for name, t in TARGETS.items():
        cmds[name] = (BARE_CC, *t.cpu_flags, *OPT_FLAGS)
    return cmds


@dataclass(frozen=True)
class Branch:
    """One branch of a conditional group that holds code."""

    file: str
    line: int                    # the directive that opens it
    directive: str               # as written, e.g. "#if defined(__thumb__) && !defined(__thumb2__)"
    code_lines: tuple[int, ...]  # its own lines with code (not its nested groups')
    functions: tuple[str, ...]   # the functions it defines

    @property
    def label(self) -> str:
        what = ", ".join(self.functions) or "code"
        return f"{self.file}:{self.line} {what} ({self.directive})"


def _strip_comments(lines: list[str]) -> list[str]:
    out, in_block = [], False
    for ln in lines:
        s, i, res = ln, 0, []
        while i < len(s):
            if in_block:
                j = s.find("*/", i)
                if j < 0:
                    i = len(s)
                else:
                    in_block, i = False, j + 2
            elif s.startswith("/*", i):
                in_block, i = True, i + 2
            elif s.startswith("//", i):
                break
            else:
                res.append(s[i])
                i += 1
        out.append("".join(res))
    return out


def code_branches(text: str, file: str) -> list[Branch]:
    """Every branch of every conditional group in ``text`` that holds code, in file order."""
    lines = text.splitlines()
    code = _strip_comments(lines)
    stack: list[dict] = []   # open groups: the current branch of each
    done: list[dict] = []
    for n, (raw, ln) in enumerate(zip(lines, code), start=1):
        m = _DIRECTIVE.match(ln)
        if m:
            kind = m.group(1)
            if kind in ("if", "ifdef", "ifndef"):
                stack.append({"line": n, "directive": raw.strip(), "code": [], "funcs": []})
            elif kind in ("elif", "else") and stack:
                done.append(stack.pop())
                stack.append({"line": n, "directive": raw.strip(), "code": [], "funcs": []})
            elif kind == "endif" and stack:
                done.append(stack.pop())
            continue
        if stack and ln.strip() and not ln.lstrip().startswith("#"):
            stack[-1]["code"].append(n)
            f = _FUNCTION.match(ln)
            if f and n < len(lines) and lines[n].startswith("{"):
                stack[-1]["funcs"].append(f.group(1))
    return sorted((Branch(file, b["line"], b["directive"], tuple(b["code"]), tuple(b["funcs"]))
                   for b in done if b["code"]), key=lambda b: b.line)


def compiled_lines(cmd: tuple[str, ...], c_dir: Path, file: str) -> set[int]:
    """The lines of ``file`` that reach the compiler after the target's preprocessor (``cmd -E``)."""
    src = (Path(c_dir) / file).resolve()
    proc = subprocess.run([*cmd, "-E", "-I", str(Path(c_dir).resolve()), str(src)], capture_output=True, text=True,
                          timeout=120)
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[0]} -E {file} failed: {(proc.stderr.strip().splitlines() or ['?'])[-1]}")
    seen, current, line = set(), None, 0
    for out in proc.stdout.splitlines():
        m = _MARKER.match(out)
        if m:
            line, current = int(m.group(1)), Path(m.group(2)).resolve() if m.group(2)[:1] != "<" else None
            continue
        if current == src and out.strip():
            seen.add(line)
        line += 1
    return seen


@dataclass
class BranchMap:
    """Every code branch of a variant's files with the targets that compile it, and the targets not asked."""

    branches: list[tuple[Branch, tuple[str, ...]]] = field(default_factory=list)
    unavailable: dict[str, str] = field(default_factory=dict)   # target -> why its preprocessor did not run

    def target_only(self) -> list[tuple[Branch, tuple[str, ...]]]:
        """The branches some asked targets compile and others drop.

        A branch no C target compiles (the ``extern "C"`` lines under ``__cplusplus``) is not target code.
        """
        asked = [t for t in TARGET_ORDER if t not in self.unavailable]
        return [(b, ts) for b, ts in self.branches if ts and set(ts) != set(asked)]

    def not_exercised(self, ran: set[str]) -> list[tuple[Branch, tuple[str, ...]]]:
        """The target-only branches that no target in ``ran`` compiles."""
        return [(b, ts) for b, ts in self.target_only() if not set(ts) & ran]


def branch_map(c_dir: Path | str, files: tuple[str, ...]) -> BranchMap:
    """Ask every target's preprocessor (the installed ones) which branches of ``files`` it compiles."""
    c_dir = Path(c_dir)
    found = [b for f in files for b in code_branches((c_dir / f).read_text(encoding="utf-8"), f)]
    result = BranchMap()
    compiled: dict[str, dict[str, set[int]]] = {}
    for target, cmd in target_commands().items():
        if shutil.which(cmd[0]) is None:
            result.unavailable[target] = f"{cmd[0]} is not installed"
            continue
        compiled[target] = {f: compiled_lines(cmd, c_dir, f) for f in files}
    for b in found:
        ts = tuple(t for t in TARGET_ORDER if t in compiled and set(b.code_lines) & compiled[t][b.file])
        result.branches.append((b, ts))
    return result
