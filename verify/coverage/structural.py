"""Structural coverage of the generated C over the vectors a verification ran: statements, branches, MC/DC.

The host stimulus/response runner (``verify/runner/runner.c``, the protocol
of :mod:`verify.targets.arm`) is built twice around ``<prefix>.c`` and
``<prefix>_tables.c`` and every vector is replayed through both, each vector
a separate runner invocation starting from ``<prefix>_init`` and
``<prefix>_reset(u0, y0)``:

1. **statements and branches**: ``gcc --coverage -O0``, the ``.gcda``
   counters of all invocations accumulated, then ``gcovr`` (``python -m
   gcovr --json``) filtered to the two generated files;
2. **MC/DC**: ``clang-19 -fprofile-instr-generate -fcoverage-mapping
   -fcoverage-mcdc -O0``, one ``.profraw`` per invocation, merged with
   ``llvm-profdata-19 merge``, read with ``llvm-cov-19 export`` (the decisions
   and which conditions were shown independent) and ``llvm-cov-19 show
   --show-mcdc`` (the executed test vectors and independence pairs).

Both builds are unoptimised on purpose. Coverage of optimised code is
misleading: at ``-O2`` the compiler merges, if-converts (``cmov``/``maxss``)
or removes branches and spreads one statement over several blocks, so the
counters describe the compiler's control flow rather than the source's. The
instrumented builds are not the shipped object code; they run the same
IEEE-754 operations (no contraction, SSE on x86-64), and their outputs are
compared with each other bit for bit on every vector
(:attr:`StructuralReport.outputs_agree`).

Where the ``.gcda`` files go: GCC records in each object the absolute path
of the object file at compile time and the instrumented program writes
``<that path minus .o>.gcda`` when it exits, so an object compiled in a
temporary folder would write its counters into a folder that is gone, and
two measurements in one build folder would add up. Here each build is
compiled in a folder named by the SHA-256 of its sources, flags and compiler
(compiled under a temporary sibling name, then renamed, so a build folder is
complete or absent), and every measurement redirects the counters with
``GCOV_PREFIX`` / ``GCOV_PREFIX_STRIP`` into a fresh folder of its own,
where the ``.gcno`` notes are copied beside them: no stale ``.gcda`` can
enter a result, and concurrent measurements do not mix.

A missing compiler or tool raises :class:`verify.targets.arm.ToolNotFoundError`
naming the package that provides it; the caller decides whether that skips
or fails the check.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from verify.targets.arm import (RUNNER_SOURCE, ToolNotFoundError, check_generated_c, header_is_buffered,
                                 header_value_size, run_runner)
from verify.targets.expected import first_mismatch
from verify.targets.runner_io import RunnerError, RunnerOutputs, encode_stimulus
from verify.binding.cbuild import STRICT_FLAGS, CBuildError, run_tool

__all__ = [
    "BRANCH_FLAGS",
    "DEFAULT_WORK_DIR",
    "INFEASIBLE",
    "MCDC_FLAGS",
    "NOT_EXERCISED",
    "McdcCondition",
    "McdcDecision",
    "StructuralReport",
    "UncoveredBranch",
    "UncoveredLine",
    "from_sequence",
    "structural_coverage",
]

DEFAULT_WORK_DIR = Path("build") / "structural"
BUILDER_VERSION = 1  # part of the cache key: bump when the recipe changes

# -O0 on purpose (module docstring); -ffp-contract=off as in every build of the generated C.
_BASE_FLAGS = ("-O0", "-std=c99", "-ffp-contract=off")
BRANCH_FLAGS = (*_BASE_FLAGS, "--coverage")
MCDC_FLAGS = (*_BASE_FLAGS, "-fprofile-instr-generate", "-fcoverage-mapping", "-fcoverage-mcdc")

#: Reasons a caller may give for a condition not shown independent (:meth:`StructuralReport.with_reasons`).
INFEASIBLE = "cannot be shown independently"
NOT_EXERCISED = "not exercised by the vectors"

_PACKAGES = {
    "gcc": "gcc", "gcov": "gcc",
    "clang-19": "clang-19", "llvm-profdata-19": "llvm-19", "llvm-cov-19": "llvm-19",
}
_RUNNER_OBJ = "runner-main"  # not a C identifier, so never a generated file's stem


# --- the report -----------------------------------------------------------------

@dataclass(frozen=True)
class UncoveredLine:
    """A line with executable code that no vector executed."""

    file: str
    line: int
    text: str = ""

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}"


@dataclass(frozen=True)
class UncoveredBranch:
    """A branch outcome (gcov's numbering within the line) that no vector took."""

    file: str
    line: int
    branch: int
    text: str = ""

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}"


