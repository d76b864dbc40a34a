"""MC/DC with clang ``-fcoverage-mcdc`` and llvm-cov: the decisions, which conditions were shown independent, the executed test vectors."""

from __future__ import annotations

import json
import re
import shutil
import tempfile
from pathlib import Path

from verify.binding.cbuild import CBuildError, run_tool
from verify.coverage.instrumented import clean_env, run_instrumented, source_lines
from verify.coverage.structural_report import McdcCondition, McdcDecision
from verify.targets.runner_io import RunnerError

__all__ = ["mcdc_measure", "parse_mcdc"]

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


def mcdc_measure(build: Path, stimuli, profdata: str, llvm_cov: str, c_dir: Path, names: list[str],
                  timeout: float):
    run_dir = Path(tempfile.mkdtemp(prefix="profraw-", dir=build.parent))
    try:
        env = clean_env()
        outs = []
        for i, (_, stim, _) in enumerate(stimuli):
            env["LLVM_PROFILE_FILE"] = str(run_dir / f"{i:05d}-%p.profraw")
            outs.append(run_instrumented(build / "runner", stim, env, timeout))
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


def parse_mcdc(data: dict, shows: dict, c_dir: Path, names: list[str]) -> tuple[McdcDecision, ...]:
    decisions = []
    wanted = {str(c_dir / n): n for n in names}
    if str(c_dir / names[0]) not in {f["filename"] for f in data["data"][0]["files"]}:
        raise CBuildError(f"llvm-cov exported no coverage of {c_dir / names[0]}: the profile does not belong to "
                          "these sources (check the paths the objects were compiled from)")
    for f in data["data"][0]["files"]:
        name = wanted.get(f["filename"]) or Path(f["filename"]).name
        if name not in names:
            continue
        src = source_lines(c_dir / name)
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
