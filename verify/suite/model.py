"""What ``codegen verify`` is asked to check (:class:`VerifyOptions`) and what it found: the results per scenario, variant and run."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from verify.binding.cbuild import DEFAULT_BUILD_ROOT
from verify.binding.isolation import Fault, Timeout
from verify.binding.twin import CVariant, Mismatch, VerifyError
from verify.regression import bounds as rg
from verify.regression import closed_loop as crg
from verify.regression.golden import GOLDEN_DIR, GoldenResult
from verify.sil.scenarios import LONG_RUN

__all__ = ["ARM_MODES", "BATCH_MAX", "ScenarioResult", "VariantResult", "VerifyOptions", "VerifyReport", "one_line"]

ARM_MODES = ("auto", "require", "off")
BATCH_MAX = 100_000  # --batch: instances per scenario (codegen.base.limits "verify --batch")


@dataclass
class ScenarioResult:
    """One scenario of one variant."""

    scenario: str
    description: str
    samples: int
    ran: int
    bit_exact: bool
    mismatch: Mismatch | None
    saturated: int
    status_seen: int
    seconds: float
    per_step: rg.PerStep | None = None            # the folder's C against the design
    per_step_other: rg.PerStep | None = None      # the other real type (rendered) against the design
    closed_loops: list[crg.ClosedLoop] = field(default_factory=list)
    arm: str = "not run"
    arm_ok: bool | None = None

    @property
    def ok(self) -> bool:
        return (self.bit_exact and (self.per_step is None or self.per_step.ok)
                and (self.per_step_other is None or self.per_step_other.ok)
                and all(c.ok for c in self.closed_loops) and self.arm_ok is not False)

    @property
    def checked_on(self) -> str:
        return "host+ARM" if self.arm_ok else "host"


@dataclass
class VariantResult:
    variant: CVariant
    problems: list[str]
    scenarios: list[ScenarioResult] = field(default_factory=list)
    golden: GoldenResult | None = None
    golden_note: str = ""
    golden_written: str | None = None
    other_type: str = ""
    cortex_m4: dict | None = None
    cortex_m4_note: str = ""
    objects: list = field(default_factory=list)   # verify.coverage.objects.ObjectReport per target
    objects_notes: list[str] = field(default_factory=list)
    coverage: object = None                        # verify.coverage.tables.TableCoverage
    paths_missed: tuple[str, ...] = ()
    paths_seen: tuple[str, ...] = ()
    directed: list = field(default_factory=list)   # (name, samples, Mismatch or None) of the open-loop vectors
    directed_seqs: list = field(default_factory=list)  # (name, u0, y0, [(y, tau, new, r), ...]) of those vectors
    structural: object = None                      # verify.coverage.structural.StructuralReport
    traces: dict = field(default_factory=dict)     # scenario -> verify.sil.loop.SilRun, kept when asked (--mdf)
    structural_note: str = ""
    pil: object = None                             # verify.targets.pil.PilReport (bare-metal Cortex-M under qemu-system)
    pil_note: str = ""
    fault: Fault | None = None                     # the host C crashed, aborted or hung (verify.binding.isolation)
    batch: list = field(default_factory=list)      # --batch M: one summary dict per scenario (verify.sil.batched)
    batch_note: str = ""
    branches: object = None                        # verify.targets.branches.BranchMap of the variant's files
    branches_ran: tuple[str, ...] = ()             # the targets on which the C's outputs were compared bit for bit
    branches_note: str = ""
    branches_required: bool = False                # --require-all-branches: an unexercised branch fails

    @property
    def target_coverage(self) -> list[tuple[object, str, tuple[int, ...], tuple[int, ...]]]:
        """(branch, target, its lines with instructions there, those the target's run executed) for each
        target-only branch and each Cortex-M target of the run that compiles it (the PIL's instruction trace)."""
        if self.branches is None or self.pil is None:
            return []
        out = []
        for b, ts in self.branches.target_only():
            for t in self.pil.targets:
                if t.target in ts and t.error is None and t.code_lines:
                    code = tuple(n for n in b.code_lines if n in set(t.code_lines))
                    out.append((b, t.target, code, tuple(n for n in code if n in set(t.lines_run))))
        return out

    @property
    def target_gaps(self) -> list[str]:
        """The lines of target-only code that a target compiling it ran without executing."""
        return [f"{b.file}:{n} ({b.label.split(' ', 1)[1]}) not executed on {t}"
                for b, t, code, ran in self.target_coverage for n in code if n not in ran]

    @property
    def unexercised(self) -> list[str]:
        """``"<branch> not exercised (needs <targets>)"`` for each target-only branch no target of the run compiles."""
        if self.branches is None:
            return []
        return [f"{b.label} not exercised (needs {' or '.join(ts)})"
                for b, ts in self.branches.not_exercised(set(self.branches_ran))]

    @property
    def coverage_ok(self) -> bool:
        return self.coverage is None or (self.coverage.complete and not self.paths_missed)

    @property
    def ok(self) -> bool:
        return (not self.problems and self.fault is None and all(s.ok for s in self.scenarios)
                and (self.golden is None or self.golden.ok) and all(o.ok for o in self.objects)
                and not any(n.startswith("failed") for n in self.objects_notes)
                and self.coverage_ok and all(m is None for _, _, m in self.directed)
                and self.pil_ok and self.structural_ok and all(b["bit_exact"] for b in self.batch)
                and not (self.branches_required and (self.unexercised or self.branches_note.startswith("failed")))
                and not self.target_gaps)

    @property
    def structural_ok(self) -> bool:
        """100 % statements, branches and MC/DC conditions over the vectors run (when measured)."""
        if self.structural_note.startswith("failed"):
            return False
        st = self.structural
        return st is None or (st.line_pct == 100.0 and st.branch_pct in (None, 100.0)
                              and st.mcdc_pct in (None, 100.0) and st.disagreement is None)

    @property
    def pil_ok(self) -> bool:
        """Bit-exact on every Cortex-M target, with no writable static data in its objects."""
        if self.pil_note.startswith("failed"):
            return False
        return self.pil is None or (self.pil.ok and all(
            t.sizes is None or (t.sizes.data == 0 and t.sizes.bss == 0) for t in self.pil.targets))


@dataclass
class VerifyReport:
    config: str
    c_dir: str
    plant: str
    variants: list[VariantResult]
    arm: str
    seconds: float
    notes: list[str] = field(default_factory=list)
    assurance: object = None  # verify.static.assurance.AssuranceReport, when the static checks ran

    @property
    def ok(self) -> bool:
        return (bool(self.variants) and all(v.ok for v in self.variants)
                and (self.assurance is None or self.assurance.ok))

    @property
    def exit_status(self) -> int:
        return 0 if self.ok else 1


@dataclass(frozen=True)
class VerifyOptions:
    """What :func:`verify_c_dir` checks, and how (the options of ``codegen verify``).

    Attributes
    ----------
    arm : {"auto", "require", "off"}
        Replay each scenario's vectors on ARM under qemu-user: when the
        tools are installed, always (missing tools are an error), never.
    long_n : int
        Samples of the long run (0: none).
    scale, only
        Shorten the scenarios / keep only some (tests).
    regression, golden : bool
        Run the design regression / the golden-vector replay.
    update_golden : bool
        Write the golden vectors of every fully bit-exact variant into
        ``golden_dir`` (they are then compared as well).
    golden_dir : path
        Folder of the golden vectors.
    coverage : bool
        Run the directed vectors and measure table, coefficient and path
        coverage (:mod:`verify.coverage.tables`); below 100 % fails.
    targets : tuple of str, optional
        Where the C runs besides the host: ``armv7`` (qemu-user) and the
        Cortex-M machines of :data:`verify.targets.pil.DEFAULT_TARGETS`; None: all.
        ``arm`` still says whether missing tools skip (``auto``) or fail.
    build_root : path
        Cache folder of the cffi builds.
    timeout : Timeout, optional
        Time allowed to each phase of the host checks (a scenario, a vector,
        ...) before the C is taken to hang (default
        :data:`verify.binding.isolation.DEFAULT_TIMEOUT`: 60 s + 2 ms per sample).
    static : bool
        Also run the static rules and the proof on the folder
        (:mod:`verify.static.assurance`; ``codegen verify`` does unless
        ``--static off``); a finding not in the deviation record, a property
        not proved or a tool that cannot run fails.
    traces : bool
        Keep every bit-exact SIL run in ``VariantResult.traces`` (for ``--mdf``).
    batch : int
        Also run every scenario over ``batch`` network seeds at once, M instances of the C per call
        against the array twin (:mod:`verify.sil.batched`; float variants); 0: not run.
    require_all_branches : bool
        Fail when a target-only preprocessor branch of the C (:mod:`verify.targets.branches`) is
        compiled by none of the targets the run compared bit for bit (``codegen verify`` sets it with
        ``--require-all-branches`` and under ``CI=true``); otherwise the verdict names it as not exercised.

    Raises
    ------
    VerifyError
        On an unknown ``arm`` mode, a negative ``long_n`` or a ``batch`` outside 0..:data:`BATCH_MAX`.
    """

    arm: str = "auto"
    long_n: int = LONG_RUN
    scale: float = 1.0
    only: tuple[str, ...] | None = None
    regression: bool = True
    golden: bool = True
    update_golden: bool = False
    golden_dir: Path | str = GOLDEN_DIR
    coverage: bool = True
    targets: tuple[str, ...] | None = None
    build_root: Path | str = DEFAULT_BUILD_ROOT
    timeout: Timeout | None = None
    static: bool = False
    traces: bool = False
    batch: int = 0
    require_all_branches: bool = False

    def __post_init__(self) -> None:
        if self.arm not in ARM_MODES:
            raise VerifyError(f"--arm must be one of {', '.join(ARM_MODES)} (got {self.arm!r})")
        if self.long_n < 0:
            raise VerifyError(f"--long must be >= 0 samples (got {self.long_n})")
        if not 0 <= self.batch <= BATCH_MAX:
            raise VerifyError(f"--batch must be in 0..{BATCH_MAX} instances (got {self.batch})")


def one_line(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return " ".join(lines[:2]) + (" ..." if len(lines) > 2 else "")