@dataclass(frozen=True)
class McdcCondition:
    """One condition of a decision; ``shown`` when an independence pair of test vectors was executed.

    ``pair`` is that pair (1-based indices into the decision's ``vectors``),
    ``reason`` what the caller says about a condition not shown (see
    :data:`INFEASIBLE`, :data:`NOT_EXERCISED`); llvm-cov cannot tell the two apart.
    """

    file: str
    line: int
    column: int
    index: int                  # C1, C2, ... as llvm-cov numbers them
    text: str
    shown: bool
    pair: tuple[int, int] | None = None
    reason: str | None = None

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


@dataclass(frozen=True)
class McdcDecision:
    """A decision with two or more conditions, its conditions and the test vectors executed.

    Each entry of ``vectors`` reads like llvm-cov's table, e.g. ``"T F = F"``
    (``-``: not evaluated, short-circuited).
    """

    file: str
    line: int
    column: int
    text: str
    conditions: tuple[McdcCondition, ...]
    vectors: tuple[str, ...] = ()

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"

    @property
    def shown(self) -> int:
        return sum(c.shown for c in self.conditions)


def _pct(covered: int, total: int) -> float | None:
    return 100.0 * covered / total if total else None


@dataclass(frozen=True)
class StructuralReport:
    """Statement, branch and MC/DC coverage of one variant's generated C over a set of vectors.

    Percentages are None when there is nothing to cover (and ``mcdc_*`` all
    None when MC/DC was not measured).
    """

    prefix: str
    numeric_type: str
    files: tuple[str, ...]
    vectors: int
    samples: int
    lines_total: int
    lines_covered: int
    branches_total: int
    branches_covered: int
    uncovered_lines: tuple[UncoveredLine, ...]
    uncovered_branches: tuple[UncoveredBranch, ...]
    decisions: tuple[McdcDecision, ...] | None
    no_code: tuple[str, ...] = ()   # files without executable lines (the tables: data only)
    tools: dict[str, str] = field(default_factory=dict)
    flags: dict[str, tuple[str, ...]] = field(default_factory=dict)
    outputs_agree: bool | None = None
    disagreement: str | None = None
    seconds: float = 0.0

    @property
    def line_pct(self) -> float | None:
        return _pct(self.lines_covered, self.lines_total)

    @property
    def branch_pct(self) -> float | None:
        return _pct(self.branches_covered, self.branches_total)

    @property
    def mcdc_decisions(self) -> int | None:
        """Decisions with more than one condition."""
        return None if self.decisions is None else len(self.decisions)

    @property
    def mcdc_conditions(self) -> int | None:
        return None if self.decisions is None else sum(len(d.conditions) for d in self.decisions)

    @property
    def mcdc_shown(self) -> int | None:
        return None if self.decisions is None else sum(d.shown for d in self.decisions)

    @property
    def mcdc_pct(self) -> float | None:
        return None if self.decisions is None else _pct(self.mcdc_shown, self.mcdc_conditions)

    @property
    def uncovered_conditions(self) -> tuple[McdcCondition, ...]:
        """Conditions not shown independent, in source order."""
        if self.decisions is None:
            return ()
        return tuple(c for d in self.decisions for c in d.conditions if not c.shown)

    def condition(self, where: str, index: int | None = None) -> McdcCondition:
        """The condition at ``"file:line:column"``, or C``index`` of the decision there.

        Raises
        ------
        KeyError
            When there is none.
        """
        for d in self.decisions or ():
            if index is not None and d.where == where and 1 <= index <= len(d.conditions):
                return d.conditions[index - 1]
            for c in d.conditions:
                if index is None and c.where == where:
                    return c
        raise KeyError(f"no MC/DC condition at {where}" + ("" if index is None else f" C{index}"))

    def with_reasons(self, reasons: Mapping[str, str]) -> "StructuralReport":
        """A copy with ``reason`` set on the conditions named by ``"file:line:column"`` keys."""
        if self.decisions is None:
            return self
        decs = tuple(dataclasses.replace(d, conditions=tuple(
            dataclasses.replace(c, reason=reasons.get(c.where, c.reason)) for c in d.conditions))
            for d in self.decisions)
        return dataclasses.replace(self, decisions=decs)

    def format(self) -> str:
        """A Markdown section: the totals, then every uncovered line, branch and condition."""
        def pct(v):
            return "n/a" if v is None else f"{v:.1f} %"

        out = [f"### Structural coverage of {self.prefix} ({self.numeric_type})", "",
               f"{self.vectors} vectors, {self.samples} samples, each vector one runner invocation from reset; "
               f"files {', '.join(self.files)}"
               + (f" ({', '.join(self.no_code)}: data only, no executable line)" if self.no_code else "")
               + ". Unoptimised instrumented builds (coverage of optimised code describes the compiler's "
               "control flow, not the source's):",
               ""]
        for name, flags in self.flags.items():
            out.append(f"- {name}: `{self.tools.get(name, name)}` `{' '.join(flags)}`")
        for name in ("gcov", "gcovr", "llvm-profdata", "llvm-cov"):
            if name in self.tools:
                out.append(f"- {name}: `{self.tools[name]}`")
        if self.outputs_agree is not None:
            out.append("- the two instrumented builds' outputs agree bit for bit on every vector" if self.outputs_agree
                       else f"- **the two instrumented builds' outputs differ**: {self.disagreement}")
        out += ["", "| measure | covered | total | |", "| --- | ---: | ---: | ---: |",
                f"| statements (lines) | {self.lines_covered} | {self.lines_total} | {pct(self.line_pct)} |",
                f"| branches (gcov) | {self.branches_covered} | {self.branches_total} | {pct(self.branch_pct)} |"]
        if self.decisions is not None:
            out.append(f"| MC/DC conditions shown independent ({self.mcdc_decisions} decisions with ≥ 2 "
                       f"conditions) | {self.mcdc_shown} | {self.mcdc_conditions} | {pct(self.mcdc_pct)} |")
        else:
            out.append("| MC/DC | not measured | | |")
        out.append("")
        if self.uncovered_lines:
            out.append("Lines not executed:")
            out += [f"- {u.where} `{u.text}`" for u in self.uncovered_lines]
            out.append("")
        if self.uncovered_branches:
            out.append("Branches not taken:")
            out += [f"- {u.where} branch {u.branch} `{u.text}`" for u in self.uncovered_branches]
            out.append("")
        if self.uncovered_conditions:
            out.append("Conditions not shown independent:")
            for d in self.decisions or ():
                for c in d.conditions:
                    if not c.shown:
                        vec = "; ".join(d.vectors) or "none"
                        out.append(f"- {c.where} C{c.index} `{c.text}` in `{d.text}` (test vectors run: {vec})"
                                   + (f": {c.reason}" if c.reason else ""))
            out.append("")
        if not (self.uncovered_lines or self.uncovered_branches or self.uncovered_conditions):
            out += ["Every line, branch and condition is covered.", ""]
        return "\n".join(out)

    def as_dict(self) -> dict:
        """Plain values (JSON-serialisable): totals, percentages and every uncovered item."""
        d = {
            "prefix": self.prefix, "numeric_type": self.numeric_type, "files": list(self.files),
            "no_code": list(self.no_code),
            "vectors": self.vectors, "samples": self.samples,
            "lines": {"total": self.lines_total, "covered": self.lines_covered, "pct": self.line_pct},
            "branches": {"total": self.branches_total, "covered": self.branches_covered, "pct": self.branch_pct},
            "uncovered_lines": [dataclasses.asdict(u) for u in self.uncovered_lines],
            "uncovered_branches": [dataclasses.asdict(u) for u in self.uncovered_branches],
            "tools": dict(self.tools), "flags": {k: list(v) for k, v in self.flags.items()},
            "outputs_agree": self.outputs_agree, "disagreement": self.disagreement, "seconds": self.seconds,
        }
        if self.decisions is None:
            d["mcdc"] = None
        else:
            d["mcdc"] = {
                "decisions": self.mcdc_decisions, "conditions": self.mcdc_conditions, "shown": self.mcdc_shown,
                "pct": self.mcdc_pct,
                "records": [{"file": x.file, "line": x.line, "column": x.column, "text": x.text,
                             "vectors": list(x.vectors),
                             "conditions": [{**dataclasses.asdict(c), "pair": None if c.pair is None else list(c.pair)}
                                            for c in x.conditions]} for x in self.decisions],
                "uncovered": [{**dataclasses.asdict(c), "pair": None} for c in self.uncovered_conditions],
            }
        return d


