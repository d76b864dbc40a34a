"""Gain and phase margins of a designed row: the loop transfer and the crossings found on a frequency grid, refined."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import scipy.fft

from codegen.design.arx_model import EPS, checked_model

if TYPE_CHECKING:
    import control

__all__ = ["loop_transfer", "margins_reference", "stability_margins"]

# Frequency grid for the margins: at most this phase step [rad] per grid
# point from the delay and the polynomial orders, so no crossing of -180°
# or of |L| = 1 falls between two points; plus log-spaced points for the
# low frequencies where the integrator dominates.  The crossings are then
# refined on the exact L (see stability_margins): the margins agree with
# python-control's exact polynomial method at d = 0 to ~1e-9 (relative)
# and with an independent brentq search to ~1e-8 (tests/test_gpc.py).
_PHASE_STEP = 0.2


_N_LIN_MIN = 300


_N_LOG = 100


# Evaluate L at a few points by a matrix of powers of e^(−jωT) (cheaper than
# Horner's loop over the coefficients) when points × coefficients stay below this.
_DIRECT_MAX = 60_000


# Refinement of a crossing stops when its estimate moves by less than this (relative).
_REFINE_RTOL = 1e-13


def loop_transfer(A: Sequence[float], B: Sequence[float], d: int, R: Sequence[float],
                  S: Sequence[float], T_s: float) -> "control.TransferFunction":
    """Open loop L = q^(−d−1)·B·S / (A·Δ·R) cut at the plant input, as a python-control system.

    Examples
    --------
    >>> L = loop_transfer([1.0, -0.5], [0.5], 0, [1.0], [1.0, -0.5], 1e-3)
    >>> L.dt
    0.001
    """
    A, B = checked_model(A, B)
    den = np.convolve(np.convolve(A, [1.0, -1.0]), np.asarray(R, dtype=float))
    num = np.concatenate([np.zeros(int(d) + 1), np.convolve(B, np.asarray(S, dtype=float))])
    # Equal lengths in q⁻¹ read as polynomials in z with the same degree.
    n = max(den.size, num.size)
    den = np.pad(den, (0, n - den.size))
    num = np.pad(num, (0, n - num.size))
    import control  # only here: importing python-control costs ~1.5 s of every CLI start

    return control.tf(num, den, T_s)


def _margin_grid(order: int) -> tuple[np.ndarray, int]:
    """The grid ωT of the margin search (log-spaced low part, then n_lin linear points)."""
    n_lin = max(_N_LIN_MIN, int(math.ceil(math.pi * order / _PHASE_STEP)))
    wT = np.unique(np.concatenate([math.pi * np.logspace(-5.0, 0.0, _N_LOG),
                                   np.linspace(0.0, math.pi, n_lin + 1)[1:]]))
    return wT, n_lin


def _poly_at(c: np.ndarray, wT: np.ndarray) -> np.ndarray:
    """c(x) = Σ c_k x^k at x = e^(−jωT), vectorised over the points ``wT``."""
    if wT.size * c.size <= _DIRECT_MAX and c.size > 8:
        # Few points: one matrix of powers beats Horner's loop over the coefficients.
        return np.exp(-1j * np.outer(wT, np.arange(c.size))) @ c
    return np.polyval(c[::-1], np.exp(-1j * wT))


def _poly_uniform(c: np.ndarray, n_lin: int) -> np.ndarray:
    """c(e^(−jωT)) at ωT = π·k/n_lin, k = 1..n_lin: an FFT of length 2·n_lin for long c."""
    if c.size <= 8 or c.size > 2 * n_lin:
        return _poly_at(c, math.pi * np.arange(1, n_lin + 1) / n_lin)
    return scipy.fft.fft(c, 2 * n_lin)[1:n_lin + 1]


class _Loop:
    """L(e^(jωT)) = e^(−j(d+1)ωT)·N(x) / D(x), x = e^(−jωT), N = B·S, D = A·Δ·R.

    The same function of ω as :func:`loop_transfer`; the delay is the exact
    phase factor e^(−j(d+1)ωT) instead of d + 1 leading zeros of the
    numerator.  N and D are evaluated by Horner or a matrix of powers
    (:func:`_poly_at`), vectorised over ω, or by an FFT on the uniform grid.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, d: int, R: Sequence[float],
                 S: Sequence[float]) -> None:
        self.num = np.convolve(B, np.asarray(S, dtype=float))
        self.den = np.convolve(np.convolve(A, [1.0, -1.0]), np.asarray(R, dtype=float))
        self.k = int(d) + 1

    def at(self, wT: np.ndarray) -> np.ndarray:
        """L at the points ``wT`` (any)."""
        wT = np.asarray(wT, dtype=float)
        return np.exp(-1j * self.k * wT) * _poly_at(self.num, wT) / _poly_at(self.den, wT)

    def uniform(self, n_lin: int) -> np.ndarray:
        """L at ωT = π·k/n_lin, k = 1..n_lin."""
        wT = math.pi * np.arange(1, n_lin + 1) / n_lin
        return (np.exp(-1j * self.k * wT) * _poly_uniform(self.num, n_lin)
                / _poly_uniform(self.den, n_lin))


