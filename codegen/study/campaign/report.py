"""The campaign report: per variant and network case, the share of runs meeting each requirement, distributions, worst runs, figures.

Each row (one closed-loop run) is judged against the spec's per-run bounds
(a bound of inf is not checked):

==================  ===========================================================================
``rise``            10–90 % rise, worst setpoint segment ≤ ``rise_time_max`` (step scenarios and
                    the sequence; not the ramp)
``overshoot``       overshoot, worst segment ≤ ``overshoot_max_pct``
``settling``        2 % settling, worst segment ≤ ``settling_time_max`` (as rise)
``error``           |r − y| ``error_time`` after each change ≤ ``error_max_pct`` of the change
``final_error``     |r − y| at the end of each segment ≤ ``final_error_max_pct`` of the change
``saturated``       share of samples at a voltage limit ≤ ``saturated_max_pct``
``stable``          the run is stable (:mod:`codegen.study.campaign.validation`) and the plant has a rest
                    state at u0 (a draw in the valve's chatter band has none)
==================  ===========================================================================

An undefined value (a segment that never reaches 90 % or never settles)
fails. A draw *passes* a variant on a network case when every scenario's
run passes every requirement. Distributions are over the rows where the
metric is defined (rise and settling: step scenarios only): mean, sample
standard deviation, the 1/5/50/95/99 % quantiles (linear interpolation).
Figures: each ``report.metrics`` metric against each drawn parameter (per
variant and draw, the worst over scenarios and network cases), and the
pass/fail map over the two ``report.map`` parameters (per variant, a draw
passes when it passes on every network case).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.study.campaign.chunks import METRICS
from codegen.study.campaign.plan import CampaignPlan
from codegen.study.campaign.spread import spread_base

__all__ = ["REQUIREMENTS", "QUANTILES", "judge_rows", "summary_csv", "report_markdown", "report_figures",
           "report_files", "summary_lines"]

QUANTILES = (0.01, 0.05, 0.5, 0.95, 0.99)


@dataclass(frozen=True)
class _Req:
    key: str
    metric: str
    bound: str  # CampaignRequirements field
    title: str
    scale: float
    unit: str
    step_only: bool = False


REQUIREMENTS = (
    _Req("rise", "rise_time_s", "rise_time_max", "rise 10–90 %", 1e3, "ms", True),
    _Req("overshoot", "overshoot_pct", "overshoot_max_pct", "overshoot", 1.0, "%"),
    _Req("settling", "settling_time_s", "settling_time_max", "settling 2 %", 1e3, "ms", True),
    _Req("error", "error_pct", "error_max_pct", "error after error_time", 1.0, "% of step"),
    _Req("final_error", "final_error_pct", "final_error_max_pct", "final error", 1.0, "% of step"),
    _Req("saturated", "saturated_pct", "saturated_max_pct", "at a voltage limit", 1.0, "% of samples"),
    _Req("stable", "stable", "", "stable", 1.0, ""),
)
"""The per-run requirements, in report order."""

_METRIC_UNITS = {"rise_time_s": (1e3, "ms"), "overshoot_pct": (1.0, "%"), "settling_time_s": (1e3, "ms"),
                 "error_pct": (1.0, "% of step"), "final_error_pct": (1.0, "% of step"),
                 "saturated_pct": (1.0, "%"), "max_abs_u_V": (1.0, "V"), "iae_m_s": (1e6, "mm·ms")}


def judge_rows(plan: CampaignPlan, rows: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per requirement key (and ``"all"``): (applicable, passed) boolean arrays over the rows."""
    spec, req = plan.spec, plan.spec.requirements
    step_like = {sc.name: sc.step_like for sc in spec.scenarios}
    is_step = np.array([step_like[s] for s in rows["scenario"]], dtype=bool)
    n = is_step.size
    out = {}
    all_ok = np.ones(n, dtype=bool)
    for r in REQUIREMENTS:
        if r.key == "stable":
            app = np.ones(n, dtype=bool)
            ok = rows["stable"] & rows["equilibrium"]
        else:
            bound = getattr(req, r.bound)
            checked = math.isfinite(bound) and not (r.key == "error" and not math.isfinite(req.error_time))
            app = (is_step if r.step_only else np.ones(n, dtype=bool)) & checked
            with np.errstate(invalid="ignore"):
                ok = rows[r.metric] <= bound  # NaN (undefined) fails
        ok = ok & app
        out[r.key] = (app, ok)
        all_ok &= ok | ~app
    out["all"] = (np.ones(n, dtype=bool), all_ok)
    return out


