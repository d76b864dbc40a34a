"""CAN worst-case delay bounds for d_M: the paper's eq. (12) and the Davis et al. (2007) RTA."""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Iterable, Sequence

from codegen.base.can_table import default_can_spec
from codegen.base.config import Config
from codegen.base.canspec import (
    HORIZON_PERIODS,
    PAPER_BIT_RATE,
    PAPER_FRAME_BITS,
    CanError,
    CanMessage,
    CanSpec,
    arbitration_order,
    exact_fraction,
    exact_response_times,
    is_number,
)

__all__ = [
    "config_bounds_text",
    "CanError",
    "CanMessage",
    "CanSpec",
    "ResponseTime",
    "MessageBounds",
    "DelayBounds",
    "PAPER_FRAME_BITS",
    "PAPER_BIT_RATE",
    "HORIZON_PERIODS",
    "paper_bound",
    "paper_bounds",
    "response_times",
    "to_samples",
    "delay_bounds",
    "format_bounds",
]

"""``l`` of eq. (12): maximum frame length in bits including the 6-bit CS time."""

"""``R`` of eq. (12): high-speed CAN bit rate in bit/s."""

"""The RTA gives up when a busy period or queuing delay exceeds this many periods of the message."""









# --- messages --------------------------------------------------------------














# --- eq. (12) --------------------------------------------------------------


def _paper_bound_exact(j: int, cycles: Sequence[Fraction], l: Fraction, rate: Fraction) -> Fraction:
    denominator = rate - sum((l / c for c in cycles[:j]), Fraction(0))
    if denominator <= 0:
        raise CanError(
            f"eq. (12): priority {j}: higher-priority load {float(rate - denominator):.6g} bit/s "
            f"reaches the bit rate {float(rate):.6g} bit/s; no delay bound exists"
        )
    return (j + 2) * l / denominator


def paper_bound(
    j: int,
    cycle_times: Sequence[float],
    frame_length: int | float = PAPER_FRAME_BITS,
    bit_rate: float = PAPER_BIT_RATE,
) -> float:
    """The paper's eq. (12): delay bound of the node with priority ``j``.

    ``d_j <= (j + 2) l / (R - sum_{i=0}^{j-1} l / c_i)``

    Parameters
    ----------
    j : int
        Priority of the node, 0 the highest.
    cycle_times : sequence of float
        ``c_0, c_1, ...``: periods (s) of the messages in priority order;
        only the first ``j`` are used.
    frame_length : int or float
        ``l``, bits per frame (136 in the paper).
    bit_rate : float
        ``R``, bit/s (500e3 in the paper).

    Returns
    -------
    float
        The bound in seconds.

    Raises
    ------
    CanError
        If ``j`` is negative or beyond ``cycle_times``, a value is not
        positive, or the denominator is not positive (the higher-priority
        load fills the bus, so no bound exists).

    Examples
    --------
    >>> round(paper_bound(0, []), 9)   # 2 * 136 / 500e3
    0.000544
    """
    if isinstance(j, bool) or not isinstance(j, int) or j < 0:
        raise CanError(f"eq. (12): j must be a non-negative integer (got {j!r})")
    if len(cycle_times) < j:
        raise CanError(f"eq. (12): priority {j} needs {j} cycle times (got {len(cycle_times)})")
    for name, v in (("frame_length", frame_length), ("bit_rate", bit_rate)):
        if not is_number(v) or v <= 0:
            raise CanError(f"eq. (12): {name} must be positive (got {v!r})")
    for i, c in enumerate(cycle_times[:j]):
        if not is_number(c) or c <= 0:
            raise CanError(f"eq. (12): c_{i} must be a positive number of seconds (got {c!r})")
    cycles = [exact_fraction(c) for c in cycle_times[:j]]
    return float(_paper_bound_exact(j, cycles, exact_fraction(frame_length), exact_fraction(bit_rate)))


