"""The code interface of a variant: its functions and types from the header, their sizes and member offsets as the host compiler lays them out."""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from verify.binding.cbuild import build_module

__all__ = ["Function", "Member", "Struct", "Interface", "read_interface"]

_PROTO = re.compile(r"^(?!typedef)([A-Za-z_][\w \*]*?)\b(\w+)\((.*)\);\s*$")
_BRIEF = re.compile(r"@brief\s+(.*)")
_MEMBER = re.compile(r"^\s+([\w ]+?)\s+(\w+)(\[(\w+)\])?;\s*/\*\*<\s*(.*?)\s*\*/")
_STRUCT_END = re.compile(r"^\}\s*(\w+);")


@dataclass(frozen=True)
class Function:
    name: str
    signature: str
    brief: str
    file: str
    line: int


@dataclass(frozen=True)
class Member:
    name: str
    ctype: str
    count: str
    doc: str
    offset: int
    size: int


@dataclass(frozen=True)
class Struct:
    name: str
    file: str
    line: int
    size: int
    align: int
    members: tuple[Member, ...]


@dataclass(frozen=True)
class Interface:
    functions: tuple[Function, ...]
    structs: tuple[Struct, ...]
    compiler: str


def _briefs(lines: list[str], upto: int) -> str:
    # The doc comment right above a declaration: its @brief (continued over indented ' *' lines).
    i = upto - 1
    while i >= 0 and not lines[i].lstrip().startswith("/**"):
        if not lines[i].lstrip().startswith(("*", "/**")):
            return ""
        i -= 1
    text = []
    for ln in lines[max(i, 0):upto]:
        m = _BRIEF.search(ln)
        if m:
            text = [m.group(1)]
        elif text and ln.lstrip().startswith("*") and not ln.lstrip().startswith(("* @", "*/")) and ln.strip() != "*":
            text.append(ln.lstrip(" *"))
        elif text:
            break
    return " ".join(text).strip()


def read_interface(c_dir: Path | str, header_names: tuple[str, ...], prefix: str) -> Interface:
    """Functions and structs of the headers with their host layout (compiled by cffi with the host compiler)."""
    funcs, structs = [], []
    with tempfile.TemporaryDirectory() as tmp:
        ffi = build_module(c_dir, prefixes=[prefix], build_root=tmp).ffi
        for header in header_names:
            lines = (Path(c_dir) / header).read_text(encoding="utf-8").splitlines()
            members, start = [], None
            for n, ln in enumerate(lines):
                m = _PROTO.match(ln)
                if m and m.group(2).startswith(prefix):
                    funcs.append(Function(m.group(2), ln.strip().rstrip(";"), _briefs(lines, n), header, n + 1))
                if ln.startswith("typedef struct"):
                    members, start = [], n + 1
                    continue
                m = _MEMBER.match(ln)
                if start is not None and m:
                    members.append((m.group(2), m.group(1), m.group(4) or "", m.group(5)))
                    continue
                m = _STRUCT_END.match(ln)
                if start is not None and m:
                    name, start = m.group(1), None
                    try:
                        fields = dict(ffi.typeof(name).fields)
                    except ffi.error:
                        continue  # not part of the binding's cdef (the table's types: its size is stated apart)
                    mem = tuple(Member(nm, ct, cnt, doc, ffi.offsetof(name, nm), ffi.sizeof(fields[nm].type))
                                for nm, ct, cnt, doc in members)
                    structs.append(Struct(name, header, n + 1 - len(members) - 1, ffi.sizeof(name), ffi.alignof(name),
                                          mem))
    return Interface(tuple(funcs), tuple(structs), "the host C compiler through cffi (the verifier's build flags)")
