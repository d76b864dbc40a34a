"""The baselines on the controllers' step interface: velocity-form PI and a delay-adaptive Smith predictor.

Each has an array form over m instances (:class:`BatchPiController`,
:class:`BatchSmithPredictor`) that performs, per instance, the IEEE-754
operations of the scalar step in the same order (elementwise numpy
operations, no reductions, no fused multiply-add) and the same integer
delay window, so column i equals the scalar controller stepped on column
i's inputs bit for bit (tested).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from codegen.law.gpc import DelayWindow
from codegen.law.gpc_batch import BatchDelayWindow

__all__ = [
    "PiController",
    "SmithPredictor",
    "BatchPiController",
    "BatchSmithPredictor",
]


class PiController:
    """Velocity-form PI with clamping anti-windup: Δu = Kp·(e − e_prev) + Ki·T·e."""

    def __init__(self, kp: float, ki: float, T: float, *, u_min: float, u_max: float, name: str = "pi"):
        self.kp, self.ki_t, self.name = kp, ki * T, name
        self.u_min, self.u_max = u_min, u_max
        self.reset()

    def reset(self, u0: float = 0.0, y0: float = 0.0) -> None:
        self.u_prev = u0
        self.e_prev = 0.0
        self.status = 0

    def control(self, y: float, r: float) -> float:
        e = r - y
        u = self.u_prev + self.kp * (e - self.e_prev) + self.ki_t * e
        u = min(max(u, self.u_min), self.u_max)
        self.e_prev = e
        self.u_prev = u
        return u

    def step(self, y: float, tau: int, new: bool, r: float) -> float:
        return self.control(y, r)


class SmithPredictor:
    """PI around a delay-free model, with the model delay following d̂ = 2·mean τ_sc.

    The measured round trip is estimated as twice the sensor→controller
    delay (the same symmetric-delay assumption as the gain scheduling), with
    the same window and rounding; the feedback is y + ŷ(k) − ŷ(k − d̂).
    """

    def __init__(self, pi: PiController, A: Sequence[float], B: Sequence[float], *, d_min: int,
                 d_max: int, window: int = 10, tau_source: str = "message", name: str = "smith"):
        self.pi, self.A, self.B, self.name = pi, list(A), list(B), name
        self.d_max = d_max
        self.window = DelayWindow(window, d_min, d_max, tau_source)
        self.tau_source = tau_source
        self.reset()

    def reset(self, u0: float = 0.0, y0: float = 0.0) -> None:
        self.pi.reset(u0, y0)
        self.window.reset()
        gain = sum(self.B) / sum(self.A)
        self.model_y = [gain * u0] * (self.d_max + len(self.A))  # ŷ(k), ŷ(k-1), …
        self.model_u = [u0] * len(self.B)  # u(k-1), u(k-2), …
        self.status = 0

    def step(self, y: float, tau: int, new: bool, r: float) -> float:
        self.window.observe(tau, new)
        d_hat, _ = self.window.estimate()
        # ŷ(k) of the delay-free model A ŷ(k) = B u(k-1).
        yk = sum(b * u for b, u in zip(self.B, self.model_u))
        yk -= sum(a * yy for a, yy in zip(self.A[1:], self.model_y))
        self.model_y = [yk] + self.model_y[:-1]
        feedback = y + yk - self.model_y[d_hat]
        u = self.pi.control(feedback, r)
        self.model_u = [u] + self.model_u[:-1]
        return u


def _columns(v, m: int) -> np.ndarray:
    """A number or an (m,) array as a fresh float64 array of m values."""
    return np.broadcast_to(np.asarray(v, dtype=np.float64), (m,)).copy()


class BatchPiController:
    """m copies of one :class:`PiController`, stepped as arrays over the instances.

    Parameters
    ----------
    controller : PiController
        The scalar law (only read).
    m : int
        Number of instances.
    """

    def __init__(self, controller: PiController, m: int):
        self.c, self.m = controller, int(m)
        self.reset()

    def reset(self, u0=0.0, y0=0.0) -> None:
        """As :meth:`PiController.reset`; ``u0`` a number or one value per instance."""
        self.u_prev = _columns(u0, self.m)
        self.e_prev = np.zeros(self.m)

    def control(self, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        """:meth:`PiController.control` of every instance; returns u (m,)."""
        c = self.c
        e = r - y
        u = self.u_prev + c.kp * (e - self.e_prev) + c.ki_t * e
        # Python's min(max(u, lo), hi), NaN and signed zeros included.
        u = np.where(c.u_min > u, c.u_min, u)
        u = np.where(c.u_max < u, c.u_max, u)
        self.e_prev = e
        self.u_prev = u
        return u

    def step(self, y: np.ndarray, tau: np.ndarray, new: np.ndarray, r: np.ndarray) -> np.ndarray:
        """:meth:`PiController.step` of every instance (τ and ``new`` are not used)."""
        return self.control(y, r)


class BatchSmithPredictor:
    """m copies of one :class:`SmithPredictor`, stepped as arrays over the instances.

    Parameters
    ----------
    controller : SmithPredictor
        The scalar law (only read).
    m : int
        Number of instances.
    """

    def __init__(self, controller: SmithPredictor, m: int):
        self.c, self.m = controller, int(m)
        self.pi = BatchPiController(controller.pi, m)
        self.L = controller.d_max + len(controller.A)
        self.ar = np.arange(self.m)
        self.reset()

    def reset(self, u0=0.0, y0=0.0) -> None:
        """As :meth:`SmithPredictor.reset`; ``u0`` a number or one value per instance."""
        c, m = self.c, self.m
        self.pi.reset(u0, y0)
        self.window = BatchDelayWindow.like(c.window, m)
        u = _columns(u0, m)
        gain = sum(c.B) / sum(c.A)
        # Ring buffer of ŷ(k), ŷ(k-1), …: model_y[j] = buf[(head + j) % L].
        self.buf = np.empty((self.L, m))
        self.buf[:] = gain * u
        self.head = 0
        self.model_u = [u] * len(c.B)

    def step(self, y: np.ndarray, tau: np.ndarray, new: np.ndarray, r: np.ndarray) -> np.ndarray:
        """:meth:`SmithPredictor.step` of every instance; returns u (m,)."""
        c, L = self.c, self.L
        self.window.observe(tau, new)
        d_hat, _ = self.window.estimate()
        # The scalar sums start from the integer 0, as Python's sum() does.
        yk = 0
        for b, uu in zip(c.B, self.model_u):
            yk = yk + b * uu
        s = 0
        for a, v in zip(c.A[1:], self._model_y()):
            s = s + a * v
        yk = yk - s
        self.head = (self.head - 1) % L
        self.buf[self.head] = yk
        feedback = y + yk - self.buf[(self.head + d_hat) % L, self.ar]
        u = self.pi.control(feedback, r)
        self.model_u = [u] + self.model_u[:-1]
        return u

    def _model_y(self):
        """ŷ(k−1), ŷ(k−2), … before this step's shift (the scalar ``model_y``)."""
        L = self.L
        return (self.buf[(self.head + j) % L] for j in range(L))
