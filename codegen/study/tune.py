"""``codegen tune``: search the buffered GPC's settings for the shortest settling that meets the requirements.

The search looks at the loop that matters: the physical simulator with the
network's jittering delays (the validation scenarios of
:mod:`codegen.study.campaign.validation`), not the design model. Candidates are the
buffered method (:func:`codegen.design.methods.buffer_settings`) with a T-filter
T = (1 − root·q⁻¹)^order and free horizons; the axes are ``[tune]``
(:class:`codegen.base.config.TuneSpec`). Three stages, all deterministic (fixed
seeds, a fixed candidate order, ties kept in that order):

1. *screen*: the grid of (hp_after_delay, λ, T root, T order) at the first
   hc, d_b and d − d_b of their axes, on the nominal plant with
   ``tune.screen_runs`` seeds, every validation scenario;
2. *refine*: around the ``tune.neighbourhood`` best, every (hc, d_b, d − d_b)
   of the axes, screened the same way;
3. *final*: the ``tune.finalists`` best, judged on the full validation
   (``compare.runs`` seeds) and the plant spread (``compare.spread``), with
   PI and Smith run once for the speed-up requirement.

A candidate's score is lexicographic: first the number of violated
constraints, each (scenario segment, requirement) pair one constraint —
rise and settling (means over the runs), overshoot and the error after
``error_time`` (worst run), the share at a voltage limit, and the
stability of each plant — over *every* scenario, not only the worst one
the verdict judges, so the small steps count even when a bound is out of
physical reach for the largest; a rise or settling bound the plant misses
even with the voltage at its limit (:mod:`codegen.study.campaign.feasibility`) is left
out for that scenario. Then the summed relative excess of the violated
ones ((value − bound)/bound, at most 10; a bound of 0 adds the share in %,
at most 10; 100 for an unstable plant), then the worst mean settling time:
settling is minimised subject to the requirements. The finalists add the
verdict's spread and speed-up requirements to the constraints.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from codegen.base.config import Config
from codegen.base.config_toml import config_to_toml
from codegen.design.methods import buffer_settings
from codegen.base.errors import CodegenError
from codegen.design.gpc import DesignError

__all__ = ["TuneError", "Candidate", "Scored", "TuneResult", "t_filter_of", "apply_candidate", "tune",
           "tuned_config_text"]


class TuneError(CodegenError):
    """No candidate of the search space gives a design."""


@dataclass(frozen=True)
class Candidate:
    """One point of the search space."""

    hc: int
    hp_after_delay: int
    lam: float
    t_root: float
    t_order: int
    buffer_delay: int
    design_delay_offset: int

    def text(self) -> str:
        return (f"hc = {self.hc}, hp = d + {self.hp_after_delay}, lambda = {self.lam:g}, "
                f"T = (1 - {self.t_root:g} q^-1)^{self.t_order}, d_b = {self.buffer_delay}, "
                f"d = d_b + {self.design_delay_offset}")


def t_filter_of(root: float, order: int) -> tuple[float, ...]:
    """The coefficients of (1 − root·q⁻¹)^order, lowest power first (exact binomial products in float64)."""
    t = np.array([1.0])
    for _ in range(int(order)):
        t = np.convolve(t, [1.0, -float(root)])
    return tuple(float(v) for v in t)


def apply_candidate(design: Config, c: Candidate) -> Config:
    """``design`` with the buffered method and the candidate's settings (λ per paper method kept)."""
    g = design.gpc
    keep = {key: (getattr(g, key) if getattr(g, key) >= 0 else g.lam)
            for key in ("lambda_average", "lambda_identification", "lambda_scheduled")}
    g = dataclasses.replace(
        g, horizon_rule="free", hc=c.hc, hi_after_delay=1, hp_after_delay=c.hp_after_delay, lam=c.lam,
        lambda_buffered=-1.0, t_filter=t_filter_of(c.t_root, c.t_order), buffer_delay=c.buffer_delay,
        buffered_design_delay=c.buffer_delay + c.design_delay_offset, **keep)
    return dataclasses.replace(design, gpc=g, codegen=dataclasses.replace(design.codegen, method="buffered"))


@dataclass(frozen=True)
class Scored:
    """A candidate and its verdict: failed requirements, total violation, worst mean settling [s]."""

    candidate: Candidate
    failed: int
    violation: float
    settling: float
    stage: str
    failed_names: tuple[str, ...] = ()

    @property
    def key(self) -> tuple[float, float, float]:
        return (self.failed, self.violation, self.settling if math.isfinite(self.settling) else math.inf)


@dataclass(frozen=True)
class TuneResult:
    """The winner, its configs and report, and every candidate scored (in evaluation order)."""

    best: Scored
    config: Config
    report: object  # codegen.study.campaign.requirements.RequirementsReport of the winner
    screened: tuple[Scored, ...]
    finals: tuple[Scored, ...]


