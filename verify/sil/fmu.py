"""SIL through an FMU: the .fmu of ``codegen fmu`` loaded by FMPy and stepped sample by sample in the SIL's loop.

The FMU is an independent importer's view of the generated C: FMPy reads
its modelDescription.xml, loads its binary and calls the FMI functions.
:class:`FmuStepper` puts it on the controller interface of
:func:`verify.sil.loop.run_loop`, so it runs in exactly the loop
:func:`verify.sil.loop.run_sil` runs the C in (same plant, network, faults
and tick order), and :func:`compare_fmu_sil` then compares its outputs (u,
status, row) and the plant's output with that SIL run bit for bit.

FMPy is a test dependency (``pip install -e '.[test]'``); of the tool, only this module imports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codegen.base.config import Config
from codegen.law.gpc import STATUS_SATURATED

from verify.binding.twin import VerifyError
from verify.sil.loop import LoopRun, SilRun, make_plant, run_loop
from verify.sil.scenarios import Scenario

__all__ = ["FmuLog", "FmuStepper", "FmuComparison", "run_fmu_loop", "sil_volts", "compare_fmu_sil"]


def _fmpy():
    try:
        import fmpy  # noqa: F401
    except ImportError:
        raise VerifyError("the FMU check needs FMPy: pip install fmpy (it is in the test extra)") from None
    return fmpy


@dataclass
class FmuLog:
    """The FMU's log messages: ``(status, category, message)`` each, in order."""

    messages: list[tuple[int, str, str]] = field(default_factory=list)

    def text(self) -> str:
        return "\n".join(m for _, _, m in self.messages)


