"""Run the C under test in a child process: a crash, an abort or a hang of the C is a verdict, not the verifier's end.

Why a child. cffi runs the generated C inside the calling interpreter: a
step that writes out of bounds takes the verifier down with it (SIGSEGV,
exit status 139, no report, no message). :func:`run_isolated` runs one
function — for ``codegen verify``, one variant's whole host work: loading
the cffi module, the SIL scenarios, the other real type's loops, the
directed and coverage vectors, the golden replay — in a child process,
and turns its death into a :class:`Fault`: the signal (``SIGSEGV``,
``SIGABRT``), the exit status of a C that called ``exit()``, or ``timeout
after N s`` (the parent kills the child), with the phase that was running
("scenario faults", "directed statuses", ...), the index of the step and
the inputs (y, tau, new, r) the C was given.

Why spawn. The child is a fresh interpreter (``multiprocessing`` "spawn"
context): it inherits no lock, thread or half-initialised state of the
parent, the parent never loads the C at all, and the behaviour is the
same on every platform. The start-up (interpreter, numpy, scipy, the
design) costs about a second, so it is paid once per call — one child per
variant — never per scenario or sample. Arguments and results cross as
pickles (dataclasses and numpy arrays do; cffi objects do not and stay in
the child); the spawn itself carries only the pipe and the shared block,
the call follows over the pipe once the child says it is ready. As with
any spawned child, the child imports the parent's main script: a script
that verifies must guard its top level with ``if __name__ ==
"__main__":`` (a child that dies before it runs anything raises
:class:`IsolationError`, never a fault of the C). The child disables core
dumps; its stdout and stderr are the parent's.

What is shared. Everything the parent needs after a crash is either
already in the pipe or in one small block of shared memory (a
``RawArray``, lock-free: only the child writes it, the parent reads it
once the child is dead or about to be killed):

* over the pipe, in order: each *phase* when it starts (kind, name,
  planned samples; :meth:`Probe.phase`), the layout of each bound input
  struct, partial results (``send(kind, payload)``: the parent keeps what
  arrived before a crash) and the result or the exception;
* in shared memory: the index of the step being called, written before
  each C step by a thin wrapper around ``<prefix>_step`` (one store into
  a memoryview; ``init``/``reset`` wrappers start a new run), and the
  input struct itself — :meth:`Probe.attach` places the binding's ``x``
  (what the C step reads) in the shared block, so the inputs of the
  running step are there at no extra cost. The wrapper costs 0.1–0.25 µs
  per sample, 1–2.5 % of the SIL loop (``bench/bench_sil.py``: ~150,000
  samples/s around the ARX model, ~105,000 around the simulator).

The timeout is per phase: ``base + per_sample × planned samples`` of the
phase (:class:`Timeout`, default 60 s + 2 ms per sample; the SIL loop
takes ~10 µs per sample and the regression a few tens, so only a step that
does not return reaches it), timed by the parent from the phase's start
message and checked every ``poll`` seconds. On expiry the child is killed
(SIGKILL) and the fault names the phase, the sample and its inputs. A
child that has sent its result must then end with status 0 within
``base`` seconds: a crash while it ends (memory the C corrupted, found by
``free()``) is a fault as well, next to the result.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import signal
import struct
import time
import traceback
from dataclasses import dataclass, field
from multiprocessing.connection import wait
from typing import Any, Callable

__all__ = ["Timeout", "DEFAULT_TIMEOUT", "Phase", "Fault", "Outcome", "Probe", "IsolationError", "run_isolated"]

_HEADER = 64          # bytes; int64 [0] step index in the run (-1: none yet), [1] run index in the phase, [2] slot
_SLOT = 64            # bytes per bound input struct
_SLOTS = 4
_SHM_BYTES = _HEADER + _SLOT * _SLOTS


@dataclass(frozen=True)
class Timeout:
    """Time allowed to one phase: ``base + per_sample × samples`` seconds."""

    base: float = 60.0
    per_sample: float = 2e-3

    def budget(self, samples: int) -> float:
        return self.base + self.per_sample * max(0, samples)

    def describe(self, samples: int) -> str:
        return f"{self.base:g} s + {self.per_sample * 1e3:g} ms × {samples} samples"


DEFAULT_TIMEOUT = Timeout()  # what ``codegen verify`` uses (``VerifyOptions(timeout=...)`` overrides it)


@dataclass(frozen=True)
class Phase:
    """What the child is doing: ``kind`` ("scenario", "directed", ...), ``name``, samples planned.

    ``runs`` names the runs of a phase that makes several (each starts with
    ``<prefix>_init`` or ``_reset``), e.g. the scenario blocks of a golden file.
    """

    kind: str
    name: str = ""
    samples: int = 0
    runs: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        return f"{self.kind} {self.name}".strip()


@dataclass(frozen=True)
class Fault:
    """The child died (``kind`` "signal" or "exit") or was killed after its phase's time (``kind`` "timeout").

    ``sample`` is the index of the C step that was running (or had last
    run) in ``run`` of ``phase``; None when no step of the run had started
    (loading, init/reset, Python work). ``inputs`` are that step's
    (y, tau, new, r) as the C read them, ``prefix`` and ``numeric_type``
    those of the binding they belong to.
    """

    kind: str
    detail: str               # "SIGSEGV", "exit status 3", "timeout after 61.0 s (60 s + 2 ms × 500 samples)"
    phase: Phase
    run: str = ""
    sample: int | None = None
    inputs: tuple | None = None
    prefix: str = ""
    numeric_type: str = ""
    seconds: float = 0.0

    @property
    def where(self) -> str:
        run = f" ({self.run})" if self.run and self.run != self.phase.name else ""
        return f"{self.phase.label}{run}"

    def inputs_text(self) -> str:
        if self.inputs is None:
            return ""
        from verify.binding.twin import hex_real

        y, tau, new, r = self.inputs
        nt = self.numeric_type
        return (f"y={float(y)!r} ({hex_real(y, nt)}), tau={int(tau)}, new={bool(new)}, "
                f"r={float(r)!r} ({hex_real(r, nt)})")

    def message(self) -> str:
        if self.phase.kind == "exit":
            how = "did not end" if self.kind == "timeout" else "crashed while it ended"
            return (f"{self.detail}: the child process that ran the C {how}, after it had sent every result "
                    "(the C may have written out of bounds)")
        what = {"signal": "the C under test crashed", "exit": "the C under test ended the process",
                "timeout": "the C under test did not return; the child process was killed"}[self.kind]
        if self.sample is None:
            at = f"in {self.where}, before its first C step (loading, init/reset or Python)"
        else:
            at = (f"in {self.where} at sample {self.sample} (in or just after {self.prefix}_step): "
                  f"inputs {self.inputs_text()}")
        return f"{self.detail}: {what} {at}; the variant's later checks did not run"

    def to_dict(self) -> dict:
        out: dict[str, Any] = {"kind": self.kind, "detail": self.detail, "phase": self.phase.kind,
                               "name": self.phase.name, "run": self.run, "sample": self.sample,
                               "prefix": self.prefix, "seconds": self.seconds, "message": self.message()}
        if self.inputs is not None:
            from verify.binding.twin import hex_real

            y, tau, new, r = self.inputs
            out.update({"y": float(y), "y_hex": hex_real(y, self.numeric_type), "tau": int(tau),
                        "new": bool(new), "r": float(r), "r_hex": hex_real(r, self.numeric_type)})
        return out


@dataclass
class Outcome:
    """What came back: the result (None after a fault), the partial results in order, the fault."""

    result: Any = None
    parts: list[tuple[str, Any]] = field(default_factory=list)
    fault: Fault | None = None
    seconds: float = 0.0


# --- the child's side --------------------------------------------------------------------

class Probe:
    """The child's end: phases and partial results over the pipe, the running step in shared memory."""

    def __init__(self, raw, conn):
        self._conn = conn
        self._bytes = memoryview(raw).cast("B")
        self._q = self._bytes[:_HEADER].cast("q")
        self._slots = 0
        self._q[0] = self._q[1] = -1

    def send(self, kind: str, payload: Any) -> None:
        """A partial result, kept by the parent even if the child dies later."""
        self._conn.send(("part", kind, payload))

    def phase(self, kind: str, name: str = "", samples: int = 0, runs: tuple[str, ...] = ()) -> None:
        """Start a phase: its timeout is counted from here (``samples`` scales it)."""
        self._conn.send(("phase", Phase(kind, name, int(samples), tuple(runs))))
        self._q[1] = -1
        self._q[0] = -1

    def attach(self, b) -> None:
        """Publish the running step of :class:`verify.binding.twin.CBinding` ``b``: x in shared memory, step/init/reset wrapped.

        Each later run (``b.init()`` or ``b.reset()``) and each step through
        ``b.step_fn`` is recorded; the loops of :mod:`verify.sil.loop`,
        :mod:`verify.coverage.tables` and :mod:`verify.regression.golden` read these
        attributes when they start, so they need no change.
        """
        from verify.binding.twin import StructLayout

        if self._slots >= _SLOTS:
            raise ValueError(f"at most {_SLOTS} bindings can be attached")
        slot = self._slots
        layout = StructLayout.of(b.ffi, f"{b.prefix}_in_t", f"{b.prefix}_real_t", b.numeric_type)
        if layout.size > _SLOT:
            raise ValueError(f"{b.prefix}_in_t has {layout.size} bytes, more than the {_SLOT} of a slot")
        off = _HEADER + slot * _SLOT
        b.x = b.ffi.from_buffer(f"{b.prefix}_in_t *", self._bytes[off:off + layout.size])
        self._conn.send(("layout", slot, layout.fmt.format, tuple((f.name, f.count) for f in layout.fields),
                         b.prefix, b.numeric_type))
        self._slots += 1
        q = self._q

        def step(inst, x, out, _q=q, _f=b.step_fn):
            _q[0] += 1
            _f(inst, x, out)

        def init(inst, _f=b.init_fn):
            q[2] = slot
            q[1] += 1
            q[0] = -1
            _f(inst)

        def reset(inst, u0, y0, _f=b.reset_fn):
            q[2] = slot
            q[1] += 1
            q[0] = -1
            _f(inst, u0, y0)

        b.step_fn, b.init_fn, b.reset_fn = step, init, reset


