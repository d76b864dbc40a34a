"""The valve–clutch model of eqs (1)–(9): matrices, derivative, equilibria and oil balance.

State vector ``z`` (SI units, this order, see :data:`STATE_NAMES`)::

    0 i    solenoid current (A)          5 P_R  reduced (main-chamber) pressure (Pa)
    1 x    plunger displacement (m)      6 P_L  clutch-chamber pressure (Pa)
    2 v    plunger velocity (m/s)        7 x_p  clutch piston displacement (m)
    3 P_C  left sensed pressure (Pa)     8 v_p  clutch piston velocity (m/s)
    4 P_D  right sensed pressure (Pa)

The input ``u`` is the solenoid voltage (V).  Everything is linear except the
magnetic force ``F_mag = k_a i² / (2 (k_b + x)²)``, which enters the plunger
equation (1) through :attr:`PlantModel.force_vector` (``dv/dt += F_mag / M_v``):

    dz/dt = A_phase z + b u + c_phase + e F_mag(i, x)

**Phase.**  The valve is *charging* (supply → clutch, eq. (4)) when
``x > alpha`` and *discharging* (clutch → tank, eq. (6)) when ``x <= alpha``,
with ``alpha`` the plunger-displacement threshold of Table 1 (Fig. 2 of the
paper switches on the plunger displacement with threshold α).  Only the
main-chamber row of ``A`` (when ``K_C != K_D``) and the affine term
(``K_C P_S`` versus ``K_D P_T``) differ between phases, so the state is
continuous across a switch.

**Clutch-flow sign.**  With ``clutch_flow = "leaves_main"`` (default) the clutch
flow ``Q_L = K_3 (P_R - P_L)`` leaves the main chamber in both phases, which
conserves oil.  ``"literal"`` reads eq. (6) as printed (``+Q_L``); that creates
oil at the rate ``2 Q_L`` and makes the discharging phase unstable (an
eigenvalue pair near +239 ± 814j s⁻¹); it exists only to demonstrate that.

**Volumes** come from :meth:`PlantParams.effective_volumes`, which applies
``omega_source`` (Table 1's ω1 and ω3 disagree with their definitions).
``K_q`` is taken in m²/s (flow per metre of plunger travel); Table 1 prints a
flow-pressure unit for it by mistake.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from codegen.base.config import PlantParams
from codegen.base.errors import CodegenError

__all__ = [
    "STATE_NAMES",
    "N_STATES",
    "I_I",
    "I_X",
    "I_V",
    "I_PC",
    "I_PD",
    "I_PR",
    "I_PL",
    "I_XP",
    "I_VP",
    "Phase",
    "PlantError",
    "OperatingRange",
    "PlantModel",
]

STATE_NAMES = ("i", "x", "v", "P_C", "P_D", "P_R", "P_L", "x_p", "v_p")
N_STATES = len(STATE_NAMES)
I_I, I_X, I_V, I_PC, I_PD, I_PR, I_PL, I_XP, I_VP = range(N_STATES)


class Phase(enum.IntEnum):
    """Valve phase; the integer values are the ones the simulator stores."""

    DISCHARGING = 0
    CHARGING = 1


class PlantError(CodegenError):
    """The plant parameters do not admit the requested analysis."""


@dataclass(frozen=True)
class OperatingRange:
    """Where the valve regulates: equilibria with ``P_T <= P_R <= P_S``.

    Attributes
    ----------
    u_min, u_max : float
        Voltage interval (V) whose equilibria have ``P_T <= P_R <= P_S``.
    P_R_min, P_R_max : float
        The matching reduced-pressure interval (Pa): ``P_T`` and ``P_S``.
    chatter_u : tuple of float or None
        Open voltage interval without equilibrium: the charging equilibrium
        would need ``x <= alpha`` and the discharging one ``x > alpha``, so the
        valve chatters about ``x = alpha``.  None when the phases overlap.
    chatter_P_R : tuple of float or None
        The reduced pressures that no equilibrium reaches, same convention.
    """

    u_min: float
    u_max: float
    P_R_min: float
    P_R_max: float
    chatter_u: tuple[float, float] | None
    chatter_P_R: tuple[float, float] | None


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PlantModel:
    """Valve–clutch model of eqs (1)–(9) built from :class:`PlantParams`.

    Parameters
    ----------
    params : PlantParams
        Table 1 values (SI units) and the modelling choices
        ``omega_source`` and ``clutch_flow``.

    Examples
    --------
    >>> model = PlantModel()
    >>> z = model.equilibrium(0.08)
    >>> bool(np.allclose(model.derivative(z, 0.08) / model.state_scales / 1e6, 0, atol=1e-9))
    True
    """

    params: PlantParams = field(default_factory=PlantParams)
    _A: tuple = field(init=False, repr=False, compare=False)
    _c: tuple = field(init=False, repr=False, compare=False)
    _b: np.ndarray = field(init=False, repr=False, compare=False)
    _e: np.ndarray = field(init=False, repr=False, compare=False)
    _scales: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p = self.params
        if p.clutch_flow not in ("leaves_main", "literal"):
            raise PlantError(f"plant: clutch_flow must be 'leaves_main' or 'literal' (got {p.clutch_flow!r})")
        for name in ("M_v", "M_p", "L", "beta_e", "V_L", "K_q"):
            if not getattr(p, name) > 0:
                raise PlantError(f"plant: {name} must be > 0 (got {getattr(p, name)!r})")
        V_C, V_D, V_t = p.effective_volumes()
        be = p.beta_e
        A_L = p.A_t
        # Sign of Q_L in the discharging main-chamber balance (-1: oil leaves).
        s_dis = 1.0 if p.clutch_flow == "literal" else -1.0
        mats, affs = [], []
        for phase in (Phase.DISCHARGING, Phase.CHARGING):
            A = np.zeros((N_STATES, N_STATES))
            A[I_I, I_I] = -p.R / p.L
            A[I_X, I_V] = 1.0
            A[I_V, I_X] = -p.K_e / p.M_v
            A[I_V, I_PC] = -p.C / p.M_v
            A[I_V, I_PD] = p.D / p.M_v
            A[I_PC, I_V] = be / V_C * p.C
            A[I_PC, I_PR] = be / V_C * p.K_1
            A[I_PC, I_PC] = -be / V_C * p.K_1
            A[I_PD, I_V] = -be / V_D * p.D
            A[I_PD, I_PR] = be / V_D * p.K_2
            A[I_PD, I_PD] = -be / V_D * p.K_2
            g = be / V_t
            if phase == Phase.CHARGING:
                k_orif, s_q, aff = p.K_C, -1.0, g * p.K_C * p.P_S
            else:
                k_orif, s_q, aff = p.K_D, s_dis, g * p.K_D * p.P_T
            A[I_PR, I_X] = g * p.K_q
            A[I_PR, I_PC] = g * p.K_1
            A[I_PR, I_PD] = g * p.K_2
            A[I_PR, I_PR] = g * (-k_orif - p.K_l - p.K_1 - p.K_2 + s_q * p.K_3)
            A[I_PR, I_PL] = -g * s_q * p.K_3
            A[I_PL, I_PR] = be / p.V_L * p.K_3
            A[I_PL, I_PL] = -be / p.V_L * p.K_3
            A[I_PL, I_VP] = -be / p.V_L * A_L
            A[I_XP, I_VP] = 1.0
            A[I_VP, I_PL] = A_L / p.M_p
            A[I_VP, I_XP] = -p.K / p.M_p
            A[I_VP, I_VP] = -p.B_f / p.M_p
            c = np.zeros(N_STATES)
            c[I_PR] = aff
            mats.append(_readonly(A))
            affs.append(_readonly(c))
        b = np.zeros(N_STATES)
        b[I_I] = 1.0 / p.L
        e = np.zeros(N_STATES)
        e[I_V] = 1.0 / p.M_v
        object.__setattr__(self, "_A", tuple(mats))
        object.__setattr__(self, "_c", tuple(affs))
        object.__setattr__(self, "_b", _readonly(b))
        object.__setattr__(self, "_e", _readonly(e))
        object.__setattr__(self, "_scales", _readonly(self._nominal_scales()))

    # --- structure -----------------------------------------------------------

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the nine states, in state-vector order."""
        return STATE_NAMES

    def A_matrix(self, phase: Phase | int) -> np.ndarray:
        """State matrix (9, 9) of the linear part in ``phase`` (read-only)."""
        return self._A[int(phase)]

    def affine(self, phase: Phase | int) -> np.ndarray:
        """Constant term ``c_phase`` (9,): ``β/V_t K_C P_S`` or ``β/V_t K_D P_T`` on P_R."""
        return self._c[int(phase)]

    @property
    def input_vector(self) -> np.ndarray:
        """Vector ``b`` (9,) through which the voltage enters (``di/dt += u/L``)."""
        return self._b

    @property
    def force_vector(self) -> np.ndarray:
        """Vector ``e`` (9,) through which F_mag enters (``dv/dt += F_mag/M_v``)."""
        return self._e

    @property
    def state_scales(self) -> np.ndarray:
        """Nominal magnitude of each state over the operating range (for scaling, tolerances)."""
        return self._scales

    def _nominal_scales(self) -> np.ndarray:
        p = self.params
        dp = max(abs(p.P_S), abs(p.P_T), 1.0)
        # Full supply pressure on the valve's force balance and on the piston.
        i_nom = max(np.sqrt(max(2.0 * abs(p.C - p.D) * dp / p.k_a, 0.0)) * p.k_b, 1e-3) if p.k_a > 0 else 1.0
        x_nom = max(p.K_l * dp / p.K_q, abs(p.alpha), 1e-6)
        w_m = np.sqrt(max(p.K_e, 1.0) / p.M_v)
        xp_nom = max(p.A_t * dp / max(p.K, 1e-9), 1e-6)
        w_p = np.sqrt(max(p.K, 1.0) / p.M_p)
        return np.array([i_nom, x_nom, x_nom * w_m, dp, dp, dp, dp, xp_nom, xp_nom * w_p])

    # --- dynamics ------------------------------------------------------------

    def phase_of(self, x: float) -> Phase:
        """Phase for plunger displacement ``x``: charging iff ``x > alpha``."""
        return Phase.CHARGING if x > self.params.alpha else Phase.DISCHARGING

    def magnetic_force(self, i, x):
        """F_mag = k_a i² / (2 (k_b + x)²) in N (works on arrays)."""
        p = self.params
        return 0.5 * p.k_a * np.square(i) / np.square(p.k_b + x)

    def clutch_flow(self, z: np.ndarray):
        """Q_L = K_3 (P_R − P_L) in m³/s; ``z`` has the state on its last axis."""
        z = np.asarray(z, dtype=float)
        return self.params.K_3 * (z[..., I_PR] - z[..., I_PL])

    def derivative_in_phase(self, z: np.ndarray, u, phase: Phase | int) -> np.ndarray:
        """dz/dt with the phase imposed (for reference integration across a switch).

        Parameters
        ----------
        z : array_like, shape (..., 9)
            State(s).
        u : float or array_like broadcasting against ``z[..., 0]``
            Voltage (V).
        phase : Phase
            Phase whose equations are used, whatever ``x`` is.

        Returns
        -------
        ndarray, shape of ``z``
        """
        z = np.asarray(z, dtype=float)
        u = np.asarray(u, dtype=float)
        F = self.magnetic_force(z[..., I_I], z[..., I_X])
        A = self._A[int(phase)]
        return (z @ A.T + self._c[int(phase)] + u[..., None] * self._b + F[..., None] * self._e)

    def derivative(self, z: np.ndarray, u) -> np.ndarray:
        """dz/dt with the phase chosen from the plunger displacement of ``z``.

        Parameters
        ----------
        z : array_like, shape (..., 9)
        u : float or array_like broadcasting against ``z[..., 0]``

        Returns
        -------
        ndarray, shape of ``z``
        """
        z = np.asarray(z, dtype=float)
        d_dis = self.derivative_in_phase(z, u, Phase.DISCHARGING)
        d_chg = self.derivative_in_phase(z, u, Phase.CHARGING)
        charging = (z[..., I_X] > self.params.alpha)[..., None]
        return np.where(charging, d_chg, d_dis)

    def jacobian(self, z: np.ndarray, phase: Phase | int) -> np.ndarray:
        """∂(dz/dt)/∂z (9, 9) at state ``z`` in ``phase`` (for implicit reference solvers)."""
        p = self.params
        z = np.asarray(z, dtype=float)
        J = np.array(self._A[int(phase)])
        den = p.k_b + z[I_X]
        J[I_V, I_I] += p.k_a * z[I_I] / den**2 / p.M_v
        J[I_V, I_X] -= p.k_a * z[I_I] ** 2 / den**3 / p.M_v
        return J

    def eigenvalues(self, phase: Phase | int) -> np.ndarray:
        """Eigenvalues (rad/s) of the linear part in ``phase``, sorted by real part.

        F_mag is excluded (it is zero at i = 0, where this is the exact
        linearisation); the solenoid pole −R/L is included.
        """
        lam = np.linalg.eigvals(self._A[int(phase)])
        return lam[np.lexsort((lam.imag, lam.real))]

    # --- steady state --------------------------------------------------------

    def _phase_line(self, phase: Phase | int) -> tuple[float, float]:
        """(a, b) with steady-state ``x = a P_R − b`` from the main-chamber balance."""
        p = self.params
        if int(phase) == Phase.CHARGING:
            return (p.K_C + p.K_l) / p.K_q, p.K_C * p.P_S / p.K_q
        return (p.K_D + p.K_l) / p.K_q, p.K_D * p.P_T / p.K_q

    def _phase_consistent(self, x: float, phase: Phase | int) -> bool:
        return self.phase_of(x) == int(phase)

    def _state_at(self, i: float, x: float, P_R: float) -> np.ndarray:
        p = self.params
        z = np.zeros(N_STATES)
        z[I_I] = i
        z[I_X] = x
        z[I_PC] = z[I_PD] = z[I_PR] = z[I_PL] = P_R
        z[I_XP] = p.A_t * P_R / p.K
        return z

    def _equilibrium_in_phase(self, i: float, phase: Phase | int) -> np.ndarray | None:
        """Steady state for a held current ``i`` using ``phase``'s equations, if consistent."""
        p = self.params
        a, b = self._phase_line(phase)
        cd = p.C - p.D
        fi = 0.5 * p.k_a * i * i
        # Force balance F_mag = K_e x + (C − D) P_R with x = a P_R − b, written
        # as a cubic in P_R: (y0 + y1 P)² (f0 + f1 P) − k_a i²/2 = 0, where
        # k_b + x = y0 + y1 P and K_e x + (C − D) P = f0 + f1 P.
        y0, y1 = p.k_b - b, a
        f0, f1 = -p.K_e * b, p.K_e * a + cd
        coeffs = (y1 * y1 * f1, y1 * y1 * f0 + 2.0 * y0 * y1 * f1, 2.0 * y0 * y1 * f0 + y0 * y0 * f1,
                  y0 * y0 * f0 - fi)
        out = []
        for r in np.roots(coeffs):
            if abs(r.imag) > 1e-9 * max(abs(r.real), 1.0):
                continue
            P = float(r.real)
            for _ in range(3):  # polish the companion-matrix root (Horner, Newton)
                g = ((coeffs[0] * P + coeffs[1]) * P + coeffs[2]) * P + coeffs[3]
                d = (3.0 * coeffs[0] * P + 2.0 * coeffs[1]) * P + coeffs[2]
                if d == 0.0:
                    break
                P -= g / d
            x = a * P - b
            if p.k_b + x <= 0.0 or f0 + f1 * P < 0.0:
                continue  # beyond the pole, or a force F_mag cannot produce
            if self._phase_consistent(x, phase):
                out.append(self._state_at(i, x, P))
        if not out:
            return None
        # Several roots happen only with unusual parameters; keep the one
        # nearest to the unpressurised valve.
        return min(out, key=lambda zz: abs(zz[I_PR] - p.P_T))

    def equilibrium(self, u: float, phase: Phase | int | None = None,
                    input_kind: str = "voltage") -> np.ndarray | None:
        """Steady state for a constant input, or None where the valve has none.

        Parameters
        ----------
        u : float
            Constant voltage (V), or current (A) if ``input_kind="current"``.
        phase : Phase, optional
            Only look for an equilibrium of this phase.  Without it, the
            consistent one is returned; if both phases have one (possible
            only with ``K_C != K_D``), the charging one.
        input_kind : {"voltage", "current"}

        Returns
        -------
        ndarray (9,) or None
            ``P_L = P_R = P_C = P_D``, ``v = v_p = 0``, ``x_p = A_t P_R / K``;
            None inside the chatter band (no consistent equilibrium).
        """
        p = self.params
        if input_kind == "voltage":
            i = float(u) / p.R
        elif input_kind == "current":
            i = float(u)
        else:
            raise ValueError(f"input_kind must be 'voltage' or 'current' (got {input_kind!r})")
        if not p.K > 0:
            raise PlantError("plant: K must be > 0 for a piston equilibrium")
        phases = (Phase.CHARGING, Phase.DISCHARGING) if phase is None else (Phase(int(phase)),)
        for ph in phases:
            z = self._equilibrium_in_phase(i, ph)
            if z is not None:
                return z
        return None

    def _u_of_P_R(self, P_R: float, phase: Phase | int) -> float:
        """Steady-state voltage (>= 0) that holds ``P_R`` in ``phase``; nan if impossible."""
        p = self.params
        a, b = self._phase_line(phase)
        x = a * P_R - b
        F = p.K_e * x + (p.C - p.D) * P_R
        if F < 0.0 or p.k_b + x <= 0.0 or p.k_a <= 0.0:
            return float("nan")
        return p.R * (p.k_b + x) * np.sqrt(2.0 * F / p.k_a)

    def operating_range(self) -> OperatingRange:
        """Voltage and pressure interval in which the valve regulates, and the chatter band.

        Returns
        -------
        OperatingRange

        Raises
        ------
        PlantError
            When P_T or P_S cannot be held at steady state (e.g. ``C <= D``,
            where the pressure feedback has the wrong sign).
        """
        p = self.params
        a_c, b_c = self._phase_line(Phase.CHARGING)
        a_d, b_d = self._phase_line(Phase.DISCHARGING)
        # Pressures where each phase's steady plunger sits exactly at alpha.
        P_c = (p.alpha + b_c) / a_c if a_c > 0 else float("inf")
        P_d = (p.alpha + b_d) / a_d if a_d > 0 else float("inf")

        def u_at(P: float) -> float:
            for ph in (Phase.CHARGING, Phase.DISCHARGING):
                a, b = self._phase_line(ph)
                if self._phase_consistent(a * P - b, ph):
                    u = self._u_of_P_R(P, ph)
                    if np.isfinite(u):
                        return u
            raise PlantError(f"plant: no equilibrium holds P_R = {P:.6g} Pa (check C > D, K_q, alpha)")

        u_lo, u_hi = u_at(p.P_T), u_at(p.P_S)
        if not u_hi > u_lo:
            raise PlantError("plant: the steady-state voltage does not increase with P_R (check C > D)")
        chatter_u = chatter_P = None
        if P_d < P_c:
            lo = self._u_of_P_R(P_d, Phase.DISCHARGING)
            hi = self._u_of_P_R(P_c, Phase.CHARGING)
            if np.isfinite(lo) and np.isfinite(hi) and lo < hi:
                chatter_u, chatter_P = (float(lo), float(hi)), (float(P_d), float(P_c))
        return OperatingRange(float(u_lo), float(u_hi), float(p.P_T), float(p.P_S), chatter_u, chatter_P)

    # --- oil balance ---------------------------------------------------------

    def stored_oil(self, z: np.ndarray):
        """Oil volume (m³, up to a constant) held by compressibility and moving boundaries.

        ``V_t/β P_R + V_C/β P_C − C x + V_D/β P_D + D x + V_L/β P_L + A_L x_p``.
        """
        p = self.params
        V_C, V_D, V_t = p.effective_volumes()
        z = np.asarray(z, dtype=float)
        be = p.beta_e
        return (V_t / be * z[..., I_PR] + V_C / be * z[..., I_PC] - p.C * z[..., I_X]
                + V_D / be * z[..., I_PD] + p.D * z[..., I_X] + p.V_L / be * z[..., I_PL]
                + p.A_t * z[..., I_XP])

    def external_flow(self, z: np.ndarray, phase: Phase | int):
        """Net oil flow into the system (m³/s) from supply/tank, leakage and the main orifice.

        Charging: ``K_C (P_S − P_R) − K_l P_R + K_q x``; discharging:
        ``−K_D (P_R − P_T) − K_l P_R + K_q x``.  With the default
        ``clutch_flow`` convention ``d(stored_oil)/dt == external_flow``
        exactly; the literal reading of eq. (6) adds a spurious ``2 Q_L`` in
        the discharging phase, which this physical balance does not contain.
        """
        p = self.params
        z = np.asarray(z, dtype=float)
        P_R, x = z[..., I_PR], z[..., I_X]
        if int(phase) == Phase.CHARGING:
            orifice = p.K_C * (p.P_S - P_R)
        else:
            orifice = -p.K_D * (P_R - p.P_T)
        return orifice - p.K_l * P_R + p.K_q * x
