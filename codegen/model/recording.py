"""Bench recordings for identification: reading a CSV or MDF4 file of t, u, y and checking it.

Every problem is one line ``FILE: reason`` (:class:`RecordingError`), found before any fit, so a
bad file writes nothing. A recording whose median time step is not ``[sampling] T`` is refused
unless resampling is asked for, with its method (:mod:`codegen.model.resample`).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.base.inputs import InputError, read_capped, read_text_strict
from codegen.base.limits import limit
from codegen.model.arx import IdentError

__all__ = ["RecordingError", "Recording", "read_recording", "check_recording", "clipped_runs",
           "BYTES_PER_SAMPLE", "CLIP_RUN", "T_TOLERANCE", "JUMP_FACTOR"]

BYTES_PER_SAMPLE = 64  # a CSV row "t,u,y" of three full-precision floats is about 60 bytes
CLIP_RUN = 10  # samples at the recording's extreme of y that say the sensor clipped
T_TOLERANCE = 1e-6  # relative: the median time step against [sampling] T
JUMP_FACTOR = 1.5  # a time step over 1.5 T is a gap in the recording


class RecordingError(IdentError):
    """A recording cannot be identified from: one line ``FILE: reason``."""


@dataclass(frozen=True)
class Recording:
    """The three signals of one recording, as read (no operating point removed)."""

    path: str
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray

    @property
    def samples(self) -> int:
        """The number of samples."""
        return int(self.t.size)


def _is_mdf(path: Path, head: bytes) -> bool:
    # MDF files start with the identification block "MDF     "; the suffix decides for an empty file.
    return head.startswith(b"MDF ") or path.suffix.lower() in (".mf4", ".mdf")


def read_recording(path: str | Path, names: tuple[str, str, str]) -> Recording:
    """Read the channels ``names`` = (t, u, y) of a CSV (header row) or MDF4 recording.

    Raises
    ------
    RecordingError
        Unreadable, over the size limit, not UTF-8, an unknown column or channel, columns of
        different lengths, a field that is not a number.
    """
    p = Path(path)
    cap = limit("recording samples") * BYTES_PER_SAMPLE
    try:
        blob = read_capped(p, cap)
        if _is_mdf(p, blob[:8]):
            return _read_mdf(p, blob, names)
        text = read_text_strict(p, cap)
    except InputError as exc:
        raise RecordingError(str(exc)) from None
    return _read_csv(p, text, names)


def _read_csv(path: Path, text: str, names: tuple[str, str, str]) -> Recording:
    lines = text.splitlines()
    if not lines:
        raise RecordingError(f"{path}: empty; a header row (t,u,y) and samples are needed")
    header = [h.strip() for h in lines[0].split(",")]
    cols = [_column_index(path, header, n, "column") for n in names]
    _check_rows(path, lines, len(header))
    _check_count(path, len(lines) - 1)
    try:
        data = np.loadtxt(io.StringIO("\n".join(lines[1:])), delimiter=",", usecols=cols, ndmin=2,
                          dtype=np.float64)
    except ValueError:
        raise RecordingError(f"{path}: line {_first_bad_line(lines, cols)}: a field is not a number") from None
    return Recording(str(path), data[:, 0].copy(), data[:, 1].copy(), data[:, 2].copy())


def _column_index(path: Path, available: list[str], name: str, what: str) -> int:
    if name not in available:
        raise RecordingError(f"{path}: no {what} named {name!r} (available: {', '.join(available)})")
    return available.index(name)


def _check_rows(path: Path, lines: list[str], width: int) -> None:
    """Every row has the header's field count: a short row is a column shorter than the others."""
    counts = np.fromiter((line.count(",") for line in lines[1:]), dtype=np.int64, count=len(lines) - 1)
    bad = np.flatnonzero(counts != width - 1)
    if bad.size:
        k = int(bad[0])
        raise RecordingError(f"{path}: line {k + 2}: {counts[k] + 1} fields, the header has {width} "
                             f"(columns of different lengths)")


def _first_bad_line(lines: list[str], cols: list[int]) -> int:
    for k, line in enumerate(lines[1:], start=2):
        fields = line.split(",")
        try:
            for c in cols:
                float(fields[c])
        except ValueError:
            return k
    return len(lines)  # pragma: no cover - loadtxt failed on a line float() reads


def _check_count(path: Path, n: int) -> None:
    if n > limit("recording samples"):
        raise RecordingError(f"{path}: {n:,} samples is over the limit of {limit('recording samples'):,} "
                             f"samples (README, Limits)")


