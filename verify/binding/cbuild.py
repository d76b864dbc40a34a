"""Compile generated C into a Python extension with cffi (out-of-line API mode), cached by content.

The cdef is derived from the generated public headers (comments,
preprocessor lines and attributes stripped; ``#define X ...`` for every
macro with a value; array lengths ``[...]``), never retyped. cffi only writes
the wrapper source: the compiler is run here, on absolute paths, with its
exit status checked and without changing the working directory (cffi's own
``compile()`` does ``os.chdir``). The generated sources are compiled with
``-O2 -std=c99 -ffp-contract=off`` and the strict warnings as errors; the
cffi wrapper, which only moves values across, with ``-O2 -ffp-contract=off``.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import cffi

__all__ = [
    "CBuildError",
    "run_tool",
    "OPT_FLAGS",
    "STRICT_FLAGS",
    "DEFAULT_BUILD_ROOT",
    "build_module",
    "ExtraSource",
    "cdef_from_header",
    "find_prefixes",
]

BUILDER_VERSION = 1  # part of the cache key: bump when the build recipe changes
OPT_FLAGS = ("-O2", "-std=c99", "-ffp-contract=off")
STRICT_FLAGS = ("-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
                "-Wcast-qual", "-Wfloat-equal", "-Werror")

def _cache_root() -> Path:
    """The build cache: $CODEGEN_CACHE, else $XDG_CACHE_HOME/clutch-gpc-codegen, else ~/.cache/... (never the
    current folder: a verify run must write nothing but its report)."""
    env = os.environ.get("CODEGEN_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "clutch-gpc-codegen"


DEFAULT_BUILD_ROOT = _cache_root() / "cffi"

_loaded: dict[Path, ModuleType] = {}


class CBuildError(OSError):
    """The generated C could not be compiled, linked or loaded."""


@dataclass(frozen=True)
class ExtraSource:
    """A verifier-side C file compiled into the module beside the generated C (e.g. a batch runner).

    ``source`` is compiled with the generated sources' flags (``-I`` the C
    folder, so it can include the generated headers), plus ``defines``;
    ``cdef`` declares its public functions, for cffi and in the wrapper
    source (so it must be valid C as well as cdef). ``name`` names its
    object file and must be unique within one build.
    """

    name: str
    source: Path
    defines: tuple[str, ...] = ()
    cdef: str = ""


# --- cdef -----------------------------------------------------------------------

_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)
_ATTRIBUTE = re.compile(r"__attribute__\s*\(\(.*?\)\)", re.S)
_DEFINE = re.compile(r"#\s*define\s+([A-Za-z_][A-Za-z0-9_]*)(\s+\S.*)?$")
_ARRAY_MACRO = re.compile(r"\[\s*[A-Za-z_][A-Za-z0-9_]*\s*\]")


def cdef_from_header(text: str) -> str:
    """The cffi cdef of a generated public header.

    Comments, attributes and preprocessor lines go; ``#define NAME value``
    becomes ``#define NAME ...`` (cffi reads the value from the compiled
    code); blocks under ``#ifdef __cplusplus`` go; array lengths given by a
    macro become ``[...]``.
    """
    text = _ATTRIBUTE.sub("", _COMMENT.sub(" ", text))
    # Join continued preprocessor lines.
    text = text.replace("\\\n", " ")
    out: list[str] = []
    skip_depth = 0  # nesting inside an #if block that is dropped with its body
    depth = 0
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("#"):
            directive = s[1:].strip()
            if directive.startswith(("if", "ifdef", "ifndef")):
                depth += 1
                if skip_depth == 0 and "__cplusplus" in directive:
                    skip_depth = depth
            elif directive.startswith("endif"):
                if skip_depth == depth:
                    skip_depth = 0
                depth -= 1
            elif skip_depth == 0:
                m = _DEFINE.match(s)
                if m and m.group(2) and "(" not in m.group(1):
                    out.append(f"#define {m.group(1)} ...")
            continue
        if skip_depth or not s:
            continue
        out.append(_ARRAY_MACRO.sub("[...]", line.rstrip()))
    return "\n".join(out) + "\n"


def find_prefixes(c_dir: Path | str) -> list[str]:
    """Prefixes of the generated variants in ``c_dir``: each ``p.h`` with ``p.c`` and ``p_tables.c``."""
    c_dir = Path(c_dir)
    out = []
    for h in sorted(c_dir.glob("*.h")):
        p = h.stem
        if (c_dir / f"{p}.c").is_file() and (c_dir / f"{p}_tables.c").is_file():
            out.append(p)
    return out


# --- build ----------------------------------------------------------------------

def run_tool(cmd: Sequence[str], what: str) -> subprocess.CompletedProcess:
    """Run a compiler or binary utility; a non-zero exit is a :class:`CBuildError` with its diagnostics."""
    try:
        proc = subprocess.run(list(cmd), capture_output=True, text=True, stdin=subprocess.DEVNULL)
    except OSError as exc:
        raise CBuildError(f"cannot run {cmd[0]!r} ({what}): {exc.strerror or exc}") from None
    if proc.returncode != 0:
        diag = (proc.stderr or proc.stdout).strip().splitlines()
        shown = "\n".join(diag[:30]) + ("\n..." if len(diag) > 30 else "")
        raise CBuildError(f"{cmd[0]} failed with exit status {proc.returncode} ({what}):\n{shown}")
    return proc


def build_output(out: Path, cmd: Sequence[str], what: str) -> Path:
    """``cmd -o <temp>`` then rename to ``out`` (a cache entry appears whole or not at all); ``out`` when it exists."""
    out = Path(out)
    if out.is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{out.name}.", dir=out.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        run_tool([*cmd, "-o", str(tmp)], what)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


def _compiler_id(cc: str) -> str:
    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, stdin=subprocess.DEVNULL)
    except OSError as exc:
        raise CBuildError(f"C compiler {cc!r} not found: {exc.strerror or exc}") from None
    if proc.returncode != 0:
        raise CBuildError(f"{cc} --version failed with exit status {proc.returncode}")
    return proc.stdout.strip()


def build_module(c_dir: Path | str, *, prefixes: list[str] | None = None,
                 build_root: Path | str = DEFAULT_BUILD_ROOT, cc: str | None = None,
                 extra_flags: tuple[str, ...] = (), extra_sources: Sequence[ExtraSource] = ()) -> ModuleType:
    """Compile the generated C in ``c_dir`` into an extension module and load it.

    The module lives in ``build_root/<sha256>/``, the hash taken over the
    sources, headers, cdef, flags, compiler identity, cffi and Python ABI;
    an existing build with the same hash is reused.

    Parameters
    ----------
    c_dir : path
        Folder holding ``<prefix>.h``, ``<prefix>.c``, ``<prefix>_tables.h``
        and ``<prefix>_tables.c`` for one or more prefixes.
    prefixes : list of str, optional
        Which prefixes to include (default: all found, :func:`find_prefixes`).
    build_root : path
        Cache folder (default ``./build/cffi``).
    cc : str, optional
        C compiler (default ``$CC`` or ``cc``).
    extra_flags : tuple of str
        Appended to the flags for the generated sources (part of the key).
    extra_sources : sequence of ExtraSource
        Verifier-side C compiled and linked into the same module, its
        ``cdef`` added to the generated headers' (part of the key when
        given; without them the key, and so the cache, is what it was).

    Returns
    -------
    module
        With ``.ffi`` and ``.lib`` (functions and macros of every prefix).

    Raises
    ------
    CBuildError
        When the compiler is missing or fails (its diagnostics are in the
        message), or the module cannot be loaded.
    FileNotFoundError
        When ``c_dir`` holds no generated variant.
    """
    c_dir = Path(c_dir).resolve()
    build_root = Path(build_root).resolve()
    prefixes = find_prefixes(c_dir) if prefixes is None else list(prefixes)
    if not prefixes:
        raise FileNotFoundError(f"{c_dir}: no generated C (<prefix>.h, .c and _tables.c)")
    cc = cc or os.environ.get("CC") or "cc"

    headers, sources, cdefs = _read_generated(c_dir, prefixes)
    extras = tuple(extra_sources)
    extra_text = _read_extras(extras)
    cdef = "".join(cdefs) + "".join(e.cdef for e in extras)
    flags = OPT_FLAGS + STRICT_FLAGS + tuple(extra_flags)
    ext = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    key = {
        "builder": BUILDER_VERSION,
        "files": {n: hashlib.sha256(b).hexdigest() for n, b in sorted({**headers, **sources}.items())},
        "cdef": cdef,
        "flags": flags,
        "cc": [cc, _compiler_id(cc)],
        "cffi": cffi.__version__,
        "python": [sys.version, ext],
    }
    if extras:
        key["extra"] = [{"name": e.name, "sha256": hashlib.sha256(extra_text[e.name]).hexdigest(),
                         "defines": list(e.defines), "cdef": e.cdef} for e in extras]
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()
    module_name = f"_gpc_{digest[:16]}"
    final_dir = build_root / digest
    so_path = final_dir / f"{module_name}{ext}"
    if not so_path.is_file():
        _compile(c_dir, prefixes, cdef, flags, cc, module_name, ext, build_root, final_dir, extras)
    return _load(module_name, so_path)


def _read_generated(c_dir: Path, prefixes: list[str]) -> tuple[dict[str, bytes], dict[str, bytes], list[str]]:
    """(headers, sources, one cdef per prefix) of the generated C: the bytes that go into the build and its key."""
    headers, sources, cdefs = {}, {}, []
    for p in prefixes:
        for name in (f"{p}.h", f"{p}_tables.h"):
            path = c_dir / name
            if path.is_file():
                headers[name] = path.read_bytes()
        for name in (f"{p}.c", f"{p}_tables.c"):
            path = c_dir / name
            try:
                sources[name] = path.read_bytes()
            except OSError as exc:
                raise CBuildError(f"cannot read {path}: {exc.strerror or exc}") from None
        if f"{p}.h" not in headers:
            raise CBuildError(f"{c_dir / (p + '.h')}: missing public header")
        cdefs.append(cdef_from_header(headers[f"{p}.h"].decode("utf-8")))
    return headers, sources, cdefs


def _read_extras(extras: tuple[ExtraSource, ...]) -> dict[str, bytes]:
    """The verifier-side sources' bytes by name; CBuildError on names that are not unique and plain."""
    names = [e.name for e in extras]
    if len(set(names)) != len(names) or any(not re.fullmatch(r"[A-Za-z0-9_.-]+", n) for n in names):
        raise CBuildError(f"extra sources need unique plain names (got {names})")
    extra_text = {}
    for e in extras:
        try:
            extra_text[e.name] = Path(e.source).read_bytes()
        except OSError as exc:
            raise CBuildError(f"cannot read {e.source}: {exc.strerror or exc}") from None
    return extra_text