def _paper_bounds_exact(
    messages: Sequence[CanMessage], l: Fraction, rate: Fraction, strict: bool = True
) -> tuple[Fraction | None, ...]:
    ordered = arbitration_order(messages)
    cycles = [exact_fraction(m.period) for m in ordered]
    out: list[Fraction | None] = []
    for j, m in enumerate(ordered):
        try:
            out.append(_paper_bound_exact(j, cycles, l, rate))
        except CanError as exc:
            if strict:
                raise CanError(f"{exc} (message {m.name!r})") from None
            out.append(None)
    return tuple(out)


def paper_bounds(
    messages: Iterable[CanMessage],
    frame_length: int | float = PAPER_FRAME_BITS,
    bit_rate: float = PAPER_BIT_RATE,
) -> tuple[float, ...]:
    """Eq. (12) for every message, in arbitration order (highest priority first).

    The priority ``j`` of a message is its index in that order and ``c_i``
    are the periods of the messages before it.  The frame length is the
    paper's fixed ``l``; the messages' own data lengths do not enter.

    Returns
    -------
    tuple of float
        Bounds in seconds, one per message, highest priority first.

    Raises
    ------
    CanError
        If a bound does not exist; the message is named.
    """
    if not is_number(frame_length) or frame_length <= 0:
        raise CanError(f"eq. (12): frame_length must be positive (got {frame_length!r})")
    if not is_number(bit_rate) or bit_rate <= 0:
        raise CanError(f"eq. (12): bit_rate must be positive (got {bit_rate!r})")
    bounds = _paper_bounds_exact(list(messages), exact_fraction(frame_length), exact_fraction(bit_rate))
    return tuple(float(b) for b in bounds)


# --- response-time analysis ------------------------------------------------


@dataclass(frozen=True)
class ResponseTime:
    """RTA result of one message (all times in seconds).

    Attributes
    ----------
    name : str
        Message name.
    transmission : float
        ``C_m``, worst-case transmission time.
    blocking : float
        ``B_m``, the longest lower-priority frame.
    busy_period : float
        ``t_m``, length of the priority-level-m busy period.
    instances : tuple of float
        ``R_m(q)`` for q = 0 .. Q_m - 1.
    response : float
        ``R_m = max_q R_m(q)``.
    worst_instance : int
        The q that attains ``R_m`` (the first if several do).
    deadline : float
        ``D_m``.
    schedulable : bool
        ``R_m <= D_m``, decided exactly.
    """

    name: str
    transmission: float
    blocking: float
    busy_period: float
    instances: tuple[float, ...]
    response: float
    worst_instance: int
    deadline: float
    schedulable: bool








def response_times(
    messages: Iterable[CanMessage],
    bit_rate: float = PAPER_BIT_RATE,
    horizon_periods: int = HORIZON_PERIODS,
) -> tuple[ResponseTime, ...]:
    """Worst-case response times by the revised analysis of Davis et al. (2007).

    For each message m, with ``hp(m)`` the higher-priority messages and
    ``tau = 1 / bit_rate``:

    * ``C_m`` from :func:`frame_bits` (worst-case stuffing);
    * ``B_m = max_{k in lp(m)} C_k`` (0 for the lowest priority): a frame
      already on the bus is not pre-empted.  The bus is assumed error-free
      (no error frames or retransmissions);
    * busy period ``t_m = B_m + sum_{k in hp(m) + m} ceil((t_m + J_k)/T_k) C_k``
      iterated from ``C_m``; ``Q_m = ceil((t_m + J_m)/T_m)`` instances;
    * for q = 0 .. Q_m - 1, ``w_m(q) = B_m + q C_m
      + sum_{k in hp(m)} ceil((w_m(q) + J_k + tau)/T_k) C_k`` and
      ``R_m(q) = J_m + w_m(q) - q T_m + C_m``; ``R_m = max_q R_m(q)``.

    Examining every q (not only q = 0, as Tindell's original analysis did)
    is the correction of Davis et al.: a frame's own previous instance can
    push into the next period, making a later instance the worst.

    Parameters
    ----------
    messages : iterable of CanMessage
        The message set (any order).
    bit_rate : float
        Bus bit rate, bit/s.
    horizon_periods : int
        Give up when a busy period or queuing delay exceeds this many
        periods of the message.

    Returns
    -------
    tuple of ResponseTime
        One per message, highest priority first.

    Raises
    ------
    CanError
        If the total utilisation ``sum C_k / T_k`` is >= 1 (no bound exists),
        or a busy period or queuing delay exceeds ``horizon_periods``
        periods of the message.
    """
    ordered = arbitration_order(messages)
    if not is_number(bit_rate) or bit_rate <= 0:
        raise CanError(f"bit_rate: must be positive (got {bit_rate!r})")
    if (
        isinstance(horizon_periods, bool)
        or not isinstance(horizon_periods, int)
        or horizon_periods < 1
    ):
        raise CanError(f"horizon_periods: must be a positive integer (got {horizon_periods!r})")
    exact = exact_response_times(ordered, exact_fraction(bit_rate), horizon_periods)
    return tuple(_response(m, e) for m, e in zip(ordered, exact))