def _child_main(conn, raw) -> None:
    try:
        import resource

        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # a crash is expected here: no core files
    except (ImportError, ValueError, OSError):
        pass
    conn.send(("ready",))
    try:
        fn, args = conn.recv()
    except EOFError:
        return
    probe = Probe(raw, conn)
    try:
        result = fn(probe, *args)
    except BaseException as exc:  # noqa: BLE001 - everything goes back to the parent
        text = traceback.format_exc()
        try:
            conn.send(("error", exc, text))
        except Exception:  # noqa: BLE001 - an exception that does not pickle
            conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}"), text))
        return
    try:
        conn.send(("result", result))
    except Exception as exc:  # noqa: BLE001 - a result that does not pickle is a bug: say so
        conn.send(("error", RuntimeError(f"the result did not pickle: {exc}"), traceback.format_exc()))
    conn.close()


# --- the parent's side -------------------------------------------------------------------

class IsolationError(RuntimeError):
    """The child process could not be started or died before it ran anything (not a fault of the C)."""


def _signal_name(exitcode: int) -> str:
    try:
        return signal.Signals(-exitcode).name
    except ValueError:
        return f"signal {-exitcode}"


def run_isolated(fn: Callable[..., Any], *args, timeout: Timeout | None = None, poll: float = 0.25) -> Outcome:
    """Call ``fn(probe, *args)`` in a spawned child process; its result, partial results, or the fault.

    Parameters
    ----------
    fn : callable
        A module-level function (the child imports it by name). It gets a
        :class:`Probe` first: ``probe.attach(binding)`` for every cffi
        binding it creates, ``probe.phase(...)`` before each piece of work,
        ``probe.send(kind, payload)`` for partial results.
    *args
        Picklable arguments.
    timeout : Timeout, optional
        Per phase (default :data:`DEFAULT_TIMEOUT`).
    poll : float
        How often the parent checks the phase's time [s].

    Returns
    -------
    Outcome
        ``result`` is ``fn``'s return value; ``fault`` is set instead when
        the child died or was killed (``parts`` holds what it sent before).

    Raises
    ------
    BaseException
        An exception raised by ``fn`` in the child, re-raised here (with the
        child's traceback as a note).
    """
    timeout = timeout or DEFAULT_TIMEOUT
    ctx = multiprocessing.get_context("spawn")
    raw = ctx.RawArray(ctypes.c_char, _SHM_BYTES)
    conn, child_conn = ctx.Pipe(duplex=True)
    # Only the pipe and the shared block go through the spawn itself: a child that dies while it reads
    # large arguments there would leave start() blocked. The call follows once the child says it is ready.
    proc = ctx.Process(target=_child_main, args=(child_conn, raw), daemon=True,
                       name=f"verify-isolated-{getattr(fn, '__name__', 'call')}")
    t0 = time.monotonic()
    proc.start()
    child_conn.close()
    w = _Watch(conn, fn, args)
    try:
        if _watch(w, proc, timeout, poll, raw, t0):
            return w.out
        _await_exit(w, proc, timeout, t0)
    finally:
        if proc.is_alive():
            proc.kill()
            proc.join()
        conn.close()
    w.out.seconds = time.monotonic() - t0
    return _conclude(w, proc.exitcode, fn, raw)


