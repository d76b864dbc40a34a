"""The `[can]` message set: CAN messages, frame lengths, DBC loading, and its schedulability check (the exact response-time fixed point)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, Iterable, Sequence

from codegen.base.errors import CodegenError

__all__ = [
    "ROLES",
    "message_problem",
    "PAPER_FRAME_BITS",
    "PAPER_BIT_RATE",
    "HORIZON_PERIODS",
    "CanError",
    "CanMessage",
    "CanSpec",
    "frame_bits",
    "transmission_time",
    "exact_fraction",
    "is_number",
    "arbitration_order",
    "exact_response_times",
    "bus_utilisation",
]


PAPER_FRAME_BITS = 136


PAPER_BIT_RATE = 500e3


HORIZON_PERIODS = 1000


_MAX_STANDARD_ID = 0x7FF


_MAX_EXTENDED_ID = 0x1FFFFFFF


ROLES = ("sensor", "actuator")


class CanError(CodegenError):
    """A CAN message set is malformed or has no finite worst-case delay."""


# All timing arithmetic is exact: each float is read as the shortest decimal
# that round-trips (what a configuration file spells, so 0.001 is exactly
# 1 ms) and carried as a Fraction.  Float arithmetic would put ceilings at
# exact multiples of a period or of T off by one (0.0175 / 0.0025 is
# 7.000000000000001), and such ties are common with round-number periods.
def exact_fraction(x: float | int | Fraction) -> Fraction:
    """The value a user meant by ``x``: floats through their shortest repr."""
    if isinstance(x, Fraction):
        return x
    if isinstance(x, int):
        return Fraction(x)
    return Fraction(repr(float(x)))


def is_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def message_problem(
    name: Any, can_id: Any, dlc: Any, period: Any, jitter: Any, deadline: Any, extended: Any
) -> tuple[str, str] | None:
    """Return ``(field, reason)`` for the first invalid field, or None.

    Shared by :class:`CanMessage` and :func:`parse_can_table` so that both
    paths reject exactly the same values.
    """
    if not isinstance(name, str) or not name.strip():
        return "name", f"must be a non-empty string (got {name!r})"
    if not isinstance(extended, bool):
        return "extended", f"must be true or false (got {extended!r})"
    if isinstance(can_id, bool) or not isinstance(can_id, int):
        return "id", f"must be an integer (got {can_id!r})"
    top = _MAX_EXTENDED_ID if extended else _MAX_STANDARD_ID
    if not 0 <= can_id <= top:
        kind = "a 29-bit extended" if extended else "an 11-bit standard"
        hint = "" if extended else "; set extended = true for a 29-bit identifier"
        return "id", f"must be {kind} identifier 0..{top:#x} (got {can_id:#x}){hint}"
    if isinstance(dlc, bool) or not isinstance(dlc, int):
        return "dlc", f"must be an integer (got {dlc!r})"
    if not 0 <= dlc <= 8:
        return "dlc", f"must be 0..8 data bytes, classic CAN (got {dlc})"
    if not is_number(period) or period <= 0:
        return "period", f"must be a positive number of seconds (got {period!r})"
    if not is_number(jitter) or jitter < 0:
        return "jitter", f"must be a non-negative number of seconds (got {jitter!r})"
    if deadline is not None and (not is_number(deadline) or deadline <= 0):
        return "deadline", f"must be a positive number of seconds (got {deadline!r})"
    return None


@dataclass(frozen=True)
class CanMessage:
    """One periodic CAN frame.

    Parameters
    ----------
    name : str
        Message name, unique within a set.
    can_id : int
        Identifier; a lower identifier wins arbitration (higher priority).
    dlc : int
        Number of data bytes, 0..8.
    period : float
        Period (the paper's cycle length ``c_i``), s.
    jitter : float
        Queuing jitter ``J_m``, s: the latest the frame can be queued after
        its nominal release.
    deadline : float or None
        Deadline ``D_m``, s, measured from the nominal release; None means
        the period.
    extended : bool
        True for a 29-bit identifier (longer frame, see :func:`frame_bits`).

    Raises
    ------
    CanError
        If a field is out of range; the message names the message and field.
    """

    name: str
    can_id: int
    dlc: int
    period: float
    jitter: float = 0.0
    deadline: float | None = None
    extended: bool = False

    def __post_init__(self) -> None:
        problem = message_problem(
            self.name, self.can_id, self.dlc, self.period, self.jitter, self.deadline, self.extended
        )
        if problem is not None:
            raise CanError(f"message {self.name!r}: {problem[0]}: {problem[1]}")
        object.__setattr__(self, "period", float(self.period))
        object.__setattr__(self, "jitter", float(self.jitter))
        object.__setattr__(
            self, "deadline", float(self.period if self.deadline is None else self.deadline)
        )

    @property
    def arbitration_key(self) -> tuple[int, int, int]:
        """Sort key in arbitration order (smallest wins).

        The 11-bit base identifier is compared first; at an equal base a
        standard data frame beats an extended one because its RTR bit is
        dominant where the extended frame sends a recessive SRR bit.
        """
        if self.extended:
            return (self.can_id >> 18, 1, self.can_id & 0x3FFFF)
        return (self.can_id, 0, 0)


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case length of a data frame in bits, bit stuffing included.

    Davis et al. (2007), eq. (1): ``g + 8 s + 13 + floor((g + 8 s - 1) / 4)``
    with ``g = 34`` control bits exposed to stuffing for an 11-bit identifier
    (54 for 29-bit), ``s`` data bytes and 13 unstuffed bits (CRC delimiter,
    ACK, EOF, and the 3-bit inter-frame space).  For 11-bit identifiers this
    is ``55 + 10 s``: 55 bits for 0 bytes, 135 for 8.

    Parameters
    ----------
    dlc : int
        Data bytes, 0..8.
    extended : bool
        29-bit identifier.

    Returns
    -------
    int
        Bits.

    Raises
    ------
    CanError
        If ``dlc`` is not 0..8.

    Examples
    --------
    >>> frame_bits(8), frame_bits(0), frame_bits(8, extended=True)
    (135, 55, 160)
    """
    if isinstance(dlc, bool) or not isinstance(dlc, int) or not 0 <= dlc <= 8:
        raise CanError(f"dlc: must be 0..8 data bytes (got {dlc!r})")
    g = 54 if extended else 34
    return g + 8 * dlc + 13 + (g + 8 * dlc - 1) // 4


def transmission_time(dlc: int, bit_rate: float = PAPER_BIT_RATE, extended: bool = False) -> float:
    """Worst-case transmission time ``C_m = frame_bits * tau_bit`` in seconds.

    Examples
    --------
    >>> transmission_time(8, 500e3)
    0.00027
    """
    return float(frame_bits(dlc, extended) / exact_fraction(bit_rate))


def arbitration_order(messages: Iterable[CanMessage]) -> tuple[CanMessage, ...]:
    return tuple(sorted(messages, key=lambda m: m.arbitration_key))


def _check_unique(messages: Sequence[CanMessage]) -> tuple[str, str] | None:
    from codegen.base.limits import limit

    if len(messages) > limit("CAN messages"):
        return "messages", f"{len(messages)} messages is over the limit of {limit('CAN messages')} (README, Limits)"
    names: dict[str, CanMessage] = {}
    ids: dict[tuple[int, bool], CanMessage] = {}
    for m in messages:
        if m.name in names:
            return "messages", f"duplicate message name {m.name!r}"
        other = ids.get((m.can_id, m.extended))
        if other is not None:
            return "messages", f"{m.name!r}: id {m.can_id:#x} already used by {other.name!r}"
        names[m.name] = m
        ids[(m.can_id, m.extended)] = m
    return None


def busy_fixed_point(f, start: Fraction, horizon: Fraction, periods: int, what: str) -> Fraction:
    """Iterate ``x <- f(x)`` from ``start`` until it stops moving.

    ``f`` is monotone and ``start`` lies below its least fixed point, so the
    sequence rises to that point; the horizon only stops a run whose fixed
    point is absurdly far away (utilisation just below one).
    """
    x = start
    while True:
        nxt = f(x)
        if nxt == x:
            return x
        if nxt > horizon:
            raise CanError(
                f"{what} exceeds the horizon of {periods} x its period ({float(horizon):.6g} s); "
                "bus utilisation too close to 1 for a useful bound"
            )
        x = nxt


def bus_utilisation(messages: Sequence[CanMessage], rate: Fraction) -> Fraction:
    return sum(
        (frame_bits(m.dlc, m.extended) / rate / exact_fraction(m.period) for m in messages), Fraction(0)
    )


def exact_response_times(
    messages: Sequence[CanMessage], rate: Fraction, periods: int = HORIZON_PERIODS
) -> list[tuple[Fraction, ...]]:
    """Per message (arbitration order): C, B, t, and R(q) for each q."""
    ordered = arbitration_order(messages)
    tau = 1 / rate
    c = [frame_bits(m.dlc, m.extended) * tau for m in ordered]
    period = [exact_fraction(m.period) for m in ordered]
    jit = [exact_fraction(m.jitter) for m in ordered]
    u = bus_utilisation(ordered, rate)
    if u >= 1:
        raise CanError(
            f"bus utilisation {float(u):.4f} >= 1 with worst-case stuffed frames at "
            f"{float(rate):.6g} bit/s; no delay bound exists"
        )
    out = []
    for m_idx, m in enumerate(ordered):
        cm, tm, jm = c[m_idx], period[m_idx], jit[m_idx]
        hp = range(m_idx)
        b = max(c[m_idx + 1 :], default=Fraction(0))
        horizon = periods * tm

        def busy(t, m_idx=m_idx, b=b):
            return b + sum(
                (math.ceil((t + jit[k]) / period[k]) * c[k] for k in range(m_idx + 1)), Fraction(0)
            )

        t_busy = busy_fixed_point(busy, cm, horizon, periods, f"message {m.name!r}: busy period")
        q_count = math.ceil((t_busy + jm) / tm)
        responses = []
        w_prev = Fraction(0)
        for q in range(q_count):

            def queue(w, q=q, b=b, cm=cm, hp=hp):
                # + tau: a higher-priority frame queued within one bit time
                # of the bus going idle still takes part in the arbitration.
                return b + q * cm + sum(
                    (math.ceil((w + jit[k] + tau) / period[k]) * c[k] for k in hp), Fraction(0)
                )

            # w(q) >= w(q-1) (the fixed point grows with q), so starting from
            # the previous one is safe and saves iterations.
            w = busy_fixed_point(
                queue,
                max(w_prev, b + q * cm),
                horizon,
                periods,
                f"message {m.name!r}: queuing delay",
            )
            w_prev = w
            responses.append(jm + w - q * tm + cm)
        out.append((cm, b, t_busy, *responses))
    return out






@dataclass(frozen=True)
class CanSpec:
    """A validated CAN message set and the roles of the control loop's frames.

    Parameters
    ----------
    messages : tuple of CanMessage
        The set; stored in arbitration order whatever order is given.
    sensor : str
        Name of the sensor→controller message.
    actuator : str
        Name of the controller→actuator message.
    bit_rate : float
        Bus bit rate, bit/s (``R``).
    frame_bits_paper : int
        ``l`` of eq. (12).
    dbc : Path or None
        The DBC file the messages came from, if any (for reports).

    Raises
    ------
    CanError
        ``can.<field>: reason`` for an empty or duplicated set, unknown or
        equal sensor and actuator names, a non-positive rate or frame length,
        or a set without a finite response-time bound (utilisation >= 1, or
        a busy period beyond :data:`HORIZON_PERIODS`).  A message for which
        eq. (12) has no bound is allowed; :func:`delay_bounds` reports None.
    """

    messages: tuple[CanMessage, ...]
    sensor: str
    actuator: str
    bit_rate: float = PAPER_BIT_RATE
    frame_bits_paper: int = PAPER_FRAME_BITS
    dbc: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not is_number(self.bit_rate) or self.bit_rate <= 0:
            raise CanError(
                f"can.bit_rate: must be a positive number of bit/s (got {self.bit_rate!r})"
            )
        if (
            isinstance(self.frame_bits_paper, bool)
            or not isinstance(self.frame_bits_paper, int)
            or self.frame_bits_paper <= 0
        ):
            raise CanError(
                f"can.frame_bits_paper: must be a positive integer (got {self.frame_bits_paper!r})"
            )
        msgs = tuple(self.messages)
        if not msgs:
            raise CanError("can.messages: the message set is empty")
        for m in msgs:
            if not isinstance(m, CanMessage):
                raise CanError(
                    f"can.messages: must hold CanMessage values (got {type(m).__name__})"
                )
        problem = _check_unique(msgs)
        if problem is not None:
            raise CanError(f"can.{problem[0]}: {problem[1]}")
        object.__setattr__(self, "messages", arbitration_order(msgs))
        names = {m.name for m in msgs}
        for role in ROLES:
            name = getattr(self, role)
            if not isinstance(name, str) or name not in names:
                raise CanError(f"can.{role}: {name!r} is not a message of the set")
        if self.sensor == self.actuator:
            raise CanError(f"can.actuator: {self.actuator!r} is also the sensor message")
        # The RTA, which the design uses, must have a bound for every message;
        # checking here means delay_bounds cannot fail on a spec that exists.
        # Eq. (12) is not required to: with its fixed 136-bit frames it loses
        # its bound well before the bus is full, and a missing comparison
        # figure for some low-priority message must not reject a sound set.
        try:
            exact_response_times(self.messages, exact_fraction(self.bit_rate))
        except CanError as exc:
            raise CanError(f"can.messages: {exc}") from None

    @property
    def utilisation(self) -> float:
        """Bus load ``sum C_k / T_k`` with worst-case stuffed frames."""
        return float(bus_utilisation(self.messages, exact_fraction(self.bit_rate)))




