# --- vectors --------------------------------------------------------------------

def from_sequence(name: str, u0: float, y0: float, seq: Iterable[Sequence]) -> tuple:
    """A vector ``(name, u0, y0, y, tau, new, r)`` from the suite's form ``(name, u0, y0, [(y, tau, new, r), ...])``."""
    rows = list(seq)
    counts = bool(rows) and all(isinstance(x[0], int) and isinstance(x[3], int) for x in rows)  # fixed point
    conv, dt = (int, np.int64) if counts else (float, np.float64)
    y = np.array([conv(x[0]) for x in rows], dtype=dt)
    tau = np.array([int(x[1]) for x in rows], dtype=np.int64)
    new = np.array([bool(x[2]) for x in rows], dtype=bool)
    r = np.array([conv(x[3]) for x in rows], dtype=dt)
    return (name, u0, y0, y, tau, new, r)


def _stimuli(vectors, real: str, u0: float, y0: float, word: int | None = None) -> list[tuple[str, bytes, int]]:
    out = []
    for i, v in enumerate(vectors):
        if len(v) == 7:
            name, vu0, vy0, y, tau, new, r = v
        elif len(v) == 5:
            name, y, tau, new, r = v
            vu0 = vy0 = None
        else:
            raise ValueError(f"vector {i}: expected (name, u0, y0, y, tau, new, r), got {len(v)} items")
        vu0 = u0 if vu0 is None else vu0
        vy0 = y0 if vy0 is None else vy0
        y = np.asarray(y)
        out.append((str(name), encode_stimulus(y, np.asarray(tau), np.asarray(new), np.asarray(r),
                                               u0=vu0 if real == "fixed" else float(vu0),
                                               y0=vy0 if real == "fixed" else float(vy0), real=real,
                                               word=word), len(y)))
    return out