def _response(m: CanMessage, exact: tuple[Fraction, ...]) -> ResponseTime:
    cm, b, t_busy, *resp = exact
    worst = max(resp)
    return ResponseTime(
        name=m.name,
        transmission=float(cm),
        blocking=float(b),
        busy_period=float(t_busy),
        instances=tuple(float(r) for r in resp),
        response=float(worst),
        worst_instance=resp.index(worst),
        deadline=m.deadline,
        schedulable=worst <= exact_fraction(m.deadline),
    )


def _ceil_samples(delay: Fraction, sample_time: Fraction) -> int:
    return math.ceil(delay / sample_time)


def to_samples(delay: float, T: float) -> int:
    """Delay in whole sample periods: ``ceil(delay / T)``.

    A frame received ``delay`` after its release is first used at the next
    sample instant at or after reception.  Both values are read as the
    decimals they print as, so ``to_samples(0.0175, 0.0025)`` is 7, where
    the float quotient 7.000000000000001 would round up to 8.

    Raises
    ------
    CanError
        If ``delay`` is negative or ``T`` not positive.

    Examples
    --------
    >>> to_samples(0.00138, 1e-3), to_samples(0.001, 1e-3)
    (2, 1)
    """
    if not is_number(T) or T <= 0:
        raise CanError(f"T: must be a positive number of seconds (got {T!r})")
    if not is_number(delay) or delay < 0:
        raise CanError(f"delay: must be a non-negative number of seconds (got {delay!r})")
    return _ceil_samples(exact_fraction(delay), exact_fraction(T))


# --- message sets: DBC files and configuration tables ---------------------














"""The default ``[can]`` table: ten messages, bus load 52 %."""




# --- both analyses side by side -------------------------------------------


@dataclass(frozen=True)
class MessageBounds:
    """Both delay bounds of one message (seconds, and samples of ``T``).

    ``priority`` is eq. (12)'s ``j``; ``role`` is ``"sensor"``,
    ``"actuator"`` or None.  ``paper_s`` and ``paper_samples`` are None when
    eq. (12) has no bound (its denominator is not positive).
    """

    name: str
    can_id: int
    extended: bool
    dlc: int
    period: float
    priority: int
    role: str | None
    paper_s: float | None
    paper_samples: int | None
    rta: ResponseTime
    rta_s: float
    rta_samples: int
    deadline: float
    schedulable: bool


