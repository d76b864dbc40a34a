"""Replaying one campaign run by its id: the same draw, network and controller, its signals and figures.

A run id is ``variant/network/scenario/draw`` (the report's worst runs list
them). The replay steps that one column through the chunk code
(:func:`codegen.study.campaign.chunks.simulate_cells`), so its metrics equal the
recorded row bit for bit when the campaign's results are there: it says so,
or names the first metric that differs.
"""

from __future__ import annotations

import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.study.campaign.chunks import METRICS, simulate_cells
from codegen.study.campaign.plan import CampaignPlan
from codegen.study.campaign.results import chunk_path, read_chunk
from codegen.study.campaign.run import CampaignError

__all__ = ["Replay", "parse_run_id", "replay", "replay_folder", "replay_files"]


@dataclass(frozen=True)
class Replay:
    """One rerun: its identity, metrics, signals, and how it compares with the recorded row."""

    run_id: str
    variant: int
    network: int
    scenario: int
    run: int
    row: dict  # column -> value, as in the chunk file
    result: object  # BatchResult of one column
    recorded: str  # "equal", "differs: <metric>", or "not recorded"


def parse_run_id(plan: CampaignPlan, text: str) -> tuple[int, int, int, int]:
    """(variant, network case, scenario, draw) indices of ``text``.

    Raises
    ------
    CampaignError
        ``--replay ID: ...`` naming the part that does not exist.
    """
    spec = plan.spec
    parts = text.split("/")
    if len(parts) != 4:
        raise CampaignError(f"--replay: {text!r} is not variant/network/scenario/draw")
    v, c, s, r = parts
    names = {"variant": [x.name for x in spec.variants], "network": [x.name for x in spec.networks],
             "scenario": [x.name for x in spec.scenarios]}
    idx = []
    for what, name in (("variant", v), ("network", c), ("scenario", s)):
        if name not in names[what]:
            raise CampaignError(f"--replay: {text}: no {what} {name!r} (the spec's: {', '.join(names[what])})")
        idx.append(names[what].index(name))
    if not re.fullmatch(r"\d{1,7}", r) or not int(r) < spec.runs:
        raise CampaignError(f"--replay: {text}: the draw must be an integer in 0..{spec.runs - 1} (got {r!r})")
    return idx[0], idx[1], idx[2], int(r)


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return np.array([a], dtype=np.float64).view(np.uint64)[0] == np.array([b], dtype=np.float64).view(np.uint64)[0]
    return a == b


def replay(plan: CampaignPlan, run_id: str, out_dir: Path | str | None = None) -> Replay:
    """Rerun ``run_id``; compare with its row in ``out_dir``'s chunk file when there is one."""
    v, c, j, run = parse_run_id(plan, run_id)
    cols, kept = simulate_cells(plan, [run], variants=[v], cases=[c], scenarios=[j], keep=True)
    row = {k: (val[0] if not isinstance(val, list) else val[0]) for k, val in cols.items()}
    row = {k: (x.item() if isinstance(x, np.generic) else x) for k, x in row.items()}
    recorded = "not recorded"
    if out_dir is not None:
        index = run // plan.spec.chunk_runs
        table = read_chunk(plan, chunk_path(out_dir, index), index)
        if table is not None:
            ids = table.column("run_id").to_pylist()
            if run_id in ids:
                k = ids.index(run_id)
                recorded = "equal"
                for name in METRICS + ("stable", "y0_m", "equilibrium") + tuple(
                        f"p_{d.name}" for d in plan.spec.parameters):
                    if not _same(table.column(name)[k].as_py(), row[name]):
                        recorded = f"differs: {name}"
                        break
    return Replay(run_id=run_id, variant=v, network=c, scenario=j, run=run, row=row,
                  result=kept[(v, c, j, run)], recorded=recorded)


def replay_folder(run_id: str) -> str:
    """The folder name of a replay under ``replay/``: the id with every '/' and odd character as '_'."""
    return re.sub(r"[^A-Za-z0-9_.+=-]", "_", run_id)


def _signals_csv(rep: Replay, T: float) -> str:
    r = rep.result
    out = io.StringIO()
    out.write("k,t_s,r_m,y_m,u_V,u_applied_V,tau,fresh,d_hat\n")
    for k in range(r.y.shape[1]):
        out.write(f"{k},{k * T!r},{float(r.r[0, k])!r},{float(r.y[0, k])!r},{float(r.u[0, k])!r},"
                  f"{float(r.u_applied[0, k])!r},{int(r.tau[0, k])},{int(r.fresh[0, k])},{int(r.d_hat[0, k])}\n")
    return out.getvalue()


def _figure(rep: Replay, plan: CampaignPlan) -> bytes:
    import matplotlib.pyplot as plt

    from codegen.study.figures import png_bytes

    r, T = rep.result, plan.spec.base.T
    t = np.arange(r.y.shape[1]) * T
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axes[0].plot(t, r.r[0] * 1e3, "k--", lw=1, label="r")
    axes[0].plot(t, r.y[0] * 1e3, lw=1.2, label="y")
    axes[0].set_ylabel("x_p [mm]")
    axes[0].set_title(rep.run_id, fontsize=9)
    axes[0].legend(loc="best", fontsize=8)
    axes[1].step(t, r.u[0], where="post", lw=1, label="u sent")
    axes[1].step(t, r.u_applied[0], where="post", lw=1, ls="--", label="u applied")
    axes[1].set_ylabel("u [V]")
    axes[1].legend(loc="best", fontsize=8)
    axes[2].step(t, r.tau[0], where="post", lw=1, label="τ (age of the measurement)")
    if np.any(r.d_hat[0] >= 0):
        axes[2].step(t, r.d_hat[0], where="post", lw=1, label="delay row d̂")
    axes[2].set_ylabel("samples")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(loc="best", fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return png_bytes(fig)


def replay_files(rep: Replay, plan: CampaignPlan) -> dict[str, bytes | str]:
    """replay.md (the draw, the seed, the metrics), signals.csv, replay.png."""
    spec = plan.spec
    row = rep.row
    lines = [f"# Replay of `{rep.run_id}`", "",
             f"Variant `{spec.variants[rep.variant].name}` ({spec.variants[rep.variant].controller}), network case "
             f"`{spec.networks[rep.network].name}` (seed {row['seed']}), scenario `{spec.scenarios[rep.scenario].name}`, "
             f"draw {rep.run}.", "",
             "| quantity | value |", "| --- | --- |"]
    for d in spec.parameters:
        lines.append(f"| {d.name} | {row['p_' + d.name]!r} |")
    lines.append(f"| y0 [m] | {row['y0_m']!r} |")
    lines.append(f"| rest state at u0 | {row['equilibrium']} |")
    for m in METRICS:
        x = row[m]
        lines.append(f"| {m} | {'undefined' if isinstance(x, float) and math.isnan(x) else repr(x)} |")
    lines.append(f"| stable | {row['stable']} |")
    lines += ["", f"Against the recorded row: {rep.recorded}.", ""]
    return {"replay.md": "\n".join(lines), "signals.csv": _signals_csv(rep, spec.base.T),
            "replay.png": _figure(rep, plan)}
