"""Processor-in-the-loop: the generated C bare-metal on Cortex-M0/M3/M4F/M7 under qemu-system-arm, bit-exact with the twin.

The stimulus/response runner of :mod:`verify.targets.arm` (``verify/runner/runner.c``)
is linked with a minimal start-up (vector table, reset handler, FPU enable,
semihosting argv and exit status) and newlib-nano/rdimon, so that its stdio
file I/O reads the stimulus and writes the response through semihosting.
The responses decode into :class:`verify.targets.arm.RunnerOutputs`, compared with
:func:`verify.targets.arm.twin_outputs` by :func:`verify.targets.arm.first_mismatch`. Per
target also: the controller objects' sections, the step's stack (its own
frame from ``-fstack-usage`` and the measured high-water mark) and the
instructions per step, counted by a small TCG plugin (``insn_count.c``).
A fixed-point variant runs the same way, on counts (see :mod:`verify.targets.arm`):
its y, r, u0 and y0 are integers of its formats, its twin
:class:`codegen.law.gpc_fixed.FixedGpcController`.

Modules: :mod:`.targets` (the target table), :mod:`.build` (images, plugin,
cache), :mod:`.run` (QEMU runs), :mod:`.report` (:func:`pil_report`).
"""

from verify.targets.pil.build import DEFAULT_WORK_DIR, PilBuild, build_pil, build_plugin
from verify.targets.pil.report import PilReport, PilTargetReport, pil_report
from verify.targets.pil.run import DEFAULT_TIMEOUT, PilRun, run_image, run_pil, run_pil_measured
from verify.targets.pil.targets import DEFAULT_TARGETS, TARGETS, Target, get_target

__all__ = [
    "DEFAULT_TARGETS",
    "DEFAULT_TIMEOUT",
    "DEFAULT_WORK_DIR",
    "TARGETS",
    "PilBuild",
    "PilReport",
    "PilRun",
    "PilTargetReport",
    "Target",
    "build_pil",
    "build_plugin",
    "get_target",
    "pil_report",
    "run_image",
    "run_pil",
    "run_pil_measured",
]