@dataclass(frozen=True)
class DelayBounds:
    """Result of :func:`delay_bounds`.

    ``d_max_paper`` and ``d_max_rta`` are the paper's d_M (samples) implied
    by eq. (12) and by the RTA; ``d_max`` is the one the design uses and
    ``method`` says which (``"rta"``).  ``d_max_paper`` is None when eq. (12)
    has no bound for the sensor or the actuator message.
    """

    T: float
    bit_rate: float
    frame_bits_paper: int
    utilisation: float
    messages: tuple[MessageBounds, ...]
    sensor: str
    actuator: str
    d_max_paper: int | None
    d_max_rta: int
    d_max: int
    method: str
    all_schedulable: bool
    dbc: Path | None = None

    def message(self, name: str) -> MessageBounds:
        """The row of message ``name``.

        Raises
        ------
        KeyError
            If there is no such message.
        """
        for row in self.messages:
            if row.name == name:
                return row
        raise KeyError(name)


def delay_bounds(spec: CanSpec, T: float) -> DelayBounds:
    """Delay bounds of every message by both analyses, and the implied d_M.

    For a message with bound ``d`` seconds the delay in samples is
    ``ceil(d / T)`` (:func:`to_samples`), and

        ``d_M = ceil(d_sc / T) + ceil(d_ca / T)``

    with ``d_sc`` the bound of the sensor message (``spec.sensor``) and
    ``d_ca`` that of the actuator message (``spec.actuator``): each hop is
    rounded up to whole samples on its own, as each is a separate frame
    waiting for its own next sample instant.

    The design uses the RTA's d_M.  Eq. (12) is the paper's formula, kept
    for comparison; it charges every frame the same ``l`` bits and grows
    linearly with the priority index ``j`` whatever the periods, and it has
    no bit-stuffing model, jitter or deadline, and no proof for a real CAN
    controller.  The revised RTA of Davis et al. (2007) is the analysis
    known to be sound for CAN with worst-case bit stuffing (it corrects the
    original analysis, which could be optimistic); it is also usually the
    tighter figure, so the GPC gain tables are not spread over delays that
    cannot occur.

    Parameters
    ----------
    spec : CanSpec
        Message set and roles.
    T : float
        Sample period of the control loop, s.

    Returns
    -------
    DelayBounds

    Raises
    ------
    CanError
        If ``T`` is not positive.  (A valid :class:`CanSpec` always has both
        bounds.)

    Examples
    --------
    >>> r = delay_bounds(default_can_spec(), 1e-3)
    >>> r.method, r.d_max == r.d_max_rta
    ('rta', True)
    """
    if not isinstance(spec, CanSpec):
        raise TypeError(f"spec must be a CanSpec (got {type(spec).__name__})")
    if not is_number(T) or T <= 0:
        raise CanError(f"T: must be a positive number of seconds (got {T!r})")
    t_s = exact_fraction(T)
    rate = exact_fraction(spec.bit_rate)
    paper = _paper_bounds_exact(spec.messages, exact_fraction(spec.frame_bits_paper), rate, strict=False)
    rta_exact = exact_response_times(spec.messages, rate)
    roles = {spec.sensor: "sensor", spec.actuator: "actuator"}
    rows = []
    for j, (m, p, e) in enumerate(zip(spec.messages, paper, rta_exact)):
        r = _response(m, e)
        worst = max(e[3:])
        rows.append(
            MessageBounds(
                name=m.name,
                can_id=m.can_id,
                extended=m.extended,
                dlc=m.dlc,
                period=m.period,
                priority=j,
                role=roles.get(m.name),
                paper_s=None if p is None else float(p),
                paper_samples=None if p is None else _ceil_samples(p, t_s),
                rta=r,
                rta_s=r.response,
                rta_samples=_ceil_samples(worst, t_s),
                deadline=m.deadline,
                schedulable=r.schedulable,
            )
        )
    by_name = {row.name: row for row in rows}
    sc, ca = by_name[spec.sensor], by_name[spec.actuator]
    d_paper = (
        None
        if sc.paper_samples is None or ca.paper_samples is None
        else sc.paper_samples + ca.paper_samples
    )
    d_rta = sc.rta_samples + ca.rta_samples
    return DelayBounds(
        T=float(T),
        bit_rate=spec.bit_rate,
        frame_bits_paper=spec.frame_bits_paper,
        utilisation=spec.utilisation,
        messages=tuple(rows),
        sensor=spec.sensor,
        actuator=spec.actuator,
        d_max_paper=d_paper,
        d_max_rta=d_rta,
        d_max=d_rta,
        method="rta",
        all_schedulable=all(row.schedulable for row in rows),
        dbc=spec.dbc,
    )


