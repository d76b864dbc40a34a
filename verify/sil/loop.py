"""Software-in-the-loop: plant, network and the C controller (cffi) each sample, with the twin stepped alongside.

At tick k (as :func:`codegen.study.closedloop.run_closed_loop`): the plant is
sampled and the sensor frame of k is sent; the controller gets the newest
received frame with its age τ, whether it is new, and the setpoint; the
command is sent; the actuator holds the newest received command (u0
before the first) over sample k. The C and the twin get the same inputs,
rounded once to the C's real type, and after every step the C's output
struct and instance struct are compared with the twin's, byte for byte
(reals as raw bits). The first difference stops the run.

The loop is written for speed (see ``bench/bench_sil.py``): the network
links are precomputed as lists, the structs are read as one ``bytes``
copy each, the twin's image is packed with a precompiled ``struct``
format, and the loop itself allocates only those bytes (which it keeps as
the record); the plants (:mod:`codegen.study.plants`) shift their
histories in place. The twin,
:class:`codegen.law.gpc.GpcController`, rebuilds its short history
lists each step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from codegen.base.config import Config
from codegen.law.gpc import STATUS_SATURATED, TAU_MAX
from codegen.study.plants import ArxPlant, PhysicalPlant

from verify.sil.scenarios import Scenario
from verify.binding.numeric import FloatCodec, codec_of
from verify.binding.twin import REAL, CBinding, Mismatch, compare_after_step

__all__ = ["make_plant", "SilRun", "LoopRun", "prepare_links",
           "run_sil", "run_loop", "CStepper"]


# --- plants ------------------------------------------------------------------------

def make_plant(cfg: Config):
    """The plant of ``cfg``'s scenarios: the ARX model for ``model.source = "paper"``, else the simulator."""
    m = cfg.model
    if m.source == "paper":
        return ArxPlant(m.A, m.B, m.u0, m.y0)
    from codegen.model.plant import PlantModel
    from codegen.model.simulator import Simulator

    return PhysicalPlant(Simulator(PlantModel(cfg.plant), cfg.T), m.u0)


# --- network ----------------------------------------------------------------------

@dataclass(frozen=True)
class Links:
    """The scenario's network and faults as plain lists, one entry per sample."""

    held: list          # sensor frame held by the controller at k (-1: none yet)
    fresh: list         # a new frame (or an injected stamp) arrived at k
    tau: list           # delay stamp delivered at k (0 before the first frame)
    ca_held: list       # controller command held by the actuator at k (-1: none yet)
    r: list             # setpoint at k, faults applied (float64)


def prepare_links(sc: Scenario) -> Links:
    sc_link, ca_link = sc.net.links()
    held = sc_link.held.tolist()
    fresh = sc_link.fresh.tolist()
    # τ is a uint16_t in the C: an older measurement saturates at TAU_MAX.
    tau = np.minimum(np.where(sc_link.held >= 0, sc_link.age, 0), TAU_MAX).tolist()
    for k, v in sc.tau_faults.items():
        tau[k], fresh[k] = int(v), True
    r = [float(v) for v in sc.r]
    for k, v in sc.r_faults.items():
        r[k] = float(v)
    return Links(held, fresh, tau, ca_link.held.tolist(), r)


# --- the SIL loop ------------------------------------------------------------------

@dataclass
class SilRun:
    """What one SIL run of a scenario gave.

    ``n`` samples ran (all of the scenario unless ``mismatch``). The
    recorded arrays hold the controller's inputs (y, r rounded to its
    type), the twin's outputs and instance state after every step (a
    structured array in the C struct's layout), the plant output y and the
    applied voltage. ``init_state`` is the state after init.
    """

    scenario: str
    numeric_type: str
    n: int
    n_planned: int
    mismatch: Mismatch | None
    y_in: np.ndarray
    tau: np.ndarray
    new: np.ndarray
    r_in: np.ndarray
    outputs: np.ndarray
    states: np.ndarray
    init_state: np.ndarray
    y: np.ndarray
    u_applied: np.ndarray
    seconds: float
    profile: dict[str, float] = field(default_factory=dict)

    @property
    def bit_exact(self) -> bool:
        return self.mismatch is None and self.n == self.n_planned

    @property
    def saturated(self) -> int:
        return int(np.count_nonzero(self.outputs["status"] & STATUS_SATURATED))

    @property
    def status_seen(self) -> int:
        return int(np.bitwise_or.reduce(self.outputs["status"])) if self.n else 0