_CAP = 10.0  # one requirement adds at most this: a physically out-of-reach bound must not hide the others
_UNSTABLE = 100.0  # an unstable plant, or a metric that never happens (never settles, never rises)


def _violation(checks) -> tuple[int, float, tuple[str, ...]]:
    from codegen.study.campaign.requirements import FAIL

    failed, total, names = 0, 0.0, []
    for c in checks:
        if c.status != FAIL:
            continue
        failed += 1
        names.append(c.name)
        if c.key == "stability" or not math.isfinite(c.value):
            total += _UNSTABLE
        elif c.bound > 0:
            rel = (c.value - c.bound) / c.bound if c.upper else (c.bound - c.value) / c.bound
            total += min(rel, _CAP)
        else:
            total += min(c.value, _CAP)  # a bound of 0 (no sample at a limit): the share in %
    return failed, total, tuple(names)


def _worst_settling(val, name: str) -> float:
    worst = 0.0
    for sm in val.nominal[name].scenarios:
        if not sm.scenario.step_like:
            continue
        for j in range(sm.settling_time_s.shape[1]):
            v = sm.settling_time_s[:, j]
            m = float(np.mean(v)) if np.all(np.isfinite(v)) else math.inf
            worst = max(worst, m)
    return worst


def _excess(value: float, bound: float) -> float:
    """Relative excess over an upper bound, capped; an undefined value counts as unstable; inf is not checked."""
    if math.isinf(bound):
        return 0.0
    if not math.isfinite(value):
        return _UNSTABLE
    if value <= bound:
        return 0.0
    return min((value - bound) / bound, _CAP) if bound > 0 else min(value, _CAP)


def _scenario_terms(val, name: str, spec, limits: dict) -> tuple[int, float]:
    """(violated constraints, their summed capped excess) of every scenario and segment, not only the worst.

    Each (scenario segment, requirement) is one constraint: rise and
    settling (means over the runs), overshoot and the error after
    ``error_time`` (worst run), the share at a voltage limit (worst run),
    and the stability of each plant. A rise or settling bound that the
    plant misses even with the voltage at its limit (``limits``:
    :func:`codegen.study.campaign.feasibility.limit_responses`) is left out for that
    scenario: no candidate can meet it, so it must not steer the search.
    """
    count, total = 0, 0.0

    def term(value: float, bound: float) -> None:
        nonlocal count, total
        e = _excess(value, bound)
        if e > 0.0:
            count, total = count + 1, total + e

    for pr in [val.nominal[name]] + list(val.spread.get(name, ())):
        bad = sum(1 for sm in pr.scenarios if not np.all(sm.stable))
        count, total = count + bad, total + _UNSTABLE * bad
    for sm in val.nominal[name].scenarios:
        lim = limits.get(sm.scenario.name)
        for j in range(sm.overshoot_pct.shape[1]):
            term(float(np.max(sm.overshoot_pct[:, j])), spec.overshoot_max_pct)
            term(float(np.max(sm.error_pct[:, j])), spec.error_max_pct)
            if sm.scenario.step_like:
                rise, settle = float(np.mean(sm.rise_time_s[:, j])), float(np.mean(sm.settling_time_s[:, j]))
                if lim is None or lim.rise <= spec.rise_time_max or not math.isfinite(rise):
                    term(rise, spec.rise_time_max)
                if lim is None or lim.t90 <= spec.settling_time_max or not math.isfinite(settle):
                    term(settle, spec.settling_time_max)
        term(float(np.max(sm.saturated_pct)), spec.saturated_max_pct)
    return count, total


_VERDICT_ONLY = ("robust_overshoot_max_pct", "robust_settling_max", "speedup_min")


def _axis(values: Sequence[float]) -> list[int]:
    return [int(v) for v in values]


def _grid(cfg: Config, base_bd: int) -> tuple[list[Candidate], Callable[[Candidate], list[Candidate]]]:
    t = cfg.tune
    bds = [base_bd if v < 0 else int(v) for v in t.buffer_delay]
    hc0, bd0, off0 = int(t.hc[0]), bds[0], int(t.design_delay_offset[0])
    first = [Candidate(hc0, hp, float(lam), float(root), order, bd0, off0)
             for hp, lam, root, order in itertools.product(_axis(t.hp_after_delay), t.lam, t.t_root,
                                                          _axis(t.t_order))]

    def around(c: Candidate) -> list[Candidate]:
        return [dataclasses.replace(c, hc=hc, buffer_delay=bd, design_delay_offset=off)
                for hc, bd, off in itertools.product(_axis(t.hc), bds, _axis(t.design_delay_offset))]
    return first, around


