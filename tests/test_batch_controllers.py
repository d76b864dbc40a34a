"""The array forms of the controllers (codegen.law.baselines, codegen.law.gpc_batch): each column is the scalar law, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from codegen.law.baselines import BatchPiController, BatchSmithPredictor, PiController, SmithPredictor
from codegen.law.gpc import STATUS_RESET_FALLBACK, GpcController, RstTable
from codegen.law.gpc_batch import BatchDelayWindow, BatchGpcController
from codegen.study.batch_loop import batch_controller

A, B = (1.0, -1.781, 0.8039), (3.312e-5, 1.22e-4)
M, N = 7, 400


def bits(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def inputs(seed: int):
    """(y, tau, new, r), each (N, M): measurements around the setpoint, delays 0..9, some frames missing."""
    rng = np.random.default_rng(seed)
    y = rng.normal(0.01, 0.004, (N, M))
    y[rng.random((N, M)) < 0.01] = 0.0  # exact zeros: the signed-zero cases of min/max and sums
    tau = rng.integers(0, 10, (N, M)).astype(np.uint16)
    new = rng.random((N, M)) < 0.7
    r = np.where(np.arange(N)[:, None] < N // 2, 0.01, 0.02) + rng.normal(0, 1e-3, (N, M))
    return y, tau, new, r


def pi(**kw) -> PiController:
    return PiController(kw.get("kp", 40.0), kw.get("ki", 900.0), 1e-3, u_min=kw.get("u_min", 0.0),
                        u_max=kw.get("u_max", 0.3))


def smith(tau_source: str) -> SmithPredictor:
    return SmithPredictor(pi(), A, B, d_min=0, d_max=12, window=5, tau_source=tau_source)


def scalar_run(make, y, tau, new, r, u0):
    out = np.empty((N, M))
    for j in range(M):
        c = make()
        c.reset(float(u0[j]), 0.0)
        for k in range(N):
            out[k, j] = c.step(float(y[k, j]), int(tau[k, j]), bool(new[k, j]), float(r[k, j]))
    return out


@pytest.mark.parametrize("make", [pi, lambda: pi(kp=400.0, ki=9e4, u_max=0.05), lambda: smith("message"),
                                  lambda: smith("age")], ids=["pi", "pi_saturating", "smith_message", "smith_age"])
def test_each_column_of_the_batch_baseline_is_the_scalar_controller_bit_for_bit(make):
    y, tau, new, r = inputs(11)
    u0 = np.linspace(0.0, 0.2, M)
    ref = scalar_run(make, y, tau, new, r, u0)
    batch = batch_controller(make(), M)
    assert isinstance(batch, (BatchPiController, BatchSmithPredictor))
    batch.reset(u0, 0.0)
    got = np.array([batch.step(y[k], tau[k], new[k], r[k]) for k in range(N)])
    assert np.array_equal(bits(got), bits(ref))
    # The test exercises the limits (saturating PI) and the delay window (Smith) on some columns only.
    if make().__class__ is PiController and batch.c.u_max == 0.05:
        assert 0 < np.count_nonzero(got == 0.05) < got.size


def test_the_batch_delay_window_is_the_scalar_window_per_instance():
    from codegen.law.gpc import DelayWindow

    rng = np.random.default_rng(5)
    for rule in ("message", "age"):
        scalar = [DelayWindow(4, 2, 9, rule) for _ in range(M)]
        batch = BatchDelayWindow.like(scalar[0], M)
        for _ in range(60):
            tau = rng.integers(0, 12, M).astype(np.uint16)
            new = rng.random(M) < 0.4
            for j, w in enumerate(scalar):
                w.observe(int(tau[j]), bool(new[j]))
            batch.observe(tau, new)
            d, clamped = batch.estimate()
            assert [w.estimate() for w in scalar] == list(zip(d.tolist(), clamped.tolist()))
            assert [w.ring for w in scalar] == batch.ring.tolist()
            assert [w.total for w in scalar] == batch.total.tolist()


def test_a_batch_gpc_reset_per_column_is_the_scalar_reset_of_each_column():
    t = RstTable(d=(0,), R=((1.0, 0.5),), S=((2.0, -1.0),), T=(1.0,))
    c = GpcController(t, u_min=0.0, u_max=10.0, scheduled=False, u0=1.0, y0=0.5)
    u0 = np.array([0.0, 2.0, 20.0, math.nan, 3.0])
    y0 = np.array([0.1, -0.2, 0.3, 0.4, math.inf])
    b = BatchGpcController(c, 5)
    b.reset(u0, y0)
    for j in range(5):
        c.reset(float(u0[j]), float(y0[j]))
        assert (bits(b.u_prev[j]), bits(b.r_prev[j]), int(b.status[j])) == (bits(c.u_prev), bits(c.r_prev), c.status)
        assert bits(b.yh[:, j]).tolist() == bits(c.yh).tolist()
    assert (b.status & STATUS_RESET_FALLBACK).tolist() == [0, 0, 32, 32, 32]
    # The fallback is reported by the first step only, per column.
    y = np.full(5, 0.1)
    b.step(y, np.zeros(5, np.uint16), np.ones(5, bool), y)
    assert (b.out_status & STATUS_RESET_FALLBACK).tolist() == [0, 0, 32, 32, 32]
    b.step(y, np.zeros(5, np.uint16), np.ones(5, bool), y)
    assert not (b.out_status & STATUS_RESET_FALLBACK).any()


def test_a_float32_gpc_has_no_batch_loop():
    t = RstTable(d=(0,), R=((1.0, 0.5),), S=((2.0, -1.0),), T=(1.0,))
    with pytest.raises(TypeError, match="float64"):
        batch_controller(GpcController(t, u_min=0.0, u_max=1.0, scheduled=False, dtype=np.float32), 3)
