"""The MISRA deviation record beside the C (MISRA_DEVIATIONS.md), read back into rule, rationale and locations."""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["Deviation", "Location", "read_deviations"]

_HEAD = re.compile(r"^## Rule (\S+) \(([^)]*)\): (.*)$")
_ROW = re.compile(r"^\| (\S+) \| ([^|:]+):(\d+) \| `?([^|`]*)`? \|$")


@dataclass(frozen=True)
class Location:
    rule: str
    file: str
    line: int
    identifier: str


@dataclass(frozen=True)
class Deviation:
    rule: str
    category: str
    title: str
    rationale: str
    safe: str
    locations: tuple[Location, ...]


def read_deviations(text: str) -> list[Deviation]:
    """Every ``## Rule`` section of the record with its rationale, why it is safe and its location table."""
    out, cur = [], None
    for line in text.splitlines():
        m = _HEAD.match(line)
        if m:
            if cur:
                out.append(Deviation(**{**cur, "locations": tuple(cur["locations"])}))
            cur = {"rule": m.group(1), "category": m.group(2), "title": m.group(3), "rationale": "", "safe": "",
                   "locations": []}
            continue
        if cur is None:
            continue
        if line.startswith("**Rationale.**"):
            cur["rationale"] = line.removeprefix("**Rationale.**").strip()
        elif line.startswith("**Why it is safe.**"):
            cur["safe"] = line.removeprefix("**Why it is safe.**").strip()
        elif (m := _ROW.match(line.strip())) and m.group(1) != "rule":
            cur["locations"].append(Location(m.group(1), m.group(2).strip(), int(m.group(3)), m.group(4).strip()))
    if cur:
        out.append(Deviation(**{**cur, "locations": tuple(cur["locations"])}))
    return out