def _groups(rows: dict, keys: tuple[str, ...]) -> list[tuple[tuple, np.ndarray]]:
    """(key values, row indices) in order of first appearance."""
    order: dict[tuple, list[int]] = {}
    cols = [rows[k] for k in keys]
    for i, key in enumerate(zip(*cols)):
        order.setdefault(key, []).append(i)
    return [(k, np.array(v, dtype=np.int64)) for k, v in order.items()]


def _stats(v: np.ndarray) -> tuple[int, float, float, tuple[float, ...]]:
    ok = v[np.isfinite(v)]
    if ok.size == 0:
        return 0, math.nan, math.nan, (math.nan,) * len(QUANTILES)
    if ok.size == 1:
        std = math.nan
    elif np.all(ok == ok[0]):
        std = 0.0
    else:
        std = float(np.std(ok, ddof=1))
    return int(ok.size), float(np.mean(ok)), std, tuple(float(q) for q in np.quantile(ok, QUANTILES))


def _draw_pass(rows: dict, ok: np.ndarray, idx: np.ndarray, by: tuple[str, ...] = ("run",)) -> tuple[int, int]:
    """(draws passing every row of theirs among ``idx``, draws)."""
    passed: dict[tuple, bool] = {}
    for i in idx:
        key = tuple(rows[k][i] for k in by)
        passed[key] = passed.get(key, True) and bool(ok[i])
    return sum(passed.values()), len(passed)


def _num(x: float) -> str:
    return "nan" if math.isnan(x) else ("inf" if math.isinf(x) else repr(float(x)))


def summary_csv(plan: CampaignPlan, rows: dict) -> str:
    """One row per variant, network case and scenario: shares per requirement, then each metric's statistics."""
    judged = judge_rows(plan, rows)
    keys = [r.key for r in REQUIREMENTS] + ["all"]
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    head = ["variant", "controller", "network", "scenario", "runs"] + [f"share_{k}" for k in keys]
    for m in METRICS:
        head += [f"{m}_n", f"{m}_mean", f"{m}_std"] + [f"{m}_q{round(q * 100):02d}" for q in QUANTILES]
    w.writerow(head)
    for (v, c, s), idx in _groups(rows, ("variant", "network", "scenario")):
        line = [v, rows["controller"][idx[0]], c, s, str(idx.size)]
        for k in keys:
            app, ok = judged[k]
            na = int(np.count_nonzero(app[idx]))
            line.append(_num(np.count_nonzero(ok[idx]) / na) if na else "")
        for m in METRICS:
            n, mean, std, qs = _stats(rows[m][idx])
            line += [str(n), _num(mean), _num(std)] + [_num(q) for q in qs]
        w.writerow(line)
    return out.getvalue()


def _pct(k: int, n: int) -> str:
    return "—" if n == 0 else f"{100.0 * k / n:.1f} %"


def _val(v: float, scale: float) -> str:
    if math.isnan(v):
        return "never"
    return f"{v * scale:.3g}"


def _worst_row(rows: dict, r: _Req, idx: np.ndarray, app: np.ndarray) -> tuple[str, str]:
    """(value, run id) of the worst applicable row: undefined first, then the largest value."""
    sel = idx[app[idx]]
    if sel.size == 0:
        return "—", ""
    if r.key == "stable":
        bad = sel[~(rows["stable"][sel] & rows["equilibrium"][sel])]
        if bad.size == 0:
            return "all stable", ""
        return f"{bad.size} unstable", str(rows["run_id"][bad[0]])
    v = rows[r.metric][sel]
    nan = np.flatnonzero(np.isnan(v))
    k = int(nan[0]) if nan.size else int(np.argmax(v))
    return _val(float(v[k]), r.scale), str(rows["run_id"][sel[k]])


