"""The design config for an identified ARX model: the paper's horizon rule and the λ rule."""

from __future__ import annotations

import dataclasses

from codegen.base.config import Config, ModelSpec
from codegen.base.config_toml import config_to_toml
from codegen.design.lambda_rule import smallest_lambda_without_overshoot
from codegen.model.identification import IdentResult
from codegen.model.plant import PlantModel

__all__ = [
    "identified_config",
    "identified_config_text",
]


def identified_config(cfg: Config, result: IdentResult) -> Config:
    """The design config for the identified model.

    λ follows the same rule as the paper's design: the smallest value on a
    1-2-5 grid whose step on the model has no overshoot (< 0.5 %) for every
    delay (:func:`codegen.design.lambda_rule.smallest_lambda_without_overshoot`).
    Horizons follow the paper's rule for the identified order: hc = na + 1,
    hi = d + 1, hp = d + hc. (A prediction horizon of one dominant time
    constant gives a faster design on the model, but one that delay jitter
    destabilises; see docs/decisions.md.)
    """
    m = result.model
    hc = len(m.A)
    hp = hc
    op = PlantModel(cfg.plant).operating_range()
    u_low, u_high = max(op.u_min, 0.0), op.u_max
    lam = smallest_lambda_without_overshoot(m.A, m.B_design, range(cfg.gpc.d_min, cfg.gpc.d_max + 1),
                                            hc, 1, hp, cfg.T, step=cfg.compare.step,
                                            u_room=(u_low - result.u0, u_high - result.u0))
    return dataclasses.replace(
        cfg,
        model=ModelSpec(source="identified", A=m.A, B=m.B_design, y_unit="m", u_unit="V",
                        u0=result.u0, y0=result.y0),
        # The paper's horizon rule for the identified order: hc = na + 1, hp = d + hc.
        gpc=dataclasses.replace(cfg.gpc, lam=float(lam), hc=hc, hi_after_delay=1, hp_after_delay=hp,
                                lambda_average=-1.0, lambda_identification=-1.0, lambda_scheduled=-1.0),
        actuator=dataclasses.replace(cfg.actuator, u_min=float(u_low), u_max=float(u_high)),
        # An identified design is its own identified config (codegen.base.config.identified_path).
        compare=dataclasses.replace(cfg.compare, identified_config=""),
    )


def identified_config_text(cfg: Config, result: IdentResult, origin: str = "the simulator") -> str:
    """TOML text of :func:`identified_config` with a header saying where it came from.

    ``origin`` names the data in the header: the simulator's PRBS runs, or a bench recording.
    """
    m = result.model
    header = (
        f"Identified by codegen identify from {cfg.source}: ARX({len(m.A) - 1}, {len(m.B)}, {m.nk})\n"
        f"of {origin} around u0 = {result.u0:g} V, fit {result.fit_validation:.2f} % on validation data.\n"
        "gpc: hc = na + 1, hi = d + 1, hp = d + hc as in the paper; lambda the smallest\n"
        "on a 1-2-5 grid with no overshoot for every delay and a compare.step that stays inside the\n"
        "actuator limits. Actuator limits: the\n"
        "voltage range in which the valve equilibrium keeps P_T <= P_R <= P_S."
    )
    return config_to_toml(identified_config(cfg, result), header=header)
