"""The back-to-back check of a log: the recorded inputs drive the twin (and optionally the C), bits compared, a diagnosis.

Every row of the log is one step: a row with ``reset`` = 1 first resets the
controller with its u0, y0; the log starts at the controller's init (the
design's operating point). The twin's (or the C's) u and status after each
step must equal the log's bit for bit (``view(np.uint32)`` for float32: a
NaN equals only itself). The diagnosis is a heuristic over where and how
the samples differ (:func:`diagnose`, documented in docs/verification.md).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from codegen.law.gpc import STATUS_SATURATED

from verify.binding.twin import UINT, CBinding
from verify.replay.log import ControllerLog

__all__ = ["TwinStepper", "CLogStepper", "replay", "differing", "Diagnosis", "diagnose", "PROBE_SAMPLES",
           "EXERCISED_SAMPLES"]

PROBE_SAMPLES = 200       # samples a reset hypothesis must explain, from the first difference on
EXERCISED_SAMPLES = 10    # active samples that must agree before a later difference is "drift"


class TwinStepper:
    """The twin on the log's interface: ``init()``, ``reset(u0, y0)``, ``step(y, tau, new, r) -> (u, status)``."""

    def __init__(self, twin):
        self.twin = twin
        self.name = "twin"

    def init(self) -> None:
        self.twin.reset()  # the operating point, as the C's init

    def reset(self, u0, y0) -> None:
        self.twin.reset(u0, y0)

    def step(self, y, tau: int, new: bool, r):
        t = self.twin
        return t.step(y, tau, new, r), t.out_status

    def run(self, log: ControllerLog, start: int = 0, stop: int | None = None, fresh: bool = True):
        """(u, status) lists of rows ``start``..``stop`` (from init when ``fresh``)."""
        t = self.twin
        stop = log.n if stop is None else stop
        if fresh:
            t.reset()
        f32 = log.numeric_type == "float32"
        y, r = _values(log.y[start:stop], f32), _values(log.r[start:stop], f32)
        tau, new = log.tau[start:stop].tolist(), log.new[start:stop].tolist()
        resets = set(np.flatnonzero(log.reset[start:stop]).tolist())  # rows relative to start
        u0, y0 = log.u0, log.y0
        step = t.step
        us, sts = [], []
        ua, sa = us.append, sts.append
        with np.errstate(over="ignore", invalid="ignore"):
            for i in range(stop - start):
                if i in resets:
                    t.reset(u0[start + i], y0[start + i])
                ua(step(y[i], tau[i], new[i], r[i]))
                sa(t.out_status)
        return us, sts


def _values(arr: np.ndarray, f32: bool) -> list:
    # float32 scalars keep the twin in float32; Python floats (binary64) or ints are faster otherwise.
    return list(arr) if f32 else arr.tolist()


class CLogStepper:
    """The generated C (a :class:`verify.binding.twin.CBinding`) on the log's interface."""

    def __init__(self, binding: CBinding):
        self.b = binding
        self.name = "C"
        self.fixed = binding.numeric_type == "fixed"

    def init(self) -> None:
        self.b.init()

    def reset(self, u0, y0) -> None:
        self.b.reset_fn(self.b.inst, self._arg(u0), self._arg(y0))

    def _arg(self, v):
        return int(v) if self.fixed else float(v)

    def step(self, y, tau: int, new: bool, r):
        b = self.b
        x = b.x
        x.y, x.tau, x.new_measurement, x.r = self._arg(y), tau, new, self._arg(r)
        b.step_fn(b.inst, x, b.out)
        return b.out.u, b.out.status

    def run(self, log: ControllerLog, start: int = 0, stop: int | None = None, fresh: bool = True):
        """(u, status) lists of rows ``start``..``stop``, the C stepped through cffi."""
        b = self.b
        stop = log.n if stop is None else stop
        if fresh:
            b.init()
        conv = np.int64 if self.fixed else np.float64
        y, r = log.y[start:stop].astype(conv).tolist(), log.r[start:stop].astype(conv).tolist()
        tau, new = log.tau[start:stop].tolist(), log.new[start:stop].tolist()
        resets = set(np.flatnonzero(log.reset[start:stop]).tolist())  # rows relative to start
        x, out, inst, step, reset = b.x, b.out, b.inst, b.step_fn, b.reset_fn
        us, sts = [], []
        ua, sa = us.append, sts.append
        for i in range(stop - start):
            if i in resets:
                reset(inst, self._arg(log.u0[start + i]), self._arg(log.y0[start + i]))
            x.y = y[i]
            x.tau = tau[i]
            x.new_measurement = new[i]
            x.r = r[i]
            step(inst, x, out)
            ua(out.u)
            sa(out.status)
        return us, sts


def replay(stepper, log: ControllerLog) -> tuple[np.ndarray, np.ndarray]:
    """The stepper's u (in the log's type) and status over the whole log, from init."""
    us, sts = stepper.run(log)
    dtype = log.u.dtype
    with np.errstate(over="ignore", invalid="ignore"):
        return np.asarray(us, dtype=dtype), np.asarray(sts, dtype=np.int64)


def differing(log: ControllerLog, u: np.ndarray, status: np.ndarray) -> np.ndarray:
    """Mask of the rows whose u (raw bits) or status differ from the log's."""
    if log.numeric_type == "fixed":
        du = u != log.u
    else:
        bits = UINT[log.numeric_type]
        du = u.view(bits) != log.u.view(bits)
    return du | (status != log.status)