def _dist_rule(d) -> str:
    if d.kind == "uniform":
        return f"uniform ±{d.value:g} %"
    if d.kind == "normal":
        return f"normal σ = {d.value:g} % (redrawn beyond 3 σ)"
    return "one of " + ", ".join(f"{x:g}" for x in d.values)


def report_markdown(plan: CampaignPlan, rows: dict, figures: tuple[str, ...] = ()) -> str:
    """report.md: what ran, the share of runs meeting each requirement, distributions, worst runs."""
    spec, req = plan.spec, plan.spec.requirements
    judged = judge_rows(plan, rows)
    groups = _groups(rows, ("variant", "network"))
    lines = [
        "# Campaign",
        "",
        f"Spec `{Path(spec.source).name}`; plant and scenarios of `{Path(spec.base_source).name}`, controllers of "
        f"`{Path(spec.design.source).name}`. {spec.runs:,} draws (seed {spec.seed}: network seed {spec.seed} + i, "
        f"parameters from (seed, i, name)) × {len(spec.variants)} variants × {len(spec.networks)} network cases × "
        f"{len(spec.scenarios)} scenarios = {spec.rows:,} closed-loop runs on the physical simulator, "
        f"in {plan.n_chunks} chunks of {spec.chunk_runs} draws. Campaign digest `{plan.digest[:16]}`.",
        "",
        "Parameters (on the plant with its effective volumes): " + (
            "; ".join(f"`{d.name}` {_dist_rule(d)}" for d in spec.parameters) or "none (nominal plant)") + ".",
        "",
        "Network cases: " + "; ".join(f"`{c.name}` {_network_text(c.network)}" for c in spec.networks) + ".",
        "",
        "Variants: " + "; ".join(f"`{v.name}` ({v.controller}" + (
            ", " + ", ".join(f"{k} = {_short(x)}" for k, x in v.overrides) if v.overrides else "") + ")"
            for v in spec.variants) + ".",
        "",
        "Scenarios: " + ", ".join(f"`{s.name}`" for s in spec.scenarios) + ".",
        "",
        "Per-run bounds: " + ", ".join(
            f"{r.key} ≤ {getattr(req, r.bound) * r.scale:g} {r.unit}" if math.isfinite(getattr(req, r.bound))
            else f"{r.key} not checked" for r in REQUIREMENTS if r.bound)
        + f"; error taken {req.error_time * 1e3:g} ms after each change; stable always. An undefined value "
          "(never reaches 90 %, never settles) fails; rise and settling are judged on the step scenarios only.",
        "",
        "## Share of runs meeting each requirement",
        "",
        "`all`: the run meets every checked requirement; `draws`: the plant draws whose runs pass in every "
        "scenario.",
        "",
        "| variant | network | runs | " + " | ".join(r.key for r in REQUIREMENTS) + " | all | draws |",
        "| --- | --- | ---: |" + " ---: |" * (len(REQUIREMENTS) + 2),
    ]
    for (v, c), idx in groups:
        cells = []
        for r in REQUIREMENTS:
            app, ok = judged[r.key]
            na = int(np.count_nonzero(app[idx]))
            cells.append("not checked" if na == 0 else _pct(int(np.count_nonzero(ok[idx])), na))
        ok_all = judged["all"][1]
        dp, dn = _draw_pass(rows, ok_all, idx)
        cells += [_pct(int(np.count_nonzero(ok_all[idx])), idx.size), f"{dp}/{dn}"]
        lines.append(f"| {v} | {c} | {idx.size} | " + " | ".join(cells) + " |")
    lines += ["", "## Distributions", "",
              "Over the runs where the metric is defined (rise and settling: step scenarios); n = defined / runs.",
              ""]
    step_like = {sc.name: sc.step_like for sc in spec.scenarios}
    is_step = np.array([step_like[s] for s in rows["scenario"]], dtype=bool)
    for m in METRICS:
        scale, unit = _METRIC_UNITS[m]
        lines += [f"### {m} [{unit}]", "",
                  "| variant | network | n | mean | std | 1 % | 5 % | 50 % | 95 % | 99 % |",
                  "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for (v, c), idx in groups:
            sel = idx[is_step[idx]] if m in ("rise_time_s", "settling_time_s") else idx
            n, mean, std, qs = _stats(rows[m][sel])
            f = (lambda x: "—" if math.isnan(x) else f"{x * scale:.4g}")  # noqa: E731
            lines.append(f"| {v} | {c} | {n}/{sel.size} | {f(mean)} | {f(std)} | " + " | ".join(f(q) for q in qs)
                         + " |")
        lines.append("")
    lines += ["## Worst runs", "",
              "Per requirement the worst run (an undefined value first), as `variant/network/scenario/draw`: "
              "`codegen campaign --spec … --replay ID` reruns it with plots.", ""]
    for r in REQUIREMENTS:
        unit = f" [{r.unit}]" if r.unit else ""
        lines += [f"### {r.key}{unit}", "", "| variant | network | worst | run |", "| --- | --- | ---: | --- |"]
        app, _ = judged[r.key]
        for (v, c), idx in groups:
            val, rid = _worst_row(rows, r, idx, app)
            lines.append(f"| {v} | {c} | {val} | {'`' + rid + '`' if rid else ''} |")
        lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"- `{name}`" for name in figures] + [""]
    return "\n".join(lines)