def _read_mdf(path: Path, blob: bytes, names: tuple[str, str, str]) -> Recording:
    from asammdf import MDF

    try:
        mdf = MDF(io.BytesIO(blob))
    except Exception as exc:  # asammdf raises many kinds on a damaged file
        raise RecordingError(f"{path}: not a readable MDF file ({' '.join(str(exc).split())[:120]})") from None
    try:
        available = sorted(mdf.channels_db)
        t_name, u_name, y_name = names
        u = _mdf_signal(mdf, path, u_name, available)
        y = _mdf_signal(mdf, path, y_name, available)
        # t is a channel of that name if the file has one, else the master (time) of u's group.
        t = _mdf_signal(mdf, path, t_name, available).samples if t_name in mdf.channels_db else u.timestamps
        arrays = [np.asarray(a, dtype=np.float64) for a in (t, u.samples, y.samples)]
    finally:
        mdf.close()
    lengths = {n: a.size for n, a in zip(names, arrays)}
    if len(set(lengths.values())) != 1:
        raise RecordingError(f"{path}: channels of different lengths ("
                             + ", ".join(f"{n}: {k}" for n, k in lengths.items()) + ")")
    _check_count(path, arrays[0].size)
    return Recording(str(path), *arrays)


def _mdf_signal(mdf, path: Path, name: str, available: list[str]):
    if name not in mdf.channels_db:
        raise RecordingError(f"{path}: no channel named {name!r} (available: {', '.join(available)})")
    try:
        return mdf.get(name)
    except Exception as exc:  # e.g. the name in several groups: asammdf asks for a group index
        raise RecordingError(f"{path}: channel {name!r}: {' '.join(str(exc).split())[:160]}") from None


def check_recording(rec: Recording, T: float | None, names: tuple[str, str, str]) -> None:
    """Check the samples: finite, time increasing at the sample time T without gaps, a varying input.

    ``T`` None: the file's own median step is its sample time (before resampling).

    Raises
    ------
    RecordingError
        At the first problem, saying where (sample index, run length).
    """
    for name, x in zip(names, (rec.t, rec.u, rec.y)):
        bad = ~np.isfinite(x)
        if bad.any():
            first = int(np.argmax(bad))
            run = int(np.argmin(bad[first:])) if not bad[first:].all() else int(bad.size - first)
            raise RecordingError(f"{rec.path}: {name}: non-finite samples (NaN or inf) from index {first}, "
                                 f"a run of {run}")
    if rec.samples < 2:
        raise RecordingError(f"{rec.path}: {rec.samples} samples; a recording needs at least 2")
    dt = np.diff(rec.t)
    back = np.flatnonzero(dt <= 0.0)
    if back.size:
        k = int(back[0]) + 1
        raise RecordingError(f"{rec.path}: {names[0]}: time does not increase at sample {k} "
                             f"({rec.t[k]!r} s after {rec.t[k - 1]!r} s)")
    median = float(np.median(dt))
    step_name = "T"
    if T is None:
        T, step_name = median, "its median step"
    elif abs(median - T) > T_TOLERANCE * T:
        raise RecordingError(f"{rec.path}: {names[0]}: the sample time (median step) is {median:.9g} s, "
                             f"[sampling] T is {T:g} s; resample with --resample zoh|linear, or record at T")
    jump = np.flatnonzero(dt > JUMP_FACTOR * T)
    if jump.size:
        k = int(jump[0]) + 1
        raise RecordingError(f"{rec.path}: {names[0]}: a time-stamp jump of {dt[k - 1]:.6g} s "
                             f"(> {JUMP_FACTOR} {step_name}) at sample {k}")
    if np.all(rec.u == rec.u[0]):
        raise RecordingError(f"{rec.path}: {names[1]}: the input is constant ({rec.u[0]:g}): it excites nothing")


def clipped_runs(y: np.ndarray, run: int = CLIP_RUN) -> list[tuple[str, int, int]]:
    """Runs of at least ``run`` samples at the minimum or maximum of ``y``: (which, first index, length)."""
    out = []
    for which, level in (("minimum", float(np.min(y))), ("maximum", float(np.max(y)))):
        at = np.concatenate([[False], y == level, [False]])
        edges = np.flatnonzero(np.diff(at.astype(np.int8)))
        starts, ends = edges[::2], edges[1::2]
        long = np.flatnonzero(ends - starts >= run)
        if long.size:
            k = int(long[0])
            out.append((which, int(starts[k]), int(ends[k] - starts[k])))
    return out
