"""The FMU's binary for the host: the sources compiled into the shared library FMI names by platform.

The compiler (``$CC``, else ``cc``) runs in a fresh temporary folder on
file names relative to it (``cwd`` of the child only; this process's
working directory is never changed), with its exit status checked. The
flags are the generated step's contract (``-std=c99 -ffp-contract=off``,
never ``-ffast-math``), ``-fvisibility=hidden`` so only the FMI functions
are exported (two FMUs of the same prefix can share a process), and ``-s``
so that no temporary path or symbol table makes two builds differ.
"""

from __future__ import annotations

import os
import platform
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

from codegen.base.resources import package_path
from codegen.emit.fmu.interface import FmuError

__all__ = ["HEADER_DIR", "BUILD_FLAGS", "host_platform", "library_name", "compile_binary"]

# The FMI 2.0 and 3.0 headers (the standard's, BSD-2-Clause, see headers/LICENSE.txt).
HEADER_DIR = package_path("codegen.emit.fmu", "headers")

BUILD_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared", "-fvisibility=hidden", "-s",
               "-Wall", "-Wextra", "-Wpedantic")

# (system, machine) -> the binaries/ folder of FMI 2.0 and of FMI 3.0
_PLATFORMS = {
    ("Linux", "x86_64"): ("linux64", "x86_64-linux"),
    ("Linux", "aarch64"): (None, "aarch64-linux"),
    ("Linux", "i686"): ("linux32", "x86-linux"),
    ("Darwin", "x86_64"): ("darwin64", "x86_64-darwin"),
    ("Darwin", "arm64"): (None, "aarch64-darwin"),
}


def host_platform(fmi: int) -> str:
    """The ``binaries/`` folder name of this machine in FMI ``fmi`` (``linux64``, ``x86_64-linux``, ...).

    Raises
    ------
    FmuError
        When FMI defines no folder for this machine (FMI 2.0 has none for 64-bit ARM), or it is
        Windows (the compiler here is a Unix ``cc``).
    """
    key = (platform.system(), platform.machine())
    names = _PLATFORMS.get(key)
    name = None if names is None else names[fmi - 2]
    if name is None:
        raise FmuError(f"FMI {fmi}.0 has no binaries folder this tool builds for {key[0]} {key[1]}; "
                       f"give --no-binary for a source FMU")
    return name


def library_name(model_identifier: str) -> str:
    """The shared library's file name: ``<modelIdentifier>.so`` (``.dylib`` on macOS)."""
    return model_identifier + (".dylib" if platform.system() == "Darwin" else ".so")


def compile_binary(sources: dict[str, str | bytes], model_identifier: str, fmi: int, *, cc: str | None = None,
                   extra_flags: tuple[str, ...] = ()) -> tuple[str, bytes]:
    """Compile the FMU's ``sources`` (``{file name: text}``) into its host binary.

    Parameters
    ----------
    sources : dict
        Every file of ``sources/`` (the .c files are compiled, the headers found beside them).
    model_identifier : str
        The library's name.
    fmi : int
        2 or 3 (the platform folder and the headers).
    cc : str, optional
        The compiler command (default ``$CC``, else ``cc``); may hold arguments.
    extra_flags : tuple of str
        More flags, after :data:`BUILD_FLAGS` (e.g. ``-Werror``).

    Returns
    -------
    (str, bytes)
        The archive path ``binaries/<platform>/<library>`` and the library's bytes.

    Raises
    ------
    FmuError
        No compiler, an unknown platform, or a failed compile (its first lines).
    """
    folder = host_platform(fmi)
    command = shlex.split(cc or os.environ.get("CC") or "cc")
    if not command or shutil.which(command[0]) is None:
        raise FmuError(f"no C compiler: {command[0] if command else '(empty $CC)'} is not on PATH "
                       f"(set CC, or give --no-binary for a source FMU)")
    lib = library_name(model_identifier)
    with tempfile.TemporaryDirectory(prefix="codegen-fmu-") as tmp:
        for name, text in sources.items():
            (Path(tmp) / name).write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
        c_files = sorted(n for n in sources if n.endswith(".c"))
        cmd = [*command, *BUILD_FLAGS, *extra_flags, "-I", str(HEADER_DIR), "-I", ".", *c_files, "-o", lib]
        try:
            proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise FmuError(f"{command[0]}: could not build the FMU's binary: {exc}") from None
        if proc.returncode != 0:
            lines = [ln for ln in (proc.stderr or proc.stdout).splitlines() if ln.strip()][:3]
            raise FmuError(f"{command[0]} failed (exit {proc.returncode}) building the FMU's binary: "
                           f"{' | '.join(lines)}")
        return f"binaries/{folder}/{lib}", (Path(tmp) / lib).read_bytes()
