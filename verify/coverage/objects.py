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
  FPU) and its ``__gnu_thumb1_case_*`` (the table jump of a ``switch`` on
  Thumb-1 cores, which have no ``tbb``): no libm, no stdio, no heap;
- **the step's stack** (``-fstack-usage`` of ``<prefix>_step``, static) is
  at most :data:`STEP_STACK_LIMIT` bytes;
- **fixed point is integer code** (a variant whose ``<prefix>_real_t`` is an
  integer type): no floating-point run-time helper is referenced
  (:data:`FLOAT_HELPER`: ``__aeabi_f*``, ``__aeabi_d*``, the conversions
  ``__aeabi_*2f``/``*2d``, the ``__aeabi_cfcmp*``/``cdcmp*`` comparisons and
  libgcc's generic ``__addsf3``, ``__floatsidf``, ``__fixdfdi``, ...; the
  integer helpers such as ``__aeabi_lmul``, ``__aeabi_uidiv`` and
  ``__aeabi_uldivmod`` are fine), and the disassembly holds no FPU
  instruction (ARM: any VFP ``v*`` instruction, the Cortex-M having no NEON;
  x86-64: x87 and the SSE/AVX floating-point arithmetic, comparisons and
  conversions, not the integer or bitwise moves a compiler uses for struct
  copies; AArch64: the ``f*`` and ``[su]cvtf`` instructions).

