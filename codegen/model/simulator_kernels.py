"""The simulator's compiled (numba) kernels: one sample of the exponential integrator with its phase switches.

The method is described in :mod:`codegen.model.simulator`; the tables the
kernels read are built by :mod:`codegen.model.simulator_tables`.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["run_kernel", "step_kernel", "step_columns_kernel"]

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
def run_kernel(z0, u, cur, TAB, n_sub, m, m2, h, zout, phout, swout):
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
def step_kernel(z0, u, cur, TAB, n_sub, m, m2, h, zout):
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
def step_columns_kernel(z, u, TABS, which, n_sub, m, m2, h):
    # As step_kernel (voltage input), with the table set of each row's own plant.
    zz = np.empty(9)
    W = np.empty(_W_LEN)
    for k in range(z.shape[0]):
        for r in range(9):
            zz[r] = z[k, r]
        _advance(zz, u[k], False, TABS[which[k]], W, n_sub, m, m2, h)
        for r in range(9):
            z[k, r] = zz[r]
