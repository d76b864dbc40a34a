"""What the actuator limits allow: the fastest response of the physical plant to a setpoint step.

For a step of Δ from the operating point, the plant is started at rest at u0
and the voltage is held at the limit in the step's direction (u_max up,
u_min down) with no network delay: the earliest times at which x_p has moved
10 % and 90 % of Δ. When the plant's step response from u has no undershoot,
no admissible input moves x_p further by any time, so no controller reaches
90 % earlier; the 10–90 % rise of that response is the practical floor of
the rise time (a controller could in principle start later and cross
10–90 % faster, so it is a reference, not a proof). Requirements below it
are out of the actuator's reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from codegen.base.config import PlantParams

__all__ = ["LimitResponse", "fastest_step", "limit_responses"]


@dataclass(frozen=True)
class LimitResponse:
    """Times [s] at which the voltage-at-the-limit response crosses 10 % and 90 % of the step (inf: never)."""

    delta: float
    u_limit: float
    t10: float
    t90: float

    @property
    def rise(self) -> float:
        return self.t90 - self.t10 if math.isfinite(self.t90) else math.inf


def fastest_step(params: PlantParams, T: float, u0: float, u_limits: tuple[float, float], delta: float,
                 duration: float) -> LimitResponse:
    """The voltage-at-the-limit response of the simulator to a step of ``delta`` [m] (see the module docstring)."""
    from codegen.model.plant import PlantModel
    from codegen.model.simulator import Simulator

    sim = Simulator(PlantModel(params), T)
    u = u_limits[1] if delta > 0 else u_limits[0]
    z = sim.initial_state(u0)
    y0 = float(z[7])
    n = int(round(duration / T))
    moved = np.empty(n)
    for k in range(n):
        z = sim.step(z, u)
        moved[k] = (float(z[7]) - y0) / delta
    # Sample k holds x_p at time (k + 1)·T, as the closed loop's y(k + 1).
    times = []
    for level in (0.1, 0.9):
        hit = np.nonzero(moved >= level)[0]
        times.append(float(hit[0] + 1) * T if hit.size else math.inf)
    return LimitResponse(delta=float(delta), u_limit=float(u), t10=times[0], t90=times[1])


def limit_responses(cfg, design) -> dict[str, LimitResponse]:
    """:func:`fastest_step` of every step scenario of the validation (name → response), on ``cfg.plant``."""
    from codegen.study.campaign.validation import validation_scenarios

    limits = (design.actuator.u_min, design.actuator.u_max)
    return {sc.name: fastest_step(cfg.plant, cfg.T, design.model.u0, limits, sc.step, sc.duration)
            for sc in validation_scenarios(cfg) if sc.kind == "step"}
