"""The baselines on the controllers' step interface: velocity-form PI and a delay-adaptive Smith predictor."""

from __future__ import annotations

from typing import Sequence

from codegen.law.gpc import DelayWindow

__all__ = [
    "PiController",
    "SmithPredictor",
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