def tune(cfg: Config, design: Config, *, progress: Callable[[str, int, int], None] | None = None) -> TuneResult:
    """Search ``cfg.tune`` for the buffered design of ``design`` that best meets ``cfg.requirements``.

    Parameters
    ----------
    cfg : Config
        The design config: plant, network, requirements, validation
        scenarios, spread and the search space ``[tune]``.
    design : Config
        The identified design (model, actuator, PI settings) the candidates
        are built from.
    progress : callable(stage, done, total), optional
        Called after each candidate.

    Returns
    -------
    TuneResult

    Raises
    ------
    TuneError
        When no candidate of the space gives a design.
    """
    from codegen.study.campaign.requirements import judge_controller
    from codegen.study.campaign.validation import merge_validations, validate

    from codegen.study.campaign.feasibility import limit_responses

    spec = cfg.requirements
    # The validation runs cfg's network; the buffered settings (d_b = the τ_sc bound) must follow it.
    design = dataclasses.replace(design, network=cfg.network)
    limits = limit_responses(cfg, design)
    base_bd, _ = buffer_settings(dataclasses.replace(design, gpc=dataclasses.replace(design.gpc, buffer_delay=-1)))
    first, around = _grid(cfg, base_bd)
    screen_cfg = dataclasses.replace(cfg, compare=dataclasses.replace(cfg.compare, runs=cfg.tune.screen_runs))
    seen: dict[Candidate, Scored] = {}
    order: list[Scored] = []

    def screen(cands: list[Candidate], stage: str) -> None:
        todo = [c for c in dict.fromkeys(cands) if c not in seen]
        for i, c in enumerate(todo):
            try:
                val = validate(screen_cfg, apply_candidate(design, c), names=("gpc_tuned",), spread=False)
            except DesignError:
                val = None
            if val is None:
                s = Scored(c, 10**6, math.inf, math.inf, stage, ("design",))
            else:
                _, _, names = _violation(judge_controller(val, "gpc_tuned", spec))
                count, total = _scenario_terms(val, "gpc_tuned", spec, limits)
                s = Scored(c, count, total, _worst_settling(val, "gpc_tuned"), stage, names)
            seen[c] = s
            order.append(s)
            if progress is not None:
                progress(stage, i + 1, len(todo))

    def ranked() -> list[Scored]:
        ok = [s for s in seen.values() if s.failed < 10**6]
        return sorted(ok, key=lambda s: s.key)

    screen(first, "screen")
    if not ranked():
        raise TuneError("tune: no candidate of [tune] gives a stable design; widen lambda or hp_after_delay")
    for best in ranked()[:cfg.tune.neighbourhood]:
        screen(around(best.candidate), "refine")

    baselines = validate(cfg, design, names=("pi", "smith"), spread=True)
    finals: list[tuple[Scored, Config, object]] = []
    top = ranked()[:cfg.tune.finalists]
    for i, s in enumerate(top):
        cand_cfg = apply_candidate(design, s.candidate)
        val = merge_validations(validate(cfg, cand_cfg, names=("gpc_tuned",), spread=True), baselines)
        from codegen.study.campaign.requirements import judge

        rep = judge(val, spec)
        checks = rep.checks["gpc_tuned"]
        _, _, names = _violation(checks)
        count, total = _scenario_terms(val, "gpc_tuned", spec, limits)
        extra = _violation([c for c in checks if c.key in _VERDICT_ONLY])
        failed, total = count + extra[0], total + extra[1]
        finals.append((Scored(s.candidate, failed, total, _worst_settling(val, "gpc_tuned"), "final", names),
                       cand_cfg, rep))
        if progress is not None:
            progress("final", i + 1, len(top))
    best, best_cfg, best_rep = min(finals, key=lambda f: f[0].key)
    return TuneResult(best=best, config=best_cfg, report=dataclasses.replace(best_rep, limits=limits), screened=tuple(order),
                      finals=tuple(f[0] for f in finals))


def tuned_config_text(res: TuneResult, cfg: Config, design: Config) -> str:
    """TOML of the winner with a header saying how it was found."""
    b = res.best
    verdict = ("meets every requirement" if not b.failed_names else
               f"misses {len(b.failed_names)} requirement(s) of the verdict: {', '.join(b.failed_names)}")
    verdict += f" ({b.failed} scenario constraints violated)"
    header = (
        f"Tuned by codegen tune from {design.source} against the [requirements] of {cfg.source}:\n"
        f"buffered method, {b.candidate.text()}.\n"
        f"{len(res.screened)} candidates screened on the physical simulator with the network's delays\n"
        f"({cfg.tune.screen_runs} seeds), {len(res.finals)} judged on the full validation and the spread;\n"
        f"the winner {verdict}. The paper's three methods keep the paper's horizon rule\n"
        f"and their own lambda (lambda_average, lambda_identification, lambda_scheduled)."
    )
    return config_to_toml(res.config, header=header)
