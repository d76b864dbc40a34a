"""Controllers on one step interface: the GPC delay methods (RST form), PI and a delay-adaptive Smith predictor.

Every controller is stepped once per sample with the newest received
measurement ``y``, its age ``tau`` in samples (from the frame's sample
index), whether that frame is new this sample, and the setpoint ``r``; it
returns the voltage to send. :class:`GpcController` is also the bit-exact
reference of the generated C: it performs the same IEEE-754 operations in
the same order (docs/controller-step.md).
"""

from __future__ import annotations


import numpy as np


from codegen.base.config import Config
from codegen.design.methods import MethodDesign
from codegen.design.rst_table import RstTable, r_terms, round_half_up_ratio
__all__ = [
    "gpc_controller",
    "STATUS_SATURATED",
    "RstLawState",
    "STATUS_MEASUREMENT_MISSING",
    "STATUS_DELAY_CLAMPED",
    "STATUS_NONFINITE_INPUT",
    "STATUS_BUFFER_GAP",
    "STATUS_RESET_FALLBACK",
    "TAU_MAX",
    "WINDOW_MAX",
    "RstTable",
    "DelayWindow",
    "GpcController",
    "round_half_up_ratio",
    "delay_input",
]

STATUS_SATURATED = 1
STATUS_MEASUREMENT_MISSING = 2
STATUS_DELAY_CLAMPED = 4
STATUS_NONFINITE_INPUT = 8
STATUS_BUFFER_GAP = 16  # buffered method: y of sample k − d_b was not received (interpolated or held)
# reset did not take (u0, y0) as given: a non-finite one (both replaced by the design's operating
# point) or u0 outside [u_min, u_max] (clamped). In ``status`` after the reset, and reported once,
# in the first step's output status.
STATUS_RESET_FALLBACK = 32

TAU_MAX = 65535  # τ is a uint16_t in C
WINDOW_MAX = 1000  # keeps 4·Σ τ inside uint32_t

_FLOAT_MAX = {np.float32: float(np.finfo(np.float32).max), np.float64: float(np.finfo(np.float64).max)}






class DelayWindow:
    """Running sum of the last N values of τ_sc, O(1) per sample, in integers.

    d̂ = 2·(Σ τ)/count, rounded half up, where count = min(values seen, N).
    Before the first value the estimate is ``d_max`` (assume the worst delay).
    ``tau_source`` says which τ :meth:`observe` lets in: ``"message"``, the
    delay of each new frame; ``"age"``, the age of the held measurement at
    every sample once a first frame has arrived (``seen``).
    """

    def __init__(self, n: int, d_min: int, d_max: int, tau_source: str = "message"):
        if not 1 <= n <= WINDOW_MAX:
            raise ValueError(f"window N must be in 1..{WINDOW_MAX} (got {n})")
        if tau_source not in ("message", "age"):
            raise ValueError(f"tau_source must be 'message' or 'age' (got {tau_source!r})")
        self.n, self.d_min, self.d_max = n, d_min, d_max
        self.every_sample = tau_source == "age"
        self.reset()

    def reset(self) -> None:
        self.ring = [0] * self.n
        self.pos = 0
        self.count = 0
        self.total = 0
        self.seen = False  # any frame received since reset

    def observe(self, tau: int, new: bool) -> None:
        """One sample's τ and whether its frame is new: push what the τ rule lets in."""
        self.seen = self.seen or new
        if new or (self.every_sample and self.seen):
            self.push(int(tau))

    def push(self, tau: int) -> None:
        self.total += tau - self.ring[self.pos]
        self.ring[self.pos] = tau
        self.pos = 0 if self.pos + 1 == self.n else self.pos + 1
        if self.count < self.n:
            self.count += 1

    def estimate(self) -> tuple[int, bool]:
        """(d̂ clamped to d_min..d_max, whether it was clamped)."""
        if self.count == 0:
            return self.d_max, False
        d_hat = round_half_up_ratio(2 * self.total, self.count)
        if d_hat < self.d_min:
            return self.d_min, True
        if d_hat > self.d_max:
            return self.d_max, True
        return d_hat, False


def delay_input(ctrl, y, tau: int, new: bool, accepted: bool, status: int):
    """Steps 1 (MISSING) to 3 of the law on ``ctrl`` (a float or fixed-point twin): (y to use, status).

    The buffered receiver (the frame stored when new and ``accepted``) or the
    delay window, then the row of the estimate when scheduled. Integer logic
    but the receiver's interpolation, which the receiver itself does in the
    twin's numbers.
    """
    if not new:
        status |= STATUS_MEASUREMENT_MISSING
    if not 0 <= tau <= TAU_MAX:
        raise ValueError(f"tau must be in 0..{TAU_MAX} (got {tau})")
    if ctrl.buffer is not None:
        ctrl.window.seen = ctrl.window.seen or new
        y, gap = ctrl.buffer.read(y, tau, new and accepted, ctrl.yh[0])
        if gap:
            status |= STATUS_BUFFER_GAP
    else:
        ctrl.window.observe(tau, new)
    if ctrl.scheduled:
        d_hat, clamped = ctrl.window.estimate()
        if clamped:
            status |= STATUS_DELAY_CLAMPED
        ctrl.row = d_hat - ctrl.d[0]
    return y, status


