"""``codegen verify`` as a library call: every check of the C in a folder against a config, collected in one report.

For each variant in the folder (prefix, delay method, real type read from
the C itself): the interface (header macros) against the config's design;
every scenario in closed loop with the C and the twin compared bit for
bit each sample (:mod:`verify.sil.loop`); the same recorded vectors on ARM
under qemu-user (:mod:`verify.targets.arm`), compared with the twin; the per-step
regression of the C against the design-level GPC and the closed-loop
comparison of float32 against float64 and of float64 against the design
(:mod:`verify.regression.bounds`); and the golden vectors (:mod:`verify.regression.golden`).
The C of the other real type is rendered from the config into the build
folder for those comparisons only; everything that is verified is the C
in the folder.

Everything that executes C on the host runs in a child process, one per
variant (:mod:`verify.binding.isolation`): loading the cffi module, the scenarios
with their regression, the directed and coverage vectors and the golden
replay (:func:`_host_checks`). A crash, an abort or a hang of the C is a
failed verification of that variant (:attr:`VariantResult.fault`, with the
phase, the sample and its inputs); the other variants still run and the
report is still written. The ARM and Cortex-M replays already run the C
in processes of their own (qemu) and stay in the parent, with the
object-code rules and the writing of golden vectors.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from codegen.emit.build import render_files
from codegen.base.config import Config
from codegen.design.methods import design_method

from verify.regression import bounds as rg
from verify.binding.cbuild import DEFAULT_BUILD_ROOT, CBuildError, build_module
from verify.regression.golden import GOLDEN_DIR, GoldenResult, compare_golden, golden_path, golden_text, read_golden
from verify.binding.isolation import Fault, Probe, Timeout, run_isolated
from verify.sil.scenarios import LONG_RUN, Scenario, default_scenarios
from verify.sil.loop import CStepper, LoopRun, make_plant, prepare_links, run_loop, run_sil
from verify.binding.twin import (
    CBinding,
    CVariant,
    Mismatch,
    VerifyError,
    detect_variants,
    interface_problems,
    make_twin,
)

__all__ = ["ARM_MODES", "Timeout", "ScenarioResult", "VariantResult", "VerifyOptions", "VerifyReport", "verify_c_dir"]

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
    closed_loops: list[rg.ClosedLoop] = field(default_factory=list)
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

    @property
    def coverage_ok(self) -> bool:
        return self.coverage is None or (self.coverage.complete and not self.paths_missed)

    @property
    def ok(self) -> bool:
        return (not self.problems and self.fault is None and all(s.ok for s in self.scenarios)
                and (self.golden is None or self.golden.ok) and all(o.ok for o in self.objects)
                and not any(n.startswith("failed") for n in self.objects_notes)
                and self.coverage_ok and all(m is None for _, _, m in self.directed)
                and self.pil_ok and self.structural_ok and all(b["bit_exact"] for b in self.batch))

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


def _arm_tools(mode: str) -> tuple[bool, str]:
    if mode == "off":
        return False, "off (--arm off)"
    from verify.targets import arm

    try:
        arm.find_tool(arm.ARM_LINUX_CC)
        arm.find_tool(arm.QEMU_ARM)
    except arm.ToolNotFoundError as exc:
        if mode == "require":
            raise VerifyError(f"--arm require: {exc}") from None
        return False, f"skipped: {exc}"
    return True, f"{arm.ARM_LINUX_CC} {' '.join(arm.ARM_LINUX_FLAGS + arm.ARM_FPU_FLAGS)}, run under {arm.QEMU_ARM}"


def _one_line(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return " ".join(lines[:2]) + (" ..." if len(lines) > 2 else "")


def _build(c_dir: Path, prefixes: list[str], build_root: Path, what: str):
    try:
        return build_module(c_dir, prefixes=prefixes, build_root=build_root)
    except CBuildError as exc:
        raise VerifyError(f"{what}: {_one_line(exc)}") from None


def _other_type_module(cfg: Config, variant: CVariant, other: str, build_root: Path):
    """The variant's method rendered from the config in the other real type, compiled (cached by content)."""
    prefix = f"{variant.prefix}_{other}"
    files = render_files(cfg, variant.method, prefix, numeric_type=other, analyse=False)
    src = build_root.parent / "verify_src"
    src.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"{prefix}-", dir=src))
    try:
        for name, text in files.items():
            (work / name).write_text(text)
        return _build(work, [prefix], build_root, f"the {other} C rendered from {cfg.source}"), prefix
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _sil_as_loop(run, sc: Scenario, u_scale: float = 1.0) -> LoopRun:
    """A SIL run as a loop (u in volts: ``u_scale`` is a fixed-point variant's 2^−FRAC_U)."""
    return LoopRun(sc.name, run.y, np.asarray(run.states["u_prev"], dtype=np.float64) * u_scale, run.u_applied,
                   np.asarray(sc.r, dtype=np.float64), (run.outputs["status"] & 1) > 0,
                   np.asarray(run.outputs["row"], dtype=np.int64), run.states, run.init_state)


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

    def __post_init__(self) -> None:
        if self.arm not in ARM_MODES:
            raise VerifyError(f"--arm must be one of {', '.join(ARM_MODES)} (got {self.arm!r})")
        if self.long_n < 0:
            raise VerifyError(f"--long must be >= 0 samples (got {self.long_n})")
        if not 0 <= self.batch <= BATCH_MAX:
            raise VerifyError(f"--batch must be in 0..{BATCH_MAX} instances (got {self.batch})")


