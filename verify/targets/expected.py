"""The Python twin's answers in the runner's form, and the bit-for-bit comparison of two answers."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from verify.targets.runner_io import FIXED, FIXED_WORDS, RunnerOutputs, fixed_count_arg, fixed_counts, state_dtype

__all__ = ["first_mismatch", "twin_outputs"]


def twin_outputs(twin, y, tau, new, r, *, u0: float = 0, y0: float = 0,
                 state: bool = False) -> RunnerOutputs:
    """Step the Python twin on the same vectors and return its outputs in the runner's form.

    Parameters
    ----------
    twin : codegen.law.gpc.GpcController or codegen.law.gpc_fixed.FixedGpcController
        Reset here with ``(u0, y0)``, as the runner resets the C.
    y, tau, new, r, u0, y0, state
        As :func:`encode_stimulus`; y and r are rounded to the twin's type.
        A fixed-point twin takes counts (y, r, u0, y0 integers within its
        word) and answers counts.
    """
    if getattr(twin, "fmt", None) is not None:
        return _twin_outputs_fixed(twin, y, tau, new, r, u0, y0, state)
    ftype = twin.dtype
    real = "float32" if ftype is np.float32 else "float64"
    with np.errstate(over="ignore"):
        y = np.asarray(y).astype(ftype)
        r = np.asarray(r).astype(ftype)
    tau = np.asarray(tau)
    new = np.asarray(new).astype(bool)
    n = len(y)
    u = np.empty(n, dtype=ftype)
    delay, row, status = (np.empty(n, dtype=np.uint32) for _ in range(3))
    st = None
    if state:
        buf = twin.buffer
        st = np.zeros(n, dtype=state_dtype(real, twin.n_y, twin.n_du, twin.window.n if buf is None
                                            else buf.delay + 1, buf is not None))
    twin.reset(u0, y0)
    with np.errstate(over="ignore", invalid="ignore"):  # huge finite inputs overflow on purpose
        for k in range(n):
            u[k] = twin.step(y[k], int(tau[k]), bool(new[k]), r[k])
            delay[k], row[k], status[k] = twin.active_delay, twin.row, twin.out_status
            if st is not None:
                _record_state(st[k], twin)
    return RunnerOutputs(real, u, delay, row, status, st)


def _record_state(s, twin) -> None:
    """The twin's instance state into one record of the runner's state layout (float or fixed point)."""
    buf, w = twin.buffer, twin.window
    s["yh"] = twin.yh
    s["duh"] = twin.duh
    s["u_prev"], s["r_prev"] = twin.u_prev, twin.r_prev
    s["row"], s["status"], s["seen"] = twin.row, twin.status, twin.seen
    if buf is not None:
        s["yb"], s["yb_have"], s["yb_pos"] = buf.y, buf.have, buf.pos
    else:
        s["tau_sum"], s["tau_ring"] = w.total, w.ring
        s["tau_pos"], s["tau_count"] = w.pos, w.count


def _twin_outputs_fixed(twin, y, tau, new, r, u0, y0, state: bool) -> RunnerOutputs:
    """:func:`twin_outputs` of a fixed-point twin: counts in, counts out, in the runner's form."""
    size = twin.fmt.word // 8
    wtype = FIXED_WORDS[size]
    y, r = fixed_counts("y", y, size).astype(wtype), fixed_counts("r", r, size).astype(wtype)
    tau = np.asarray(tau)
    new = np.asarray(new).astype(bool)
    n = len(y)
    u = np.empty(n, dtype=wtype)
    delay, row, status = (np.empty(n, dtype=np.uint32) for _ in range(3))
    buf = twin.buffer
    st = None
    if state:
        st = np.zeros(n, dtype=state_dtype(FIXED, twin.n_y, twin.n_du, twin.window.n if buf is None
                                            else buf.delay + 1, buf is not None, size))
    twin.reset(fixed_count_arg("u0", u0, size), fixed_count_arg("y0", y0, size))
    for k in range(n):
        u[k] = twin.step(int(y[k]), int(tau[k]), bool(new[k]), int(r[k]))
        delay[k], row[k], status[k] = twin.active_delay, twin.row, twin.out_status
        if st is not None:
            _record_state(st[k], twin)
    return RunnerOutputs(FIXED, u, delay, row, status, st)


def _bits(a: np.ndarray) -> np.ndarray:
    """Reals as unsigned integers of the same bits (native order); integers unchanged."""
    a = np.asarray(a)
    if a.dtype.kind != "f":
        return a
    a = a.astype(a.dtype.newbyteorder("="), copy=False)
    if a.ndim:
        a = np.ascontiguousarray(a)
    return a.view(f"u{a.dtype.itemsize}")


def _fmt(v, is_real: bool, width: int) -> str:
    return f"0x{int(v):0{width}x}" if is_real else str(int(v))


def _describe(name: str, a: np.ndarray, b: np.ndarray, names: tuple[str, str], limit: int = 4) -> str:
    """``name: x != y`` for a scalar; the differing elements (up to ``limit``) for an array."""
    a, b = np.asarray(a), np.asarray(b)
    is_real, width = a.dtype.kind == "f", 2 * a.dtype.itemsize
    ab, bb = _bits(a), _bits(b)
    if a.ndim == 0:
        return f"{name}: {names[0]} {_fmt(ab, is_real, width)} != {names[1]} {_fmt(bb, is_real, width)}"
    idx = np.flatnonzero(ab != bb)
    parts = [f"{name}[{i}]: {names[0]} {_fmt(ab[i], is_real, width)} != {names[1]} {_fmt(bb[i], is_real, width)}"
             for i in idx[:limit]]
    if len(idx) > limit:
        parts.append(f"{name}: {len(idx) - limit} more")
    return "; ".join(parts)


def first_mismatch(got: RunnerOutputs, want: RunnerOutputs, inputs: Mapping[str, np.ndarray] | None = None,
                   names: tuple[str, str] = ("ARM", "twin")) -> str | None:
    """The first sample where two output sets differ, as a message; None when they agree bit for bit.

    u (and every real state field) is compared as raw bits, so a NaN equals
    only the same NaN; delay, row, status and the integer state fields as
    integers. State is compared when both carry it.

    Parameters
    ----------
    got, want : RunnerOutputs
    inputs : mapping, optional
        ``{"y": ..., "tau": ..., "new": ..., "r": ...}`` to quote the
        inputs of the mismatching sample.
    names : (str, str)
        How the two sides are called in the message.
    """
    if got.real != want.real or len(got) != len(want):
        return f"{names[0]} has {len(got)} {got.real} samples, {names[1]} {len(want)} {want.real}"
    cols = [("u", got.u, want.u), ("delay", got.delay, want.delay), ("row", got.row, want.row),
            ("status", got.status, want.status)]
    if got.state is not None and want.state is not None:
        cols += [(f"state.{f}", got.state[f], want.state[f]) for f in got.state.dtype.names]
    n = len(got)
    bad = np.zeros(n, dtype=bool)
    diffs = []
    for _, a, b in cols:
        d = _bits(a) != _bits(b)
        d = d.reshape(n, -1).any(axis=1) if d.ndim > 1 else d
        diffs.append(d)
        bad |= d
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    parts = [_describe(name, a[k], b[k], names) for (name, a, b), d in zip(cols, diffs, strict=True) if d[k]]
    where = f"sample {k}"
    if inputs is not None:
        where += " (" + ", ".join(f"{key}={np.asarray(v)[k].item()!r}" for key, v in inputs.items()) + ")"
    return f"{where}: " + "; ".join(parts) + f" [{int(bad.sum())} of {n} samples differ]"
