"""Tests for codegen.study.closedloop: plants, the six controllers of a config and the networked sample loop."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from codegen.study.closedloop import (
    CONTROLLER_NAMES,
    ArxPlant,
    PhysicalPlant,
    make_controllers,
    run_closed_loop,
)
from codegen.base.config import load_config
from codegen.law.gpc import GpcController
from codegen.law.baselines import PiController, SmithPredictor
from codegen.design.rst_table import RstTable
from codegen.design.methods import design_method
from codegen.design.gpc import closed_loop_arx
from codegen.base.netspec import NetworkSpec
from codegen.network.links import Realisation, realise

CFG = load_config(Path(__file__).resolve().parents[1] / "configs/dq250.toml")
A, B = CFG.model.A, CFG.model.B


@pytest.fixture(scope="module")
def ctrls():
    return make_controllers(CFG)


def constant_net(sc: int, ca: int, n: int) -> Realisation:
    return realise(NetworkSpec(distribution="constant", sc_delay=(0, sc), ca_delay=(0, ca)), n)


def test_arx_plant_is_the_difference_equation_around_its_operating_point():
    p = ArxPlant(A, B, u0=1.0, y0=0.5)
    u = np.random.default_rng(2).normal(size=50) + 1.0
    y = [p.output()]
    for v in u:
        p.advance(v)
        y.append(p.output())
    dy, du = np.array(y) - 0.5, np.concatenate([[0.0, 0.0], u - 1.0])
    for k in range(2, 51):
        lhs = dy[k] + A[1] * dy[k - 1] + A[2] * (dy[k - 2] if k >= 2 else 0.0)
        assert lhs == pytest.approx(B[0] * du[k + 1] + B[1] * du[k], abs=1e-15)
    p.reset()
    assert p.output() == 0.5
    for _ in range(3000):
        p.advance(2.0)
    assert p.output() == pytest.approx(0.5 + sum(B) / sum(A), rel=1e-9)


def test_make_controllers_gives_the_six_named_controllers(ctrls):
    assert tuple(ctrls) == CONTROLLER_NAMES
    assert isinstance(ctrls["pi"], PiController) and isinstance(ctrls["smith"], SmithPredictor)
    assert [ctrls[n].scheduled for n in CONTROLLER_NAMES[3:]] == [False, False, True]
    assert ctrls["gpc_average"].d == (6,) and ctrls["gpc_identification"].d == (0,)
    assert ctrls["gpc_scheduled"].d == tuple(range(13))
    other = dataclasses.replace(CFG, model=dataclasses.replace(CFG.model, B=(6.624e-5, 2.44e-4)))
    assert make_controllers(CFG, other)["pi"].kp == pytest.approx(ctrls["pi"].kp / 2)


def test_actuator_holds_the_newest_command_and_u0_before_the_first():
    net = constant_net(2, 3, 40)
    res = run_closed_loop(ArxPlant(A, B), PiController(1.0, 10.0, 1e-3, u_min=-9, u_max=9), net,
                          np.full(40, 0.01), 0.25, 0.0)
    assert np.all(res.u_applied[:3] == 0.25)
    assert np.array_equal(res.u_applied[3:], res.u[:-3])
    assert res.fresh.tolist() == [False, False] + [True] * 38
    assert res.tau.tolist() == [0, 0] + [2] * 38
    zero = run_closed_loop(ArxPlant(A, B), PiController(1.0, 10.0, 1e-3, u_min=-9, u_max=9),
                           constant_net(0, 0, 40), np.full(40, 0.01), 0.25, 0.0)
    assert np.array_equal(zero.u_applied, zero.u)


@pytest.mark.parametrize("sc, ca", [(0, 6), (3, 3), (6, 0), (2, 1), (0, 0)])
def test_gpc_over_a_constant_network_delay_is_the_design_reference_loop(sc, ca):
    # With τ_sc + τ_ca = d the controller sees A y = B u(k - 1 - d), the loop
    # of gpc.closed_loop_arx for the row designed for d: the loop's timing
    # adds the two network delays to the plant's own sample of delay.
    d, n = sc + ca, 200
    row = design_method(CFG, "gain_scheduled", check=False, analyse=False).rows[d]
    c = GpcController(RstTable.from_rows([row]), u_min=-1e9, u_max=1e9, scheduled=False)
    res = run_closed_loop(ArxPlant(A, B), c, constant_net(sc, ca, n), np.full(n, 0.01), 0.0, 0.0)
    y_ref, u_ref = closed_loop_arx(A, B, d, row, 0.01, n)
    measured = np.concatenate([np.zeros(sc), res.y[:n - sc]])
    np.testing.assert_allclose(res.u, u_ref, rtol=0, atol=1e-9 * np.max(np.abs(u_ref)))
    np.testing.assert_allclose(measured, y_ref, rtol=0, atol=1e-9 * 0.01)


def test_the_same_realisation_replays_the_same_run(ctrls):
    net = realise(dataclasses.replace(CFG.network, loss_sc=0.1, loss_ca=0.1), 150, seed=5)
    r = np.full(150, 0.01)
    for name in CONTROLLER_NAMES:
        a = run_closed_loop(ArxPlant(A, B), ctrls[name], net, r, 0.0, 0.0)
        b = run_closed_loop(ArxPlant(A, B), ctrls[name], net, r, 0.0, 0.0)
        for f in ("y", "u", "u_applied", "d_hat"):
            assert np.array_equal(getattr(a, f), getattr(b, f)), (name, f)


def test_every_controller_reaches_the_setpoint_on_the_model(ctrls):
    n = 800
    net = realise(CFG.network, n, seed=1)
    for name in CONTROLLER_NAMES:
        res = run_closed_loop(ArxPlant(A, B), ctrls[name], constant_net(0, 0, n) if name == "pi_no_delay" else net,
                              np.full(n, 0.01), 0.0, 0.0)
        assert abs(res.y[-1] - 0.01) < 1e-3 * 0.01, name
        assert np.all(res.u >= 0.0) and np.all(res.u <= 12.0)
    sched = run_closed_loop(ArxPlant(A, B), ctrls["gpc_scheduled"], net, np.full(n, 0.01), 0.0, 0.0)
    assert sched.d_hat[0] == 12 and set(sched.d_hat.tolist()) <= set(range(13))
    assert np.all(run_closed_loop(ArxPlant(A, B), ctrls["pi"], net, np.full(n, 0.01), 0.0, 0.0).d_hat == -1)


def test_physical_plant_rests_at_its_operating_point_and_charges_on_a_step():
    from codegen.model.plant import PlantModel
    from codegen.model.simulator import Simulator

    sim = Simulator(PlantModel(CFG.plant), CFG.T)
    p = PhysicalPlant(sim, 0.08)
    x0 = p.output()
    assert x0 == pytest.approx(float(sim.initial_state(0.08)[7]))
    for _ in range(10):
        p.advance(0.08)
    assert p.output() == pytest.approx(x0, rel=1e-9)
    for _ in range(20):
        p.advance(0.085)
    assert p.output() > x0
    p.reset()
    assert p.output() == x0
