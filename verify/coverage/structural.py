"""Structural coverage of the generated C over the vectors a verification ran: statements, branches, MC/DC.

The host stimulus/response runner (``verify/runner/runner.c``, the protocol
of :mod:`verify.targets.runner_io`) is built twice around ``<prefix>.c`` and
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
(:attr:`verify.coverage.structural_report.StructuralReport.outputs_agree`).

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

Modules: :mod:`verify.coverage.instrumented` (tools, builds, invocations),
:mod:`verify.coverage.gcov` (statements and branches),
:mod:`verify.coverage.mcdc` (MC/DC), :mod:`verify.coverage.structural_report`
(the report); this one converts the vectors and runs the measurement.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from verify.coverage.gcov import gcov_measure, parse_gcovr
from verify.coverage.instrumented import (BRANCH_FLAGS, DEFAULT_WORK_DIR, MCDC_FLAGS, build_instrumented,
                                          find_coverage_tool, gcov_for, tool_version)
from verify.coverage.mcdc import mcdc_measure, parse_mcdc
from verify.coverage.structural_report import StructuralReport
from verify.targets.arm import ToolNotFoundError, check_generated_c, header_value_size
from verify.targets.expected import first_mismatch
from verify.targets.runner_io import encode_stimulus

__all__ = ["from_sequence", "structural_coverage"]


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
        :func:`verify.targets.runner_io.encode_stimulus` takes them; each is one runner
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
    verify.targets.runner_io.RunnerError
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
    gcc_path, gcov, tools = _gcc_tools(gcc)
    llvm = _llvm_tools(clang, llvm_profdata, llvm_cov, tools) if mcdc else None
    flags = {"gcc": BRANCH_FLAGS, **({"clang": MCDC_FLAGS} if mcdc else {})}
    gbuild = build_instrumented(gcc_path, tools["gcc"], BRANCH_FLAGS, ("--coverage",), c_dir, prefix, real, work,
                                "gcov")
    gouts, gdata = gcov_measure(gbuild, stimuli, gcov, c_dir, names, timeout)
    lt, lc, bt, bc, ul, ub, no_code = parse_gcovr(gdata, c_dir, names)
    decisions, agree, why = (None, None, None) if llvm is None else _mcdc(llvm, tools, c_dir, prefix, real, work,
                                                                          stimuli, gouts, names, timeout)
    return StructuralReport(
        prefix=prefix, numeric_type=real, files=tuple(names), vectors=len(stimuli),
        samples=sum(n for _, _, n in stimuli), lines_total=lt, lines_covered=lc, branches_total=bt,
        branches_covered=bc, uncovered_lines=ul, uncovered_branches=ub, decisions=decisions, no_code=no_code,
        tools=tools, flags=flags, outputs_agree=agree, disagreement=why, seconds=time.perf_counter() - t0)


def _gcc_tools(gcc: str) -> tuple[str, str, dict[str, str]]:
    """(gcc's path, its gcov, the versions of gcc, gcov and gcovr); ToolNotFoundError when one is missing."""
    gcc_path = find_coverage_tool(gcc)
    gcov = gcov_for(gcc_path)
    if importlib.util.find_spec("gcovr") is None:
        raise ToolNotFoundError("gcovr is not installed; install it with `pip install gcovr` "
                                "(a dependency of clutch-gpc-codegen)")
    tools = {"gcc": tool_version(gcc_path, gcc), "gcov": tool_version(gcov, "gcov")}
    gcovr_v = subprocess.run([sys.executable, "-m", "gcovr", "--version"], capture_output=True, text=True)
    tools["gcovr"] = (gcovr_v.stdout.strip().splitlines() or ["gcovr"])[0]
    return gcc_path, gcov, tools


def _llvm_tools(clang: str, llvm_profdata: str, llvm_cov: str, tools: dict[str, str]) -> tuple[str, str, str]:
    """The paths of clang, llvm-profdata and llvm-cov; their versions go into ``tools``."""
    clang_path, pd_path, cov_path = (find_coverage_tool(clang), find_coverage_tool(llvm_profdata),
                                     find_coverage_tool(llvm_cov))
    tools.update({"clang": tool_version(clang_path, clang), "llvm-profdata": tool_version(pd_path, llvm_profdata),
                  "llvm-cov": tool_version(cov_path, llvm_cov)})
    return clang_path, pd_path, cov_path


def _mcdc(llvm: tuple[str, str, str], tools: dict[str, str], c_dir: Path, prefix: str, real: str, work: Path,
          stimuli, gouts, names: list[str], timeout: float):
    """(the MC/DC decisions, whether clang's outputs equal gcc's on every vector, the first difference or None)."""
    clang_path, pd_path, cov_path = llvm
    cbuild = build_instrumented(clang_path, tools["clang"], MCDC_FLAGS, ("-fprofile-instr-generate",), c_dir, prefix,
                                real, work, "mcdc")
    couts, cdata, shows = mcdc_measure(cbuild, stimuli, pd_path, cov_path, c_dir, names, timeout)
    decisions = parse_mcdc(cdata, shows, c_dir, names)
    for (name, _, _), a, b in zip(stimuli, gouts, couts, strict=True):
        msg = first_mismatch(a, b, names=("gcc -O0", "clang -O0"))
        if msg is not None:
            return decisions, False, f"{name}: {msg}"
    return decisions, True, None
