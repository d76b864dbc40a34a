"""ARX identification of the physical simulator around an operating point (``codegen identify``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from codegen.base.config import Config
from codegen.model.arx import ArxModel, IdentError, fit_arx, fit_percent, prbs, simulate_arx
from codegen.model.plant import PlantModel
from codegen.model.simulator import Simulator

__all__ = ["IdentResult", "identify_from_config"]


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