class FmuStepper:
    """An FMU (FMI 2.0 or 3.0 co-simulation) through FMPy, on :func:`verify.sil.loop.run_loop`'s interface.

    ``start()`` instantiates it and runs its initialisation (start time 0); ``step(y, tau, new, r)``
    sets the four inputs, calls ``doStep(k T, T)`` and returns ``(u, saturated, row)``;
    ``finish()`` terminates and frees it and returns the status words. ``fmu`` is FMPy's slave
    object (``FMU2Slave`` or ``FMU3Slave``) while it runs.

    Parameters
    ----------
    path : Path or str
        The .fmu file.
    unzip_dir : Path or str
        An empty folder to extract it into.
    """

    def __init__(self, path: Path | str, unzip_dir: Path | str):
        _fmpy()
        from fmpy import extract, read_model_description

        self.path = Path(path)
        self.md = read_model_description(str(path))
        self.unzip_dir = extract(str(path), str(unzip_dir))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.fmi = 2 if self.md.fmiVersion == "2.0" else 3
        self.T = float(self.md.defaultExperiment.stepSize)
        self.log = FmuLog()
        self.fmu = None
        self._status: list[int] = []

    # --- the FMU's life ----------------------------------------------------------------------

    def instantiate(self):
        """Instantiate the FMU with a logger that records into :attr:`log`; returns FMPy's slave."""
        if self.fmi == 2:
            from ctypes import byref

            from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                                   fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
            from fmpy.logging import addLoggerProxy

            def logger(env, name, status, category, message):
                self.log.messages.append((int(status), category.decode(), message.decode()))

            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(logger)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(byref(cb))  # formats the variadic message in C
            self._callbacks = cb  # kept alive while the FMU runs
            fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                            modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="gpc")
            fmu.instantiate(callbacks=cb)
        else:
            from fmpy.fmi3 import FMU3Slave

            def log_message(env, status, category, message):
                self.log.messages.append((int(status), category.decode(), message.decode()))

            fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                            modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="gpc")
            fmu.instantiate(logMessage=log_message)
        self.fmu = fmu
        return fmu

    def initialize(self, start_time: float = 0.0) -> None:
        """Initialisation mode in and out (FMI 2.0: after setupExperiment)."""
        if self.fmi == 2:
            self.fmu.setupExperiment(startTime=start_time)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=start_time)
        self.fmu.exitInitializationMode()

    def set(self, **values) -> None:
        """Set variables by name, each with its type's setter."""
        for name, value in values.items():
            vr, kind = [self.vr[name]], self.types[name]
            if kind in ("Real", "Float64"):
                (self.fmu.setReal if self.fmi == 2 else self.fmu.setFloat64)(vr, [float(value)])
            elif kind == "Float32":
                self.fmu.setFloat32(vr, [float(value)])
            elif kind == "Boolean":
                self.fmu.setBoolean(vr, [bool(value)])
            elif kind == "Integer":
                self.fmu.setInteger(vr, [int(value)])
            elif kind == "UInt16":
                self.fmu.setUInt16(vr, [int(value)])
            else:
                raise VerifyError(f"{self.path}: {name} has the type {kind}, which the check does not set")

    def get(self, name: str):
        """The value of one variable."""
        vr, kind = [self.vr[name]], self.types[name]
        getter = {"Real": "getReal", "Integer": "getInteger", "Boolean": "getBoolean", "Float32": "getFloat32",
                  "Float64": "getFloat64", "UInt16": "getUInt16", "UInt32": "getUInt32"}[kind]
        return getattr(self.fmu, getter)(vr)[0]

    # --- run_loop's controller interface --------------------------------------------------------

    def start(self) -> None:
        self.instantiate()
        self.initialize(0.0)
        self._k = 0
        self._status = []

    def step(self, y, tau: int, new: bool, r):
        self.set(y=y, r=r, tau=tau, new_measurement=new)
        self.fmu.doStep(self._k * self.T, self.T)  # k T, not a running sum: the master's time is exact
        self._k += 1
        u, status, row = self.get("u"), int(self.get("status")), int(self.get("row"))
        self._status.append(status)
        return u, bool(status & STATUS_SATURATED), row

    def finish(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        self.fmu = None
        return {"status": np.asarray(self._status, dtype=np.int64)}, None


def run_fmu_loop(path: Path | str, unzip_dir: Path | str, cfg: Config, sc: Scenario, *, real) -> LoopRun:
    """Scenario ``sc`` in closed loop with the FMU at ``path``, stepped by FMPy, on the SIL's plant of ``cfg``.

    ``real`` is the controller's input type as :func:`verify.sil.loop.run_loop` rounds y and r
    (``numpy.float32`` for a float32 variant; ``numpy.float64`` otherwise, a fixed-point FMU
    converting the physical values itself). ``states["status"]`` holds the status words.
    """
    m = cfg.model
    return run_loop(FmuStepper(path, unzip_dir), make_plant(cfg), sc, u0=m.u0, y0=m.y0, real=real)


def sil_volts(sil: SilRun, frac_u: int | None = None) -> np.ndarray:
    """The SIL's commands in volts as float64 (a fixed-point run's counts times 2^-frac_u, exactly)."""
    u = sil.outputs["u"]
    if frac_u is None:
        return u.astype(np.float64)
    return np.array([math.ldexp(int(c), -frac_u) for c in u], dtype=np.float64)


@dataclass(frozen=True)
class FmuComparison:
    """The FMU's closed loop against the SIL's, sample by sample.

    ``first`` is None when every u (as binary64 bits), status word, row and plant output agree
    over all ``n`` samples; else ``(k, quantity, FMU value, SIL value)`` of the first difference.
    """

    n: int
    first: tuple[int, str, str, str] | None

    @property
    def bit_exact(self) -> bool:
        return self.first is None

    def text(self) -> str:
        if self.first is None:
            return f"FMU and SIL agree bit for bit over {self.n} samples (u, status, row, y)"
        k, what, a, b = self.first
        return f"FMU and SIL differ at sample {k}: {what} is {a} through the FMU, {b} in the SIL"


def compare_fmu_sil(fmu: LoopRun, sil: SilRun, frac_u: int | None = None) -> FmuComparison:
    """Compare the FMU's loop with the SIL's bit for bit (see :class:`FmuComparison`).

    Parameters
    ----------
    fmu : LoopRun
        :func:`run_fmu_loop`'s run.
    sil : SilRun
        :func:`verify.sil.loop.run_sil` of the same C, scenario and config.
    frac_u : int, optional
        FRAC_U of a fixed-point variant (its SIL records counts).
    """
    n = sil.n
    if fmu.u.size != n:
        return FmuComparison(n, (min(fmu.u.size, n), "the run's length", str(fmu.u.size), str(n)))
    quantities = (
        ("u", fmu.u.astype(np.float64).view(np.uint64), sil_volts(sil, frac_u).view(np.uint64)),
        ("status", fmu.states["status"], sil.outputs["status"].astype(np.int64)),
        ("row", fmu.rows.astype(np.int64), sil.outputs["row"].astype(np.int64)),
        ("the plant's y", fmu.y.view(np.uint64), sil.y.view(np.uint64)),
    )
    first = None
    for name, a, b in quantities:
        bad = np.flatnonzero(a != b)
        if bad.size and (first is None or bad[0] < first[0]):
            k = int(bad[0])
            if a.dtype == np.uint64:
                fa, fb = (float(np.asarray(v, dtype=np.uint64).view(np.float64)) for v in (a[k], b[k]))
                first = (k, name, fa.hex(), fb.hex())
            else:
                first = (k, name, str(int(a[k])), str(int(b[k])))
    return FmuComparison(n, first)
