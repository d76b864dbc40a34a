"""The checks of one variant that execute C on the host, run in a child process (:mod:`verify.binding.isolation`).

Loading the cffi module, the scenarios with their regression, the directed
and coverage vectors, the golden replay and the batched SIL: a crash, an
abort or a hang of the C ends only this process, and the parent keeps what
was sent before it.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.base.config import Config
from codegen.design.methods import design_method
from codegen.emit.build import render_files

from verify.binding.cbuild import CBuildError, build_module
from verify.binding.isolation import Probe
from verify.binding.twin import CBinding, CVariant, VerifyError, make_twin
from verify.regression import bounds as rg
from verify.regression import closed_loop as crg
from verify.regression import design_law as dl
from verify.regression.golden import GoldenResult, compare_golden, golden_text, read_golden
from verify.sil.loop import CStepper, LoopRun, make_plant, prepare_links, run_loop, run_sil
from verify.sil.scenarios import Scenario
from verify.suite.model import ScenarioResult, VariantResult, one_line

__all__ = ["HostTask", "host_checks"]

def _build(c_dir: Path, prefixes: list[str], build_root: Path, what: str):
    try:
        return build_module(c_dir, prefixes=prefixes, build_root=build_root)
    except CBuildError as exc:
        raise VerifyError(f"{what}: {one_line(exc)}") from None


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
class HostTask:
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


def host_checks(probe: Probe, task: HostTask) -> dict:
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
    tab = dl.RowTables.of(md)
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


def _batched(probe: Probe, task: HostTask) -> tuple[list, str]:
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


def _regress_fixed(cfg, md, tab, sc, plant, run, v, res: ScenarioResult, links, u0, y0, a) -> None:
    from codegen.design.fixed_formats import fixed_design

    from verify.regression import fixed_bounds as fr

    fd = fixed_design(cfg, md.table)
    fmt, qt = fd.formats, fd.table
    res.per_step = fr.per_step_fixed(tab, fmt, qt, run.states, run.init_state, a.u_min, a.u_max)
    here = {"name": "C fixed", "run": _sil_as_loop(run, sc, fmt.u.lsb),
            "eps": fr.eps_of_fixed_run(tab, fmt, qt, run.states, run.init_state)}
    dc = dl.design_controller(cfg, v.method, md)
    ld = run_loop(dc, plant, sc, u0=u0, y0=y0, real=np.float64, links=links)
    design = {"name": "design", "run": ld, "eps": crg.eps_of_design_run(tab, ld.states, ld.rows)}
    res.closed_loops = [crg.closed_loop(cfg, md, tab, sc, plant.kind, here, design)]


def _regress(cfg, md, tab, sc, plant, run, v, ob, res: ScenarioResult, links, u0, y0, a) -> None:
    if v.numeric_type == "fixed":
        _regress_fixed(cfg, md, tab, sc, plant, run, v, res, links, u0, y0, a)
        return
    res.per_step = rg.per_step(tab, v.numeric_type, run.states, run.init_state, a.u_min, a.u_max)
    here = {"name": f"C {v.numeric_type}", "run": _sil_as_loop(run, sc),
            "eps": crg.eps_of_c_run(tab, v.numeric_type, run.states, run.init_state)}
    if ob is None:
        return
    real = np.float32 if ob.numeric_type == "float32" else np.float64
    lo = run_loop(CStepper(ob), plant, sc, u0=u0, y0=y0, real=real, links=links)
    res.per_step_other = rg.per_step(tab, ob.numeric_type, lo.states, lo.init_state, a.u_min, a.u_max)
    there = {"name": f"C {ob.numeric_type}", "run": lo,
             "eps": crg.eps_of_c_run(tab, ob.numeric_type, lo.states, lo.init_state)}
    dc = dl.design_controller(cfg, v.method, md)
    ld = run_loop(dc, plant, sc, u0=u0, y0=y0, real=np.float64, links=links)
    design = {"name": "design", "run": ld, "eps": crg.eps_of_design_run(tab, ld.states, ld.rows)}
    c32, c64 = (here, there) if v.numeric_type == "float32" else (there, here)
    res.closed_loops = [crg.closed_loop(cfg, md, tab, sc, plant.kind, c32, c64),
                        crg.closed_loop(cfg, md, tab, sc, plant.kind, c64, design)]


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
