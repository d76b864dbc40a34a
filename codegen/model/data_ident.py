"""ARX identification from bench recordings: pre-processing, the order search, the residual tests.

The recording is read and checked by :mod:`codegen.model.recording`. The operating point is the
mean of the first ``op_window`` samples of each file (the plant at rest before the experiment);
those samples give the operating point only and are not fitted. Every ARX(na, nb, nk) of the grid
is fitted by least squares on the estimation data (:func:`codegen.model.arx.fit_arx`) and judged
by its simulated fit on the validation data; the best fit wins, ties to fewer parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter, lfiltic

from codegen.model.arx import ArxModel, IdentError, fit_arx, fit_percent
from codegen.model.identification import IdentResult
from codegen.model.recording import Recording, RecordingError, check_recording, clipped_runs, read_recording
from codegen.model.resample import resample_recording

__all__ = ["DataIdentOptions", "Segment", "Candidate", "ResidualTests", "DataIdentResult", "ORDER_GRID",
           "RESIDUAL_LAGS", "BAND_99", "samples_needed", "prepare_segments", "search_orders",
           "residual_tests", "identify_from_recordings", "simulate_fast", "trimmed"]

ORDER_GRID = tuple((na, nb, nk) for na in range(1, 5) for nb in range(1, 5) for nk in range(1, 4))
RESIDUAL_LAGS = 25
BAND_99 = 2.576  # the two-sided 99 % quantile of the standard normal


@dataclass(frozen=True)
class DataIdentOptions:
    """What ``codegen identify --data`` was asked: the files, channels, pre-processing and orders."""

    data: tuple[str, ...]
    names: tuple[str, str, str] = ("t", "u", "y")
    split: float = 0.5
    op_window: int = 100
    detrend: bool = False
    search: bool = True
    orders: tuple[int, int, int] = (2, 2, 1)
    # Samples [first, last) of each file are kept (None: all); applied before anything else.
    trim: tuple[int, int | None] | None = None
    # A given (u0, y0) instead of the means of the first op_window samples (then none is set aside).
    operating_point: tuple[float, float] | None = None
    # "zoh" or "linear": a recording at another rate is put on the grid of T (None: it is refused).
    resample: str | None = None

    @property
    def candidates(self) -> tuple[tuple[int, int, int], ...]:
        """The (na, nb, nk) tried: the grid, or the given orders alone."""
        return ORDER_GRID if self.search else (self.orders,)


@dataclass(frozen=True)
class Segment:
    """Deviation signals of one part of a recording, with where they came from."""

    path: str
    first: int
    u: np.ndarray
    y: np.ndarray
    u0: float
    y0: float
    # The deviations just before ``first``, newest last: the initial conditions of a simulation
    # (zeros where the segment starts at rest after the operating-point window).
    u_past: np.ndarray = field(default_factory=lambda: np.zeros(0))
    y_past: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class Candidate:
    """One fitted order: validation fit (%), AIC and FPE on the estimation data."""

    model: ArxModel
    fit_validation: float
    aic: float
    fpe: float

    @property
    def orders(self) -> tuple[int, int, int]:
        """(na, nb, nk)."""
        return len(self.model.A) - 1, len(self.model.B), self.model.nk

    @property
    def parameters(self) -> int:
        """na + nb."""
        return len(self.model.A) - 1 + len(self.model.B)


@dataclass(frozen=True)
class ResidualTests:
    """Whiteness and independence of the one-step residuals on the validation data."""

    samples: int
    band: float
    auto: np.ndarray  # lags 1..RESIDUAL_LAGS
    cross: np.ndarray  # lags 0..RESIDUAL_LAGS

    @property
    def auto_inside(self) -> float:
        """Fraction of the autocorrelation lags inside the 99 % band."""
        return float(np.mean(np.abs(self.auto) <= self.band))

    @property
    def cross_inside(self) -> float:
        """Fraction of the input–residual cross-correlation lags inside the 99 % band."""
        return float(np.mean(np.abs(self.cross) <= self.band))


@dataclass(frozen=True)
class DataIdentResult:
    """The search, the chosen model and its tests, the data they came from."""

    options: DataIdentOptions
    estimation: Segment
    validation: Segment
    candidates: tuple[Candidate, ...]
    chosen: Candidate
    fit_estimation: float
    y_simulated: np.ndarray
    residuals: ResidualTests
    warnings: tuple[str, ...] = field(default=())

    def ident_result(self) -> IdentResult:
        """The chosen model as :class:`IdentResult`, the form the identified config is made from."""
        e, v = self.estimation, self.validation
        return IdentResult(model=self.chosen.model, u0=e.u0, y0=e.y0, P_R0=math.nan,
                           fit_estimation=self.fit_estimation, fit_validation=self.chosen.fit_validation,
                           samples=int(e.u.size), u_est=e.u, y_est=e.y, u_val=v.u, y_val=v.y)


def samples_needed(orders: tuple[int, int, int]) -> int:
    """Samples :func:`fit_arx` needs for ARX(na, nb, nk): the start plus two rows per parameter."""
    na, nb, nk = orders
    return max(na, nk + nb - 1) + 2 * (na + nb)


def simulate_fast(model: ArxModel, u: np.ndarray, u_past: np.ndarray | None = None,
                  y_past: np.ndarray | None = None) -> np.ndarray:
    """The simulated output of :func:`codegen.model.arx.simulate_arx` as a filter (compiled; the same
    difference equation, summed in another order, so equal to rounding).

    ``u_past``, ``y_past`` (newest last) are the measured samples before ``u``: the simulation starts
    from them instead of from rest, as a validation segment cut from the middle of a run must.
    """
    b = np.concatenate([np.zeros(model.nk), model.B])
    a = np.asarray(model.A)
    if u_past is None or not np.any(u_past) and not np.any(y_past):
        return lfilter(b, a, u)
    zi = lfiltic(b, a, y_past[::-1], u_past[::-1])
    return lfilter(b, a, u, zi=zi)[0]


def _operating_point(x: np.ndarray) -> float:
    # A constant window is its value exactly (a sum of equal values would round it).
    return float(x[0]) if np.all(x == x[0]) else float(np.mean(x))


def _segment(rec: Recording, first: int, last: int, op: tuple[float, float], detrend: bool,
             past: int) -> Segment:
    u = rec.u[first:last] - op[0]
    y = rec.y[first:last] - op[1]
    up, yp = rec.u[max(first - past, 0):first] - op[0], rec.y[max(first - past, 0):first] - op[1]
    if detrend:
        # The line of the segment, continued backwards over the past samples.
        n = y.size
        line = np.polynomial.polynomial.polyfit(np.arange(n), y, 1)
        y = y - np.polynomial.polynomial.polyval(np.arange(n), line)
        yp = yp - np.polynomial.polynomial.polyval(np.arange(-yp.size, 0), line)
    return Segment(rec.path, first, u, y, op[0], op[1], up, yp)


def _op(rec: Recording, window: int) -> tuple[float, float]:
    return _operating_point(rec.u[:window]), _operating_point(rec.y[:window])


def prepare_segments(recs: list[Recording], opts: DataIdentOptions) -> tuple[Segment, Segment]:
    """The estimation and validation segments (one file split at ``split``, or two files).

    Raises
    ------
    RecordingError
        When a segment has fewer samples than the largest candidate order needs.
    """
    need = max(max(samples_needed(o) for o in opts.candidates), RESIDUAL_LAGS + 2)
    w = 0 if opts.operating_point is not None else opts.op_window
    if len(recs) == 1:
        rec = recs[0]
        cut = int(round(opts.split * rec.samples))
        parts = [(rec, w, cut, "estimation"), (rec, cut, rec.samples, "validation")]
    else:
        parts = [(recs[0], w, recs[0].samples, "estimation"), (recs[1], w, recs[1].samples, "validation")]
    for rec, first, last, what in parts:
        if last - first < need:
            raise RecordingError(f"{rec.path}: {max(last - first, 0)} {what} samples after the {w}-sample "
                                 f"operating-point window; the orders need at least {need}")
    ops = [opts.operating_point if opts.operating_point is not None else _op(r, w) for r in recs]
    past = max(max(o[0], o[2] + o[1] - 1) for o in opts.candidates)
    est = _segment(parts[0][0], parts[0][1], parts[0][2], ops[0], opts.detrend, past)
    val = _segment(parts[1][0], parts[1][1], parts[1][2], ops[-1], opts.detrend, past)
    return est, val


def _one_step_errors(model: ArxModel, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A(q) y(k) − q^-nk B(q) u(k) for the samples whose regressors are all in the data."""
    start = max(len(model.A) - 1, model.nk + len(model.B) - 1)
    b = np.concatenate([np.zeros(model.nk), model.B])
    return (lfilter(np.asarray(model.A), [1.0], y) - lfilter(b, [1.0], u))[start:]


