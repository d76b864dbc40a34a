"""The runner's binary stimulus/response layout (``verify/runner/runner.c``): encoding the inputs, decoding the outputs."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "FIXED",
    "FIXED_WORDS",
    "NUMERIC_TYPES",
    "REALS",
    "RunnerError",
    "RunnerOutputs",
    "decode_outputs",
    "encode_stimulus",
    "fixed_count_arg",
    "fixed_counts",
    "state_dtype",
]

# numeric type -> (value type, the unsigned word of its bits)
REALS = {"float32": (np.float32, np.uint32), "float64": (np.float64, np.uint64)}
FIXED = "fixed"
FIXED_WORDS = {2: np.int16, 4: np.int32}  # value size in bytes -> the fixed-point word
NUMERIC_TYPES = (*REALS, FIXED)
_KIND_STEP, _KIND_RESET = 0, 1
_FLAG_STATE = 1
_FLAG_BUFFERED = 2  # response only: the buffered-method state layout
_FLAG_FIXED = 4     # stimulus and response: the values are fixed-point counts (not IEEE-754 bits)
_IN_MAGIC, _OUT_MAGIC, _VERSION = b"GPCI", b"GPCO", 1
_OUT_HEADER = np.dtype([("magic", "S4"), ("version", "<u2"), ("real_size", "<u2"), ("flags", "<u4"),
                        ("n_y", "<u4"), ("n_du", "<u4"), ("window", "<u4")])


class RunnerError(RuntimeError):
    """The runner failed, timed out, or answered in an unexpected layout."""



def _value_dtype(real: str, size: int | None = None) -> np.dtype:
    """The little-endian numpy type of one value: the float, or the fixed-point word of ``size`` bytes (default 4)."""
    if real == FIXED:
        size = 4 if size is None else size
        if size not in FIXED_WORDS:
            raise ValueError(f"a fixed-point value has 2 or 4 bytes (got {size})")
        return np.dtype(FIXED_WORDS[size]).newbyteorder("<")
    if real not in REALS:
        raise ValueError(f"real must be 'float32', 'float64' or 'fixed' (got {real!r})")
    return np.dtype(REALS[real][0]).newbyteorder("<")



def _stimulus_dtype(real: str, size: int | None = None) -> np.dtype:
    f = _value_dtype(real, size)
    return np.dtype([("kind", "u1"), ("new", "u1"), ("tau", "<u2"), ("a", f), ("b", f)])


def state_dtype(real: str, n_y: int, n_du: int, window: int, buffered: bool = False,
                 size: int | None = None) -> np.dtype:
    f = _value_dtype(real, size)
    if buffered:  # ``window`` is then N_BUF
        return np.dtype([("yh", f, (n_y,)), ("duh", f, (n_du,)), ("u_prev", f), ("r_prev", f),
                         ("yb", f, (window,)), ("row", "<u4"), ("status", "<u4"), ("yb_have", "u1", (window,)),
                         ("yb_pos", "<u2"), ("seen", "u1")])
    return np.dtype([("yh", f, (n_y,)), ("duh", f, (n_du,)), ("u_prev", f), ("r_prev", f),
                     ("tau_sum", "<u4"), ("row", "<u4"), ("status", "<u4"), ("tau_ring", "<u2", (window,)),
                     ("tau_pos", "<u2"), ("tau_count", "<u2"), ("seen", "u1")])


def _output_dtype(real: str, state: np.dtype | None, size: int | None = None) -> np.dtype:
    f = _value_dtype(real, size)
    fields = [("u", f), ("delay", "<u4"), ("row", "<u4"), ("status", "<u4")]
    if state is not None:
        fields.append(("state", state))
    return np.dtype(fields)


def _fixed_word(y, word: int | None) -> int:
    """Bytes per fixed-point value: ``word`` (16 or 32 bits) when given, else 2 for int16 data, else 4."""
    if word is None:
        return 2 if np.asarray(y).dtype == np.int16 else 4
    if word not in (16, 32):
        raise ValueError(f"a fixed-point word has 16 or 32 bits (got {word})")
    return word // 8


def fixed_counts(name: str, a, size: int) -> np.ndarray:
    """``a`` as fixed-point counts of ``size`` bytes: integers within the word, else ValueError (never wrapped)."""
    a = np.asarray(a)
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"fixed point: {name} must hold integer counts (got {a.dtype}; convert with "
                         "verify.binding.numeric.codec_of(twin))")
    info = np.iinfo(FIXED_WORDS[size])
    if a.size and (int(a.min()) < info.min or int(a.max()) > info.max):
        raise ValueError(f"fixed point: {name} holds counts outside the {8 * size}-bit word")
    return a


def fixed_count_arg(name: str, v, size: int) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"fixed point: {name} must be an integer count (got {v!r}; convert with "
                         "verify.binding.numeric.codec_of(twin).u_arg / .y_arg)")
    return int(fixed_counts(name, np.asarray([int(v)]), size)[0])


def encode_stimulus(y, tau, new, r, *, u0: float = 0, y0: float = 0, real: str = "float32",
                    state: bool = False, word: int | None = None) -> bytes:
    """The runner's input: a reset to (u0, y0), then one step record per sample.

    Parameters
    ----------
    y, r : array_like of float, or of int for ``"fixed"``
        Received measurement and setpoint per sample; rounded once to
        ``real`` (as the twin's ``step`` does). Fixed point: counts of the
        y format (the sensor's conversion is the caller's,
        :mod:`verify.binding.numeric`), integers within the word.
    tau : array_like of int
        Age of the measurement in samples, 0..65535.
    new : array_like of bool
        Whether a new frame arrived.
    u0, y0 : float, or int for ``"fixed"``
        Arguments of ``<prefix>_reset`` before the first sample; fixed
        point: counts of the u and the y format (a float is refused, so that
        volts are never taken for counts).
    real : {"float32", "float64", "fixed"}
        The build's real type.
    state : bool
        Ask the runner for the instance state after every step.
    word : {16, 32}, optional
        Fixed point: the word length (default: 16 when ``y`` is an int16
        array, else 32).

    Raises
    ------
    ValueError
        On arrays of different lengths, not one-dimensional, or a tau out of
        range; fixed point: on values that are not integers within the word.
    """
    if real not in NUMERIC_TYPES:
        raise ValueError(f"real must be 'float32', 'float64' or 'fixed' (got {real!r})")
    fixed = real == FIXED
    size = _fixed_word(y, word) if fixed else None
    y, tau, new, r = (np.asarray(a) for a in (y, tau, new, r))
    if any(a.ndim != 1 for a in (y, tau, new, r)) or not len(y) == len(tau) == len(new) == len(r):
        raise ValueError(f"y, tau, new, r must be 1-D of one length (got shapes "
                         f"{y.shape}, {tau.shape}, {new.shape}, {r.shape})")
    if tau.size and (not np.issubdtype(tau.dtype, np.integer) or tau.min() < 0 or tau.max() > 65535):
        raise ValueError("tau must hold integers in 0..65535")
    if fixed:
        return _encode_fixed(y, tau, new, r, fixed_count_arg("u0", u0, size), fixed_count_arg("y0", y0, size), size,
                             state)
    ftype = REALS[real][0]
    rec = np.zeros(len(y) + 1, dtype=_stimulus_dtype(real))
    rec[0] = (_KIND_RESET, 0, 0, ftype(u0), ftype(y0))
    rec["kind"][1:] = _KIND_STEP
    rec["new"][1:] = new.astype(bool)
    rec["tau"][1:] = tau
    with np.errstate(over="ignore"):  # a huge float64 input becomes inf in float32, as in the twin
        rec["a"][1:] = y.astype(ftype)
        rec["b"][1:] = r.astype(ftype)
    header = np.array([(_IN_MAGIC, _VERSION, np.dtype(ftype).itemsize, _FLAG_STATE if state else 0, 0)],
                      dtype=[("magic", "S4"), ("version", "<u2"), ("real_size", "<u2"), ("flags", "<u4"),
                             ("reserved", "<u4")])
    return header.tobytes() + rec.tobytes()


def _encode_fixed(y, tau, new, r, u0: int, y0: int, size: int, state: bool) -> bytes:
    y, r = fixed_counts("y", y, size), fixed_counts("r", r, size)
    rec = np.zeros(len(y) + 1, dtype=_stimulus_dtype(FIXED, size))
    rec[0] = (_KIND_RESET, 0, 0, u0, y0)
    rec["kind"][1:] = _KIND_STEP
    rec["new"][1:] = new.astype(bool)
    rec["tau"][1:] = tau
    rec["a"][1:] = y
    rec["b"][1:] = r
    flags = _FLAG_FIXED | (_FLAG_STATE if state else 0)
    header = np.array([(_IN_MAGIC, _VERSION, size, flags, 0)],
                      dtype=[("magic", "S4"), ("version", "<u2"), ("real_size", "<u2"), ("flags", "<u4"),
                             ("reserved", "<u4")])
    return header.tobytes() + rec.tobytes()


@dataclass(frozen=True, eq=False)
class RunnerOutputs:
    """Per-sample outputs of a controller, as numpy arrays (runner or twin alike).

    ``state`` is a structured array with the instance fields (``yh``,
    ``duh``, ``u_prev``, ``r_prev``, ``tau_sum``, ``row``, ``status``,
    ``tau_ring``, ``tau_pos``, ``tau_count``, ``seen``) after every step,
    or None when it was not asked for.
    """

    real: str
    u: np.ndarray
    delay: np.ndarray
    row: np.ndarray
    status: np.ndarray
    state: np.ndarray | None = field(default=None, repr=False)

    @property
    def u_bits(self) -> np.ndarray:
        """u as raw bits (uint32 or uint64; fixed point: the counts' bits, uint16 or uint32)."""
        if self.real == FIXED:
            return self.u.view(f"u{self.u.dtype.itemsize}")
        return self.u.view(REALS[self.real][1])

    def __len__(self) -> int:
        return len(self.u)


def decode_outputs(data: bytes) -> RunnerOutputs:
    """Parse the runner's response (see the layout in ``runner.c``).

    Raises
    ------
    RunnerError
        On a wrong magic, version or real size, or a length that is not a
        whole number of records.
    """
    hs = _OUT_HEADER.itemsize
    if len(data) < hs:
        raise RunnerError(f"runner response of {len(data)} bytes is shorter than its header")
    h = np.frombuffer(data[:hs], dtype=_OUT_HEADER)[0]
    if bytes(h["magic"]) != _OUT_MAGIC or int(h["version"]) != _VERSION:
        raise RunnerError("runner response has a wrong magic or version")
    size = int(h["real_size"])
    if int(h["flags"]) & _FLAG_FIXED:
        real = FIXED if size in FIXED_WORDS else None
    else:
        real = {4: "float32", 8: "float64"}.get(size)
    if real is None:
        raise RunnerError(f"runner response has real size {size}"
                          + (" for fixed point" if int(h["flags"]) & _FLAG_FIXED else ""))
    state = (state_dtype(real, int(h["n_y"]), int(h["n_du"]), int(h["window"]),
                          bool(int(h["flags"]) & _FLAG_BUFFERED), size)
             if int(h["flags"]) & _FLAG_STATE else None)
    dt = _output_dtype(real, state, size)
    body = data[hs:]
    if len(body) % dt.itemsize:
        raise RunnerError(f"runner response body of {len(body)} bytes is not a whole number "
                          f"of {dt.itemsize}-byte records")
    rec = np.frombuffer(body, dtype=dt)
    ftype = FIXED_WORDS[size] if real == FIXED else REALS[real][0]
    return RunnerOutputs(real, rec["u"].astype(ftype), rec["delay"].astype(np.uint32),
                         rec["row"].astype(np.uint32), rec["status"].astype(np.uint32),
                         None if state is None else rec["state"].copy())
