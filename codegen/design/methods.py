"""The paper's three ways to handle time-varying network delays (Section 3.3), as RST tables."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


from codegen.base.config import Config
from codegen.design.rst_table import RstTable, round_half_up_ratio
from codegen.base.errors import in_config
from codegen.design.gpc import DelayDesign, DesignError, design_delay, design_table

__all__ = ["METHODS", "PAPER_METHODS", "MethodDesign", "average_delay", "b_tilde", "buffer_settings",
           "design_method", "design_methods"]

PAPER_METHODS = ("average", "identification", "gain_scheduled")
"""The paper's three ways to handle the delays (Section 3.3)."""
METHODS = PAPER_METHODS + ("buffered",)
"""With the buffered (constant-delay) receiver: y of sample k − d_b, one design row."""


@dataclass(frozen=True)
class MethodDesign:
    """One delay-handling method: the model it designs on and its RST rows."""

    method: str
    B: tuple[float, ...]
    lam: float
    rows: tuple[DelayDesign, ...]
    buffer_delay: int | None = None  # d_b of the buffered method, else None

    @property
    def table(self) -> RstTable:
        return RstTable.from_rows(self.rows)

    @property
    def scheduled(self) -> bool:
        return self.method == "gain_scheduled"


def average_delay(d_min: int, d_max: int) -> int:
    """d = (d_m + d_M)/2, a half rounded up."""
    return round_half_up_ratio(d_min + d_max, 2)


def b_tilde(B, d_min: int, d_max: int) -> tuple[float, ...]:
    """B̃ of the identification method: n_B + d_M − d_m + 1 equal coefficients summing to B(1).

    With B = b0 + b1 q⁻¹ (n_B = 1) and d = 0..12 that is 14 coefficients;
    the paper's own indexing (b̃_0 … b̃_{n_B̃} with n_B̃ = n_B + d_M − d_m)
    would read as 15 if n_B counted coefficients rather than the degree.
    """
    n = (len(B) - 1) + d_max - d_min + 1
    value = sum(B) / n
    return (value,) * n


def buffer_settings(cfg: Config) -> tuple[int, int]:
    """(d_b, d) of the buffered method: the receiver's constant delay and the design row's delay.

    d_b defaults to the network's sensor→controller delay bound, so every
    frame that is not lost has arrived when its sample is read; d defaults
    to d_b plus the middle of the controller→actuator range ((lo + hi)/2, a
    half rounded up): the middle of the round trips the loop then sees.
    """
    g, net = cfg.gpc, cfg.network
    if net is None:
        sc_hi, ca_lo, ca_hi = g.d_max // 2, 0, g.d_max - g.d_max // 2
    elif net.distribution == "trace":
        sc_hi, ca_lo, ca_hi = max(net.trace_sc), min(net.trace_ca), max(net.trace_ca)
    elif net.distribution == "constant":
        sc_hi, ca_lo, ca_hi = net.sc_delay[1], net.ca_delay[1], net.ca_delay[1]
    else:
        sc_hi, (ca_lo, ca_hi) = net.sc_delay[1], net.ca_delay
    d_b = g.buffer_delay if g.buffer_delay >= 0 else sc_hi
    d = g.buffered_design_delay if g.buffered_design_delay >= 0 else d_b + round_half_up_ratio(ca_lo + ca_hi, 2)
    return d_b, d


def _lam(cfg: Config, method: str) -> float:
    per = {"average": cfg.gpc.lambda_average, "identification": cfg.gpc.lambda_identification,
           "gain_scheduled": cfg.gpc.lambda_scheduled, "buffered": cfg.gpc.lambda_buffered}[method]
    return cfg.gpc.lam if per < 0 else per


_LAMBDA_KEYS = {"average": "lambda_average", "identification": "lambda_identification",
                "gain_scheduled": "lambda_scheduled", "buffered": "lambda_buffered"}


def design_method(cfg: Config, method: str, check: bool = True, analyse: bool = True) -> MethodDesign:
    """Design one method's RST rows from ``cfg`` (λ per method where the config sets one).

    Raises
    ------
    DesignError
        ``FILE: FIELD: reason``, the field being the one whose value fails
        (the method's λ field when it sets one).
    """
    key = _LAMBDA_KEYS.get(method, "")
    rename = {"gpc.lambda": f"gpc.{key}"} if key and getattr(cfg.gpc, key, -1.0) >= 0 else None
    with in_config(cfg.source, rename):
        return _design_method(cfg, method, check, analyse)


def _design_method(cfg: Config, method: str, check: bool, analyse: bool) -> MethodDesign:
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r} (expected one of {', '.join(METHODS)})")
    g, m = cfg.gpc, cfg.model
    lam = _lam(cfg, method)
    common = dict(hc=g.hc, hi_after_delay=g.hi_after_delay, hp_after_delay=g.hp_after_delay,
                  lam=lam, alpha=g.reference_alpha, T_s=cfg.T, check=check, analyse=analyse,
                  t_filter=g.t_filter)
    if method == "average":
        d = average_delay(g.d_min, g.d_max)
        return MethodDesign(method, m.B, lam, (design_delay(m.A, m.B, d, **common),))
    if method == "identification":
        bt = b_tilde(m.B, g.d_min, g.d_max)
        return MethodDesign(method, bt, lam, (design_delay(m.A, bt, g.d_min, **common),))
    if method == "gain_scheduled":
        rows = design_table(m.A, m.B, dataclasses.replace(g, lam=lam), cfg.T, check=check, analyse=analyse)
        return MethodDesign(method, m.B, lam, rows)
    if method == "buffered":
        d_b, d = buffer_settings(cfg)
        if d_b > 1000:
            raise DesignError(f"{cfg.source}: gpc.buffer_delay: d_b = {d_b} exceeds 1000 samples")
        return MethodDesign(method, m.B, lam, (design_delay(m.A, m.B, d, **common),), buffer_delay=d_b)
    raise ValueError(f"unknown method {method!r} (expected one of {', '.join(METHODS)})")


def design_methods(cfg: Config, check: bool = True, analyse: bool = True) -> dict[str, MethodDesign]:
    """The paper's three methods."""
    return {m: design_method(cfg, m, check=check, analyse=analyse) for m in PAPER_METHODS}


