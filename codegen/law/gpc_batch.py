"""The array form of :class:`codegen.law.gpc.GpcController`: M instances stepped at once, bit for bit the scalar law.

:class:`BatchGpcController` holds the state of M controllers as numpy
arrays (one column per instance) and steps them together. Per instance it
performs the IEEE-754 operations of :meth:`GpcController.step` in the same
order on the same values, in the controller's real type: elementwise
ufuncs only (a float32 ``multiply`` or ``subtract`` of two arrays rounds each
element once, as the scalar operation does), no reductions over the
values, no fused multiply-add; the integer logic (delay window, rounding of
the estimate, ring buffers, status bits) is the scalar one in exact
integers with the same clamps. So each column equals a scalar :class:`GpcController`
stepped on that column's inputs, bit for bit, including every field of the
generated C's instance struct (the state is kept under the C's field
names, in the C's ring layouts), which is what makes it the batched twin of
``verify.sil.batched`` (tested against the scalar controller and the C).

The reset is the scalar controller's own (run on a copy for each distinct
start, then broadcast), so the fallback rules have one implementation; each
instance may start from its own (u0, y0). :class:`BatchDelayWindow`, the
delay window over instances, is shared with the Smith predictor's array form
(:mod:`codegen.law.baselines`).
"""

from __future__ import annotations

import copy

import numpy as np

from codegen.law.gpc import (
    STATUS_BUFFER_GAP,
    STATUS_DELAY_CLAMPED,
    STATUS_MEASUREMENT_MISSING,
    STATUS_NONFINITE_INPUT,
    STATUS_RESET_FALLBACK,
    STATUS_SATURATED,
    TAU_MAX,
    DelayWindow,
    GpcController,
)

__all__ = ["BatchDelayWindow", "BatchGpcController"]


class _History:
    """A shift register of n rows over the instances, shifted in O(1): ``view`` is (n, m), newest first.

    Kept doubled (rows j and j + n always equal), so the n current rows are
    always one contiguous slice and a shift writes two rows instead of
    moving n; the values are those of the scalar ``[v] + h[:-1]``.
    """

    def __init__(self, n: int, m: int, dtype):
        self.n = n
        self.rows = np.zeros((2 * n, m), dtype=dtype)
        self.head = 0

    def fill(self, values) -> None:
        for i, v in enumerate(values):
            self.rows[i] = v
            self.rows[i + self.n] = v
        self.head = 0

    @property
    def view(self) -> np.ndarray:
        return self.rows[self.head:self.head + self.n]

    def shift_in(self, v: np.ndarray) -> None:
        if self.n:
            h = self.head - 1 if self.head else self.n - 1
            self.rows[h] = v
            self.rows[h + self.n] = v
            self.head = h


