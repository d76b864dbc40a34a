"""Closed-loop comparison of the controllers: scenarios, a Monte Carlo over network seeds, metrics and tables."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from codegen.base.config import Config
from codegen.base.errors import CodegenError
from codegen.base.limits import check_flag, check_run_samples
from codegen.design.methods import design_method
from codegen.design.step_check import step_metrics
from codegen.law.gpc import GpcController
from codegen.network.links import Realisation, realise
from codegen.study.batch_loop import BatchResult, run_links, stack_links, zero_network
from codegen.study.closedloop import CONTROLLER_NAMES, make_controllers
from codegen.study.plants import ArxPlant, PhysicalPlant

__all__ = [
    "CompareError",
    "SCENARIOS",
    "SEQUENCE_LEVELS",
    "METRICS",
    "Scenario",
    "BatchResult",
    "CaseResult",
    "Comparison",
    "make_scenario",
    "run_metrics",
    "run_batch",
    "check_options",
    "compare",
    "metrics_csv",
    "metrics_markdown",
    "summary_text",
    "comparison_files",
]

SCENARIOS = ("step", "ramp", "sequence")
SEQUENCE_LEVELS = (1.0, 2.0, 1.0, 0.0)
"""Setpoint levels of the ``sequence`` scenario, in units of ``compare.step`` above y0."""

METRICS = (
    "rise_time_s", "overshoot_pct", "settling_time_s", "iae_m_s", "ise_m2_s",
    "tv_u_V", "max_abs_u_V", "saturated_pct", "final_error_pct",
)
"""Per-run metrics, in this (CSV) order; SI units as the names say (y in m, u in V)."""

_CHUNK = 250  # runs stepped together: bounds memory, sets the progress granularity

# The Monte Carlo runs all seeds of a case in lockstep through
# codegen.study.batch_loop: the array forms of the controllers and plants
# perform, per run, the IEEE-754 operations of the scalar objects in the
# same order, so run_batch equals run_closed_loop bit for bit, seed by seed
# (tested), at a small fraction of the per-sample interpreter cost.


class CompareError(CodegenError):
    """A comparison was asked for with invalid options or inconsistent configs."""


# --- scenarios --------------------------------------------------------------

@dataclass(frozen=True)
class Scenario:
    """A setpoint sequence and its segments of constant target.

    ``r[k]`` is the setpoint at sample k (absolute, in the plant's output
    unit); ``segments`` are ``(start, stop, target)``: the step metrics of
    a segment are taken on ``y[start:stop]`` relative to ``y[start]``, with
    the final value ``target``.
    """

    kind: str
    T: float
    step: float
    r: np.ndarray
    segments: tuple[tuple[int, int, float], ...]

    @property
    def n(self) -> int:
        return int(self.r.size)


def make_scenario(kind: str, step: float, duration: float, T: float, y0: float = 0.0) -> Scenario:
    """The setpoint of one comparison scenario.

    ``"step"``: r = y0 + step from k = 0 for ``duration``.
    ``"ramp"``: r rises linearly to y0 + step over the first third of
    ``duration`` (reaching it at the last sample of that third), then holds.
    ``"sequence"``: the levels :data:`SEQUENCE_LEVELS` × step above y0,
    each held for ``duration`` (so the run lasts 4·duration).

    Raises
    ------
    CompareError
        For an unknown kind, or a duration shorter than two samples.
    """
    if kind not in SCENARIOS:
        raise CompareError(f"scenario: must be one of {', '.join(SCENARIOS)} (got {kind!r})")
    n = int(round(duration / T))
    if n < 2:
        raise CompareError(f"compare.duration: {duration!r} s is shorter than two samples of T = {T!r} s")
    if kind == "step":
        r = np.full(n, y0 + step)
        segments = ((0, n, y0 + step),)
    elif kind == "ramp":
        n_ramp = max(1, int(round(n / 3)))
        k = np.arange(n)
        r = y0 + step * (np.minimum(k + 1, n_ramp) / n_ramp)
        segments = ((0, n, y0 + step),)
    else:
        levels = [y0 + step * lv for lv in SEQUENCE_LEVELS]
        r = np.repeat(np.array(levels), n)
        segments = tuple((i * n, (i + 1) * n, lv) for i, lv in enumerate(levels))
    return Scenario(kind=kind, T=float(T), step=float(step), r=r, segments=segments)


# --- metrics ----------------------------------------------------------------



def run_metrics(y: np.ndarray, u: np.ndarray, scenario: Scenario, u0: float, u_min: float,
                u_max: float) -> dict[str, float]:
    """The :data:`METRICS` of one run.

    Step metrics are averaged over the scenario's segments (NaN if any
    segment lacks one). IAE and ISE are Σ|r − y|·T and Σ(r − y)²·T; the
    total variation of u is Σ|u(k) − u(k−1)| from u(−1) = u0, on the voltage
    the controller sent; ``saturated_pct`` is the share of samples at a
    limit; ``final_error_pct`` is |r − y| at the last sample in % of the step.
    """
    y = np.asarray(y, dtype=float)
    u = np.asarray(u, dtype=float)
    T = scenario.T
    e = scenario.r - y
    parts = [step_metrics(y[a:b], target, T) for a, b, target in scenario.segments]
    rise, over, settle = (float(np.mean(v)) for v in zip(*parts))
    with np.errstate(invalid="ignore", over="ignore"):
        return {
            "rise_time_s": rise,
            "overshoot_pct": over,
            "settling_time_s": settle,
            "iae_m_s": float(np.sum(np.abs(e)) * T),
            "ise_m2_s": float(np.sum(e * e) * T),
            "tv_u_V": float(abs(u[0] - u0) + np.sum(np.abs(np.diff(u)))),
            "max_abs_u_V": float(np.max(np.abs(u))),
            "saturated_pct": float(100.0 * np.mean((u <= u_min) | (u >= u_max))),
            "final_error_pct": float(100.0 * abs(e[-1]) / abs(scenario.step)),
        }


# --- batch runs ---------------------------------------------------------------

def run_batch(plant, controller, nets: Sequence[Realisation], r: np.ndarray, u0: float,
              y0: float) -> BatchResult:
    """:func:`codegen.study.closedloop.run_closed_loop` for several realisations at once.

    Row i of every array equals ``run_closed_loop(plant, controller, nets[i], r, u0, y0)``
    bit for bit; ``plant`` and ``controller`` are the scalar objects, only
    read (the batch keeps its own state).

    Parameters
    ----------
    plant : ArxPlant or PhysicalPlant
    controller : GpcController (float64), PiController or SmithPredictor
    nets : sequence of Realisation
        One per run, all of ``len(r)`` samples.
    r : ndarray, shape (n,)
        Setpoint, the same for every run.
    u0, y0 : float
        Operating point the controller starts from (u0 is also held by the
        actuator before the first command arrives).

    Returns
    -------
    BatchResult
    """
    r = np.asarray(r, dtype=np.float64)
    if any(net.n != r.size for net in nets):
        raise CompareError("every realisation must have as many samples as the setpoint")
    return run_links(plant.batch(len(nets)), controller, stack_links(nets), r, u0, y0)


# --- the comparison -------------------------------------------------------------

@dataclass(frozen=True)
class CaseResult:
    """One plant with one design: per controller the metric arrays over runs and the first run's signals."""

    key: str
    title: str
    plant: str
    design: str
    u0: float
    y0: float
    u_limits: tuple[float, float]
    scenario: Scenario
    names: tuple[str, ...]
    schedule_tau: dict[str, str]
    metrics: dict[str, dict[str, np.ndarray]]
    example: dict[str, BatchResult]

    def stats(self, name: str, metric: str) -> tuple[float, float, int]:
        """(mean, sample std, number of runs where defined) of one metric; NaN where undefined."""
        v = self.metrics[name][metric]
        ok = v[np.isfinite(v)]
        if ok.size == 0:
            return math.nan, math.nan, 0
        if ok.size == 1:
            std = math.nan
        elif np.all(ok == ok[0]):
            std = 0.0  # np.std would show the rounding of the mean, not a spread
        else:
            std = float(np.std(ok, ddof=1))
        return float(np.mean(ok)), std, int(ok.size)


