"""Requirements: judge the validation runs against ``[requirements]``, the verdict table and the slow-design warning.

Which config's requirements apply: ``codegen compare`` judges every
controller against the ``[requirements]`` of the ``--config`` given on the
command line (the design config), and runs the validation scenarios and the
plant spread of that config's ``[compare]`` and ``[compare.spread]``; the
identified config (``--identified``, default ``<config>_identified.toml``)
supplies only the controllers under test and its ``codegen.method`` (which
one is *configured*). Its own ``[requirements]`` and ``[compare.spread]``
tables, if it has any, are not used.

What each requirement measures (per controller, the worst case over the
scenarios of :mod:`codegen.study.campaign.validation`; a bound of ``inf`` is not checked):

==============================  ============================================================================
``rise_time_max``               10–90 % rise time, mean over the runs, worst setpoint step (the steps and the
                                sequence's segments; not the ramp)
``overshoot_max_pct``           overshoot, worst run, worst segment of any scenario (the ramp included)
``settling_time_max``           2 % settling time, mean over the runs, worst setpoint step
``error_max_pct``               |r − y| ``error_time`` s after each setpoint change (for the ramp: after r
                                reaches its final value), in % of the change, worst run and segment
``saturated_max_pct``           share of samples with the sent voltage at an actuator limit, worst run
stability                       every run of every scenario stable (:mod:`codegen.study.campaign.validation`) on the
                                nominal plant and, where the spread ran, on every spread plant
``robust_overshoot_max_pct``    overshoot over the spread plants, worst run
``robust_settling_max``         2 % settling, mean over the runs, worst spread plant and setpoint step
``speedup_min``                 (best of PI's and Smith's mean settling) / (the controller's mean settling),
                                worst of the step scenarios (steps up and down), nominal plant
==============================  ============================================================================

A mean over runs in which one run never settles (or never reaches 90 %) is
undefined and fails; a speed-up of a controller that never settles is 0,
and one against baselines that both never settle is ∞. The spread runs
only the configured controller, PI and Smith; for the others the spread
rows read "not run" (as do all of them without a physical simulator).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from codegen.base.config import Config, RequirementsSpec
from codegen.study.campaign.validation import (PlantRun, Validation, max_over_runs, mean_over_runs, validate,
                                               validation_csv)

__all__ = [
    "REQUIREMENTS",
    "PASS",
    "FAIL",
    "NOT_CHECKED",
    "NOT_RUN",
    "Check",
    "RequirementsReport",
    "judge_controller",
    "judge",
    "evaluate",
    "with_limits",
    "out_of_reach",
    "verdict_markdown",
    "requirements_markdown",
    "summary_line",
    "failure_message",
    "requirements_files",
]

PASS, FAIL, NOT_CHECKED, NOT_RUN = "pass", "fail", "not checked", "not run"


@dataclass(frozen=True)
class _Req:
    key: str  # RequirementsSpec field, or "stability"
    title: str
    unit: str
    scale: float
    upper: bool  # True: value <= bound passes; False: value >= bound passes


REQUIREMENTS = (
    _Req("rise_time_max", "rise 10–90 % (mean)", "ms", 1e3, True),
    _Req("overshoot_max_pct", "overshoot (worst run)", "%", 1.0, True),
    _Req("settling_time_max", "settling 2 % (mean)", "ms", 1e3, True),
    _Req("error_max_pct", "error after error_time (worst run)", "% of step", 1.0, True),
    _Req("saturated_max_pct", "at a voltage limit (worst run)", "% of samples", 1.0, True),
    _Req("stability", "stable on every plant", "plants unstable", 1.0, True),
    _Req("robust_overshoot_max_pct", "spread: overshoot (worst run)", "%", 1.0, True),
    _Req("robust_settling_max", "spread: settling 2 % (worst mean)", "ms", 1e3, True),
    _Req("speedup_min", "settling speed-up over best of PI, Smith", "×", 1.0, False),
)
"""The rows of the verdict, in order."""


@dataclass(frozen=True)
class Check:
    """One requirement of one controller: bound, measured worst value, where, verdict."""

    key: str
    title: str
    unit: str
    scale: float
    upper: bool
    bound: float
    value: float
    worst: str
    status: str  # "pass", "fail", "not checked" (bound inf) or "not run"
    of: int = 0  # stability: plants judged

    @property
    def name(self) -> str:
        """How a message names it: ``requirements.<field>``, or "stability"."""
        return "stability" if self.key == "stability" else f"requirements.{self.key}"

    def value_text(self, show_unit: bool = True) -> str:
        if self.status == NOT_RUN:
            return "not run"
        if self.key == "stability":
            return f"{int(self.value)} of {self.of}"
        return _fmt(self.value, self.scale, self.unit, show_unit)

    def bound_text(self) -> str:
        if self.key == "stability":
            return "0"
        if math.isinf(self.bound):
            return "inf (not checked)"
        return ("≤ " if self.upper else "≥ ") + _fmt(self.bound, self.scale, self.unit, show_unit=False)


def _fmt(v: float, scale: float, unit: str, show_unit: bool = True) -> str:
    if math.isnan(v):
        return "never" if unit == "ms" else "n/a"
    if math.isinf(v):
        return "∞" if v > 0 else "−∞"
    text = f"{v * scale:.3g}"
    if not show_unit:
        return text
    return text + "×" if unit == "×" else f"{text} {unit}"


def _worst(items: Iterable[tuple[float, str]], upper: bool) -> tuple[float, str]:
    """The worst (value, where): largest for an upper bound, smallest for a lower one; NaN is worst."""
    best: tuple[float, str] | None = None
    for v, where in items:
        if best is None:
            best = (v, where)
            continue
        b = best[0]
        if math.isnan(b):
            continue
        if math.isnan(v) or (v > b if upper else v < b):
            best = (v, where)
    return best if best is not None else (math.nan, "")


def _prefix(pr: PlantRun, spread: bool) -> str:
    return f"{pr.plant} / " if spread else ""


def _segments(pr: PlantRun, metric: str, how: Callable[[np.ndarray], float], step_like_only: bool,
              spread: bool = False):
    for sm in pr.scenarios:
        if step_like_only and not sm.scenario.step_like:
            continue
        arr = getattr(sm, metric)
        for j in range(len(sm.segments)):
            yield how(arr[:, j]), _prefix(pr, spread) + sm.segment_name(j)


def _check(req: _Req, bound: float, value: float, worst: str, of: int = 0) -> Check:
    if math.isinf(bound) and req.key != "stability":
        status = NOT_CHECKED
    elif req.upper:
        status = PASS if value <= bound else FAIL
    else:
        status = PASS if value >= bound else FAIL
    return Check(req.key, req.title, req.unit, req.scale, req.upper, bound, value, worst, status, of)


def _not_run(req: _Req, bound: float) -> Check:
    return Check(req.key, req.title, req.unit, req.scale, req.upper, bound, math.nan, "", NOT_RUN)


def _speedups(val: Validation, name: str):
    nom = val.nominal
    for k, sm in enumerate(nom[name].scenarios):
        if sm.scenario.kind != "step":
            continue
        c = mean_over_runs(sm.settling_time_s[:, 0])
        base = [v for v in (mean_over_runs(nom[b].scenarios[k].settling_time_s[:, 0]) for b in ("pi", "smith"))
                if not math.isnan(v)]
        if math.isnan(c):
            s = 0.0
        elif not base:
            s = math.inf
        else:
            s = min(base) / c
        yield s, sm.scenario.name


def judge_controller(val: Validation, name: str, spec: RequirementsSpec) -> tuple[Check, ...]:
    """The :data:`REQUIREMENTS` rows of one controller."""
    nom = val.nominal[name]
    spread = val.spread.get(name, ())
    by = {r.key: r for r in REQUIREMENTS}
    out = []

    def add(key, items):
        req = by[key]
        v, where = _worst(items, req.upper)
        out.append(_check(req, getattr(spec, key), v, where))

    add("rise_time_max", _segments(nom, "rise_time_s", mean_over_runs, True))
    add("overshoot_max_pct", _segments(nom, "overshoot_pct", max_over_runs, False))
    add("settling_time_max", _segments(nom, "settling_time_s", mean_over_runs, True))
    add("error_max_pct", _segments(nom, "error_pct", max_over_runs, False))
    add("saturated_max_pct", ((max_over_runs(sm.saturated_pct), sm.scenario.name) for sm in nom.scenarios))
    plants = [nom, *spread]
    bad = [p.plant for p in plants if not p.stable]
    out.append(_check(by["stability"], 0.0, float(len(bad)), ", ".join(bad), of=len(plants)))
    if spread:
        add("robust_overshoot_max_pct",
            (x for pr in spread for x in _segments(pr, "overshoot_pct", max_over_runs, False, spread=True)))
        add("robust_settling_max",
            (x for pr in spread for x in _segments(pr, "settling_time_s", mean_over_runs, True, spread=True)))
    else:
        out.append(_not_run(by["robust_overshoot_max_pct"], spec.robust_overshoot_max_pct))
        out.append(_not_run(by["robust_settling_max"], spec.robust_settling_max))
    if "pi" in val.nominal and "smith" in val.nominal:
        add("speedup_min", _speedups(val, name))
    else:  # a validation of other controllers only (see codegen.study.campaign.validation.merge_validations)
        out.append(_not_run(by["speedup_min"], spec.speedup_min))
    return tuple(out)


@dataclass(frozen=True)
class RequirementsReport:
    """The validation runs and every controller's checks against one :class:`RequirementsSpec`."""

    validation: Validation
    spec: RequirementsSpec
    checks: dict[str, tuple[Check, ...]]
    # Step scenario → the plant's response with the voltage at its limit (codegen.study.campaign.feasibility).
    limits: dict = dataclasses.field(default_factory=dict)

    @property
    def configured(self) -> str:
        return self.validation.configured

    def failed(self, name: str | None = None) -> list[Check]:
        """The failed checks of ``name`` (default: the configured controller), in row order."""
        return [c for c in self.checks[name or self.configured] if c.status == FAIL]


