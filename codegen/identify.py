"""ARX identification of the physical simulator around an operating point (``codegen identify``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .config import Config, ModelSpec, config_to_toml
from .ident import ArxModel, IdentError, fit_arx, fit_percent, prbs, simulate_arx
from .plant import PlantModel
from .simulator import Simulator
from .tuning import smallest_lambda_without_overshoot

__all__ = ["IdentResult", "identify_from_config", "identified_config", "identified_config_text"]


@dataclass(frozen=True)
class IdentResult:
    """An identified model with its fit and the experiment it came from."""

    model: ArxModel
    u0: float
    y0: float
    P_R0: float
    fit_estimation: float
    fit_validation: float
    samples: int
    u_est: np.ndarray
    y_est: np.ndarray
    u_val: np.ndarray
    y_val: np.ndarray

    def report(self) -> str:
        m = self.model
        fmt = lambda xs: "[" + ", ".join(f"{x:.6g}" for x in xs) + "]"  # noqa: E731
        cfmt = lambda zs: "[" + ", ".join(  # noqa: E731
            f"{z.real:.6g}" if abs(z.imag) < 1e-12 else f"{z.real:.6g}{z.imag:+.6g}j" for z in zs) + "]"
        return "\n".join([
            f"ARX({len(m.A) - 1}, {len(m.B)}, {m.nk}) around u0 = {self.u0:g} V "
            f"(P_R0 = {self.P_R0:.4g} Pa, x_p0 = {self.y0:.6g} m), {self.samples} samples per run",
            f"A = {fmt(m.A)}",
            f"B = {fmt(m.B)}   (coefficients of u(k-{m.nk}) ...)",
            f"fit: {self.fit_estimation:.2f} % on estimation data, {self.fit_validation:.2f} % on validation data",
            f"poles = {cfmt(m.poles())}   |poles| = {fmt(np.abs(m.poles()))}",
            f"zeros = {cfmt(m.zeros())}",
            f"DC gain = {m.dc_gain:.6g} m/V",
        ])


def _experiment(sim: Simulator, plant: PlantModel, u0: float, du: np.ndarray, settle: int):
    """Run u0 + du after ``settle`` samples at u0; deviations of x_p from its start value."""
    z0 = plant.equilibrium(u0)
    u = np.concatenate([np.full(settle, u0), u0 + du])
    res = sim.run(u, z0=z0)
    x_p = res.x_p
    y = x_p[settle:-1]  # y(k) measured at the start of sample k
    return y - y[0], float(y[0]), float(res.P_R[settle])


def identify_from_config(cfg: Config) -> IdentResult:
    """Identify ARX(na, nb, nk) from a PRBS run of the simulator, validated on a second PRBS.

    Raises
    ------
    IdentError
        When the operating point has no equilibrium (the valve chatters) or
        the fit fails.
    """
    spec = cfg.identification
    plant = PlantModel(cfg.plant)
    if plant.equilibrium(spec.u0) is None:
        raise IdentError(f"{cfg.source}: identification.u0: {spec.u0:g} V has no valve equilibrium "
                         "(chatter band); choose another operating point")
    sim = Simulator(plant, cfg.T)
    length = (2**spec.prbs_bits - 1) * spec.bit_hold
    settle = int(round(spec.settle_time / cfg.T))
    u_est = spec.amplitude * prbs(spec.prbs_bits, spec.bit_hold, length, seed=1)
    u_val = spec.amplitude * prbs(spec.prbs_bits, spec.bit_hold, length, seed=spec.validation_seed)
    y_est, y0, P_R0 = _experiment(sim, plant, spec.u0, u_est, settle)
    y_val, _, _ = _experiment(sim, plant, spec.u0, u_val, settle)
    model = fit_arx(u_est, y_est, spec.na, spec.nb, spec.nk)
    return IdentResult(
        model=model, u0=spec.u0, y0=y0, P_R0=P_R0,
        fit_estimation=fit_percent(y_est, simulate_arx(model, u_est)),
        fit_validation=fit_percent(y_val, simulate_arx(model, u_val)),
        samples=length, u_est=u_est, y_est=y_est, u_val=u_val, y_val=y_val,
    )


def identified_config(cfg: Config, result: IdentResult) -> Config:
    """The design config for the identified model.

    λ follows the same rule as the paper's design: the smallest value on a
    1-2-5 grid whose step on the model has no overshoot (< 0.5 %) for every
    delay (:func:`codegen.tuning.smallest_lambda_without_overshoot`).
    Horizons follow the paper's rule for the identified order: hc = na + 1,
    hi = d + 1, hp = d + hc. (A prediction horizon of one dominant time
    constant gives a faster design on the model, but one that delay jitter
    destabilises; see the README.)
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
        # An identified design is its own identified config (codegen.config.identified_path).
        compare=dataclasses.replace(cfg.compare, identified_config=""),
    )


def identified_config_text(cfg: Config, result: IdentResult) -> str:
    """TOML text of :func:`identified_config` with a header saying where it came from."""
    m = result.model
    header = (
        f"Identified by codegen identify from {cfg.source}: ARX({len(m.A) - 1}, {len(m.B)}, {m.nk})\n"
        f"of the simulator around u0 = {result.u0:g} V, fit {result.fit_validation:.2f} % on validation data.\n"
        "gpc: hc = na + 1, hi = d + 1, hp = d + hc as in the paper; lambda the smallest\n"
        "on a 1-2-5 grid with no overshoot for every delay and a compare.step that stays inside the\n"
        "actuator limits. Actuator limits: the\n"
        "voltage range in which the valve equilibrium keeps P_T <= P_R <= P_S."
    )
    return config_to_toml(identified_config(cfg, result), header=header)
