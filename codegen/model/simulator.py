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
handled alike, up to four per sub-step; the next sub-step takes
its phase from its own starting ``x``.  The work per sample is therefore
bounded, also in the chatter band, where the valve oscillates about
``x = alpha``.  Why two levels: ``P_R`` moves at ~3.8e8 Pa/s once the main
orifice opens, so 1e-4 of a 1.5e5 Pa range is a 40 ns error in a switch
time; snapping to the coarse grid with the impulse correction alone leaves
~1e-4 in PRBS runs, the fine level ~1e-6.

The kernels are compiled with numba (:mod:`codegen.model.simulator_kernels`);
a batch loops over runs inside the compiled code.  The tables are built in
:mod:`codegen.model.simulator_tables`.
:func:`codegen.model.simulator_reference.reference_run` is the slow
``solve_ivp(method="Radau")`` reference that the tests and the benchmark
compare with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from codegen.base.config import PlantParams
from codegen.model.plant import I_I, I_PL, I_PR, I_V, I_X, I_XP, N_STATES, PlantModel
from codegen.model.simulator_kernels import run_kernel, step_columns_kernel, step_kernel
from codegen.model.simulator_tables import pack_tables

__all__ = [
    "DEFAULT_N_SUB",
    "DEFAULT_N_GRID",
    "DEFAULT_N_FINE",
    "SimulationResult",
    "Simulator",
    "check_input_kind",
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


def check_input_kind(input_kind: str) -> bool:
    """True for a held current, False for a voltage; ValueError for anything else."""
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
        self._tab = pack_tables(plant, self.h, self.n_grid, self.n_fine)

    def __repr__(self) -> str:
        return f"Simulator(T={self.T!r}, n_sub={self.n_sub}, n_grid={self.n_grid}, n_fine={self.n_fine})"

    def initial_state(self, u0: float, input_kind: str = "voltage") -> np.ndarray:
        """Default initial state for a run whose first input is ``u0``."""
        check_input_kind(input_kind)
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
        cur = check_input_kind(input_kind)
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
        run_kernel(zi, u2, cur, self._tab, self.n_sub, self.n_grid, self.n_fine, self.h,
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
            check_input_kind(input_kind)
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
        step_kernel(np.ascontiguousarray(z2), u1, cur, self._tab, self.n_sub, self.n_grid,
                     self.n_fine, self.h, out)
        return res


# --- columns of different plants ------------------------------------------------

def stacked_tables(sims: Sequence[Simulator]) -> np.ndarray:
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


def step_columns(z: np.ndarray, u: np.ndarray, tables: np.ndarray, which: np.ndarray, sim: Simulator) -> None:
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
    step_columns_kernel(z, np.ascontiguousarray(u, dtype=np.float64), tables, which, sim.n_sub, sim.n_grid,
                         sim.n_fine, sim.h)