@dataclass(frozen=True)
class Comparison:
    """Everything ``codegen compare`` writes: the cases, the network statistics and the options."""

    config_name: str
    identified_name: str | None
    skipped: str | None
    scenario_kind: str
    runs: int
    seeds: tuple[int, ...]
    T: float
    d_min: int
    d_max: int
    window: int
    schedule_tau: str
    lambdas: dict[str, dict[str, float]]
    network: str
    cases: tuple[CaseResult, ...]
    delay_counts: dict[str, np.ndarray]
    example_net: Realisation
    alt_tau: str


def check_options(cfg: Config, runs, scenario) -> tuple[int, str]:
    """Validate ``--runs`` and ``--scenario`` (None: the config's) and return them.

    Raises
    ------
    CompareError
        One line naming the option, for a run count that is not an integer
        >= 1 or an unknown scenario.
    """
    if runs is None:
        runs = cfg.compare.runs
    try:
        ok = not isinstance(runs, bool) and int(str(runs)) == int(runs) and int(runs) >= 1
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise CompareError(f"--runs: must be an integer >= 1 (got {runs!r})")
    check_flag("--runs", int(runs), "compare.runs, --runs")
    check_run_samples(cfg.source, "--runs", int(runs), cfg.compare.duration, cfg.T)
    kind = cfg.compare.scenario if scenario is None else scenario
    if kind not in SCENARIOS:
        raise CompareError(f"--scenario: must be one of {', '.join(SCENARIOS)} (got {kind!r})")
    return int(runs), kind