def run_sil(b: CBinding, twin, plant, sc: Scenario, *, u0: float, y0: float, profile: bool = False,
            links: Links | None = None) -> SilRun:
    """Run scenario ``sc`` in closed loop with the C of ``b`` and compare with ``twin`` after every step.

    The C starts from ``<prefix>_init`` (the design's operating point in its
    tables), the twin from ``reset(u0, y0)``; their states are compared
    before the first step too (sample -1). With ``profile`` the time is
    split into plant, twin, C call, comparison and the rest (network,
    recording), at the cost of a few timer calls per sample.
    """
    codec = codec_of(twin)
    sig = codec.signal
    volts = codec.volts
    L = links or prepare_links(sc)
    n = sc.n
    held, fresh, tau, ca_held = L.held, L.fresh, L.tau, L.ca_held
    rr = codec.signals(L.r)
    yf = sc.y_frames
    y0r = codec.y_arg(y0)
    plant.reset()
    b.init()
    twin.reset(codec.u_arg(u0), y0r)
    x, inst, out, step = b.x, b.inst, b.out, b.step_fn
    inst_buf, out_buf = b.inst_buf, b.out_buf
    st_pack, st_fn = b.state.fmt.pack, b.state_fn
    out_pack, out_fn = b.outputs.fmt.pack, b.out_fn
    w = twin.window
    tstep = twin.step
    pout, padv = plant.output, plant.advance
    init_bytes = st_pack(*st_fn(twin, w))
    mismatch = None
    if inst_buf[:] != init_bytes:
        d = b.state.differences(inst_buf[:], init_bytes)
        if d:
            mismatch = Mismatch(-1, (y0, 0, False, y0), b.numeric_type, (), tuple(d),
                                where="after init (C) / reset (twin): ")
    ybuf = [0.0] * n
    sent = [0.0] * n
    yin = [y0r] * n
    ubuf = [0.0] * n
    uap = [0.0] * n
    outs: list[bytes] = []
    states: list[bytes] = []
    o_app, s_app = outs.append, states.append
    t_plant = t_twin = t_c = t_cmp = 0.0
    clock = time.perf_counter
    t_start = clock()
    k_done = 0
    with np.errstate(over="ignore", invalid="ignore"):  # huge inputs overflow on purpose
        for k in range(0 if mismatch is None else n, n):
            if profile:
                t0 = clock()
            yk = pout()
            if profile:
                t1 = clock()
                t_plant += t1 - t0
            ybuf[k] = yk
            sent[k] = yf[k] if k in yf else yk
            h = held[k]
            yv = sig(sent[h]) if h >= 0 else y0r
            yin[k] = yv
            rv = rr[k]
            tk = tau[k]
            nk = fresh[k]
            if profile:
                t2 = clock()
            x.y = yv
            x.tau = tk
            x.new_measurement = nk
            x.r = rv
            step(inst, x, out)
            uc = out.u
            if profile:
                t3 = clock()
                t_c += t3 - t2
            ut = tstep(yv, tk, nk, rv)
            if profile:
                t4 = clock()
                t_twin += t4 - t3
            tb = out_pack(*out_fn(twin, ut))
            ts = st_pack(*st_fn(twin, w))
            if out_buf[:] != tb or inst_buf[:] != ts:
                m = compare_after_step(b, twin, ut, k, (yv, tk, nk, rv))
                if m is not None:
                    mismatch = m
                    o_app(tb)
                    s_app(ts)
                    k_done = k + 1
                    break
            o_app(tb)
            s_app(ts)
            if profile:
                t5 = clock()
                t_cmp += t5 - t4
            ubuf[k] = volts(uc)
            hc = ca_held[k]
            ua = ubuf[hc] if hc >= 0 else u0
            uap[k] = ua
            if profile:
                t6 = clock()
            padv(ua)
            if profile:
                t_plant += clock() - t6
        else:
            k_done = n if mismatch is None else 0
    seconds = clock() - t_start
    nd = k_done
    prof = {}
    if profile:
        prof = {"plant": t_plant, "twin": t_twin, "C call": t_c, "comparison": t_cmp,
                "network + bookkeeping": seconds - t_plant - t_twin - t_c - t_cmp}
    odt, sdt = b.outputs.numpy_dtype(), b.state.numpy_dtype()
    return SilRun(
        scenario=sc.name, numeric_type=b.numeric_type, n=nd, n_planned=n, mismatch=mismatch,
        y_in=np.asarray(yin[:nd], dtype=codec.dtype), tau=np.asarray(tau[:nd], dtype=np.int64),
        new=np.asarray(fresh[:nd], dtype=bool), r_in=np.asarray(rr[:nd], dtype=codec.dtype),
        outputs=np.frombuffer(b"".join(outs), dtype=odt).copy(),
        states=np.frombuffer(b"".join(states), dtype=sdt).copy(),
        init_state=np.frombuffer(init_bytes, dtype=sdt).copy(),
        y=np.asarray(ybuf[:nd]), u_applied=np.asarray(uap[:nd]), seconds=seconds, profile=prof)


