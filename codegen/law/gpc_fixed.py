"""The fixed-point RST law in Python integers: the bit-exact twin of the fixed-point C.

The same steps as :class:`codegen.law.gpc.GpcController` (docs/controller-step.md),
on counts (:mod:`codegen.design.fixed_formats`):

1. status = 0. If y is outside [Y_MIN, Y_MAX] or r outside [R_MIN, R_MAX]
   (counts of the stated ranges), set INPUT_RANGE and use the previous y
   and r instead. If the frame is not new, set MISSING.
2.–3. The delay window and row, or the buffered receiver, as in the float
   law (integers already); the receiver's interpolation is
   prev + div_round(y_a − prev, span).
4.–5. acc = T_q r − Σ S_q[i] yh[i] − Σ R_q[i] Δuh[i−1]: exact (the formats
   keep every partial sum below 2^(A−1); checked here on every step); the
   R terms stop at the row's last nonzero count, as in the C.
6. u = u_prev + rescale(acc), clamped to [u_min, u_max] (SATURATED).
7. Δu applied = u − u_prev shifted into Δuh; u_prev = u.

Integer sums are exact, so their order does not matter; the C keeps the
float law's order anyway.
"""

from __future__ import annotations

from codegen.law.gpc import STATUS_RESET_FALLBACK, STATUS_SATURATED, DelayWindow, RstLawState, delay_input
from codegen.design.fixed_formats import FixedFormats, FixedTable, div_round, rescale
from codegen.design.rst_table import r_terms
from codegen.network.receiver import MeasurementBuffer

__all__ = ["STATUS_INPUT_RANGE", "FixedBuffer", "FixedGpcController"]

STATUS_INPUT_RANGE = 8  # the float law's NONFINITE_INPUT bit: y or r outside its stated range


class FixedBuffer(MeasurementBuffer):
    """The buffered receiver on counts: interpolation by an integer division, rounded as the law rounds."""

    def __init__(self, delay: int, rounding: str, empty: int = 0):
        self.rounding = rounding
        self.empty = empty  # Y_COUNT_MIN: every slot of the ring holds a value of the y range (the proof's)
        super().__init__(delay, int)

    def _interpolate(self, prev, y_a, span: int):
        # Both ends are accepted values: the result lies between them, in range.
        return prev + div_round(y_a - prev, span, self.rounding)


class FixedGpcController(RstLawState):
    """The fixed-point law over a quantised table; attributes mirror the C instance (counts).

    ``step(y, tau, new, r)`` takes y and r in counts of ``fmt.y`` and
    returns u in counts of ``fmt.u``.
    """

    def __init__(self, table: FixedTable, fmt: FixedFormats, *, scheduled: bool, window: int = 10,
                 tau_source: str = "message", d_min: int | None = None, d_max: int | None = None,
                 buffer_delay: int | None = None, name: str = "gpc_fixed"):
        self.name, self.fmt, self.table = name, fmt, table
        self.cast = int  # counts: Python integers, exact
        self.d = table.d
        self.S, self.T, self.R = [list(r) for r in table.S], list(table.T), [list(r) for r in table.R]
        self.n_y, self.n_du = len(table.S[0]), len(table.R[0])
        self.n_r = r_terms(self.R)  # R terms per row (the quantised table's R[1..])
        self.u_min, self.u_max = table.u_min, table.u_max
        self.u0, self.y0 = table.u0, table.y0
        self.scheduled = scheduled
        self.tau_source = tau_source
        lo = table.d[0] if d_min is None else d_min
        hi = table.d[-1] if d_max is None else d_max
        self.window = DelayWindow(window, lo, hi, tau_source)
        self.buffer = None if buffer_delay is None else FixedBuffer(int(buffer_delay), fmt.rounding, fmt.y_min)
        self._acc_limit = 1 << (fmt.acc - 1)
        self.reset()

    def set_operating_point(self, u0: int, y0: int) -> None:
        self.u0, self.y0 = int(u0), int(y0)

    def _y_ok(self, y: int) -> bool:
        return self.fmt.y_min <= y <= self.fmt.y_max

    def _r_ok(self, r: int) -> bool:
        return self.fmt.r_min <= r <= self.fmt.r_max

    def accepts_reset(self, u, y) -> bool:
        """A reset takes (u0, y0) as given when y0 lies in y_range (u0 is clamped, as the float law's)."""
        return self._y_ok(y)

    def step(self, y: int, tau: int, new: bool, r: int) -> int:
        """One sample on counts (see the module docstring); returns u in counts."""
        status = 0
        reported = self.status & STATUS_RESET_FALLBACK
        y, r = int(y), int(r)
        valid = self._y_ok(y) and self._r_ok(r)
        if not valid:
            status |= STATUS_INPUT_RANGE
            if self.buffer is None:
                y = self.yh[0]
            r = self.r_prev
        y, status = delay_input(self, y, tau, new, valid, status)
        row = self.row
        self.yh = [y] + self.yh[:-1]
        S, R = self.S[row], self.R[row]
        acc = self.T[row] * r
        for i in range(self.n_y):
            acc -= S[i] * self.yh[i]
        for i in range(self.n_r[row]):
            acc -= R[i] * self.duh[i]
        wide = self.u_prev + rescale(acc, self.fmt.shift, self.fmt.rounding)
        if not -self._acc_limit <= acc < self._acc_limit or not -self._acc_limit <= wide < self._acc_limit:
            raise OverflowError(f"{self.name}: the accumulator left {self.fmt.acc} bits ({acc}): "
                                "the format derivation is wrong")
        if wide > self.u_max:
            u = self.u_max
            status |= STATUS_SATURATED
        elif wide < self.u_min:
            u = self.u_min
            status |= STATUS_SATURATED
        else:
            u = wide
        return self.commit(u, r, status, reported)