# --- tools and builds -----------------------------------------------------------

def _find(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pkg = _PACKAGES.get(name) or _PACKAGES.get(re.sub(r"-\d+$", "", name))
        hint = f"; install it with `apt-get install {pkg}`" if pkg else ""
        raise ToolNotFoundError(f"{name} is not installed (not found on PATH){hint}")
    return path


def _version(path: str, what: str) -> str:
    out = run_tool([path, "--version"], f"asking the version of {what}").stdout.strip()
    lines = [s.strip() for s in out.splitlines() if s.strip()]
    # llvm tools print a banner line first; keep the one with the version.
    for s in lines:
        if re.search(r"\d+\.\d+", s):
            return s
    return lines[0] if lines else what


def _gcov_for(gcc_path: str) -> str:
    """The gcov of the same GCC (``gcc-12`` → ``gcov-12``)."""
    p = Path(gcc_path)
    m = re.fullmatch(r"(.*-)?gcc(-\d+(?:\.\d+)*)?", p.name)
    name = f"{(m.group(1) or '') if m else ''}gcov{(m.group(2) or '') if m else ''}"
    cand = p.with_name(name)
    return str(cand) if cand.is_file() else _find(name)


def _build(cc_path: str, cc_id: str, flags: tuple[str, ...], instrumented_link: tuple[str, ...], c_dir: Path,
           prefix: str, real: str, work_dir: Path, tag: str) -> Path:
    """Compile runner + generated C, one object per source, in a content-addressed folder; the folder."""
    files = [c_dir / f"{prefix}{s}" for s in (".h", ".c", "_tables.h", "_tables.c")]
    real_size = header_value_size(c_dir, prefix) if real == "fixed" else 4 if real == "float32" else 8
    defines = (f"-DGPC_PREFIX={prefix}", f'-DGPC_HEADER="{prefix}.h"', f"-DGPC_REAL_SIZE={real_size}",
               f"-DGPC_BUFFERED={int(header_is_buffered(c_dir, prefix))}")
    # The objects record the sources' absolute paths (gcov notes, LLVM coverage mapping): part of the key.
    key = {"builder": BUILDER_VERSION, "tag": tag, "flags": [*flags, *STRICT_FLAGS, *defines], "cc": cc_id,
           "c_dir": str(c_dir),
           "files": {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in [*files, RUNNER_SOURCE]}}
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()
    out = work_dir / f"{prefix}-{real}-{tag}-{digest[:16]}"
    if (out / "runner").is_file():
        return out
    work_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=work_dir))
    try:
        common = (*STRICT_FLAGS, *defines, "-I", str(c_dir))
        # The runner itself is built without instrumentation: only the generated files are measured.
        run_tool([cc_path, *_BASE_FLAGS, *common, "-c", str(RUNNER_SOURCE), "-o", str(tmp / f"{_RUNNER_OBJ}.o")],
                 f"compiling the runner for {prefix} ({tag})")
        objs = [tmp / f"{_RUNNER_OBJ}.o"]
        for src in (files[1], files[3]):
            obj = tmp / f"{src.stem}.o"
            run_tool([cc_path, *flags, *common, "-c", str(src), "-o", str(obj)], f"compiling {src} ({tag})")
            objs.append(obj)
        try:
            run_tool([cc_path, *instrumented_link, *map(str, objs), "-o", str(tmp / "runner")],
                     f"linking the {tag} runner for {prefix}")
        except CBuildError as exc:
            if "clang_rt.profile" in str(exc):
                raise ToolNotFoundError(f"the clang profile run-time is missing ({exc}); install it with "
                                        "`apt-get install libclang-rt-19-dev`") from None
            raise
        try:
            os.rename(tmp, out)
        except OSError:
            if not (out / "runner").is_file():  # lost a race to a complete build: use that one
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _run(binary: Path, stim: bytes, env: dict[str, str], timeout: float) -> RunnerOutputs:
    return run_runner([str(binary)], stim, timeout, env)


