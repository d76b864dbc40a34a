"""The assurance section of ``codegen verify``: the static checks and the proof of a C folder, together.

One call runs MISRA C:2012 (cppcheck's addon), clang-tidy and gcc -fanalyzer
on the folder, and the Frama-C EVA proof on each variant in it (float or
fixed point: :func:`verify.static.proof.prove` reads which from the
variant's header and proves the claims of that kind), and says
whether everything passed: every finding documented in the deviation record,
every property proved. A tool that is missing, fails or times out is a
failed check with its reason (``--static off`` is the only way to skip).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from verify.static import ToolResult

__all__ = ["AssuranceReport", "assure", "assurance_markdown", "assurance_dict"]


@dataclass
class AssuranceReport:
    """The results of every static tool and proof on one C folder."""

    tools: list[ToolResult] = field(default_factory=list)
    proofs: list = field(default_factory=list)        # verify.static.proof results, one per variant
    failures: list[str] = field(default_factory=list)  # checks that could not run, with the reason
    skipped: str = ""                                  # why nothing ran (--static off)

    @property
    def ok(self) -> bool:
        return bool(self.skipped) or (not self.failures and all(t.passed for t in self.tools)
                                      and all(p.proved for p in self.proofs))


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def assure(c_dir: Path | str, variants: list, *, progress: Callable[[str], None] | None = None) -> AssuranceReport:
    """Run the static checks on ``c_dir`` and the proof on each of ``variants`` (verify.binding.twin.CVariant).

    Never raises for a tool problem: it becomes an entry of ``failures``.
    """
    from verify.static.analyzers import run_clang_tidy, run_gcc_analyzer
    from verify.static.misra import run_misra

    rep = AssuranceReport()
    for name, fn in (("MISRA C:2012 (cppcheck)", run_misra), ("clang-tidy", run_clang_tidy),
                     ("gcc -fanalyzer", run_gcc_analyzer)):
        if progress:
            progress(f"static: {name}")
        try:
            rep.tools.append(fn(c_dir))
        except Exception as exc:  # noqa: BLE001 - a tool failure is a failed check, reported in one line
            rep.failures.append(f"{name}: {_one_line(exc)}")
    try:
        from verify.static.proof import prove
    except ImportError as exc:  # pragma: no cover - the proof module ships with the package
        rep.failures.append(f"proof: {_one_line(exc)}")
        return rep
    for v in variants:
        if progress:
            progress(f"proof: {v.prefix} ({v.method}, {v.numeric_type})")
        try:
            rep.proofs.append(prove(c_dir, prefix=v.prefix))
        except Exception as exc:  # noqa: BLE001
            rep.failures.append(f"proof of {v.prefix}: {_one_line(exc)}")
    return rep


def assurance_markdown(rep: AssuranceReport) -> str:
    """The report's "Assurance" section: tool, version, flags, counts; every undocumented finding; properties."""
    L = ["## Assurance (static rules and proof)", ""]
    if rep.skipped:
        return "\n".join([*L, f"Not run: {rep.skipped}.", ""])
    L.append(f"Result: **{'PASS' if rep.ok else 'FAIL'}**.")
    L.append("")
    L += ["| tool | version | flags | files | findings | documented | undocumented |",
          "| --- | --- | --- | --- | --- | --- | --- |"]
    for t in rep.tools:
        c = t.counts()
        L.append(f"| {t.tool} | {t.version} | `{' '.join(t.flags)}` | {len(t.files)} | {c['findings']} | "
                 f"{c['documented']} | {c['undocumented']} |")
    L.append("")
    for t in rep.tools:
        for f in t.undocumented:
            L.append(f"- UNDOCUMENTED {t.tool}: {f.text()}")
        for s in t.stale:
            L.append(f"- STALE deviation record entry ({t.tool}): {s}")
    if rep.proofs:
        L += ["", "| proof | tool | properties | valid | unknown | invalid | alarms |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
        for p in rep.proofs:
            c = p.counts()
            L.append(f"| {p.prefix} | {p.tool} {p.version} | {c['properties']} | {c['valid']} | {c['unknown']} | "
                     f"{c['invalid']} | {c['alarms']} |")
        for p in rep.proofs:
            for prop in p.not_proved():
                L.append(f"- NOT PROVED {p.prefix}: {prop}")
        L.append("")
        # One line per set of flags: float and fixed-point variants are proved with different ones.
        flag_sets: dict[tuple[str, ...], list[str]] = {}
        for p in rep.proofs:
            flag_sets.setdefault(tuple(p.flags), []).append(p.prefix)
        for flags, prefixes in flag_sets.items():
            which = "" if len(flag_sets) == 1 else f" ({', '.join(prefixes)})"
            L.append(f"Proof flags{which}: `{' '.join(flags)}`.")
    for f in rep.failures:
        L.append(f"- FAILED to run: {f}")
    L.append("")
    return "\n".join(L)


def assurance_dict(rep: AssuranceReport) -> dict:
    """The same for verify_report.json."""
    return {"ok": rep.ok, "skipped": rep.skipped, "failures": list(rep.failures),
            "tools": [t.to_dict() for t in rep.tools], "proofs": [p.to_dict() for p in rep.proofs]}
