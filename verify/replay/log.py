"""An ECU's recorded log of the controller: reading it (CSV or MDF4), checking it, and writing one.

A log holds, per sample, the controller's inputs (``y``, ``r``, ``tau``,
``new_measurement``), what the ECU's step returned (``u``, ``status``), and
optionally a reset before the step (``reset``, ``u0``, ``y0``) and the ECU's
sample index ``k``. Float variants: the reals are read exactly (decimal with
enough digits, or C99 hex floats such as ``0x1.8p+3``) and rounded once to
the variant's type; fixed point: y, r, u, u0, y0 are counts (integers).

A bad log raises :class:`LogError` with one line ``FILE: reason``.
"""

from __future__ import annotations

import csv
import gc
import io
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.base.inputs import read_capped, read_text_strict

from verify.binding.twin import VerifyError

__all__ = ["LogError", "ControllerLog", "REQUIRED", "OPTIONAL", "LOG_CAP_BYTES", "MDF_NAMES",
           "read_log", "parse_log_map", "log_csv_text"]

REQUIRED = ("y", "r", "tau", "new_measurement", "u", "status")
OPTIONAL = ("reset", "u0", "y0", "k")
# A 10^6-sample log in hex floats is ~60 MB; the cap keeps a wrong file (a device) from filling memory.
LOG_CAP_BYTES = 1 << 30
# The MDF channel names: the A2L's names of the outputs (`codegen a2l` default --outputs task.last) and,
# since the A2L does not describe the step's inputs, the input struct of examples/ecu_task (`task.in`).
MDF_NAMES = {"y": "task.in.y", "r": "task.in.r", "tau": "task.in.tau",
             "new_measurement": "task.in.new_measurement", "u": "task.last.u", "status": "task.last.status",
             "reset": "task.reset", "u0": "task.u0", "y0": "task.y0", "k": "task.k"}
_REALS = ("y", "r", "u", "u0", "y0")
_U16_MAX = 0xFFFF


class LogError(VerifyError):
    """The log cannot be read or is not a controller log (one line ``FILE: reason``, exit status 2)."""


@dataclass(frozen=True)
class ControllerLog:
    """The samples of a log, one entry per row, in the variant's numbers.

    ``y``, ``r``, ``u``, ``u0``, ``y0`` are arrays of the variant's real type
    (float32/float64) or int64 counts (fixed point); ``reset`` marks rows
    that reset the controller with their ``u0``, ``y0`` before the step;
    ``k`` is the ECU's sample index when the log has one, else None.
    """

    source: str
    numeric_type: str
    y: np.ndarray
    r: np.ndarray
    tau: np.ndarray
    new: np.ndarray
    u: np.ndarray
    status: np.ndarray
    reset: np.ndarray
    u0: np.ndarray
    y0: np.ndarray
    k: np.ndarray | None

    @property
    def n(self) -> int:
        return int(self.y.shape[0])

    def inputs(self, i: int) -> tuple:
        """(y, tau, new, r) of row ``i`` as the step takes them."""
        return self.y[i], int(self.tau[i]), bool(self.new[i]), self.r[i]


def parse_log_map(text: str | None) -> dict[str, str]:
    """``name=column,...`` (``--log-map``) as {log name: column or channel name}."""
    out: dict[str, str] = {}
    for part in (text or "").split(","):
        if not part.strip():
            continue
        name, sep, column = part.partition("=")
        name, column = name.strip(), column.strip()
        if not sep or not column or name not in REQUIRED + OPTIONAL:
            raise VerifyError(f"--log-map: {part.strip()!r} is not name=column with a name among "
                              f"{', '.join(REQUIRED + OPTIONAL)}")
        out[name] = column
    return out


def read_log(path: Path | str, numeric_type: str, mapping: dict[str, str] | None = None) -> ControllerLog:
    """The log in ``path`` (CSV, or MDF4 when it starts with the MDF identification), checked.

    Parameters
    ----------
    path : path
        The log file.
    numeric_type : {"float32", "float64", "fixed"}
        The variant's numbers: the reals are rounded once to it (fixed: integer counts).
    mapping : dict, optional
        Log name -> column (CSV) or channel (MDF) name, for logs named otherwise.

    Raises
    ------
    LogError
        ``FILE: reason``: unreadable, a missing column, a non-numeric or out-of-range value,
        columns of different lengths, no rows.
    """
    path = Path(path)
    mapping = dict(mapping or {})
    try:
        blob = read_capped(path, LOG_CAP_BYTES)
    except Exception as exc:  # InputError, OSError: the one-line reason
        raise LogError(str(exc) if str(exc).startswith(str(path)) else f"{path}: {exc}") from None
    columns = _mdf_columns(path, blob, mapping) if blob.startswith(b"MDF ") else _csv_columns(path, mapping)
    del blob
    return _checked(path, columns, numeric_type)


