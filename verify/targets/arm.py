"""The generated C on a second instruction set: a stimulus/response runner for ARM (qemu-user) and the host, and a Cortex-M4F size report.

The runner (``verify/runner/runner.c``) includes the generated header of
one prefix (chosen by ``-D`` macros, not by a generated shim), reads input
records, calls ``<prefix>_step`` and writes the outputs (and, on request,
the whole instance state) in a fixed little-endian binary layout described
at the top of that file. The same source is built for the host and, with
``arm-linux-gnueabihf-gcc`` as a static hard-float executable, for ARMv7-A,
run under ``qemu-arm``; both answers are decoded into numpy arrays and
compared bit for bit with the Python twin (:class:`codegen.law.gpc.GpcController`),
whose answers :func:`twin_outputs` puts into the same form.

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
* Cortex-M4F: ``arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16
  -mfloat-abi=hard -Os -std=c99 -ffp-contract=off -fstack-usage
  -fcallgraph-info=su`` plus the strict warnings.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from verify.binding.cbuild import OPT_FLAGS, STRICT_FLAGS, CBuildError, build_output, run_tool
from codegen.base.resources import package_path

__all__ = [
    "ARM_LINUX_CC",
    "CALLGRAPH_EDGE",
    "ARM_LINUX_FLAGS",
    "ARM_FPU_FLAGS",
    "CORTEX_M4_CC",
    "CORTEX_M4_FLAGS",
    "DEFAULT_WORK_DIR",
    "NUMERIC_TYPES",
    "QEMU_ARM",
    "RUNNER_SOURCE",
    "STACK_USAGE_LINE",
    "TOOL_PACKAGES",
    "CortexM4Report",
    "RunnerError",
    "RunnerOutputs",
    "SectionSizes",
    "ToolNotFoundError",
    "check_generated_c",
    "cortex_m4_report",
    "cross_build",
    "decode_outputs",
    "encode_stimulus",
    "find_tool",
    "first_mismatch",
    "header_is_buffered",
    "header_real_type",
    "header_value_size",
    "header_value_type",
    "host_build",
    "parse_size_sections",
    "run_on_host",
    "run_on_qemu",
    "run_runner",
    "run_vectors",
    "tool_id",
    "twin_outputs",
]

RUNNER_SOURCE = package_path("verify", "runner", "runner.c")
DEFAULT_WORK_DIR = Path("build") / "arm"
BUILDER_VERSION = 1  # part of the cache key: bump when the recipe changes

ARM_LINUX_CC = "arm-linux-gnueabihf-gcc"
QEMU_ARM = "qemu-arm"
CORTEX_M4_CC = "arm-none-eabi-gcc"
CORTEX_M4_SIZE = "arm-none-eabi-size"

ARM_LINUX_FLAGS = ("-O2", "-std=c99", "-ffp-contract=off", "-static")
ARM_FPU_FLAGS = ("-march=armv7-a", "-mfpu=vfpv3-d16", "-mfloat-abi=hard")
CORTEX_M4_TARGET = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os",
                     "-std=c99", "-ffp-contract=off")
CORTEX_M4_FLAGS = (*CORTEX_M4_TARGET, "-fstack-usage", "-fcallgraph-info=su")

# Debian package of each tool, for the error message.
TOOL_PACKAGES = {
    ARM_LINUX_CC: "gcc-arm-linux-gnueabihf",
    QEMU_ARM: "qemu-user",
    CORTEX_M4_CC: "gcc-arm-none-eabi",
    CORTEX_M4_SIZE: "binutils-arm-none-eabi",
    "gcc": "gcc",
    "cc": "gcc",
    "clang": "clang",
    # the Cortex-M PIL (verify.targets.pil) and the static checks (verify.static) find their tools here too
    "arm-none-eabi-nm": "binutils-arm-none-eabi",
    "arm-none-eabi-objdump": "binutils-arm-none-eabi",
    "qemu-system-arm": "qemu-system-arm",
    "cppcheck": "cppcheck",
    "clang-tidy-19": "clang-tidy-19",
    "frama-c": "frama-c-base",
}

_REALS = {"float32": (np.float32, np.uint32), "float64": (np.float64, np.uint64)}
_FIXED = "fixed"
_FIXED_WORDS = {2: np.int16, 4: np.int32}  # value size in bytes -> the fixed-point word
NUMERIC_TYPES = (*_REALS, _FIXED)
_KIND_STEP, _KIND_RESET = 0, 1
_FLAG_STATE = 1
_FLAG_BUFFERED = 2  # response only: the buffered-method state layout
_FLAG_FIXED = 4     # stimulus and response: the values are fixed-point counts (not IEEE-754 bits)
_IN_MAGIC, _OUT_MAGIC, _VERSION = b"GPCI", b"GPCO", 1
_OUT_HEADER = np.dtype([("magic", "S4"), ("version", "<u2"), ("real_size", "<u2"), ("flags", "<u4"),
                        ("n_y", "<u4"), ("n_du", "<u4"), ("window", "<u4")])
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_EM_ARM = 40


class ToolNotFoundError(CBuildError):
    """A compiler, emulator or binutil that the ARM checks need is not installed."""


class RunnerError(RuntimeError):
    """The runner failed, timed out, or answered in an unexpected layout."""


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

_HEADER_TYPES = {"float": ("float32", 4), "double": ("float64", 8), "int32_t": (_FIXED, 4), "int16_t": (_FIXED, 2)}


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


def _value_dtype(real: str, size: int | None = None) -> np.dtype:
    """The little-endian numpy type of one value: the float, or the fixed-point word of ``size`` bytes (default 4)."""
    if real == _FIXED:
        size = 4 if size is None else size
        if size not in _FIXED_WORDS:
            raise ValueError(f"a fixed-point value has 2 or 4 bytes (got {size})")
        return np.dtype(_FIXED_WORDS[size]).newbyteorder("<")
    if real not in _REALS:
        raise ValueError(f"real must be 'float32', 'float64' or 'fixed' (got {real!r})")
    return np.dtype(_REALS[real][0]).newbyteorder("<")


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


# --- the binary layout ------------------------------------------------------------

def _stimulus_dtype(real: str, size: int | None = None) -> np.dtype:
    f = _value_dtype(real, size)
    return np.dtype([("kind", "u1"), ("new", "u1"), ("tau", "<u2"), ("a", f), ("b", f)])


def _state_dtype(real: str, n_y: int, n_du: int, window: int, buffered: bool = False,
                 size: int | None = None) -> np.dtype:
    f = _value_dtype(real, size)
    if buffered:  # ``window`` is then N_BUF
        return np.dtype([("yh", f, (n_y,)), ("duh", f, (n_du,)), ("u_prev", f), ("r_prev", f),
                         ("yb", f, (window,)), ("row", "<u4"), ("status", "<u4"), ("yb_have", "u1", (window,)),
                         ("yb_pos", "<u2"), ("seen", "u1")])
    return np.dtype([("yh", f, (n_y,)), ("duh", f, (n_du,)), ("u_prev", f), ("r_prev", f),
                     ("tau_sum", "<u4"), ("row", "<u4"), ("status", "<u4"), ("tau_ring", "<u2", (window,)),
                     ("tau_pos", "<u2"), ("tau_count", "<u2"), ("seen", "u1")])


def _output_dtype(real: str, state: np.dtype | None, size: int | None = None) -> np.dtype:
    f = _value_dtype(real, size)
    fields = [("u", f), ("delay", "<u4"), ("row", "<u4"), ("status", "<u4")]
    if state is not None:
        fields.append(("state", state))
    return np.dtype(fields)


def _fixed_word(y, word: int | None) -> int:
    """Bytes per fixed-point value: ``word`` (16 or 32 bits) when given, else 2 for int16 data, else 4."""
    if word is None:
        return 2 if np.asarray(y).dtype == np.int16 else 4
    if word not in (16, 32):
        raise ValueError(f"a fixed-point word has 16 or 32 bits (got {word})")
    return word // 8


def _counts(name: str, a, size: int) -> np.ndarray:
    """``a`` as fixed-point counts of ``size`` bytes: integers within the word, else ValueError (never wrapped)."""
    a = np.asarray(a)
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"fixed point: {name} must hold integer counts (got {a.dtype}; convert with "
                         "verify.binding.numeric.codec_of(twin))")
    info = np.iinfo(_FIXED_WORDS[size])
    if a.size and (int(a.min()) < info.min or int(a.max()) > info.max):
        raise ValueError(f"fixed point: {name} holds counts outside the {8 * size}-bit word")
    return a


def _count_arg(name: str, v, size: int) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"fixed point: {name} must be an integer count (got {v!r}; convert with "
                         "verify.binding.numeric.codec_of(twin).u_arg / .y_arg)")
    return int(_counts(name, np.asarray([int(v)]), size)[0])


def encode_stimulus(y, tau, new, r, *, u0: float = 0, y0: float = 0, real: str = "float32",
                    state: bool = False, word: int | None = None) -> bytes:
    """The runner's input: a reset to (u0, y0), then one step record per sample.

    Parameters
    ----------
    y, r : array_like of float, or of int for ``"fixed"``
        Received measurement and setpoint per sample; rounded once to
        ``real`` (as the twin's ``step`` does). Fixed point: counts of the
        y format (the sensor's conversion is the caller's,
        :mod:`verify.binding.numeric`), integers within the word.
    tau : array_like of int
        Age of the measurement in samples, 0..65535.
    new : array_like of bool
        Whether a new frame arrived.
    u0, y0 : float, or int for ``"fixed"``
        Arguments of ``<prefix>_reset`` before the first sample; fixed
        point: counts of the u and the y format (a float is refused, so that
        volts are never taken for counts).
    real : {"float32", "float64", "fixed"}
        The build's real type.
    state : bool
        Ask the runner for the instance state after every step.
    word : {16, 32}, optional
        Fixed point: the word length (default: 16 when ``y`` is an int16
        array, else 32).

    Raises
    ------
    ValueError
        On arrays of different lengths, not one-dimensional, or a tau out of
        range; fixed point: on values that are not integers within the word.
    """
    if real not in NUMERIC_TYPES:
        raise ValueError(f"real must be 'float32', 'float64' or 'fixed' (got {real!r})")
    fixed = real == _FIXED
    size = _fixed_word(y, word) if fixed else None
    y, tau, new, r = (np.asarray(a) for a in (y, tau, new, r))
    if any(a.ndim != 1 for a in (y, tau, new, r)) or not len(y) == len(tau) == len(new) == len(r):
        raise ValueError(f"y, tau, new, r must be 1-D of one length (got shapes "
                         f"{y.shape}, {tau.shape}, {new.shape}, {r.shape})")
    if tau.size and (not np.issubdtype(tau.dtype, np.integer) or tau.min() < 0 or tau.max() > 65535):
        raise ValueError("tau must hold integers in 0..65535")
    if fixed:
        return _encode_fixed(y, tau, new, r, _count_arg("u0", u0, size), _count_arg("y0", y0, size), size, state)
    ftype = _REALS[real][0]
    rec = np.zeros(len(y) + 1, dtype=_stimulus_dtype(real))
    rec[0] = (_KIND_RESET, 0, 0, ftype(u0), ftype(y0))
    rec["kind"][1:] = _KIND_STEP
    rec["new"][1:] = new.astype(bool)
    rec["tau"][1:] = tau
    with np.errstate(over="ignore"):  # a huge float64 input becomes inf in float32, as in the twin
        rec["a"][1:] = y.astype(ftype)
        rec["b"][1:] = r.astype(ftype)
    header = np.array([(_IN_MAGIC, _VERSION, np.dtype(ftype).itemsize, _FLAG_STATE if state else 0, 0)],
                      dtype=[("magic", "S4"), ("version", "<u2"), ("real_size", "<u2"), ("flags", "<u4"),
                             ("reserved", "<u4")])
    return header.tobytes() + rec.tobytes()


def _encode_fixed(y, tau, new, r, u0: int, y0: int, size: int, state: bool) -> bytes:
    y, r = _counts("y", y, size), _counts("r", r, size)
    rec = np.zeros(len(y) + 1, dtype=_stimulus_dtype(_FIXED, size))
    rec[0] = (_KIND_RESET, 0, 0, u0, y0)
    rec["kind"][1:] = _KIND_STEP
    rec["new"][1:] = new.astype(bool)
    rec["tau"][1:] = tau
    rec["a"][1:] = y
    rec["b"][1:] = r
    flags = _FLAG_FIXED | (_FLAG_STATE if state else 0)
    header = np.array([(_IN_MAGIC, _VERSION, size, flags, 0)],
                      dtype=[("magic", "S4"), ("version", "<u2"), ("real_size", "<u2"), ("flags", "<u4"),
                             ("reserved", "<u4")])
    return header.tobytes() + rec.tobytes()


@dataclass(frozen=True, eq=False)
class RunnerOutputs:
    """Per-sample outputs of a controller, as numpy arrays (runner or twin alike).

    ``state`` is a structured array with the instance fields (``yh``,
    ``duh``, ``u_prev``, ``r_prev``, ``tau_sum``, ``row``, ``status``,
    ``tau_ring``, ``tau_pos``, ``tau_count``, ``seen``) after every step,
    or None when it was not asked for.
    """

    real: str
    u: np.ndarray
    delay: np.ndarray
    row: np.ndarray
    status: np.ndarray
    state: np.ndarray | None = field(default=None, repr=False)

    @property
    def u_bits(self) -> np.ndarray:
        """u as raw bits (uint32 or uint64; fixed point: the counts' bits, uint16 or uint32)."""
        if self.real == _FIXED:
            return self.u.view(f"u{self.u.dtype.itemsize}")
        return self.u.view(_REALS[self.real][1])

    def __len__(self) -> int:
        return len(self.u)


def decode_outputs(data: bytes) -> RunnerOutputs:
    """Parse the runner's response (see the layout in ``runner.c``).

    Raises
    ------
    RunnerError
        On a wrong magic, version or real size, or a length that is not a
        whole number of records.
    """
    hs = _OUT_HEADER.itemsize
    if len(data) < hs:
        raise RunnerError(f"runner response of {len(data)} bytes is shorter than its header")
    h = np.frombuffer(data[:hs], dtype=_OUT_HEADER)[0]
    if bytes(h["magic"]) != _OUT_MAGIC or int(h["version"]) != _VERSION:
        raise RunnerError("runner response has a wrong magic or version")
    size = int(h["real_size"])
    if int(h["flags"]) & _FLAG_FIXED:
        real = _FIXED if size in _FIXED_WORDS else None
    else:
        real = {4: "float32", 8: "float64"}.get(size)
    if real is None:
        raise RunnerError(f"runner response has real size {size}"
                          + (" for fixed point" if int(h["flags"]) & _FLAG_FIXED else ""))
    state = (_state_dtype(real, int(h["n_y"]), int(h["n_du"]), int(h["window"]),
                          bool(int(h["flags"]) & _FLAG_BUFFERED), size)
             if int(h["flags"]) & _FLAG_STATE else None)
    dt = _output_dtype(real, state, size)
    body = data[hs:]
    if len(body) % dt.itemsize:
        raise RunnerError(f"runner response body of {len(body)} bytes is not a whole number "
                          f"of {dt.itemsize}-byte records")
    rec = np.frombuffer(body, dtype=dt)
    ftype = _FIXED_WORDS[size] if real == _FIXED else _REALS[real][0]
    return RunnerOutputs(real, rec["u"].astype(ftype), rec["delay"].astype(np.uint32),
                         rec["row"].astype(np.uint32), rec["status"].astype(np.uint32),
                         None if state is None else rec["state"].copy())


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


def twin_outputs(twin, y, tau, new, r, *, u0: float = 0, y0: float = 0,
                 state: bool = False) -> RunnerOutputs:
    """Step the Python twin on the same vectors and return its outputs in the runner's form.

    Parameters
    ----------
    twin : codegen.law.gpc.GpcController or codegen.law.gpc_fixed.FixedGpcController
        Reset here with ``(u0, y0)``, as the runner resets the C.
    y, tau, new, r, u0, y0, state
        As :func:`encode_stimulus`; y and r are rounded to the twin's type.
        A fixed-point twin takes counts (y, r, u0, y0 integers within its
        word) and answers counts.
    """
    if getattr(twin, "fmt", None) is not None:
        return _twin_outputs_fixed(twin, y, tau, new, r, u0, y0, state)
    ftype = twin.dtype
    real = "float32" if ftype is np.float32 else "float64"
    with np.errstate(over="ignore"):
        y = np.asarray(y).astype(ftype)
        r = np.asarray(r).astype(ftype)
    tau = np.asarray(tau)
    new = np.asarray(new).astype(bool)
    n = len(y)
    u = np.empty(n, dtype=ftype)
    delay, row, status = (np.empty(n, dtype=np.uint32) for _ in range(3))
    st = None
    if state:
        buf = twin.buffer
        st = np.zeros(n, dtype=_state_dtype(real, twin.n_y, twin.n_du, twin.window.n if buf is None
                                            else buf.delay + 1, buf is not None))
    twin.reset(u0, y0)
    with np.errstate(over="ignore", invalid="ignore"):  # huge finite inputs overflow on purpose
        for k in range(n):
            u[k] = twin.step(y[k], int(tau[k]), bool(new[k]), r[k])
            delay[k], row[k], status[k] = twin.active_delay, twin.row, twin.out_status
            if st is not None:
                _record_state(st[k], twin)
    return RunnerOutputs(real, u, delay, row, status, st)


def _record_state(s, twin) -> None:
    """The twin's instance state into one record of the runner's state layout (float or fixed point)."""
    buf, w = twin.buffer, twin.window
    s["yh"] = twin.yh
    s["duh"] = twin.duh
    s["u_prev"], s["r_prev"] = twin.u_prev, twin.r_prev
    s["row"], s["status"], s["seen"] = twin.row, twin.status, twin.seen
    if buf is not None:
        s["yb"], s["yb_have"], s["yb_pos"] = buf.y, buf.have, buf.pos
    else:
        s["tau_sum"], s["tau_ring"] = w.total, w.ring
        s["tau_pos"], s["tau_count"] = w.pos, w.count


def _twin_outputs_fixed(twin, y, tau, new, r, u0, y0, state: bool) -> RunnerOutputs:
    """:func:`twin_outputs` of a fixed-point twin: counts in, counts out, in the runner's form."""
    size = twin.fmt.word // 8
    wtype = _FIXED_WORDS[size]
    y, r = _counts("y", y, size).astype(wtype), _counts("r", r, size).astype(wtype)
    tau = np.asarray(tau)
    new = np.asarray(new).astype(bool)
    n = len(y)
    u = np.empty(n, dtype=wtype)
    delay, row, status = (np.empty(n, dtype=np.uint32) for _ in range(3))
    buf = twin.buffer
    st = None
    if state:
        st = np.zeros(n, dtype=_state_dtype(_FIXED, twin.n_y, twin.n_du, twin.window.n if buf is None
                                            else buf.delay + 1, buf is not None, size))
    twin.reset(_count_arg("u0", u0, size), _count_arg("y0", y0, size))
    for k in range(n):
        u[k] = twin.step(int(y[k]), int(tau[k]), bool(new[k]), int(r[k]))
        delay[k], row[k], status[k] = twin.active_delay, twin.row, twin.out_status
        if st is not None:
            _record_state(st[k], twin)
    return RunnerOutputs(_FIXED, u, delay, row, status, st)


def _bits(a: np.ndarray) -> np.ndarray:
    """Reals as unsigned integers of the same bits (native order); integers unchanged."""
    a = np.asarray(a)
    if a.dtype.kind != "f":
        return a
    a = a.astype(a.dtype.newbyteorder("="), copy=False)
    if a.ndim:
        a = np.ascontiguousarray(a)
    return a.view(f"u{a.dtype.itemsize}")


def _fmt(v, is_real: bool, width: int) -> str:
    return f"0x{int(v):0{width}x}" if is_real else str(int(v))


def _describe(name: str, a: np.ndarray, b: np.ndarray, names: tuple[str, str], limit: int = 4) -> str:
    """``name: x != y`` for a scalar; the differing elements (up to ``limit``) for an array."""
    a, b = np.asarray(a), np.asarray(b)
    is_real, width = a.dtype.kind == "f", 2 * a.dtype.itemsize
    ab, bb = _bits(a), _bits(b)
    if a.ndim == 0:
        return f"{name}: {names[0]} {_fmt(ab, is_real, width)} != {names[1]} {_fmt(bb, is_real, width)}"
    idx = np.flatnonzero(ab != bb)
    parts = [f"{name}[{i}]: {names[0]} {_fmt(ab[i], is_real, width)} != {names[1]} {_fmt(bb[i], is_real, width)}"
             for i in idx[:limit]]
    if len(idx) > limit:
        parts.append(f"{name}: {len(idx) - limit} more")
    return "; ".join(parts)


def first_mismatch(got: RunnerOutputs, want: RunnerOutputs, inputs: Mapping[str, np.ndarray] | None = None,
                   names: tuple[str, str] = ("ARM", "twin")) -> str | None:
    """The first sample where two output sets differ, as a message; None when they agree bit for bit.

    u (and every real state field) is compared as raw bits, so a NaN equals
    only the same NaN; delay, row, status and the integer state fields as
    integers. State is compared when both carry it.

    Parameters
    ----------
    got, want : RunnerOutputs
    inputs : mapping, optional
        ``{"y": ..., "tau": ..., "new": ..., "r": ...}`` to quote the
        inputs of the mismatching sample.
    names : (str, str)
        How the two sides are called in the message.
    """
    if got.real != want.real or len(got) != len(want):
        return f"{names[0]} has {len(got)} {got.real} samples, {names[1]} {len(want)} {want.real}"
    cols = [("u", got.u, want.u), ("delay", got.delay, want.delay), ("row", got.row, want.row),
            ("status", got.status, want.status)]
    if got.state is not None and want.state is not None:
        cols += [(f"state.{f}", got.state[f], want.state[f]) for f in got.state.dtype.names]
    n = len(got)
    bad = np.zeros(n, dtype=bool)
    diffs = []
    for _, a, b in cols:
        d = _bits(a) != _bits(b)
        d = d.reshape(n, -1).any(axis=1) if d.ndim > 1 else d
        diffs.append(d)
        bad |= d
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    parts = [_describe(name, a[k], b[k], names) for (name, a, b), d in zip(cols, diffs, strict=True) if d[k]]
    where = f"sample {k}"
    if inputs is not None:
        where += " (" + ", ".join(f"{key}={np.asarray(v)[k].item()!r}" for key, v in inputs.items()) + ")"
    return f"{where}: " + "; ".join(parts) + f" [{int(bad.sum())} of {n} samples differ]"


# --- Cortex-M4F size and stack report --------------------------------------------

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