def _clean_env() -> dict[str, str]:
    env = dict(os.environ)
    for k in ("GCOV_PREFIX", "GCOV_PREFIX_STRIP", "LLVM_PROFILE_FILE"):
        env.pop(k, None)
    return env


def _source_lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8", errors="replace").splitlines()


# --- statements and branches (gcc + gcovr) --------------------------------------

def _gcov_measure(build: Path, stimuli, gcov: str, c_dir: Path, names: list[str], timeout: float):
    run_dir = Path(tempfile.mkdtemp(prefix="gcda-", dir=build.parent))
    try:
        for gcno in build.glob("*.gcno"):
            shutil.copy2(gcno, run_dir / gcno.name)
        if any(run_dir.glob("*.gcda")):  # a fresh folder: cannot happen, but a result must not include old counts
            raise RunnerError(f"stale .gcda files in {run_dir}")
        env = _clean_env()
        env["GCOV_PREFIX"] = str(run_dir)
        env["GCOV_PREFIX_STRIP"] = str(len(build.parts) - 1)  # /a/b/build/x.gcda -> run_dir/x.gcda
        outs = [_run(build / "runner", stim, env, timeout) for _, stim, _ in stimuli]
        report = run_dir / "gcovr.json"
        cmd = [sys.executable, "-m", "gcovr", "--root", str(c_dir), "--gcov-executable", gcov,
               *[a for n in names for a in ("--filter", re.escape(str(c_dir / n)) + "$")],
               "--json", str(report), str(run_dir)]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=run_dir, stdin=subprocess.DEVNULL)
        if proc.returncode != 0 or not report.is_file():
            raise CBuildError(f"gcovr failed with exit status {proc.returncode}: "
                              f"{(proc.stderr or proc.stdout).strip()[:2000]}")
        data = json.loads(report.read_text())
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
    return outs, data


