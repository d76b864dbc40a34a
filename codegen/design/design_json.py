"""The design stage: a validated config in, the per-delay GPC table out, as JSON."""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

from codegen import __version__
from codegen.base.config import Config
from codegen.base.errors import in_config
from codegen.design.gpc import DelayDesign, design_table

__all__ = ["Design", "build_design", "design_to_dict", "design_to_json"]

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Design:
    """Everything later stages need: the model, the horizons and one row per delay."""

    A: tuple[float, ...]
    B: tuple[float, ...]
    T: float
    d_min: int
    d_max: int
    lam: float
    hc: int
    hi_after_delay: int
    hp_after_delay: int
    reference_alpha: float
    u_min: float
    u_max: float
    y_unit: str
    u_unit: str
    model_source: str
    u0: float
    y0: float
    delays: tuple[DelayDesign, ...]
    # The T-filter T(q⁻¹) of every row ((1.0,): none) and gpc.horizon_rule.
    t_filter: tuple[float, ...] = (1.0,)
    horizon_rule: str = "paper"
    # codegen.numeric_type = "fixed": the derived formats, their derivation and the table in counts.
    fixed_point: dict | None = None


def build_design(cfg: Config, check: bool = True) -> Design:
    """Design the GPC for every delay d in d_min..d_max of ``cfg``.

    Raises
    ------
    codegen.design.gpc.DesignError
        When the closed loop is unstable for some delay (the message names
        the delay and the poles outside the unit circle).
    """
    g, m = cfg.gpc, cfg.model
    with in_config(cfg.source):
        rows = design_table(m.A, m.B, g, cfg.T, check=check)
    return Design(
        A=m.A, B=m.B, T=cfg.T, d_min=g.d_min, d_max=g.d_max, lam=g.lam, hc=g.hc,
        hi_after_delay=g.hi_after_delay, hp_after_delay=g.hp_after_delay,
        reference_alpha=g.reference_alpha, u_min=cfg.actuator.u_min, u_max=cfg.actuator.u_max,
        y_unit=m.y_unit, u_unit=m.u_unit, model_source=m.source, u0=m.u0, y0=m.y0, delays=rows,
        t_filter=tuple(float(v) for v in g.t_filter), horizon_rule=g.horizon_rule,
        fixed_point=_fixed_point(cfg, rows) if cfg.codegen.numeric_type == "fixed" else None,
    )


def _fixed_point(cfg: Config, rows) -> dict:
    """The fixed-point formats of the table (codegen.design.fixed_formats), with the derivation lines and the counts."""
    from codegen.design.rst_table import RstTable
    from codegen.design.fixed_formats import fixed_design

    with in_config(cfg.source):
        fd = fixed_design(cfg, RstTable.from_rows(rows))
    qt = fd.table
    out = fd.formats.as_dict()
    out["derivation"] = list(fd.derivation)
    out["counts"] = {"u_min": qt.u_min, "u_max": qt.u_max, "u0": qt.u0, "y0": qt.y0,
                     "rows": [{"d": d, "T": t, "S": list(sq), "R": list(rq)}
                              for d, t, sq, rq in zip(qt.d, qt.T, qt.S, qt.R)]}
    return out


def _num(x: float) -> float | str:
    # JSON has no infinity; python-control reports an infinite margin when
    # the loop never crosses the critical gain.
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if math.isnan(x):
        return "nan"
    return float(x)


def _row(r: DelayDesign) -> dict:
    return {
        "d": r.d,
        "hi": r.hi,
        "hp": r.hp,
        "gamma": [float(v) for v in r.gamma],
        "R": [float(v) for v in r.R],
        "S": [float(v) for v in r.S],
        "T": [float(v) for v in r.T],
        "poles": [[float(p.real), float(p.imag)] for p in r.poles],
        "spectral_radius": float(r.spectral_radius),
        "stability_margin": float(r.stability_margin),
        "gain_margin": _num(r.gain_margin),
        "phase_margin_deg": _num(r.phase_margin_deg),
    }


def design_to_dict(design: Design) -> dict:
    """The documented ``design.json`` schema (docs/commands.md, "design.json")."""
    return {
        "schema": SCHEMA_VERSION,
        "generator": f"codegen {__version__}",
        "model": {
            "source": design.model_source,
            "A": list(design.A),
            "B": list(design.B),
            "d_m": design.d_min,
            "d_M": design.d_max,
            "T": design.T,
            "y_unit": design.y_unit,
            "u_unit": design.u_unit,
            "u0": design.u0,
            "y0": design.y0,
        },
        "lambda": design.lam,
        "horizons": {
            "hc": design.hc,
            "hi": f"d + {design.hi_after_delay}",
            "hp": f"d + {design.hp_after_delay}",
            "hi_after_delay": design.hi_after_delay,
            "hp_after_delay": design.hp_after_delay,
            "horizon_rule": design.horizon_rule,
        },
        "reference_alpha": design.reference_alpha,
        "t_filter": [float(v) for v in design.t_filter],
        "actuator": {"u_min": design.u_min, "u_max": design.u_max},
        "delays": [_row(r) for r in design.delays],
        **({"fixed_point": design.fixed_point} if design.fixed_point is not None else {}),
    }


_NUMBER_LIST = re.compile(r"\[\s*([^\[\]{}]*?)\s*\]", re.S)


def design_to_json(design: Design) -> str:
    """Deterministic JSON text: fixed key order, shortest round-trip floats.

    Lists of numbers are kept on one line, so a row of coefficients reads
    as a row.
    """
    text = json.dumps(design_to_dict(design), indent=2)
    text = _NUMBER_LIST.sub(lambda m: "[" + re.sub(r",\s+", ", ", m.group(1)) + "]", text)
    return text + "\n"