def _network_text(s) -> str:
    if s.distribution == "trace":
        what = f"trace {s.trace}"
    elif s.distribution == "constant":
        what = f"constant τ_sc = {s.sc_delay[1]}, τ_ca = {s.ca_delay[1]}"
    else:
        what = f"τ_sc in [{s.sc_delay[0]}, {s.sc_delay[1]}], τ_ca in [{s.ca_delay[0]}, {s.ca_delay[1]}]"
    return f"({what} samples, loss sc {s.loss_sc:g}, ca {s.loss_ca:g})"


def _short(v) -> str:
    return f"{v:g}" if isinstance(v, float) else (str(v) if not isinstance(v, list) else
                                                  "[" + ", ".join(_short(x) for x in v) + "]")


_MAX_POINTS = 20_000  # per variant in a figure: the first draws (deterministic), a scatter stays readable


def _per_draw(rows: dict, values: np.ndarray, variant: str, step_only: np.ndarray | None, worst=np.fmax):
    """Draw index → the worst value over the variant's rows (NaN when any is undefined)."""
    sel = np.flatnonzero(rows["variant"] == variant)
    if step_only is not None:
        sel = sel[step_only[sel]]
    runs = rows["run"][sel]
    uniq, inv = np.unique(runs, return_inverse=True)
    out = np.full(uniq.size, -np.inf)
    nan = np.zeros(uniq.size, dtype=bool)
    v = values[sel]
    np.maximum.at(out, inv, np.where(np.isnan(v), -np.inf, v))
    np.logical_or.at(nan, inv, np.isnan(v))
    out[nan] = np.nan
    return uniq, out