def _parse_gcovr(data: dict, c_dir: Path, names: list[str]):
    lines: dict[tuple[str, int], int] = {}
    branches: dict[tuple[str, int, int], int] = {}
    for f in data.get("files", []):
        name = Path(f["file"]).name
        for ln in f.get("lines", []):
            if ln.get("gcovr/excluded") or ln.get("gcovr/noncode"):
                continue
            k = (name, int(ln["line_number"]))
            lines[k] = lines.get(k, 0) + int(ln["count"])
            for i, b in enumerate(ln.get("branches", [])):
                if b.get("gcovr/excluded"):
                    continue
                bk = (name, k[1], int(b.get("branchno", i)))
                branches[bk] = branches.get(bk, 0) + int(b["count"])
    if not any(f == names[0] for f, _ in lines):
        raise CBuildError(f"gcovr reported no line of {c_dir / names[0]}: the counters do not belong to these "
                          "sources (check the paths the objects were compiled from)")
    src = {n: _source_lines(c_dir / n) for n in names}

    def text(file, line):
        s = src.get(file, [])
        return s[line - 1].strip() if 0 < line <= len(s) else ""

    order = {n: i for i, n in enumerate(names)}
    ul = tuple(UncoveredLine(f, ln, text(f, ln))
               for (f, ln), c in sorted(lines.items(), key=lambda kv: (order.get(kv[0][0], 99), kv[0][1])) if c == 0)
    ub = tuple(UncoveredBranch(f, ln, b, text(f, ln))
               for (f, ln, b), c in sorted(branches.items(), key=lambda kv: (order.get(kv[0][0], 99), *kv[0][1:]))
               if c == 0)
    no_code = tuple(n for n in names if not any(f == n for f, _ in lines))
    return (len(lines), sum(c > 0 for c in lines.values()), len(branches), sum(c > 0 for c in branches.values()),
            ul, ub, no_code)


# --- MC/DC (clang + llvm-cov) ----------------------------------------------------

_SHOW_DECISION = re.compile(r"MC/DC Decision Region \((\d+):(\d+)\) to \((\d+):(\d+)\)")
_SHOW_CONDITION = re.compile(r"Condition C(\d+) --> \((\d+):(\d+)\)")
_SHOW_VECTOR = re.compile(r"^[\s|]*(\d+) \{\s*(.*?)\s*=\s*([TF])\s*\}")
_SHOW_PAIR = re.compile(r"C(\d+)-Pair: (?:covered: \((\d+),(\d+)\)|(not covered|constant folded|uncoverable))")


def _parse_show(text: str) -> dict[tuple[int, int], dict]:
    """{(line, column) of a decision: {"conditions": {i: (line, col)}, "vectors": [...], "pairs": {i: (a, b)}}}."""
    out: dict[tuple[int, int], dict] = {}
    cur = None
    for raw in text.splitlines():
        m = _SHOW_DECISION.search(raw)
        if m:
            cur = {"conditions": {}, "vectors": [], "pairs": {}}
            out[(int(m[1]), int(m[2]))] = cur
            continue
        if cur is None:
            continue
        m = _SHOW_CONDITION.search(raw)
        if m:
            cur["conditions"][int(m[1])] = (int(m[2]), int(m[3]))
            continue
        m = _SHOW_VECTOR.match(raw)
        if m:
            vals = [v.strip() for v in m[2].split(",")]
            cur["vectors"].append(" ".join(vals) + f" = {m[3]}")
            continue
        m = _SHOW_PAIR.search(raw)
        if m and m[2]:
            cur["pairs"][int(m[1])] = (int(m[2]), int(m[3]))
        if "MC/DC Coverage for Decision" in raw:
            cur = None
    return out


def _extent(src: list[str], ls: int, cs: int, le: int, ce: int) -> str:
    """Source text of a region (llvm columns are 1-based, the end exclusive)."""
    if not (0 < ls <= len(src) and 0 < le <= len(src)):
        return ""
    if ls == le:
        return src[ls - 1][cs - 1:ce - 1]
    parts = [src[ls - 1][cs - 1:], *src[ls:le - 1], src[le - 1][:ce - 1]]
    return " ".join(p.strip() for p in parts)


def _mcdc_measure(build: Path, stimuli, profdata: str, llvm_cov: str, c_dir: Path, names: list[str],
                  timeout: float):
    run_dir = Path(tempfile.mkdtemp(prefix="profraw-", dir=build.parent))
    try:
        env = _clean_env()
        outs = []
        for i, (_, stim, _) in enumerate(stimuli):
            env["LLVM_PROFILE_FILE"] = str(run_dir / f"{i:05d}-%p.profraw")
            outs.append(_run(build / "runner", stim, env, timeout))
        raws = sorted(str(p) for p in run_dir.glob("*.profraw"))
        if len(raws) != len(stimuli):
            raise RunnerError(f"{len(raws)} .profraw files for {len(stimuli)} runner invocations")
        merged = run_dir / "merged.profdata"
        run_tool([profdata, "merge", "-sparse", "-o", str(merged), *raws], "merging the raw profiles")
        sources = [str(c_dir / n) for n in names]
        exported = run_tool([llvm_cov, "export", "-format=text", "-instr-profile", str(merged),
                             str(build / "runner"), *sources], "exporting the MC/DC records").stdout
        data = json.loads(exported)
        shows = {}
        for s in sources:
            shows[Path(s).name] = _parse_show(run_tool(
                [llvm_cov, "show", "--show-mcdc", "-use-color=false", "-instr-profile", str(merged),
                 str(build / "runner"), s], f"showing the MC/DC of {Path(s).name}").stdout)
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
    return outs, data, shows