def _candidate(est: Segment, val: Segment, orders: tuple[int, int, int]) -> Candidate:
    model = fit_arx(est.u, est.y, *orders)
    e = _one_step_errors(model, est.u, est.y)
    n, d = e.size, sum(orders[:2])
    loss = float(np.dot(e, e) / n)
    aic = n * math.log(loss) + 2 * d if loss > 0.0 else -math.inf
    fpe = loss * (1 + d / n) / (1 - d / n)
    return Candidate(model, fit_percent(val.y, simulate_fast(model, val.u, val.u_past, val.y_past)), aic, fpe)


def search_orders(est: Segment, val: Segment, opts: DataIdentOptions) -> tuple[tuple[Candidate, ...], Candidate]:
    """Fit every candidate order; the best validation fit, ties (to 1e-9 %) to fewer parameters.

    Raises
    ------
    RecordingError
        When no candidate can be fitted (the input does not excite the orders).
    """
    found, failed = [], []
    for orders in opts.candidates:
        try:
            found.append(_candidate(est, val, orders))
        except IdentError as exc:
            failed.append(str(exc))
    if not found:
        raise RecordingError(f"{est.path}: {failed[0]}")
    best = min(found, key=lambda c: (-round(c.fit_validation, 9), c.parameters, c.orders))
    return tuple(found), best