def _us(seconds: float) -> str:
    return f"{seconds * 1e6:.1f}"


def format_bounds(result: DelayBounds) -> str:
    """A plain-text table of :func:`delay_bounds` for the command line.

    Times are in microseconds, periods and deadlines in milliseconds, delays
    in samples ``[T]``.  The text ends with a newline.
    """
    head = (
        "j", "message", "id", "dlc", "period/ms", "role",
        "eq12/us", "[T]", "C/us", "B/us", "R/us", "q*", "[T]", "D/ms", "ok",
    )
    body = []
    for row in result.messages:
        ident = f"0x{row.can_id:08X}" if row.extended else f"0x{row.can_id:03X}"
        body.append(
            (
                str(row.priority), row.name, ident, str(row.dlc), f"{row.period * 1e3:g}",
                row.role or "-",
                "none" if row.paper_s is None else _us(row.paper_s),
                "-" if row.paper_samples is None else str(row.paper_samples),
                _us(row.rta.transmission), _us(row.rta.blocking), _us(row.rta_s),
                str(row.rta.worst_instance), str(row.rta_samples),
                f"{row.deadline * 1e3:g}", "yes" if row.schedulable else "NO",
            )
        )
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    left = {1, 5}  # names and roles read better left-aligned

    def line(cells) -> str:
        return "  ".join(
            c.ljust(w) if i in left else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths))
        ).rstrip()

    sc, ca = result.message(result.sensor), result.message(result.actuator)
    source = f" from {result.dbc}" if result.dbc is not None else ""
    lines = [
        f"CAN delay bounds{source}: {result.bit_rate / 1e3:g} kbit/s, T = {result.T * 1e3:g} ms, "
        f"bus load {100 * result.utilisation:.1f} % (worst-case stuffing)",
        f"eq12 = paper eq. (12) with l = {result.frame_bits_paper} bits; "
        "C, B, R = Davis et al. (2007) response-time analysis; q* = worst instance",
        "",
        line(head),
        line(["-" * w for w in widths]),
        *(line(r) for r in body),
        "",
        (
            f"d_M (eq. 12) = {sc.paper_samples} + {ca.paper_samples} = {result.d_max_paper} samples"
            if result.d_max_paper is not None
            else "d_M (eq. 12): no bound (denominator <= 0 for the sensor or actuator message)"
        ),
        f"d_M (RTA)    = {sc.rta_samples} + {ca.rta_samples} = {result.d_max_rta} samples",
        f"design uses d_M = {result.d_max} ({'RTA' if result.method == 'rta' else 'eq. 12'})",
    ]
    if not result.all_schedulable:
        missed = ", ".join(r.name for r in result.messages if not r.schedulable)
        lines.append(f"warning: deadline missed by {missed}")
    return "\n".join(lines) + "\n"


def config_bounds_text(cfg: Config) -> str:
    """What `codegen can-bound` prints for ``cfg``: the message set used, its bounds, and the config's d_max beside them.

    The set is the config's ``[can]`` (parsed with it), else :func:`default_can_spec`.
    """
    if cfg.can is not None:
        spec, origin = cfg.can, f"[can] of {cfg.source}"
    else:
        spec, origin = default_can_spec(), f"the default one ({cfg.source} has no [can] table)"
    bounds = delay_bounds(spec, cfg.T)
    g = cfg.gpc
    same = "equals" if g.d_max == bounds.d_max else "differs from"
    return (f"message set: {origin}\n{format_bounds(bounds)}"
            f"config: gpc.d_max = {g.d_max} (gain table d = {g.d_min}..{g.d_max}) {same} the d_M = {bounds.d_max} "
            f"of the analysis\n")