class BatchDelayWindow:
    """:class:`codegen.law.gpc.DelayWindow` over m instances: the same integers, the C's ring layout.

    Parameters
    ----------
    n, d_min, d_max : int
        Window length and the clamp of the estimate (as the scalar window).
    tau_source : {"message", "age"}
        Which τ :meth:`observe` lets in (see the scalar window).
    m : int
        Number of instances.

    Attributes
    ----------
    ring : ndarray (m, n) uint16
    total, pos, count : ndarray (m,)
        The scalar window's ``total``, ``pos``, ``count`` of every instance
        (int32: Σ τ <= 1000 · 65535, so 4 Σ τ + n < 2^31 stays exact).
    seen : ndarray (m,) bool
    """

    def __init__(self, n: int, d_min: int, d_max: int, tau_source: str, m: int):
        self.n, self.d_min, self.d_max, self.m = int(n), int(d_min), int(d_max), int(m)
        self.every_sample = tau_source == "age"
        self.reset()

    @classmethod
    def like(cls, window: DelayWindow, m: int) -> "BatchDelayWindow":
        """m instances of the scalar ``window``'s settings."""
        return cls(window.n, window.d_min, window.d_max, "age" if window.every_sample else "message", m)

    def reset(self) -> None:
        """Every instance empty, as :meth:`DelayWindow.reset`."""
        m = self.m
        self.ring = np.zeros((m, self.n), dtype=np.uint16)
        self._ring_flat = self.ring.reshape(-1)
        self._ring_base = np.arange(m, dtype=np.int64) * self.n
        self.total = np.zeros(m, dtype=np.int32)
        self.pos = np.zeros(m, dtype=np.int32)
        self.count = np.zeros(m, dtype=np.int32)
        self._full = False  # every count has reached n
        self.seen = np.zeros(m, dtype=bool)

    def observe(self, tau: np.ndarray, new: np.ndarray) -> None:
        """:meth:`DelayWindow.observe` of every instance: push what the τ rule lets in."""
        np.logical_or(self.seen, new, out=self.seen)
        self.push(self.seen if self.every_sample else new, tau)

    def push(self, mask: np.ndarray, tau: np.ndarray) -> None:
        """:meth:`DelayWindow.push` of τ for the instances in ``mask``."""
        every = bool(mask.all())
        if not every and not mask.any():
            return
        ring, pos = self._ring_flat, self.pos
        idx = self._ring_base + pos  # slot pos of each instance in the flat (m, n) ring
        old = ring.take(idx)
        if every:
            # total += τ − ring[pos], as the C's (sum − ring[pos]) + τ, which cannot wrap.
            self.total = (self.total - old) + tau
            ring[idx] = tau
            nxt = pos + 1
            nxt[nxt == self.n] = 0
            self.pos = nxt
            if not self._full:
                self.count = np.minimum(self.count + 1, self.n)
                self._full = bool(self.count.min() == self.n)
            return
        # The same integers without branches: Δ = τ − ring[pos] where pushed, else 0 (int32: exact).
        delta = tau.astype(np.int32) - old
        delta *= mask
        self.total = self.total + delta
        ring[idx] = old + delta
        nxt = pos + mask
        nxt[nxt == self.n] = 0
        self.pos = nxt
        if not self._full:
            self.count = self.count + (mask & (self.count < self.n))
            self._full = bool(self.count.min() == self.n)

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`DelayWindow.estimate`: (d̂ clamped, clamped) per instance."""
        count = self.count
        if self._full:  # every window holds n values (it never shrinks before a reset)
            d = (2 * (2 * self.total) + count) // (2 * count)  # round_half_up_ratio(2 Σ, count)
        else:
            c = np.maximum(count, 1)
            d = (2 * (2 * self.total) + c) // (2 * c)
            empty = count == 0
            if empty.any():  # no τ yet: the largest delay, not clamped
                d = np.where(empty, self.d_max, d)
        clamped = d > self.d_max
        if self.d_min > 0:  # d̂ >= 0 always: a low clamp at 0 never fires
            clamped |= d < self.d_min
            d = np.maximum(d, self.d_min)
        return np.minimum(d, self.d_max), clamped


class BatchGpcController:
    """M copies of one :class:`GpcController`, stepped as arrays over the instances.

    Parameters
    ----------
    controller : GpcController
        The scalar law (float32 or float64): its tables, limits, window,
        τ rule and buffer are used, it is only read.
    m : int
        Number of instances (>= 1).

    Attributes
    ----------
    yh, duh : ndarray (n_y, m), (n_du, m)
        Histories, row i = the C's ``yh[i]`` / ``duh[i]`` of every instance
        (views into shift registers that move in O(1)).
    u_prev, r_prev : ndarray (m,)
    tau_ring : ndarray (m, N) uint16; tau_sum, tau_pos, tau_count : ndarray (m,)
        The delay window (not for the buffered method).
    yb : ndarray (d_b + 1, m); yb_have : ndarray (d_b + 1, m) bool; yb_pos : ndarray (m,)
        The buffered receiver's ring, row j = slot j (buffered method only).
    seen : ndarray (m,) bool
    row, status, out_status : ndarray (m,)
        The active row, the instance's status and what the last step reported
        (the status bits as uint8: every bit is below 64).

    Examples
    --------
    >>> import numpy as np
    >>> from codegen.law.gpc import GpcController, RstTable
    >>> t = RstTable(d=(0,), R=((1.0, 0.5),), S=((2.0, -1.0),), T=(1.0,))
    >>> c = GpcController(t, u_min=0.0, u_max=10.0, scheduled=False)
    >>> b = BatchGpcController(c, 3)
    >>> b.reset(0.0, 0.0)
    >>> b.step(np.zeros(3), np.zeros(3, np.uint16), np.ones(3, bool), np.full(3, 1.0)).tolist()
    [1.0, 1.0, 1.0]
    """

    def __init__(self, controller: GpcController, m: int):
        if not isinstance(controller, GpcController):
            raise TypeError(f"a batch twin needs a GpcController (got {type(controller).__name__})")
        if int(m) < 1:
            raise ValueError(f"m must be >= 1 (got {m})")
        c = controller
        self.c, self.m = c, int(m)
        self.real = c.dtype
        real = self.real
        self.scheduled = c.scheduled
        self.n_y, self.n_du = c.n_y, c.n_du
        self.d0 = int(c.d[0])
        self.u_min, self.u_max = real(c.u_min), real(c.u_max)
        # Coefficients as a table (1 + n_y + n_du, rows): T, S[0..n_y-1], R[1..n_du].
        rows = [[c.T[j], *c.S[j], *c.R[j][1:]] for j in range(len(c.d))]
        self.coef = np.ascontiguousarray(np.array(rows, dtype=real).T)
        # R terms per row (the scalar law's n_r): instance i subtracts R[j] du only for j <= n_r[row_i].
        self._n_r = np.array(c.n_r, dtype=np.int32)
        self.N = c.window.n
        self.buffer_delay = None if c.buffer is None else int(c.buffer.delay)
        self._tmp_y = np.empty((self.n_y, self.m), dtype=real)
        self._tmp_du = np.empty((self.n_du, self.m), dtype=real)
        if self.buffer_delay is not None:
            d = self.buffer_delay
            self._span = np.array([d + 1 - a for a in range(max(d, 1))], dtype=real)  # exact small integers
            self._age_weight = np.arange(1, d + 1, dtype=np.int16 if d < 32767 else np.int32)[:, None]
            self._ar = np.arange(self.m, dtype=np.int64)
        self.reset()

    # --- state -------------------------------------------------------------------

    def reset(self, u0=None, y0=None) -> None:
        """Every instance as ``GpcController.reset(u0, y0)`` leaves the scalar law (its code, on a copy).

        ``u0`` and ``y0`` are None (the operating point), numbers, or
        arrays of shape (m,): instance i starts as the scalar law reset with
        ``(u0[i], y0[i])`` (each distinct pair is reset once).
        """
        m, real = self.m, self.real
        u_prev, y_rest, r_prev, status = self._reset_values(u0, y0)
        self._yh = _History(self.n_y, m, real)
        self._yh.fill([y_rest] * self.n_y)
        self._duh = _History(self.n_du, m, real)
        self._duh.fill([real(0.0)] * self.n_du)
        self.u_prev, self.r_prev, self.status = u_prev, r_prev, status
        self.row = np.full(m, len(self.c.d) - 1 if self.scheduled else 0, dtype=np.int32)
        if self.scheduled:  # (1 + n_y + n_du, m): each instance's active row of coefficients
            self._k = np.take(self.coef, self.row, axis=1)
            self._nr = self._n_r[self.row]
        self.out_status = np.zeros(m, dtype=np.uint8)
        # The reset's fallback bit, reported once by the first step (per instance).
        fallback = status & np.uint8(STATUS_RESET_FALLBACK)
        self._pending = fallback if fallback.any() else None
        # The scalar law keeps a window in the buffered method too (only ``seen`` is used there).
        self.window = BatchDelayWindow.like(self.c.window, m)
        if self.buffer_delay is not None:
            nb = self.buffer_delay + 1
            # Every instance ages its ring by one slot per sample, so yb_pos is the same for all: row j of
            # these (slot j of every instance) is also kept at row j + nb, and age a is row pos + a, no wrap.
            self._yb2 = np.zeros((2 * nb, m), dtype=real)
            self._have2 = np.zeros((2 * nb, m), dtype=bool)
            self._yb_flat, self._have_flat = self._yb2.reshape(-1), self._have2.reshape(-1)
            self._bpos = 0
            self.yb_pos = np.zeros(m, dtype=np.int64)

    def _reset_values(self, u0, y0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(u_prev, y history value, r_prev, status) per instance, from the scalar reset of each distinct pair."""
        m, real = self.m, self.real
        ref = copy.deepcopy(self.c)
        if np.ndim(u0) == 0 and np.ndim(y0) == 0:
            pairs = [(u0, y0)]
            which = np.zeros(m, dtype=np.int64)
        else:
            c = self.c
            u = np.broadcast_to(np.asarray(c.u0 if u0 is None else u0, dtype=np.float64), (m,))
            y = np.broadcast_to(np.asarray(c.y0 if y0 is None else y0, dtype=np.float64), (m,))
            index: dict = {}
            which = np.array([index.setdefault(p, len(index)) for p in zip(u.tolist(), y.tolist())], dtype=np.int64)
            pairs = list(index)
        got = []
        for uu, yy in pairs:
            ref.reset(uu, yy)
            got.append((ref.u_prev, ref.yh[0] if ref.n_y else ref.r_prev, ref.r_prev, ref.status))
        u_prev, y_rest, r_prev = (np.array([g[k] for g in got], dtype=real)[which] for k in range(3))
        status = np.array([g[3] for g in got], dtype=np.uint8)[which]
        return u_prev, y_rest, r_prev, status

    @property
    def seen(self) -> np.ndarray:
        """Whether a frame has arrived since the reset, per instance (the C's ``seen``)."""
        return self.window.seen

    @property
    def tau_ring(self) -> np.ndarray:
        """(m, N) uint16: the C's ``tau_ring`` of every instance."""
        return self.window.ring

    @property
    def tau_sum(self) -> np.ndarray:
        return self.window.total

    @property
    def tau_pos(self) -> np.ndarray:
        return self.window.pos

    @property
    def tau_count(self) -> np.ndarray:
        return self.window.count

    @property
    def yh(self) -> np.ndarray:
        """(n_y, m): row i is the C's ``yh[i]``."""
        return self._yh.view

    @property
    def duh(self) -> np.ndarray:
        """(n_du, m): row i is the C's ``duh[i]``."""
        return self._duh.view

    @property
    def yb(self) -> np.ndarray:
        """(d_b + 1, m): row j is the C's ``yb[j]`` (buffered method)."""
        return self._yb2[:self.buffer_delay + 1]

    @property
    def yb_have(self) -> np.ndarray:
        """(d_b + 1, m): row j is the C's ``yb_have[j]`` (buffered method)."""
        return self._have2[:self.buffer_delay + 1]

    @property
    def active_delay(self) -> np.ndarray:
        """The delay of each instance's active row (the C's ``out->delay``)."""
        return self.row + self.d0

    # --- one sample ------------------------------------------------------------------

    def step(self, y: np.ndarray, tau: np.ndarray, new: np.ndarray, r: np.ndarray) -> np.ndarray:
        """One sample of every instance; returns u (m,) (see :meth:`GpcController.step`).

        ``y`` and ``r`` must already be of the real type (as the scalar law
        casts them); ``tau`` integers in 0..65535 (checked unless uint16),
        ``new`` booleans, all of shape (m,).

        Raises
        ------
        ValueError
            For a τ outside 0..65535 or inputs of the wrong shape or type.
        """
        real, m = self.real, self.m
        y = np.asarray(y)
        r = np.asarray(r)
        new = np.asarray(new, dtype=bool)
        tau = np.asarray(tau)
        if y.shape != (m,) or r.shape != (m,) or tau.shape != (m,) or new.shape != (m,):
            raise ValueError(f"inputs must have shape ({m},)")
        if y.dtype != real or r.dtype != real:
            raise ValueError(f"y and r must be {np.dtype(real).name} arrays (round them once, as the C's inputs)")
        if tau.dtype != np.uint16 and (tau.min() < 0 or tau.max() > TAU_MAX):
            raise ValueError(f"tau must be in 0..{TAU_MAX}")
        reported, self._pending = self._pending, None
        yh0 = self._yh.view[0] if self.n_y else None
        # Status bits as uint8 arithmetic on the masks (every bit is below 64).
        status = (~new).view(np.uint8) * np.uint8(STATUS_MEASUREMENT_MISSING)
        with np.errstate(over="ignore", invalid="ignore"):
            ok = np.isfinite(y) & np.isfinite(r)  # the scalar's -max <= v <= max
            finite_all = bool(ok.all())
            if not finite_all:
                status |= (~ok).view(np.uint8) * np.uint8(STATUS_NONFINITE_INPUT)
                y = np.where(ok, y, yh0)
                r = np.where(ok, r, self.r_prev)
            if self.buffer_delay is not None:
                np.logical_or(self.window.seen, new, out=self.window.seen)
                y, gap = self._buffer_read(y, tau, new if finite_all else new & ok, yh0)
                status |= gap.view(np.uint8) * np.uint8(STATUS_BUFFER_GAP)
            else:
                self.window.observe(tau, new)
            if self.scheduled:
                d_hat, clamped = self.window.estimate()
                status |= clamped.view(np.uint8) * np.uint8(STATUS_DELAY_CLAMPED)
                row = d_hat - self.d0
                # Each instance's coefficient column, gathered again only where its row changed.
                changed = np.flatnonzero(row != self.row)
                if changed.size:
                    self._k[:, changed] = np.take(self.coef, row[changed], axis=1)
                    self._nr = self._n_r[row]
                self.row = row
                k = self._k
                n_r = self._nr
            else:
                k = self.coef[:, :1]
                n_r = self._n_r[:1]
            ny = self.n_y
            acc = k[0] * r
            # 4. Shift y into the history; 5. acc -= S[i] yh[i], then acc -= R[i] du(k-i), in this order.
            self._yh.shift_in(y)
            prod = np.multiply(k[1:1 + ny], self._yh.view, out=self._tmp_y)
            for i in range(ny):
                np.subtract(acc, prod[i], out=acc)
            # The R terms up to each instance's count: a skipped term is not subtracted at all (acc - 0·du
            # could turn -0 into +0), exactly as the scalar loop stops.
            top = int(n_r.max())
            low = int(n_r.min())
            prod = np.multiply(k[1 + ny:1 + ny + top], self._duh.view[:top], out=self._tmp_du[:top])
            for i in range(top):
                if i < low:
                    np.subtract(acc, prod[i], out=acc)
                else:
                    np.subtract(acc, prod[i], out=acc, where=n_r > i)
            u = self.u_prev + acc
            hi = u > self.u_max
            ge = u >= self.u_min
            if hi.any() or not ge.all():
                # Above u_max clamps high; anything not >= u_min (a NaN too) to u_min.
                u = np.where(hi, self.u_max, np.where(ge, u, self.u_min))
                status |= (hi | ~ge).view(np.uint8) * np.uint8(STATUS_SATURATED)
            self._duh.shift_in(u - self.u_prev)
        self.u_prev = u
        self.r_prev = r
        self.status = status
        self.out_status = status if reported is None else status | reported
        return u

    def _buffer_read(self, y, tau, store, prev) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`codegen.network.receiver.MeasurementBuffer.read` per instance, in the same ring layout."""
        d, nb, m = self.buffer_delay, self.buffer_delay + 1, self.m
        Y, H, yf, hf = self._yb2, self._have2, self._yb_flat, self._have_flat
        pos = d if self._bpos == 0 else self._bpos - 1  # age the ring: the new age-0 slot is cleared
        self._bpos = pos
        self.yb_pos.fill(pos)
        Y[pos] = 0.0
        Y[pos + nb] = 0.0
        H[pos] = False
        H[pos + nb] = False
        s = store & (tau <= d)
        if s.any():  # the frame into the slot of its age τ
            idx = np.flatnonzero(s)
            slot = pos + tau[idx].astype(np.int64)
            slot[slot >= nb] -= nb
            i = slot * m + idx
            yv = y[idx]
            yf[i] = yv
            yf[i + nb * m] = yv
            hf[i] = True
            hf[i + nb * m] = True
        have = H[pos + d]
        value = np.where(have, Y[pos + d], prev)
        gap = ~have
        if d and gap.any():
            # The oldest received newer sample: the largest age a < d held (scalar: a = d-1 down to 0), as
            # max over a of (a + 1)·held(a) − 1 on the contiguous rows of ages 0 … d−1 (integers: exact).
            best = np.max(H[pos:pos + d] * self._age_weight, axis=0).astype(np.int64) - 1
            found = gap & (best >= 0)
            if found.any():
                a = np.maximum(best, 0)
                v = prev + (yf.take((pos + a) * m + self._ar) - prev) / self._span.take(a)
                # Finite inputs of opposite signs near the type's maximum overflow: hold then.
                v = np.where(np.isfinite(v), v, prev)
                value = np.where(found, v, value)
        return value, gap