# --- CSV ------------------------------------------------------------------------------

def _csv_columns(path: Path, mapping: dict[str, str]) -> dict[str, tuple[list[str], int]]:
    """Log name -> (the column's strings, the first data line's number)."""
    try:
        text = read_text_strict(path, LOG_CAP_BYTES)
    except Exception as exc:
        raise LogError(str(exc)) from None
    lines = text.splitlines()
    first = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")), None)
    if first is None:
        raise LogError(f"{path}: empty: no header line")
    rows = list(csv.reader(lines[first:] if first else lines))
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()  # trailing blank lines
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    width = len(header)
    bad = next((i for i, row in enumerate(body) if len(row) != width), None)
    if bad is not None:
        raise LogError(f"{path}: line {first + 2 + bad}: {len(body[bad])} fields, the header has {width}")
    index = {}
    for name in REQUIRED + OPTIONAL:
        col = mapping.get(name, name)
        if col in header:
            index[name] = header.index(col)
        elif name in REQUIRED or name in mapping:
            raise LogError(f"{path}: no column {col!r} ({name}); the header has {', '.join(header)}")
    if not body:
        raise LogError(f"{path}: no samples after the header")
    columns = list(zip(*body))  # numpy and int() accept the spaces around a number
    return {name: (list(columns[j]), first + 2) for name, j in index.items()}


def _one_float(s: str) -> float:
    return float.fromhex(s) if "0x" in s or "0X" in s else float(s)


def _parse_floats(path: Path, name: str, strings: list[str], line0: int) -> np.ndarray:
    """The column as float64: decimal or C99 hex floats, exactly; ``FILE: line N: reason`` otherwise."""
    try:
        return np.asarray(strings, dtype=np.float64)  # fast path: decimal only
    except ValueError:
        pass
    try:
        return np.fromiter(map(_one_float, strings), dtype=np.float64, count=len(strings))
    except ValueError:
        pass
    for i, s in enumerate(strings):  # only to name the bad value's line
        try:
            _one_float(s)
        except ValueError:
            raise LogError(f"{path}: line {line0 + i}: {name} = {s!r} is not a number") from None
    raise LogError(f"{path}: {name}: unreadable numbers")


def _parse_ints(path: Path, name: str, strings: list[str], line0: int) -> np.ndarray:
    try:
        return np.asarray(strings, dtype=np.int64)
    except (ValueError, OverflowError):
        pass
    for i, s in enumerate(strings):
        try:
            int(s, 0)
        except ValueError:
            raise LogError(f"{path}: line {line0 + i}: {name} = {s!r} is not an integer") from None
    try:
        return np.asarray([int(s, 0) for s in strings], dtype=np.int64)
    except OverflowError:
        raise LogError(f"{path}: {name}: an integer beyond 64 bits") from None


# --- MDF4 ------------------------------------------------------------------------------

def _open_mdf(path: Path, blob: bytes):
    """asammdf's reader of ``blob`` (the bytes read under the cap), or the one-line reason it failed."""
    from asammdf import MDF

    reason = None
    hook = sys.unraisablehook
    # The destructor of a half-read MDF object raises inside asammdf; the reason is said once, here.
    sys.unraisablehook = lambda _u: None
    try:
        try:
            return MDF(io.BytesIO(blob))
        except Exception as exc:  # asammdf raises many kinds on a damaged file
            reason = " ".join(str(exc).split()) or type(exc).__name__
        gc.collect()
    finally:
        sys.unraisablehook = hook
    raise LogError(f"{path}: not a readable MDF file: {reason}")


def _mdf_columns(path: Path, blob: bytes, mapping: dict[str, str]) -> dict[str, np.ndarray]:
    """Log name -> samples, by channel name: the --log-map name, the plain name, the A2L name."""
    mdf = _open_mdf(path, blob)
    try:
        names = set(mdf.channels_db)
        out = {}
        for name in REQUIRED + OPTIONAL:
            cands = [mapping[name]] if name in mapping else [name, MDF_NAMES[name]]
            hit = next((c for c in cands if c in names), None)
            if hit is None:
                if name in REQUIRED or name in mapping:
                    raise LogError(f"{path}: no channel {' or '.join(repr(c) for c in cands)} ({name})")
                continue
            try:
                out[name] = np.asarray(mdf.get(hit, raw=True).samples)
            except Exception as exc:  # e.g. a name in several groups: asammdf asks which one
                raise LogError(f"{path}: channel {hit!r}: {' '.join(str(exc).split())}") from None
        return out
    finally:
        mdf.close()


