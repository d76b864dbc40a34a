"""One set of OpenBLAS kernels on every x86-64 machine, so that a design is the same file everywhere.

OpenBLAS (numpy's and scipy's wheels) picks its compute kernels by the CPU it runs on: on a CPU with
AVX-512 it takes its SkylakeX kernels, elsewhere its Haswell (AVX2) ones, and the two sum in another
order. The last bits of a least-squares fit over 10⁵ rows (identification) or of a matrix exponential
(the simulator's tables) then differ, and so do the identified config, the C designed on it and a
campaign's tables. ``OPENBLAS_CORETYPE=Haswell`` asks for the AVX2 kernels on every CPU that has
AVX2 and FMA (the Intel and AMD cores of the last ten years), as MKL_CBWR does for MKL. It must be in
the environment before OpenBLAS loads, so ``codegen``'s package init calls this before anything
imports numpy. A value the user set, the empty string included (OpenBLAS's own choice), is kept.
See docs/decisions.md#reproducible-blas.
"""

from __future__ import annotations

import os
import platform
import sys

CORETYPE = "Haswell"
_NEEDED_FLAGS = frozenset({"avx2", "fma"})


def _cpu_flags(cpuinfo: str = "/proc/cpuinfo") -> frozenset[str]:
    try:
        with open(cpuinfo, encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.partition(":")[2].split())
    except OSError:
        pass
    return frozenset()


def pin_openblas_kernels(environ: dict | None = None) -> str | None:
    """Set OPENBLAS_CORETYPE for this process and its children; return the value it now has.

    Nothing is set when the user set it, when numpy is already loaded (too late to choose),
    off Linux x86-64 (no flags to read) or on a CPU without AVX2 and FMA.
    """
    env = os.environ if environ is None else environ
    if "OPENBLAS_CORETYPE" in env:
        return env["OPENBLAS_CORETYPE"]
    if "numpy" in sys.modules or sys.platform != "linux" or platform.machine() not in ("x86_64", "AMD64"):
        return None
    if not _NEEDED_FLAGS <= _cpu_flags():
        return None
    env["OPENBLAS_CORETYPE"] = CORETYPE
    return CORETYPE