def judge(val: Validation, spec: RequirementsSpec) -> RequirementsReport:
    """Judge every controller of ``val``."""
    return RequirementsReport(val, spec, {n: judge_controller(val, n, spec) for n in val.controllers})


def evaluate(cfg: Config, design: Config | None = None, *, runs=None,
             progress: Callable[[int, int], None] | None = None) -> RequirementsReport:
    """:func:`codegen.study.campaign.validation.validate`, then :func:`judge` against ``cfg.requirements``.

    On the physical plant the report also holds, per step scenario, the
    plant's response with the voltage at its limit (what the actuator allows).
    """
    rep = judge(validate(cfg, design, runs=runs, progress=progress), cfg.requirements)
    return with_limits(rep, cfg, design)


def with_limits(rep: RequirementsReport, cfg: Config, design: Config | None) -> RequirementsReport:
    """``rep`` with :func:`codegen.study.campaign.feasibility.limit_responses` when it ran on the physical plant."""
    if design is None or rep.validation.plant_kind != "physical":
        return rep
    from codegen.study.campaign.feasibility import limit_responses

    return dataclasses.replace(rep, limits=limit_responses(cfg, design))


# --- text ------------------------------------------------------------------------

_MARK = {PASS: " ✓", FAIL: " ✗", NOT_CHECKED: " (not checked)", NOT_RUN: ""}


