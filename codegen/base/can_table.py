"""The `[can]` table of a config: its keys, the messages it lists or takes from a DBC file, the loop's roles."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Any

from codegen.base.canspec import (
    PAPER_BIT_RATE,
    PAPER_FRAME_BITS,
    ROLES,
    CanError,
    CanMessage,
    CanSpec,
    arbitration_order,
    is_number,
    message_problem,
)

__all__ = ["DEFAULT_CAN_TABLE", "default_can_spec", "load_dbc", "parse_can_table"]


class _Records:
    """A logging handler that keeps the messages of warnings and errors."""

    level = 30  # logging.WARNING

    def __init__(self):
        self.messages: list[str] = []

    def handle(self, record) -> None:
        if record.levelno >= self.level:
            self.messages.append(" ".join(record.getMessage().split()))


def load_dbc(path: str | Path) -> tuple[CanMessage, ...]:
    """Read a message set from a DBC file with cantools.

    ``frame_id`` gives the identifier, ``length`` the data bytes and the
    ``GenMsgCycleTime`` attribute (ms) the period.  Jitter is 0 and the
    deadline the period; DBC has no standard attribute for either.

    Parameters
    ----------
    path : str or Path
        The DBC file.

    Returns
    -------
    tuple of CanMessage
        In arbitration order.

    Raises
    ------
    CanError
        If the file cannot be read or parsed, holds no messages, or a message
        has no positive cycle time, is a CAN FD frame or has more than 8
        bytes.  The message names the file and, where one is at fault, the
        message.
    """
    from codegen.base.inputs import InputError, read_text_strict
    from codegen.base.limits import limit

    path = Path(path)
    try:
        # UTF-8, strictly (cantools would guess cp1252): a DBC with other bytes is re-saved as UTF-8.
        text = read_text_strict(path, limit("DBC file"))
    except InputError as exc:
        raise CanError(str(exc)) from None
    db = _parse_dbc(path, text)
    if not db.messages:
        raise CanError(f"{path}: holds no messages")
    if len(db.messages) > limit("CAN messages"):
        raise CanError(f"{path}: {len(db.messages)} messages is over the limit of {limit('CAN messages')} "
                       f"(README, Limits)")
    return arbitration_order([_dbc_message(path, msg) for msg in db.messages])


def _parse_dbc(path: Path, text: str):
    """The cantools database of ``text``; any failure, or a warning of its parser, is a one-line CanError."""
    import cantools  # deferred: only DBC users pay for the import
    import logging

    logger = logging.getLogger("cantools")
    heard = _Records()
    logger.addHandler(heard)
    propagate, logger.propagate = logger.propagate, False  # its warnings become our error, not stderr lines
    try:
        db = cantools.database.load_string(text, database_format="dbc")
    except RecursionError:
        raise CanError(f"{path}: not a valid DBC file: nested too deeply") from None
    except Exception as exc:  # noqa: BLE001 - a third-party parser on untrusted input: any failure is bad input
        # cantools' messages can span lines; a CLI error is one line.
        detail = " ".join(str(exc).split())[:300] or type(exc).__name__
        raise CanError(f"{path}: not a valid DBC file: {detail}") from None
    finally:
        logger.removeHandler(heard)
        logger.propagate = propagate
    if heard.messages:
        # e.g. two messages with one identifier: cantools keeps the last and warns.
        raise CanError(f"{path}: not a valid DBC file: {heard.messages[0]}")
    return db


def _dbc_message(path: Path, msg) -> CanMessage:
    """One cantools message as a CanMessage: periodic, classic CAN, within the frame rules."""
    if getattr(msg, "is_fd", False):
        raise CanError(
            f"{path}: message {msg.name!r}: CAN FD frames are not covered by the analysis"
        )
    if msg.cycle_time is None or msg.cycle_time <= 0:
        raise CanError(
            f"{path}: message {msg.name!r}: no cycle time (GenMsgCycleTime); "
            "the analysis needs every message to be periodic"
        )
    # DBC cycle times are in ms; divide exactly so 1 ms is exactly 0.001.
    period = float(Fraction(msg.cycle_time) / 1000)
    problem = message_problem(
        msg.name, msg.frame_id, msg.length, period, 0.0, None, bool(msg.is_extended_frame)
    )
    if problem is not None:
        raise CanError(f"{path}: message {msg.name!r}: {problem[0]}: {problem[1]}")
    return CanMessage(msg.name, msg.frame_id, msg.length, period, extended=bool(msg.is_extended_frame))


_TABLE_KEYS = ("bit_rate", "frame_bits_paper", "dbc", "messages", "sensor", "actuator")


_MESSAGE_KEYS = ("name", "id", "dlc", "period", "jitter", "deadline", "extended", "role")


def _parse_message(entry: Any, where: str, prefix: str) -> tuple[CanMessage, str | None]:
    if not isinstance(entry, dict):
        raise CanError(f"{where}: {prefix}: must be a table (got {entry!r})")
    for key in entry:
        if key not in _MESSAGE_KEYS:
            raise CanError(
                f"{where}: {prefix}.{key}: unknown key "
                f"(expected one of: {', '.join(_MESSAGE_KEYS)})"
            )
    for key in ("name", "id", "dlc", "period"):
        if key not in entry:
            raise CanError(f"{where}: {prefix}.{key}: missing")
    role = entry.get("role")
    if role is not None and role not in ROLES:
        raise CanError(f"{where}: {prefix}.role: must be \"sensor\" or \"actuator\" (got {role!r})")
    values = (
        entry["name"],
        entry["id"],
        entry["dlc"],
        entry["period"],
        entry.get("jitter", 0.0),
        entry.get("deadline"),
        entry.get("extended", False),
    )
    problem = message_problem(*values)
    if problem is not None:
        raise CanError(f"{where}: {prefix}.{problem[0]}: {problem[1]}")
    return CanMessage(*values), role


def parse_can_table(table: dict, where: str, base_dir: str | Path | None = None) -> CanSpec:
    """Validate a ``[can]`` configuration table and return a :class:`CanSpec`.

    Keys: ``bit_rate`` (bit/s, default 500e3), ``frame_bits_paper`` (``l``
    of eq. (12), default 136), ``dbc`` (optional path to a DBC file, relative
    to ``base_dir``), ``messages`` (list of tables with ``name``, ``id``,
    ``dlc``, ``period`` [s], optional ``jitter`` [s, default 0],
    ``deadline`` [s, default the period], ``extended`` [default false] and
    ``role`` = ``"sensor"`` | ``"actuator"``), ``sensor`` and ``actuator``
    (message names).  Messages from the DBC file and from ``messages`` are
    combined; names and identifiers must stay unique.  A role may be given
    by ``sensor``/``actuator`` or by ``role`` on a message, and both ways
    must agree.

    Parameters
    ----------
    table : dict
        The parsed ``[can]`` table.
    where : str
        Prefix of every error message (usually the configuration file name).
    base_dir : str or Path or None
        Folder that a relative ``dbc`` path is taken from (the configuration
        file's folder); None means the current directory.

    Returns
    -------
    CanSpec

    Raises
    ------
    CanError
        ``"{where}: can.<field>: reason"`` for an unknown key, a wrong type, a
        bad value (negative period, dlc above 8, ...), duplicate names or
        identifiers, a DBC file that cannot be read or parsed, a missing or
        unknown sensor/actuator name, or a utilisation >= 1.

    Examples
    --------
    >>> spec = parse_can_table({"messages": [
    ...     {"name": "S", "id": 0x10, "dlc": 2, "period": 1e-3, "role": "sensor"},
    ...     {"name": "A", "id": 0x20, "dlc": 2, "period": 1e-3, "role": "actuator"}]}, "x.toml")
    >>> spec.sensor, spec.actuator
    ('S', 'A')
    """
    if not isinstance(table, dict):
        raise CanError(f"{where}: can: must be a table (got {table!r})")
    for key in table:
        if key not in _TABLE_KEYS:
            raise CanError(
                f"{where}: can.{key}: unknown key (expected one of: {', '.join(_TABLE_KEYS)})"
            )
    bit_rate, l_bits = _bus_settings(table, where)
    dbc_path, messages = _dbc_messages(table, where, base_dir)
    roles = _add_table_messages(table, where, messages)
    chosen = {role: _role_message(table, where, role, roles[role]) for role in ROLES}
    try:
        return CanSpec(
            messages=tuple(messages),
            sensor=chosen["sensor"],
            actuator=chosen["actuator"],
            bit_rate=float(bit_rate),
            frame_bits_paper=l_bits,
            dbc=dbc_path,
        )
    except CanError as exc:
        raise CanError(f"{where}: {exc}") from None


def _bus_settings(table: dict, where: str) -> tuple[Any, int]:
    """(bit_rate, frame_bits_paper) of the table, checked."""
    bit_rate = table.get("bit_rate", PAPER_BIT_RATE)
    if not is_number(bit_rate) or bit_rate <= 0:
        raise CanError(
            f"{where}: can.bit_rate: must be a positive number of bit/s (got {bit_rate!r})"
        )
    l_bits = table.get("frame_bits_paper", PAPER_FRAME_BITS)
    if isinstance(l_bits, bool) or not isinstance(l_bits, int) or l_bits <= 0:
        raise CanError(
            f"{where}: can.frame_bits_paper: must be a positive integer (got {l_bits!r})"
        )
    return bit_rate, l_bits


def _dbc_messages(table: dict, where: str, base_dir: str | Path | None) -> tuple[Path | None, list[CanMessage]]:
    """(the DBC path or None, its messages) of ``can.dbc``, relative to ``base_dir``."""
    if "dbc" not in table:
        return None, []
    dbc = table["dbc"]
    if not isinstance(dbc, str) or not dbc:
        raise CanError(f"{where}: can.dbc: must be a file path string (got {dbc!r})")
    dbc_path = Path(dbc)
    if not dbc_path.is_absolute() and base_dir is not None:
        dbc_path = Path(base_dir) / dbc_path
    try:
        return dbc_path, list(load_dbc(dbc_path))
    except CanError as exc:
        raise CanError(f"{where}: can.dbc: {exc}") from None


def _add_table_messages(table: dict, where: str, messages: list[CanMessage]) -> dict[str, list[str]]:
    """Append ``can.messages`` to ``messages`` (names and identifiers unique); the names given each role."""
    roles: dict[str, list[str]] = {r: [] for r in ROLES}
    entries = table.get("messages", [])
    if not isinstance(entries, list):
        raise CanError(f"{where}: can.messages: must be a list of tables (got {entries!r})")
    names = {m.name: "the dbc file" for m in messages}
    ids = {(m.can_id, m.extended): m.name for m in messages}
    for i, entry in enumerate(entries):
        prefix = f"can.messages[{i}]"
        msg, role = _parse_message(entry, where, prefix)
        if msg.name in names:
            raise CanError(
                f"{where}: {prefix}.name: {msg.name!r} is already defined by {names[msg.name]}"
            )
        other = ids.get((msg.can_id, msg.extended))
        if other is not None:
            raise CanError(f"{where}: {prefix}.id: {msg.can_id:#x} is already used by {other!r}")
        names[msg.name] = prefix
        ids[(msg.can_id, msg.extended)] = msg.name
        messages.append(msg)
        if role is not None:
            roles[role].append(msg.name)
    if not messages:
        raise CanError(f"{where}: can.messages: no messages (give messages or a dbc file)")
    return roles


def _role_message(table: dict, where: str, role: str, tagged_names: list[str]) -> str:
    """The message of ``role``: named by ``can.<role>`` or tagged ``role = ...`` on one message, both agreeing."""
    named = table.get(role)
    if named is not None and not isinstance(named, str):
        raise CanError(f"{where}: can.{role}: must be a message name (got {named!r})")
    if len(tagged_names) > 1:
        first, second = tagged_names[:2]
        raise CanError(
            f"{where}: can.messages: role {role!r} given to {first!r} and {second!r}"
        )
    tagged = tagged_names[0] if tagged_names else None
    if named is not None and tagged is not None and named != tagged:
        raise CanError(
            f"{where}: can.{role}: {named!r} disagrees with role = {role!r} on {tagged!r}"
        )
    chosen = named if named is not None else tagged
    if chosen is None:
        raise CanError(
            f"{where}: can.{role}: missing (name the message, or set role = \"{role}\" on one)"
        )
    return chosen


def default_can_spec() -> CanSpec:
    """The :data:`DEFAULT_CAN_TABLE` message set as a :class:`CanSpec`."""
    return parse_can_table(DEFAULT_CAN_TABLE, "<default can table>")


# A plausible 500 kbit/s powertrain bus of a dual-clutch car, chosen before
# any bound was computed (not tuned to reproduce the paper's 12 T):
# engine and brake messages outrank the clutch loop, which runs at 1 ms with
# 4-byte frames (a 16-bit signal, alive counter and CRC); the rest is the
# usual 10-100 ms status, diagnostic and network-management traffic.
DEFAULT_CAN_TABLE: dict[str, Any] = {
    "bit_rate": 500e3,
    "frame_bits_paper": 136,
    "messages": [
        {"name": "EMS_SPEED_TORQUE", "id": 0x080, "dlc": 8, "period": 0.005},
        {"name": "ESP_WHEEL_SPEEDS", "id": 0x0A0, "dlc": 8, "period": 0.010},
        {"name": "CLUTCH_SENSOR", "id": 0x100, "dlc": 4, "period": 0.001, "role": "sensor"},
        {"name": "CLUTCH_VALVE_CMD", "id": 0x110, "dlc": 4, "period": 0.001, "role": "actuator"},
        {"name": "TCU_TORQUE_REQ", "id": 0x120, "dlc": 8, "period": 0.010},
        {"name": "TCU_STATUS", "id": 0x1A0, "dlc": 8, "period": 0.020},
        {"name": "ESP_STATUS", "id": 0x200, "dlc": 8, "period": 0.020},
        {"name": "EMS_TEMPERATURES", "id": 0x2C0, "dlc": 8, "period": 0.100},
        {"name": "TCU_DIAG", "id": 0x3E0, "dlc": 8, "period": 0.100},
        {"name": "NM_TCU", "id": 0x500, "dlc": 8, "period": 0.100},
    ],
}
