"""The simulator's slow reference: ``solve_ivp(method="Radau")`` on the plant, restarted at every phase switch."""

from __future__ import annotations

import numpy as np
import scipy.integrate

from codegen.model.plant import I_I, I_V, I_X, N_STATES, Phase, PlantModel
from codegen.model.simulator import SimulationResult, check_input_kind, default_initial_state

__all__ = ["reference_run"]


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
        Initial state; default as in :meth:`codegen.model.simulator.Simulator.run`.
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
    cur = check_input_kind(input_kind)
    u = np.asarray(u, dtype=np.float64)
    if u.ndim != 1:
        raise ValueError("reference_run takes one trajectory: u of shape (n,)")
    n = u.shape[0]
    z = (default_initial_state(model, u[0], input_kind) if z0 is None
         else np.array(z0, dtype=np.float64))
    p = model.params
    tol = (rtol, atol_rel * model.state_scales)
    tb = T * np.arange(n + 1)
    zout = np.empty((n + 1, N_STATES))
    zout[0] = z
    sw = np.zeros(n, dtype=np.int32)
    phase = int(model.phase_of(z[I_X]))
    nsw = 0
    k = 0
    while k < n:
        k_end = k + 1
        while k_end < n and u[k_end] == u[k]:
            k_end += 1
        if cur:
            z[I_I] = u[k]
        u_volt = p.R * u[k] if cur else u[k]
        t, t_end = tb[k], tb[k_end]
        idx = np.arange(k + 1, k_end + 1)
        while True:
            t_switch, z = _solve_in_phase(model, phase, u_volt, cur, z, t, t_end, idx, tb, zout, tol)
            if t_switch is None:
                break
            t = t_switch
            phase = 1 - phase
            nsw += 1
            sw[min(int(np.floor(t / T)), n - 1)] += 1
            if nsw > max_switches:
                raise RuntimeError(f"reference: more than {max_switches} phase switches")
            if t >= t_end:
                zout[k_end] = z
                break
        k = k_end
    if cur:
        zout[1:, I_I] = u  # left limit: the current of the sample that ends there
    ph = (zout[:, I_X] > p.alpha).astype(np.int8)
    return SimulationResult(t=tb, z=zout, u=u.copy(), phase=ph, switches=sw, model=model,
                            input_kind=input_kind)


def _solve_in_phase(model: PlantModel, phase: int, u_volt: float, cur: bool, z: np.ndarray, t: float,
                    t_end: float, idx: np.ndarray, tb: np.ndarray, zout: np.ndarray, tol: tuple):
    """Integrate from ``(t, z)`` towards ``t_end`` in ``phase``, until a switch: (switch time or None, state).

    The sample boundaries ``tb[idx]`` passed on the way are written to ``zout``.
    """
    fun, jac, event = _phase_system(model, phase, u_volt, cur)
    t_eval = tb[idx]
    keep = t_eval > t
    sol = scipy.integrate.solve_ivp(fun, (t, t_end), z, method="Radau", rtol=tol[0], atol=tol[1],
                                    jac=jac, events=event, t_eval=t_eval[keep])
    if sol.status < 0:
        raise RuntimeError(f"reference: solve_ivp failed at t = {t:.6g} s: {sol.message}")
    ts = np.asarray(sol.t, dtype=np.float64)
    ys = np.asarray(sol.y, dtype=np.float64).reshape(N_STATES, -1)
    zout[idx[keep][: ts.shape[0]]] = ys.T
    if sol.status == 1 and sol.t_events[0].size:
        return float(sol.t_events[0][0]), np.array(sol.y_events[0][0])
    return None, (np.array(ys[:, -1]) if ys.shape[1] else z)


def _phase_system(model: PlantModel, phase: int, u_volt: float, cur: bool):
    """(fun, jac, event) for ``solve_ivp`` in ``phase`` with the voltage ``u_volt`` held."""
    p = model.params
    ka, kb, alpha = p.k_a, p.k_b, p.alpha
    e = model.force_vector
    A = model.A_matrix(phase)
    cb = model.affine(phase) + u_volt * model.input_vector
    if cur:
        A = A.copy()
        A[I_I, I_I] = 0.0  # the held current does not evolve
        cb = cb.copy()
        cb[I_I] = 0.0

    def fun(_t, y):
        d = kb + y[1]
        return A @ y + cb + (0.5 * ka * y[0] * y[0] / (d * d)) * e

    def jac(_t, y):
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
    return fun, jac, event