class RstLawState:
    """The state of an incremental RST law and the parts of its step that every number type shares.

    Both forms of the law (:class:`GpcController` in floating point,
    :class:`codegen.law.gpc_fixed.FixedGpcController` on counts) keep the C
    instance's fields under the same names and take their reset and their
    commit (step 7) from here; a form supplies ``cast`` (its number type),
    ``accepts_reset`` (which (u0, y0) it takes as given), the limits, the
    operating point, the window and the buffer.
    """

    def reset(self, u0=None, y0=None) -> None:
        """Start at rest: u(k-1) = u0, y history y0, Δu history 0, empty delay window.

        As the C's ``reset`` (``init`` is ``reset(tables.u0, tables.y0)``):
        omitted arguments are the operating point; if the form does not
        accept (u0, y0) (a non-finite value, a y0 outside the fixed-point
        range) both are replaced by the operating point (a NaN would
        otherwise stay in the histories for n_y + n_du steps); then u0 is
        clamped to [u_min, u_max] (it is the voltage applied before the first
        step). Either sets RESET_FALLBACK in ``status``.
        """
        c = self.cast
        u = self.u0 if u0 is None else c(u0)
        y = self.y0 if y0 is None else c(y0)
        status = 0
        if not self.accepts_reset(u, y):
            u, y = self.u0, self.y0
            status = STATUS_RESET_FALLBACK
        if u > self.u_max:
            u = self.u_max
            status = STATUS_RESET_FALLBACK
        if u < self.u_min:
            u = self.u_min
            status = STATUS_RESET_FALLBACK
        self.u_prev = u
        self.yh = [y] * self.n_y
        self.duh = [c(0)] * self.n_du
        self.r_prev = y
        self.window.reset()
        if self.buffer is not None:
            self.buffer.reset()
        self.row = 0 if not self.scheduled else len(self.d) - 1
        self.status = status
        self.out_status = 0  # no step yet

    def commit(self, u, r, status: int, reported: int):
        """Step 7: the applied Δu = u − u_prev into the history (anti-windup), u_prev = u; the status out."""
        if self.n_du:
            self.duh = [u - self.u_prev] + self.duh[:-1]
        self.u_prev = u
        self.r_prev = r
        self.status = status
        self.out_status = status | reported
        return u

    @property
    def seen(self) -> bool:
        """Whether a frame has arrived since the reset (the C's ``seen`` field)."""
        return self.window.seen

    @property
    def active_delay(self) -> int:
        return self.d[self.row]


