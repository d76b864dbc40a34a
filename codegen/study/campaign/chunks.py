"""One campaign chunk: its plant draws stepped as arrays with every variant, network case and scenario.

A chunk is a pure, seeded function of (plan, index): the draws of its runs
(:mod:`codegen.study.campaign.draws`) give one simulator per draw, built once and
used by every variant, network case and scenario; then per variant and
scenario length one batch is stepped, a column per (network case, scenario,
run), with the array twins of the controllers that ``codegen compare`` uses
(:mod:`codegen.study.compare`). The plants differ per column, so the batch plant
here steps each column with its own simulator tables through the
simulator's own compiled sample step (``codegen.model.simulator._advance``): per
column the same IEEE-754 operations as :meth:`Simulator.step`. Each column
therefore equals :func:`codegen.study.closedloop.run_closed_loop` of its plant,
controller and network realisation bit for bit (tested), whatever the
batch it is in: a replay of one run reproduces its row exactly.

Rows (one per closed-loop run) are in the order variant, network case,
scenario, run. Per row, from :func:`codegen.study.campaign.validation._metrics`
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

import numba
import numpy as np

from codegen.study.compare import BatchResult, _BatchGpc, _batch_controller, _stack_links, _zero_net
from codegen.network.links import realise
from codegen.model.simulator import _W_LEN, _advance
from codegen.study.campaign.draws import draw, plant_of
from codegen.study.campaign.plan import CampaignPlan
from codegen.study.campaign.validation import _error_samples, _geometry, _metrics

from codegen.study.campaign.metrics import METRICS

__all__ = ["METRICS", "ColumnPlants", "run_columns", "ChunkOutput", "run_chunk", "simulate_cells", "simulator_of"]



@numba.njit(cache=True)
def _step_columns(z, u, TABS, which, n_sub, m, m2, h):
    # As codegen.model.simulator._step_kernel, with the table set of each column's own plant.
    zz = np.empty(9)
    W = np.empty(_W_LEN)
    for k in range(z.shape[0]):
        for r in range(9):
            zz[r] = z[k, r]
        _advance(zz, u[k], False, TABS[which[k]], W, n_sub, m, m2, h)
        for r in range(9):
            z[k, r] = zz[r]


class ColumnPlants:
    """Physical plants over columns: column j is simulator ``sims[which[j]]`` started at rest at u0."""

    def __init__(self, sims: Sequence, which: np.ndarray, u0: float):
        s0 = sims[0]
        for s in sims:
            if (s.n_sub, s.n_grid, s.n_fine, s.h) != (s0.n_sub, s0.n_grid, s0.n_fine, s0.h):
                raise ValueError("the column plants must share T and the simulator's resolution")
        self.n_sub, self.m, self.m2, self.h = s0.n_sub, s0.n_grid, s0.n_fine, s0.h
        self.tabs = np.ascontiguousarray(np.stack([s._tab for s in sims]))
        self.which = np.ascontiguousarray(which, dtype=np.int64)
        z0 = np.stack([np.asarray(s.initial_state(u0), dtype=np.float64) for s in sims])
        self.z0 = np.ascontiguousarray(z0[self.which])

    def reset(self) -> None:
        self.z = self.z0.copy()

    def output(self) -> np.ndarray:
        return self.z[:, 7].copy()

    def advance(self, u: np.ndarray) -> None:
        _step_columns(self.z, np.ascontiguousarray(u, dtype=np.float64), self.tabs, self.which,
                      self.n_sub, self.m, self.m2, self.h)


def run_columns(plants: ColumnPlants, controller, links, r: np.ndarray, u0: float, y0: np.ndarray) -> BatchResult:
    """:func:`codegen.study.compare._run_links` with a plant, a setpoint and a start y0 per column.

    ``r`` is (n, columns); ``y0`` (columns,) is each plant's rest output,
    where the controller starts (bumpless) and what it holds before the
    first frame arrives. The loop is ``_run_links``'s, line for line.
    """
    n, cols = links.sc_held.shape
    c = _batch_controller(controller, cols)
    plants.reset()
    c.reset(u0, 0.0)
    if isinstance(c, _BatchGpc):  # its y history and last setpoint start at the column's y0 (PI, Smith: u0 only)
        c.yh = [y0.copy()] * c.c.n_y
        c.r_prev = y0.copy()
    ar = np.arange(cols)
    y = np.empty((n, cols))
    u = np.empty((n, cols))
    ua = np.empty((n, cols))
    d_hat = np.full((n, cols), -1, dtype=np.int64)
    u0f = float(u0)
    for k in range(n):
        y[k] = plants.output()
        h = links.sc_held[k]
        measured = np.where(h >= 0, y[np.maximum(h, 0), ar], y0)
        u[k] = c.step(measured, links.tau[k], links.sc_fresh[k], r[k])
        active = c.active_delay()
        if active is not None:
            d_hat[k] = active
        hc = links.ca_held[k]
        ua[k] = np.where(hc >= 0, u[np.maximum(hc, 0), ar], u0f)
        plants.advance(ua[k])
    return BatchResult(r=r.T.copy(), y=y.T.copy(), u=u.T.copy(), u_applied=ua.T.copy(), tau=links.tau.T.copy(),
                       fresh=links.sc_fresh.T.copy(), d_hat=d_hat.T.copy())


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


def simulate_cells(plan: CampaignPlan, runs: Sequence[int], variants: Sequence[int] | None = None,
                   cases: Sequence[int] | None = None, scenarios: Sequence[int] | None = None,
                   keep: bool = False, timing: dict | None = None):
    """Rows of the runs ``runs`` for the given variant, network case and scenario indices (default: all).

    Returns ``(columns, kept)``: a dict of row arrays in the order variant,
    case, scenario, run; and with ``keep`` the :class:`BatchResult` of each
    row as ``kept[(v, c, j, i)]`` (one column each).
    """
    spec = plan.spec
    timing = {} if timing is None else timing
    V = list(range(len(spec.variants))) if variants is None else list(variants)
    C = list(range(len(spec.networks))) if cases is None else list(cases)
    J = list(range(len(spec.scenarios))) if scenarios is None else list(scenarios)
    dr = _prepare(plan, runs, timing)
    R = len(dr.runs)
    T, n_err = spec.base.T, _error_samples(spec.base)
    built = {(j, i): spec.scenarios[j].build(T, float(dr.y0[i])) for j in J for i in range(R)}
    geos = {key: _geometry(b, float(dr.y0[key[1]])) for key, b in built.items()}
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
                links = _stack_links([_zero_net(n)] * len(cols))
            else:
                links = _stack_links([nets[(c, n, i)] for c, _, i in cols])
            timing["networks_s"] += time.perf_counter() - t
            t = time.perf_counter()
            plants = ColumnPlants(dr.sims, np.array([i for _, _, i in cols]), plan.u0)
            r2 = np.ascontiguousarray(np.stack([built[(j, i)].r for _, j, i in cols], axis=1))
            y0c = np.array([dr.y0[i] for _, _, i in cols])
            res = run_columns(plants, ctrl, links, r2, plan.u0, y0c)
            timing["stepping_s"] = timing.get("stepping_s", 0.0) + time.perf_counter() - t
            t = time.perf_counter()
            for col, (c, j, i) in enumerate(cols):
                scen, geo = built[(j, i)], geos[(j, i)]
                y, u = res.y[col:col + 1], res.u[col:col + 1]
                rise, over, settle, err, sat, stable = _metrics(scen, geo, y, u, n_err, plan.u_limits)
                e = np.abs(scen.r - y[0])
                final = [100.0 * float(e[b - 1]) / abs(d) for (_, b, _), d in zip(geo.segments, geo.delta)]
                pos = ((vk * len(C) + pos_c[c]) * len(J) + pos_j[j]) * R + i
                out["rise_time_s"][pos] = _worst(rise[0])
                out["overshoot_pct"][pos] = _worst(over[0])
                out["settling_time_s"][pos] = _worst(settle[0])
                out["error_pct"][pos] = _worst(err[0])
                out["final_error_pct"][pos] = _worst(np.array(final))
                out["saturated_pct"][pos] = float(sat[0])
                out["max_abs_u_V"][pos] = float(np.max(np.abs(u[0])))
                out["iae_m_s"][pos] = math.fsum(e.tolist()) * T
                out["stable"][pos] = bool(stable[0])
                if keep:
                    kept[(v, c, j, dr.runs[i])] = BatchResult(
                        r=res.r[col:col + 1].copy(), y=res.y[col:col + 1].copy(), u=res.u[col:col + 1].copy(),
                        u_applied=res.u_applied[col:col + 1].copy(), tau=res.tau[col:col + 1].copy(),
                        fresh=res.fresh[col:col + 1].copy(), d_hat=res.d_hat[col:col + 1].copy())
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