# --- loops without a twin (the other real type, the design-level GPC) -------------------

@dataclass
class LoopRun:
    """A closed-loop run of one controller: plant output, command, applied command, and recorded state."""

    scenario: str
    y: np.ndarray
    u: np.ndarray
    u_applied: np.ndarray
    r: np.ndarray
    saturated: np.ndarray
    rows: np.ndarray
    states: object = None      # what the controller recorded (structured array or dict of arrays)
    init_state: object = None

    def iae(self, T: float) -> float:
        """Integral of |r − y| over the run [unit·s]."""
        return float(np.sum(np.abs(self.r - self.y)) * T)


class CStepper:
    """A C controller on the plain step interface, recording its instance state after every step."""

    def __init__(self, b: CBinding):
        self.b = b
        self.real = REAL[b.numeric_type]
        self._states: list[bytes] = []

    def start(self) -> None:
        self.b.init()
        self._states = []
        self.init_bytes = self.b.inst_buf[:]

    def step(self, y, tau: int, new: bool, r):
        b = self.b
        x = b.x
        x.y, x.tau, x.new_measurement, x.r = y, tau, new, r
        b.step_fn(b.inst, x, b.out)
        self._states.append(b.inst_buf[:])
        o = b.out
        return o.u, bool(o.status & STATUS_SATURATED), o.row

    def finish(self):
        dt = self.b.state.numpy_dtype()
        return (np.frombuffer(b"".join(self._states), dtype=dt).copy(),
                np.frombuffer(self.init_bytes, dtype=dt).copy())


def run_loop(ctrl, plant, sc: Scenario, *, u0: float, y0: float, real=np.float64,
             links: Links | None = None) -> LoopRun:
    """Closed loop of ``ctrl`` (``start()``, ``step(y, tau, new, r) -> (u, saturated, row)``, ``finish()``).

    The same tick order, network and faults as :func:`run_sil`; y and r
    are rounded to ``real`` before the controller sees them.
    """
    L = links or prepare_links(sc)
    n = sc.n
    f32 = real is np.float32
    rr = FloatCodec(real).signals(L.r)
    yf = sc.y_frames
    y0r = real(y0) if f32 else float(y0)
    plant.reset()
    ctrl.start()
    ybuf, sent, ubuf, uap = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
    sat, rows = [False] * n, [0] * n
    held, fresh, tau, ca_held = L.held, L.fresh, L.tau, L.ca_held
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n):
            yk = plant.output()
            ybuf[k] = yk
            sent[k] = yf[k] if k in yf else yk
            h = held[k]
            yv = (real(sent[h]) if f32 else sent[h]) if h >= 0 else y0r
            u, s, row = ctrl.step(yv, tau[k], fresh[k], rr[k])
            ubuf[k], sat[k], rows[k] = u, s, row
            hc = ca_held[k]
            ua = ubuf[hc] if hc >= 0 else u0
            uap[k] = ua
            plant.advance(ua)
    states, init = ctrl.finish()
    r = np.asarray(sc.r, dtype=np.float64)  # without the faults: the IAE is of the intended setpoint
    return LoopRun(sc.name, np.asarray(ybuf), np.asarray(ubuf), np.asarray(uap), r, np.asarray(sat),
                   np.asarray(rows), states, init)

