"""The closed loop over many columns at once: stacked network links, the array forms of the controllers, one sample loop.

Each column is one closed-loop run (a plant, a network realisation, a
setpoint, a start); :func:`run_links` steps them all in lockstep with the
array forms of the controllers (:class:`codegen.law.gpc_batch.BatchGpcController`,
:class:`codegen.law.baselines.BatchPiController`,
:class:`codegen.law.baselines.BatchSmithPredictor`) and a batched plant
(:mod:`codegen.study.plants`). Per column these perform the IEEE-754
operations of the scalar objects in the same order (elementwise numpy
operations only), and the loop's tick order is that of
:func:`codegen.study.closedloop.run_closed_loop`, so column i equals the
scalar run of its plant, controller and realisation bit for bit (tested),
whatever batch it is in. ``codegen compare``, its validation runs and the
campaign chunks all run through this one loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from codegen.law.baselines import BatchPiController, BatchSmithPredictor, PiController, SmithPredictor
from codegen.law.gpc import TAU_MAX, GpcController
from codegen.law.gpc_batch import BatchGpcController
from codegen.network.links import Realisation

__all__ = ["Links", "BatchResult", "stack_links", "zero_network", "batch_controller", "run_links"]


@dataclass(frozen=True)
class Links:
    """Receiver arrays of several realisations, (n, columns) each.

    ``sc_held[k]``: the sensor frame the controller holds at k (−1: none
    yet); ``sc_fresh[k]``: it arrived at k; ``tau[k]``: its age, saturated
    at :data:`codegen.law.gpc.TAU_MAX` (uint16, the ECU's type; 0 before the
    first frame); ``ca_held[k]``: the command the actuator holds (−1: none yet).
    """

    sc_held: np.ndarray
    sc_fresh: np.ndarray
    tau: np.ndarray
    ca_held: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """(samples, columns)."""
        return self.sc_held.shape


def stack_links(nets: Sequence[Realisation]) -> Links:
    """The receiver arrays of ``nets`` (one column each, all of one length).

    Parameters
    ----------
    nets : sequence of Realisation

    Returns
    -------
    Links
    """
    sc_held, sc_fresh, tau, ca_held = [], [], [], []
    for net in nets:
        sc, ca = net.links()
        sc_held.append(sc.held)
        sc_fresh.append(sc.fresh)
        tau.append(np.minimum(np.where(sc.held >= 0, sc.age, 0), TAU_MAX))  # uint16_t on the ECU
        ca_held.append(ca.held)
    st = lambda xs: np.ascontiguousarray(np.stack(xs, axis=1))  # noqa: E731
    return Links(st(sc_held), st(sc_fresh), st(tau).astype(np.uint16), st(ca_held))


def zero_network(n: int) -> Realisation:
    """A realisation of n samples without delay or loss (every frame arrives in its own sample)."""
    z = np.zeros(n, dtype=np.int64)
    f = np.zeros(n, dtype=bool)
    return Realisation(sc_delay=z, ca_delay=z.copy(), sc_lost=f, ca_lost=f.copy())


@dataclass(frozen=True)
class BatchResult:
    """Signals of several closed-loop runs, shape (runs, n) each (as :class:`codegen.study.closedloop.LoopResult`).

    ``r`` is (n,) when every run had the same setpoint, else (runs, n).
    """

    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    u_applied: np.ndarray
    tau: np.ndarray
    fresh: np.ndarray
    d_hat: np.ndarray

    def column(self, i: int) -> "BatchResult":
        """Run i alone, as a batch of one (copies)."""
        s = slice(i, i + 1)
        r = self.r[s].copy() if np.ndim(self.r) == 2 else self.r
        return BatchResult(r=r, y=self.y[s].copy(), u=self.u[s].copy(), u_applied=self.u_applied[s].copy(),
                           tau=self.tau[s].copy(), fresh=self.fresh[s].copy(), d_hat=self.d_hat[s].copy())


def batch_controller(controller, m: int):
    """The array form of a scalar controller over m instances (the scalar object is only read).

    Parameters
    ----------
    controller : GpcController (float64), PiController or SmithPredictor
    m : int

    Raises
    ------
    TypeError
        For another controller, or a GPC of another real type.
    """
    if isinstance(controller, GpcController):
        if controller.dtype is not np.float64:
            raise TypeError(f"{controller.name}: the batch loop runs float64 controllers only")
        return BatchGpcController(controller, m)
    if isinstance(controller, SmithPredictor):
        return BatchSmithPredictor(controller, m)
    if isinstance(controller, PiController):
        return BatchPiController(controller, m)
    raise TypeError(f"no batch loop for controller {type(controller).__name__}")


def run_links(plant, controller, links: Links, r: np.ndarray, u0: float, y0) -> BatchResult:
    """Step a batched plant, the network links and the array form of ``controller``, one column per run.

    At tick k, per column: the plant is sampled; the controller gets the
    newest received measurement (``y0`` before the first) with its age and
    whether it is new, and the setpoint; the actuator holds the newest
    received command (u0 before the first) over sample k.

    Parameters
    ----------
    plant : BatchArxPlant or BatchPhysicalPlant
        One column per column of ``links`` (its state is reset first).
    controller : GpcController (float64), PiController or SmithPredictor
        The scalar law, only read (see :func:`batch_controller`).
    links : Links
        (n, columns).
    r : ndarray, shape (n,) or (n, columns)
        One setpoint for every column, or one per column.
    u0 : float
        Voltage the controller starts from and the actuator holds before the first command.
    y0 : float or ndarray (columns,)
        Output each column's controller starts from (bumpless) and holds
        before the first frame arrives.

    Returns
    -------
    BatchResult
        ``r`` as given (transposed when per column).
    """
    n, cols = links.shape
    per_run = np.ndim(r) == 2
    if plant.m != cols:
        raise ValueError(f"the plant has {plant.m} columns, the links {cols}")
    c = batch_controller(controller, cols)
    plant.reset()
    c.reset(u0, y0)
    d_of = isinstance(c, BatchGpcController)
    rr = r if per_run else np.broadcast_to(np.asarray(r, dtype=np.float64)[:, None], (n, cols))
    y0c = np.broadcast_to(np.asarray(y0, dtype=np.float64), (cols,))
    ar = np.arange(cols)
    y = np.empty((n, cols))
    u = np.empty((n, cols))
    ua = np.empty((n, cols))
    d_hat = np.full((n, cols), -1, dtype=np.int64)
    u0f = float(u0)
    for k in range(n):
        y[k] = plant.output()
        h = links.sc_held[k]
        measured = np.where(h >= 0, y[np.maximum(h, 0), ar], y0c)
        u[k] = c.step(measured, links.tau[k], links.sc_fresh[k], rr[k])
        if d_of:
            d_hat[k] = c.active_delay
        hc = links.ca_held[k]
        ua[k] = np.where(hc >= 0, u[np.maximum(hc, 0), ar], u0f)
        plant.advance(ua[k])
    return BatchResult(r=r.T.copy() if per_run else r, y=y.T.copy(), u=u.T.copy(), u_applied=ua.T.copy(),
                       tau=np.ascontiguousarray(links.tau.T, dtype=np.int64), fresh=links.sc_fresh.T.copy(),
                       d_hat=d_hat.T.copy())
