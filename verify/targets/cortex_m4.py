"""Sizes and stack use of the generated C built for a Cortex-M4F (``arm-none-eabi-gcc``, ``size``, ``.su`` and ``.ci`` files)."""

from __future__ import annotations

import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from verify.binding.cbuild import STRICT_FLAGS, run_tool
from verify.targets.arm import check_generated_c, find_tool, tool_id
from verify.targets.runner_io import RunnerError

__all__ = [
    "CALLGRAPH_EDGE",
    "CORTEX_M4_CC",
    "CORTEX_M4_FLAGS",
    "CORTEX_M4_SIZE",
    "CORTEX_M4_TARGET",
    "STACK_USAGE_LINE",
    "CortexM4Report",
    "SectionSizes",
    "StepFigures",
    "cortex_m4_report",
    "parse_size_sections",
]

CORTEX_M4_CC = "arm-none-eabi-gcc"
CORTEX_M4_SIZE = "arm-none-eabi-size"
CORTEX_M4_TARGET = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os",
                     "-std=c99", "-ffp-contract=off")
CORTEX_M4_FLAGS = (*CORTEX_M4_TARGET, "-fstack-usage", "-fcallgraph-info=su")


@dataclass(frozen=True)
class SectionSizes:
    """Bytes per section kind of one object file (``.text*``, ``.rodata*``, ``.data*``, ``.bss*``)."""

    text: int = 0
    rodata: int = 0
    data: int = 0
    bss: int = 0

    def __add__(self, other: "SectionSizes") -> "SectionSizes":
        return SectionSizes(self.text + other.text, self.rodata + other.rodata,
                            self.data + other.data, self.bss + other.bss)

    @property
    def flash(self) -> int:
        """text + rodata + data (the initial values of data are stored in flash)."""
        return self.text + self.rodata + self.data

    @property
    def ram(self) -> int:
        """data + bss (static RAM; the instance struct is the caller's)."""
        return self.data + self.bss


class StepFigures:
    """The figures of a build that holds ``prefix``, ``objects`` (sizes), ``stack`` and ``callees``."""

    @property
    def total(self) -> SectionSizes:
        """text/rodata/data/bss of the controller's objects together."""
        out = SectionSizes()
        for s in self.objects.values():
            out = out + s
        return out

    @property
    def step_stack(self) -> int:
        """Stack bytes of ``<prefix>_step``'s own frame (``-fstack-usage``)."""
        return self.stack[f"{self.prefix}_step"][0]

    @property
    def step_stack_kind(self) -> str:
        return self.stack[f"{self.prefix}_step"][1]

    @property
    def step_callees(self) -> tuple[str, ...]:
        return self.callees.get(f"{self.prefix}_step", ())


@dataclass(frozen=True)
class CortexM4Report(StepFigures):
    """Sizes and stack use of the generated C built for a Cortex-M4F.

    ``stack`` maps each function to (bytes, qualifier) from GCC's ``.su``
    files ("static": exact, "dynamic"/"bounded": see GCC's manual);
    ``callees`` to the functions it calls (from ``-fcallgraph-info``). The
    step's figure is its whole stack use when ``step_callees`` is empty.
    """

    prefix: str
    compiler: str
    flags: tuple[str, ...]
    objects: dict[str, SectionSizes]
    stack: dict[str, tuple[int, str]]
    callees: dict[str, tuple[str, ...]]
    instance_bytes: int | None = None

    def format(self) -> str:
        """A Markdown table of the sizes and the stack of each function."""
        lines = [f"Cortex-M4F build of {self.prefix} ({self.compiler}; {' '.join(self.flags)})", "",
                 "| object | text | rodata | data | bss |", "| --- | ---: | ---: | ---: | ---: |"]
        for name, s in [*self.objects.items(), ("total", self.total)]:
            lines.append(f"| {name} | {s.text} | {s.rodata} | {s.data} | {s.bss} |")
        lines += ["", "| function | stack [bytes] | kind | calls |", "| --- | ---: | --- | --- |"]
        for fn, (n, kind) in self.stack.items():
            lines.append(f"| {fn} | {n} | {kind} | {', '.join(self.callees.get(fn, ())) or '-'} |")
        return "\n".join(lines) + "\n"


# A line of gcc's -fstack-usage file (.su), and an edge of its -fcallgraph-info file (.ci).
STACK_USAGE_LINE = re.compile(r"^(?P<loc>.*):(?P<fn>[A-Za-z_][A-Za-z0-9_]*)\t(?P<n>\d+)\t(?P<kind>[a-z,]+)\s*$")
CALLGRAPH_EDGE = re.compile(r'edge:\s*\{\s*sourcename:\s*"([^"]+)"\s*targetname:\s*"([^"]+)"')


