"""The plants of the closed loops on one interface, scalar and batched: the ARX model and the physical simulator.

A plant has ``reset()`` (back to its initial state), ``output()`` (the
measured output at the current sample) and ``advance(u)`` (hold u over the
current sample and move to the next). The scalar forms take and give
floats; the batched forms, m columns at once, take and give arrays of
shape (m,), and each column has its own initial state (for the simulator
also its own plant). Column i of a batched plant performs the IEEE-754
operations of the scalar plant in the same order (elementwise numpy
operations; the simulator's own compiled sample step), so it equals the
scalar plant bit for bit (tested).

``plant.batch(m)`` is the batched form of a scalar plant: m columns all
started as the scalar one.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["ArxPlant", "PhysicalPlant", "BatchArxPlant", "BatchPhysicalPlant"]


class ArxPlant:
    """The design model as a plant: A y(k) = B u(k-1), around the operating point (u0, y0).

    ``advance(u)`` shifts u − u0 into the input history, then
    acc = 0 + Σ b_i du_i − Σ a_i dy_i (in that order) and y = y0 + acc.
    The histories are shifted in place (the SIL loop steps it per sample).
    """

    kind = "arx"

    def __init__(self, A: Sequence[float], B: Sequence[float], u0: float = 0.0, y0: float = 0.0):
        self.A, self.B = [float(a) for a in A], [float(b) for b in B]
        self.u0, self.y0 = float(u0), float(y0)
        self.reset()

    def reset(self) -> None:
        self.dy = [0.0] * (len(self.A) - 1)  # y(k)-y0, y(k-1)-y0, …
        self.du = [0.0] * len(self.B)  # u(k-1)-u0, …
        self.y = self.y0

    def output(self) -> float:
        return self.y

    def advance(self, u: float) -> None:
        """Hold u over the current sample and move to the next."""
        du, dy = self.du, self.dy
        du.pop()
        du.insert(0, u - self.u0)
        acc = 0.0
        for b, v in zip(self.B, du):
            acc += b * v
        for a, v in zip(self.A[1:], dy):
            acc -= a * v
        if dy:
            dy.pop()
            dy.insert(0, acc)
        self.y = self.y0 + acc

    def batch(self, m: int) -> "BatchArxPlant":
        """m columns of this plant, each started as it is."""
        return BatchArxPlant(self.A, self.B, self.u0, self.y0, m)


class PhysicalPlant:
    """The valve–clutch simulator as a plant, started at rest at u0; the output is the piston displacement x_p."""

    kind = "physical"

    def __init__(self, simulator, u0: float):
        self.sim, self.u0 = simulator, float(u0)
        self.reset()

    def reset(self) -> None:
        self.z = np.ascontiguousarray(self.sim.initial_state(self.u0), dtype=np.float64)

    def output(self) -> float:
        return float(self.z[7])

    def advance(self, u: float) -> None:
        """Hold u over the current sample and move to the next (in place)."""
        self.sim.step(self.z, u, out=self.z)

    def batch(self, m: int) -> "BatchPhysicalPlant":
        """m columns of this plant, each started at rest at u0."""
        return BatchPhysicalPlant([self.sim], np.zeros(int(m), dtype=np.int64), self.u0)


class BatchArxPlant:
    """:class:`ArxPlant` over m columns; ``y0`` is a number or one operating-point output per column.

    Parameters
    ----------
    A, B : sequence of float
        The model (one for every column).
    u0 : float
        Input operating point.
    y0 : float or ndarray (m,)
        Output operating point, where each column starts.
    m : int
        Number of columns.
    """

    def __init__(self, A: Sequence[float], B: Sequence[float], u0: float, y0, m: int):
        self.A, self.B = [float(a) for a in A], [float(b) for b in B]
        self.u0, self.m = float(u0), int(m)
        self.y0 = np.broadcast_to(np.asarray(y0, dtype=np.float64), (self.m,)).copy()
        self.reset()

    def reset(self) -> None:
        z = np.zeros(self.m)
        self.dy = [z] * (len(self.A) - 1)
        self.du = [z] * len(self.B)
        self.y = self.y0.copy()

    def output(self) -> np.ndarray:
        return self.y

    def advance(self, u: np.ndarray) -> None:
        """Hold u (m,) over the current sample and move to the next."""
        self.du = [u - self.u0] + self.du[:-1]
        acc = 0.0
        for b, v in zip(self.B, self.du):
            acc = acc + b * v
        for a, v in zip(self.A[1:], self.dy):
            acc = acc - a * v
        if self.dy:
            self.dy = [acc] + self.dy[:-1]
        self.y = self.y0 + acc


class BatchPhysicalPlant:
    """Physical plants over columns: column j is simulator ``sims[which[j]]`` started at rest at u0.

    Parameters
    ----------
    sims : sequence of Simulator
        The plants, of one sample time and resolution (they may differ in
        their parameters); each column steps with its own.
    which : array_like of int, shape (m,)
        The simulator of each column.
    u0 : float
        Voltage each column is at rest at (its initial state).

    Raises
    ------
    ValueError
        When the simulators differ in T or resolution.
    """

    def __init__(self, sims: Sequence, which, u0: float):
        from codegen.model.simulator import stacked_tables, step_columns  # numba: loaded when a simulator is

        self._step = step_columns
        self.sims = list(sims)
        self.tables = stacked_tables(self.sims)
        self.which = np.ascontiguousarray(which, dtype=np.int64)
        self.m = int(self.which.size)
        self.u0 = float(u0)
        z0 = np.stack([np.asarray(s.initial_state(self.u0), dtype=np.float64) for s in self.sims])
        self.z0 = np.ascontiguousarray(z0[self.which])
        self.reset()

    def reset(self) -> None:
        self.z = self.z0.copy()

    def rest_output(self) -> np.ndarray:
        """x_p of each column's initial state (its rest output at u0)."""
        return self.z0[:, 7].copy()

    def output(self) -> np.ndarray:
        return self.z[:, 7].copy()

    def advance(self, u: np.ndarray) -> None:
        """Hold u (m,) over the current sample and move to the next."""
        self._step(self.z, u, self.tables, self.which, self.sims[0])
