"""The step response of a designed loop: rise, overshoot and settling, and the design's rise-time warning."""

from __future__ import annotations

import math

import numpy as np

from codegen.base.config import Config
from codegen.design.gpc import closed_loop_arx
from codegen.design.methods import design_method

__all__ = ["design_rise_warning", "step_metrics"]

def step_metrics(y: np.ndarray, target: float, T: float) -> tuple[float, float, float]:
    """(10–90 % rise time [s], overshoot [%], 2 % settling time [s]) of one response.

    Taken with :func:`control.step_info` on ``y − y[0]`` with the final
    value ``target − y[0]``, time from 0 at ``y[0]``. A response that never
    reaches 90 % has no rise or settling time (NaN) and no overshoot; one
    still outside the 2 % band at its last sample has no settling time;
    a non-finite response has none of the three.
    """
    y = np.asarray(y, dtype=float)
    yf = float(target) - float(y[0])
    if not (np.all(np.isfinite(y)) and math.isfinite(yf)) or yf == 0.0:
        return math.nan, math.nan, math.nan
    rel = y - y[0]
    # step_info indexes the first 90 % crossing without checking that one exists.
    if not np.any(math.copysign(1.0, yf) * (rel - 0.9 * yf) >= 0):
        return math.nan, 0.0, math.nan
    # Time in samples, scaled afterwards: equal sample counts give equal times
    # (differences of k·T would not, in the last bits).
    import control  # here: importing python-control costs about 1.5 s of a command's start

    info = control.step_info(rel, timepts=np.arange(y.size, dtype=float), final_output=yf)
    return float(info["RiseTime"]) * T, float(info["Overshoot"]), float(info["SettlingTime"]) * T


_WARN_SAMPLES = 5000  # the design model's step is simulated this long (plus the row's delay)


def design_rise_warning(cfg: Config) -> str | None:
    """One line when the configured GPC rises slower than ``requirements.rise_time_max`` on its own model.

    The first row of ``cfg.codegen.method``'s table, on its design model
    (the model's A and the method's B, the row's delay), without network,
    in closed loop (:func:`codegen.design.gpc.closed_loop_arx`) for a unit step
    from rest; its 10–90 % rise time against the bound. None when it is
    fast enough or the bound is inf.
    """

    bound = cfg.requirements.rise_time_max
    if not math.isfinite(bound):
        return None
    md = design_method(cfg, cfg.codegen.method, check=False, analyse=False)
    row = md.rows[0]
    n = _WARN_SAMPLES + int(row.d)
    with np.errstate(all="ignore"):
        y, _ = closed_loop_arx(cfg.model.A, md.B, row.d, row, 1.0, n, u0=0.0, y0=0.0)
    rise, _, _ = step_metrics(y, 1.0, cfg.T)
    if rise <= bound:
        return None
    g = cfg.gpc
    what = (f"nominal rise {rise * 1e3:.3g} ms" if math.isfinite(rise)
            else f"nominal step never reaches 90 % within {n * cfg.T:g} s")
    if g.horizon_rule == "paper":
        rule = f'horizon_rule = "paper" (hc = {g.hc}, hp = d + {g.hp_after_delay})'
        hint = 'try horizon_rule = "free" with a longer hp_after_delay'
    else:
        rule = f'horizon_rule = "free" (hc = {g.hc}, hi = d + {g.hi_after_delay}, hp = d + {g.hp_after_delay})'
        hint = "try a longer hp_after_delay or a smaller lambda"
    verb = "exceeds" if math.isfinite(rise) else "misses"
    return (f"gpc: {what} on the design model {verb} requirements.rise_time_max = {bound * 1e3:g} ms "
            f"with {rule}; {hint}")
