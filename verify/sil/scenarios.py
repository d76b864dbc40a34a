"""The closed-loop scenarios of ``codegen verify``: setpoints, network draws and injected faults, from a config.

A scenario is plain data: the setpoint per sample, one network
realisation (delays and losses in both directions), and faults injected
at the controller's inputs (corrupted sensor frames, a corrupted setpoint,
out-of-range delay stamps). Every loop of a scenario (C with twin, the
other real type, the design-level GPC) replays the same data.

Setpoint levels are scaled from the config: the step is ``compare.step``
around the operating point ``model.y0``; the saturation levels are set from
the model's DC gain so that u is driven past both actuator limits whatever
the units.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from codegen.base.config import Config
from codegen.model.arx import prbs
from codegen.base.netspec import NetworkSpec
from codegen.network.links import Realisation, realise

__all__ = ["LONG_RUN", "Scenario", "default_scenarios", "scenario_names"]

LONG_RUN = 100_000  # samples of the long run (the issue asks for >= 100,000)


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment.

    Attributes
    ----------
    name, description : str
    r : ndarray (n,)
        Setpoint per sample.
    net : Realisation
        Delays and losses of both links over the n samples.
    y_frames : dict
        Sensor frame j -> value sent instead of the plant's y(j) (NaN, inf,
        a huge value): every sample that holds frame j sees it.
    r_faults : dict
        Sample k -> setpoint value at k instead of r[k].
    tau_faults : dict
        Sample k -> delay stamp delivered at k with a new frame (a stamp
        beyond the table, or the uint16 maximum).
    """

    name: str
    description: str
    r: np.ndarray
    net: Realisation
    y_frames: dict[int, float] = field(default_factory=dict)
    r_faults: dict[int, float] = field(default_factory=dict)
    tau_faults: dict[int, int] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.r.size)

    @property
    def has_faults(self) -> bool:
        return bool(self.y_frames or self.r_faults or self.tau_faults)

    @property
    def constant_network(self) -> bool:
        """Constant delays both ways and no loss: the loop is time-invariant once the first frame is in."""
        n = self.net
        return bool(np.all(n.sc_delay == n.sc_delay[0]) and np.all(n.ca_delay == n.ca_delay[0])
                    and not n.sc_lost.any() and not n.ca_lost.any())


def _gain(cfg: Config) -> float:
    A, B = cfg.model.A, cfg.model.B
    s = sum(A)
    return sum(B) / s if s != 0.0 else math.inf


def scenario_names() -> tuple[str, ...]:
    return ("step_up", "step_down", "ramp", "prbs", "saturation", "delays_zero", "delays_max", "loss_10",
            "loss_30", "faults", "long")


