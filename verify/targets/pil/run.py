"""Processor-in-the-loop runs: the runner's bare-metal image under qemu-system-arm with semihosting, the same records in and out as on qemu-user.

The stimulus (:func:`verify.targets.arm.encode_stimulus`) is written to ``in.bin``
of a fresh temporary folder, QEMU runs there (``cwd``; semihosting opens
files relative to it) with ``-semihosting-config enable=on,target=native,
arg=pil,arg=in.bin,arg=out.bin``, and ``out.bin`` is decoded with
:func:`verify.targets.arm.decode_outputs`, so :func:`verify.targets.arm.first_mismatch`
compares it with :func:`verify.targets.arm.twin_outputs` as for the qemu-user runs.

With ``count=True`` the instruction-counting plugin (``insn_count.c``,
built with the host compiler) is loaded with the step's entry and return
addresses of the image: one count per step, the step's own instructions and
everything it calls. QEMU models no cycles; these are instructions.

Every run has a timeout: a hang is a :class:`verify.targets.arm.RunnerError` saying
so. A non-zero exit status is one too: 2 or 3 are the runner's (malformed
stimulus, I/O), 70 + n an exception n on the target (startup.c's handler).
"""

from __future__ import annotations

import subprocess
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from verify.targets.arm import header_value_size
from verify.targets.runner_io import RunnerError, RunnerOutputs, decode_outputs, encode_stimulus
from verify.targets.pil.build import DEFAULT_WORK_DIR, QEMU_SYSTEM_ARM, PilBuild, build_pil, build_plugin, find_tool
from verify.targets.pil.targets import Target

__all__ = ["DEFAULT_TIMEOUT", "PilRun", "run_image", "run_pil", "run_pil_measured"]

DEFAULT_TIMEOUT = 60.0  # s per QEMU run; 2,000 steps take well under a second
FAULT_STATUS = 70       # startup.c: exit status 70 + exception number
_EXCEPTIONS = {2: "NMI", 3: "HardFault", 4: "MemManage", 5: "BusFault", 6: "UsageFault", 11: "SVCall",
               12: "DebugMonitor", 14: "PendSV", 15: "SysTick"}
_RUNNER_STATUS = {2: "malformed stimulus", 3: "I/O error"}


@dataclass(frozen=True, eq=False)
class PilRun:
    """One run of a :class:`~verify.targets.pil.build.PilBuild` under QEMU.

    Attributes
    ----------
    outputs : RunnerOutputs
        Per-sample outputs (and state, when asked for), as from qemu-user.
    instructions : numpy.ndarray or None
        Instructions executed per step call (uint64), when counted.
    step_stack_measured : int or None
        Largest stack depth of a step call in bytes (probe.c's painted
        region), None when the image did not report it.
    step_stack_overflowed : bool
        Whether the whole probe region was used (the figure is a lower bound).
    seconds : float
        Wall time of the QEMU run.
    executed : frozenset of int or None
        Address of every instruction executed at least once, when traced.
    """

    build: PilBuild
    outputs: RunnerOutputs
    instructions: np.ndarray | None = field(default=None, repr=False)
    step_stack_measured: int | None = None
    step_stack_overflowed: bool = False
    seconds: float = 0.0
    executed: frozenset[int] | None = field(default=None, repr=False)  # addresses run (``trace=True``)

    @property
    def instruction_stats(self) -> tuple[int, float, int] | None:
        """(min, mean, max) instructions per step, or None when not counted."""
        if self.instructions is None or not len(self.instructions):
            return None
        a = self.instructions
        return int(a.min()), float(a.mean()), int(a.max())


def _explain(status: int) -> str:
    if status in _RUNNER_STATUS:
        return f"exit status {status} (runner: {_RUNNER_STATUS[status]})"
    if FAULT_STATUS < status < FAULT_STATUS + 16:
        n = status - FAULT_STATUS
        return f"exit status {status} (fault on the target: exception {n}, {_EXCEPTIONS.get(n, 'unexpected')})"
    return f"exit status {status}"


