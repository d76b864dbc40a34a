"""The time series of ``codegen compare --mdf``: each case's example run (the first seed) per controller."""

from __future__ import annotations

import numpy as np

from codegen.base.mdf import Channel, TraceGroup

__all__ = ["comparison_traces"]


def _first(a) -> np.ndarray:
    """The first run's signal: arrays are (runs, n), or (n,) when shared by every run (the setpoint)."""
    a = np.asarray(a)
    return a[0] if a.ndim == 2 else a


def comparison_traces(comp) -> list[TraceGroup]:
    """One trace group per case and controller (``codegen.study.compare.Comparison``): r, y, u, u applied, τ, d̂."""
    groups = []
    for case in comp.cases:
        for name in case.names:
            res = case.example.get(name)
            if res is None:
                continue
            chans = (
                Channel("r", "m", _first(res.r), "setpoint"),
                Channel("y", "m", _first(res.y), "piston displacement"),
                Channel("u", "V", _first(res.u), "voltage command computed"),
                Channel("u_applied", "V", _first(res.u_applied), "voltage the actuator applies"),
                Channel("tau", "samples", _first(res.tau), "age of the measurement used"),
                Channel("fresh", "", _first(res.fresh), "a new measurement arrived"),
                Channel("d_hat", "samples", _first(res.d_hat), "delay estimate (gain scheduling)"),
            )
            groups.append(TraceGroup(f"{case.key}.{name}", comp.T, chans,
                                     f"{case.title}: {name}, seed {comp.seeds[0]}"))
    return groups