def _compile(c_dir: Path, prefixes: list[str], cdef: str, flags: tuple[str, ...], cc: str,
             module_name: str, ext: str, build_root: Path, final_dir: Path,
             extras: tuple[ExtraSource, ...] = ()) -> None:
    build_root.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=".tmp-", dir=build_root))
    try:
        ffi = cffi.FFI()
        try:
            ffi.cdef(cdef)
        except cffi.CDefError as exc:
            raise CBuildError(f"cffi cannot parse the cdef taken from the headers: {exc}") from None
        ffi.set_source(module_name, "".join(f'#include "{p}.h"\n' for p in prefixes)
                       + "".join(e.cdef for e in extras))
        wrapper = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()):
            ffi.emit_c_code(wrapper)
        wrapper_c = work / f"{module_name}.c"
        wrapper_c.write_text(wrapper.getvalue())
        include = sysconfig.get_paths()["include"]
        objects = []
        for p in prefixes:
            for name in (f"{p}.c", f"{p}_tables.c"):
                obj = work / f"{name}.o"
                run_tool([cc, *flags, "-fPIC", "-I", str(c_dir), "-c", str(c_dir / name), "-o", str(obj)],
                     f"compiling {c_dir / name}")
                objects.append(str(obj))
        for e in extras:
            obj = work / f"extra-{e.name}.o"
            src = Path(e.source).resolve()
            run_tool([cc, *flags, *e.defines, "-fPIC", "-I", str(c_dir), "-c", str(src), "-o", str(obj)],
                     f"compiling {src}")
            objects.append(str(obj))
        wobj = work / f"{module_name}.o"
        run_tool([cc, "-O2", "-ffp-contract=off", "-fPIC", "-fno-strict-aliasing", "-I", include,
              "-I", str(c_dir), "-c", str(wrapper_c), "-o", str(wobj)], "compiling the cffi wrapper")
        run_tool([cc, "-shared", str(wobj), *objects, "-o", str(work / f"{module_name}{ext}")],
             "linking the extension")
        try:
            os.rename(work, final_dir)
        except OSError:
            if not (final_dir / f"{module_name}{ext}").is_file():  # not a concurrent twin build
                raise
        else:
            work = None
    finally:
        if work is not None:
            shutil.rmtree(work, ignore_errors=True)


def _load(module_name: str, so_path: Path) -> ModuleType:
    if so_path in _loaded:
        return _loaded[so_path]
    spec = importlib.util.spec_from_file_location(module_name, so_path)
    if spec is None or spec.loader is None:
        raise CBuildError(f"cannot load {so_path}")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except ImportError as exc:
        raise CBuildError(f"cannot load {so_path}: {exc}") from None
    _loaded[so_path] = module
    return module