def _lambdas(dc: Config) -> dict[str, float]:
    g = dc.gpc
    pick = lambda v: g.lam if v < 0 else v  # noqa: E731
    return {"average": pick(g.lambda_average), "identification": pick(g.lambda_identification),
            "gain_scheduled": pick(g.lambda_scheduled)}


def _controllers(dc: Config) -> tuple[dict, str]:
    """The six controllers plus gpc_scheduled with the other τ rule (named after it)."""
    ctrls = dict(make_controllers(dc))
    alt = "age" if dc.gpc.schedule_tau == "message" else "message"
    s = ctrls["gpc_scheduled"]
    # The same gains (make_controllers has checked them), the other τ rule.
    table = design_method(dc, "gain_scheduled", check=False, analyse=False).table
    ctrls[f"gpc_scheduled_{alt}"] = GpcController(
        table, u_min=dc.actuator.u_min, u_max=dc.actuator.u_max, scheduled=True, window=s.window.n,
        tau_source=alt, d_min=s.window.d_min, d_max=s.window.d_max, name=f"gpc_scheduled_{alt}")
    return ctrls, alt


def _network_text(cfg: Config) -> str:
    s = cfg.network
    if s.distribution == "trace":
        what = f"trace {s.trace} (repeated cyclically)"
    elif s.distribution == "constant":
        what = f"constant: τ_sc = {s.sc_delay[1]}, τ_ca = {s.ca_delay[1]} samples"
    else:
        what = (f"uniform: τ_sc in [{s.sc_delay[0]}, {s.sc_delay[1]}], "
                f"τ_ca in [{s.ca_delay[0]}, {s.ca_delay[1]}] samples")
    return f"{what}; loss sc {s.loss_sc:g}, ca {s.loss_ca:g}"


