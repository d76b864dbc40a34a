"""PRBS excitation and least-squares ARX identification."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import max_len_seq

from codegen.base.errors import CodegenError

__all__ = ["IdentError", "ArxModel", "prbs", "fit_arx", "simulate_arx", "fit_percent"]


class IdentError(CodegenError):
    """The identification data or orders cannot give a model."""


@dataclass(frozen=True)
class ArxModel:
    """A(q⁻¹) y(k) = q^(-nk) B(q⁻¹) u(k), in deviations from an operating point.

    ``A`` is monic (a0 = 1); ``B`` holds nb coefficients b0..b_{nb-1}, so
    y(k) depends on u(k-nk) … u(k-nk-nb+1).
    """

    A: tuple[float, ...]
    B: tuple[float, ...]
    nk: int

    @property
    def B_design(self) -> tuple[float, ...]:
        """B in the design convention A y(k) = B u(k-1): nk-1 leading zeros."""
        return (0.0,) * (self.nk - 1) + self.B

    @property
    def dc_gain(self) -> float:
        return float(sum(self.B) / sum(self.A))

    def poles(self) -> np.ndarray:
        return np.roots(self.A)

    def zeros(self) -> np.ndarray:
        b = np.trim_zeros(np.asarray(self.B_design), "f")
        return np.roots(b) if b.size > 1 else np.array([])


def prbs(bits: int, bit_hold: int, length: int, seed: int = 1) -> np.ndarray:
    """A ±1 maximum-length sequence, each bit held ``bit_hold`` samples.

    ``seed`` chooses the start state of the shift register (any non-zero
    value below 2**bits), so two seeds give shifted, distinct sequences of
    the same spectrum: one for estimation, one for validation.
    """
    if not 1 <= seed < 2**bits:
        raise IdentError(f"prbs seed must be in 1..{2**bits - 1} (got {seed})")
    state = np.array([(seed >> k) & 1 for k in range(bits)], dtype=np.int8)
    seq = max_len_seq(bits, state=state)[0].astype(float) * 2.0 - 1.0
    held = np.repeat(seq, bit_hold)
    reps = -(-length // held.size)
    return np.tile(held, reps)[:length]


def fit_arx(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int) -> ArxModel:
    """Least-squares ARX(na, nb, nk) fit of y to u (equation-error criterion).

    Raises
    ------
    IdentError
        When the data are too short or not exciting enough for the orders.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise IdentError("u and y must be 1-D arrays of the same length")
    start = max(na, nk + nb - 1)
    rows = y.size - start
    if rows < 2 * (na + nb):
        raise IdentError(f"{y.size} samples are too few for ARX({na}, {nb}, {nk})")
    cols = [-y[start - k:y.size - k] for k in range(1, na + 1)]
    cols += [u[start - nk - k:u.size - nk - k] for k in range(nb)]
    phi = np.column_stack(cols)
    theta, _, rank, _ = np.linalg.lstsq(phi, y[start:], rcond=None)
    if rank < phi.shape[1]:
        raise IdentError(f"regressors are rank-deficient ({rank} < {phi.shape[1]}): the input does not excite the orders")
    return ArxModel(A=(1.0, *map(float, theta[:na])), B=tuple(map(float, theta[na:])), nk=nk)


def simulate_arx(model: ArxModel, u: np.ndarray) -> np.ndarray:
    """Simulated (not one-step-predicted) output of the model from rest."""
    u = np.asarray(u, dtype=float)
    y = np.zeros_like(u)
    a, b, nk = model.A, model.B, model.nk
    for k in range(u.size):
        acc = 0.0
        for i in range(1, len(a)):
            if k - i >= 0:
                acc -= a[i] * y[k - i]
        for i, bi in enumerate(b):
            if k - nk - i >= 0:
                acc += bi * u[k - nk - i]
        y[k] = acc
    return y


def fit_percent(y: np.ndarray, y_model: np.ndarray) -> float:
    """Normalised fit 100·(1 − ‖y − ŷ‖ / ‖y − mean(y)‖), as MATLAB's ``compare``."""
    y = np.asarray(y, dtype=float)
    den = np.linalg.norm(y - y.mean())
    if den == 0.0:
        raise IdentError("the output is constant: no fit can be computed")
    return float(100.0 * (1.0 - np.linalg.norm(y - np.asarray(y_model)) / den))
