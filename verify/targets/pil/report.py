"""Per-target processor-in-the-loop report: bit-exact or the first mismatch, sizes, stack, instructions per step."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from verify.targets.arm import ToolNotFoundError
from verify.targets.expected import first_mismatch, twin_outputs
from verify.targets.runner_io import RunnerError, RunnerOutputs, encode_stimulus
from verify.binding.cbuild import CBuildError
from verify.targets.pil.lines import lines_run
from verify.targets.pil.build import DEFAULT_WORK_DIR, PIL_OPT_FLAGS, build_pil
from verify.targets.pil.run import DEFAULT_TIMEOUT, run_image
from verify.targets.pil.targets import DEFAULT_TARGETS, Target, get_target

__all__ = ["PilReport", "PilTargetReport", "pil_report"]


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


@dataclass(frozen=True)
class PilTargetReport:
    """One target's result. ``error`` is set when the build or the run failed (then the other figures may be None)."""

    target: str
    machine: str
    fpu: str
    numeric_type: str
    samples: int
    cpu_flags: tuple[str, ...] = ()
    mismatch: str | None = None
    error: str | None = None
    objects: dict = field(default_factory=dict)             # object -> SectionSizes
    step_stack: int | None = None                            # -fstack-usage of the step's own frame
    step_stack_kind: str | None = None
    step_stack_measured: int | None = None                   # high-water mark over the run, callees included
    step_callees: tuple[str, ...] = ()
    instructions: tuple[int, float, int] | None = None       # min, mean, max per step
    seconds: float | None = None
    code_lines: tuple[int, ...] = ()                         # lines of <prefix>.c with instructions in this image
    lines_run: tuple[int, ...] = ()                          # those the run executed (the target's own coverage)

    @property
    def bit_exact(self) -> bool:
        return self.error is None and self.mismatch is None

    @property
    def sizes(self):
        """text/rodata/data/bss of the controller's objects together (None without a build)."""
        tot = None
        for s in self.objects.values():
            tot = s if tot is None else tot + s
        return tot

    def as_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "objects"}
        d["objects"] = {k: asdict(v) for k, v in self.objects.items()}
        s = self.sizes
        d["sizes"] = None if s is None else asdict(s)
        d["bit_exact"] = self.bit_exact
        d["step_callees"] = list(self.step_callees)
        d["cpu_flags"] = list(self.cpu_flags)
        d["instructions"] = None if self.instructions is None else list(self.instructions)
        d["code_lines"], d["lines_run"] = list(self.code_lines), list(self.lines_run)
        return d


