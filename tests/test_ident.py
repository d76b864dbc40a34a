"""Tests of PRBS generation and least-squares ARX identification."""

import numpy as np
import pytest

from codegen.model.arx import ArxModel, IdentError, fit_arx, fit_percent, prbs, simulate_arx

PAPER = ArxModel(A=(1.0, -1.781, 0.8039), B=(3.312e-5, 1.22e-4), nk=1)


def test_prbs_is_a_held_maximum_length_sequence():
    u = prbs(7, 3, 3 * 127)
    assert set(np.unique(u)) == {-1.0, 1.0}
    bits = u[::3]
    assert np.all(u.reshape(-1, 3) == bits[:, None])
    # An m-sequence of 2^7 - 1 bits has one more +1 than -1.
    assert bits.sum() in (1.0, -1.0)
    assert not np.array_equal(prbs(7, 3, 381, seed=1), prbs(7, 3, 381, seed=5))


def test_fit_recovers_an_exact_arx_system():
    u = prbs(10, 3, 3000)
    fitted = fit_arx(u, simulate_arx(PAPER, u), 2, 2, 1)
    assert np.allclose(fitted.A, PAPER.A, rtol=0, atol=1e-9)
    assert np.allclose(fitted.B, PAPER.B, rtol=1e-7, atol=0.0)


def test_fit_with_input_delay():
    model = ArxModel(A=(1.0, -0.5), B=(0.2, 0.1), nk=3)
    u = prbs(9, 2, 2000)
    fitted = fit_arx(u, simulate_arx(model, u), 1, 2, 3)
    assert np.allclose(fitted.B, model.B, rtol=1e-9)
    assert np.allclose(fitted.B_design, (0.0, 0.0, 0.2, 0.1), rtol=1e-9)


def test_paper_model_properties():
    assert PAPER.dc_gain == pytest.approx(1.5512e-4 / 0.0229, rel=1e-12)
    assert PAPER.zeros() == pytest.approx([-1.22e-4 / 3.312e-5])


def test_fit_percent_is_100_for_a_perfect_model_and_less_with_noise():
    y = np.sin(np.linspace(0, 10, 200))
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, y + 0.1) < 100.0
    with pytest.raises(IdentError):
        fit_percent(np.ones(5), np.ones(5))


def test_unexciting_input_is_rejected():
    u = np.ones(500)
    with pytest.raises(IdentError, match="rank-deficient"):
        fit_arx(u, simulate_arx(PAPER, u) * 0.0, 2, 2, 1)
