"""Bare-metal Cortex-M images of the stimulus/response runner, and the host-built instruction-counting QEMU plugin.

An image is ``verify/runner/runner.c`` (unchanged: its stdio file I/O runs
on newlib-nano with librdimon's semihosting), ``startup.c`` (vector table,
reset handler: FPU on, .data/.bss, semihosting argv and exit status),
``probe.c`` (the step's stack high-water mark, through
``-Wl,--wrap=<prefix>_step``) and the generated ``<prefix>.c`` and
``<prefix>_tables.c``, linked with a script made from ``link.ld.in`` and the
target's memory map (:mod:`verify.targets.pil.targets`).

Flags (part of the bit-level contract, see the README): the target's
``-mcpu``/``-mfpu``/``-mfloat-abi``, :data:`PIL_OPT_FLAGS` (``-O2 -std=c99
-ffp-contract=off``, never ``-ffast-math``), newlib-nano and rdimon specs,
the strict warnings of :data:`verify.binding.cbuild.STRICT_FLAGS` as errors on
every file. The controller's two objects are also compiled with
``-fstack-usage -fcallgraph-info=su`` and measured with
``arm-none-eabi-size``.

Builds are cached in ``work_dir`` under a name carrying the SHA-256 of the
sources, flags, target and compiler; an existing build with the same key is
reused. Every tool runs on absolute paths without changing the working
directory; a non-zero exit is a :class:`verify.binding.cbuild.CBuildError` with the
diagnostics, a missing tool a :class:`verify.targets.arm.ToolNotFoundError` naming
the Debian package.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import string
import tempfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from verify.targets.arm import find_tool as _find_tool
from verify.targets.arm import (RUNNER_SOURCE, check_generated_c, header_is_buffered,
                                 header_value_size, tool_id)
from verify.targets.cortex_m4 import CALLGRAPH_EDGE, STACK_USAGE_LINE, SectionSizes, StepFigures, parse_size_sections
from verify.targets.runner_io import RunnerError
from verify.binding.cbuild import OPT_FLAGS, STRICT_FLAGS, build_output, run_tool
from verify.targets.pil.targets import Target, get_target

__all__ = [
    "BARE_CC",
    "DEFAULT_WORK_DIR",
    "HOST_CC",
    "PIL_OPT_FLAGS",
    "QEMU_SYSTEM_ARM",
    "SPECS",
    "TOOL_PACKAGES",
    "PilBuild",
    "build_pil",
    "build_plugin",
    "find_tool",
]

HERE = Path(__file__).resolve().parent
STARTUP_SOURCE = HERE / "startup.c"
PROBE_SOURCE = HERE / "probe.c"
LINKER_TEMPLATE = HERE / "link.ld.in"
PLUGIN_SOURCE = HERE / "insn_count.c"
PLUGIN_HEADER = HERE / "qemu_plugin_api.h"
DEFAULT_WORK_DIR = Path("build") / "pil"
BUILDER_VERSION = 1  # part of the cache key: bump when the recipe changes

BARE_CC = "arm-none-eabi-gcc"
BARE_NM = "arm-none-eabi-nm"
BARE_OBJDUMP = "arm-none-eabi-objdump"
BARE_SIZE = "arm-none-eabi-size"
QEMU_SYSTEM_ARM = "qemu-system-arm"
HOST_CC = "gcc"

PIL_OPT_FLAGS = OPT_FLAGS  # the host and ARMv7 builds' optimisation and float flags
SPECS = ("--specs=nano.specs", "--specs=rdimon.specs")
REPORT_FLAGS = ("-fstack-usage", "-fcallgraph-info=su")
PLUGIN_FLAGS = ("-O2", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-shared", "-fPIC",
                "-fvisibility=hidden")
MIN_FREE_RAM = 8192  # bytes between the end of .bss and the top of RAM: heap (stdio buffers) and stack

TOOL_PACKAGES = {
    BARE_CC: "gcc-arm-none-eabi libnewlib-arm-none-eabi",
    BARE_NM: "binutils-arm-none-eabi",
    BARE_OBJDUMP: "binutils-arm-none-eabi",
    BARE_SIZE: "binutils-arm-none-eabi",
    QEMU_SYSTEM_ARM: "qemu-system-arm",
    HOST_CC: "gcc",
    "cc": "gcc",
}


def find_tool(name: str) -> str:
    """The absolute path of ``name`` on PATH (:func:`verify.targets.arm.find_tool` with this module's packages).

    Raises
    ------
    ToolNotFoundError
        When it is not installed; the message names the Debian package.
    """
    return _find_tool(name, TOOL_PACKAGES)


@dataclass(frozen=True)
class PilBuild(StepFigures):
    """A linked bare-metal image and what was measured on it.

    Attributes
    ----------
    elf : Path
        The image (``-kernel`` of ``qemu-system-arm``).
    step_address, step_size : int
        Entry (Thumb bit cleared) and size in bytes of ``<prefix>_step``.
    return_address : int
        The address after the one call of the step (in ``probe.c``'s
        wrapper): where the instruction counter stops.
    objects : dict
        ``{"<prefix>.o": SectionSizes, "<prefix>_tables.o": ...}`` of the
        controller's objects.
    stack : dict
        ``{function: (bytes, qualifier)}`` from the objects' ``.su`` files.
    callees : dict
        ``{function: (callee, ...)}`` from ``-fcallgraph-info`` (library
        calls such as ``__aeabi_fmul`` included).
    """

    target: Target
    prefix: str
    real: str
    elf: Path
    compiler: str
    flags: tuple[str, ...]
    step_address: int
    step_size: int
    return_address: int
    objects: dict[str, SectionSizes]
    stack: dict[str, tuple[int, str]]
    callees: dict[str, tuple[str, ...]]

    @property
    def controller(self) -> SectionSizes:
        """text/rodata/data/bss of the controller's objects together."""
        return self.total


def _digest(parts: dict) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def _file_hashes(paths: Sequence[Path]) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in paths}


