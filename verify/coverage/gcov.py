"""Statement and branch coverage with gcc ``--coverage`` and gcovr: the counters of every runner invocation, parsed per line and branch."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from verify.binding.cbuild import CBuildError
from verify.coverage.instrumented import clean_env, run_instrumented, source_lines
from verify.coverage.structural_report import UncoveredBranch, UncoveredLine
from verify.targets.runner_io import RunnerError

__all__ = ["gcov_measure", "parse_gcovr"]


def gcov_measure(build: Path, stimuli, gcov: str, c_dir: Path, names: list[str], timeout: float):
    run_dir = Path(tempfile.mkdtemp(prefix="gcda-", dir=build.parent))
    try:
        for gcno in build.glob("*.gcno"):
            shutil.copy2(gcno, run_dir / gcno.name)
        if any(run_dir.glob("*.gcda")):  # a fresh folder: cannot happen, but a result must not include old counts
            raise RunnerError(f"stale .gcda files in {run_dir}")
        env = clean_env()
        env["GCOV_PREFIX"] = str(run_dir)
        env["GCOV_PREFIX_STRIP"] = str(len(build.parts) - 1)  # /a/b/build/x.gcda -> run_dir/x.gcda
        outs = [run_instrumented(build / "runner", stim, env, timeout) for _, stim, _ in stimuli]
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


def parse_gcovr(data: dict, c_dir: Path, names: list[str]):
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
    src = {n: source_lines(c_dir / n) for n in names}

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
