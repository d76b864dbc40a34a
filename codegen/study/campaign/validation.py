"""The validation runs of ``codegen compare``: steps, a ramp and a sequence, on the nominal plant and its spread.

Scenarios (:func:`validation_scenarios`), from the operating point y0 of the
plant: for each size s of ``compare.steps`` a step up (r = y0 + s) and a step
down (r = y0 − s), then a ramp and a sequence of ``compare.step`` (as
:func:`codegen.study.compare.make_scenario` builds them). Every setpoint is held
``compare.scenario_duration``: the steps and the ramp last that long, the
sequence (four levels) four times that.

Plants: with an identified design, the physical simulator of the design
config's ``[plant]`` with the identified design's controllers; without one,
the ARX model of the design config with its own controllers (no spread:
the spread varies Table 1). Every plant starts at rest at its own
equilibrium for the design's u0: y0 is that equilibrium's x_p (a spread
plant with another K or A_t has another y0), and the setpoints and the
controllers' bumpless start are taken around it. The nominal plant runs
every controller of :func:`codegen.study.closedloop.make_controllers` over
``compare.runs`` seeds; each spread plant (:mod:`codegen.study.campaign.spread`) runs the
configured controller, PI and Smith over ``compare.spread.runs`` seeds.
Seed i is the network realisation ``network.seed + i`` for every controller,
plant and scenario of one length (``pi_no_delay``: no delay, no loss), as
in :func:`codegen.study.compare.compare`; the scenarios of one length run as one
batch (one column per scenario and seed).

Per run and setpoint segment: 10–90 % rise, overshoot and 2 % settling time
(:func:`codegen.design.step_check.step_metrics`), and |r − y| ``requirements.error_time``
after the setpoint change, in % of the change (for the ramp the change is
complete when r reaches its final value). Per run: the share of samples with
the sent voltage at an actuator limit, and whether the run is *stable*:

- y and u are finite at every sample, and
- in the last 10 % of every setpoint segment (at least one sample), u is at
  an actuator limit in fewer than half of the samples, and |r − y| never
  exceeds the larger of the segment's setpoint change |Δr| and the error
  |r − y| at the segment's first sample.

So a loop that diverges into a voltage limit, that bangs between the limits,
or that ends further from its setpoint than it started is unstable; a slow
loop that is still on its way (also one that lags a whole sequence level
behind) is not. A setpoint the actuator cannot reach also ends at a limit and
counts as unstable (the ARX case of the paper's model starts at u0 = u_min,
so its steps down do). A plant is stable for a controller when every run of
every scenario is.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from codegen.base.config import Config
from codegen.network.links import realise
from codegen.study.batch_loop import BatchResult, run_links, stack_links, zero_network
from codegen.study.campaign.spread import spread_plants
from codegen.study.closedloop import configured_controller_name, make_controllers
from codegen.study.compare import CompareError, Scenario, check_options, make_scenario
from codegen.design.step_check import step_metrics
from codegen.study.plants import ArxPlant, PhysicalPlant

__all__ = [
    "TAIL_SHARE",
    "TAIL_LIMIT_SHARE",
    "ValidationScenario",
    "Geometry",
    "geometry",
    "error_samples",
    "segment_metrics",
    "mean_over_runs",
    "max_over_runs",
    "ScenarioMetrics",
    "PlantRun",
    "Validation",
    "validation_scenarios",
    "check_validation",
    "validate",
    "merge_validations",
    "validation_csv",
]

TAIL_SHARE = 0.1
"""The end of a setpoint segment judged for stability, as a share of its samples."""
TAIL_LIMIT_SHARE = 0.5
"""A run whose voltage sits at a limit in this share of a tail or more is unstable."""

_COLUMNS = 1000  # closed-loop runs stepped together: bounds memory for large spread.runs


@dataclass(frozen=True)
class ValidationScenario:
    """One validation scenario: a :func:`codegen.study.compare.make_scenario` kind with a signed step."""

    name: str
    kind: str
    step: float
    duration: float

    def build(self, T: float, y0: float) -> Scenario:
        """The setpoint around ``y0``."""
        return make_scenario(self.kind, self.step, self.duration, T, y0)

    @property
    def step_like(self) -> bool:
        """Whether every segment is a setpoint step (rise and settling times apply)."""
        return self.kind != "ramp"


def validation_scenarios(cfg: Config) -> tuple[ValidationScenario, ...]:
    """Steps up and down of each ``compare.steps`` size, then the ramp and the sequence of ``compare.step``."""
    c = cfg.compare
    out = []
    for s in c.steps:
        out.append(ValidationScenario(f"step_up_{s:g}", "step", float(s), c.scenario_duration))
        out.append(ValidationScenario(f"step_down_{s:g}", "step", -float(s), c.scenario_duration))
    out.append(ValidationScenario(f"ramp_{c.step:g}", "ramp", float(c.step), c.scenario_duration))
    out.append(ValidationScenario(f"sequence_{c.step:g}", "sequence", float(c.step), c.scenario_duration))
    return tuple(out)


@dataclass(frozen=True)
class Geometry:
    """Setpoint segments of a built scenario: bounds, where the change is complete, its size."""

    segments: tuple[tuple[int, int, float], ...]
    change_at: tuple[int, ...]
    delta: tuple[float, ...]


def geometry(scen: Scenario, y0: float) -> Geometry:
    """The :class:`Geometry` of ``scen`` started from ``y0``.

    Parameters
    ----------
    scen : Scenario
    y0 : float
        Output before the first segment (its setpoint change is measured from it).

    Returns
    -------
    Geometry
        ``change_at``: the first sample of each segment at its target (the
        segment's start when it never is); ``delta``: target minus the
        setpoint before the segment.
    """
    change_at, delta = [], []
    for a, b, target in scen.segments:
        hit = np.flatnonzero(scen.r[a:b] == target)
        change_at.append(a + int(hit[0]) if hit.size else a)
        delta.append(float(target) - (float(scen.r[a - 1]) if a > 0 else float(y0)))
    return Geometry(scen.segments, tuple(change_at), tuple(delta))


def error_samples(cfg: Config) -> int | None:
    """``requirements.error_time`` in samples (rounded), None when it is not finite (no error check)."""
    t = cfg.requirements.error_time
    return None if not math.isfinite(t) else int(round(t / cfg.T))


def check_validation(cfg: Config, design: Config | None = None) -> None:
    """Check the validation options before anything runs.

    Raises
    ------
    CompareError
        A design with another sample time, or a ``requirements.error_time``
        that falls after the end of a scenario segment.
    codegen.study.campaign.spread.SpreadError
        A spread parameter that cannot be spread.
    """
    if design is not None and design.T != cfg.T:
        raise CompareError(f"{design.source}: sampling.T = {design.T!r} differs from "
                           f"{cfg.source}: sampling.T = {cfg.T!r}")
    n_err = error_samples(cfg)
    for vs in validation_scenarios(cfg):
        geo = geometry(vs.build(cfg.T, 0.0), 0.0)
        for (a, b, _), at in zip(geo.segments, geo.change_at):
            if n_err is not None and at + n_err >= b:
                raise CompareError(
                    f"{cfg.source}: requirements.error_time: {cfg.requirements.error_time!r} s after the "
                    f"setpoint change "
                    f"falls after the end of scenario {vs.name} (compare.scenario_duration = "
                    f"{cfg.compare.scenario_duration!r} s)")
    if design is not None:
        spread_plants(cfg.plant, cfg.spread)


@dataclass(frozen=True)
class ScenarioMetrics:
    """One scenario on one plant with one controller: arrays over runs (and setpoint segments)."""

    scenario: ValidationScenario
    y0: float
    segments: tuple[tuple[int, int, float], ...]
    change_at: tuple[int, ...]
    delta: tuple[float, ...]
    rise_time_s: np.ndarray  # (runs, segments)
    overshoot_pct: np.ndarray
    settling_time_s: np.ndarray
    error_pct: np.ndarray  # |r − y| error_time after the change, % of |Δr|
    saturated_pct: np.ndarray  # (runs,)
    stable: np.ndarray  # (runs,) bool

    def segment_name(self, j: int) -> str:
        """The scenario's name, with ``#j`` (from 1) when it has several segments."""
        return self.scenario.name if len(self.segments) == 1 else f"{self.scenario.name} #{j + 1}"


@dataclass(frozen=True)
class PlantRun:
    """Every validation scenario of one controller on one plant."""

    plant: str
    controller: str
    seeds: tuple[int, ...]
    y0: float
    scenarios: tuple[ScenarioMetrics, ...]

    @property
    def unstable_runs(self) -> int:
        return int(sum(int(np.count_nonzero(~s.stable)) for s in self.scenarios))

    @property
    def stable(self) -> bool:
        return self.unstable_runs == 0


@dataclass(frozen=True)
class Validation:
    """The validation runs: nominal plant for every controller, the spread for a few."""

    plant_kind: str  # "physical" or "arx"
    config_name: str
    design_name: str
    T: float
    u0: float
    u_limits: tuple[float, float]
    error_time: float
    scenarios: tuple[ValidationScenario, ...]
    controllers: tuple[str, ...]
    configured: str
    spread_controllers: tuple[str, ...]
    spread_labels: tuple[str, ...]
    spread_percent: float
    seeds: tuple[int, ...]
    spread_seeds: tuple[int, ...]
    nominal: dict[str, PlantRun]
    spread: dict[str, tuple[PlantRun, ...]]  # controller → one per spread_labels entry
    example_scenario: str
    example: dict[str, BatchResult]  # nominal plant, first seed, example_scenario


def segment_metrics(scen: Scenario, geo: Geometry, y: np.ndarray, u: np.ndarray, n_err: int | None,
                    limits: tuple[float, float]):
    """Per-run metrics of one scenario (see the module docstring).

    Parameters
    ----------
    scen : Scenario
    geo : Geometry
        Of ``scen`` (:func:`geometry`).
    y, u : ndarray, shape (runs, n)
        Plant output and the sent voltage.
    n_err : int or None
        :func:`error_samples`.
    limits : (float, float)
        The actuator's voltage limits.

    Returns
    -------
    tuple
        ``(rise, overshoot, settling, error)``, each (runs, segments), then
        ``saturated`` [%] and ``stable`` (bool), each (runs,).
    """
    runs, T = y.shape[0], scen.T
    m = len(geo.segments)
    rise, over, settle, err = (np.full((runs, m), math.nan) for _ in range(4))
    for i in range(runs):
        for j, (a, b, target) in enumerate(geo.segments):
            rise[i, j], over[i, j], settle[i, j] = step_metrics(y[i, a:b], target, T)
    lo, hi = limits
    with np.errstate(invalid="ignore", over="ignore"):
        e = np.abs(scen.r[None, :] - y)
        at_limit = (u <= lo) | (u >= hi)
        sat = 100.0 * np.mean(at_limit, axis=1)
        stable = np.all(np.isfinite(y), axis=1) & np.all(np.isfinite(u), axis=1)
        for j, ((a, b, _), at, d) in enumerate(zip(geo.segments, geo.change_at, geo.delta)):
            if n_err is not None:
                err[:, j] = 100.0 * e[:, at + n_err] / abs(d)
            tail = max(1, math.ceil(TAIL_SHARE * (b - a)))
            stable &= np.mean(at_limit[:, b - tail:b], axis=1) < TAIL_LIMIT_SHARE
            start = np.maximum(abs(d), e[:, a])  # the setpoint change, or the error the segment began with
            stable &= np.all(e[:, b - tail:b] <= start[:, None], axis=1)
    return rise, over, settle, err, sat, stable


def _run_plant(label: str, plant, y0: float, u0: float, ctrls: dict, names: Sequence[str],
               scenarios: Sequence[ValidationScenario], cfg: Config, seeds: Sequence[int],
               limits: tuple[float, float], tick: Callable[[], None], example: str | None = None):
    """Every scenario of every controller in ``names`` on one plant; the example runs when asked."""
    T, n_err, runs = cfg.T, error_samples(cfg), len(seeds)
    built = [sc.build(T, y0) for sc in scenarios]
    geos = [geometry(b, y0) for b in built]
    store = {name: [None] * len(scenarios) for name in names}
    arrays = {name: {} for name in names}
    examples: dict[str, BatchResult] = {}
    by_len: dict[int, list[int]] = {}
    for j, b in enumerate(built):
        by_len.setdefault(b.n, []).append(j)
    for n, group in by_len.items():
        per = max(1, _COLUMNS // len(group))  # seeds per batch
        for start in range(0, runs, per):
            part = list(seeds[start:start + per])
            nets = [realise(cfg.network, n, seed=s) for s in part]
            cols = [(j, i) for j in group for i in range(len(part))]  # scenario-major
            r2 = np.ascontiguousarray(np.stack([built[j].r for j, _ in cols], axis=1))
            links = stack_links([nets[i] for _, i in cols])
            zero = None
            for name in names:
                if name == "pi_no_delay":
                    if zero is None:
                        zero = stack_links([zero_network(n)] * len(cols))
                    use = zero
                else:
                    use = links
                res = run_links(plant.batch(len(cols)), ctrls[name], use, r2, u0, y0)
                for gi, j in enumerate(group):
                    sl = slice(gi * len(part), (gi + 1) * len(part))
                    got = segment_metrics(built[j], geos[j], res.y[sl], res.u[sl], n_err, limits)
                    arrays[name].setdefault(j, []).append(got)
                    if example is not None and scenarios[j].name == example and start == 0:
                        examples[name] = res.column(gi * len(part))
                tick()
    for name in names:
        for j, sc in enumerate(scenarios):
            parts = arrays[name][j]
            rise, over, settle, err, sat, stable = (np.concatenate([p[k] for p in parts]) for k in range(6))
            store[name][j] = ScenarioMetrics(
                scenario=sc, y0=float(y0), segments=geos[j].segments, change_at=geos[j].change_at,
                delta=geos[j].delta, rise_time_s=rise, overshoot_pct=over, settling_time_s=settle,
                error_pct=err, saturated_pct=sat, stable=stable)
    out = {name: PlantRun(plant=label, controller=name, seeds=tuple(seeds), y0=float(y0),
                          scenarios=tuple(store[name])) for name in names}
    return out, examples


def _batches(scenarios: Sequence[ValidationScenario], T: float, runs: int) -> int:
    lens: dict[int, int] = {}
    for sc in scenarios:
        n = sc.build(T, 0.0).n
        lens[n] = lens.get(n, 0) + 1
    return sum(-(-runs // max(1, _COLUMNS // k)) for k in lens.values())


def validate(cfg: Config, design: Config | None = None, *, runs=None, names: Sequence[str] | None = None,
             spread: bool = True, progress: Callable[[int, int], None] | None = None) -> Validation:
    """Run the validation scenarios (see the module docstring).

    Parameters
    ----------
    cfg : Config
        The design config: plant, network, ``[compare]`` (steps, durations,
        runs), ``[compare.spread]`` and ``requirements.error_time``.
    design : Config or None
        The identified design: the physical simulator of ``cfg.plant`` with
        its controllers and spread. None: the ARX model of ``cfg`` with
        ``cfg``'s controllers, no spread.
    runs : optional
        Seeds of the nominal plant (default ``compare.runs``; see
        :func:`codegen.study.compare.check_options`).
    names : sequence of str, optional
        Only these controllers (keys of :func:`codegen.study.closedloop.make_controllers`;
        default all). Results of separate calls combine with
        :func:`merge_validations`.
    spread : bool
        Run the plant spread (physical plant only) for those of ``names``
        that are the configured controller, PI or Smith.
    progress : callable(done, total), optional
        Called after each batch (one controller, one plant, one scenario length).

    Returns
    -------
    Validation

    Raises
    ------
    CompareError, codegen.study.campaign.spread.SpreadError
        Bad options (see :func:`check_validation`), or a spread plant without
        a valve equilibrium at u0.
    """
    runs, _ = check_options(cfg, runs, None)
    check_validation(cfg, design)
    dc = cfg if design is None else design
    ctrls = make_controllers(dc)
    configured = configured_controller_name(dc)
    if configured not in ctrls:
        raise CompareError(f"{dc.source}: no controller {configured!r} among {', '.join(ctrls)}")
    if names is None:
        names = tuple(ctrls)
    else:
        unknown = [n for n in names if n not in ctrls]
        if unknown:
            raise CompareError(f"{dc.source}: no controller {unknown[0]!r} among {', '.join(ctrls)}")
        names = tuple(n for n in ctrls if n in names)
    limits = (dc.actuator.u_min, dc.actuator.u_max)
    u0 = float(dc.model.u0)
    scenarios = validation_scenarios(cfg)
    seeds = tuple(cfg.network.seed + i for i in range(runs))
    spread_seeds = tuple(cfg.network.seed + i for i in range(cfg.spread.runs))
    example = scenarios[0].name

    if design is None:
        plants = [("nominal", ArxPlant(dc.model.A, dc.model.B, u0, dc.model.y0), float(dc.model.y0))]
        spread_list: list[tuple[str, object]] = []
    else:
        from codegen.model.plant import PlantModel
        from codegen.model.simulator import Simulator

        def physical(label, params):
            sim = Simulator(PlantModel(params), cfg.T)
            if sim.model.equilibrium(u0) is None:
                raise CompareError(f"spread plant {label}: no valve equilibrium at u0 = {u0:g} V "
                                   f"(chatter band); it cannot start at the operating point")
            return PhysicalPlant(sim, u0), float(sim.initial_state(u0)[7])

        plants = [("nominal", *physical("nominal", cfg.plant))]
        spread_list = list(spread_plants(cfg.plant, cfg.spread)) if spread else []
    spread_names = tuple(n for n in names if n in (configured, "pi", "smith")) if spread_list else ()
    if not spread_names:
        spread_list = []

    total = len(names) * _batches(scenarios, cfg.T, runs) + \
        len(spread_list) * len(spread_names) * _batches(scenarios, cfg.T, len(spread_seeds))
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    label, plant, y0 = plants[0]
    nominal, examples = _run_plant(label, plant, y0, u0, ctrls, names, scenarios, cfg, seeds, limits, tick,
                                   example=example)
    per_plant: dict[str, list[PlantRun]] = {n: [] for n in spread_names}
    for label, params in spread_list:
        plant, y0 = physical(label, params)
        got, _ = _run_plant(label, plant, y0, u0, ctrls, spread_names, scenarios, cfg, spread_seeds, limits, tick)
        for n in spread_names:
            per_plant[n].append(got[n])
    return Validation(
        plant_kind="arx" if design is None else "physical", config_name=Path(cfg.source).name,
        design_name=Path(dc.source).name, T=cfg.T, u0=u0, u_limits=limits,
        error_time=cfg.requirements.error_time, scenarios=scenarios, controllers=names, configured=configured,
        spread_controllers=spread_names, spread_labels=tuple(label for label, _ in spread_list),
        spread_percent=cfg.spread.percent, seeds=seeds, spread_seeds=spread_seeds, nominal=nominal,
        spread={n: tuple(v) for n, v in per_plant.items()}, example_scenario=example, example=examples)


def merge_validations(first: Validation, *others: Validation) -> Validation:
    """One :class:`Validation` from runs of other controllers on the same scenarios, seeds and plants.

    The controllers of ``first`` come first (and its configured controller
    stays the configured one); a controller already present is not taken again.

    Raises
    ------
    CompareError
        When the runs differ in plant kind, scenarios, seeds or spread plants.
    """
    same = ("plant_kind", "T", "u0", "u_limits", "error_time", "scenarios", "seeds", "spread_seeds")
    names, nominal, example = list(first.controllers), dict(first.nominal), dict(first.example)
    spread_names, spread = list(first.spread_controllers), dict(first.spread)
    labels = first.spread_labels
    for v in others:
        for f in same:
            if getattr(v, f) != getattr(first, f):
                raise CompareError(f"cannot merge validation runs with another {f}")
        if v.spread_controllers and labels and v.spread_labels != labels:
            raise CompareError("cannot merge validation runs with other spread plants")
        labels = labels or v.spread_labels
        for n in v.controllers:
            if n not in nominal:
                names.append(n)
                nominal[n] = v.nominal[n]
                if n in v.example:
                    example[n] = v.example[n]
        for n in v.spread_controllers:
            if n not in spread:
                spread_names.append(n)
                spread[n] = v.spread[n]
    return dataclasses.replace(first, controllers=tuple(names), nominal=nominal, example=example,
                               spread_controllers=tuple(spread_names), spread=spread, spread_labels=labels)


# --- the per-scenario table ----------------------------------------------------------

def _num(x: float) -> str:
    return "nan" if math.isnan(x) else ("inf" if math.isinf(x) and x > 0 else repr(float(x)))


def mean_over_runs(v: np.ndarray) -> float:
    """Mean over runs; NaN when a run lacks the value (a never-settled run fails, not drops out) or there is none."""
    return float(np.mean(v)) if v.size else math.nan


def max_over_runs(v: np.ndarray) -> float:
    """Largest over runs; NaN when a run lacks the value or there is none."""
    return math.nan if (v.size == 0 or np.any(np.isnan(v))) else float(np.max(v))


CSV_COLUMNS = ("plant", "controller", "scenario", "segment", "setpoint_change_m", "runs",
               "rise_time_s_mean", "rise_time_s_n", "overshoot_pct_mean", "overshoot_pct_max",
               "settling_time_s_mean", "settling_time_s_max", "settling_time_s_n", "error_pct_mean",
               "error_pct_max", "saturated_pct_max", "unstable_runs")
"""Columns of :func:`validation_csv`; the last two are per scenario (repeated on its segments)."""


def validation_csv(val: Validation) -> str:
    """One row per plant, controller, scenario and setpoint segment; SI units, full precision.

    Means are over the runs and NaN when a run lacks the value (``_n`` counts
    the runs that have it); maxima are NaN when a run lacks it.
    """
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    runs = [val.nominal[n] for n in val.controllers]
    for k in range(len(val.spread_labels)):
        runs += [val.spread[n][k] for n in val.spread_controllers]
    for pr in runs:
        for sm in pr.scenarios:
            for j in range(len(sm.segments)):
                rise, over, settle, err = (a[:, j] for a in (sm.rise_time_s, sm.overshoot_pct,
                                                               sm.settling_time_s, sm.error_pct))
                w.writerow([pr.plant, pr.controller, sm.scenario.name, str(j + 1), _num(sm.delta[j]),
                            str(len(pr.seeds)), _num(mean_over_runs(rise)), str(int(np.count_nonzero(np.isfinite(rise)))),
                            _num(mean_over_runs(over)), _num(max_over_runs(over)), _num(mean_over_runs(settle)), _num(max_over_runs(settle)),
                            str(int(np.count_nonzero(np.isfinite(settle)))), _num(mean_over_runs(err)), _num(max_over_runs(err)),
                            _num(max_over_runs(sm.saturated_pct)), str(int(np.count_nonzero(~sm.stable)))])
    return out.getvalue()