def parse_size_sections(text: str) -> SectionSizes:
    """The section sizes of one object from the output of ``size -A``: every .text*, .rodata*, .data*, .bss* summed."""
    text_n = rodata = data = bss = 0
    for line in text.splitlines():
        parts = line.split()
        if len(parts) < 2 or not parts[0].startswith(".") or not parts[1].isdigit():
            continue
        name, size = parts[0], int(parts[1])
        if name.startswith(".text"):
            text_n += size
        elif name.startswith(".rodata"):
            rodata += size
        elif name.startswith(".data"):
            data += size
        elif name.startswith(".bss"):
            bss += size
    return SectionSizes(text_n, rodata, data, bss)


def cortex_m4_report(c_dir: Path | str, prefix: str, work_dir: Path | str | None = None, *,
                     cc: str = CORTEX_M4_CC, size: str = CORTEX_M4_SIZE) -> CortexM4Report:
    """Build ``<prefix>.c`` and ``<prefix>_tables.c`` (not the runner) for a Cortex-M4F and measure them.

    Parameters
    ----------
    c_dir : path
        Folder of the generated C.
    prefix : str
        The generated C's prefix.
    work_dir : path, optional
        Where the objects, ``.su`` and ``.ci`` files go (default: a
        temporary folder, removed afterwards).
    cc, size : str
        ``arm-none-eabi-gcc`` and ``arm-none-eabi-size``.

    Returns
    -------
    CortexM4Report

    Raises
    ------
    ToolNotFoundError, CBuildError
        When a tool is missing or fails.
    RunnerError
        When the step function has no stack-usage line.
    """
    c_dir, _, _ = check_generated_c(c_dir, prefix, None)
    cc_path, size_path = find_tool(cc), find_tool(size)
    flags = (*CORTEX_M4_FLAGS, *STRICT_FLAGS)
    tmp = None
    if work_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="m4-")
        work = Path(tmp.name)
    else:
        work = Path(work_dir).resolve()
        work.mkdir(parents=True, exist_ok=True)
    try:
        objects: dict[str, SectionSizes] = {}
        stack: dict[str, tuple[int, str]] = {}
        callees: dict[str, list[str]] = {}
        for name in (f"{prefix}.c", f"{prefix}_tables.c"):
            obj = work / (Path(name).stem + ".o")
            run_tool([cc_path, *flags, "-I", str(c_dir), "-c", str(c_dir / name), "-o", str(obj)],
                 f"compiling {c_dir / name} for Cortex-M4F")
            proc = run_tool([size_path, "-A", str(obj)], f"measuring {obj.name}")
            objects[obj.name] = parse_size_sections(proc.stdout)
            su = obj.with_suffix(".su")
            if su.is_file():
                for line in su.read_text().splitlines():
                    m = STACK_USAGE_LINE.match(line)
                    if m:
                        stack[m["fn"]] = (int(m["n"]), m["kind"])
            ci = obj.with_suffix(".ci")
            if ci.is_file():
                for src, dst in CALLGRAPH_EDGE.findall(ci.read_text()):
                    if dst not in callees.setdefault(src, []):
                        callees[src].append(dst)
        if f"{prefix}_step" not in stack:
            raise RunnerError(f"no stack-usage figure for {prefix}_step in the .su files")
        instance = _instance_size(cc_path, c_dir, prefix, work)
        return CortexM4Report(prefix, tool_id(cc_path).splitlines()[0], CORTEX_M4_FLAGS, objects, stack,
                              {k: tuple(v) for k, v in callees.items()}, instance)
    finally:
        if tmp is not None:
            tmp.cleanup()


def _instance_size(cc_path: str, c_dir: Path, prefix: str, work: Path) -> int | None:
    """sizeof(<prefix>_instance_t) on the target, read from a tiny object's symbol size."""
    probe = work / "instance_size.c"
    probe.write_text(f'#include "{prefix}.h"\n{prefix}_instance_t {prefix}_probe_instance;\n')
    obj = work / "instance_size.o"
    run_tool([cc_path, *CORTEX_M4_TARGET, "-fno-common", "-I", str(c_dir), "-c", str(probe), "-o", str(obj)],
         "measuring the instance struct")
    nm = shutil.which("arm-none-eabi-nm")
    if nm is None:
        return None
    out = run_tool([nm, "-S", str(obj)], "reading the instance size").stdout
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3] == f"{prefix}_probe_instance":
            return int(parts[1], 16)
    return None