class _Watch:
    """The parent's side of one child: what it sent so far, and the phase it is in since when."""

    def __init__(self, conn, fn: Callable[..., Any], args: tuple) -> None:
        self.conn, self.fn, self.args = conn, fn, args
        self.out = Outcome()
        self.phase, self.t_phase = Phase("start"), time.monotonic()
        self.layouts: dict[int, tuple] = {}
        self.error = None
        self.done = False

    def take(self, msg) -> None:
        kind = msg[0]
        if kind == "ready":
            self.conn.send((self.fn, self.args))
        elif kind == "phase":
            self.phase, self.t_phase = msg[1], time.monotonic()
        elif kind == "layout":
            self.layouts[msg[1]] = msg[2:]
        elif kind == "part":
            self.out.parts.append((msg[1], msg[2]))
        elif kind == "result":
            self.out.result, self.done = msg[1], True
        elif kind == "error":
            self.error, self.done = msg[1:], True

    def drain(self) -> bool:
        """Read every message already sent; False once the child's end is closed."""
        try:
            while self.conn.poll():
                self.take(self.conn.recv())
                if self.done:
                    return True
        except (EOFError, OSError):
            return False
        return True

    def over_budget(self, timeout: Timeout) -> bool:
        return time.monotonic() - self.t_phase > timeout.budget(self.phase.samples)