def report_figures(plan: CampaignPlan, rows: dict) -> dict[str, bytes]:
    """The metric-vs-parameter figures and the pass/fail map, as PNG bytes by file name."""
    spec = plan.spec
    if not spec.parameters:
        return {}
    import matplotlib.pyplot as plt

    from codegen.study.figures import png_bytes

    figs: dict[str, bytes] = {}
    names = [v.name for v in spec.variants]
    step_like = {sc.name: sc.step_like for sc in spec.scenarios}
    is_step = np.array([step_like[s] for s in rows["scenario"]], dtype=bool)
    base = spread_base(spec.base.plant)
    nominal = {d.name: getattr(base, d.name) for d in spec.parameters}
    # Parameter value of each draw (the same for every row of a draw).
    first = {}
    for i, run in enumerate(rows["run"].tolist()):
        first.setdefault(run, i)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    P = len(spec.parameters)
    ncol = min(P, 3)
    nrow = -(-P // ncol)
    for m in spec.report.metrics:
        scale, unit = _METRIC_UNITS[m]
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
        undefined = []
        for vk, vname in enumerate(names):
            runs, worst = _per_draw(rows, rows[m], vname, is_step if m in ("rise_time_s", "settling_time_s") else None)
            runs, worst = runs[:_MAX_POINTS], worst[:_MAX_POINTS]
            undefined.append(int(np.count_nonzero(np.isnan(worst))))
            for k, d in enumerate(spec.parameters):
                ax = axes[k // ncol][k % ncol]
                x = np.array([rows[f"p_{d.name}"][first[r]] for r in runs.tolist()]) / nominal[d.name] * 100 - 100
                ok = np.isfinite(worst)
                ax.scatter(x[ok], worst[ok] * scale, s=6, color=colours[vk % len(colours)], alpha=0.6,
                           label=vname if k == 0 else None)
        for k, d in enumerate(spec.parameters):
            ax = axes[k // ncol][k % ncol]
            ax.set_xlabel(f"{d.name} − nominal [%]")
            ax.set_ylabel(f"{m} [{unit}]")
            ax.grid(True, alpha=0.3)
        for k in range(P, nrow * ncol):
            axes[k // ncol][k % ncol].set_visible(False)
        axes[0][0].legend(loc="best", fontsize=7)
        note = ", ".join(f"{n} {u}" for n, u in zip(names, undefined) if u)
        fig.suptitle(f"{m}: worst over scenarios and network cases, per draw"
                     + (f" (undefined, not shown: {note})" if note else ""), fontsize=9)
        fig.tight_layout()
        figs[f"fig_{m}_vs_parameters.png"] = png_bytes(fig)
    if len(spec.report.map) == 2:
        a, b = spec.report.map
        judged = judge_rows(plan, rows)["all"][1].astype(float)
        nv = len(names)
        ncol = min(nv, 3)
        nrow = -(-nv // ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.0 * ncol, 3.6 * nrow), squeeze=False)
        for vk, vname in enumerate(names):
            ax = axes[vk // ncol][vk % ncol]
            # A draw fails when any of its rows fails: the worst of (1 − pass) over its rows.
            runs, fail = _per_draw(rows, 1.0 - judged, vname, None)
            runs, fail = runs[:_MAX_POINTS], fail[:_MAX_POINTS]
            xa = np.array([rows[f"p_{a}"][first[r]] for r in runs.tolist()]) / nominal[a] * 100 - 100
            xb = np.array([rows[f"p_{b}"][first[r]] for r in runs.tolist()]) / nominal[b] * 100 - 100
            bad = fail > 0
            ax.scatter(xa[~bad], xb[~bad], s=10, marker="o", color="tab:green", label=f"pass ({np.sum(~bad)})")
            ax.scatter(xa[bad], xb[bad], s=14, marker="x", color="tab:red", label=f"fail ({np.sum(bad)})")
            ax.set_title(vname, fontsize=9)
            ax.set_xlabel(f"{a} − nominal [%]")
            ax.set_ylabel(f"{b} − nominal [%]")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best", fontsize=7)
        for k in range(nv, nrow * ncol):
            axes[k // ncol][k % ncol].set_visible(False)
        fig.suptitle("draws meeting every requirement in every scenario and network case", fontsize=9)
        fig.tight_layout()
        figs["fig_passmap.png"] = png_bytes(fig)
    return figs


def report_files(plan: CampaignPlan, rows: dict) -> dict[str, bytes | str]:
    """report.md, summary.csv and the figures, by file name (relative to the output folder)."""
    figs = report_figures(plan, rows)
    files: dict[str, bytes | str] = {"report.md": report_markdown(plan, rows, tuple(figs)),
                                     "summary.csv": summary_csv(plan, rows)}
    files.update(figs)
    return files


def summary_lines(plan: CampaignPlan, rows: dict) -> list[str]:
    """For the terminal: per variant and network case, the runs and draws meeting every requirement."""
    ok_all = judge_rows(plan, rows)["all"][1]
    out = []
    for (v, c), idx in _groups(rows, ("variant", "network")):
        dp, dn = _draw_pass(rows, ok_all, idx)
        out.append(f"{v} on {c}: {_pct(int(np.count_nonzero(ok_all[idx])), idx.size)} of {idx.size} runs meet "
                   f"every requirement; {dp}/{dn} draws in every scenario")
    return out
