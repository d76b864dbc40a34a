"""The instrumented builds of the host runner for structural coverage: tool lookup, content-addressed builds, runner invocations."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

from verify.binding.cbuild import STRICT_FLAGS, CBuildError, run_tool
from verify.targets.arm import RUNNER_SOURCE, ToolNotFoundError, header_is_buffered, header_value_size, run_runner
from verify.targets.runner_io import RunnerOutputs

__all__ = ["BASE_FLAGS", "BRANCH_FLAGS", "DEFAULT_WORK_DIR", "MCDC_FLAGS", "build_instrumented", "clean_env",
           "find_coverage_tool", "gcov_for", "run_instrumented", "source_lines", "tool_version"]

DEFAULT_WORK_DIR = Path("build") / "structural"
BUILDER_VERSION = 1  # part of the cache key: bump when the recipe changes

# -O0 on purpose (verify.coverage.structural's docstring); -ffp-contract=off as in every build of the generated C.
BASE_FLAGS = ("-O0", "-std=c99", "-ffp-contract=off")
BRANCH_FLAGS = (*BASE_FLAGS, "--coverage")
MCDC_FLAGS = (*BASE_FLAGS, "-fprofile-instr-generate", "-fcoverage-mapping", "-fcoverage-mcdc")

_PACKAGES = {
    "gcc": "gcc", "gcov": "gcc",
    "clang-19": "clang-19", "llvm-profdata-19": "llvm-19", "llvm-cov-19": "llvm-19",
}
_RUNNER_OBJ = "runner-main"  # not a C identifier, so never a generated file's stem


def find_coverage_tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pkg = _PACKAGES.get(name) or _PACKAGES.get(re.sub(r"-\d+$", "", name))
        hint = f"; install it with `apt-get install {pkg}`" if pkg else ""
        raise ToolNotFoundError(f"{name} is not installed (not found on PATH){hint}")
    return path


def tool_version(path: str, what: str) -> str:
    out = run_tool([path, "--version"], f"asking the version of {what}").stdout.strip()
    lines = [s.strip() for s in out.splitlines() if s.strip()]
    # llvm tools print a banner line first; keep the one with the version.
    for s in lines:
        if re.search(r"\d+\.\d+", s):
            return s
    return lines[0] if lines else what


def gcov_for(gcc_path: str) -> str:
    """The gcov of the same GCC (``gcc-12`` → ``gcov-12``)."""
    p = Path(gcc_path)
    m = re.fullmatch(r"(.*-)?gcc(-\d+(?:\.\d+)*)?", p.name)
    name = f"{(m.group(1) or '') if m else ''}gcov{(m.group(2) or '') if m else ''}"
    cand = p.with_name(name)
    return str(cand) if cand.is_file() else find_coverage_tool(name)


def build_instrumented(cc_path: str, cc_id: str, flags: tuple[str, ...], instrumented_link: tuple[str, ...],
                       c_dir: Path, prefix: str, real: str, work_dir: Path, tag: str) -> Path:
    """Compile runner + generated C, one object per source, in a content-addressed folder; the folder."""
    files = [c_dir / f"{prefix}{s}" for s in (".h", ".c", "_tables.h", "_tables.c")]
    real_size = header_value_size(c_dir, prefix) if real == "fixed" else 4 if real == "float32" else 8
    defines = (f"-DGPC_PREFIX={prefix}", f'-DGPC_HEADER="{prefix}.h"', f"-DGPC_REAL_SIZE={real_size}",
               f"-DGPC_BUFFERED={int(header_is_buffered(c_dir, prefix))}")
    # The objects record the sources' absolute paths (gcov notes, LLVM coverage mapping): part of the key.
    key = {"builder": BUILDER_VERSION, "tag": tag, "flags": [*flags, *STRICT_FLAGS, *defines], "cc": cc_id,
           "c_dir": str(c_dir),
           "files": {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in [*files, RUNNER_SOURCE]}}
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()
    out = work_dir / f"{prefix}-{real}-{tag}-{digest[:16]}"
    if (out / "runner").is_file():
        return out
    work_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=work_dir))
    try:
        common = (*STRICT_FLAGS, *defines, "-I", str(c_dir))
        # The runner itself is built without instrumentation: only the generated files are measured.
        run_tool([cc_path, *BASE_FLAGS, *common, "-c", str(RUNNER_SOURCE), "-o", str(tmp / f"{_RUNNER_OBJ}.o")],
                 f"compiling the runner for {prefix} ({tag})")
        objs = [tmp / f"{_RUNNER_OBJ}.o"]
        for src in (files[1], files[3]):
            obj = tmp / f"{src.stem}.o"
            run_tool([cc_path, *flags, *common, "-c", str(src), "-o", str(obj)], f"compiling {src} ({tag})")
            objs.append(obj)
        try:
            run_tool([cc_path, *instrumented_link, *map(str, objs), "-o", str(tmp / "runner")],
                     f"linking the {tag} runner for {prefix}")
        except CBuildError as exc:
            if "clang_rt.profile" in str(exc):
                raise ToolNotFoundError(f"the clang profile run-time is missing ({exc}); install it with "
                                        "`apt-get install libclang-rt-19-dev`") from None
            raise
        try:
            os.rename(tmp, out)
        except OSError:
            if not (out / "runner").is_file():  # lost a race to a complete build: use that one
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def run_instrumented(binary: Path, stim: bytes, env: dict[str, str], timeout: float) -> RunnerOutputs:
    return run_runner([str(binary)], stim, timeout, env)


def clean_env() -> dict[str, str]:
    env = dict(os.environ)
    for k in ("GCOV_PREFIX", "GCOV_PREFIX_STRIP", "LLVM_PROFILE_FILE"):
        env.pop(k, None)
    return env


def source_lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8", errors="replace").splitlines()