def _watch(w: _Watch, proc, timeout: Timeout, poll: float, raw, t0: float) -> bool:
    """Read the child's messages until it is done or gone; True when a phase overran and the child was killed."""
    conn = w.conn
    while not w.done:
        ready = wait([conn, proc.sentinel], timeout=poll)
        if conn in ready:
            if not w.drain():
                break
            continue
        if proc.sentinel in ready:
            w.drain()
            break
        if w.over_budget(timeout):
            w.drain()
            if w.done or not w.over_budget(timeout):
                continue
            proc.kill()
            proc.join()
            elapsed = time.monotonic() - w.t_phase
            w.out.seconds = time.monotonic() - t0
            w.out.fault = _fault("timeout", f"timeout after {elapsed:.1f} s ({timeout.describe(w.phase.samples)})",
                                 w.phase, raw, w.layouts, w.out.seconds)
            return True
    return False


def _await_exit(w: _Watch, proc, timeout: Timeout, t0: float) -> None:
    """Wait for the child to end: a child that sent its result gets ``timeout.base`` seconds, then is killed."""
    if w.done:
        proc.join(timeout.base)
        if proc.is_alive():  # it sent everything but does not end: killed like a hang
            proc.kill()
            proc.join()
            w.phase = Phase("exit", "after its result")
            w.out.fault = Fault("timeout", f"timeout after {timeout.base:g} s", w.phase,
                                seconds=time.monotonic() - t0)
    else:
        proc.join()


def _conclude(w: _Watch, code: int | None, fn: Callable[..., Any], raw) -> Outcome:
    """The outcome of an ended child: its exception re-raised, its result, or the fault its exit status says."""
    out = w.out
    if w.error is not None:
        exc, text = w.error
        if hasattr(exc, "add_note"):
            exc.add_note("in the isolated child process:\n" + text.rstrip())
        raise exc
    if code is not None and code < 0:
        kind, detail = "signal", _signal_name(code)
    else:
        kind, detail = "exit", f"exit status {code}"
    if w.done:
        # A child that crashes while it ends (heap corruption found by free(), say) had C write where it
        # must not: the result stands, and so does the fault.
        if out.fault is None and code != 0:
            out.fault = Fault(kind, detail, Phase("exit", "after its result"), seconds=out.seconds)
        return out
    if w.phase.kind == "start":
        raise IsolationError(
            f"the child process for {getattr(fn, '__qualname__', fn)} ended ({detail}) before it ran anything; "
            "its stderr is above (a script that verifies must guard its top level with "
            "`if __name__ == '__main__':`, the child imports it)")
    out.fault = _fault(kind, detail, w.phase, raw, w.layouts, out.seconds)
    return out


def _fault(kind: str, detail: str, phase: Phase, raw, layouts: dict, seconds: float) -> Fault:
    mem = memoryview(raw).cast("B")
    k, run_i, slot = struct.unpack_from("<qqq", mem, 0)
    run = ""
    if run_i >= 0:
        run = phase.runs[run_i] if run_i < len(phase.runs) else (f"run {run_i + 1}" if run_i else "")
    if k < 0 or slot not in layouts:
        prefix, nt = (layouts[slot][2], layouts[slot][3]) if slot in layouts else ("", "")
        return Fault(kind, detail, phase, run, None, None, prefix, nt, seconds)
    fmt, fields, prefix, nt = layouts[slot]
    values = struct.unpack_from(fmt, mem, _HEADER + slot * _SLOT)
    got, i = {}, 0
    for name, count in fields:
        got[name] = values[i] if count == 1 else values[i:i + count]
        i += count
    inputs = (got.get("y"), got.get("tau"), got.get("new_measurement"), got.get("r"))
    return Fault(kind, detail, phase, run, int(k), inputs, prefix, nt, seconds)
