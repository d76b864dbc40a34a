"""Fast stiff-safe simulation of the valve–clutch model at sample time T with a held input.

Method (exponential integration).  Each sample ``T`` is split into ``n_sub``
sub-steps ``h``.  The linear part ``dz/dt = A_p z + b u + c_p + e F`` of each
phase ``p`` is integrated exactly with tables computed once by
``scipy.linalg.expm`` of balanced augmented matrices (the states first scaled
to nominal units): for an interval ``tau`` ::

    Φ = e^{A tau},   Γ0 [b, c_p] = ∫0^tau e^{A (tau-s)} ds [b, c_p],
    Γk e = ∫0^tau e^{A (tau-s)} (s/tau)^k ds e      (k = 0, 1, 2)

for ``tau`` at every fraction ``j / n_grid`` of ``h``.  The magnetic force
``F(i, x)``, the only nonlinearity, is a scalar along ``e``.  Over a sub-step it
is taken as the quadratic through its values at the start, the middle and the
end (exponential Lobatto collocation, fourth order), found by two
fixed-point sweeps that need only the ``x`` and ``i`` rows.  This replaces the
ETD2 predictor–corrector (``F`` held, then ramped), which it contains as its
first sweep: at about the same cost per sample (4 sub-steps against 8) it is
some 1000 times more accurate on a voltage step (x: 3e-10 against 6e-7 of the
range), and that matters because a phase switch turns errors in ``x`` into
errors in the switch time.  The solenoid current obeys a linear ODE and is
exact.

Phase switch.  The exact dense output of the step at the grid fractions is
scanned for a sign change of ``x - alpha`` (and, when ``v`` changes sign near
``alpha``, for a graze out and back); inside the grid cell the crossing is
located on the cubic Hermite interpolant of ``(x, v)`` at the cell ends.  That
cell is redone with a second table set for ``n_fine`` fractions of a cell:
old phase up to the fine point nearest to the crossing, an impulse on ``P_R``
for the remaining snapping error (the phases differ in the ``P_R`` equation
only), then the new phase (and back, for a graze inside the cell).  The rest
of the sub-step is integrated in the new phase, where a further crossing is
handled alike, up to ``_MAX_CROSSINGS`` per sub-step; the next sub-step takes
its phase from its own starting ``x``.  The work per sample is therefore
bounded, also in the chatter band, where the valve oscillates about
``x = alpha``.  Why two levels: ``P_R`` moves at ~3.8e8 Pa/s once the main
orifice opens, so 1e-4 of a 1.5e5 Pa range is a 40 ns error in a switch
time; snapping to the coarse grid with the impulse correction alone leaves
~1e-4 in PRBS runs, the fine level ~1e-6.

The kernels are compiled with numba; a batch loops over runs inside the
compiled code.  :func:`reference_run` is the slow ``solve_ivp(method="Radau")``
reference that the tests and the benchmark compare with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numba
import numpy as np
import scipy.integrate
import scipy.linalg

from codegen.base.config import PlantParams
from codegen.model.plant import I_I, I_PL, I_PR, I_V, I_X, I_XP, N_STATES, Phase, PlantModel

__all__ = [
    "DEFAULT_N_SUB",
    "DEFAULT_N_GRID",
    "DEFAULT_N_FINE",
    "SimulationResult",
    "Simulator",
    "reference_run",
    "default_initial_state",
    "stacked_tables",
    "step_columns",
]

DEFAULT_N_SUB = 4
DEFAULT_N_GRID = 32
DEFAULT_N_FINE = 16

_INPUT_KINDS = ("voltage", "current")


@dataclass(frozen=True)
class SimulationResult:
    """States at the sample boundaries of one run or a batch.

    Attributes
    ----------
    t : ndarray (n + 1,)
        Sample boundary times (s), starting at 0.
    z : ndarray (n + 1, 9) or (runs, n + 1, 9)
        State at each boundary (``z[..., k, :]`` at ``t[k]``); with a held
        current input, ``i`` is the left limit (the current of the sample
        that ends there).
    u : ndarray (n,) or (runs, n)
        The held input, voltage (V) or current (A) per ``input_kind``.
    phase : ndarray of int8, (n + 1,) or (runs, n + 1)
        :class:`~codegen.model.plant.Phase` of each boundary state.
    switches : ndarray of int32, (n,) or (runs, n)
        Phase switches the simulator handled within each sample (for the
        Radau reference: the events located).
    model : PlantModel
    input_kind : str
    """

    t: np.ndarray
    z: np.ndarray
    u: np.ndarray
    phase: np.ndarray
    switches: np.ndarray
    model: PlantModel
    input_kind: str = "voltage"

    @property
    def i(self) -> np.ndarray:
        """Solenoid current (A)."""
        return self.z[..., I_I]

    @property
    def x(self) -> np.ndarray:
        """Plunger displacement (m)."""
        return self.z[..., I_X]

    @property
    def v(self) -> np.ndarray:
        """Plunger velocity (m/s)."""
        return self.z[..., I_V]

    @property
    def P_R(self) -> np.ndarray:
        """Reduced (main-chamber) pressure (Pa)."""
        return self.z[..., I_PR]

    @property
    def P_L(self) -> np.ndarray:
        """Clutch-chamber pressure (Pa)."""
        return self.z[..., I_PL]

    @property
    def x_p(self) -> np.ndarray:
        """Clutch piston displacement (m)."""
        return self.z[..., I_XP]

    @property
    def Q_L(self) -> np.ndarray:
        """Clutch flow K_3 (P_R − P_L) (m³/s)."""
        return self.model.clutch_flow(self.z)

    @property
    def n_switches(self):
        """Total phase switches per run (int, or array over runs)."""
        return self.switches.sum(axis=-1)


# --- compiled kernels --------------------------------------------------------
# All tables live in one flat array TAB and all scratch states in one flat
# array W: numba reference-counts every array argument on every call, which
# costs more than the arithmetic when a dozen arrays are passed per sub-step.
#
# TAB holds blocks of _BLK numbers, one per phase p and interval length j
# (in grid units of the table set): e^{A_p tau} (9 x 9, row-major) at offset
# 0, then five vectors of 9 at _GOFF + 9 k:
#   k = 0: Γ0 b (voltage), 1: Γ0 c_p (affine),
#   k = 2, 3, 4: ∫0^tau e^{A_p (tau - s)} (s/tau)^(k-2) ds e   (force basis).
# The coarse set (sub-step / m) starts at 0, the fine set (grid cell / m2)
# at fb, then PAR = (k_a, k_b, alpha, R) and DIF[p] (10 numbers each: the P_R
# row of (A_p - A_q | c_p - c_q)).

_BLK = 126
_GOFF = 81
_N_PICARD = 2       # fixed-point sweeps of the force collocation (converged at 2)
_MAX_CROSSINGS = 4  # switches handled per sub-step (bounds the work in the chatter band)
# Slots of W (each 9 numbers, the last 2).
_WS, _WE, _WA, _WB, _SX = 0, 9, 18, 27, 36
_W_LEN = 38


@numba.njit(cache=True, inline="always")
def _force(i, x, ka, kb):
    d = kb + x
    return 0.5 * ka * i * i / (d * d)


@numba.njit(cache=True, inline="always")
def _row(W, src, TAB, off, uk, c0, c1, c2, r):
    """Row r of the state reached from W[src:src+9] with the block at off.

    The force is c0 + c1 σ + c2 σ² over the block's interval (σ = s/tau).
    The current is linearly decoupled from the other states (the tables are
    built with that structure exactly), so row 0 needs its diagonal and the
    voltage only, and rows 1..8 skip column 0 and the voltage.
    """
    if r == 0:
        return TAB[off] * W[src] + TAB[off + _GOFF] * uk
    # A pairwise sum, written out: the serial chain of additions is what
    # limits the speed, and numba keeps the order it is given.
    o = off + 9 * r
    s01 = ((TAB[o + 1] * W[src + 1] + TAB[o + 2] * W[src + 2])
           + (TAB[o + 3] * W[src + 3] + TAB[o + 4] * W[src + 4]))
    s23 = ((TAB[o + 5] * W[src + 5] + TAB[o + 6] * W[src + 6])
           + (TAB[o + 7] * W[src + 7] + TAB[o + 8] * W[src + 8]))
    g = off + _GOFF + r
    gs = (TAB[g + 9] + c0 * TAB[g + 18]) + (c1 * TAB[g + 27] + c2 * TAB[g + 36])
    return (s01 + s23) + gs


@numba.njit(cache=True)
def _colloc(W, src, dst, p, L, uk, TAB, base, stride, ka, kb):
    """Advance W[src] over L units of a table set in phase p into W[dst].

    The linear part is exact; the force F(i, x) along the interval is the
    quadratic through its values at the start, the middle node and the end
    (exponential Lobatto collocation), found by fixed-point sweeps that need
    only the x and i rows; the full state follows once.  Returns the force
    polynomial (c0, c1, c2) in σ = s/tau, which gives the dense output.
    """
    off = base + (p * stride + L) * _BLK
    jm = L // 2
    c0 = _force(W[src], W[src + 1], ka, kb)
    ie = _row(W, src, TAB, off, uk, 0.0, 0.0, 0.0, 0)
    xe0 = _row(W, src, TAB, off, uk, c0, 0.0, 0.0, 1)
    ge1 = TAB[off + _GOFF + 28]
    ge2 = TAB[off + _GOFF + 37]
    c1 = 0.0
    c2 = 0.0
    if jm == 0:
        # One unit: the force is linear between the ends.
        for _ in range(_N_PICARD):
            c1 = _force(ie, xe0 + c1 * ge1, ka, kb) - c0
    else:
        fm = jm / L
        offm = base + (p * stride + jm) * _BLK
        im = _row(W, src, TAB, offm, uk, 0.0, 0.0, 0.0, 0)
        xm0 = _row(W, src, TAB, offm, uk, c0, 0.0, 0.0, 1)
        gm1 = fm * TAB[offm + _GOFF + 28]
        gm2 = fm * fm * TAB[offm + _GOFF + 37]
        inv = 1.0 / (fm * (fm - 1.0))
        for _ in range(_N_PICARD):
            ne = _force(ie, xe0 + c1 * ge1 + c2 * ge2, ka, kb) - c0
            nm = _force(im, xm0 + c1 * gm1 + c2 * gm2, ka, kb) - c0
            # Quadratic through (0, c0), (fm, c0 + nm), (1, c0 + ne).
            c2 = (nm - fm * ne) * inv
            c1 = ne - c2
    W[dst] = ie
    for r in range(1, 9):
        W[dst + r] = _row(W, src, TAB, off, uk, c0, c1, c2, r)
    return c0, c1, c2


@numba.njit(cache=True, inline="always")
def _herm(a0, d0, a1, d1, s):
    """Cubic Hermite interpolant on [0, 1] (values a, scaled slopes d) at s."""
    s2 = s * s
    s3 = s2 * s
    return ((2.0 * s3 - 3.0 * s2 + 1.0) * a0 + (s3 - 2.0 * s2 + s) * d0
            + (-2.0 * s3 + 3.0 * s2) * a1 + (s3 - s2) * d1)


@numba.njit(cache=True, inline="always")
def _dherm(a0, d0, a1, d1, s):
    return ((6.0 * s * s - 6.0 * s) * (a0 - a1) + (3.0 * s * s - 4.0 * s + 1.0) * d0
            + (3.0 * s * s - 2.0 * s) * d1)


@numba.njit(cache=True)
def _bisect_herm(a0, d0, a1, d1, lo, hi):
    """Root of the Hermite cubic in [lo, hi], its sign at lo differing from the one at hi."""
    glo = _herm(a0, d0, a1, d1, lo)
    ghi = _herm(a0, d0, a1, d1, hi)
    up = glo > 0.0
    for _ in range(30):
        s = 0.5 * (lo + hi)
        g = _herm(a0, d0, a1, d1, s)
        if (g > 0.0) == up:
            lo = s
            glo = g
        else:
            hi = s
            ghi = g
    den = glo - ghi
    return lo + (hi - lo) * (glo / den) if den != 0.0 else 0.5 * (lo + hi)


@numba.njit(cache=True)
def _find_crossing(W, src, p, L, uk, c0, c1, c2, TAB, stride, alpha, h_cell, xe, ve):
    """Locate where x leaves phase p's side within L grid cells from W[src].

    Scans the exact dense output cell by cell; inside a cell, x is the cubic
    Hermite interpolant of (x, v) at its ends.  A cell where v changes sign is
    checked for a graze (out and back across alpha inside the cell).
    Returns the cell index (-1 if none) and writes the crossing fraction of
    that cell to W[_SX] and, for a graze, the return to W[_SX + 1] (else -1).
    """
    side = p == 1
    xa = W[src + 1]
    va = W[src + 2]
    for jj in range(1, L + 1):
        if jj == L:
            xb = xe
            vb = ve
        else:
            f = jj / L
            off = (p * stride + jj) * _BLK
            xb = _row(W, src, TAB, off, uk, c0, c1 * f, c2 * f * f, 1)
            vb = _row(W, src, TAB, off, uk, c0, c1 * f, c2 * f * f, 2)
        a0 = xa - alpha
        a1 = xb - alpha
        d0 = h_cell * va
        d1 = h_cell * vb
        if (a1 > 0.0) != side:
            W[_SX] = _bisect_herm(a0, d0, a1, d1, 0.0, 1.0)
            W[_SX + 1] = -1.0
            return jj - 1
        if va * vb < 0.0:
            # Extremum inside the cell: locate it on the Hermite cubic.
            lo = 0.0
            hi = 1.0
            up = _dherm(a0, d0, a1, d1, lo) > 0.0
            for _ in range(30):
                s = 0.5 * (lo + hi)
                if (_dherm(a0, d0, a1, d1, s) > 0.0) == up:
                    lo = s
                else:
                    hi = s
            se = 0.5 * (lo + hi)
            if (_herm(a0, d0, a1, d1, se) > 0.0) != side:
                W[_SX] = _bisect_herm(a0, d0, a1, d1, 0.0, se)
                W[_SX + 1] = _bisect_herm(a0, d0, a1, d1, se, 1.0)
                return jj - 1
        xa = xb
        va = vb
    return -1


@numba.njit(cache=True)
def _switch_impulse(W, w, p, s, k, m2, h_cell, TAB, db):
    """Correct W[w] for leaving phase p at fine point k/m2 instead of at s (cell units).

    Between the two times the other phase's equations hold; the phases
    differ in the P_R equation only, so to first order that is an impulse
    on P_R; with the fine grid the error left is O((h_cell / m2)²).
    """
    o = db + 10 * p
    d = TAB[o + 9]
    for c in range(9):
        d += TAB[o + c] * W[w + c]
    W[w + 5] += d * (s - k / m2) * h_cell


@numba.njit(cache=True)
def _fine(W, src, dst, p, k, uk, TAB, fb, m2, ka, kb):
    """Advance W[src] over k fine units (of a cell / m2) in phase p into W[dst]."""
    if k == 0:
        for r in range(9):
            W[dst + r] = W[src + r]
    else:
        _colloc(W, src, dst, p, k, uk, TAB, fb, m2 + 1, ka, kb)


@numba.njit(cache=True)
def _advance(z, uk, cur, TAB, W, n_sub, m, m2, h):
    """Advance z (9,) in place over one sample; return the phase switches handled.

    Each sub-step is integrated in phase p until a crossing of x = alpha is
    found on the dense output; the grid cell that holds it is redone with the
    fine tables, switching phase at the fine point nearest to the crossing
    (and back, for a graze inside the cell), and the rest of the sub-step is
    integrated in the new phase.  At most _MAX_CROSSINGS switches are handled
    per sub-step, so the work per sample is bounded.
    """
    fb = 2 * (m + 1) * _BLK
    pb = fb + 2 * (m2 + 1) * _BLK
    db = pb + 4
    ka = TAB[pb]
    kb = TAB[pb + 1]
    alpha = TAB[pb + 2]
    ik = 0.0
    if cur:
        # A held current: start at it and drive the (exact) solenoid
        # equation with the voltage that keeps it constant.
        ik = uk
        uk = TAB[pb + 3] * ik
        z[0] = ik
    h_cell = h / m
    nsw = 0
    for _ in range(n_sub):
        p = 1 if z[1] > alpha else 0
        j0 = 0
        for r in range(9):
            W[_WS + r] = z[r]
        ncross = 0
        while True:
            L = m - j0
            c0, c1, c2 = _colloc(W, _WS, _WE, p, L, uk, TAB, 0, m + 1, ka, kb)
            if ncross >= _MAX_CROSSINGS:
                break
            xs = W[_WS + 1]
            vs = W[_WS + 2]
            xe = W[_WE + 1]
            ve = W[_WE + 2]
            if (xe > alpha) == (p == 1):
                # Same side at both ends: a graze needs an extremum of x
                # (v changes sign) that gets near alpha; v is close to
                # linear over a sub-step, so |x - x_end| < 4 |v|max tau.
                near = min(abs(xs - alpha), abs(xe - alpha)) < 4.0 * max(abs(vs), abs(ve)) * (L * h_cell)
                if vs * ve >= 0.0 or not near:
                    break
            jc = _find_crossing(W, _WS, p, L, uk, c0, c1, c2, TAB, m + 1, alpha, h_cell, xe, ve)
            if jc < 0:
                break
            # State at the start of the crossing cell, from the dense output.
            if jc == 0:
                for r in range(9):
                    W[_WA + r] = W[_WS + r]
            else:
                f = jc / L
                off = (p * (m + 1) + jc) * _BLK
                for r in range(9):
                    W[_WA + r] = _row(W, _WS, TAB, off, uk, c0, c1 * f, c2 * f * f, r)
            s1 = W[_SX]
            s2 = W[_SX + 1]
            k1 = min(int(np.floor(s1 * m2 + 0.5)), m2)
            _fine(W, _WA, _WB, p, k1, uk, TAB, fb, m2, ka, kb)
            _switch_impulse(W, _WB, p, s1, k1, m2, h_cell, TAB, db)
            q = 1 - p
            if s2 >= 0.0:
                k2 = max(min(int(np.floor(s2 * m2 + 0.5)), m2), k1)
                _fine(W, _WB, _WA, q, k2 - k1, uk, TAB, fb, m2, ka, kb)
                _switch_impulse(W, _WA, q, s2, k2, m2, h_cell, TAB, db)
                _fine(W, _WA, _WS, p, m2 - k2, uk, TAB, fb, m2, ka, kb)
                nsw += 2
                ncross += 2
            else:
                _fine(W, _WB, _WS, q, m2 - k1, uk, TAB, fb, m2, ka, kb)
                p = q
                nsw += 1
                ncross += 1
            # W[_WS] is now the state at grid point j0 + jc + 1, in phase p.
            j0 += jc + 1
            if j0 == m:
                for r in range(9):
                    W[_WE + r] = W[_WS + r]
                break
        for r in range(9):
            z[r] = W[_WE + r]
        if cur:
            z[0] = ik
    return nsw


@numba.njit(cache=True)
def _run_kernel(z0, u, cur, TAB, n_sub, m, m2, h, zout, phout, swout):
    runs, n = u.shape
    alpha = TAB[2 * (m + 1) * _BLK + 2 * (m2 + 1) * _BLK + 2]
    z = np.empty(9)
    W = np.empty(_W_LEN)
    for k in range(runs):
        for r in range(9):
            z[r] = z0[k, r]
            zout[k, 0, r] = z[r]
        phout[k, 0] = 1 if z[1] > alpha else 0
        for s in range(n):
            swout[k, s] = _advance(z, u[k, s], cur, TAB, W, n_sub, m, m2, h)
            for r in range(9):
                zout[k, s + 1, r] = z[r]
            phout[k, s + 1] = 1 if z[1] > alpha else 0


@numba.njit(cache=True)
def _step_kernel(z0, u, cur, TAB, n_sub, m, m2, h, zout):
    runs = z0.shape[0]
    z = np.empty(9)
    W = np.empty(_W_LEN)
    for k in range(runs):
        for r in range(9):
            z[r] = z0[k, r]
        _advance(z, u[k], cur, TAB, W, n_sub, m, m2, h)
        for r in range(9):
            zout[k, r] = z[r]


@numba.njit(cache=True)
def _step_columns_kernel(z, u, TABS, which, n_sub, m, m2, h):
    # As _step_kernel (voltage input), with the table set of each row's own plant.
    zz = np.empty(9)
    W = np.empty(_W_LEN)
    for k in range(z.shape[0]):
        for r in range(9):
            zz[r] = z[k, r]
        _advance(zz, u[k], False, TABS[which[k]], W, n_sub, m, m2, h)
        for r in range(9):
            z[k, r] = zz[r]


def stacked_tables(sims: Sequence["Simulator"]) -> np.ndarray:
    """The table sets of several simulators of one resolution, one row each, for :func:`step_columns`.

    Parameters
    ----------
    sims : sequence of Simulator
        Simulators of the same ``T``, ``n_sub``, ``n_grid`` and ``n_fine``
        (their plants may differ).

    Returns
    -------
    ndarray, shape (len(sims), table length)

    Raises
    ------
    ValueError
        When the simulators differ in T or resolution (their tables would not line up).
    """
    s0 = sims[0]
    for s in sims:
        if (s.n_sub, s.n_grid, s.n_fine, s.h) != (s0.n_sub, s0.n_grid, s0.n_fine, s0.h):
            raise ValueError("the column plants must share T and the simulator's resolution")
    return np.ascontiguousarray(np.stack([s._tab for s in sims]))


def step_columns(z: np.ndarray, u: np.ndarray, tables: np.ndarray, which: np.ndarray, sim: "Simulator") -> None:
    """Advance every row of ``z`` one sample in place, row k with the plant of ``tables[which[k]]``.

    Per row the IEEE-754 operations of :meth:`Simulator.step` with that
    plant's simulator (the same compiled sample step), voltage input.

    Parameters
    ----------
    z : ndarray, shape (rows, 9)
        C-contiguous float64 states, overwritten with the next ones.
    u : ndarray, shape (rows,)
        Voltage held over the sample.
    tables : ndarray
        :func:`stacked_tables` of the simulators.
    which : ndarray of int64, shape (rows,)
        Row of ``tables`` for each row of ``z``.
    sim : Simulator
        Any of the stacked simulators (gives the resolution).
    """
    _step_columns_kernel(z, np.ascontiguousarray(u, dtype=np.float64), tables, which, sim.n_sub, sim.n_grid,
                         sim.n_fine, sim.h)


# --- tables ------------------------------------------------------------------

def _expm_balanced(M: np.ndarray) -> np.ndarray:
    """expm(M) computed on the balanced matrix (entries span ~20 decades otherwise)."""
    Mb, (sc, _) = scipy.linalg.matrix_balance(M, permute=False, separate=True)
    return sc[:, None] * scipy.linalg.expm(Mb) / sc[None, :]


def _tables(model: PlantModel, h: float, m: int) -> tuple[np.ndarray, np.ndarray]:
    """PHI (2, m+1, 9, 9) and G (2, m+1, 5, 9) for the grid fractions j/m of a sub-step."""
    n = N_STATES
    for p in (0, 1):
        A = model.A_matrix(p)
        if (np.any(A[I_I, 1:] != 0) or np.any(A[1:, I_I] != 0) or np.any(model.input_vector[1:] != 0)
                or model.affine(p)[I_I] != 0 or model.force_vector[I_I] != 0):
            raise ValueError("the kernel assumes the solenoid current is linearly decoupled")
    S = model.state_scales
    PHI = np.zeros((2, m + 1, n, n))
    G = np.zeros((2, m + 1, 5, n))
    for p in (Phase.DISCHARGING, Phase.CHARGING):
        # Scaled states z / S make the entries of A reflect time constants
        # only; balancing then evens out what is left before expm.
        As = model.A_matrix(p) / S[:, None] * S[None, :]
        b = model.input_vector / S
        c = model.affine(p) / S
        e = model.force_vector / S
        PHI[p, 0] = np.eye(n)
        for j in range(1, m + 1):
            tau = h * j / m
            # Augmented system in normalised time σ = s/tau: constant inputs
            # for b and c, and a chain y0' = y1, y1' = y2 driving e, so that
            # the unit initial y_k gives the response to σ^k / k!.
            M = np.zeros((n + 5, n + 5))
            M[:n, :n] = As * tau
            M[:n, n] = b * tau
            M[:n, n + 1] = c * tau
            M[:n, n + 2] = e * tau
            M[n + 2, n + 3] = 1.0
            M[n + 3, n + 4] = 1.0
            E = _expm_balanced(M)
            PHI[p, j] = S[:, None] * E[:n, :n] / S[None, :]
            G[p, j, 0] = S * E[:n, n]
            G[p, j, 1] = S * E[:n, n + 1]
            G[p, j, 2] = S * E[:n, n + 2]
            G[p, j, 3] = S * E[:n, n + 3]
            G[p, j, 4] = 2.0 * S * E[:n, n + 4]
    # The current obeys its own linear ODE and enters the rest only through
    # F: make that structure exact so that the kernel may skip the zeros.
    PHI[:, :, 0, 1:] = 0.0
    PHI[:, :, 1:, 0] = 0.0
    G[:, :, 0, 1:] = 0.0
    G[:, :, 1:, 0] = 0.0
    return PHI, G


def _phase_difference(model: PlantModel) -> np.ndarray:
    """DIF[p] = P_R row of (A_p - A_q | c_p - c_q), q the other phase."""
    dif = np.zeros((2, N_STATES + 1))
    for p in (0, 1):
        dif[p, :N_STATES] = model.A_matrix(p)[I_PR] - model.A_matrix(1 - p)[I_PR]
        dif[p, N_STATES] = model.affine(p)[I_PR] - model.affine(1 - p)[I_PR]
    other = np.delete(np.arange(N_STATES), I_PR)
    for p in (0, 1):
        dA = model.A_matrix(p) - model.A_matrix(1 - p)
        if np.any(dA[other] != 0.0) or np.any((model.affine(p) - model.affine(1 - p))[other] != 0.0):
            raise ValueError("the phases must differ in the P_R equation only")
    return dif


def _pack(model: PlantModel, h: float, m: int, m2: int) -> np.ndarray:
    """The flat table array TAB of the kernels (layout above _BLK)."""
    blocks = []
    for hh, mm in ((h, m), (h / m, m2)):
        PHI, G = _tables(model, hh, mm)
        blocks.append(np.concatenate([PHI.reshape(2, mm + 1, 81), G.reshape(2, mm + 1, 45)], axis=2).ravel())
    p = model.params
    par = np.array([p.k_a, p.k_b, p.alpha, p.R])
    return np.ascontiguousarray(np.concatenate(blocks + [par, _phase_difference(model).ravel()]))


def default_initial_state(model: PlantModel, u0: float, input_kind: str = "voltage") -> np.ndarray:
    """Equilibrium for the held input ``u0``, or zeros if there is none (chatter band).

    Parameters
    ----------
    model : PlantModel
    u0 : float
        First input sample, voltage (V) or current (A).
    input_kind : {"voltage", "current"}

    Returns
    -------
    ndarray (9,)
    """
    z = model.equilibrium(float(u0), input_kind=input_kind)
    return np.zeros(N_STATES) if z is None else z


def _check_kind(input_kind: str) -> bool:
    if input_kind not in _INPUT_KINDS:
        raise ValueError(f"input_kind must be 'voltage' or 'current' (got {input_kind!r})")
    return input_kind == "current"


def _initial_states(model, u2, z0, input_kind) -> np.ndarray:
    runs = u2.shape[0]
    if z0 is None:
        cache: dict[float, np.ndarray] = {}
        out = np.empty((runs, N_STATES))
        for k in range(runs):
            key = float(u2[k, 0]) if u2.shape[1] else 0.0
            if key not in cache:
                cache[key] = default_initial_state(model, key, input_kind)
            out[k] = cache[key]
        return out
    z0 = np.asarray(z0, dtype=np.float64)
    if z0.shape == (N_STATES,):
        return np.ascontiguousarray(np.broadcast_to(z0, (runs, N_STATES)))
    if z0.shape == (runs, N_STATES):
        return np.ascontiguousarray(z0)
    raise ValueError(f"z0 must have shape (9,) or ({runs}, 9) (got {z0.shape})")


class Simulator:
    """Exponential-integrator simulator of the valve–clutch plant with a zero-order-hold input.

    Parameters
    ----------
    plant : PlantModel or PlantParams, optional
        The plant (default: Table 1).
    T : float
        Sample time (s) over which each input value is held.
    n_sub : int
        Sub-steps per sample (default 4: about 1e-6 of each signal's range
        against a Radau reference on a phase-switching PRBS at T = 1 ms).
    n_grid : int
        Grid fractions of a sub-step: dense output for locating a switch.
    n_fine : int
        Fractions of a grid cell to which a switch time is snapped (the rest
        is corrected to first order).

    Notes
    -----
    Building one costs ``2 (n_grid + n_fine)`` matrix exponentials; the first
    run in a fresh environment also compiles the numba kernels (cached on disk
    afterwards).

    Examples
    --------
    >>> sim = Simulator(T=1e-3)
    >>> res = sim.run(np.full(200, 0.08))
    >>> res.z.shape
    (201, 9)
    """

    def __init__(self, plant: PlantModel | PlantParams | None = None, T: float = 1e-3,
                 n_sub: int = DEFAULT_N_SUB, n_grid: int = DEFAULT_N_GRID,
                 n_fine: int = DEFAULT_N_FINE):
        if plant is None:
            plant = PlantModel()
        elif isinstance(plant, PlantParams):
            plant = PlantModel(plant)
        elif not isinstance(plant, PlantModel):
            raise TypeError(f"plant must be a PlantModel or PlantParams (got {type(plant).__name__})")
        if not (np.isfinite(T) and T > 0):
            raise ValueError(f"T must be a positive number of seconds (got {T!r})")
        if int(n_sub) != n_sub or n_sub < 1:
            raise ValueError(f"n_sub must be a positive integer (got {n_sub!r})")
        for name, val in (("n_grid", n_grid), ("n_fine", n_fine)):
            if int(val) != val or val < 2:
                raise ValueError(f"{name} must be an integer >= 2 (got {val!r})")
        self.model = plant
        self.T = float(T)
        self.n_sub = int(n_sub)
        self.n_grid = int(n_grid)
        self.n_fine = int(n_fine)
        self.h = self.T / self.n_sub
        self._tab = _pack(plant, self.h, self.n_grid, self.n_fine)

    def __repr__(self) -> str:
        return f"Simulator(T={self.T!r}, n_sub={self.n_sub}, n_grid={self.n_grid}, n_fine={self.n_fine})"

    def initial_state(self, u0: float, input_kind: str = "voltage") -> np.ndarray:
        """Default initial state for a run whose first input is ``u0``."""
        _check_kind(input_kind)
        return default_initial_state(self.model, u0, input_kind)

    def run(self, u, z0=None, input_kind: str = "voltage") -> SimulationResult:
        """Simulate held inputs from ``z0``.

        Parameters
        ----------
        u : array_like, shape (n,) or (runs, n)
            Input held over each sample: voltage (V), or with
            ``input_kind="current"`` the solenoid current (A), which then
            replaces the solenoid equation.
        z0 : array_like, shape (9,) or (runs, 9), optional
            Initial state; default: the equilibrium for each run's first
            input, or zeros when there is none.
        input_kind : {"voltage", "current"}

        Returns
        -------
        SimulationResult
            States at the n + 1 sample boundaries.

        Raises
        ------
        ValueError
            On a bad shape, a non-finite input or an unknown ``input_kind``.
        """
        cur = _check_kind(input_kind)
        u = np.asarray(u, dtype=np.float64)
        if u.ndim not in (1, 2):
            raise ValueError(f"u must have shape (n,) or (runs, n) (got {u.shape})")
        if not np.all(np.isfinite(u)):
            raise ValueError("u must be finite")
        u2 = np.ascontiguousarray(u.reshape(1, -1) if u.ndim == 1 else u)
        zi = _initial_states(self.model, u2, z0, input_kind)
        if not np.all(np.isfinite(zi)):
            raise ValueError("z0 must be finite")
        runs, n = u2.shape
        zout = np.empty((runs, n + 1, N_STATES))
        phout = np.empty((runs, n + 1), dtype=np.int8)
        swout = np.empty((runs, n), dtype=np.int32)
        _run_kernel(zi, u2, cur, self._tab, self.n_sub, self.n_grid, self.n_fine, self.h,
                    zout, phout, swout)
        if u.ndim == 1:
            zout, phout, swout = zout[0], phout[0], swout[0]
        return SimulationResult(t=self.T * np.arange(n + 1), z=zout, u=u.copy(), phase=phout,
                                switches=swout, model=self.model, input_kind=input_kind)

    def step(self, z, u, input_kind: str = "voltage", out=None) -> np.ndarray:
        """Advance one sample: the state(s) at the next sample boundary.

        Parameters
        ----------
        z : array_like, shape (9,) or (runs, 9)
            State(s) now.
        u : float or array_like (runs,)
            Input held over the sample (voltage, or current per ``input_kind``).
        input_kind : {"voltage", "current"}
        out : ndarray, optional
            Float64 C-contiguous array of ``z``'s shape to write into (saves an
            allocation in a closed loop); may be ``z`` itself.

        Returns
        -------
        ndarray, shape of ``z``
        """
        cur = input_kind == "current"
        if not cur and input_kind != "voltage":
            _check_kind(input_kind)
        z = np.asarray(z, dtype=np.float64)
        if z.shape[-1:] != (N_STATES,) or z.ndim > 2:
            raise ValueError(f"z must have shape (9,) or (runs, 9) (got {z.shape})")
        single = z.ndim == 1
        z2 = z.reshape(1, N_STATES) if single else z
        runs = z2.shape[0]
        u1 = np.asarray(u, dtype=np.float64).reshape(-1)
        if u1.shape[0] != runs:
            if u1.shape[0] != 1:
                raise ValueError(f"u must be a scalar or have shape ({runs},) (got {np.shape(u)})")
            u1 = np.full(runs, u1[0])
        if out is None:
            out = np.empty((runs, N_STATES))
            res = out[0] if single else out
        else:
            if (not isinstance(out, np.ndarray) or out.shape != z.shape or out.dtype != np.float64
                    or not out.flags.c_contiguous):
                raise ValueError(f"out must be a C-contiguous float64 array of shape {z.shape}")
            res = out
            out = out.reshape(1, N_STATES) if single else out
        _step_kernel(np.ascontiguousarray(z2), u1, cur, self._tab, self.n_sub, self.n_grid,
                     self.n_fine, self.h, out)
        return res


# --- reference ---------------------------------------------------------------

def reference_run(model: PlantModel, T: float, u, z0=None, input_kind: str = "voltage",
                  rtol: float = 1e-10, atol_rel: float = 1e-10,
                  max_switches: int = 100_000) -> SimulationResult:
    """Slow reference: ``solve_ivp(method="Radau")`` restarted at every phase switch.

    The switch is a terminal event on ``x − alpha`` (direction away from the
    current phase), after which integration restarts in the other phase;
    the input is constant between changes of its held value.

    Parameters
    ----------
    model : PlantModel
    T : float
        Sample time (s).
    u : array_like (n,)
        Held input per sample (one trajectory).
    z0 : array_like (9,), optional
        Initial state; default as in :meth:`Simulator.run`.
    input_kind : {"voltage", "current"}
    rtol : float
        Relative tolerance of Radau.
    atol_rel : float
        Absolute tolerance per state, times :attr:`PlantModel.state_scales`.
    max_switches : int
        Give up (RuntimeError) after this many phase switches.

    Returns
    -------
    SimulationResult
        ``switches`` counts the located events per sample.
    """
    cur = _check_kind(input_kind)
    u = np.asarray(u, dtype=np.float64)
    if u.ndim != 1:
        raise ValueError("reference_run takes one trajectory: u of shape (n,)")
    n = u.shape[0]
    z = (default_initial_state(model, u[0], input_kind) if z0 is None
         else np.array(z0, dtype=np.float64))
    p = model.params
    atol = atol_rel * model.state_scales
    tb = T * np.arange(n + 1)
    zout = np.empty((n + 1, N_STATES))
    zout[0] = z
    sw = np.zeros(n, dtype=np.int32)
    phase = int(model.phase_of(z[I_X]))
    ka, kb, alpha = p.k_a, p.k_b, p.alpha
    e = model.force_vector
    nsw = 0
    k = 0
    while k < n:
        k_end = k + 1
        while k_end < n and u[k_end] == u[k]:
            k_end += 1
        uk = u[k]
        if cur:
            z[I_I] = uk
            u_volt = p.R * uk
        else:
            u_volt = uk
        t, t_end = tb[k], tb[k_end]
        while True:
            A = model.A_matrix(phase)
            cb = model.affine(phase) + u_volt * model.input_vector
            if cur:
                A = A.copy()
                A[I_I, I_I] = 0.0  # the held current does not evolve
                cb = cb.copy()
                cb[I_I] = 0.0

            def fun(_t, y, A=A, cb=cb):
                d = kb + y[1]
                return A @ y + cb + (0.5 * ka * y[0] * y[0] / (d * d)) * e

            def jac(_t, y, A=A):
                J = A.copy()
                d = kb + y[1]
                J[I_V, I_I] += ka * y[0] / (d * d) * e[I_V]
                J[I_V, I_X] -= ka * y[0] * y[0] / (d * d * d) * e[I_V]
                return J

            def event(_t, y):
                return y[1] - alpha

            event.terminal = True
            # Leave the current phase only: the restart point sits on x = alpha.
            event.direction = -1.0 if phase == Phase.CHARGING else 1.0
            idx = np.arange(k + 1, k_end + 1)
            t_eval = tb[idx]
            keep = t_eval > t
            sol = scipy.integrate.solve_ivp(fun, (t, t_end), z, method="Radau", rtol=rtol, atol=atol,
                                            jac=jac, events=event, t_eval=t_eval[keep])
            if sol.status < 0:
                raise RuntimeError(f"reference: solve_ivp failed at t = {t:.6g} s: {sol.message}")
            ts = np.asarray(sol.t, dtype=np.float64)
            ys = np.asarray(sol.y, dtype=np.float64).reshape(N_STATES, -1)
            got = idx[keep][: ts.shape[0]]
            zout[got] = ys.T
            if sol.status == 1 and sol.t_events[0].size:
                t = float(sol.t_events[0][0])
                z = np.array(sol.y_events[0][0])
                phase = 1 - phase
                nsw += 1
                sw[min(int(np.floor(t / T)), n - 1)] += 1
                if nsw > max_switches:
                    raise RuntimeError(f"reference: more than {max_switches} phase switches")
                if t >= t_end:
                    zout[k_end] = z
                    break
                continue
            z = np.array(ys[:, -1]) if ys.shape[1] else z
            break
        k = k_end
    if cur:
        zout[1:, I_I] = u  # left limit: the current of the sample that ends there
    ph = (zout[:, I_X] > alpha).astype(np.int8)
    return SimulationResult(t=tb, z=zout, u=u.copy(), phase=ph, switches=sw, model=model,
                            input_kind=input_kind)
