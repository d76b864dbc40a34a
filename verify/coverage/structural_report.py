"""What structural coverage found: uncovered lines and branches, MC/DC decisions and conditions, one report per variant."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

__all__ = ["INFEASIBLE", "NOT_EXERCISED", "McdcCondition", "McdcDecision", "StructuralReport", "UncoveredBranch",
           "UncoveredLine"]

#: Reasons a caller may give for a condition not shown independent (:meth:`StructuralReport.with_reasons`).
INFEASIBLE = "cannot be shown independently"
NOT_EXERCISED = "not exercised by the vectors"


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
