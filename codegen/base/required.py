"""The tables and fields a config must state: those that define the design; experiment settings default."""

from __future__ import annotations

from typing import Any

__all__ = ["REQUIRED", "missing_required"]

# Table -> fields that must be given. [plant] may be empty (Table 1 is then the plant) but must be
# there, so a config always says which plant it was written for.
REQUIRED: dict[str, tuple[str, ...]] = {
    "sampling": ("T",),
    "plant": (),
    "model": ("A", "B"),
    "gpc": ("d_min", "d_max"),
    "actuator": ("u_min", "u_max"),
    "codegen": ("method", "numeric_type"),
}


def missing_required(data: Any) -> str | None:
    """``FIELD: reason`` for the first required table or field absent, or None."""
    if not isinstance(data, dict) or not data:
        return f"document: empty; a config needs the tables {', '.join('[' + t + ']' for t in REQUIRED)}"
    for table, fields in REQUIRED.items():
        if table not in data:
            return f"{table}: missing table [{table}] (required)"
        body = data[table]
        if not isinstance(body, dict):
            return f"{table}: must be a table"
        for key in fields:
            if key not in body:
                return f"{table}.{key}: missing (required)"
    return None
