"""The time series of ``codegen verify --mdf``: every SIL run of every variant, inputs and the C's outputs."""

from __future__ import annotations

from codegen.base.mdf import Channel, TraceGroup

__all__ = ["sil_traces"]


def sil_traces(prefix: str, runs: dict, T: float, y_unit: str = "m", u_unit: str = "V") -> list[TraceGroup]:
    """One trace group per scenario (``verify.sil.loop.SilRun``): what the C got, what it gave, what the plant did.

    The outputs are the C's (bit-equal to the twin's: the run is bit-exact or it
    stops at the first mismatch), in the controller's real type.
    """
    groups = []
    for name, run in runs.items():
        n = run.n
        out = run.outputs[:n]
        chans = (
            Channel("y_in", y_unit, run.y_in[:n], "measurement given to the step (controller's type)"),
            Channel("r_in", y_unit, run.r_in[:n], "setpoint given to the step"),
            Channel("tau", "samples", run.tau[:n], "age of the frame (in.tau)"),
            Channel("new_measurement", "", run.new[:n], "a frame arrived this sample"),
            Channel("u", u_unit, out["u"], "out.u"),
            Channel("delay", "samples", out["delay"], "out.delay"),
            Channel("row", "", out["row"], "out.row"),
            Channel("status", "", out["status"], "out.status (bit mask, see the header's STATUS_* macros)"),
            Channel("y_plant", y_unit, run.y[:n], "plant output"),
            Channel("u_applied", u_unit, run.u_applied[:n], "voltage the actuator applied"),
        )
        groups.append(TraceGroup(f"{prefix}.{name}", T, chans, f"{prefix} ({run.numeric_type}), scenario {name}"))
    return groups