def _linker_script(target: Target) -> str:
    tpl = string.Template(LINKER_TEMPLATE.read_text(encoding="utf-8"))
    return tpl.substitute(flash_origin=f"0x{target.flash[0]:08x}", flash_length=f"0x{target.flash[1]:08x}",
                          ram_origin=f"0x{target.ram[0]:08x}", ram_length=f"0x{target.ram[1]:08x}",
                          min_free=str(MIN_FREE_RAM))


def _symbols(nm: str, elf: Path) -> dict[str, tuple[int, int]]:
    out = run_tool([nm, "-S", "--defined-only", str(elf)], f"reading the symbols of {elf.name}").stdout
    syms = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4:
            syms[parts[3]] = (int(parts[0], 16) & ~1, int(parts[1], 16))
    return syms


def _call_sites(objdump: str, elf: Path, callee: str) -> list[tuple[int, int]]:
    """(address, instruction bytes) of every ``bl``/``blx`` to ``callee`` in the image."""
    out = run_tool([objdump, "-d", str(elf)], f"disassembling {elf.name}").stdout
    pat = re.compile(rf"^\s*([0-9a-f]+):\s+((?:[0-9a-f]{{4}} ?){{1,2}})\s+blx?\s+[0-9a-f]+ <{re.escape(callee)}>\s*$",
                     re.M)
    return [(int(m.group(1), 16), 2 * len(m.group(2).split())) for m in pat.finditer(out)]


def _load(out: Path, target: Target) -> PilBuild:
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    return PilBuild(target, meta["prefix"], meta["real"], out / "pil.elf", meta["compiler"], tuple(meta["flags"]),
                    meta["step_address"], meta["step_size"], meta["return_address"],
                    {k: SectionSizes(**v) for k, v in meta["objects"].items()},
                    {k: (v[0], v[1]) for k, v in meta["stack"].items()},
                    {k: tuple(v) for k, v in meta["callees"].items()})