@dataclass(frozen=True)
class _Run:
    """One verification: the inputs every variant's checks share."""

    cfg: Config
    c_dir: Path
    options: VerifyOptions
    build_root: Path            # resolved
    scenarios: list
    prefixes: tuple[str, ...]
    arm_on: bool
    pil_targets: tuple[str, ...]
    progress: Callable[[str], None] | None


def verify_c_dir(cfg: Config, c_dir: Path | str, options: VerifyOptions = VerifyOptions(), *,
                 progress: Callable[[str], None] | None = None) -> VerifyReport:
    """Verify the generated C in ``c_dir`` against the design of ``cfg``.

    Parameters
    ----------
    cfg : Config
        The design the C must implement; its ``model.source`` selects the
        plant (``"paper"``: the ARX model, else the physical simulator).
    c_dir : path
        Folder of generated C (one or several variants, as ``codegen build
        [--all]`` writes them).
    options : VerifyOptions
        What is checked, and how (default: everything but the static checks).
    progress : callable, optional
        Called with a short line per scenario.

    Returns
    -------
    VerifyReport
        ``.ok`` / ``.exit_status`` (0 when every check passed, else 1). A
        variant whose C crashed, aborted or hung has ``.fault`` set.

    Raises
    ------
    VerifyError
        Bad input: no folder or no generated C in it, C that does not
        compile, an unknown target, missing ARM tools with ``arm="require"``.
    verify.binding.isolation.IsolationError
        The child process could not start (e.g. an unguarded main script).
    """
    t_start = time.perf_counter()
    c_dir = Path(c_dir)
    variants = detect_variants(c_dir, cfg)
    pil_targets, chosen = _chosen_targets(options.targets)
    arm_on, arm_text = _arm_tools(options.arm if "armv7" in chosen else "off")
    plant_kind = "arx" if cfg.model.source == "paper" else "physical"  # verify.sil.loop.make_plant's choice
    run = _Run(cfg, c_dir, options, Path(options.build_root).resolve(),
               default_scenarios(cfg, long_n=options.long_n, only=options.only, scale=options.scale),
               tuple(v.prefix for v in variants), arm_on, pil_targets, progress)
    notes: list[str] = []
    results: list[VariantResult] = []
    for v in variants:
        vr = VariantResult(v, interface_problems(v, cfg))
        results.append(vr)
        notes.extend(f"{v.prefix}: {n}" for n in v.notes)
        if not vr.problems:
            _verify_variant(run, vr)
    assurance = None
    if options.static:
        from verify.static.assurance import assure

        assurance = assure(c_dir, [vr.variant for vr in results], progress=progress)
    return VerifyReport(str(cfg.source), str(c_dir), plant_kind, results, arm_text,
                        time.perf_counter() - t_start, notes, assurance)


