"""Resampling a bench recording to the controller's sample time, only when asked, by a named method.

A recording made at another rate than ``[sampling] T`` is refused unless ``--resample METHOD`` is
given. The file is checked first at its own rate (finite, time increasing, no gap over 1.5 of its
median step: a gap is never bridged), then put on the grid t0 + k·T, k = 0, 1, … while t ≤ the last
time stamp:

- ``zoh``: each grid point takes the last sample at or before it (a held actuator command and a
  sensor read between refreshes look like this);
- ``linear``: linear interpolation between the two samples around it.

Neither filters: downsampling without an anti-alias filter folds what lies above the new Nyquist
frequency back into the band, so record at T or faster and filter on the bench when it matters.
"""

from __future__ import annotations

import numpy as np

from codegen.model.recording import Recording, RecordingError

__all__ = ["RESAMPLE_METHODS", "resample_recording"]

RESAMPLE_METHODS = ("zoh", "linear")


def resample_recording(rec: Recording, T: float, method: str) -> Recording:
    """``rec`` on the grid rec.t[0] + k·T by ``method`` (see the module docstring).

    Raises
    ------
    RecordingError
        For an unknown method or a recording shorter than two samples of T.
    """
    if method not in RESAMPLE_METHODS:
        raise RecordingError(f"{rec.path}: unknown resampling method {method!r} (one of: {', '.join(RESAMPLE_METHODS)})")
    t0, t_end = float(rec.t[0]), float(rec.t[-1])
    # The grid's last point may sit a rounding error past the last stamp; it is kept within 1e-9 T.
    n = int(np.floor((t_end - t0) / T + 1e-9)) + 1
    if n < 2:
        raise RecordingError(f"{rec.path}: {t_end - t0:.6g} s long: not two samples of T = {T:g} s to resample to")
    grid = t0 + T * np.arange(n)
    if method == "linear":
        u = np.interp(grid, rec.t, rec.u)
        y = np.interp(grid, rec.t, rec.y)
    else:
        at = np.searchsorted(rec.t, grid + 1e-9 * T, side="right") - 1
        u, y = rec.u[at], rec.y[at]
    return Recording(rec.path, grid, u, y)