def _delay_counts(nets: Sequence[Realisation]) -> dict[str, np.ndarray]:
    """Histograms (index = samples) of the raw τ_sc draws, the received messages' τ, the ages and the round trips."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("draw", "message", "age", "round_trip")}
    for net in nets:
        sc, _ = net.links()
        parts["draw"].append(np.bincount(net.sc_delay))
        parts["message"].append(np.bincount(sc.age[sc.fresh]))
        parts["age"].append(np.bincount(sc.age[sc.held >= 0]))
        parts["round_trip"].append(np.bincount(net.sc_delay + net.ca_delay))
    m = max(a.size for v in parts.values() for a in v)
    out = {}
    for key, arrays in parts.items():
        total = np.zeros(m, dtype=np.int64)
        for a in arrays:
            total[:a.size] += a
        out[key] = total
    return out


def _plans(cfg: Config, identified: Config | None) -> tuple[list[tuple], str]:
    """The cases (key, title, plant kind, design config, controllers, plant, u0, y0) and the other τ rule."""
    paper_ctrls, alt = _controllers(cfg)
    plans = [("arx", "ARX model as plant, design config's design", "arx", cfg, paper_ctrls,
              ArxPlant(cfg.model.A, cfg.model.B, cfg.model.u0, cfg.model.y0), cfg.model.u0, cfg.model.y0)]
    if identified is not None:
        from codegen.model.plant import PlantModel
        from codegen.model.simulator import Simulator

        sim = Simulator(PlantModel(cfg.plant), cfg.T)
        u0, y0 = identified.model.u0, identified.model.y0
        ident_ctrls, _ = _controllers(identified)
        plans.append(("physical", "physical simulator, identified design", "physical", identified,
                      ident_ctrls, PhysicalPlant(sim, u0), u0, y0))
        plans.append(("physical_paper", "physical simulator, design config's design", "physical", cfg,
                      paper_ctrls, PhysicalPlant(sim, u0), u0, y0))
    return plans, alt


def _run_case(plan: tuple, kind: str, cfg: Config, chunks: list[list[Realisation]], zero: Realisation, runs: int,
              tick: Callable[[], None]) -> CaseResult:
    """Every controller of one case over the seeds, a batch per chunk of realisations."""
    key, title, plant_kind, dc, ctrls, plant, u0, y0 = plan
    c = cfg.compare
    scen = make_scenario(kind, c.step, c.duration, cfg.T, y0)
    limits = (dc.actuator.u_min, dc.actuator.u_max)
    metrics: dict[str, dict[str, np.ndarray]] = {}
    example: dict[str, BatchResult] = {}
    for name, ctrl in ctrls.items():
        values = {m: np.empty(runs) for m in METRICS}
        at = 0
        for part in chunks:
            links = stack_links([zero] * len(part) if name == "pi_no_delay" else part)
            res = run_links(plant.batch(len(part)), ctrl, links, scen.r, u0, y0)
            for i in range(len(part)):
                row = run_metrics(res.y[i], res.u[i], scen, u0, *limits)
                for m in METRICS:
                    values[m][at + i] = row[m]
            if at == 0:
                example[name] = res.column(0)
            at += len(part)
            tick()
        metrics[name] = values
    tau_of = {name: getattr(ctrl, "tau_source", "") for name, ctrl in ctrls.items()}
    design = "paper" if dc.model.source == "paper" else "identified"
    return CaseResult(key=key, title=title, plant=plant_kind, design=design, u0=float(u0), y0=float(y0),
                      u_limits=limits, scenario=scen, names=tuple(ctrls), schedule_tau=tau_of, metrics=metrics,
                      example=example)


def compare(cfg: Config, identified: Config | None = None, *, runs=None, scenario=None,
            progress: Callable[[int, int], None] | None = None, identified_name: str | None = None,
            skipped: str | None = None) -> Comparison:
    """Run the Monte Carlo comparison.

    Seed i (i = 0 … runs−1) draws the network with seed ``cfg.network.seed + i``;
    every controller of a case sees the same draw (``pi_no_delay`` a
    zero-delay, loss-free network). Cases: ``arx`` (the ARX model of
    ``cfg`` as plant, ``cfg``'s design), and with ``identified``:
    ``physical`` (the simulator of ``cfg.plant``, the identified design)
    and ``physical_paper`` (the simulator, ``cfg``'s design), both started
    at the identified operating point.

    Parameters
    ----------
    cfg : Config
        Design config: network, scenario, the plant parameters.
    identified : Config or None
        The identified design (``codegen identify``); None skips the physical cases.
    runs, scenario : optional
        Override ``cfg.compare.runs`` / ``.scenario`` (see :func:`check_options`).
    progress : callable(done, total), optional
        Called after each batch of runs of one controller.
    identified_name, skipped : str, optional
        Labels for the report: the identified config's name, or why the
        physical cases are missing.

    Returns
    -------
    Comparison

    Raises
    ------
    CompareError
        Bad options, or an identified config with another sample time.
    """
    runs, kind = check_options(cfg, runs, scenario)
    if identified is not None and identified.T != cfg.T:
        raise CompareError(f"{identified.source}: sampling.T = {identified.T!r} differs from "
                           f"{cfg.source}: sampling.T = {cfg.T!r}")
    c = cfg.compare
    probe = make_scenario(kind, c.step, c.duration, cfg.T)
    n = probe.n
    seeds = tuple(cfg.network.seed + i for i in range(runs))
    nets = [realise(cfg.network, n, seed=s) for s in seeds]
    chunks = [nets[i:i + _CHUNK] for i in range(0, runs, _CHUNK)]
    plans, alt = _plans(cfg, identified)
    total = sum(len(p[4]) for p in plans) * len(chunks)
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    cases = [_run_case(plan, kind, cfg, chunks, zero_network(n), runs, tick) for plan in plans]
    lambdas = {"design config": _lambdas(cfg)}
    if identified is not None:
        lambdas["identified"] = _lambdas(identified)
    return Comparison(
        config_name=Path(cfg.source).name, identified_name=identified_name, skipped=skipped,
        scenario_kind=kind, runs=runs, seeds=seeds, T=cfg.T, d_min=cfg.gpc.d_min, d_max=cfg.gpc.d_max,
        window=cfg.gpc.schedule_window, schedule_tau=cfg.gpc.schedule_tau, lambdas=lambdas,
        network=_network_text(cfg), cases=tuple(cases),
        delay_counts=_delay_counts(nets),
        example_net=nets[0], alt_tau=alt,
    )


# --- tables ------------------------------------------------------------------

def _csv_num(x: float) -> str:
    return "nan" if not math.isfinite(x) else repr(float(x))


def metrics_csv(comp: Comparison) -> str:
    """One row per case and controller; columns in a fixed order, SI units, full precision."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    head = ["case", "plant", "design", "scenario", "controller", "schedule_tau", "runs"]
    for m in METRICS:
        head += [f"{m}_mean", f"{m}_std", f"{m}_n"]
    w.writerow(head)
    for case in comp.cases:
        for name in case.names:
            row = [case.key, case.plant, case.design, comp.scenario_kind, name,
                   case.schedule_tau[name], str(comp.runs)]
            for m in METRICS:
                mean, std, k = case.stats(name, m)
                row += [_csv_num(mean), _csv_num(std), str(k)]
            w.writerow(row)
    return out.getvalue()


# (metric, heading, scale) for the Markdown table; y in m shown in mm.
_MD_COLUMNS = (
    ("rise_time_s", "rise 10–90 % [ms]", 1e3),
    ("overshoot_pct", "overshoot [%]", 1.0),
    ("settling_time_s", "settling 2 % [ms]", 1e3),
    ("iae_m_s", "IAE [mm·ms]", 1e6),
    ("ise_m2_s", "ISE [mm²·ms]", 1e9),
    ("tv_u_V", "TV(u) [V]", 1.0),
    ("max_abs_u_V", "max abs u [V]", 1.0),
    ("saturated_pct", "at limit [%]", 1.0),
    ("final_error_pct", "final error [%]", 1.0),
)


def _cell(case: CaseResult, name: str, metric: str, scale: float, runs: int) -> str:
    mean, std, k = case.stats(name, metric)
    if k == 0:
        return f"n/a (0/{runs})"
    text = f"{mean * scale:.3g}"
    if math.isfinite(std):
        text += f" ± {std * scale:.2g}"
    if k < runs:
        text += f" ({k}/{runs})"
    return text


def _table(case: CaseResult, names: Sequence[str], runs: int) -> list[str]:
    lines = ["| controller | " + " | ".join(h for _, h, _ in _MD_COLUMNS) + " |",
             "| --- |" + " ---: |" * len(_MD_COLUMNS)]
    for name in names:
        lines.append(f"| {name} | " + " | ".join(_cell(case, name, m, s, runs) for m, _, s in _MD_COLUMNS) + " |")
    return lines


def _order(case: CaseResult, names: Sequence[str], metric: str) -> str:
    vals = [(case.stats(n, metric)[0], n) for n in names]
    fin = sorted((v, n) for v, n in vals if math.isfinite(v))
    missing = [n for v, n in vals if not math.isfinite(v)]
    if not fin:
        return f"undefined for all ({', '.join(missing)})"
    return " < ".join(n for _, n in fin) + (f" (undefined: {', '.join(missing)})" if missing else "")


def metrics_markdown(comp: Comparison) -> str:
    """The report: options, one table per case, the τ-rule comparison and the orderings the paper's claims are about."""
    lines = [
        "# Closed-loop comparison",
        "",
        f"Config `{comp.config_name}`" + (f", identified design `{comp.identified_name}`"
                                          if comp.identified_name else "") + ".",
        f"Scenario **{comp.scenario_kind}**, T = {comp.T * 1e3:g} ms, {comp.cases[0].scenario.n} samples, "
        f"step {comp.cases[0].scenario.step:g} m; {comp.runs} Monte Carlo run(s), network seeds "
        f"{comp.seeds[0]}…{comp.seeds[-1]}.",
        f"Network: {comp.network}. `pi_no_delay` runs on a zero-delay, loss-free network.",
        f"Delay table d = {comp.d_min}..{comp.d_max}; scheduling window N = {comp.window}, "
        f"τ rule `{comp.schedule_tau}` (`gpc_scheduled_{comp.alt_tau}`: the other rule).",
        "λ per method: " + "; ".join(
            f"{who}: " + ", ".join(f"{m} {v:g}" for m, v in lam.items()) for who, lam in comp.lambdas.items()) + ".",
        "",
        "Cells are mean ± sample std over the runs; (k/N) when a metric is defined in k of N runs only "
        "(no 90 % crossing, or not inside the 2 % band at the end). Rise, overshoot and settling from "
        "`control.step_info` on y − y(0) with the setpoint as final value"
        + (", averaged over the setpoint segments" if comp.scenario_kind == "sequence" else "")
        + "; IAE, ISE over the whole run; TV(u) = Σ|Δu| of the sent voltage from u0; "
        "'at limit' = share of samples with u at an actuator limit; final error in % of the step.",
        "",
    ]
    if comp.skipped:
        lines += [f"**Physical simulator: not run** ({comp.skipped}).", ""]
    for case in comp.cases:
        lo, hi = case.u_limits
        lines += [f"## {case.key}: {case.title}", "",
                  f"Design `{case.design}`, operating point u0 = {case.u0:.6g} V, y0 = {case.y0:.6g} m, "
                  f"u limits [{lo:g}, {hi:g}] V.", ""]
        # The paper's six, then the configured controller when it is not one of them.
        lines += _table(case, CONTROLLER_NAMES + tuple(n for n in case.names if n == "gpc_tuned"), comp.runs)
        lines.append("")
    lines += ["## Scheduling τ rule: message vs age", "",
              "`message`: τ of each received frame enters the window when it arrives; `age`: the age of "
              "the newest measurement enters at every tick (after a first frame).", ""]
    counts = comp.delay_counts
    for key in ("draw", "message", "age"):
        c = counts[key]
        mean = float(np.dot(np.arange(c.size), c) / c.sum()) if c.sum() else math.nan
        lines.append(f"- mean τ_sc, {key}: {mean:.3f} samples (2·mean = {2 * mean:.3f})")
    lines.append("")
    for case in comp.cases:
        sched = [n for n in case.names if n.startswith("gpc_scheduled")]
        lines += [f"### {case.key}", ""] + _table(case, sched, comp.runs) + [""]
    gpcs = ("gpc_average", "gpc_identification", "gpc_scheduled")
    lines += ["## Orderings (paper's claims, Section 4.2)", ""]
    for case in comp.cases:
        ov = ", ".join(f"{n} {case.stats(n, 'overshoot_pct')[0]:.3g} %" for n in CONTROLLER_NAMES)
        lines += [
            f"- {case.key}: overshoot: {ov}",
            f"- {case.key}: rise time among GPCs: {_order(case, gpcs, 'rise_time_s')}",
            f"- {case.key}: TV(u) among GPCs: {_order(case, gpcs, 'tv_u_V')}",
        ]
    lines.append("")
    return "\n".join(lines)


def summary_text(comp: Comparison) -> str:
    """A few lines for the terminal: per case, rise / overshoot / TV(u) of each controller."""
    lines = [f"{comp.scenario_kind}, {comp.runs} run(s); mean rise [ms] / overshoot [%] / TV(u) [V]"]
    if comp.skipped:
        lines.append(f"physical simulator not run: {comp.skipped}")
    for case in comp.cases:
        cells = []
        for name in case.names:
            r, o, t = (case.stats(name, m)[0] for m in ("rise_time_s", "overshoot_pct", "tv_u_V"))
            cells.append(f"{name} {r * 1e3:.3g}/{o:.3g}/{t:.3g}")
        lines.append(f"{case.key}: " + ", ".join(cells))
    return "\n".join(lines)


def comparison_files(comp: Comparison, out_dir: Path | str) -> dict[Path, bytes | str]:
    """metrics.md, metrics.csv and the figures, as contents to write."""
    from codegen.study.compare_figures import comparison_figures

    out = Path(out_dir)
    files: dict[Path, bytes | str] = {out / "metrics.md": metrics_markdown(comp),
                                      out / "metrics.csv": metrics_csv(comp)}
    for name, data in comparison_figures(comp).items():
        files[out / name] = data
    return files