def default_scenarios(cfg: Config, long_n: int = LONG_RUN, only: tuple[str, ...] | None = None,
                      scale: float = 1.0) -> list[Scenario]:
    """The scenarios of ``codegen verify`` for ``cfg``.

    Parameters
    ----------
    cfg : Config
        The design config: operating point, step size, actuator limits,
        network and delay range.
    long_n : int
        Samples of the long run.
    only : tuple of str, optional
        Names to keep (default: all of :func:`scenario_names`).
    scale : float
        Multiplies the length of every scenario but the long run (tests
        use a shorter set).
    """
    m, a, g = cfg.model, cfg.actuator, cfg.gpc
    net: NetworkSpec = cfg.network if cfg.network is not None else NetworkSpec()
    y0, s = m.y0, cfg.compare.step
    gain = _gain(cfg)
    span = a.u_max - a.u_min
    if math.isfinite(gain) and gain != 0.0:
        r_hi = y0 + gain * (a.u_max - m.u0) + 0.5 * abs(gain) * span
        r_lo = y0 + gain * (a.u_min - m.u0) - 0.5 * abs(gain) * span
    else:  # an integrating model: any large offset saturates
        r_hi, r_lo = y0 + 100.0 * s, y0 - 100.0 * s

    def n_of(k: int) -> int:
        return max(200, int(round(k * scale)))

    def steps(n: int, levels: list[tuple[int, float]]) -> np.ndarray:
        r = np.full(n, y0)
        for start, level in levels:
            r[min(start, n):] = level
        return r

    def prbs_r(n: int, hold: int, seed: int) -> np.ndarray:
        return y0 + 0.5 * s + 0.5 * s * prbs(9, hold, n, seed=seed)

    def draw(n: int, seed: int, **kw) -> Realisation:
        return realise(dataclasses.replace(net, **kw), n, seed=seed)

    sc_max, ca_max = net.sc_delay[1], net.ca_delay[1]
    out: list[Scenario] = []

    def add(name, desc, r, nt, **faults):
        if only is None or name in only:
            out.append(Scenario(name, desc, r, nt, **faults))

    n = n_of(2000)
    add("step_up", f"setpoint step +{s:g} at k = 100, network of the config",
        steps(n, [(100, y0 + s)]), draw(n, net.seed))
    n = n_of(3000)
    add("step_down", f"step to y0 + {2 * s:g} at k = 100, then down to y0 + {s:g} at k = {n // 2}",
        steps(n, [(100, y0 + 2 * s), (n // 2, y0 + s)]), draw(n, net.seed + 1))
    n = n_of(3000)
    k = np.arange(n)
    third = n // 3
    ramp = y0 + s * np.clip((k - 100) / third, 0.0, 1.0) - s * np.clip((k - 100 - 1.5 * third) / third, 0.0, 1.0)
    add("ramp", f"ramp up by {s:g} over {third} samples, hold, ramp back down", ramp, draw(n, net.seed + 2))
    n = n_of(5000)
    add("prbs", f"PRBS setpoint between y0 and y0 + {s:g}, bits held 60 samples", prbs_r(n, 60, 5),
        draw(n, net.seed + 3))
    n = n_of(3000)
    add("saturation", f"steps to {r_hi:.4g} and {r_lo:.4g}: u driven past u_max and u_min",
        steps(n, [(100, r_hi), (n // 3, r_lo), (2 * n // 3, y0 + s)]), draw(n, net.seed + 4))
    n = n_of(1500)
    add("delays_zero", "step; every delay 0 (constant), no loss",
        steps(n, [(100, y0 + s)]), draw(n, 0, distribution="constant", sc_delay=(0, 0), ca_delay=(0, 0),
                                       loss_sc=0.0, loss_ca=0.0))
    n = n_of(1500)
    add("delays_max", f"step; both delays constant at the network's maxima {sc_max} + {ca_max}, no loss",
        steps(n, [(100, y0 + s)]), draw(n, 0, distribution="constant", sc_delay=(sc_max, sc_max),
                                       ca_delay=(ca_max, ca_max), loss_sc=0.0, loss_ca=0.0))
    for pct in (10, 30):
        n = n_of(3000)
        add(f"loss_{pct}", f"PRBS setpoint, uniform delays, {pct} % of frames lost in each direction",
            prbs_r(n, 40, 7 + pct), draw(n, net.seed + pct, loss_sc=pct / 100, loss_ca=pct / 100))
    n = n_of(3000)
    big = 1e300
    # Consecutive pairs: S0*y - S1*y of two huge finite values is inf - inf.
    y_frames = {300: math.nan, 420: math.inf, 540: -math.inf, 660: big, 661: big, 900: 3.0e38, 901: 3.0e38,
                1100: -3.0e38, 1101: -3.0e38, 1200: 1.7e308, 1201: 1.7e308, 1300: 1.0e30, 1500: -1.0e30}
    r_faults = {1700: math.nan, 1800: math.inf, 1900: -math.inf, 2000: big}
    tau_faults = {2200: g.d_max + 5, 2201: g.d_max + 5, 2202: g.d_max + 5, 2400: 65535}
    keep = n - 200
    add("faults", "step; NaN, +-inf and huge sensor values, a NaN/inf/huge setpoint, delay stamps "
        "beyond the table and 65535",
        # Constant sensor delay, no loss: every corrupted frame is held once, in order.
        steps(n, [(100, y0 + s)]), draw(n, net.seed + 5, distribution="uniform", sc_delay=(sc_max, sc_max),
                                       loss_sc=0.0, loss_ca=0.0),
        y_frames={j: v for j, v in y_frames.items() if j < keep},
        r_faults={j: v for j, v in r_faults.items() if j < keep},
        tau_faults={j: v for j, v in tau_faults.items() if j < keep})
    if long_n > 0:
        add("long", f"{long_n} samples: PRBS setpoint, uniform delays, 20 % loss each way",
            prbs_r(long_n, 80, 11), draw(long_n, net.seed + 99, loss_sc=0.2, loss_ca=0.2))
    return out
