"""One campaign chunk: its plant draws stepped as arrays with every variant, network case and scenario.

A chunk is a pure, seeded function of (plan, index): the draws of its runs
(:mod:`codegen.study.campaign.draws`) give one simulator per draw, built once and
used by every variant, network case and scenario; then per variant and
scenario length one batch is stepped, a column per (network case, scenario,
run), through the closed-loop engine that ``codegen compare`` uses
(:func:`codegen.study.batch_loop.run_links`). The plants differ per column:
:class:`codegen.study.plants.BatchPhysicalPlant` steps each column with its
own simulator tables through the simulator's own compiled sample step, per
column the same IEEE-754 operations as :meth:`Simulator.step`. Each column
therefore equals :func:`codegen.study.closedloop.run_closed_loop` of its plant,
controller and network realisation bit for bit (tested), whatever the
batch it is in: a replay of one run reproduces its row exactly.

Rows (one per closed-loop run) are in the order variant, network case,
scenario, run. Per row, from :func:`codegen.study.campaign.validation.segment_metrics`
over the scenario's setpoint segments: rise, overshoot and settling (the
worst segment; undefined when a segment never reaches 90 % or never
settles), the error ``requirements.error_time`` after each change and at
each segment's end (% of the change, worst segment), the share of samples
at a voltage limit, max |u|, IAE (an exact sum) and stability.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from codegen.network.links import realise
from codegen.study.batch_loop import run_links, stack_links, zero_network
from codegen.study.campaign.draws import draw, plant_of
from codegen.study.campaign.metrics import METRICS
from codegen.study.campaign.plan import CampaignPlan
from codegen.study.campaign.validation import error_samples, geometry, segment_metrics
from codegen.study.plants import BatchPhysicalPlant

__all__ = ["METRICS", "ChunkOutput", "run_chunk", "simulate_cells", "simulator_of"]


def _worst(v: np.ndarray) -> float:
    """Largest over segments; NaN when a segment lacks the value."""
    return math.nan if np.any(np.isnan(v)) else float(np.max(v))


@dataclass
class _Draws:
    runs: list[int]
    values: list[tuple[float, ...]]
    sims: list
    y0: np.ndarray
    equilibrium: np.ndarray


def simulator_of(params, T: float):
    """The simulator of one draw, its tables built with one BLAS thread.

    OpenBLAS's result bits depend on its thread count: on the 2-core machine
    of the benchmark 107 of the 12,624 table entries of a drawn plant
    differed between one thread and the default (measured). A chunk's
    numbers must not depend on where it runs (this process, a pool worker, a
    Dask worker, each with its own thread setting), so the tables are always
    built single-threaded.
    """
    from threadpoolctl import threadpool_limits

    from codegen.model.plant import PlantModel
    from codegen.model.simulator import Simulator

    with threadpool_limits(limits=1, user_api="blas"):
        return Simulator(PlantModel(params), T)


def _prepare(plan: CampaignPlan, runs: Sequence[int], timing: dict) -> _Draws:
    spec = plan.spec
    t = time.perf_counter()
    values, sims, cache = [], [], {}
    for i in runs:
        v = draw(spec.parameters, spec.base.plant, spec.seed, i)
        values.append(v)
        if v not in cache:
            cache[v] = simulator_of(plant_of(spec.parameters, spec.base.plant, v), spec.base.T)
        sims.append(cache[v])
    y0 = np.array([float(s.initial_state(plan.u0)[7]) for s in sims])
    eq = np.array([s.model.equilibrium(plan.u0) is not None for s in sims])
    timing["tables_s"] = timing.get("tables_s", 0.0) + time.perf_counter() - t
    return _Draws(list(runs), values, sims, y0, eq)


@dataclass
class ChunkOutput:
    """What a chunk task returns: the encoded rows and where the time went (not part of the file)."""

    index: int
    blob: bytes
    rows: int
    timing: dict = field(default_factory=dict)


def _fill_row(out: dict, pos: int, scen, geo, y: np.ndarray, u: np.ndarray, n_err: int | None,
              limits: tuple[float, float]) -> None:
    """Row ``pos`` of ``out``: the metrics of one run (y, u of shape (1, n))."""
    rise, over, settle, err, sat, stable = segment_metrics(scen, geo, y, u, n_err, limits)
    e = np.abs(scen.r - y[0])
    final = [100.0 * float(e[b - 1]) / abs(d) for (_, b, _), d in zip(geo.segments, geo.delta)]
    out["rise_time_s"][pos] = _worst(rise[0])
    out["overshoot_pct"][pos] = _worst(over[0])
    out["settling_time_s"][pos] = _worst(settle[0])
    out["error_pct"][pos] = _worst(err[0])
    out["final_error_pct"][pos] = _worst(np.array(final))
    out["saturated_pct"][pos] = float(sat[0])
    out["max_abs_u_V"][pos] = float(np.max(np.abs(u[0])))
    out["iae_m_s"][pos] = math.fsum(e.tolist()) * scen.T
    out["stable"][pos] = bool(stable[0])


def simulate_cells(plan: CampaignPlan, runs: Sequence[int], variants: Sequence[int] | None = None,
                   cases: Sequence[int] | None = None, scenarios: Sequence[int] | None = None,
                   keep: bool = False, timing: dict | None = None):
    """Rows of the runs ``runs`` for the given variant, network case and scenario indices (default: all).

    Returns ``(columns, kept)``: a dict of row arrays in the order variant,
    case, scenario, run; and with ``keep`` the :class:`codegen.study.batch_loop.BatchResult` of each
    row as ``kept[(v, c, j, i)]`` (one column each).
    """
    spec = plan.spec
    timing = {} if timing is None else timing
    V = list(range(len(spec.variants))) if variants is None else list(variants)
    C = list(range(len(spec.networks))) if cases is None else list(cases)
    J = list(range(len(spec.scenarios))) if scenarios is None else list(scenarios)
    dr = _prepare(plan, runs, timing)
    R = len(dr.runs)
    T, n_err = spec.base.T, error_samples(spec.base)
    built = {(j, i): spec.scenarios[j].build(T, float(dr.y0[i])) for j in J for i in range(R)}
    geos = {key: geometry(b, float(dr.y0[key[1]])) for key, b in built.items()}
    by_len: dict[int, list[int]] = {}
    for j in J:
        by_len.setdefault(built[(j, 0)].n, []).append(j)

    t = time.perf_counter()
    nets = {(c, n, i): realise(spec.networks[c].network, n, seed=spec.seed + dr.runs[i])
            for c in C for n in by_len for i in range(R)}
    timing["networks_s"] = timing.get("networks_s", 0.0) + time.perf_counter() - t

    rows = len(V) * len(C) * len(J) * R
    out = {name: np.empty(rows) for name in METRICS}
    out["stable"] = np.empty(rows, dtype=bool)
    pos_j = {j: k for k, j in enumerate(J)}
    pos_c = {c: k for k, c in enumerate(C)}
    kept = {}
    for vk, v in enumerate(V):
        ctrl = plan.controllers[v]
        no_delay = spec.variants[v].controller == "pi_no_delay"
        for n, group in by_len.items():
            cols = [(c, j, i) for c in C for j in group for i in range(R)]
            t = time.perf_counter()
            if no_delay:
                links = stack_links([zero_network(n)] * len(cols))
            else:
                links = stack_links([nets[(c, n, i)] for c, _, i in cols])
            timing["networks_s"] += time.perf_counter() - t
            t = time.perf_counter()
            plants = BatchPhysicalPlant(dr.sims, np.array([i for _, _, i in cols]), plan.u0)
            r2 = np.ascontiguousarray(np.stack([built[(j, i)].r for _, j, i in cols], axis=1))
            # Each column's controller starts (bumpless) at its plant's rest output.
            res = run_links(plants, ctrl, links, r2, plan.u0, plants.rest_output())
            timing["stepping_s"] = timing.get("stepping_s", 0.0) + time.perf_counter() - t
            t = time.perf_counter()
            for col, (c, j, i) in enumerate(cols):
                pos = ((vk * len(C) + pos_c[c]) * len(J) + pos_j[j]) * R + i
                _fill_row(out, pos, built[(j, i)], geos[(j, i)], res.y[col:col + 1], res.u[col:col + 1], n_err,
                          plan.u_limits)
                if keep:
                    kept[(v, c, j, dr.runs[i])] = res.column(col)
            timing["metrics_s"] = timing.get("metrics_s", 0.0) + time.perf_counter() - t

    # Identity columns, in the same order.
    idx = [(v, c, j, i) for v in V for c in C for j in J for i in range(R)]
    out["variant"] = [spec.variants[v].name for v, _, _, _ in idx]
    out["controller"] = [spec.variants[v].controller for v, _, _, _ in idx]
    out["network"] = [spec.networks[c].name for _, c, _, _ in idx]
    out["scenario"] = [spec.scenarios[j].name for _, _, j, _ in idx]
    out["run"] = np.array([dr.runs[i] for *_, i in idx], dtype=np.int64)
    out["seed"] = out["run"] + spec.seed
    out["y0_m"] = np.array([dr.y0[i] for *_, i in idx])
    out["equilibrium"] = np.array([bool(dr.equilibrium[i]) for *_, i in idx])
    for k, d in enumerate(spec.parameters):
        out[f"p_{d.name}"] = np.array([dr.values[i][k] for *_, i in idx])
    return out, kept


def run_chunk(plan: CampaignPlan, index: int) -> ChunkOutput:
    """Run chunk ``index`` of ``plan`` and encode its rows (:func:`codegen.study.campaign.results.encode_chunk`)."""
    from codegen.study.campaign.results import encode_chunk

    t0 = time.perf_counter()
    timing: dict = {}
    cols, _ = simulate_cells(plan, plan.chunk_runs(index), timing=timing)
    t = time.perf_counter()
    blob, rows = encode_chunk(plan, index, cols)
    timing["encode_s"] = time.perf_counter() - t
    timing["total_s"] = time.perf_counter() - t0
    return ChunkOutput(index=index, blob=blob, rows=rows, timing=timing)
