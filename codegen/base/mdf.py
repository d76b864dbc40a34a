"""Time series as ASAM MDF 4.10 (asammdf), the format CANape, INCA and asammdf's viewer open.

A file holds one channel group per trace (a run of one controller in one
scenario), each with its own time master ``t = k * T``, channels named
``GROUP.SIGNAL`` with their units, in the samples' own types (float32 stays
float32: reading back gives the same bits). The file's time stamps are fixed
at 1970-01-01, so the same traces give byte-identical files.
"""

from __future__ import annotations

import datetime
import io
from dataclasses import dataclass, field

import numpy as np

from codegen import __version__

__all__ = ["Channel", "TraceGroup", "mdf_bytes"]


@dataclass(frozen=True)
class Channel:
    """One signal of a trace."""

    name: str
    unit: str
    samples: np.ndarray
    comment: str = ""


@dataclass(frozen=True)
class TraceGroup:
    """One run: its name, sample time and signals (all of one length)."""

    name: str
    T: float
    channels: tuple[Channel, ...]
    comment: str = ""
    source: str = field(default="codegen")


def mdf_bytes(groups: list[TraceGroup]) -> bytes:
    """The MDF 4.10 file of ``groups``, deterministic.

    Raises
    ------
    ValueError
        When a group's channels differ in length or a name repeats.
    """
    from asammdf import MDF, Signal
    from asammdf.blocks.v4_blocks import FileHistory

    mdf = MDF(version="4.10")
    mdf.header.start_time = datetime.datetime(1970, 1, 1, tzinfo=datetime.timezone.utc)
    history = FileHistory()
    history.abs_time = 0
    history.tz_offset = 0
    history.daylight_save_time = 0
    history.comment = (f"<FHcomment><TX>created</TX><tool_id>codegen</tool_id><tool_vendor>clutch-gpc-codegen"
                       f"</tool_vendor><tool_version>{__version__}</tool_version></FHcomment>")
    mdf._mdf.file_history.append(history)  # instead of asammdf's, which carries the wall-clock time
    names: set[str] = set()
    for g in groups:
        n = {c.samples.shape[0] for c in g.channels}
        if len(n) != 1:
            raise ValueError(f"trace {g.name}: channels of different lengths {sorted(n)}")
        t = np.arange(n.pop(), dtype=np.float64) * g.T
        signals = []
        for c in g.channels:
            name = f"{g.name}.{c.name}"
            if name in names:
                raise ValueError(f"channel {name} twice")
            names.add(name)
            samples = c.samples.astype(np.uint8) if c.samples.dtype == bool else c.samples
            signals.append(Signal(np.ascontiguousarray(samples), t, name=name, unit=c.unit, comment=c.comment))
        mdf.append(signals, acq_name=g.name, comment=g.comment or g.name)
    out = io.BytesIO()
    mdf.save(out, add_history_block=False)
    mdf.close()
    return out.getvalue()
