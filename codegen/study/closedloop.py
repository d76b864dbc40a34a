"""Closed loops over the network: the controllers of a config and the sample loop (plants: :mod:`codegen.study.plants`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from codegen.base.config import Config, paper_horizons
from codegen.design.methods import design_methods
from codegen.law.baselines import PiController, SmithPredictor
from codegen.law.gpc import TAU_MAX, GpcController
from codegen.network.links import Realisation
from codegen.study.plants import ArxPlant, PhysicalPlant  # re-exported: the loop's plants

__all__ = [
    "ArxPlant",
    "PhysicalPlant",
    "LoopResult",
    "CONTROLLER_NAMES",
    "pi_tuning",
    "make_controllers",
    "paper_settings",
    "paper_design",
    "configured_controller_name",
    "run_closed_loop",
]

CONTROLLER_NAMES = ("pi_no_delay", "pi", "smith", "gpc_average", "gpc_identification", "gpc_scheduled")


@dataclass(frozen=True)
class LoopResult:
    """Signals of one closed-loop run, one entry per sample k."""

    r: np.ndarray
    y: np.ndarray  # plant output at k
    u: np.ndarray  # voltage the controller sent at k
    u_applied: np.ndarray  # voltage the actuator held over sample k
    tau: np.ndarray  # age of the measurement the controller used
    fresh: np.ndarray
    d_hat: np.ndarray  # delay row the controller used (-1 when not a GPC)


def pi_tuning(A: Sequence[float], B: Sequence[float], T: float, tau_cl_factor: float = 1.0,
              kp: float = -1.0, ti: float = -1.0) -> tuple[float, float]:
    """(Kp, Ki) by lambda tuning on a first-order approximation of the model.

    τ = −T / ln|p| for the slowest pole p of A, K = B(1)/A(1); Ti = τ and
    Kp = τ / (K·τ_cl), τ_cl = ``tau_cl_factor``·τ. Positive ``kp``/``ti`` win.
    """
    gain = sum(B) / sum(A)
    slowest = float(np.max(np.abs(np.roots(A)))) if len(A) > 1 else 0.5
    tau = -T / np.log(slowest)
    kp_rule = tau / (gain * tau_cl_factor * tau)
    kp_v = kp if kp > 0 else kp_rule
    ti_v = ti if ti > 0 else tau
    return float(kp_v), float(kp_v / ti_v)


_PAPER_NAMES = {"average": "gpc_average", "identification": "gpc_identification",
                "gain_scheduled": "gpc_scheduled"}


def paper_settings(cfg: Config) -> Config:
    """``cfg`` with the paper's GPC settings: its horizon rule and no T-filter (λ per method as set)."""
    g = paper_horizons(cfg.gpc, len(cfg.model.A) - 1)
    return dataclasses.replace(cfg, gpc=dataclasses.replace(g, t_filter=(1.0,)))


def paper_design(cfg: Config) -> Config:
    """``cfg`` as the paper designs it: :func:`paper_settings`, gain scheduling, the scheduled method's λ as λ."""
    p = paper_settings(cfg)
    lam = p.gpc.lambda_scheduled if p.gpc.lambda_scheduled >= 0 else p.gpc.lam
    return dataclasses.replace(p, gpc=dataclasses.replace(p.gpc, lam=lam),
                               codegen=dataclasses.replace(p.codegen, method="gain_scheduled"))


def _is_paper(cfg: Config) -> bool:
    return (cfg.codegen.method in _PAPER_NAMES and cfg.gpc.horizon_rule == "paper"
            and cfg.gpc.t_filter == (1.0,))


def configured_controller_name(cfg: Config) -> str:
    """The name, among :func:`make_controllers`' keys, of the controller ``cfg`` generates C for.

    One of the paper's rows when ``cfg`` uses the paper's settings for one of
    its methods, else ``"gpc_tuned"``.
    """
    return _PAPER_NAMES[cfg.codegen.method] if _is_paper(cfg) else "gpc_tuned"


def make_controllers(cfg: Config, design_cfg: Config | None = None) -> dict:
    """The controllers of the comparison, designed from ``design_cfg`` (default ``cfg``).

    PI without and with the network, Smith, the paper's three GPC methods
    with the paper's settings (:func:`paper_settings`), and ``gpc_tuned``
    (the configured method with the configured horizons, λ and T-filter)
    where that differs from the paper's rows.
    """
    dc = design_cfg or cfg
    m, g, a = dc.model, dc.gpc, dc.actuator
    kp, ki = pi_tuning(m.A, m.B, dc.T, dc.pi.tau_cl_factor, dc.pi.kp, dc.pi.ti)
    methods = design_methods(paper_settings(dc))
    common = dict(u_min=a.u_min, u_max=a.u_max, window=g.schedule_window, tau_source=g.schedule_tau,
                  d_min=g.d_min, d_max=g.d_max)

    def pi(name):
        return PiController(kp, ki, dc.T, u_min=a.u_min, u_max=a.u_max, name=name)

    out = {
        "pi_no_delay": pi("pi_no_delay"),
        "pi": pi("pi"),
        "smith": SmithPredictor(pi("smith_pi"), m.A, m.B, d_min=g.d_min, d_max=g.d_max,
                                window=g.schedule_window, tau_source=g.schedule_tau, name="smith"),
    }
    for key, name in (("average", "gpc_average"), ("identification", "gpc_identification"),
                      ("gain_scheduled", "gpc_scheduled")):
        md = methods[key]
        out[name] = GpcController(md.table, scheduled=md.scheduled, name=name, **common)
    if not _is_paper(dc):
        out["gpc_tuned"] = configured_controller(dc)
    return out


def configured_controller(dc: Config, dtype=np.float64) -> GpcController:
    """The GPC of ``dc.codegen.method`` with ``dc``'s own settings (the one its C implements)."""
    from codegen.design.methods import design_method
    from codegen.law.gpc import gpc_controller

    return gpc_controller(dc, design_method(dc, dc.codegen.method), dtype=dtype, name="gpc_tuned")


def run_closed_loop(plant, controller, net: Realisation, r: np.ndarray, u0: float, y0: float) -> LoopResult:
    """Step plant, network and controller for len(r) samples.

    At tick k: the plant is sampled; the sensor frame of k is sent; the
    controller gets the newest received measurement with its age; its
    command is sent; the actuator holds the newest received command (u0
    before the first) over sample k.
    """
    n = r.size
    sc, ca = net.links()
    plant.reset()
    controller.reset(u0, y0)
    y = np.empty(n)
    u = np.empty(n)
    ua = np.empty(n)
    d_hat = np.full(n, -1, dtype=np.int64)
    # τ is a uint16_t on the ECU: an older measurement saturates at TAU_MAX.
    tau = np.minimum(np.where(sc.held >= 0, sc.age, 0), TAU_MAX)
    for k in range(n):
        y[k] = plant.output()
        h = sc.held[k]
        measured = y[h] if h >= 0 else y0
        u[k] = controller.step(measured, int(tau[k]), bool(sc.fresh[k]), float(r[k]))
        if isinstance(controller, GpcController):
            d_hat[k] = controller.active_delay
        hc = ca.held[k]
        ua[k] = u[hc] if hc >= 0 else u0
        plant.advance(ua[k])
    return LoopResult(r=r, y=y, u=u, u_applied=ua, tau=tau, fresh=sc.fresh.copy(), d_hat=d_hat)