def residual_tests(model: ArxModel, seg: Segment, lags: int = RESIDUAL_LAGS) -> ResidualTests:
    """Normalised residual autocorrelation (lags 1..lags) and input–residual cross-correlation (0..lags)."""
    e = _one_step_errors(model, seg.u, seg.y)
    u = seg.u[seg.u.size - e.size:]
    n = e.size
    ee = float(np.dot(e, e))
    uu = float(np.dot(u, u))
    auto = np.array([np.dot(e[k:], e[:n - k]) / ee for k in range(1, lags + 1)])
    cross = np.array([np.dot(e[k:], u[:n - k]) for k in range(lags + 1)]) / math.sqrt(ee * uu)
    return ResidualTests(samples=n, band=BAND_99 / math.sqrt(n), auto=auto, cross=cross)


def _clip_warnings(recs: list[Recording], y_name: str) -> tuple[str, ...]:
    out = []
    for rec in recs:
        for which, first, run in clipped_runs(rec.y):
            out.append(f"{rec.path}: {y_name}: {run} samples at the recording's {which} from index {first}: "
                       f"the sensor may be clipped")
    return tuple(out)


def trimmed(rec: Recording, trim: tuple[int, int | None]) -> Recording:
    """Samples [first, last) of ``rec`` (last None: to the end), checked against its length.

    Raises
    ------
    RecordingError
        When the range is empty or leaves the recording.
    """
    first, last = trim
    end = rec.samples if last is None else last
    if not 0 <= first < end <= rec.samples:
        raise RecordingError(f"{rec.path}: --trim {first}:{'' if last is None else last} is outside its "
                             f"{rec.samples} samples or empty")
    return Recording(rec.path, rec.t[first:end], rec.u[first:end], rec.y[first:end])


def identify_from_recordings(opts: DataIdentOptions, T: float) -> DataIdentResult:
    """Read and check the recordings, remove the operating point, search the orders, test the residuals.

    Raises
    ------
    RecordingError
        One line ``FILE: reason`` for the first problem of the data.
    """
    recs = []
    for path in opts.data:
        rec = read_recording(path, opts.names)
        if opts.trim is not None:
            rec = trimmed(rec, opts.trim)
        if opts.resample is not None:
            check_recording(rec, None, opts.names)  # at its own rate: a gap is refused, not bridged
            rec = resample_recording(rec, T, opts.resample)
        check_recording(rec, T, opts.names)
        recs.append(rec)
    est, val = prepare_segments(recs, opts)
    candidates, chosen = search_orders(est, val, opts)
    return DataIdentResult(
        options=opts, estimation=est, validation=val, candidates=candidates, chosen=chosen,
        fit_estimation=fit_percent(est.y, simulate_fast(chosen.model, est.u, est.u_past, est.y_past)),
        y_simulated=simulate_fast(chosen.model, val.u, val.u_past, val.y_past), residuals=residual_tests(chosen.model, val),
        warnings=_clip_warnings(recs, opts.names[2]),
    )