def _cell(c: Check) -> str:
    if c.status == NOT_RUN:
        return "—"
    return c.value_text(show_unit=False) + _MARK[c.status]


def _row_title(c: Check, val: Validation) -> str:
    if c.key == "error_max_pct":
        return f"error {val.error_time * 1e3:g} ms after a change (worst run) [% of step]"
    return f"{c.title} [{c.unit}]"


def verdict_markdown(rep: RequirementsReport) -> str:
    """One table: rows the requirements, columns the controllers, cells the measured value with ✓/✗."""
    val = rep.validation
    names = val.controllers
    head = [f"{n} (configured)" if n == val.configured else n for n in names]
    lines = ["| requirement | bound | " + " | ".join(head) + " |",
             "| --- | --- |" + " ---: |" * len(names)]
    for k, req in enumerate(REQUIREMENTS):
        first = rep.checks[names[0]][k]
        bound = first.bound_text() if req.key != "stability" else "0 unstable"
        cells = [_cell(rep.checks[n][k]) for n in names]
        lines.append(f"| {_row_title(first, val)} | {bound} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summary_line(rep: RequirementsReport) -> str:
    """One line: how many requirements the configured controller meets, and which it misses."""
    checks = rep.checks[rep.configured]
    judged = [c for c in checks if c.status in (PASS, FAIL)]
    failed = [c for c in judged if c.status == FAIL]
    text = (f"requirements: {rep.configured} (configured) meets {len(judged) - len(failed)} of {len(judged)} "
            f"checked on the {rep.validation.plant_kind} plant")
    if failed:
        text += "; misses " + ", ".join(c.key for c in failed)
    skipped = [c.key for c in checks if c.status in (NOT_CHECKED, NOT_RUN)]
    if skipped:
        text += "; not checked: " + ", ".join(skipped)
    return text


def failure_message(rep: RequirementsReport) -> str | None:
    """One line naming the configured controller's first failed requirement, or None when it meets them all."""
    failed = rep.failed()
    if not failed:
        return None
    c = failed[0]
    if c.key == "stability":
        return (f"{rep.configured} misses the stability requirement: unstable on {int(c.value)} of {c.of} "
                f"plant(s) ({c.worst})")
    if math.isnan(c.value):
        why = {"rise_time_max": "a run never reaches 90 %", "settling_time_max": "a run never settles",
               "robust_settling_max": "a run never settles"}.get(c.key, "a run is not finite")
        return f"{rep.configured} misses {c.name}: {c.title} is undefined, {why} (worst: {c.worst})"
    op = ">" if c.upper else "<"
    return (f"{rep.configured} misses {c.name}: {c.title} {c.value_text()} {op} "
            f"{_fmt(c.bound, c.scale, c.unit)} (worst: {c.worst})")


def _stable_table(val: Validation) -> list[str]:
    names = val.spread_controllers
    lines = ["| plant | " + " | ".join(names) + " |", "| --- |" + " --- |" * len(names)]
    for k, label in enumerate(val.spread_labels):
        cells = []
        for n in names:
            pr = val.spread[n][k]
            over = _worst(_segments(pr, "overshoot_pct", max_over_runs, False), True)[0]
            settle = _worst(_segments(pr, "settling_time_s", mean_over_runs, True), True)[0]
            state = "stable" if pr.stable else f"**unstable** ({pr.unstable_runs} runs)"
            cells.append(f"{state}, overshoot {_fmt(over, 1.0, '%')}, settling {_fmt(settle, 1e3, 'ms')}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def out_of_reach(rep: RequirementsReport) -> list[str]:
    """``requirement: scenario (limit response)`` for each step whose bound the voltage-at-the-limit response misses."""
    spec, out = rep.spec, []
    for key, bound, attr in (("rise_time_max", spec.rise_time_max, "rise"),
                             ("settling_time_max", spec.settling_time_max, "t90")):
        if math.isinf(bound):
            continue
        miss = [f"{name} ({_fmt(getattr(lim, attr), 1e3, 'ms')}{' to 90 %' if attr == 't90' else ''})"
                for name, lim in rep.limits.items() if getattr(lim, attr) > bound]
        if miss:
            out.append(f"requirements.{key} ≤ {_fmt(bound, 1e3, 'ms')} for " + ", ".join(miss))
    return out


def _per_scenario(rep: RequirementsReport) -> list[str]:
    """The configured controller scenario by scenario, beside what the actuator limits allow."""
    val, name = rep.validation, rep.validation.configured
    lines = [f"## {name} per scenario (nominal plant)", "",
             "Mean over the runs for rise and settling, worst run otherwise. *Voltage at the limit*: the plant's "
             "response from rest with u held at the limit in the step's direction and no network "
             "(codegen.study.campaign.feasibility): its 10–90 % rise, and when it reaches 90 %.", "",
             "| scenario | rise [ms] | overshoot [%] | settling [ms] | error [% of step] | at a limit [%] | "
             "voltage at the limit: rise / 90 % at [ms] |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for sm in val.nominal[name].scenarios:
        for j in range(sm.overshoot_pct.shape[1]):
            title = sm.segment_name(j)
            rise = _fmt(mean_over_runs(sm.rise_time_s[:, j]), 1e3, "ms", False) if sm.scenario.step_like else "—"
            settle = _fmt(mean_over_runs(sm.settling_time_s[:, j]), 1e3, "ms", False) if sm.scenario.step_like else "—"
            lim = rep.limits.get(sm.scenario.name) if len(sm.segments) == 1 else None
            lim_text = (f"{_fmt(lim.rise, 1e3, 'ms', False)} / {_fmt(lim.t90, 1e3, 'ms', False)}"
                        if lim is not None else "—")
            lines.append(f"| {title} | {rise} | {_fmt(max_over_runs(sm.overshoot_pct[:, j]), 1.0, '%', False)} | {settle} | "
                         f"{_fmt(max_over_runs(sm.error_pct[:, j]), 1.0, '%', False)} | "
                         f"{_fmt(max_over_runs(sm.saturated_pct), 1.0, '%', False)} | {lim_text} |")
    return lines + [""]


def requirements_markdown(rep: RequirementsReport) -> str:
    """requirements.md: what ran, the verdict table, the summary, then each controller's rows in detail."""
    val = rep.validation
    where = ("physical simulator of the design config's plant, identified design" if val.plant_kind == "physical"
             else "ARX model of the design config (no physical simulator: no plant spread)")
    lines = [
        "# Requirements",
        "",
        f"Requirements of `{val.config_name}`; controllers of `{val.design_name}` "
        f"(configured: `{val.configured}`); plant: {where}.",
        "Scenarios (each setpoint held from the operating point of the plant): "
        + ", ".join(f"`{s.name}`" for s in val.scenarios) + ".",
        f"Nominal plant: every controller, {len(val.seeds)} network seed(s) "
        f"{val.seeds[0]}…{val.seeds[-1]}.",
    ]
    if val.spread_labels:
        lines.append(f"Plant spread ±{val.spread_percent:g} %: {len(val.spread_labels)} plants "
                     f"({', '.join(val.spread_labels)}), controllers {', '.join(val.spread_controllers)}, "
                     f"{len(val.spread_seeds)} seed(s) each.")
    else:
        lines.append("Plant spread: not run.")
    lines += [
        "A run is stable when y and u stay finite and, over the last 10 % of every setpoint segment, u is at a "
        "voltage limit in fewer than half the samples and |r − y| never exceeds the larger of the segment's "
        "setpoint change and its error at the segment's start.",
        "Means over runs are undefined (and fail) when a run never reaches 90 % or never settles. "
        "A bound of inf is not checked.",
        "",
        verdict_markdown(rep).rstrip("\n"),
        "",
        summary_line(rep) + ".",
        "",
    ]
    reach = out_of_reach(rep)
    if reach:
        lines += ["Out of the actuator's reach (the plant is slower even with the voltage held at its limit, "
                  "no network; codegen.study.campaign.feasibility): " + "; ".join(reach) + ".", ""]
    lines += _per_scenario(rep)
    for n in val.controllers:
        lines += [f"## {n}" + (" (configured)" if n == val.configured else ""), "",
                  "| requirement | bound | measured | worst case | verdict |", "| --- | --- | ---: | --- | --- |"]
        for c in rep.checks[n]:
            lines.append(f"| {c.name} | {c.bound_text()} | {c.value_text()} | {c.worst or '—'} | {c.status} |")
        lines.append("")
    if val.spread_labels:
        lines += ["## Spread plants", "", "Worst overshoot (any run) and worst mean settling per plant.", ""]
        lines += _stable_table(val) + [""]
    return "\n".join(lines)


def requirements_files(rep: RequirementsReport, out_dir: Path | str) -> dict[Path, bytes | str]:
    """requirements.md, validation.csv and, on the physical plant, fig7_physical.png / fig8_physical.png."""
    out = Path(out_dir)
    files: dict[Path, bytes | str] = {out / "requirements.md": requirements_markdown(rep),
                                      out / "validation.csv": validation_csv(rep.validation)}
    if rep.validation.plant_kind == "physical":
        from codegen.study.compare_figures import validation_figures

        for name, data in validation_figures(rep.validation).items():
            files[out / name] = data
    return files


# --- the slow-design warning ---------------------------------------------------------



