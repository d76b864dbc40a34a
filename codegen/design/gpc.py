"""GPC design: CARIMA predictor, Diophantine recursion, gains, RST form and closed-loop checks.

The T-filter (observer polynomial, Clarke, Mohtadi & Tuffs) enters through
the CARIMA model with coloured noise::

    A y(k) = q^(−d) B u(k−1) + T e(k)/Δ,     Ã = ΔA,   T monic, stable.

Diophantine identities, for j = hi..hp (j_a = j − d)::

    T   = E_j Ã + q^(−j) F_j             E_j: first j terms of T/Ã; deg F_j = max(na, nt − j)
    E_j B = G_j T + q^(−j_a) Γ_j         G_j: first j_a terms of B/Ã (the step response)

F_j follows from the Camacho–Bordons recursion started from F_0 = T
(:func:`diophantine`).  G_j does not depend on T, so neither do the G
matrix and γ.  The prediction with the filtered signals y_f = y/T and
Δu_f = Δu/T is ŷ(k+j) = F_j y_f(k) + Γ_j Δu_f(k−1) + G_j Δu(future).  With
w(k+j) = α^j y(k) + (1 − α^j) r(k) and Δu(k) = Σ γ_j (w(k+j) − free
response), multiplying by T gives the incremental RST law the C runs
(unchanged structure)::

    R = T + q⁻¹ Σ γ_j Γ_j           (monic, max(nt + 1, d + nb + 1) coefficients)
    S = Σ γ_j (F_j − α^j T)          (max(na + 1, nt + 1) coefficients)
    T_ref = T(1)·Σ γ_j (1 − α^j)      (the one reference coefficient, ``DelayDesign.T``)

F_j(1) = T(1), so S(1) = T_ref: no steady-state error.  The closed-loop
polynomial is A·Δ·R + q^(−d−1)·B·S = T·P_c, P_c that of the same design
with T = 1: the T roots are closed-loop poles.  The reference enters as
the scalar T_ref·r(k) (equivalently, the filtered law with the setpoint
T(1)·r/T), so T's poles also shape the setpoint response
y/r = T_ref·q^(−d−1)B/(T·P_c).  That is deliberate: it keeps the C's single
reference coefficient.  T = 1 (the default) takes the original code path
and gives the original designs bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from codegen.base.config import GpcSpec
from codegen.design.arx_model import EPS, DesignError, checked_model
from codegen.design.margins import loop_transfer, stability_margins

__all__ = [
    "DesignError",
    "DelayDesign",
    "diophantine",
    "design_delay",
    "design_table",
    "characteristic_polynomial",
    "loop_transfer",
    "closed_loop_arx",
]

# A trailing coefficient of the closed-loop polynomial whose magnitude is
# below this many ulps of the sum of the magnitudes that formed it is
# rounding noise (see _trim_noise).
_NOISE_ULPS = 1e3
# Beyond this condition number (GᵀG + λI) is singular in double precision.
_MAX_COND = 1e12




@dataclass(frozen=True)
class DelayDesign:
    """The GPC designed for one network delay ``d``, in predictor and RST form.

    The control law is incremental::

        R(q⁻¹) Δu(k) = T[0]·r(k) − S(q⁻¹) y(k),     u(k) = u(k−1) + Δu(k)

    with ``R = (1, r1, …)`` monic, of length max(d + nb, nt) + 1, acting on
    Δu(k), Δu(k−1), …; ``S`` of length max(na, nt) + 1 acting on y(k),
    y(k−1), …; ``T`` a single coefficient.  S(1) = T[0], so the loop has no
    steady-state error.  nt is the degree of the T-filter ``t_filter`` (0
    without one); see the module docstring for R, S and T with a T-filter.

    Attributes
    ----------
    d, hi, hp, hc : int
        Delay, minimum and maximum prediction horizon (absolute: j runs over
        hi..hp), control horizon.
    lam, alpha : float
        Control weight λ and reference-trajectory pole a.
    gamma : tuple of float
        First row of (GᵀG + λI)⁻¹Gᵀ, one weight per j = hi..hp.
    F : tuple of tuple of float
        F_j for j = hi..hp (coefficients of y(k), y(k−1), …, y(k−na)); with a
        T-filter of y_f(k), y_f(k−1), … (y_f = y/T), max(na, nt) + 1 of them.
    H : tuple of tuple of float
        H_j for j = hi..hp (coefficients of Δu(k−1), …, Δu(k−d−nb)); with a
        T-filter Γ_j, coefficients of Δu_f(k−1), … (Δu_f = Δu/T),
        max(d + nb, nt) of them.
    G : tuple of tuple of float
        Forced-response matrix: ``G[j−hi][m]`` multiplies Δu(k+m).
    R, S, T : tuple of float
        The RST polynomials in q⁻¹ (see above).
    t_filter : tuple of float
        The T-filter T(q⁻¹), monic; ``(1.0,)`` is none (the paper).
    poles : tuple of complex or None
        Roots (in z) of P = AΔR + q^(−d−1)BS, largest modulus first (with a
        T-filter they include the roots of T).
        None (as are the fields below) when the design was not analysed.
    spectral_radius, stability_margin : float or None
        max |pole| and 1 − max |pole|.
    gain_margin, phase_margin_deg : float or None
        Margins of the loop L = q^(−d−1)BS / (AΔR), defined as by
        :func:`control.stability_margins` (gain margin as a ratio, not dB;
        ``inf`` when there is no crossover), computed in numpy by
        :func:`stability_margins`.
    """

    d: int
    hi: int
    hp: int
    hc: int
    lam: float
    alpha: float
    gamma: tuple[float, ...]
    F: tuple[tuple[float, ...], ...]
    H: tuple[tuple[float, ...], ...]
    G: tuple[tuple[float, ...], ...]
    R: tuple[float, ...]
    S: tuple[float, ...]
    T: tuple[float, ...]
    poles: tuple[complex, ...] | None = None
    spectral_radius: float | None = None
    stability_margin: float | None = None
    gain_margin: float | None = None
    phase_margin_deg: float | None = None
    t_filter: tuple[float, ...] = (1.0,)


# --- validation ----------------------------------------------------------------



def _t_filter(t: Sequence[float]) -> np.ndarray:
    """The T-filter as an array: monic, finite, its roots strictly inside the unit circle."""
    t = np.asarray(t, dtype=float).ravel()
    if t.size < 1 or t[0] != 1.0:
        raise DesignError(f"t_filter must be monic (t_filter[0] = 1), got {t.tolist()!r}", field="gpc.t_filter")
    if not np.all(np.isfinite(t)):
        raise DesignError("t_filter must hold finite numbers", field="gpc.t_filter")
    if t.size > 1:
        rho = float(np.max(np.abs(np.roots(t))))
        if not rho < 1.0:
            # y/T and Δu/T must be stable filters; the roots of T are closed-loop poles.
            raise DesignError(
                f"t_filter roots must lie inside the unit circle (largest |root| {rho:.6g})", field="gpc.t_filter")
    return t


def _check_horizons(hc: int, hi_after_delay: int, hp_after_delay: int, lam: float,
                    alpha: float) -> None:
    if int(hc) != hc or hc < 1:
        raise DesignError(f"hc must be an integer >= 1, got {hc!r}", field="gpc.hc")
    if int(hi_after_delay) != hi_after_delay or hi_after_delay < 1:
        # j >= d + 1 is the first output the current Δu(k) can reach.
        raise DesignError(f"hi_after_delay must be an integer >= 1, got {hi_after_delay!r}", field="gpc.hi_after_delay")
    if int(hp_after_delay) != hp_after_delay or hp_after_delay < hi_after_delay:
        raise DesignError(
            f"hp_after_delay must be an integer >= hi_after_delay = {hi_after_delay}, "
            f"got {hp_after_delay!r}", field="gpc.hp_after_delay"
        )
    if not (math.isfinite(lam) and lam >= 0.0):
        raise DesignError(f"lambda must be finite and >= 0, got {lam!r}", field="gpc.lambda")
    if not (0.0 <= alpha < 1.0):
        raise DesignError(f"alpha must be in [0, 1), got {alpha!r}", field="gpc.reference_alpha")


# --- the recursions ------------------------------------------------------------

def diophantine(A: Sequence[float], n: int,
                T: Sequence[float] = (1.0,)) -> tuple[np.ndarray, np.ndarray]:
    """Solve T = E_j(q⁻¹) Ã(q⁻¹) + q^(−j) F_j(q⁻¹), Ã = (1 − q⁻¹)A, for j = 0..n.

    The recursion of Camacho & Bordons: F_0 = T, F_(j+1),i = F_j,(i+1) − F_j,0·ã_(i+1),
    and E_(j+1) = E_j + F_j,0·q^(−j).  E_j is therefore the first j terms of
    the series T/Ã, which is returned once.  F_j has degree max(na, nt − j);
    every row is stored with max(na, nt) + 1 coefficients (zeros beyond).

    Parameters
    ----------
    A : sequence of float
        Monic A(q⁻¹), length na + 1.
    n : int
        Largest j.
    T : sequence of float
        T(q⁻¹) (the T-filter), length nt + 1; the default 1 is the paper's C = 1.

    Returns
    -------
    e : ndarray, shape (n,)
        Coefficients of the series T/Ã; E_j = e[:j].
    F : ndarray, shape (n + 1, max(na, nt) + 1)
        ``F[j]`` holds F_j (coefficients of q⁰..q^(−max(na, nt))).

    Examples
    --------
    >>> e, F = diophantine([1.0, -0.5], 3)
    >>> F[1].tolist()
    [1.5, -0.5]
    >>> e, F = diophantine([1.0, -0.5], 3, T=[1.0, -0.8])
    >>> [round(v, 12) for v in F[1].tolist()]
    [0.7, -0.5]
    """
    A = np.asarray(A, dtype=float).ravel()
    T = np.asarray(T, dtype=float).ravel()
    at = np.convolve(A, [1.0, -1.0]).tolist()
    m = max(A.size, T.size)
    at = at + [0.0] * (m + 1 - len(at))
    # Plain floats: the recursion is sequential and short rows make numpy slower.
    f = T.tolist() + [0.0] * (m - T.size)
    rows = [f]
    for _ in range(int(n)):
        f0 = f[0]
        f = [(f[i + 1] if i + 1 < m else 0.0) - f0 * at[i + 1] for i in range(m)]
        rows.append(f)
    F = np.array(rows, dtype=float).reshape(int(n) + 1, m)
    return F[:-1, 0].copy(), F


@dataclass(frozen=True)
class _Shared:
    """What the designs for all delays have in common: it depends on A, B and the horizons only."""

    e: np.ndarray       # series 1/Ã
    g: np.ndarray       # series B/Ã = step response of B/A
    F: np.ndarray       # F_j, j = 0..d_max + hp_after_delay
    G: np.ndarray
    gamma: np.ndarray
    ja: np.ndarray      # j − d for each prediction row


def _shared(A: np.ndarray, B: np.ndarray, hc: int, hi_after_delay: int, hp_after_delay: int,
            lam: float, d_max: int) -> _Shared:
    n_j = d_max + hp_after_delay
    e, F = diophantine(A, n_j)
    g = B[0] * e
    for s in range(1, B.size):
        # Elementwise and in a fixed order, so a longer table has the same prefix bit for bit.
        g[s:] = g[s:] + B[s] * e[:-s]
    ja = np.arange(hi_after_delay, hp_after_delay + 1)
    # The coefficient of Δu(k+m) in ŷ(k+j) is g_(j−d−1−m): G does not depend on d.
    G = np.zeros((ja.size, hc))
    for r, jr in enumerate(ja):
        for m in range(min(hc, int(jr))):
            G[r, m] = g[jr - 1 - m]
    M = G.T @ G + lam * np.eye(hc)
    if not np.all(np.isfinite(M)):
        raise DesignError("the prediction matrix G is not finite (model series diverged)", field="model")
    cond = np.linalg.cond(M)
    if not cond < _MAX_COND:
        raise DesignError(
            f"lambda={lam:g}: GᵀG + λI is singular (condition number {cond:.3g}); "
            f"increase lambda or reduce hc = {hc}", field="gpc.lambda"
        )
    gamma = np.linalg.solve(M, G.T)[0]
    return _Shared(e=e, g=g, F=F, G=G, gamma=gamma, ja=ja)


def _designs(A: np.ndarray, B: np.ndarray, d_lo: int, d_hi: int, hc: int, hi_after_delay: int,
             hp_after_delay: int, lam: float, alpha: float, T_s: float, check: bool,
             analyse: bool, t_filter: np.ndarray | None = None) -> tuple[DelayDesign, ...]:
    """The designs for d = d_lo..d_hi, sharing the work across delays."""
    _check_horizons(hc, hi_after_delay, hp_after_delay, lam, alpha)
    if int(d_lo) != d_lo or d_lo < 0 or int(d_hi) != d_hi or d_hi < d_lo:
        raise DesignError(f"delays must satisfy 0 <= d_min <= d_max, got {d_lo!r}..{d_hi!r}", field="gpc.d_max")
    d_lo, d_hi, hc = int(d_lo), int(d_hi), int(hc)
    hi_after_delay, hp_after_delay = int(hi_after_delay), int(hp_after_delay)
    lam, alpha = float(lam), float(alpha)
    sh = _shared(A, B, hc, hi_after_delay, hp_after_delay, lam, d_hi)
    if t_filter is not None and t_filter.size > 1:
        return _designs_filtered(A, B, t_filter, sh, d_lo, d_hi, hc, hi_after_delay,
                                 hp_after_delay, lam, alpha, T_s, check, analyse)
    # T = 1: the vectorised path over the delays below (the designs of the paper).
    nb = B.size - 1
    gamma = sh.gamma.tolist()
    ds = np.arange(d_lo, d_hi + 1)
    ep = np.concatenate([np.zeros(nb), sh.e])  # e_i at ep[i + nb]; e_i = 0 for i < 0

    # Per prediction row r (j = d + ja_r), vectors over the delays.
    # H_j = [g_(ja), …, g_(ja+d−1), tail_0, …, tail_(nb−1)]: the first d
    # coefficients of E_j·B that fall on past Δu are series terms; only the
    # last nb are cut by the truncation E_j of 1/Ã:
    # tail_t = Σ_(s=t+1..nb) b_s e_(j+t−s).
    tails, S_rows, T_terms = [], [], []
    for jr in sh.ja.tolist():
        js = ds + jr
        tail = np.zeros((ds.size, nb))
        for t in range(nb):
            acc = np.zeros(ds.size)
            for s in range(t + 1, nb + 1):
                acc = acc + B[s] * ep[js + t - s + nb]
            tail[:, t] = acc
        tails.append(tail)
        # Python's pow, not numpy's: a SIMD power could differ in the last
        # bit with the array length, and rows must not depend on the table size.
        pw = np.array([alpha ** j for j in js.tolist()])
        Fm = sh.F[js].copy()
        Fm[:, 0] = Fm[:, 0] - pw
        S_rows.append(Fm)
        T_terms.append(1.0 - pw)
    S = gamma[0] * S_rows[0]
    T = gamma[0] * T_terms[0]
    Rtail = gamma[0] * tails[0]
    for r in range(1, len(gamma)):
        S = S + gamma[r] * S_rows[r]
        T = T + gamma[r] * T_terms[r]
        Rtail = Rtail + gamma[r] * tails[r]
    Rpre = np.zeros(d_hi)
    for r, jr in enumerate(sh.ja.tolist()):
        Rpre = Rpre + gamma[r] * sh.g[jr:jr + d_hi]

    if not (np.all(np.isfinite(S)) and np.all(np.isfinite(Rpre)) and np.all(np.isfinite(Rtail))):
        raise DesignError("the design is not finite (the model series diverged over the delays)", field="model.A")

    G_t = tuple(tuple(row) for row in sh.G.tolist())
    gamma_t = tuple(gamma)
    out = []
    for i, d in enumerate(ds.tolist()):
        F_t = tuple(tuple(sh.F[d + jr].tolist()) for jr in sh.ja.tolist())
        H_t = tuple(
            tuple(sh.g[jr:jr + d].tolist() + tails[r][i].tolist())
            for r, jr in enumerate(sh.ja.tolist())
        )
        R = (1.0,) + tuple(Rpre[:d].tolist()) + tuple(Rtail[i].tolist())
        row = DelayDesign(
            d=d, hi=d + hi_after_delay, hp=d + hp_after_delay, hc=hc, lam=lam, alpha=alpha,
            gamma=gamma_t, F=F_t, H=H_t, G=G_t, R=R, S=tuple(S[i].tolist()), T=(float(T[i]),),
        )
        if analyse:
            row = _analysed(A, B, row, T_s, check)
        out.append(row)
    return tuple(out)


def _designs_filtered(A: np.ndarray, B: np.ndarray, Tf: np.ndarray, sh: _Shared, d_lo: int,
                      d_hi: int, hc: int, hi_after_delay: int, hp_after_delay: int, lam: float,
                      alpha: float, T_s: float, check: bool,
                      analyse: bool) -> tuple[DelayDesign, ...]:
    """The designs for d = d_lo..d_hi with a T-filter (nt >= 1): one delay at a time.

    G and γ are those of T = 1 (``sh``); F_j comes from the recursion
    started at F_0 = T, Γ_j = q^(j−d)·(E_j B − G_j T) by convolution (its
    first j − d coefficients cancel exactly in exact arithmetic and are
    dropped).
    """
    nt, nb = Tf.size - 1, B.size - 1
    eT, FT = diophantine(A, d_hi + hp_after_delay, Tf)
    n_s = FT.shape[1]                     # max(na, nt) + 1
    T_s_pad = np.zeros(n_s)
    T_s_pad[:nt + 1] = Tf
    t1 = float(sum(Tf.tolist()))          # T(1)
    gamma = sh.gamma.tolist()
    ja = sh.ja.tolist()
    G_t = tuple(tuple(row) for row in sh.G.tolist())
    gamma_t = tuple(gamma)
    t_t = tuple(Tf.tolist())
    out = []
    for d in range(d_lo, d_hi + 1):
        n_h = max(d + nb, nt)             # length of Γ_j
        F_rows, H_rows = [], []
        S = np.zeros(n_s)
        Rt = np.zeros(n_h)
        Tr = 0.0
        for r, jr in enumerate(ja):
            j = d + jr
            full = np.zeros(jr + n_h)
            EB = np.convolve(eT[:j], B)   # j + nb coefficients
            GT = np.convolve(sh.g[:jr], Tf)  # jr + nt coefficients
            full[:EB.size] += EB
            full[:GT.size] -= GT
            Gam = full[jr:]
            pw = alpha ** j
            S = S + gamma[r] * (FT[j] - pw * T_s_pad)
            Rt = Rt + gamma[r] * Gam
            Tr = Tr + gamma[r] * (1.0 - pw)
            F_rows.append(tuple(FT[j].tolist()))
            H_rows.append(tuple(Gam.tolist()))
        if not (np.all(np.isfinite(S)) and np.all(np.isfinite(Rt)) and math.isfinite(Tr)):
            raise DesignError("the design is not finite (the model series diverged over the delays)", field="model.A")
        R = np.zeros(n_h + 1)
        R[:nt + 1] = Tf
        R[1:] = R[1:] + Rt
        row = DelayDesign(
            d=d, hi=d + hi_after_delay, hp=d + hp_after_delay, hc=hc, lam=lam, alpha=alpha,
            gamma=gamma_t, F=tuple(F_rows), H=tuple(H_rows), G=G_t, R=tuple(R.tolist()),
            S=tuple(S.tolist()), T=(t1 * Tr,), t_filter=t_t,
        )
        if analyse:
            row = _analysed(A, B, row, T_s, check)
        out.append(row)
    return tuple(out)


# --- analysis -------------------------------------------------------------------

def _abs_bounds(A: np.ndarray, B: np.ndarray, row: DelayDesign) -> np.ndarray:
    """Sum of the magnitudes that form each coefficient of P: the scale of its rounding error."""
    if len(row.t_filter) > 1:
        return _abs_bounds_filtered(A, B, row)
    gam = np.abs(np.asarray(row.gamma))
    R_abs = np.concatenate([[1.0], gam @ np.abs(np.asarray(row.H))])
    pw = np.array([row.alpha ** j for j in range(row.hi, row.hp + 1)])
    F_abs = np.abs(np.asarray(row.F))
    F_abs[:, 0] += pw
    S_abs = gam @ F_abs
    ad = np.abs(np.convolve(A, [1.0, -1.0]))
    return np.convolve(ad, R_abs) + np.concatenate([np.zeros(row.d + 1),
                                                    np.convolve(np.abs(B), S_abs)])


def _abs_bounds_filtered(A: np.ndarray, B: np.ndarray, row: DelayDesign) -> np.ndarray:
    """:func:`_abs_bounds` with a T-filter: |T| in R and S, and Γ_j formed from E_j B and G_j T.

    Γ_j is a difference of E_j·B and G_j·T whose terms may exceed Γ_j
    itself, so their magnitudes (not |Γ_j|) bound its rounding.
    """
    Tf = np.asarray(row.t_filter, dtype=float)
    Ta = np.abs(Tf)
    nt, nb = Tf.size - 1, B.size - 1
    e1, _ = diophantine(A, row.hp)
    g = np.abs(np.convolve(e1, B)[:row.hp])
    eT, _ = diophantine(A, row.hp, Tf)
    eT = np.abs(eT)
    Ba = np.abs(B)
    n_h = len(row.H[0])
    gam = np.abs(np.asarray(row.gamma))
    R_abs = np.zeros(n_h + 1)
    S_abs = np.zeros(len(row.S))
    for r, j in enumerate(range(row.hi, row.hp + 1)):
        jr = j - row.d
        full = np.zeros(jr + n_h)
        full[:j + nb] += np.convolve(eT[:j], Ba)
        full[:jr + nt] += np.convolve(g[:jr], Ta)
        R_abs[1:] += gam[r] * full[jr:]
        f_abs = np.abs(np.asarray(row.F[r]))
        f_abs[:nt + 1] += row.alpha ** j * Ta
        S_abs += gam[r] * f_abs
    R_abs[:nt + 1] += Ta
    ad = np.abs(np.convolve(A, [1.0, -1.0]))
    den = np.convolve(ad, R_abs)
    num = np.concatenate([np.zeros(row.d + 1), np.convolve(Ba, S_abs)])
    n = max(den.size, num.size)
    return np.pad(den, (0, n - den.size)) + np.pad(num, (0, n - num.size))


def _trim_noise(P: np.ndarray, bound: np.ndarray) -> int:
    """How many trailing coefficients of P are zero to within their rounding error.

    With alpha = 0 the predictor cancels the delay exactly: P = z^d·P_0(z)
    and its last d coefficients vanish in exact arithmetic.  Left as noise
    of size ε they would split the d-fold root at 0 into a ring of radius
    ~ε^(1/d) (0.96 for d = 1000) and fake a spectral radius near 1.
    """
    n = 0
    for k in range(P.size - 1, 0, -1):
        if abs(P[k]) <= _NOISE_ULPS * EPS * bound[k]:
            n += 1
        else:
            break
    return n


def characteristic_polynomial(A: Sequence[float], B: Sequence[float], d: int,
                              R: Sequence[float], S: Sequence[float]) -> np.ndarray:
    """Closed-loop polynomial P = A·Δ·R + q^(−d−1)·B·S of the RST law on the ARX plant.

    Coefficients of q⁰, q⁻¹, …; read in descending powers of z they give
    the poles (``numpy.roots``).  ``d`` is the plant's delay, which need not
    be the one the controller was designed for.
    """
    A, B = checked_model(A, B)
    den = np.convolve(np.convolve(A, [1.0, -1.0]), np.asarray(R, dtype=float))
    num = np.concatenate([np.zeros(int(d) + 1), np.convolve(B, np.asarray(S, dtype=float))])
    n = max(den.size, num.size)
    return np.pad(den, (0, n - den.size)) + np.pad(num, (0, n - num.size))


















def _fmt_pole(p: complex) -> str:
    if abs(p.imag) <= 1e-12 * max(abs(p), 1e-300):
        return f"{p.real:.3g}"
    return f"{p.real:.3g}{p.imag:+.3g}j"


def _analysed(A: np.ndarray, B: np.ndarray, row: DelayDesign, T_s: float,
              check: bool) -> DelayDesign:
    P = characteristic_polynomial(A, B, row.d, row.R, row.S)
    n_zero = _trim_noise(P, _abs_bounds(A, B, row))
    core = np.roots(P[:P.size - n_zero]) if P.size - n_zero > 1 else np.zeros(0, complex)
    poles = np.concatenate([core.astype(complex), np.zeros(n_zero, complex)])
    mags = np.abs(poles)
    order = np.lexsort((np.angle(poles), -mags))
    poles = poles[order]
    rho = float(mags.max()) if mags.size else 0.0
    if check and rho >= 1.0:
        bad = ", ".join(_fmt_pole(complex(p)) for p in poles if abs(p) >= 1.0)
        raise DesignError(
            f"d={row.d}, lambda={row.lam:g}: closed loop unstable, poles outside the unit "
            f"circle: {bad} (spectral radius {rho:.6g})", field="gpc.lambda"
        )
    gm, pm = stability_margins(A, B, row.d, row.R, row.S)
    return dataclasses.replace(
        row,
        poles=tuple(complex(p) for p in poles.tolist()),
        spectral_radius=rho,
        stability_margin=1.0 - rho,
        gain_margin=gm,
        phase_margin_deg=pm,
    )


# --- public design functions ----------------------------------------------------

def design_delay(A: Sequence[float], B: Sequence[float], d: int, hc: int, hi_after_delay: int,
                 hp_after_delay: int, lam: float, alpha: float = 0.0, T_s: float = 1e-3,
                 check: bool = True, analyse: bool = True,
                 t_filter: Sequence[float] = (1.0,)) -> DelayDesign:
    """Design the GPC for one delay ``d`` of the CARIMA model A y(k) = q^(−d) B u(k−1) + T e(k)/Δ.

    Parameters
    ----------
    A, B : sequence of float
        Monic A(q⁻¹) and B(q⁻¹) = b0 + b1 q⁻¹ + … of any length.
    d : int
        Delay in samples (>= 0).
    hc, hi_after_delay, hp_after_delay : int
        Control horizon; j runs over hi = d + hi_after_delay .. hp = d + hp_after_delay.
    lam : float
        Control weight λ >= 0 (in the units of y²/u²: here m²/V²).
    alpha : float
        Reference-trajectory pole a in [0, 1): w(k+j) = a^j y(k) + (1 − a^j) r(k).
    T_s : float
        Sample time [s].  The margins (a ratio and degrees) do not depend on it.
    check : bool
        Raise :class:`DesignError` if the closed loop is unstable.  Needs
        ``analyse``; without it no check is made.
    analyse : bool
        Compute poles and margins (costly for large d: a degree d + na + nb + 1
        root problem and a frequency-domain margin search).
    t_filter : sequence of float
        The T-filter T(q⁻¹) (observer polynomial), monic with its roots inside
        the unit circle; ``(1.0,)``, the default, is the paper's design.  See
        the module docstring for the law it gives.

    Returns
    -------
    DelayDesign

    Raises
    ------
    DesignError
        On an invalid model, horizon or T-filter, a singular GᵀG + λI, or
        (``check``) an unstable closed loop, naming d, λ and the poles outside
        the unit circle.

    Examples
    --------
    >>> r = design_delay([1, -1.781, 0.8039], [3.312e-5, 1.22e-4], 2, 3, 1, 3, 1e-4)
    >>> r.hi, r.hp, len(r.R), len(r.S)
    (3, 5, 4, 3)
    >>> abs(sum(r.S) - r.T[0]) < 1e-9 * abs(r.T[0])
    True
    """
    A_, B_ = checked_model(A, B)
    return _designs(A_, B_, d, d, hc, hi_after_delay, hp_after_delay, lam, alpha, T_s,
                    check, analyse, _t_filter(t_filter))[0]


def design_table(A: Sequence[float], B: Sequence[float], gpc_spec: GpcSpec, T_s: float,
                 check: bool = True, analyse: bool = True) -> tuple[DelayDesign, ...]:
    """Design the GPC for every delay d = d_min..d_max of ``gpc_spec`` (the gain-scheduling table).

    F_j, the step response and γ are computed once; each row equals
    :func:`design_delay` for its delay bit for bit (also with a T-filter,
    ``gpc_spec.t_filter``).

    Parameters
    ----------
    A, B : sequence of float
        The model, as in :func:`design_delay`.
    gpc_spec : GpcSpec
        Horizons, λ, reference pole, T-filter and the delay range.
    T_s : float
        Sample time [s].
    check, analyse : bool
        As in :func:`design_delay`.

    Returns
    -------
    tuple of DelayDesign
        One per delay, in increasing d.

    Raises
    ------
    DesignError
        As :func:`design_delay`, for the first delay that fails.
    """
    A_, B_ = checked_model(A, B)
    g = gpc_spec
    return _designs(A_, B_, g.d_min, g.d_max, g.hc, g.hi_after_delay, g.hp_after_delay, g.lam,
                    g.reference_alpha, T_s, check, analyse, _t_filter(g.t_filter))


# --- reference simulation --------------------------------------------------------

def closed_loop_arx(A: Sequence[float], B: Sequence[float], d: int, design: DelayDesign,
                    r: float | Sequence[float], n: int, u0: float = 0.0,
                    y0: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Simulate the RST law of ``design`` on the ARX plant A y(k) = B u(k−1−d).

    At sample k the controller reads y(k) and r(k) and applies u(k); the
    plant is at rest before k = 0 (u = u0, y = y0, Δu = 0).  Plain loops:
    this is a reference, not a fast simulator.

    Parameters
    ----------
    A, B : sequence of float
        The plant (usually the design model).
    d : int
        The plant's delay; ``design.d`` for a matched design.
    design : DelayDesign
        The controller.
    r : float or sequence of float
        Setpoint, constant or one value per sample.
    n : int
        Number of samples.
    u0 : float
        Input before k = 0.
    y0 : float or None
        Output before k = 0; None means the DC value B(1)/A(1)·u0 (rest).

    Returns
    -------
    y, u : ndarray, shape (n,)
        Output y(k) and input u(k), k = 0..n−1.
    """
    A_, B_ = checked_model(A, B)
    a, b = A_.tolist(), B_.tolist()
    Rc, Sc, T0 = list(design.R), list(design.S), float(design.T[0])
    d, n = int(d), int(n)
    if y0 is None:
        A1 = sum(a)
        if A1 == 0.0:
            if u0 != 0.0:
                raise DesignError("an integrating plant is not at rest with u0 != 0; give y0", field="model.y0")
            y0 = 0.0
        else:
            y0 = sum(b) / A1 * u0
    rs = [float(r)] * n if np.ndim(r) == 0 else [float(v) for v in np.asarray(r).ravel()]
    if len(rs) != n:
        raise DesignError(f"r has {len(rs)} samples, expected n = {n}")
    y, u, du = [0.0] * n, [0.0] * n, [0.0] * n

    def past(seq: list[float], k: int, rest: float) -> float:
        return seq[k] if k >= 0 else rest

    for k in range(n):
        yk = 0.0
        for i in range(1, len(a)):
            yk -= a[i] * past(y, k - i, y0)
        for s in range(len(b)):
            yk += b[s] * past(u, k - 1 - d - s, u0)
        y[k] = yk
        v = T0 * rs[k]
        for i in range(len(Sc)):
            v -= Sc[i] * past(y, k - i, y0)
        for i in range(1, len(Rc)):
            v -= Rc[i] * past(du, k - i, 0.0)
        du[k] = v
        u[k] = past(u, k - 1, u0) + v
    return np.array(y), np.array(u)
