"""Figures of ``codegen compare`` in the style of the paper's Figs 6–8, rendered to PNG bytes."""

from __future__ import annotations

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np

from codegen.study.figures import png_bytes  # first: selects the Agg backend

__all__ = ["moving_average_delay", 
    "fig6a_delays",
    "fig6b_moving_average",
    "fig7_outputs",
    "fig8_controls",
    "comparison_figures",
    "validation_figures",
]

_STYLE = {
    "pi_no_delay": dict(color="tab:green", ls="-"),
    "pi": dict(color="tab:red", ls="-"),
    "smith": dict(color="tab:purple", ls="--"),
    "gpc_average": dict(color="tab:blue", ls="-"),
    "gpc_identification": dict(color="tab:orange", ls="--"),
    "gpc_scheduled": dict(color="tab:red", ls="-."),
    "gpc_tuned": dict(color="tab:brown", ls="-"),
}
_BASELINES = ("pi_no_delay", "pi", "smith")
_GPCS = ("gpc_average", "gpc_identification", "gpc_scheduled")


def fig6a_delays(comp) -> bytes:
    """Histograms of τ_sc (raw draws, received messages, ages at the tick) and of the round trip, as Fig. 6a."""
    c = comp.delay_counts
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    k = np.arange(c["draw"].size)
    w = 0.27
    for off, key, label in ((-w, "draw", "drawn τ_sc"), (0.0, "message", "τ of received frames"),
                            (w, "age", "age at the tick")):
        total = max(int(c[key].sum()), 1)
        axes[0].bar(k + off, c[key] / total, width=w, label=label)
    axes[0].set_xlabel("sensor→controller delay [samples of T]")
    axes[0].set_ylabel("share")
    axes[0].set_title("(a) τ_sc over all runs")
    axes[0].legend(loc="best", fontsize=8)
    rt = c["round_trip"]
    axes[1].bar(np.arange(rt.size), rt / max(int(rt.sum()), 1), color="tab:gray")
    axes[1].axvline(comp.d_max + 0.5, color="k", ls=":", lw=1, label=f"d_M = {comp.d_max}")
    axes[1].set_xlabel("τ_sc + τ_ca drawn [samples of T]")
    axes[1].set_title("round trip")
    axes[1].legend(loc="best", fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return png_bytes(fig)


def fig6b_moving_average(comp) -> bytes:
    """d̂ = 2·mean of the last N τ_sc for the first run: both τ rules and the table rows used, as Fig. 6b."""

    case = comp.cases[0]
    sched = case.example["gpc_scheduled"]
    alt_name = f"gpc_scheduled_{comp.alt_tau}"
    alt = case.example[alt_name]
    tau, fresh = sched.tau[0], sched.fresh[0]
    t = np.arange(tau.size) * comp.T * 1e3
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for rule, color in (("message", "tab:blue"), ("age", "tab:orange")):
        avg = moving_average_delay(tau, fresh, comp.window, rule)
        ax.plot(t, avg, color=color, lw=1, label=f"2·mean τ_sc ({rule}), N = {comp.window}")
    rows = {comp.schedule_tau: sched.d_hat[0], comp.alt_tau: alt.d_hat[0]}
    for rule, color in (("message", "tab:blue"), ("age", "tab:orange")):
        ax.step(t, rows[rule], where="post", color=color, lw=1.6, alpha=0.5, label=f"row d̂ used ({rule})")
    ax.set_xlabel("t [ms]")
    ax.set_ylabel("delay [samples of T]")
    ax.set_title(f"(b) moving-average delay for gain scheduling, seed {comp.seeds[0]}")
    ax.set_ylim(comp.d_min - 0.5, comp.d_max + 0.5)
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return png_bytes(fig)


def _time_ms(case) -> np.ndarray:
    return np.arange(case.scenario.n) * case.scenario.T * 1e3


def fig7_outputs(case, names, title: str) -> bytes:
    """Setpoint and outputs of the first run for ``names``, as Fig. 7a/7b (y in mm)."""
    t = _time_ms(case)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.step(t, case.scenario.r * 1e3, where="post", color="k", lw=1, label="reference")
    for name in names:
        res = case.example[name]
        ax.plot(t, res.y[0] * 1e3, lw=1.3, label=name, **_STYLE.get(name, {}))
    ax.set_xlabel("t [ms]")
    ax.set_ylabel("clutch piston displacement [mm]")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return png_bytes(fig)


def fig8_controls(case, names, title: str) -> bytes:
    """The voltage the controllers sent in the first run, as Fig. 8a/8b."""
    t = _time_ms(case)
    fig, ax = plt.subplots(figsize=(8, 4))
    for name in names:
        res = case.example[name]
        ax.step(t, res.u[0], where="post", lw=1.2, label=name, **_STYLE.get(name, {}))
    ax.set_xlabel("t [ms]")
    ax.set_ylabel("u [V]")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return png_bytes(fig)


def comparison_figures(comp) -> dict[str, bytes]:
    """File name → PNG bytes for every figure of a comparison."""
    out = {"fig6a_delays.png": fig6a_delays(comp), "fig6b_moving_average.png": fig6b_moving_average(comp)}
    for case in comp.cases:
        seed = f"{case.key}, seed {comp.seeds[0]}"
        out[f"fig7a_{case.key}.png"] = fig7_outputs(case, _BASELINES, f"(a) PI and Smith outputs — {seed}")
        out[f"fig7b_{case.key}.png"] = fig7_outputs(case, _GPCS, f"(b) predictive controllers — {seed}")
        out[f"fig8a_{case.key}.png"] = fig8_controls(case, _BASELINES, f"(a) PI and Smith control — {seed}")
        out[f"fig8b_{case.key}.png"] = fig8_controls(case, _GPCS, f"(b) predictive control — {seed}")
    return out


def _validation_axes(val, ylabel: str, title: str):
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.set_xlabel("t [ms]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    return fig, ax


def validation_figures(val) -> dict[str, bytes]:
    """fig7_physical.png / fig8_physical.png: y(t) and u(t) of every controller, first seed, first validation step.

    The scenario is :attr:`codegen.study.campaign.validation.Validation.example_scenario`
    (the step up of the smallest ``compare.steps`` size) on the nominal
    plant, as Figs 7 and 8 of the paper show the step of each controller.
    """
    names = [n for n in val.controllers if n in val.example]
    first = val.example[names[0]]
    n = first.y.shape[1]
    t = np.arange(n) * val.T * 1e3
    r = np.asarray(first.r)
    r = r[0] if r.ndim == 2 else r
    where = f"{val.plant_kind} plant, {val.example_scenario}, seed {val.seeds[0]}"
    fig, ax = _validation_axes(val, "clutch piston displacement [mm]", f"Outputs — {where}")
    ax.step(t, r * 1e3, where="post", color="k", lw=1, label="reference")
    for name in names:
        ax.plot(t, val.example[name].y[0] * 1e3, lw=1.2, label=name, **_STYLE.get(name, {}))
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    out = {f"fig7_{val.plant_kind}.png": png_bytes(fig)}
    lo, hi = val.u_limits
    fig, ax = _validation_axes(val, "u [V]", f"Control — {where}; limits [{lo:.4g}, {hi:.4g}] V")
    for name in names:
        ax.step(t, val.example[name].u[0], where="post", lw=1.1, label=name, **_STYLE.get(name, {}))
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    out[f"fig8_{val.plant_kind}.png"] = png_bytes(fig)
    return out


def moving_average_delay(tau: np.ndarray, fresh: np.ndarray, window: int, source: str = "message") -> np.ndarray:
    """d̂ before rounding: 2·(mean of the last ``window`` τ) at each tick, NaN before the first.

    ``source`` is the scheduling rule's τ: ``"message"`` takes τ at the
    ticks a new frame arrived, ``"age"`` at every tick once one has
    arrived (as :class:`codegen.law.gpc.GpcController` does).
    """
    vals: list[int] = []
    out = np.full(tau.size, np.nan)
    seen = False
    for k in range(tau.size):
        seen = seen or bool(fresh[k])
        if fresh[k] or (source == "age" and seen):
            vals.append(int(tau[k]))
        if vals:
            last = vals[-window:]
            out[k] = 2.0 * sum(last) / len(last)
    return out