class GpcController(RstLawState):
    """The incremental RST law over a table of delay rows, with saturation and anti-windup.

    ``scheduled`` selects the row each sample from d̂ (gain scheduling);
    otherwise row 0 is used (average-delay and identification methods).
    ``dtype`` is np.float64 or np.float32: every coefficient is rounded
    once to it and every operation is done in it, as in the C.

    The step, exactly (k is the current sample):

    1. status = 0. If y or r is not finite, set NONFINITE and use the
       previous y and r instead. If the frame is not new, set MISSING.
    2. τ enters the delay window when the frame is new (``tau_source =
       "message"``: the delay of each received message) or every sample
       once a first frame has arrived (``"age"``: the age of the held
       measurement; before the first frame there is no age to measure).
    3. Row: d̂ from the window, clamped to the table (CLAMPED), if scheduled.
    4. Shift y into the output history: yh[0] = y.
    5. acc = T·r; acc -= S[i]·yh[i] for i = 0…n_y-1; acc -= R[i]·Δuh[i-1]
       for i = 1…n_r[row] (Δuh[0] = Δu(k-1)): up to the row's last nonzero
       R (:func:`codegen.design.rst_table.r_terms` of the rounded table); the
       zero padding after it is not read.
    6. u = u_prev + acc; clamp to [u_min, u_max] (SATURATED); a NaN u
       becomes u_min (``not u >= u_min``), so u and the state stay finite.
    7. Δu applied = u − u_prev is shifted into Δuh (anti-windup: the
       history holds what was applied); u_prev = u.

    With ``buffer_delay`` = d_b (the buffered method) step 3 is replaced
    by the constant-delay receiver :class:`codegen.network.receiver.MeasurementBuffer`:
    the frame (when new and finite) is stored by its sample index k − τ,
    and the y used is that of sample k − d_b, interpolated or held when it
    was not received (BUFFER_GAP); the delay window is not used.

    ``u0``, ``y0`` are the design's operating point (the C's ``tables.u0``,
    ``tables.y0``): what ``reset()`` without arguments and a reset with a
    non-finite argument start from (see :meth:`reset`).

    ``status`` mirrors the C instance's ``status`` field; ``out_status`` is
    what the last step reported (the C's ``out->status``): the same bits,
    plus RESET_FALLBACK in the first step after a reset that set it.
    """

    def __init__(self, table: RstTable, *, u_min: float, u_max: float, scheduled: bool,
                 window: int = 10, tau_source: str = "message", d_min: int | None = None,
                 d_max: int | None = None, buffer_delay: int | None = None, dtype=np.float64,
                 name: str = "gpc", u0: float = 0.0, y0: float = 0.0):
        if scheduled and list(table.d) != list(range(table.d[0], table.d[0] + len(table.d))):
            raise ValueError("a scheduled table needs one row per consecutive delay")
        self.name = name
        self.dtype = np.dtype(dtype).type
        # Python floats are IEEE binary64 and much faster than numpy scalars.
        cast = float if self.dtype is np.float64 else self.dtype
        self.cast = cast
        self.R = [[cast(v) for v in row] for row in table.R]
        self.S = [[cast(v) for v in row] for row in table.S]
        self.T = [cast(v) for v in table.T]
        self.d = table.d
        self.n_du, self.n_y = table.n_du, table.n_y
        self.n_r = r_terms([row[1:] for row in self.R])  # R terms per row, of the rounded values
        self.u_min, self.u_max = cast(u_min), cast(u_max)
        self.limit = cast(_FLOAT_MAX[self.dtype])
        self.set_operating_point(u0, y0)
        self.scheduled = scheduled
        self.tau_source = tau_source
        lo = table.d[0] if d_min is None else d_min
        hi = table.d[-1] if d_max is None else d_max
        self.window = DelayWindow(window, lo, hi, tau_source)
        if buffer_delay is not None and scheduled:
            raise ValueError("the buffered receiver uses one design row; it cannot be scheduled")
        from codegen.network.receiver import MeasurementBuffer

        self.buffer = None if buffer_delay is None else MeasurementBuffer(int(buffer_delay), cast)
        self.reset()

    def set_operating_point(self, u0: float, y0: float) -> None:
        """The design's operating point (rounded to the controller's type, as the C's table)."""
        self.u0, self.y0 = self.cast(u0), self.cast(y0)

    def accepts_reset(self, u, y) -> bool:
        """A reset takes (u0, y0) as given when both are finite (else the operating point)."""
        return self.finite(u) and self.finite(y)

    def finite(self, v) -> bool:
        """-max <= v <= max of the type: false for ±inf and NaN (the C's is_finite without libm)."""
        return -self.limit <= v <= self.limit

    def step(self, y: float, tau: int, new: bool, r: float) -> float:
        """One sample of the law; returns the saturated voltage (see the class docstring)."""
        c = self.cast
        status = 0
        reported = self.status & STATUS_RESET_FALLBACK  # a reset's fallback, reported by the first step
        y, r = c(y), c(r)
        finite = self.finite(y) and self.finite(r)
        if not finite:
            status |= STATUS_NONFINITE_INPUT
            y, r = self.yh[0], self.r_prev
        y, status = delay_input(self, y, tau, new, finite, status)
        row = self.row
        self.yh = [y] + self.yh[:-1]
        S, R = self.S[row], self.R[row]
        acc = self.T[row] * r
        for i in range(self.n_y):
            acc = acc - S[i] * self.yh[i]
        for i in range(1, self.n_r[row] + 1):
            acc = acc - R[i] * self.duh[i - 1]
        u = self.u_prev + acc
        if u > self.u_max:
            u = self.u_max
            status |= STATUS_SATURATED
        elif not u >= self.u_min:
            # Also a NaN sum (finite inputs near the type's maximum overflow
            # the products): u_min, so u and the state stay finite.
            u = self.u_min
            status |= STATUS_SATURATED
        return self.commit(u, r, status, reported)


def gpc_controller(cfg: Config, md: MethodDesign, *, dtype=np.float64, name: str = "gpc") -> GpcController:
    """The controller object of one method design, with the config's window, τ rule and limits."""
    g, a = cfg.gpc, cfg.actuator
    ctrl = GpcController(md.table, u_min=a.u_min, u_max=a.u_max, scheduled=md.scheduled,
                         window=g.schedule_window, tau_source=g.schedule_tau, d_min=g.d_min, d_max=g.d_max,
                         buffer_delay=md.buffer_delay, dtype=dtype, name=name)
    ctrl.set_operating_point(cfg.model.u0, cfg.model.y0)  # what a reset with a non-finite argument falls back to
    return ctrl
