"""The generated C on a second instruction set: the tools, the stimulus/response runner's builds for ARM and the host, and its runs under qemu-user.

The runner (``verify/runner/runner.c``) includes the generated header of
one prefix (chosen by ``-D`` macros, not by a generated shim), reads input
records, calls ``<prefix>_step`` and writes the outputs (and, on request,
the whole instance state) in a fixed little-endian binary layout described
at the top of that file and encoded/decoded by :mod:`verify.targets.runner_io`.
The same source is built for the host and, with ``arm-linux-gnueabihf-gcc``
as a static hard-float executable, for ARMv7-A, run under ``qemu-arm``; both
answers are compared bit for bit with the Python twin
(:class:`codegen.law.gpc.GpcController`), whose answers
:func:`verify.targets.expected.twin_outputs` puts into the same form. The
Cortex-M4F size report is :mod:`verify.targets.cortex_m4`.

Numeric types: ``"float32"`` and ``"float64"`` (values are IEEE-754 bits),
and ``"fixed"`` (``typedef int32_t`` or ``int16_t <prefix>_real_t``: y and r
are counts of the y format, u counts of the u format, the reset's u0 and y0
counts too; the twin is :class:`codegen.law.gpc_fixed.FixedGpcController`). A
fixed-point stimulus and response carry a flag bit, so that neither side can
take the other's integers for floats of the same size.

Every compiler is run on absolute paths, without changing the working
directory, and its exit status is checked (:class:`verify.binding.cbuild.CBuildError`
with the diagnostics). A missing tool raises :class:`ToolNotFoundError`
naming the Debian package that provides it.

Flags (part of the bit-level contract, see the README):

* ARM: ``arm-linux-gnueabihf-gcc -O2 -std=c99 -ffp-contract=off -static
  -march=armv7-a -mfpu=vfpv3-d16 -mfloat-abi=hard`` plus the strict warnings
  as errors. ``-march=armv7-a -mfpu=vfpv3-d16`` is also what Debian's
  compiler picks by default (``armv7-a+fp``, ``-mfpu=auto``); it is spelt
  out so that the contract does not depend on the toolchain's defaults.
* host: :data:`verify.binding.cbuild.OPT_FLAGS` and :data:`verify.binding.cbuild.STRICT_FLAGS`.
* Cortex-M4F: see :mod:`verify.targets.cortex_m4`.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from verify.binding.cbuild import OPT_FLAGS, STRICT_FLAGS, CBuildError, build_output, run_tool
from verify.targets.runner_io import FIXED, NUMERIC_TYPES, RunnerError, RunnerOutputs, decode_outputs, encode_stimulus
from codegen.base.resources import package_path

__all__ = [
    "ARM_LINUX_CC",
    "ARM_LINUX_FLAGS",
    "ARM_FPU_FLAGS",
    "DEFAULT_WORK_DIR",
    "QEMU_ARM",
    "RUNNER_SOURCE",
    "TOOL_PACKAGES",
    "ToolNotFoundError",
    "check_generated_c",
    "cross_build",
    "find_tool",
    "header_is_buffered",
    "header_real_type",
    "header_value_size",
    "header_value_type",
    "host_build",
    "run_on_host",
    "run_on_qemu",
    "run_runner",
    "run_vectors",
    "tool_id",
]

RUNNER_SOURCE = package_path("verify", "runner", "runner.c")
DEFAULT_WORK_DIR = Path("build") / "arm"
BUILDER_VERSION = 1  # part of the cache key: bump when the recipe changes

ARM_LINUX_CC = "arm-linux-gnueabihf-gcc"
QEMU_ARM = "qemu-arm"

ARM_LINUX_FLAGS = ("-O2", "-std=c99", "-ffp-contract=off", "-static")
ARM_FPU_FLAGS = ("-march=armv7-a", "-mfpu=vfpv3-d16", "-mfloat-abi=hard")

# Debian package of each tool, for the error message.
TOOL_PACKAGES = {
    ARM_LINUX_CC: "gcc-arm-linux-gnueabihf",
    QEMU_ARM: "qemu-user",
    "arm-none-eabi-gcc": "gcc-arm-none-eabi",
    "arm-none-eabi-size": "binutils-arm-none-eabi",
    "gcc": "gcc",
    "cc": "gcc",
    "clang": "clang",
    # the Cortex-M report and PIL (verify.targets.cortex_m4, .pil) and the static checks (verify.static) find
    # their tools here too
    "arm-none-eabi-nm": "binutils-arm-none-eabi",
    "arm-none-eabi-objdump": "binutils-arm-none-eabi",
    "qemu-system-arm": "qemu-system-arm",
    "cppcheck": "cppcheck",
    "clang-tidy-19": "clang-tidy-19",
    "frama-c": "frama-c-base",
}

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_EM_ARM = 40


class ToolNotFoundError(CBuildError):
    """A compiler, emulator or binutil that the ARM checks need is not installed."""


# --- tools ----------------------------------------------------------------------

def find_tool(name: str, packages: dict[str, str] | None = None) -> str:
    """The absolute path of the tool ``name`` on ``PATH`` (``packages``: tool -> Debian package, for the
    message; default :data:`TOOL_PACKAGES`).

    Raises
    ------
    ToolNotFoundError
        When it is not installed; the message names the Debian package.

    Examples
    --------
    >>> find_tool("sh")  # doctest: +SKIP
    '/usr/bin/sh'
    """
    path = shutil.which(name)
    if path is None:
        pkg = (TOOL_PACKAGES if packages is None else packages).get(name)
        hint = f"; install it with `apt-get install {pkg}`" if pkg else ""
        raise ToolNotFoundError(f"{name} is not installed (not found on PATH){hint}")
    return path




def tool_id(tool: str) -> str:
    """The ``--version`` text of ``tool`` (a path or a name on PATH): part of a build's cache key and report.

    Raises
    ------
    verify.binding.cbuild.CBuildError
        When the tool cannot be run or fails.
    """
    return run_tool([tool, "--version"], "asking its version").stdout.strip()


# --- building -------------------------------------------------------------------

_HEADER_TYPES = {"float": ("float32", 4), "double": ("float64", 8), "int32_t": (FIXED, 4), "int16_t": (FIXED, 2)}


def header_value_type(c_dir: Path | str, prefix: str) -> tuple[str, int]:
    """(numeric type, bytes per value) of ``<prefix>.h`` in ``c_dir``: ``("float32", 4)``,
    ``("float64", 8)``, ``("fixed", 4)`` or ``("fixed", 2)``.

    Raises
    ------
    FileNotFoundError
        When the header is missing.
    ValueError
        When it declares no ``<prefix>_real_t`` of type float, double, int32_t or int16_t.
    """
    path = Path(c_dir) / f"{prefix}.h"
    text = path.read_text(encoding="utf-8")
    m = re.search(rf"typedef\s+(float|double|int32_t|int16_t)\s+{re.escape(prefix)}_real_t\s*;", text)
    if m is None:
        raise ValueError(f"{path}: no `typedef float|double|int32_t|int16_t {prefix}_real_t;`")
    return _HEADER_TYPES[m.group(1)]


def header_real_type(c_dir: Path | str, prefix: str) -> str:
    """``"float32"``, ``"float64"`` or ``"fixed"``: the value type of ``<prefix>.h`` in ``c_dir``.

    Raises
    ------
    FileNotFoundError
        When the header is missing.
    ValueError
        When it declares no ``<prefix>_real_t`` of type float, double, int32_t or int16_t.
    """
    return header_value_type(c_dir, prefix)[0]


def check_generated_c(c_dir: Path | str, prefix: str, real: str | None) -> tuple[Path, str, list[Path]]:
    """Check the generated C of ``prefix`` in ``c_dir`` before a build of the runner.

    Parameters
    ----------
    c_dir : path
        Folder of the generated C.
    prefix : str
        The variant's C prefix (a C identifier).
    real : str or None
        The numeric type asked for (``float32``, ``float64``, ``fixed``); None: the header's.

    Returns
    -------
    tuple
        (absolute ``c_dir``, the numeric type, the four generated files: ``.h``, ``.c``,
        ``_tables.h``, ``_tables.c``).

    Raises
    ------
    ValueError
        On a prefix that is not an identifier, an unknown type, or a header of another type.
    FileNotFoundError
        When one of the four files is missing.
    """
    if not _IDENT.match(prefix):
        raise ValueError(f"prefix {prefix!r} is not a C identifier")
    c_dir = Path(c_dir).resolve()
    files = [c_dir / f"{prefix}{s}" for s in (".h", ".c", "_tables.h", "_tables.c")]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise FileNotFoundError(f"generated C missing: {', '.join(missing)}")
    found = header_real_type(c_dir, prefix)
    if real is None:
        real = found
    if real not in NUMERIC_TYPES:
        raise ValueError(f"real must be 'float32', 'float64' or 'fixed' (got {real!r})")
    if real != found:
        raise ValueError(f"{files[0]} declares {found}, not the {real} asked for")
    return c_dir, real, files


def header_value_size(c_dir: Path | str, prefix: str) -> int:
    """Bytes per value of the header's ``<prefix>_real_t`` (the runner's ``-DGPC_REAL_SIZE``).

    Raises
    ------
    FileNotFoundError, ValueError
        As :func:`header_value_type`.
    """
    return header_value_type(c_dir, prefix)[1]


def header_is_buffered(c_dir: Path | str, prefix: str) -> bool:
    """Whether ``<prefix>.h`` in ``c_dir`` is a buffered-method variant (the runner's ``-DGPC_BUFFERED``).

    Its instance keeps the receive buffer instead of the delay window, so the
    runner's state record has the other layout.
    """
    text = (Path(c_dir) / f"{prefix}.h").read_text(encoding="utf-8")
    return re.search(rf"^\s*#\s*define\s+{re.escape(prefix.upper())}_BUFFER_DELAY\b", text, re.M) is not None


def _build_runner(cc: str, flags: Sequence[str], c_dir: Path | str, prefix: str, real: str | None,
                  work_dir: Path | str, tag: str) -> Path:
    c_dir, real, files = check_generated_c(c_dir, prefix, real)
    cc_path = find_tool(cc)
    real_size = header_value_size(c_dir, prefix)
    defines = (f"-DGPC_PREFIX={prefix}", f'-DGPC_HEADER="{prefix}.h"', f"-DGPC_REAL_SIZE={real_size}",
               f"-DGPC_BUFFERED={int(header_is_buffered(c_dir, prefix))}")
    all_flags = (*flags, *STRICT_FLAGS, *defines)
    key = {
        "builder": BUILDER_VERSION,
        "files": {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in [*files, RUNNER_SOURCE]},
        "flags": all_flags,
        "cc": [cc, tool_id(cc_path)],
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()
    out = Path(work_dir).resolve() / f"{prefix}-{real}-{tag}-{digest[:16]}"
    return build_output(out, [cc_path, *all_flags, "-I", str(c_dir), str(RUNNER_SOURCE), str(c_dir / f"{prefix}.c"),
                              str(c_dir / f"{prefix}_tables.c")], f"building the runner for {prefix} ({real}, {tag})")


def cross_build(c_dir: Path | str, prefix: str, real: str | None = None,
                work_dir: Path | str = DEFAULT_WORK_DIR, *, cc: str = ARM_LINUX_CC,
                fpu_flags: Sequence[str] = ARM_FPU_FLAGS, extra_flags: Sequence[str] = ()) -> Path:
    """Compile the generated C of ``prefix`` with the runner into a static ARM executable.

    Parameters
    ----------
    c_dir : path
        Folder with ``<prefix>.h``, ``.c``, ``_tables.h``, ``_tables.c``.
    prefix : str
        The generated C's prefix.
    real : {"float32", "float64", "fixed"}, optional
        The real type expected; checked against the header (and, through
        ``-DGPC_REAL_SIZE``, by the compiler). Default: the header's.
    work_dir : path
        Where the executable is written (default ``./build/arm``). Its name
        carries the SHA-256 of the sources, flags and compiler, and an
        existing build with the same key is reused.
    cc : str
        Cross compiler (default ``arm-linux-gnueabihf-gcc``).
    fpu_flags : sequence of str
        Target/FPU flags (default :data:`ARM_FPU_FLAGS`).
    extra_flags : sequence of str
        Appended after the standard flags, so they override them (e.g.
        ``("-ffp-contract=fast",)`` to show that the contract matters).

    Returns
    -------
    Path
        The executable; run it with :func:`run_on_qemu`.

    Raises
    ------
    ToolNotFoundError
        When the cross compiler is missing.
    CBuildError
        When it fails (its diagnostics are in the message).
    FileNotFoundError, ValueError
        On missing generated files, a bad prefix or a real type mismatch.
    """
    flags = (*ARM_LINUX_FLAGS, *fpu_flags, *extra_flags)
    return _build_runner(cc, flags, c_dir, prefix, real, work_dir, "arm")


def host_build(c_dir: Path | str, prefix: str, real: str | None = None,
               work_dir: Path | str = DEFAULT_WORK_DIR, *, cc: str | None = None,
               extra_flags: Sequence[str] = ()) -> Path:
    """The same runner built for the host (``$CC`` or ``cc``, :data:`verify.binding.cbuild.OPT_FLAGS`).

    Parameters and errors as :func:`cross_build`; run it with :func:`run_on_host`.
    """
    cc = cc or os.environ.get("CC") or "cc"
    return _build_runner(cc, (*OPT_FLAGS, *extra_flags), c_dir, prefix, real, work_dir, "host")


# --- running --------------------------------------------------------------------

def _elf_machine(path: Path) -> int | None:
    try:
        with open(path, "rb") as f:
            head = f.read(20)
    except OSError as exc:
        raise RunnerError(f"cannot read {path}: {exc.strerror or exc}") from None
    if len(head) < 20 or head[:4] != b"\x7fELF":
        return None
    return int.from_bytes(head[18:20], "little" if head[5] == 1 else "big")


def run_runner(cmd: list[str], stimulus: bytes, timeout: float, env: dict[str, str] | None = None) -> RunnerOutputs:
    """Run a runner command line on a stimulus (:func:`encode_stimulus`) and decode its response.

    Parameters
    ----------
    cmd : list of str
        The command: the runner, or an emulator and the runner.
    stimulus : bytes
        Fed to its standard input.
    timeout : float
        Seconds before it is given up.
    env : dict, optional
        Its environment (default: this process's).

    Raises
    ------
    RunnerError
        When it cannot be started, times out, exits non-zero, or writes no valid response.
    """
    try:
        proc = subprocess.run(cmd, input=stimulus, capture_output=True, timeout=timeout, env=env)
    except OSError as exc:
        raise RunnerError(f"cannot run {cmd[0]!r}: {exc.strerror or exc}") from None
    except subprocess.TimeoutExpired:
        raise RunnerError(f"{' '.join(cmd)} did not finish within {timeout} s") from None
    if proc.returncode != 0:
        err = proc.stderr.decode("utf-8", errors="replace").strip()
        raise RunnerError(f"{' '.join(cmd)} failed with exit status {proc.returncode}: {err}")
    return decode_outputs(proc.stdout)


def run_on_qemu(binary: Path | str, stimulus: bytes, *, qemu: str = QEMU_ARM,
                timeout: float = 120.0) -> RunnerOutputs:
    """Run an ARM runner (from :func:`cross_build`) under qemu-user on a stimulus.

    The executable is static, so no ARM sysroot (``-L``) is needed.

    Raises
    ------
    ToolNotFoundError
        When qemu-arm is not installed.
    RunnerError
        When the file is not an ARM executable, or the runner fails.
    """
    binary = Path(binary).resolve()
    if _elf_machine(binary) != _EM_ARM:
        raise RunnerError(f"{binary} is not an ARM ELF executable")
    return run_runner([find_tool(qemu), str(binary)], stimulus, timeout)


def run_on_host(binary: Path | str, stimulus: bytes, *, timeout: float = 120.0) -> RunnerOutputs:
    """Run a host runner (from :func:`host_build`) on a stimulus; errors as :func:`run_on_qemu`."""
    binary = Path(binary).resolve()
    return run_runner([str(binary)], stimulus, timeout)


def run_vectors(binary: Path | str, y, tau, new, r, *, u0: float = 0, y0: float = 0,
                real: str = "float32", state: bool = False, emulator: str | None = QEMU_ARM,
                timeout: float = 120.0, word: int | None = None) -> RunnerOutputs:
    """Recorded input vectors in, the runner's outputs out, as numpy arrays.

    Parameters
    ----------
    binary : path
        A runner from :func:`cross_build` (with ``emulator="qemu-arm"``)
        or :func:`host_build` (with ``emulator=None``).
    y, tau, new, r, u0, y0, real, state, word
        As :func:`encode_stimulus` (fixed point: counts).

    Returns
    -------
    RunnerOutputs
        One entry per sample.

    Raises
    ------
    RunnerError
        When the runner fails or answers with a different real type or
        number of samples.
    """
    stim = encode_stimulus(y, tau, new, r, u0=u0, y0=y0, real=real, state=state, word=word)
    if emulator is None:
        out = run_on_host(binary, stim, timeout=timeout)
    else:
        out = run_on_qemu(binary, stim, qemu=emulator, timeout=timeout)
    if out.real != real or len(out) != len(np.asarray(y)):
        raise RunnerError(f"runner answered {len(out)} {out.real} samples for {len(np.asarray(y))} {real} inputs")
    return out
