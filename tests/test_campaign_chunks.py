"""Tests of codegen.study.campaign.chunks and codegen.study.campaign.plan: every column equals the scalar closed loop bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from test_campaign_spec import write_spec

from codegen.study.batch_loop import run_links, stack_links, zero_network
from codegen.study.campaign.chunks import run_chunk, simulate_cells, simulator_of
from codegen.study.campaign.draws import draw, plant_of
from codegen.study.campaign.plan import campaign_digest, make_plan
from codegen.study.campaign.spec import load_spec
from codegen.study.closedloop import PhysicalPlant, run_closed_loop
from codegen.study.plants import BatchPhysicalPlant
from codegen.network.links import realise
from codegen.model.plant import PlantModel
from codegen.model.simulator import Simulator


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    return make_plan(load_spec(write_spec(tmp_path_factory.mktemp("spec"))))


@pytest.fixture(scope="module")
def cells(plan):
    return simulate_cells(plan, [0, 1, 2], keep=True)


def bits(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


_SIMS: dict = {}


def scalar_run(plan, v, c, j, run, nudge_y0: bool = False):
    """The run as codegen.study.closedloop.run_closed_loop steps it: its own simulator, controller, network."""
    spec = plan.spec
    vals = draw(spec.parameters, spec.base.plant, spec.seed, run)
    if vals not in _SIMS:
        _SIMS[vals] = simulator_of(plant_of(spec.parameters, spec.base.plant, vals), spec.base.T)
    sim = _SIMS[vals]
    y0 = float(sim.initial_state(plan.u0)[7])
    scen = spec.scenarios[j].build(spec.base.T, y0)
    if spec.variants[v].controller == "pi_no_delay":
        net = zero_network(scen.n)
    else:
        net = realise(spec.networks[c].network, scen.n, seed=spec.seed + run)
    y0c = float(np.nextafter(y0, np.inf)) if nudge_y0 else y0
    return run_closed_loop(PhysicalPlant(sim, plan.u0), plan.controllers[v], net, scen.r, plan.u0, y0c)


def test_every_column_equals_its_scalar_closed_loop_bit_for_bit(plan, cells):
    _, kept = cells
    assert len(kept) == 48
    for (v, c, j, run), res in kept.items():
        ref = scalar_run(plan, v, c, j, run)
        for name in ("y", "u", "u_applied"):
            assert np.array_equal(bits(getattr(ref, name)), bits(getattr(res, name)[0])), (v, c, j, run, name)
        assert np.array_equal(ref.tau, res.tau[0]) and np.array_equal(ref.d_hat, res.d_hat[0])


def test_the_comparison_sees_a_one_ulp_change(plan, cells):
    _, kept = cells
    (v, c, j, run), res = next(iter(kept.items()))  # the tuned GPC: y0 enters its output history
    nudged = scalar_run(plan, v, c, j, run, nudge_y0=True)
    assert not np.array_equal(bits(nudged.u), bits(res.u[0]))
    u = res.u[0].copy()
    u[len(u) // 2] = np.nextafter(u[len(u) // 2], np.inf)
    assert not np.array_equal(bits(u), bits(res.u[0]))


def test_a_row_does_not_depend_on_the_batch_it_is_stepped_in(plan, cells):
    rows, _ = cells
    alone, _ = simulate_cells(plan, [1], variants=[0], cases=[1], scenarios=[1])
    spec = plan.spec
    R, J, C = 3, len(spec.scenarios), len(spec.networks)
    pos = ((0 * C + 1) * J + 1) * R + 1  # variant 0, case 1, scenario 1, draw 1 in the full order
    for name in ("rise_time_s", "overshoot_pct", "settling_time_s", "error_pct", "final_error_pct", "saturated_pct",
                 "max_abs_u_V", "iae_m_s", "y0_m"):
        assert bits(alone[name])[0] == bits(rows[name])[pos], name
    assert alone["run"][0] == 1 and alone["stable"][0] == rows["stable"][pos]


def test_columns_of_one_plant_step_as_compare_s_batch_loop(plan):
    # Per-column setpoints, starts and plants (the campaign's form) give what one setpoint, one start
    # and one plant for every column (compare's form) give, and each column is its scalar run.
    spec = plan.spec
    sim = Simulator(PlantModel(spec.base.plant), spec.base.T)
    y0 = float(sim.initial_state(plan.u0)[7])
    scen = spec.scenarios[0].build(spec.base.T, y0)
    nets = [realise(spec.networks[1].network, scen.n, seed=s) for s in range(4)]
    links = stack_links(nets)
    for ctrl in plan.controllers:
        ref = run_links(PhysicalPlant(sim, plan.u0).batch(4), ctrl, links, scen.r, plan.u0, y0)
        got = run_links(BatchPhysicalPlant([sim], np.zeros(4, dtype=np.int64), plan.u0), ctrl, links,
                        np.ascontiguousarray(np.tile(scen.r[:, None], (1, 4))), plan.u0, np.full(4, y0))
        assert np.array_equal(bits(ref.y), bits(got.y)) and np.array_equal(bits(ref.u), bits(got.u))
        for i, net in enumerate(nets):
            one = run_closed_loop(PhysicalPlant(sim, plan.u0), ctrl, net, scen.r, plan.u0, y0)
            assert np.array_equal(bits(one.y), bits(got.y[i])) and np.array_equal(bits(one.u), bits(got.u[i]))


def test_rows_come_in_variant_network_scenario_run_order_with_their_draws(plan, cells):
    rows, _ = cells
    spec = plan.spec
    assert rows["variant"][:6] == ["tuned"] * 6 and rows["network"][:6] == ["light"] * 6
    assert rows["scenario"][:3] == ["step_up_0.01"] * 3 and list(rows["run"][:3]) == [0, 1, 2]
    assert list(rows["seed"][:3]) == [5, 6, 7]
    for i in range(3):
        assert tuple(rows[f"p_{d.name}"][i] for d in spec.parameters) == draw(spec.parameters, spec.base.plant, 5, i)
    assert rows["equilibrium"].all() and rows["stable"].dtype == bool


def test_a_chunk_is_byte_identical_when_run_again_and_the_digest_ignores_bounds(plan):
    a, b = run_chunk(plan, 2), run_chunk(plan, 2)
    assert a.blob == b.blob and a.rows == 16
    spec = plan.spec
    looser = dataclasses.replace(spec, requirements=dataclasses.replace(spec.requirements, rise_time_max=1.0))
    assert campaign_digest(looser) == plan.digest
    other = dataclasses.replace(spec, seed=6)
    assert campaign_digest(other) != plan.digest


def test_simulator_tables_do_not_depend_on_the_blas_thread_count(plan):
    from threadpoolctl import threadpool_limits

    spec = plan.spec
    params = plant_of(spec.parameters, spec.base.plant, draw(spec.parameters, spec.base.plant, 1, 42))
    with threadpool_limits(limits=1):
        one = Simulator(PlantModel(params), spec.base.T)._tab
    for threads in (2, 4):
        with threadpool_limits(limits=threads):
            assert np.array_equal(bits(simulator_of(params, spec.base.T)._tab), bits(one))
    # Without the limit the bits can differ (107 of 12,624 entries on a 2-core machine): why simulator_of exists.