def _chosen_targets(targets: tuple[str, ...] | None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(the Cortex-M PIL targets to run, every target chosen); None: all of them."""
    from verify.targets.pil import DEFAULT_TARGETS as _PIL_TARGETS

    chosen = tuple(targets) if targets is not None else ("armv7",) + tuple(_PIL_TARGETS)
    unknown = [t for t in chosen if t not in ("host", "armv7") + tuple(_PIL_TARGETS)]
    if unknown:
        raise VerifyError(f"--target: unknown target(s) {', '.join(unknown)} (known: host, armv7, "
                          f"{', '.join(_PIL_TARGETS)})")
    return tuple(t for t in _PIL_TARGETS if t in chosen), chosen


def _verify_variant(run: _Run, vr: VariantResult) -> None:
    """Every check of one variant whose interface is the design's, into ``vr``."""
    v, o, c_dir, cfg = vr.variant, run.options, run.c_dir, run.cfg
    arm_bin, arm_fail = _cross_build(run, v)
    path = golden_path(cfg.source, v.prefix, Path(o.golden_dir), v.numeric_type)
    task = _HostTask(cfg, c_dir.resolve(), run.prefixes, run.build_root, v, run.scenarios, o.regression,
                     o.coverage, path if o.golden and path.is_file() else None, o.golden and o.update_golden,
                     o.batch, o.long_n, o.only, o.scale)
    out = run_isolated(_host_checks, task, timeout=o.timeout)
    runs, new_golden = _take_host_checks(vr, out, run.scenarios)
    if o.traces:
        vr.traces = runs
    _replay_on_arm(run, vr, runs, arm_bin, arm_fail)
    if o.golden:
        _settle_golden(vr, path, new_golden, o.update_golden)
    vr.cortex_m4, vr.cortex_m4_note = _cortex_m4(c_dir, v, o.arm)
    vr.objects, vr.objects_notes = _object_rules(c_dir, v, o.arm)
    vr.pil, vr.pil_note = _pil(c_dir, v, cfg, runs, o.arm if run.pil_targets else "off", run.pil_targets)
    if o.coverage and vr.fault is None and vr.coverage is not None:
        vr.structural, vr.structural_note = _structural(c_dir, v, cfg, runs, vr.directed_seqs, run.build_root,
                                                        o.arm)


def _cross_build(run: _Run, v: CVariant) -> tuple[Path | None, str]:
    """(the ARM runner of the variant, or None; why it is missing when the build failed)."""
    if not run.arm_on:
        return None, ""
    from verify.targets import arm as armmod

    try:
        return armmod.cross_build(run.c_dir, v.prefix, v.numeric_type, run.build_root.parent / "arm"), ""
    except (CBuildError, ValueError) as exc:
        return None, f"cross build failed: {_one_line(exc)}"


def _replay_on_arm(run: _Run, vr: VariantResult, runs: dict, arm_bin, arm_fail: str) -> None:
    """Each bit-exact scenario's vectors on ARM (when on), and the progress lines."""
    v, progress = vr.variant, run.progress
    reset_args = _reset_args(run.cfg, v) if run.arm_on else (run.cfg.model.u0, run.cfg.model.y0)
    for res in vr.scenarios:
        sil = runs.get(res.scenario)
        if sil is not None and run.arm_on:
            res.arm, res.arm_ok = _arm_check(arm_bin, arm_fail, sil, v, *reset_args)
        if progress:
            if sil is not None:
                progress(f"{v.prefix} {res.scenario}: {sil.n} samples, bit-exact, {res.checked_on}")
            elif res.mismatch is not None:
                progress(f"{v.prefix} {res.scenario}: MISMATCH at sample {res.mismatch.sample}")
    if progress and vr.fault is not None:
        progress(f"{v.prefix}: FAULT: {vr.fault.message()}")


def _settle_golden(vr: VariantResult, path: Path, new_golden, update: bool) -> None:
    """The golden result of the variant: the replay's, or the vectors just written; else why there is none."""
    old = vr.golden
    vr.golden = None
    full = vr.fault is None and all(s.bit_exact for s in vr.scenarios)
    if update:
        if full and vr.ok and new_golden is not None:
            from codegen.base.files import write_text_atomic

            text, result = new_golden
            write_text_atomic(path, text)
            vr.golden_written = str(path)
            old = dataclasses.replace(result, path=str(path))
        else:
            vr.golden_note = "not updated: the variant failed a check"
    if old is not None:
        vr.golden = old
    elif not vr.golden_note and vr.fault is None:
        vr.golden_note = f"no golden vectors ({path.name}); write them with codegen verify --update-golden"


# --- the host checks, in the child process (verify.binding.isolation) ----------------------------------

@dataclass(frozen=True)
class _HostTask:
    """What the child needs for one variant's host checks (picklable)."""

    cfg: Config
    c_dir: Path
    prefixes: tuple[str, ...]      # every variant of the folder: one cffi module for all (cached)
    build_root: Path
    variant: CVariant
    scenarios: list
    regression: bool
    coverage: bool
    golden_file: Path | None       # committed golden vectors to replay
    golden_update: bool            # also make (and replay) the new golden vectors
    batch: int = 0                 # --batch M (verify.sil.batched), with the scenario selection below
    long_n: int = 0
    only: tuple | None = None
    scale: float = 1.0


def _host_checks(probe: Probe, task: _HostTask) -> dict:
    """One variant's checks that execute C on the host; run by :func:`verify.binding.isolation.run_isolated`.

    Sends ``("other_type", text)``, ``("scenario", (ScenarioResult, SilRun or
    None))`` after each SIL run and ``("regression", (name, per_step,
    per_step_other, closed_loops))`` after its regression, so that the
    parent keeps them if a later phase crashes; returns coverage and golden.
    """
    cfg, v = task.cfg, task.variant
    probe.phase("load", f"the cffi module of {task.c_dir}")
    module = _build(task.c_dir, list(task.prefixes), task.build_root, f"{task.c_dir}")
    b = CBinding(module, v.prefix, v.numeric_type)
    probe.attach(b)
    plant = make_plant(cfg)
    twin = make_twin(cfg, v.method, v.numeric_type)
    md = design_method(cfg, v.method, check=False, analyse=False)
    tab = rg.RowTables.of(md)
    ob = None
    if task.regression and v.numeric_type != "fixed":  # fixed point: against the float64 design only
        other = "float64" if v.numeric_type == "float32" else "float32"
        probe.phase("load", f"the {other} C rendered from {Path(cfg.source).name}")
        omod, oprefix = _other_type_module(cfg, v, other, task.build_root)
        ob = CBinding(omod, oprefix, other)
        probe.attach(ob)
        probe.send("other_type", f"{other} C rendered from {Path(cfg.source).name} (prefix {oprefix})")
    u0, y0, a = cfg.model.u0, cfg.model.y0, cfg.actuator
    runs, results = {}, []
    for sc in task.scenarios:
        links = prepare_links(sc)
        probe.phase("scenario", sc.name, sc.n)
        run = run_sil(b, twin, plant, sc, u0=u0, y0=y0, links=links)
        res = ScenarioResult(sc.name, sc.description, sc.n, run.n, run.bit_exact, run.mismatch,
                             run.saturated, run.status_seen, run.seconds)
        results.append(res)
        if not run.bit_exact:
            res.arm = "not run (host mismatch)"
            probe.send("scenario", (res, None))
            continue
        runs[sc.name] = run
        probe.send("scenario", (res, run))
        if task.regression:
            probe.phase("regression", sc.name, 2 * sc.n)
            _regress(cfg, md, tab, sc, plant, run, v, ob, res, links, u0, y0, a)
            probe.send("regression", (sc.name, res.per_step, res.per_step_other, res.closed_loops))
    cov = VariantResult(v, [])
    if task.coverage and results and all(x.bit_exact for x in results):
        _coverage(cov, b, twin, md, cfg, runs, probe)
    out = {"coverage": cov.coverage, "paths_seen": cov.paths_seen, "paths_missed": cov.paths_missed,
           "directed": cov.directed, "directed_seqs": cov.directed_seqs, "golden": None, "new_golden": None}
    if task.golden_file is not None:
        out["golden"] = _replay_golden(probe, b, v, task.golden_file)
    if task.batch:
        out["batch"], out["batch_note"] = _batched(probe, task)
    if task.golden_update and results and all(x.bit_exact for x in results):
        text = golden_text(v, cfg.source, runs)
        work = Path(tempfile.mkdtemp(prefix="golden-", dir=task.build_root))
        try:
            new = work / task.golden_file.name if task.golden_file else work / "golden.csv"
            new.write_text(text)
            out["new_golden"] = (text, _replay_golden(probe, b, v, new))
        finally:
            shutil.rmtree(work, ignore_errors=True)
    return out


def _batched(probe: Probe, task: _HostTask) -> tuple[list, str]:
    """--batch M: every scenario over M network seeds through verify.sil.batched; small summaries for the parent."""
    v = task.variant
    if v.numeric_type == "fixed":
        return [], "not run: fixed point is not batched (the scalar SIL above covers it)"
    from verify.sil.batched import verify_batched

    probe.phase("batch", f"{task.batch} instances per scenario", task.batch)
    t0 = time.perf_counter()
    runs = verify_batched(task.cfg, task.c_dir, v, task.batch, long_n=task.long_n, only=task.only,
                          scale=task.scale, build_root=task.build_root)
    out = [{"scenario": name, "instances": r.instances, "samples": r.samples, "planned": r.n_planned,
            "bit_exact": bool(r.bit_exact), "seconds": r.seconds,
            "mismatch": None if r.mismatch is None else r.mismatch.message()} for name, r in runs.items()]
    total = sum(b["instances"] * b["samples"] for b in out)
    return out, f"{task.batch} instances per scenario, {total:,} instance-samples in {time.perf_counter() - t0:.1f} s"


def _replay_golden(probe: Probe, b, v: CVariant, path: Path) -> GoldenResult:
    _, blocks = read_golden(path)
    probe.phase("golden", path.name, sum(len(c["k"]) for c in blocks.values()), tuple(blocks))
    return compare_golden(b, v, path)


def _take_host_checks(vr: VariantResult, out, scenarios: list) -> tuple[dict, tuple | None]:
    """Fill ``vr`` from the child's partial results, result or fault; (bit-exact runs, new golden or None)."""
    runs: dict = {}
    by_name: dict[str, ScenarioResult] = {}
    for kind, payload in out.parts:
        if kind == "other_type":
            vr.other_type = payload
        elif kind == "scenario":
            res, run = payload
            vr.scenarios.append(res)
            by_name[res.scenario] = res
            if run is not None:
                runs[res.scenario] = run
        elif kind == "regression":
            name, per_step, per_step_other, closed_loops = payload
            res = by_name[name]
            res.per_step, res.per_step_other, res.closed_loops = per_step, per_step_other, closed_loops
    if out.fault is not None:
        _record_fault(vr, out.fault, scenarios)
    r = out.result
    if r is None:
        return runs, None
    vr.coverage, vr.paths_seen, vr.paths_missed = r["coverage"], r["paths_seen"], r["paths_missed"]
    vr.directed = r["directed"]
    vr.directed_seqs = r["directed_seqs"]
    vr.golden = r["golden"]
    vr.batch, vr.batch_note = r.get("batch", []), r.get("batch_note", "")
    return runs, r["new_golden"]


def _record_fault(vr: VariantResult, f: Fault, scenarios: list) -> None:
    """The fault on the variant, and on the scenario or vector it hit (as its first difference)."""
    vr.fault = f
    m = None
    if f.sample is not None:
        m = Mismatch(f.sample, f.inputs, f.numeric_type, (), (), where=f"{f.detail} in {f.prefix}_step at ")
    if f.phase.kind == "scenario":
        sc = next(s for s in scenarios if s.name == f.phase.name)
        res = ScenarioResult(sc.name, sc.description, sc.n, f.sample or 0, False, m, 0, 0, f.seconds)
        res.arm = f"not run (host {f.kind})"
        vr.scenarios.append(res)
    elif f.phase.kind in ("directed", "search") and m is not None:
        vr.directed.append((f.phase.name, f.phase.samples, m))


def _arm_check(binary, fail: str, run, v: CVariant, u0: float, y0: float) -> tuple[str, bool]:
    from verify.targets import arm as armmod

    if binary is None:
        return fail, False
    try:
        got = armmod.run_vectors(binary, run.y_in, run.tau, run.new, run.r_in, u0=u0, y0=y0,
                                 real=v.numeric_type, state=True)
    except (armmod.RunnerError, CBuildError, ValueError) as exc:
        return f"runner failed: {_one_line(exc)}", False
    # The recorded outputs and states are the twin's (packed from it each
    # sample, and equal to the host C's bytes at every sample of this run).
    want = armmod.RunnerOutputs(v.numeric_type, run.outputs["u"], run.outputs["delay"], run.outputs["row"],
                                run.outputs["status"], run.states)
    msg = armmod.first_mismatch(got, want, {"y": run.y_in, "tau": run.tau, "new": run.new, "r": run.r_in},
                                names=("ARM", "twin"))
    if msg is None:
        return f"{run.n} samples bit-exact (outputs and state)", True
    return msg, False


def _regress_fixed(cfg, md, tab, sc, plant, run, v, res: ScenarioResult, links, u0, y0, a) -> None:
    from codegen.design.fixed_formats import fixed_design

    from verify.regression import fixed_bounds as fr

    fd = fixed_design(cfg, md.table)
    fmt, qt = fd.formats, fd.table
    res.per_step = fr.per_step_fixed(tab, fmt, qt, run.states, run.init_state, a.u_min, a.u_max)
    here = {"name": "C fixed", "run": _sil_as_loop(run, sc, fmt.u.lsb),
            "eps": fr.eps_of_fixed_run(tab, fmt, qt, run.states, run.init_state)}
    dc = rg.design_controller(cfg, v.method, md)
    ld = run_loop(dc, plant, sc, u0=u0, y0=y0, real=np.float64, links=links)
    design = {"name": "design", "run": ld, "eps": rg.eps_of_design_run(tab, ld.states, ld.rows)}
    res.closed_loops = [rg.closed_loop(cfg, md, tab, sc, plant.kind, here, design)]


def _regress(cfg, md, tab, sc, plant, run, v, ob, res: ScenarioResult, links, u0, y0, a) -> None:
    if v.numeric_type == "fixed":
        _regress_fixed(cfg, md, tab, sc, plant, run, v, res, links, u0, y0, a)
        return
    res.per_step = rg.per_step(tab, v.numeric_type, run.states, run.init_state, a.u_min, a.u_max)
    here = {"name": f"C {v.numeric_type}", "run": _sil_as_loop(run, sc),
            "eps": rg.eps_of_c_run(tab, v.numeric_type, run.states, run.init_state)}
    if ob is None:
        return
    real = np.float32 if ob.numeric_type == "float32" else np.float64
    lo = run_loop(CStepper(ob), plant, sc, u0=u0, y0=y0, real=real, links=links)
    res.per_step_other = rg.per_step(tab, ob.numeric_type, lo.states, lo.init_state, a.u_min, a.u_max)
    there = {"name": f"C {ob.numeric_type}", "run": lo,
             "eps": rg.eps_of_c_run(tab, ob.numeric_type, lo.states, lo.init_state)}
    dc = rg.design_controller(cfg, v.method, md)
    ld = run_loop(dc, plant, sc, u0=u0, y0=y0, real=np.float64, links=links)
    design = {"name": "design", "run": ld, "eps": rg.eps_of_design_run(tab, ld.states, ld.rows)}
    c32, c64 = (here, there) if v.numeric_type == "float32" else (there, here)
    res.closed_loops = [rg.closed_loop(cfg, md, tab, sc, plant.kind, c32, c64),
                        rg.closed_loop(cfg, md, tab, sc, plant.kind, c64, design)]


def _coverage(vr: VariantResult, b, twin, md, cfg: Config, runs: dict, probe: Probe) -> None:
    """Directed and coverage-guided open-loop vectors on the C and the twin, then table and path coverage."""
    from verify.coverage import tables as cv

    a = cfg.actuator
    recs = [cv.Recorded(name, r.outputs, r.states, r.init_state) for name, r in runs.items()]

    def record(name, u0, y0, seq):
        probe.phase("directed", name, len(seq))
        m, rec = cv.record_open_loop(b, twin, seq, u0, y0, name)
        vr.directed.append((name, len(seq), m))
        vr.directed_seqs.append((name, u0, y0, seq))
        return rec

    def search(name, u0, y0, seq):
        probe.phase("search", name, len(seq))
        m, rec = cv.record_open_loop(b, twin, seq, u0, y0, name)
        if m is not None:  # a disagreement is a failure whether or not the vector adds coverage
            vr.directed.append((name, len(seq), m))
        return rec

    fixed = None
    if vr.variant.numeric_type == "fixed":
        from codegen.design.fixed_formats import fixed_design

        fixed = fixed_design(cfg, md.table)
    scale = abs(cfg.compare.step) or 1e-3
    for name, u0, y0, seq in cv.directed_vectors(twin, cfg.model.u0, cfg.model.y0, scale):
        recs.append(record(name, u0, y0, seq))
    if any(m is not None for _, _, m in vr.directed):
        return
    kept = cv.search_vectors(twin, md.table, vr.variant.numeric_type, a.u_min, a.u_max, cfg.model.y0, scale,
                             recs, search, fixed=fixed)
    # The search's vectors that added coverage join the directed ones (already run and compared).
    for name, u0, y0, seq, rec in kept:
        vr.directed.append((name, len(seq), None))
        vr.directed_seqs.append((name, u0, y0, seq))
        recs.append(rec)
    probe.phase("coverage", "tables and paths", sum(r.outputs.size for r in recs))
    vr.coverage = cv.table_coverage(md.table, vr.variant.numeric_type, a.u_min, a.u_max, recs, fixed)
    vr.paths_seen, vr.paths_missed = cv.status_coverage(
        recs, scheduled=md.scheduled, buffered=md.buffer_delay is not None, u_min=a.u_min, u_max=a.u_max,
        numeric_type=vr.variant.numeric_type, window=cfg.gpc.schedule_window, fixed=fixed)


def _structural(c_dir: Path, v: CVariant, cfg: Config, runs: dict, seqs: list, build_root: Path, arm_mode: str):
    """Statements, branches (gcc, gcovr) and MC/DC (clang-19) of the C over every vector run (verify.coverage.structural).

    The instrumented runners are separate programs, so this runs in the parent. A missing tool skips it
    with ``--arm auto`` on a developer machine and fails under ``CI=true`` or ``--arm require``.
    """
    import os

    from verify.coverage import structural as st
    from verify.targets.arm import ToolNotFoundError

    u0, y0 = cfg.model.u0, cfg.model.y0
    if v.numeric_type == "fixed":  # the runner takes counts: the sensor model converts the directed vectors
        from verify.binding.numeric import codec_of

        codec = codec_of(make_twin(cfg, v.method, "fixed"))
        seqs = [(name, codec.u_arg(a), codec.y_arg(b), [(codec.signal(y), tau, new, codec.signal(r))
                                                          for y, tau, new, r in seq]) for name, a, b, seq in seqs]
        u0, y0 = codec.u_arg(u0), codec.y_arg(y0)
    vecs = [(name, u0, y0, r.y_in, r.tau, r.new, r.r_in) for name, r in runs.items()]
    vecs += [st.from_sequence(name, a, b, seq) for name, a, b, seq in seqs]
    try:
        rep = st.structural_coverage(c_dir, v.prefix, v.numeric_type, vecs, u0=u0, y0=y0,
                                     work_dir=Path(build_root).parent / "structural")
    except ToolNotFoundError as exc:
        if arm_mode == "require" or os.environ.get("CI") == "true":
            return None, f"failed: {_one_line(exc)}"
        return None, f"skipped: {_one_line(exc)}"
    except (CBuildError, ValueError, RuntimeError) as exc:
        return None, f"failed: {_one_line(exc)}"
    return rep, f"{len(vecs)} vectors"


_PIL_SAMPLES = 3000  # per target: one scenario's recorded inputs (the broadest one that ran bit-exact)
_PIL_ORDER = ("prbs", "faults", "saturation", "loss_30", "step_up")


def _pil(c_dir: Path, v: CVariant, cfg: Config, runs: dict, arm_mode: str, targets: tuple[str, ...] = ()):
    """The recorded inputs of one scenario on the four Cortex-M machines under qemu-system-arm (verify.targets.pil)."""
    if arm_mode == "off":
        return None, "off (--arm off)"
    name = next((n for n in _PIL_ORDER if n in runs), next(iter(runs), None))
    if name is None:
        return None, "not run (no bit-exact scenario)"
    from verify.targets import pil
    from verify.targets.arm import ToolNotFoundError

    run = runs[name]
    k = min(_PIL_SAMPLES, run.n)
    vectors = {"y": run.y_in[:k], "tau": run.tau[:k], "new": run.new[:k], "r": run.r_in[:k]}
    ru0, ry0 = _reset_args(cfg, v)
    try:
        rep = pil.pil_report(c_dir, v.prefix, v.numeric_type, targets or pil.DEFAULT_TARGETS, vectors=vectors,
                             twin=make_twin(cfg, v.method, v.numeric_type), u0=ru0, y0=ry0)
    except ToolNotFoundError as exc:
        import os

        if arm_mode == "auto" and os.environ.get("CI") != "true":
            return None, f"skipped: {_one_line(exc)}"
        return None, f"failed: {_one_line(exc)}"
    return rep, f"scenario {name}, {k} samples"


def _reset_args(cfg: Config, v: CVariant) -> tuple:
    """The SIL loop's reset as the C takes it: the config's u0, y0, or their counts for a fixed-point variant."""
    u0, y0 = cfg.model.u0, cfg.model.y0
    if v.numeric_type != "fixed":
        return u0, y0
    from verify.binding.numeric import codec_of

    codec = codec_of(make_twin(cfg, v.method, "fixed"))
    return codec.u_arg(u0), codec.y_arg(y0)


def _object_rules(c_dir: Path, v: CVariant, arm_mode: str) -> tuple[list, list[str]]:
    """verify.coverage.objects on the host, and on the Cortex-M4F when ARM checks are on (required: must run)."""
    from verify.coverage import objects

    reports, notes = [], []
    for target in ("host", "cortex-m4f") + (("cortex-m0plus",) if v.numeric_type == "fixed" else ()):
        if target != "host" and arm_mode == "off":
            notes.append(f"{target}: off (--arm off)")
            continue
        try:
            reports.append(objects.check_objects(c_dir, v.prefix, target))
        except CBuildError as exc:
            missing = "not installed" in str(exc)
            if missing and target != "host" and arm_mode == "auto":
                notes.append(f"{target}: skipped: {_one_line(exc)}")
            else:
                notes.append(f"failed: {target}: {_one_line(exc)}")
    return reports, notes


def _cortex_m4(c_dir: Path, v: CVariant, arm_mode: str) -> tuple[dict | None, str]:
    if arm_mode == "off":
        return None, "off (--arm off)"
    from verify.targets import arm as armmod

    try:
        rep = armmod.cortex_m4_report(c_dir, v.prefix)
    except armmod.ToolNotFoundError as exc:
        return None, f"skipped: {exc}"
    except (CBuildError, armmod.RunnerError, ValueError) as exc:
        return None, f"failed: {_one_line(exc)}"
    t = rep.total
    return {"compiler": rep.compiler, "flags": " ".join(rep.flags), "text": t.text, "rodata": t.rodata,
            "data": t.data, "bss": t.bss, "step_stack_bytes": rep.step_stack, "step_stack_kind": rep.step_stack_kind,
            "step_callees": list(rep.step_callees), "instance_bytes": rep.instance_bytes}, ""