def _refine(f, lo: np.ndarray, hi: np.ndarray, f_lo: np.ndarray, f_hi: np.ndarray,
            iters: int = 60) -> np.ndarray:
    """Roots of ``f`` in the brackets [lo, hi] (sign change), all at once: Illinois regula falsi.

    ``f(x, which)`` maps ωT estimates for the brackets ``which`` to values
    (one call per step for all brackets not yet converged).  Superlinear
    from the fine grid; a bracket is done when its estimate moves by less
    than ``_REFINE_RTOL`` (relative) or the bracket is a few ulps wide.
    """
    lo, hi, f_lo, f_hi = lo.copy(), hi.copy(), f_lo.copy(), f_hi.copy()
    root = 0.5 * (lo + hi)
    x_prev = np.full(lo.size, np.inf)
    side = np.zeros(lo.size, dtype=int)
    act = np.arange(lo.size)          # brackets still being refined
    for _ in range(iters):
        if act.size == 0:
            break
        a, b, fa, fb = lo[act], hi[act], f_lo[act], f_hi[act]
        denom = fb - fa
        with np.errstate(all="ignore"):
            x = np.where(denom != 0.0, b - fb * (b - a) / denom, 0.5 * (a + b))
        bad = ~((x > a) & (x < b)) | ~np.isfinite(x)
        x = np.where(bad, 0.5 * (a + b), x)
        root[act] = x
        conv = (np.abs(x - x_prev[act]) <= _REFINE_RTOL * x) | (b - a <= 8.0 * EPS * b)
        act, x = act[~conv], x[~conv]
        if act.size == 0:
            break
        fx = f(x, act)
        x_prev[act] = x
        hit = fx == 0.0
        act_h = act[hit]
        x_prev[act_h] = root[act_h]
        lo[act_h] = hi[act_h] = root[act_h]   # exact root: the bracket collapses
        act, x, fx = act[~hit], x[~hit], fx[~hit]
        left = np.sign(fx) == np.sign(f_lo[act])
        # Keep the bracket; halve the stale end's value when the same end moves twice.
        s = side[act]
        il, ir = act[left], act[~left]
        lo[il], f_lo[il] = x[left], fx[left]
        hi[ir], f_hi[ir] = x[~left], fx[~left]
        f_hi[il] = np.where(s[left] == 1, 0.5 * f_hi[il], f_hi[il])
        f_lo[ir] = np.where(s[~left] == -1, 0.5 * f_lo[ir], f_lo[ir])
        side[act] = np.where(left, 1, -1)
    return root


