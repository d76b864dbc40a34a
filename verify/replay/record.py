"""Logs as an ECU would record them: a controller (the twin, or the generated C as the stand-in ECU) in closed loop.

The loop is the SIL's (:mod:`verify.sil.loop`): the config's plant, the
scenario's network links and faults, the controller stepped on the newest
received frame. Extra events make the logs the tests need: resets of the
controller before chosen samples (logged or not), and y values replaced
(NaN bursts) in the frames the controller receives.
"""

from __future__ import annotations

import numpy as np

from codegen.base.config import Config

from verify.binding.numeric import FixedCodec
from verify.replay.log import ControllerLog
from verify.sil.loop import make_plant, prepare_links
from verify.sil.scenarios import Scenario

__all__ = ["record_log"]


def record_log(cfg: Config, stepper, sc: Scenario, codec, *, resets: dict | None = None,
               log_resets: bool = True, y_values: dict | None = None) -> ControllerLog:
    """The log of ``stepper`` (``init``, ``reset``, ``step``) over scenario ``sc`` in closed loop.

    Parameters
    ----------
    cfg : Config
        Plant and operating point.
    stepper : TwinStepper or CLogStepper
        The controller that plays the ECU.
    sc : Scenario
        Setpoint, network and faults.
    codec : FloatCodec or FixedCodec
        How y, r, u0, y0 become the controller's numbers (:mod:`verify.binding.numeric`).
    resets : dict, optional
        Sample -> (u0, y0) in volts/units: the controller is reset before that step.
    log_resets : bool
        Whether those resets appear in the log's ``reset`` column (False: a reset the log misses).
    y_values : dict, optional
        Sample -> the y value the controller receives instead (e.g. NaN).
    """
    resets, y_values = dict(resets or {}), dict(y_values or {})
    L = prepare_links(sc)
    n = sc.n
    plant = make_plant(cfg)
    plant.reset()
    stepper.init()
    rr = codec.signals(L.r)
    y0r = codec.y_arg(cfg.model.y0)
    sent, ubuf = [0.0] * n, [0.0] * n
    rows = {name: [None] * n for name in ("y", "u", "status", "u0", "y0")}
    reset_col = np.zeros(n, dtype=bool)
    yf = sc.y_frames
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n):
            yk = plant.output()
            sent[k] = yf[k] if k in yf else yk
            h = L.held[k]
            yv = codec.signal(sent[h]) if h >= 0 else y0r
            if k in y_values:
                yv = codec.signal(y_values[k])
            if k in resets:
                u0, y0 = codec.u_arg(resets[k][0]), codec.y_arg(resets[k][1])
                stepper.reset(u0, y0)
                reset_col[k] = log_resets
                rows["u0"][k], rows["y0"][k] = u0, y0
            u, st = stepper.step(yv, L.tau[k], L.fresh[k], rr[k])
            rows["y"][k], rows["u"][k], rows["status"][k] = yv, u, st
            ubuf[k] = codec.volts(u)
            hc = L.ca_held[k]
            plant.advance(ubuf[hc] if hc >= 0 else cfg.model.u0)
    return _log(codec, rows, rr, L, reset_col, n)


def _log(codec, rows, rr, L, reset_col, n) -> ControllerLog:
    real = np.int64 if codec.fixed else codec.dtype.type
    zero = real(0)
    with np.errstate(over="ignore", invalid="ignore"):
        def arr(values):
            return np.asarray([zero if v is None else v for v in values], dtype=real)

        return ControllerLog(source="recorded", numeric_type=_numeric_type(codec), y=arr(rows["y"]), r=arr(rr),
                             tau=np.asarray(L.tau, dtype=np.int64), new=np.asarray(L.fresh, dtype=bool),
                             u=arr(rows["u"]), status=np.asarray(rows["status"], dtype=np.int64),
                             reset=reset_col, u0=arr(rows["u0"]), y0=arr(rows["y0"]),
                             k=np.arange(n, dtype=np.int64))


def _numeric_type(codec) -> str:
    if isinstance(codec, FixedCodec):
        return "fixed"
    return "float32" if codec.real is np.float32 else "float64"