def _parse_counts(path: Path, what: str) -> np.ndarray:
    if not path.is_file():
        raise RunnerError(f"{what}: the instruction counter wrote no {path.name}")
    text = path.read_text().splitlines()
    if not text or not text[-1].startswith("end "):
        raise RunnerError(f"{what}: the instruction counter's output is incomplete (no end line)")
    bad = [ln for ln in text if ln.startswith(("nested", "unfinished"))]
    if bad:
        raise RunnerError(f"{what}: instruction counter: {'; '.join(bad)}")
    counts = np.array([int(v) for v in text[:-1]], dtype=np.uint64)
    if int(text[-1].split()[1]) != len(counts):
        raise RunnerError(f"{what}: instruction counter: {text[-1]!r} but {len(counts)} counts")
    return counts


def _parse_pcs(path: Path, what: str) -> frozenset[int]:
    """The executed instruction addresses the plugin wrote (``pcs=``), checked complete by its ``end`` line."""
    try:
        lines = path.read_text().split()
    except OSError:
        raise RunnerError(f"{what}: the instruction trace wrote no address list") from None
    if not lines or lines[-1] != "end":
        raise RunnerError(f"{what}: the instruction trace's address list is incomplete")
    return frozenset(int(a, 16) for a in lines[:-1])


def run_image(build: PilBuild, stimulus: bytes, *, count: bool = False, plugin: Path | str | None = None,
              timeout: float = DEFAULT_TIMEOUT, work_dir: Path | str = DEFAULT_WORK_DIR,
              qemu: str = QEMU_SYSTEM_ARM, extra_args: Sequence[str] = (), trace: bool = False) -> PilRun:
    """Run an image on a stimulus (the runner's binary format) under ``qemu-system-arm``.

    Parameters
    ----------
    build : PilBuild
        From :func:`verify.targets.pil.build.build_pil`.
    stimulus : bytes
        From :func:`verify.targets.arm.encode_stimulus`.
    count : bool
        Count the instructions of every step with the TCG plugin.
    trace : bool
        With ``count``: also record the address of every instruction executed (``PilRun.executed``).
    plugin : path, optional
        The plugin (default: :func:`~verify.targets.pil.build.build_plugin` in ``work_dir``).
    timeout : float
        Seconds before the run is stopped and reported as a hang.
    extra_args : sequence of str
        More QEMU arguments (e.g. ``-d exec`` tracing).

    Raises
    ------
    ToolNotFoundError
        When ``qemu-system-arm`` (or, with ``count``, the host compiler) is missing.
    RunnerError
        On a timeout, a non-zero exit status, or an unexpected response.
    """
    qemu_path = find_tool(qemu)
    if count and plugin is None:
        plugin = build_plugin(work_dir)
    what = f"{build.prefix} ({build.real}) on {build.target.name} ({build.target.machine})"
    with tempfile.TemporaryDirectory(prefix="pil-run-") as tmp_name:
        tmp = Path(tmp_name)
        (tmp / "in.bin").write_bytes(stimulus)
        cmd = [qemu_path, "-M", build.target.machine, "-nographic", "-monitor", "none", "-serial", "none",
               "-semihosting-config", "enable=on,target=native,arg=pil,arg=in.bin,arg=out.bin",
               "-kernel", str(build.elf)]
        if count:
            plugin = Path(plugin).resolve()
            if "," in str(plugin):
                raise RunnerError(f"{plugin}: QEMU's option syntax does not allow a comma in the plugin path")
            cmd += ["-plugin", f"{plugin},start=0x{build.step_address:x},stop=0x{build.return_address:x},"
                               f"out=insn.txt" + (",pcs=pcs.txt" if trace else "")]
        cmd += list(extra_args)
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, cwd=tmp, capture_output=True, stdin=subprocess.DEVNULL, timeout=timeout)
        except OSError as exc:
            raise RunnerError(f"cannot run {qemu!r}: {exc.strerror or exc}") from None
        except subprocess.TimeoutExpired:
            raise RunnerError(f"{what}: qemu-system-arm did not finish within {timeout:g} s "
                              "(the image hangs, or the machine is overloaded)") from None
        seconds = time.perf_counter() - t0
        console = (proc.stdout + proc.stderr).decode("utf-8", errors="replace")
        if proc.returncode != 0:
            tail = "; ".join(console.strip().splitlines()[-5:])
            raise RunnerError(f"{what}: {_explain(proc.returncode)}" + (f": {tail}" if tail else ""))
        out_path = tmp / "out.bin"
        if not out_path.is_file():
            raise RunnerError(f"{what}: the runner wrote no response")
        outputs = decode_outputs(out_path.read_bytes())
        counts = _parse_counts(tmp / "insn.txt", what) if count else None
        executed = _parse_pcs(tmp / "pcs.txt", what) if count and trace else None
    stack, full = None, False
    for line in console.splitlines():
        if line.startswith("pil: step stack "):
            v = line[len("pil: step stack "):].strip()
            full = v.startswith(">")
            stack = int(v.lstrip(">"))
    if counts is not None and len(counts) != len(outputs):
        raise RunnerError(f"{what}: {len(counts)} instruction counts for {len(outputs)} steps")
    return PilRun(build, outputs, counts, stack, full, seconds, executed)


