"""``codegen verify`` as a library call: :func:`verify_c_dir` runs every check of every variant in a folder into one report."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from codegen.base.config import Config

from verify.binding.cbuild import CBuildError
from verify.binding.isolation import Fault, run_isolated
from verify.binding.twin import CVariant, Mismatch, detect_variants, interface_problems
from verify.regression.golden import golden_path
from verify.sil.scenarios import default_scenarios
from verify.suite.host import HostTask, host_checks
from verify.suite.model import ScenarioResult, VariantResult, VerifyOptions, VerifyReport, one_line
from verify.suite.target_checks import (arm_check, arm_tools, chosen_targets, compared_targets, cortex_m4_figures,
                                        object_rules, pil_check, reset_args, structural_check, target_branches)

__all__ = ["verify_c_dir"]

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
    chosen: tuple[str, ...] = ()   # every target of --target (or all)
    arm_text: str = ""             # the ARMv7 line: what ran, or why it did not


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
    pil_targets, chosen = chosen_targets(options.targets)
    arm_on, arm_text = arm_tools(options.arm, chosen)
    plant_kind = "arx" if cfg.model.source == "paper" else "physical"  # verify.sil.loop.make_plant's choice
    run = _Run(cfg, c_dir, options, Path(options.build_root).resolve(),
               default_scenarios(cfg, long_n=options.long_n, only=options.only, scale=options.scale),
               tuple(v.prefix for v in variants), arm_on, pil_targets, progress, chosen, arm_text)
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


def _verify_variant(run: _Run, vr: VariantResult) -> None:
    """Every check of one variant whose interface is the design's, into ``vr``."""
    v, o, c_dir, cfg = vr.variant, run.options, run.c_dir, run.cfg
    arm_bin, arm_fail = _cross_build(run, v)
    path = golden_path(cfg.source, v.prefix, Path(o.golden_dir), v.numeric_type)
    task = HostTask(cfg, c_dir.resolve(), run.prefixes, run.build_root, v, run.scenarios, o.regression,
                     o.coverage, path if o.golden and path.is_file() else None, o.golden and o.update_golden,
                     o.batch, o.long_n, o.only, o.scale)
    out = run_isolated(host_checks, task, timeout=o.timeout)
    runs, new_golden = _take_host_checks(vr, out, run.scenarios)
    if o.traces:
        vr.traces = runs
    _replay_on_arm(run, vr, runs, arm_bin, arm_fail)
    if o.golden:
        _settle_golden(vr, path, new_golden, o.update_golden)
    vr.cortex_m4, vr.cortex_m4_note = cortex_m4_figures(c_dir, v, o.arm)
    vr.objects, vr.objects_notes = object_rules(c_dir, v, o.arm)
    if run.pil_targets:
        vr.pil, vr.pil_note = pil_check(c_dir, v, cfg, runs, o.arm, run.pil_targets)
    else:
        vr.pil, vr.pil_note = None, f"not run (--target {','.join(run.chosen)}: no Cortex-M target)"
    if o.coverage and vr.fault is None and vr.coverage is not None:
        vr.structural, vr.structural_note = structural_check(c_dir, v, cfg, runs, vr.directed_seqs, run.build_root,
                                                        o.arm)
    vr.branches, vr.branches_note = target_branches(c_dir, v)
    vr.branches_ran = compared_targets(vr)
    vr.branches_required = o.require_all_branches


def _cross_build(run: _Run, v: CVariant) -> tuple[Path | None, str]:
    """(the ARM runner of the variant, or None; why it is missing when the build failed)."""
    if not run.arm_on:
        return None, ""
    from verify.targets import arm as armmod

    try:
        return armmod.cross_build(run.c_dir, v.prefix, v.numeric_type, run.build_root.parent / "arm"), ""
    except (CBuildError, ValueError) as exc:
        return None, f"cross build failed: {one_line(exc)}"


def _replay_on_arm(run: _Run, vr: VariantResult, runs: dict, arm_bin, arm_fail: str) -> None:
    """Each bit-exact scenario's vectors on ARM (when on), and the progress lines."""
    v, progress = vr.variant, run.progress
    resets = reset_args(run.cfg, v) if run.arm_on else (run.cfg.model.u0, run.cfg.model.y0)
    for res in vr.scenarios:
        sil = runs.get(res.scenario)
        if sil is not None and run.arm_on:
            res.arm, res.arm_ok = arm_check(arm_bin, arm_fail, sil, v, *resets)
        elif sil is not None:
            res.arm = run.arm_text.removeprefix("ARMv7: ")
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