def _parse_mcdc(data: dict, shows: dict, c_dir: Path, names: list[str]) -> tuple[McdcDecision, ...]:
    decisions = []
    wanted = {str(c_dir / n): n for n in names}
    if str(c_dir / names[0]) not in {f["filename"] for f in data["data"][0]["files"]}:
        raise CBuildError(f"llvm-cov exported no coverage of {c_dir / names[0]}: the profile does not belong to "
                          "these sources (check the paths the objects were compiled from)")
    for f in data["data"][0]["files"]:
        name = wanted.get(f["filename"]) or Path(f["filename"]).name
        if name not in names:
            continue
        src = _source_lines(c_dir / name)
        # MC/DC branch regions (kind 6): [ls, cs, le, ce, true, false, file_id, expanded_file_id, kind]
        cond_regions = {(b[0], b[1]): b for b in f.get("branches", []) if len(b) >= 9 and b[8] == 6}
        show = shows.get(name, {})
        for rec in f.get("mcdc_records", []):
            ls, cs, le, ce = rec[:4]
            covered = rec[-1]
            sh = show.get((ls, cs), {"conditions": {}, "vectors": [], "pairs": {}})
            starts = sh["conditions"]
            if len(starts) != len(covered):  # no usable text: the branch regions inside the decision, in order
                inside = sorted(k for k in cond_regions if (ls, cs) <= k <= (le, ce))
                starts = {i + 1: k for i, k in enumerate(inside[:len(covered)])}
            conds = []
            for i, shown in enumerate(covered, start=1):
                cl, cc = starts.get(i, (ls, cs))
                b = cond_regions.get((cl, cc))
                ctext = _extent(src, *b[:4]) if b is not None else ""
                conds.append(McdcCondition(name, cl, cc, i, ctext.strip(), bool(shown),
                                           sh["pairs"].get(i) if shown else None))
            decisions.append(McdcDecision(name, ls, cs, _extent(src, ls, cs, le, ce).strip(), tuple(conds),
                                          tuple(sh["vectors"])))
    order = {n: i for i, n in enumerate(names)}
    return tuple(sorted(decisions, key=lambda d: (order.get(d.file, 99), d.line, d.column)))


# --- the entry point --------------------------------------------------------------