def run_pil_measured(c_dir: Path | str, prefix: str, target: Target | str, y, tau, new, r, *, u0: float = 0,
                     y0: float = 0, state: bool = True, real: str | None = None, count: bool = True,
                     work_dir: Path | str = DEFAULT_WORK_DIR, timeout: float = DEFAULT_TIMEOUT,
                     extra_flags: Sequence[str] = ()) -> PilRun:
    """Build (cached) and run the generated C on a Cortex-M target; outputs, instructions per step and stack.

    Parameters as :func:`run_pil`; ``count`` loads the instruction counter.

    Returns
    -------
    PilRun
    """
    b = build_pil(c_dir, prefix, target, real, work_dir, extra_flags=extra_flags)
    word = 8 * header_value_size(c_dir, prefix) if b.real == "fixed" else None
    stim = encode_stimulus(y, tau, new, r, u0=u0, y0=y0, real=b.real, state=state, word=word)
    run = run_image(b, stim, count=count, timeout=timeout, work_dir=work_dir)
    n = len(np.asarray(y))
    if run.outputs.real != b.real or len(run.outputs) != n:
        raise RunnerError(f"runner answered {len(run.outputs)} {run.outputs.real} samples for {n} {b.real} inputs")
    return run


def run_pil(c_dir: Path | str, prefix: str, target: Target | str, y, tau, new, r, *, u0: float = 0,
            y0: float = 0, state: bool = True, real: str | None = None, work_dir: Path | str = DEFAULT_WORK_DIR,
            timeout: float = DEFAULT_TIMEOUT, extra_flags: Sequence[str] = ()) -> RunnerOutputs:
    """Recorded input vectors in, the bare-metal runner's outputs out: the generated C on a Cortex-M under QEMU.

    Parameters
    ----------
    c_dir : path
        Folder of the generated C.
    prefix : str
        Its prefix.
    target : Target or str
        ``"cortex-m4f"``, ``"cortex-m7"``, ``"cortex-m3"``, ``"cortex-m0"``
        (or the QEMU machine name), see :data:`verify.targets.pil.targets.TARGETS`.
    y, tau, new, r, u0, y0, state
        As :func:`verify.targets.arm.encode_stimulus` (fixed point: counts, the
        word taken from the header).
    real : {"float32", "float64", "fixed"}, optional
        Checked against the header (default: the header's).
    work_dir : path
        Build cache (default ``./build/pil``).
    timeout : float
        Seconds for the QEMU run.
    extra_flags : sequence of str
        Appended to the compile flags.

    Returns
    -------
    RunnerOutputs
        Compare with :func:`verify.targets.arm.twin_outputs` through :func:`verify.targets.arm.first_mismatch`.

    Raises
    ------
    ToolNotFoundError, CBuildError, RunnerError, FileNotFoundError, ValueError
        See :func:`verify.targets.pil.build.build_pil` and :func:`run_image`.

    Examples
    --------
    >>> got = run_pil("generated_c", "clutch_gpc", "cortex-m4f", y, tau, new, r)  # doctest: +SKIP
    >>> first_mismatch(got, twin_outputs(twin, y, tau, new, r, state=True))      # doctest: +SKIP
    """
    return run_pil_measured(c_dir, prefix, target, y, tau, new, r, u0=u0, y0=y0, state=state, real=real,
                            count=False, work_dir=work_dir, timeout=timeout, extra_flags=extra_flags).outputs
