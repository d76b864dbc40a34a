"""Choosing λ: the smallest weight on a 1-2-5 grid whose step has no overshoot for every delay."""

from __future__ import annotations

import numpy as np

from codegen.design.gpc import DesignError, closed_loop_arx, design_delay

__all__ = ["lambda_grid", "step_overshoot", "smallest_lambda_without_overshoot"]


def lambda_grid(low: float, high: float) -> list[float]:
    """1, 2, 5 × 10^k from ``low`` to ``high``."""
    out = []
    for k in range(int(np.floor(np.log10(low))), int(np.ceil(np.log10(high))) + 1):
        for m in (1.0, 2.0, 5.0):
            v = float(f"{m}e{k}")
            if low <= v <= high:
                out.append(v)
    return out


def step_overshoot(A, B, d: int, design, n: int) -> tuple[float, float, float]:
    """(overshoot fraction, min u, max u) of a unit setpoint step on the design model, from rest."""
    y, u = closed_loop_arx(A, B, d, design, 1.0, n)
    return float(max(y.max() - 1.0, 0.0)), float(u.min()), float(u.max())


def smallest_lambda_without_overshoot(A, B, d_values, hc: int, hi_after_delay: int, hp_after_delay: int,
                                      T_s: float, max_overshoot: float = 0.005,
                                      low: float = 1e-8, high: float = 1e8, n: int = 3000,
                                      step: float = 1.0, u_room: tuple[float, float] = (-np.inf, np.inf)) -> float:
    """The smallest λ on the grid for which every delay's design is stable and overshoots < ``max_overshoot``.

    This is the rule behind the shipped λ: the fastest design that still has
    (almost) no overshoot on its own model, the paper's claim for the GPC,
    and whose voltage for a setpoint step of ``step`` stays inside
    ``u_room`` (the actuator range around the operating point), so the
    design is not one that only saturation keeps in check.

    Raises
    ------
    DesignError
        If no λ on the grid qualifies.
    """
    d_values = list(d_values)
    ends = [d_values[0], d_values[-1]]
    limits = (max_overshoot, step, u_room)
    for lam in lambda_grid(low, high):
        # Screen on the extreme delays, then confirm on every delay.
        if _qualifies(A, B, ends, hc, hi_after_delay, hp_after_delay, lam, T_s, limits, n) and \
                _qualifies(A, B, d_values, hc, hi_after_delay, hp_after_delay, lam, T_s, limits, n):
            return lam
    raise DesignError(f"no lambda in [{low:g}, {high:g}] gives a stable step without overshoot",
                      field="gpc.lambda")


def _qualifies(A, B, d_values, hc, hi_after_delay, hp_after_delay, lam, T_s, limits, n) -> bool:
    max_overshoot, step, (room_lo, room_hi) = limits
    for d in d_values:
        try:
            row = design_delay(A, B, d, hc, hi_after_delay, hp_after_delay, lam, T_s=T_s)
        except DesignError:
            return False
        overshoot, u_lo, u_hi = step_overshoot(A, B, d, row, n + d)
        if overshoot >= max_overshoot:
            return False
        lo, hi = sorted((u_lo * step, u_hi * step))
        if lo < room_lo or hi > room_hi:
            return False
    return True