# --- checks --------------------------------------------------------------------------

def _as_numbers(path, name, col, numeric_type, integer):
    if isinstance(col, tuple):
        strings, line0 = col
        if integer or (numeric_type == "fixed" and name in _REALS):
            return _parse_ints(path, name, strings, line0)
        return _parse_floats(path, name, strings, line0)
    arr = np.asarray(col)
    if arr.ndim != 1 or arr.dtype.kind not in "biuf":
        raise LogError(f"{path}: {name}: not a one-dimensional numeric channel ({arr.dtype}, shape {arr.shape})")
    if (integer or numeric_type == "fixed") and arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise LogError(f"{path}: {name}: values that are not integers")
        return arr.astype(np.int64)
    return arr.astype(np.int64) if arr.dtype.kind in "biu" and (integer or numeric_type == "fixed") else arr


def _checked(path: Path, columns: dict, numeric_type: str) -> ControllerLog:
    ints = ("tau", "new_measurement", "status", "reset", "k")
    vals = {name: _as_numbers(path, name, col, numeric_type, name in ints) for name, col in columns.items()}
    lengths = {name: v.shape[0] for name, v in vals.items()}
    if len(set(lengths.values())) != 1:
        parts = ", ".join(f"{k} {v}" for k, v in lengths.items())
        raise LogError(f"{path}: columns of different lengths ({parts})")
    n = lengths["y"]
    if n == 0:
        raise LogError(f"{path}: no samples")
    _in_range(path, "tau", vals["tau"], 0, _U16_MAX)
    for name in ("new_measurement", "reset"):
        if name in vals:
            _in_range(path, name, vals[name], 0, 1)
    _in_range(path, "status", vals["status"], 0, 0xFFFFFFFF)
    reset = vals["reset"].astype(bool) if "reset" in vals else np.zeros(n, dtype=bool)
    if reset.any() and not ("u0" in vals and "y0" in vals):
        raise LogError(f"{path}: rows with reset = 1 but no u0 and y0 columns")
    real = {"float32": np.float32, "float64": np.float64, "fixed": np.int64}[numeric_type]

    def conv(name):
        if name not in vals:
            return np.zeros(n, dtype=real)
        with np.errstate(over="ignore", invalid="ignore"):
            return vals[name].astype(real)

    return ControllerLog(source=str(path), numeric_type=numeric_type, y=conv("y"), r=conv("r"),
                         tau=vals["tau"].astype(np.int64), new=vals["new_measurement"].astype(bool), u=conv("u"),
                         status=vals["status"].astype(np.int64), reset=reset, u0=conv("u0"), y0=conv("y0"),
                         k=vals["k"].astype(np.int64) if "k" in vals else None)


def _in_range(path, name, arr, lo, hi):
    bad = np.flatnonzero((arr < lo) | (arr > hi))
    if bad.size:
        raise LogError(f"{path}: {name} = {int(arr[bad[0]])} in data row {int(bad[0]) + 1} is outside {lo}..{hi}")


# --- writing ---------------------------------------------------------------------------

def _real_text(values: np.ndarray, numeric_type: str) -> list[str]:
    if numeric_type == "fixed":
        return [str(int(v)) for v in values]
    return [float(v).hex() for v in values.astype(np.float64)]  # float32 widens exactly


def log_csv_text(log: ControllerLog, *, with_reset: bool = True, with_k: bool = True) -> str:
    """The log as CSV with exact reals (C99 hex floats; counts for fixed point), as an ECU should write it."""
    nt = log.numeric_type
    cols = {"y": _real_text(log.y, nt), "r": _real_text(log.r, nt), "tau": [str(int(v)) for v in log.tau],
            "new_measurement": [str(int(v)) for v in log.new], "u": _real_text(log.u, nt),
            "status": [str(int(v)) for v in log.status]}
    if with_reset:
        cols.update({"reset": [str(int(v)) for v in log.reset], "u0": _real_text(log.u0, nt),
                     "y0": _real_text(log.y0, nt)})
    if with_k and log.k is not None:
        cols["k"] = [str(int(v)) for v in log.k]
    names = list(cols)
    lines = [",".join(names)]
    lines.extend(",".join(row) for row in zip(*(cols[c] for c in names)))
    return "\n".join(lines) + "\n"