@dataclass(frozen=True)
class PilReport:
    """The PIL result of one generated controller on several targets."""

    prefix: str
    numeric_type: str
    samples: int
    flags: tuple[str, ...]
    targets: tuple[PilTargetReport, ...]

    @property
    def ok(self) -> bool:
        """Every target built, ran and agreed with the twin bit for bit."""
        return all(t.bit_exact for t in self.targets)

    def __getitem__(self, name: str) -> PilTargetReport:
        for t in self.targets:
            if t.target == name or t.machine == name:
                return t
        raise KeyError(name)

    def as_dict(self) -> dict:
        return {"prefix": self.prefix, "numeric_type": self.numeric_type, "samples": self.samples,
                "flags": list(self.flags), "ok": self.ok, "targets": [t.as_dict() for t in self.targets]}

    def format(self) -> str:
        """A Markdown table: one row per target."""
        lines = [f"Processor-in-the-loop of {self.prefix} ({self.numeric_type}, {self.samples} samples; "
                 f"arm-none-eabi-gcc {' '.join(self.flags)}, qemu-system-arm; instructions, not cycles)", "",
                 "| target | machine | FPU | result | text | rodata | data | bss | step stack [B] (own / measured) "
                 "| instructions per step (min / mean / max) |",
                 "| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for t in self.targets:
            if t.error is not None:
                result = f"failed: {t.error}"
            elif t.mismatch is not None:
                result = f"MISMATCH: {t.mismatch}"
            else:
                result = "bit-exact"
            s = t.sizes
            sz = ["-"] * 4 if s is None else [str(s.text), str(s.rodata), str(s.data), str(s.bss)]
            st = "-" if t.step_stack is None else (
                f"{t.step_stack} ({t.step_stack_kind}) / "
                f"{'-' if t.step_stack_measured is None else t.step_stack_measured}")
            ins = "-" if t.instructions is None else (
                f"{t.instructions[0]} / {t.instructions[1]:.1f} / {t.instructions[2]}")
            lines.append(f"| {t.target} | {t.machine} | {t.fpu} | {result} | {' | '.join(sz)} | {st} | {ins} |")
        return "\n".join(lines) + "\n"


def pil_report(c_dir: Path | str, prefix: str, numeric_type: str, targets: Sequence[str | Target] = DEFAULT_TARGETS,
               *, vectors: Mapping[str, np.ndarray], twin=None, expected: RunnerOutputs | None = None,
               u0: float = 0, y0: float = 0, count: bool = True, work_dir: Path | str = DEFAULT_WORK_DIR,
               timeout: float = DEFAULT_TIMEOUT) -> PilReport:
    """Run the generated C of ``prefix`` on each target under QEMU and compare it with the twin bit for bit.

    Parameters
    ----------
    c_dir : path
        Folder of the generated C (checked to declare ``numeric_type``).
    prefix : str
        Its prefix.
    numeric_type : {"float32", "float64", "fixed"}
        The real type of the C.
    targets : sequence
        Target names (default: all four, :data:`verify.targets.pil.targets.DEFAULT_TARGETS`).
    vectors : mapping
        ``{"y": ..., "tau": ..., "new": ..., "r": ...}``, one entry per sample
        (fixed point: y and r in counts, as recorded by a SIL run).
    twin : codegen.law.gpc.GpcController or codegen.law.gpc_fixed.FixedGpcController, optional
        The reference, stepped here on the vectors (reset to ``(u0, y0)``).
    expected : RunnerOutputs, optional
        Or the reference's outputs and states already computed (e.g. recorded
        in a SIL run); one of ``twin`` and ``expected`` is required.
    u0, y0 : float, or int counts for fixed point
        The reset before the first sample (fixed point:
        ``verify.binding.numeric.codec_of(twin).u_arg(u0)`` and ``.y_arg(y0)``).
    count : bool
        Count instructions per step (needs the host compiler for the plugin).
    work_dir : path
        Build cache.
    timeout : float
        Seconds per QEMU run.

    Returns
    -------
    PilReport
        A build or run failure of one target is that target's ``error``; the
        other targets still run.

    Raises
    ------
    ToolNotFoundError
        When a tool is missing (the caller decides between skip and failure).
    ValueError
        On neither ``twin`` nor ``expected``, or vectors of different lengths.
    """
    if (twin is None) == (expected is None):
        raise ValueError("give exactly one of twin and expected")
    y, tau, new, r = (np.asarray(vectors[k]) for k in ("y", "tau", "new", "r"))
    if expected is None:
        expected = twin_outputs(twin, y, tau, new, r, u0=u0, y0=y0, state=True)
    if expected.real != numeric_type:
        raise ValueError(f"the reference is {expected.real}, not {numeric_type}")
    word = 8 * expected.u.dtype.itemsize if numeric_type == "fixed" else None
    stim = encode_stimulus(y, tau, new, r, u0=u0, y0=y0, real=numeric_type, state=expected.state is not None,
                           word=word)
    inputs = {"y": y, "tau": tau, "new": new, "r": r}
    rows = []
    for t in map(get_target, targets):
        base = {"target": t.name, "machine": t.machine, "fpu": t.fpu, "numeric_type": numeric_type,
                "samples": len(y), "cpu_flags": t.cpu_flags}
        try:
            b = build_pil(c_dir, prefix, t, numeric_type, work_dir)
        except ToolNotFoundError:
            raise
        except (CBuildError, RunnerError) as exc:
            rows.append(PilTargetReport(**base, error=f"build: {_one_line(exc)}"))
            continue
        built = {"objects": dict(b.objects), "step_stack": b.step_stack, "step_stack_kind": b.step_stack_kind,
                 "step_callees": b.step_callees}
        try:
            run = run_image(b, stim, count=count, timeout=timeout, work_dir=work_dir, trace=count)
        except ToolNotFoundError:
            raise
        except (CBuildError, RunnerError) as exc:
            rows.append(PilTargetReport(**base, **built, error=f"run: {_one_line(exc)}"))
            continue
        msg = first_mismatch(run.outputs, expected, inputs, names=(t.name, "twin"))
        code, ran = (lines_run(b.elf, f"{prefix}.c", run.executed) if run.executed is not None
                     else (frozenset(), frozenset()))
        rows.append(PilTargetReport(**base, **built, mismatch=msg, step_stack_measured=run.step_stack_measured,
                                    instructions=run.instruction_stats, seconds=run.seconds,
                                    code_lines=tuple(sorted(code)), lines_run=tuple(sorted(ran))))
    return PilReport(prefix, numeric_type, len(y), PIL_OPT_FLAGS, tuple(rows))