def structural_coverage(c_dir: Path | str, prefix: str, numeric_type: str | None, vectors, *,
                        u0: float = 0.0, y0: float = 0.0, work_dir: Path | str = DEFAULT_WORK_DIR,
                        mcdc: bool = True, gcc: str = "gcc", clang: str = "clang-19",
                        llvm_profdata: str = "llvm-profdata-19", llvm_cov: str = "llvm-cov-19",
                        timeout: float = 120.0) -> StructuralReport:
    """Statement, branch and MC/DC coverage of ``<prefix>.c`` and ``<prefix>_tables.c`` over ``vectors``.

    Parameters
    ----------
    c_dir : path
        Folder of the generated C (``<prefix>.h``, ``.c``, ``_tables.h``, ``_tables.c``).
    prefix : str
        The variant's prefix.
    numeric_type : {"float32", "float64"} or None
        Checked against the header (None: the header's).
    vectors : sequence
        ``(name, u0, y0, y, tau, new, r)`` per run, arrays or lists as
        :func:`verify.targets.arm.encode_stimulus` takes them; each is one runner
        invocation from ``reset(u0, y0)`` (``u0``/``y0`` None, or a 5-tuple
        ``(name, y, tau, new, r)``: the keyword defaults). The suite's
        ``(name, u0, y0, [(y, tau, new, r), ...])`` form converts with
        :func:`from_sequence`.
    u0, y0 : float
        Reset values for vectors that give none.
    work_dir : path
        Cache of the instrumented builds (content-addressed folders, reused)
        and of each measurement's scratch folder (removed afterwards).
    mcdc : bool
        Also measure MC/DC with clang (False: ``decisions`` is None and no
        LLVM tool is needed).
    gcc, clang, llvm_profdata, llvm_cov : str
        The tools (gcov is the one of ``gcc``; gcovr runs as ``python -m gcovr``).
    timeout : float
        Seconds per runner invocation.

    Returns
    -------
    StructuralReport

    Raises
    ------
    verify.targets.arm.ToolNotFoundError
        A compiler, gcov, gcovr, the clang profile run-time or an LLVM tool is missing.
    verify.binding.cbuild.CBuildError
        A build or gcovr/llvm-cov fails.
    verify.targets.arm.RunnerError
        A runner invocation fails.
    FileNotFoundError, ValueError
        Missing generated files, a bad prefix, a real type mismatch or a malformed vector.

    Examples
    --------
    >>> rep = structural_coverage("generated_c", "clutch_gpc", "float32",
    ...                           [("flat", 0.0, 0.0, [0.0] * 10, [3] * 10, [True] * 10, [0.0] * 10)])  # doctest: +SKIP
    >>> rep.line_pct, rep.branch_pct, rep.mcdc_pct  # doctest: +SKIP
    """
    t0 = time.perf_counter()
    c_dir, real, _ = check_generated_c(c_dir, prefix, numeric_type)
    names = [f"{prefix}.c", f"{prefix}_tables.c"]
    word = 8 * header_value_size(c_dir, prefix) if real == "fixed" else None
    stimuli = _stimuli(vectors, real, u0, y0, word)
    if not stimuli:
        raise ValueError("no vectors to measure coverage on")
    work = Path(work_dir).resolve()

    gcc_path = _find(gcc)
    gcov = _gcov_for(gcc_path)
    if importlib.util.find_spec("gcovr") is None:
        raise ToolNotFoundError("gcovr is not installed; install it with `pip install gcovr` "
                                "(part of the `test` extra)")
    tools = {"gcc": _version(gcc_path, gcc), "gcov": _version(gcov, "gcov")}
    gcovr_v = subprocess.run([sys.executable, "-m", "gcovr", "--version"], capture_output=True, text=True)
    tools["gcovr"] = (gcovr_v.stdout.strip().splitlines() or ["gcovr"])[0]
    flags = {"gcc": BRANCH_FLAGS}
    if mcdc:
        clang_path, pd_path, cov_path = _find(clang), _find(llvm_profdata), _find(llvm_cov)
        tools.update({"clang": _version(clang_path, clang), "llvm-profdata": _version(pd_path, llvm_profdata),
                      "llvm-cov": _version(cov_path, llvm_cov)})
        flags["clang"] = MCDC_FLAGS

    gbuild = _build(gcc_path, tools["gcc"], BRANCH_FLAGS, ("--coverage",), c_dir, prefix, real, work, "gcov")
    gouts, gdata = _gcov_measure(gbuild, stimuli, gcov, c_dir, names, timeout)
    lt, lc, bt, bc, ul, ub, no_code = _parse_gcovr(gdata, c_dir, names)

    decisions = None
    agree, why = None, None
    if mcdc:
        cbuild = _build(clang_path, tools["clang"], MCDC_FLAGS, ("-fprofile-instr-generate",), c_dir, prefix,
                        real, work, "mcdc")
        couts, cdata, shows = _mcdc_measure(cbuild, stimuli, pd_path, cov_path, c_dir, names, timeout)
        decisions = _parse_mcdc(cdata, shows, c_dir, names)
        agree = True
        for (name, _, _), a, b in zip(stimuli, gouts, couts, strict=True):
            msg = first_mismatch(a, b, names=("gcc -O0", "clang -O0"))
            if msg is not None:
                agree, why = False, f"{name}: {msg}"
                break

    return StructuralReport(
        prefix=prefix, numeric_type=real, files=tuple(names), vectors=len(stimuli),
        samples=sum(n for _, _, n in stimuli), lines_total=lt, lines_covered=lc, branches_total=bt,
        branches_covered=bc, uncovered_lines=ul, uncovered_branches=ub, decisions=decisions, no_code=no_code,
        tools=tools,
        flags=flags, outputs_agree=agree, disagreement=why, seconds=time.perf_counter() - t0)