@dataclass(frozen=True)
class Diagnosis:
    """What the differences look like: ``kind`` and one sentence ``text``.

    ``kind`` is one of "agree", "skipped sample", "reordered rows",
    "reset not in the log", "different design", "drift", "unexplained".
    ``row`` is the log row the diagnosis points at (None when all agree).
    """

    kind: str
    text: str
    row: int | None = None


def diagnose(log: ControllerLog, u: np.ndarray, status: np.ndarray, diff: np.ndarray, make_stepper) -> Diagnosis:
    """The heuristic diagnosis of the differences ``diff`` (twin's ``u``, ``status`` against the log).

    In order: a jump of the sample index ``k`` at or before the first
    difference (skipped sample, reordered rows); a reset at or up to 3 rows
    before the first difference that, once given to the twin, explains the
    next :data:`PROBE_SAMPLES` rows exactly; then by the share of differing
    rows from the first difference on: at least half, with fewer than
    :data:`EXERCISED_SAMPLES` active (u changed, not saturated) agreeing rows
    before it → "different design", with more → "drift"; else "unexplained".
    ``make_stepper()`` gives a fresh twin stepper for the reset probe.
    """
    rows = np.flatnonzero(diff)
    if rows.size == 0:
        return Diagnosis("agree", f"all {log.n} samples agree bit for bit")
    first = int(rows[0])
    jump = _index_jump(log, first)
    if jump is not None:
        return jump
    reset_row = _unseen_reset(log, first, make_stepper)
    if reset_row is not None:
        return Diagnosis("reset not in the log",
                         f"from row {reset_row} on the log is the twin's response after a reset to the operating "
                         f"point: the ECU reset its controller there and the log does not say so", reset_row)
    share = rows.size / (log.n - first)
    active = _active_agreeing(log, u, status, first)
    if share >= 0.5 and active < EXERCISED_SAMPLES:
        return Diagnosis("different design",
                         f"{rows.size} of the {log.n - first} rows from row {first} on differ, before the controller "
                         f"had done anything but hold ({active} active rows agreed): the ECU runs another design or "
                         f"calibration than the config's", first)
    if share >= 0.5:
        return Diagnosis("drift",
                         f"{active} active rows agreed, then from row {first} on {rows.size} of {log.n - first} rows "
                         f"differ: the ECU's controller diverged (a calibration value changed, a missing reset, a "
                         f"fault in its state)", first)
    return Diagnosis("unexplained",
                     f"{rows.size} rows differ, {share:.1%} of those from row {first} on, between agreeing ones: "
                     f"no skipped sample, reset, design or drift pattern fits (an edited or corrupted log value, a "
                     f"transient fault of the ECU)", first)


def _index_jump(log: ControllerLog, first: int) -> Diagnosis | None:
    """A jump of ``k`` at or just before the first difference: a skipped sample, or rows out of order."""
    if log.k is None or log.n < 2:
        return None
    steps = np.diff(log.k[: min(log.n, first + 3)])
    bad = np.flatnonzero(steps != 1)
    if bad.size == 0 or bad[0] + 1 > first:
        return None
    j = int(bad[0]) + 1  # the row whose k does not follow
    a, b = int(log.k[j - 1]), int(log.k[j])
    # A swapped pair reads +2, -1: a step back within two rows of the first jump means reordering.
    if np.any(steps[bad[bad <= bad[0] + 2]] <= 0):
        return Diagnosis("reordered rows", f"the sample index k is out of order from row {j} on ({a}, {b}, ...): "
                                           f"rows reordered or repeated (first difference at row {first})", j)
    return Diagnosis("skipped sample", f"the sample index k jumps from {a} to {b} at row {j}: {b - a - 1} "
                                       f"sample(s) missing from the log (first difference at row {first})", j)


def _unseen_reset(log: ControllerLog, first: int, make_stepper) -> int | None:
    """The row (first − 3 … first) where a reset to the operating point explains the log, or None."""
    lo = max(0, first - 3)
    base = make_stepper()
    if lo:
        base.run(log, 0, lo)
    else:
        base.init()
    stop = min(log.n, first + PROBE_SAMPLES)
    for i in range(lo, first + 1):
        probe = copy.deepcopy(base)
        probe.init()
        us, sts = probe.run(log, i, stop, fresh=False)
        with np.errstate(over="ignore", invalid="ignore"):
            u = np.asarray(us, dtype=log.u.dtype)
        seg = slice(i, stop)
        part = ControllerLog(log.source, log.numeric_type, log.y[seg], log.r[seg], log.tau[seg], log.new[seg],
                             log.u[seg], log.status[seg], log.reset[seg], log.u0[seg], log.y0[seg], None)
        if not differing(part, u, np.asarray(sts, dtype=np.int64)).any():
            return i
        base.run(log, i, i + 1, fresh=False)
    return None


def _active_agreeing(log: ControllerLog, u: np.ndarray, status: np.ndarray, first: int) -> int:
    """Agreeing rows before ``first`` where the controller acted: u changed and was not saturated."""
    if first < 2:
        return 0
    uf = u[:first].astype(np.float64)
    changed = np.flatnonzero(uf[1:] != uf[:-1]) + 1
    return int(np.count_nonzero((status[changed] & STATUS_SATURATED) == 0))