def stability_margins(A: np.ndarray, B: np.ndarray, d: int, R: Sequence[float],
             S: Sequence[float]) -> tuple[float, float]:
    """Gain margin (ratio) and phase margin [deg] of the loop L = q^(−d−1)·B·S / (A·Δ·R).

    The same crossings and the same choice as python-control's
    ``stability_margins`` on an FRD of the grid of :func:`_margin_grid`
    (the former implementation, kept as :func:`margins_reference`), but
    refined on the exact L (:class:`_Loop`) instead of a spline through the
    samples, and vectorised in numpy:

    * phase crossings: sign changes of arg(−L) between grid points whose
      left point has Re L <= 0, refined to arg(−L) = 0;
      GM = 1/|L| there, the one with the smallest |log GM| (``inf`` if none);
    * gain crossings: sign changes of |L| − 1, refined to log|L| = 0;
      PM = (arg L mod 360°) − 180°, the one with the smallest |PM|
      (``inf`` if none).

    The grid is that of :func:`_margin_grid` with its linear part rounded
    up to a 5-smooth number of points (fast FFTs): ∝ order points over
    (0, π/T], a phase step of at most ``_PHASE_STEP`` from z^(−d−1) and
    the polynomial orders, so no crossing falls unseen between two points.
    The cost is O(order·log order) for the grid plus O(crossings·order)
    per refinement step; python-control is not called.
    """
    loop = _Loop(A, B, d, R, S)
    # The order of the loop as one polynomial in z, as in loop_transfer.
    order = max(A.size + len(R), int(d) + B.size + len(S))
    n_lin = max(_N_LIN_MIN, int(math.ceil(math.pi * order / _PHASE_STEP)))
    n_lin = scipy.fft.next_fast_len(n_lin)  # a finer grid, but FFTs of a 5-smooth length
    w_log = math.pi * np.logspace(-5.0, 0.0, _N_LOG)
    w_lin = np.linspace(0.0, math.pi, n_lin + 1)[1:]
    wT, inv = np.unique(np.concatenate([w_log, w_lin]), return_inverse=True)
    L_all = np.concatenate([loop.at(w_log), loop.uniform(n_lin)])
    Lg = np.empty(wT.size, dtype=complex)
    Lg[inv] = L_all

    arg_g = np.angle(-Lg)
    ip = np.nonzero(np.diff(np.sign(arg_g)))[0]
    ip = ip[np.real(Lg[ip]) <= 0.0]
    with np.errstate(divide="ignore"):
        log_g = np.log(np.abs(Lg))
    ig = np.nonzero(np.diff(np.sign(np.abs(Lg) - 1.0)))[0]

    # Both kinds of crossing refined together: one evaluation of L per step.
    n_p = ip.size
    lo = np.concatenate([wT[ip], wT[ig]])
    hi = np.concatenate([wT[ip + 1], wT[ig + 1]])
    f_lo = np.concatenate([arg_g[ip], log_g[ig]])
    f_hi = np.concatenate([arg_g[ip + 1], log_g[ig + 1]])

    def f(w: np.ndarray, which: np.ndarray) -> np.ndarray:
        Lw = loop.at(w)
        with np.errstate(divide="ignore"):
            return np.where(which < n_p, np.angle(-Lw), np.log(np.abs(Lw)))

    w_root = _refine(f, lo, hi, f_lo, f_hi)
    L_root = loop.at(w_root)

    with np.errstate(all="ignore"):
        GM = 1.0 / np.abs(L_root[:n_p])
    if GM.size and not np.isinf(GM).all():
        with np.errstate(all="ignore"):
            lg = np.abs(np.log(GM))
        gm = float(GM[np.nonzero(lg == np.min(lg))[0][0]])
    else:
        gm = math.inf

    PM = np.remainder(np.angle(L_root[n_p:], deg=True), 360.0) - 180.0
    if PM.size:
        pm = float(PM[np.nonzero(np.abs(PM) == np.min(np.abs(PM)))[0][0]])
    else:
        pm = math.inf
    return gm, pm


def margins_reference(L: "control.TransferFunction", T_s: float) -> tuple[float, float]:
    """The former margin computation, by python-control on a dense FRD (slow; tests only).

    ``stability_margins`` on the transfer function itself is not used: its
    polynomial method returns wrong phase margins from d = 9 on (the paper's
    model, λ = 1e-4), and its default 1000-point frequency grid misses
    crossings for large d.  The response is sampled densely enough for the
    loop's order instead; the cost grows faster than d (python-control
    evaluates the interpolated response point by point on a grid ∝ d).
    """
    order = max(L.num[0][0].size, L.den[0][0].size)
    wT, _ = _margin_grid(order)
    import control

    frd = control.frd(L, wT / T_s, smooth=True)
    gm, pm, _sm, _wpc, _wgc, _wms = control.stability_margins(frd)
    return float(gm), float(pm)