def build_pil(c_dir: Path | str, prefix: str, target: Target | str, real: str | None = None,
              work_dir: Path | str = DEFAULT_WORK_DIR, *, extra_flags: Sequence[str] = ()) -> PilBuild:
    """Compile and link the runner with the generated C of ``prefix`` into a bare-metal image for ``target``.

    Parameters
    ----------
    c_dir : path
        Folder with ``<prefix>.h``, ``.c``, ``_tables.h``, ``_tables.c``.
    prefix : str
        The generated C's prefix.
    target : Target or str
        A target of :data:`verify.targets.pil.targets.TARGETS` (name or QEMU machine).
    real : {"float32", "float64", "fixed"}, optional
        Checked against the header (default: the header's). A fixed-point
        build's values are counts (:mod:`verify.targets.arm`).
    work_dir : path
        Where the build folder goes (default ``./build/pil``); reused when
        its content hash matches.
    extra_flags : sequence of str
        Appended to every compile (after the standard flags, so they win).

    Returns
    -------
    PilBuild

    Raises
    ------
    ToolNotFoundError
        When ``arm-none-eabi-gcc`` or its binutils are missing.
    CBuildError
        When a compile or the link fails (diagnostics in the message).
    RunnerError
        When the image has no ``<prefix>_step`` or not exactly one call of it.
    FileNotFoundError, ValueError
        On missing generated files, a bad prefix or a real type mismatch.
    """
    target = get_target(target)
    c_dir, real, files = check_generated_c(c_dir, prefix, real)
    cc = find_tool(BARE_CC)
    nm, objdump, size = find_tool(BARE_NM), find_tool(BARE_OBJDUMP), find_tool(BARE_SIZE)
    # -g: the DWARF line table maps the executed addresses to source lines (the target's own coverage);
    # gcc's generated code does not depend on -g.
    flags = (*target.cpu_flags, *PIL_OPT_FLAGS, "-g", *SPECS, *STRICT_FLAGS, *extra_flags)
    defines = (f"-DGPC_PREFIX={prefix}", f'-DGPC_HEADER="{prefix}.h"',
               f"-DGPC_REAL_SIZE={header_value_size(c_dir, prefix)}",
               f"-DGPC_BUFFERED={int(header_is_buffered(c_dir, prefix))}")
    compiler = tool_id(cc)
    key = {
        "builder": BUILDER_VERSION,
        "files": _file_hashes([*files, RUNNER_SOURCE, STARTUP_SOURCE, PROBE_SOURCE, LINKER_TEMPLATE]),
        "flags": flags,
        "defines": defines,
        "target": asdict(target),
        "cc": compiler,
    }
    work_dir = Path(work_dir).resolve()
    out = work_dir / f"{prefix}-{real}-{target.name}-{_digest(key)[:16]}"
    if (out / "meta.json").is_file():
        return _load(out, target)
    work_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=work_dir))
    try:
        what = f"{prefix} ({real}) for {target.name}"
        objects, stack, callees = _compile_measured(cc, size, flags, c_dir, prefix, tmp, target)
        if f"{prefix}_step" not in stack:
            raise RunnerError(f"no stack-usage figure for {prefix}_step in the .su files of {what}")
        elf = _link_image(cc, flags, defines, c_dir, prefix, tmp, target, what)
        step_addr, step_size, return_address = _step_site(nm, objdump, elf, prefix)
        meta = {
            "prefix": prefix, "real": real, "compiler": compiler.splitlines()[0], "flags": list(flags),
            "step_address": step_addr, "step_size": step_size, "return_address": return_address,
            "objects": {k: asdict(v) for k, v in objects.items()},
            "stack": {k: list(v) for k, v in stack.items()},
            "callees": callees,
        }
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1, sort_keys=True), encoding="utf-8")
        _install(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return _load(out, target)


def _install(tmp: Path, out: Path) -> None:
    """Rename the complete build folder ``tmp`` to ``out`` (a build folder is complete or absent)."""
    try:
        os.replace(tmp, out)
    except OSError:  # built meanwhile by another process: keep theirs
        if not (out / "meta.json").is_file():
            raise


def _compile_measured(cc: str, size: str, flags: tuple[str, ...], c_dir: Path, prefix: str, tmp: Path,
                      target: Target) -> tuple[dict, dict, dict]:
    """Compile the two generated files into ``tmp``; (their section sizes, stack use per function, callees)."""
    objects, stack, callees = {}, {}, {}
    for src in (c_dir / f"{prefix}.c", c_dir / f"{prefix}_tables.c"):
        obj = tmp / (src.stem + ".o")
        run_tool([cc, *flags, *REPORT_FLAGS, "-I", str(c_dir), "-c", str(src), "-o", str(obj)],
                 f"compiling {src} for {target.name}")
        objects[obj.name] = parse_size_sections(run_tool([size, "-A", str(obj)], f"measuring {obj.name}").stdout)
        su, ci = obj.with_suffix(".su"), obj.with_suffix(".ci")
        for line in (su.read_text().splitlines() if su.is_file() else ()):
            m = STACK_USAGE_LINE.match(line)
            if m:
                stack[m["fn"]] = (int(m["n"]), m["kind"])
        for src_fn, dst in (CALLGRAPH_EDGE.findall(ci.read_text()) if ci.is_file() else ()):
            if dst not in callees.setdefault(src_fn, []):
                callees[src_fn].append(dst)
    return objects, stack, callees


def _link_image(cc: str, flags: tuple[str, ...], defines: tuple[str, ...], c_dir: Path, prefix: str, tmp: Path,
                target: Target, what: str) -> Path:
    """Compile the runner, startup and probe, and link them with the generated objects into ``tmp/pil.elf``."""
    support = []
    for src in (RUNNER_SOURCE, STARTUP_SOURCE, PROBE_SOURCE):
        obj = tmp / (src.stem + ".o")
        run_tool([cc, *flags, *defines, "-I", str(c_dir), "-c", str(src), "-o", str(obj)],
                 f"compiling {src.name} for {target.name}")
        support.append(obj)
    ld = tmp / "link.ld"
    ld.write_text(_linker_script(target), encoding="utf-8")
    elf = tmp / "pil.elf"
    run_tool([cc, *target.cpu_flags, *SPECS, "-nostartfiles", "-T", str(ld), f"-Wl,--wrap={prefix}_step",
              "-Wl,-Map=" + str(tmp / "pil.map"),
              *map(str, support), str(tmp / f"{prefix}.o"), str(tmp / f"{prefix}_tables.o"), "-o", str(elf)],
             f"linking the image of {what}")
    return elf


def _step_site(nm: str, objdump: str, elf: Path, prefix: str) -> tuple[int, int, int]:
    """(address and size of ``<prefix>_step``, the return address of its one call, from the probe)."""
    syms = _symbols(nm, elf)
    if f"{prefix}_step" not in syms:
        raise RunnerError(f"{elf}: no symbol {prefix}_step")
    step_addr, step_size = syms[f"{prefix}_step"]
    sites = _call_sites(objdump, elf, f"{prefix}_step")
    if len(sites) != 1:
        raise RunnerError(f"{elf}: expected one call of {prefix}_step (from the probe), found {len(sites)}")
    return step_addr, step_size, sites[0][0] + sites[0][1]


def build_plugin(work_dir: Path | str = DEFAULT_WORK_DIR, *, cc: str = HOST_CC) -> Path:
    """The instruction-counting TCG plugin (``insn_count.c``) built with the host compiler, cached by content.

    Raises
    ------
    ToolNotFoundError, CBuildError
        When the host compiler is missing or fails.
    """
    cc_path = find_tool(cc)
    key = {"builder": BUILDER_VERSION, "files": _file_hashes([PLUGIN_SOURCE, PLUGIN_HEADER]),
           "flags": PLUGIN_FLAGS, "cc": tool_id(cc_path)}
    out = Path(work_dir).resolve() / f"insn_count-{_digest(key)[:16]}.so"
    return build_output(out, [cc_path, *PLUGIN_FLAGS, "-I", str(HERE), str(PLUGIN_SOURCE)],
                        "building the QEMU instruction-counting plugin")
