"""Rules the generated C's object code must keep, checked on the compiled objects of each target.

Per target (the host compiler, and the Cortex-M4F cross compiler when it is
installed) the variant's two ``.c`` files are compiled alone (``-c``, the
target's flags, ``-fstack-usage``) and read back with the target's binutils:

- **no writable static data**: ``.data`` and ``.bss`` (and their small-data
  and ``.data.*``/``.bss.*`` forms) of the controller's objects are empty,
  so the code is reentrant and holds no state outside the instance struct;
- **no undefined symbols** but :data:`ALLOWED_UNDEFINED` (``memset`` and
  ``memcpy``, which a compiler may emit for struct copies) and the ARM EABI
  run-time helpers ``__aeabi_*`` of the compiler's own library (libgcc: the
  soft-float double arithmetic of a float64 build on a single-precision
  FPU): no libm, no stdio, no heap;
- **the step's stack** (``-fstack-usage`` of ``<prefix>_step``, static) is
  at most :data:`STEP_STACK_LIMIT` bytes.

A violation fails ``codegen verify``; the report names the target, the
section or symbol, and its size.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from .arm import CORTEX_M4_CC, CORTEX_M4_SIZE, CORTEX_M4_TARGET
from .cbuild import OPT_FLAGS, CBuildError, run_tool

__all__ = ["ALLOWED_UNDEFINED", "STEP_STACK_LIMIT", "TARGETS", "ObjectTarget", "ObjectReport", "check_objects"]

ALLOWED_UNDEFINED = frozenset({"memset", "memcpy"})
STEP_STACK_LIMIT = 256  # bytes; the shipped variants use 0-64 (README)
_RUNTIME_HELPER = re.compile(r"__aeabi_[a-z0-9]+\Z")
_WRITABLE = re.compile(r"^\.(s?data|s?bss|tbss|tdata)(\..*)?$")


@dataclass(frozen=True)
class ObjectTarget:
    """A compiler and its binutils, with the flags the objects are built with."""

    name: str
    cc: str
    nm: str
    size: str
    flags: tuple[str, ...]


TARGETS = {
    "host": ObjectTarget("host", "cc", "nm", "size", OPT_FLAGS),
    "cortex-m4f": ObjectTarget("cortex-m4f", CORTEX_M4_CC, "arm-none-eabi-nm", CORTEX_M4_SIZE, CORTEX_M4_TARGET),
}


@dataclass(frozen=True)
class ObjectReport:
    """What one target's objects hold, and the rules they break (empty: none)."""

    target: str
    writable: dict[str, int]          # section -> bytes (only non-empty writable sections)
    undefined: tuple[str, ...]
    step_stack: int | None
    violations: tuple[str, ...] = field(default=())

    @property
    def ok(self) -> bool:
        return not self.violations


def _sections(size_tool: str, obj: Path) -> dict[str, int]:
    out = run_tool([size_tool, "-A", str(obj)], f"reading the sections of {obj.name}").stdout
    sections = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sections[parts[0]] = sections.get(parts[0], 0) + int(parts[1])
    return sections


def _symbols(nm_tool: str, obj: Path, flag: str) -> set[str]:
    out = run_tool([nm_tool, flag, str(obj)], f"listing the symbols of {obj.name}").stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


def _step_stack(su: Path, prefix: str) -> int | None:
    if not su.is_file():
        return None
    for line in su.read_text().splitlines():
        parts = line.split("\t")
        if len(parts) >= 2 and parts[0].endswith(f":{prefix}_step"):
            return int(parts[1])
    return None


def check_objects(c_dir: Path | str, prefix: str, target: str = "host") -> ObjectReport:
    """Compile ``<prefix>.c`` and ``<prefix>_tables.c`` for ``target`` and check the rules (module docstring).

    Raises
    ------
    verify.cbuild.CBuildError
        When a tool is missing or a compile fails.
    """
    t = TARGETS[target]
    for tool in (t.cc, t.nm, t.size):
        if shutil.which(tool) is None:
            raise CBuildError(f"{tool} is not installed (needed for the {target} object rules)")
    c_dir = Path(c_dir)
    writable: dict[str, int] = {}
    undefined: set[str] = set()
    defined: set[str] = set()
    stack = None
    with tempfile.TemporaryDirectory(prefix="gpc-objects-") as tmp:
        work = Path(tmp)
        for name in (f"{prefix}.c", f"{prefix}_tables.c"):
            stem = hashlib.sha256(name.encode()).hexdigest()[:8]
            obj = work / f"{stem}.o"
            run_tool([t.cc, *t.flags, "-fstack-usage", "-I", str(c_dir), "-c", str(c_dir / name), "-o", str(obj)],
                     f"compiling {name} for the {target} object rules")
            for sec, n in _sections(t.size, obj).items():
                if _WRITABLE.match(sec) and n > 0:
                    writable[f"{name}:{sec}"] = n
            undefined |= _symbols(t.nm, obj, "-u")
            defined |= _symbols(t.nm, obj, "--defined-only")
            if name == f"{prefix}.c":
                stack = _step_stack(obj.with_suffix(".su"), prefix)
    undefined -= defined  # the two objects link with each other (the table)
    violations = [f"{target}: writable static data {sec} of {n} bytes (the C must keep all state in the instance)"
                  for sec, n in sorted(writable.items())]
    extra = sorted(n for n in undefined - ALLOWED_UNDEFINED if not _RUNTIME_HELPER.match(n))
    if extra:
        violations.append(f"{target}: undefined symbols {', '.join(extra)} (allowed: "
                          f"{', '.join(sorted(ALLOWED_UNDEFINED))} and the __aeabi_* run-time helpers)")
    if stack is None:
        violations.append(f"{target}: no stack usage reported for {prefix}_step")
    elif stack > STEP_STACK_LIMIT:
        violations.append(f"{target}: {prefix}_step uses {stack} bytes of stack (limit {STEP_STACK_LIMIT})")
    return ObjectReport(target=target, writable=writable, undefined=tuple(sorted(undefined)), step_stack=stack,
                        violations=tuple(violations))