The numeric type is read from the header (:func:`verify.targets.arm.header_value_type`)
unless given. :data:`TARGETS` also holds ``cortex-m0plus`` (soft float, the
core of the issue's "no float helper linked" check) for the callers that ask
for it.

A violation fails ``codegen verify``; the report names the target, the
section or symbol (or the instruction and the function it is in), and its size.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from verify.targets.arm import header_real_type
from verify.targets.cortex_m4 import CORTEX_M4_CC, CORTEX_M4_SIZE, CORTEX_M4_TARGET
from verify.binding.cbuild import OPT_FLAGS, CBuildError, run_tool

__all__ = ["ALLOWED_UNDEFINED", "FLOAT_HELPER", "FPU_INSTRUCTION", "STEP_STACK_LIMIT", "TARGETS", "ObjectTarget",
           "ObjectReport", "check_objects"]

ALLOWED_UNDEFINED = frozenset({"memset", "memcpy"})
STEP_STACK_LIMIT = 256  # bytes; the shipped variants use 0-64 (README)
_RUNTIME_HELPER = re.compile(r"(__aeabi_[a-z0-9]+|__gnu_thumb1_case_[a-z0-9]+)\Z")
_WRITABLE = re.compile(r"^\.(s?data|s?bss|tbss|tdata)(\..*)?$")

# A floating-point run-time helper (matched against the whole symbol name).
FLOAT_HELPER = re.compile(r"""
    __aeabi_[fd][a-z0-9]*            # __aeabi_fadd, __aeabi_dmul, __aeabi_f2iz, __aeabi_d2lz, __aeabi_fcmplt, ...
  | __aeabi_[a-z0-9]+2[fd]           # __aeabi_i2f, __aeabi_ui2d, __aeabi_l2f, __aeabi_ul2d
  | __aeabi_c[fd]r?cmp[a-z0-9]*      # __aeabi_cfcmple, __aeabi_cdrcmple
  | __aeabi_h2f[a-z0-9]* | __aeabi_f2h[a-z0-9]* | __gnu_[fh]2[fh][a-z0-9_]*   # half precision
  # libgcc's generic names: __addsf3, __floatsidf, __fixsfsi, __extendsfdf2, __eqdf2 (never __muldi3, __udivsi3)
  | __[a-z]*?(?:sf|df|tf|xf|hf|bf)(?:[0-9]|[sdt]i|[sdtxhb]f)?
""", re.X)

# FPU instructions by objdump file format (matched against each mnemonic, prefixes included).
FPU_INSTRUCTION = {
    # VFP: every v* instruction on a core without NEON (Cortex-M4F/M7: vadd.f32, vmov, vldr, vpush, vcvt, vmrs ...)
    "elf32-littlearm": re.compile(r"v[a-z0-9]+(?:\.[a-z0-9.]+)?"),
    # x87 (f*), and the SSE/AVX floating-point arithmetic, comparisons and conversions; not the moves
    # and bitwise operations (movups, movq, pxor, xorps) a compiler uses for integer data
    "elf64-x86-64": re.compile(r"""
        f(?!s\Z)[a-z0-9]*
      | v?(?:add|sub|mul|div|sqrt|max|min|rcp|rsqrt|round|cmp[a-z]*|hadd|hsub|addsub|dp)(?:ss|sd|ps|pd)
      | v?u?comis[sd] | v?cvt[a-z0-9]* | vf[n]?m(?:add|sub)[a-z0-9]*
    """, re.X),
    "elf64-littleaarch64": re.compile(r"f[a-z0-9]+|[su]cvtf"),
}
_OBJDUMP_FORMAT = re.compile(r"file format (\S+)")
_OBJDUMP_FUNC = re.compile(r"^[0-9a-f]+ <([^>]+)>:\s*$")
_OBJDUMP_INSN = re.compile(r"^\s*([0-9a-f]+):\t(.+)$")  # objdump -d --no-show-raw-insn
_MNEMONIC = re.compile(r"[a-z][a-z0-9.]*\Z")


@dataclass(frozen=True)
class ObjectTarget:
    """A compiler and its binutils, with the flags the objects are built with."""

    name: str
    cc: str
    nm: str
    size: str
    flags: tuple[str, ...]
    objdump: str = "objdump"


CORTEX_M0PLUS_TARGET = ("-mcpu=cortex-m0plus", "-mthumb", "-mfloat-abi=soft", "-Os", "-std=c99", "-ffp-contract=off")

TARGETS = {
    "host": ObjectTarget("host", "cc", "nm", "size", OPT_FLAGS, "objdump"),
    "cortex-m4f": ObjectTarget("cortex-m4f", CORTEX_M4_CC, "arm-none-eabi-nm", CORTEX_M4_SIZE, CORTEX_M4_TARGET,
                               "arm-none-eabi-objdump"),
    "cortex-m0plus": ObjectTarget("cortex-m0plus", CORTEX_M4_CC, "arm-none-eabi-nm", CORTEX_M4_SIZE,
                                  CORTEX_M0PLUS_TARGET, "arm-none-eabi-objdump"),
}


@dataclass(frozen=True)
class ObjectReport:
    """What one target's objects hold, and the rules they break (empty: none)."""

    target: str
    writable: dict[str, int]          # section -> bytes (only non-empty writable sections)
    undefined: tuple[str, ...]
    step_stack: int | None
    violations: tuple[str, ...] = field(default=())
    numeric_type: str = ""
    float_helpers: tuple[str, ...] = ()       # fixed point: floating-point helpers referenced (a violation)
    fpu_instructions: tuple[str, ...] = ()    # fixed point: "mnemonic (file: function)" found (a violation)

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


def _fpu_instructions(objdump: str, obj: Path, name: str) -> list[str]:
    """``"mnemonic (name: function)"`` for each FPU instruction of ``obj`` (module docstring), once per pair.

    Raises
    ------
    verify.binding.cbuild.CBuildError
        When objdump fails or reports a file format this module has no FPU pattern for.
    """
    out = run_tool([objdump, "-d", "--no-show-raw-insn", str(obj)], f"disassembling {name}").stdout
    m = _OBJDUMP_FORMAT.search(out)
    pattern = FPU_INSTRUCTION.get(m.group(1) if m else "")
    if pattern is None:
        raise CBuildError(f"{name}: no FPU instruction pattern for objdump's file format "
                          f"{m.group(1) if m else '(none)'} (known: {', '.join(FPU_INSTRUCTION)})")
    found: list[str] = []
    func = "?"
    for line in out.splitlines():
        fm = _OBJDUMP_FUNC.match(line)
        if fm:
            func = fm.group(1)
            continue
        im = _OBJDUMP_INSN.match(line)
        if not im:
            continue
        for tok in im.group(2).split():
            if not _MNEMONIC.match(tok):
                break  # the operands start
            if pattern.fullmatch(tok):
                item = f"{tok} ({name}: {func})"
                if item not in found:
                    found.append(item)
    return found


def check_objects(c_dir: Path | str, prefix: str, target: str = "host", numeric_type: str | None = None
                  ) -> ObjectReport:
    """Compile ``<prefix>.c`` and ``<prefix>_tables.c`` for ``target`` and check the rules (module docstring).

    Parameters
    ----------
    c_dir : path
        Folder of the generated C.
    prefix : str
        Its prefix.
    target : str
        A key of :data:`TARGETS`.
    numeric_type : {"float32", "float64", "fixed"}, optional
        Default: the header's. ``"fixed"`` adds the integer-code rules.

    Raises
    ------
    verify.binding.cbuild.CBuildError
        When a tool is missing or a compile fails.
    """
    t = TARGETS[target]
    c_dir = Path(c_dir)
    if numeric_type is None:
        try:
            numeric_type = header_real_type(c_dir, prefix)
        except (OSError, ValueError) as exc:
            raise CBuildError(f"cannot tell the numeric type of {prefix}: {exc}") from None
    fixed = numeric_type == "fixed"
    for tool in (t.cc, t.nm, t.size, *((t.objdump,) if fixed else ())):
        if shutil.which(tool) is None:
            raise CBuildError(f"{tool} is not installed (needed for the {target} object rules)")
    writable: dict[str, int] = {}
    undefined: set[str] = set()
    defined: set[str] = set()
    fpu: list[str] = []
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
            if fixed:
                fpu += _fpu_instructions(t.objdump, obj, name)
    undefined -= defined  # the two objects link with each other (the table)
    violations = [f"{target}: writable static data {sec} of {n} bytes (the C must keep all state in the instance)"
                  for sec, n in sorted(writable.items())]
    extra = sorted(n for n in undefined - ALLOWED_UNDEFINED if not _RUNTIME_HELPER.match(n))
    if extra:
        violations.append(f"{target}: undefined symbols {', '.join(extra)} (allowed: "
                          f"{', '.join(sorted(ALLOWED_UNDEFINED))}, the __aeabi_* run-time helpers and "
                          f"__gnu_thumb1_case_*)")
    if stack is None:
        violations.append(f"{target}: no stack usage reported for {prefix}_step")
    elif stack > STEP_STACK_LIMIT:
        violations.append(f"{target}: {prefix}_step uses {stack} bytes of stack (limit {STEP_STACK_LIMIT})")
    helpers = sorted(n for n in undefined if FLOAT_HELPER.fullmatch(n)) if fixed else []
    if helpers:
        violations.append(f"{target}: fixed point, yet floating-point helper(s) {', '.join(helpers)} referenced "
                          "(the fixed-point C must be integer code)")
    if fpu:
        shown = ", ".join(fpu[:6]) + (f" and {len(fpu) - 6} more" if len(fpu) > 6 else "")
        violations.append(f"{target}: fixed point, yet FPU instruction(s) {shown}")
    return ObjectReport(target=target, writable=writable, undefined=tuple(sorted(undefined)), step_stack=stack,
                        violations=tuple(violations), numeric_type=numeric_type, float_helpers=tuple(helpers),
                        fpu_instructions=tuple(fpu))
