"""Batched software-in-the-loop: M instances of the generated C per call against an array twin, one byte equality per sample.

The generated ECU API stays as it is. A verifier-side runner
(``verify/runner/batch.c``, compiled into the cffi module beside the
generated C by :func:`build_batch_module`) loops over arrays of
instances: ``<prefix>_step_many(inst, in, out, m)`` calls
``<prefix>_step(&inst[i], &in[i], &out[i])`` for i = 0 … m−1, and
``<prefix>_init_many`` / ``<prefix>_reset_many`` likewise. Around it,
:func:`run_sil_batch` closes M loops in lockstep, one per scenario (the
same setpoint and faults, M network realisations, e.g. M seeds from
:func:`seeded_scenarios`):

- the plant is the batch form of the scalar SIL plant (the ARX model or
  the physical simulator; ``plant.batch(m)`` of :mod:`codegen.study.plants`,
  bit for bit the scalar plant per column);
- the network links come from :func:`verify.sil.loop.prepare_links` of each
  scenario, so every instance sees exactly the inputs that
  :func:`verify.sil.loop.run_sil` would give it;
- the twin is :class:`codegen.law.gpc_batch.BatchGpcController`, the scalar
  twin's IEEE operations elementwise over the instances;
- after every step the twin's state and outputs are packed into an image
  with the C's struct layout (instance structs of all M, then their output
  structs), and the C's block of the same layout is compared with it as
  ONE array equality (raw bits; a NaN equals only itself).

When the bytes differ the fields are decoded per instance (padding is
ignored, as in the scalar comparison), and the first instance with a real
difference is run again alone through the scalar path,
:func:`verify.sil.loop.run_sil`, which reports the first mismatch of that
instance (sample, inputs, fields) as ``codegen verify`` does. A batched
difference that the scalar rerun does not reproduce at the same sample is
reported too, as a disagreement of the two verifier paths.

:func:`verify_batched` runs every scenario of ``codegen verify`` for one
variant this way over M network seeds (instance 0 is the scalar
verification's own scenario), in groups of instances that bound the
memory.

The loop's cost per sample is a few dozen numpy calls over M values and
one C call, so the rate grows with M until the plant or memory bandwidth
bounds it (``bench/bench_sil_batched.py``). Memory: the scenarios and
their stacked links, about 40·n·M bytes, plus with ``record`` the
recorded structs. Float32 and float64 variants; fixed point is not batched.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from codegen.base.config import Config
from codegen.law.gpc import STATUS_SATURATED, TAU_MAX, GpcController
from codegen.law.gpc_batch import BatchGpcController

from verify.binding.cbuild import DEFAULT_BUILD_ROOT
from verify.binding.twin import REAL, CVariant, Mismatch, VerifyError, make_twin
from verify.sil.batch_binding import (RUNNER_SOURCE, BatchBinding, StructBlock, TwinImage, build_batch_module,
                                      runner_sources)
from verify.sil.loop import SilRun, make_plant, prepare_links, run_sil
from verify.sil.scenarios import LONG_RUN, Scenario, default_scenarios

__all__ = [  # the runner and the binding are verify.sil.batch_binding's, here with the loop that uses them
    "RUNNER_SOURCE",
    "runner_sources",
    "build_batch_module",
    "BatchBinding",
    "batch_plant",
    "seeded_scenarios",
    "with_networks",
    "BatchMismatch",
    "BatchSilRun",
    "run_sil_batch",
    "BATCH_BUDGET",
    "verify_batched",
]

# --- plants and scenarios -----------------------------------------------------------------

def batch_plant(plant, m: int):
    """The batch form of a SIL plant (a :mod:`codegen.study.plants` plant, as :func:`verify.sil.loop.make_plant` gives).

    Column i performs the scalar plant's operations in its order (tested
    equal to the scalar plant).

    Raises
    ------
    VerifyError
        For a plant without a batch form.
    """
    batch = getattr(plant, "batch", None)
    if batch is None:
        raise VerifyError(f"no batch form of the plant {type(plant).__name__}")
    return batch(m)


def with_networks(sc: Scenario, nets: Sequence) -> list[Scenario]:
    """``sc`` once per network realisation (the same setpoint and faults), one scenario per instance.

    Raises
    ------
    VerifyError
        For a realisation of another length than the scenario.
    """
    out = []
    for net in nets:
        if net.n != sc.n:
            raise VerifyError(f"{sc.name}: a network realisation of {net.n} samples for a scenario of {sc.n}")
        out.append(dataclasses.replace(sc, net=net))
    return out


def seeded_scenarios(cfg: Config, m: int, *, first: int = 0, long_n: int = LONG_RUN,
                     only: tuple[str, ...] | None = None, scale: float = 1.0) -> dict[str, list[Scenario]]:
    """The scenarios of ``codegen verify`` for m network seeds: name -> one scenario per instance.

    Instance i (i = first … first + m − 1) is
    :func:`verify.sil.scenarios.default_scenarios` of ``cfg`` with
    ``network.seed`` raised by i, so instance 0 is the scenario the scalar
    verification runs, and the others draw their delays and losses from
    other seeds (scenarios with a constant, loss-free network are the same
    for every instance). ``long_n``, ``only`` and ``scale`` are
    ``default_scenarios``'s. Costs about 2 ms per instance, plus the long
    run's draw; a scenario holds about 26 bytes per sample.

    Raises
    ------
    VerifyError
        For m < 1 or first < 0.
    """
    from codegen.base.netspec import NetworkSpec

    if int(m) < 1 or int(first) < 0:
        raise VerifyError(f"the batch needs m >= 1 instances from first >= 0 (got m = {m}, first = {first})")
    net = cfg.network if cfg.network is not None else NetworkSpec()
    out: dict[str, list[Scenario]] = {}
    for i in range(int(first), int(first) + int(m)):
        ci = dataclasses.replace(cfg, network=dataclasses.replace(net, seed=net.seed + i))
        for sc in default_scenarios(ci, long_n=long_n, only=only, scale=scale):
            out.setdefault(sc.name, []).append(sc)
    return out


# --- the batched loop -----------------------------------------------------------------------

@dataclass(frozen=True)
class BatchMismatch:
    """The first difference of a batched run: where the batch saw it, and the scalar rerun's report.

    ``instance`` and ``sample`` locate it (sample −1: after init);
    ``instances`` are all instances with a field difference at that sample.
    ``batched`` is the difference as the batch decoded it (C against the
    batch twin). ``scalar`` is the first mismatch of the instance run alone
    through :func:`verify.sil.loop.run_sil` (None when not rerun, or when the
    scalar path agreed throughout); ``located`` is True when that rerun
    found the difference at the same sample.
    """

    instance: int
    sample: int
    instances: tuple[int, ...]
    scenario: str
    batched: Mismatch
    scalar: Mismatch | None = None
    scalar_samples: int | None = None
    located: bool = False

    def message(self) -> str:
        head = f"instance {self.instance} of the batch (scenario {self.scenario})"
        if len(self.instances) > 1:
            head += f", {len(self.instances)} instances differ at that sample"
        if self.located and self.scalar is not None:
            return f"{head}; scalar rerun: {self.scalar.message()}"
        if self.scalar is not None:
            return (f"{head}: the batch differs at sample {self.sample}, its scalar rerun first at sample "
                    f"{self.scalar.sample} (verifier paths disagree): batch: {self.batched.message()}; "
                    f"scalar: {self.scalar.message()}")
        if self.scalar_samples is not None:
            return (f"{head}: the batch differs ({self.batched.message()}) but the scalar rerun agreed for "
                    f"all {self.scalar_samples} samples: the batched twin or runner disagrees with the scalar path")
        return f"{head}: {self.batched.message()}"

    def to_dict(self) -> dict:
        return {"instance": self.instance, "sample": self.sample, "instances": list(self.instances),
                "scenario": self.scenario, "located": self.located, "batched": self.batched.to_dict(),
                "scalar": None if self.scalar is None else self.scalar.to_dict()}


@dataclass
class BatchSilRun:
    """What one batched SIL run gave.

    ``samples`` ran for every instance (all ``n_planned`` unless
    ``mismatch``; as in :class:`verify.sil.loop.SilRun`, the sample that
    differed is counted). Per instance: ``status_seen`` (the OR of the
    output status bits) and ``saturated`` (samples with SATURATED). With
    ``record``, (n, M) arrays: the plant output ``y``, the controller's
    input ``y_in``, the applied voltage ``u_applied``, and the C's
    ``outputs`` and ``states`` after every step (the C's struct layouts).
    ``seconds`` is the loop (wall clock), ``cpu_seconds`` the process's CPU
    time in it, ``setup_seconds`` the links, arrays and twin. On a
    mismatch the recorded arrays have ``samples`` rows, the last one the
    differing sample (``u_applied`` NaN there).
    """

    scenarios: tuple[str, ...]
    numeric_type: str
    instances: int
    samples: int
    n_planned: int
    mismatch: BatchMismatch | None
    status_seen: np.ndarray
    saturated: np.ndarray
    seconds: float
    setup_seconds: float
    y: np.ndarray | None = None
    y_in: np.ndarray | None = None
    u_applied: np.ndarray | None = None
    outputs: np.ndarray | None = None
    states: np.ndarray | None = None
    profile: dict[str, float] = field(default_factory=dict)
    cpu_seconds: float = 0.0

    @property
    def bit_exact(self) -> bool:
        return self.mismatch is None and self.samples == self.n_planned

    @property
    def instance_samples(self) -> int:
        return self.samples * self.instances


@dataclass
class _Stacked:
    """The links of M scenarios as (n, M) arrays, and the gathers of the held sensor frame and command."""

    tau: np.ndarray         # uint16
    fresh: np.ndarray       # bool
    r: np.ndarray           # the controller's real type
    y_ring: int             # sensor values kept (the oldest held frame is at most y_ring - 1 samples old)
    u_ring: int
    y_gather: np.ndarray    # flat index into the (y_ring + 1, M) sent-value ring; row y_ring holds y0
    u_gather: np.ndarray    # flat index into the (u_ring + 1, M) command ring; row u_ring holds u0
    frames: dict            # k -> (instances, values) of corrupted sensor frames


def _ring_gather(held: np.ndarray) -> tuple[int, np.ndarray]:
    n, m = held.shape
    k = np.arange(n)[:, None]
    have = held >= 0
    age = np.where(have, k - held, 0)
    ring = int(age.max()) + 1 if age.size else 1
    index = np.int32 if (ring + 1) * m < 2 ** 31 else np.int64
    return ring, (np.where(have, held % ring, ring) * m + np.arange(m)).astype(index)


def _stack(scs: Sequence[Scenario], real) -> _Stacked:
    n, m = scs[0].n, len(scs)
    held = np.empty((n, m), dtype=np.int64)
    ca_held = np.empty((n, m), dtype=np.int64)
    tau = np.empty((n, m), dtype=np.uint16)
    fresh = np.empty((n, m), dtype=bool)
    r = np.empty((n, m), dtype=np.float64)
    frames: dict[int, list] = {}
    for i, sc in enumerate(scs):
        L = prepare_links(sc)  # the scalar SIL's inputs, faults applied
        if L.tau and not 0 <= min(L.tau) <= max(L.tau) <= TAU_MAX:
            raise VerifyError(f"{sc.name}: a delay stamp outside 0..{TAU_MAX} (the C's uint16_t)")
        held[:, i] = L.held
        ca_held[:, i] = L.ca_held
        tau[:, i] = L.tau
        fresh[:, i] = L.fresh
        r[:, i] = L.r
        for k, v in sc.y_frames.items():
            if 0 <= k < n:
                frames.setdefault(int(k), []).append((i, float(v)))
    with np.errstate(over="ignore", invalid="ignore"):
        rr = r.astype(real)  # rounded once, as the scalar SIL does
    y_ring, y_gather = _ring_gather(held)
    u_ring, u_gather = _ring_gather(ca_held)
    fr = {k: (np.array([i for i, _ in v], dtype=np.intp), np.array([x for _, x in v], dtype=np.float64))
          for k, v in frames.items()}
    return _Stacked(tau, fresh, rr, y_ring, u_ring, y_gather, u_gather, fr)


def _is_buffered(bb: BatchBinding) -> bool:
    return any(f.name == "yb" for f in bb.state.fields)


def _differences(bb: BatchBinding, c: StructBlock, t: StructBlock,
                 with_outputs: bool) -> list[tuple[int, tuple, tuple]]:
    """(instance, output differences, state differences) of every instance whose fields differ (padding ignored)."""
    rows = np.any(c.state_rows != t.state_rows, axis=1)
    if with_outputs:
        rows |= np.any(c.out_rows != t.out_rows, axis=1)
    found = []
    for i in np.flatnonzero(rows).tolist():
        o = bb.outputs.differences(c.out_rows[i].tobytes(), t.out_rows[i].tobytes()) if with_outputs else []
        s = bb.state.differences(c.state_rows[i].tobytes(), t.state_rows[i].tobytes())
        if o or s:
            found.append((i, tuple(o), tuple(s)))
    return found


def run_sil_batch(bb: BatchBinding, twin: GpcController, plant, scenarios: Sequence[Scenario], *, u0: float,
                  y0: float, record: bool = False, locate: bool = True, profile: bool = False) -> BatchSilRun:
    """Run M scenarios in closed loop with M instances of the C of ``bb``, compared with the batch twin every sample.

    Instance i is what :func:`verify.sil.loop.run_sil` does with ``scenarios[i]``:
    the C starts from ``<prefix>_init``, the twin from ``reset(u0, y0)``,
    the same tick order, network and faults; the instance structs are
    compared after init (sample −1) and the instance and output structs of
    all M after every step, as one equality of the block against the twin's
    image. The first sample at which a field differs stops the run; with
    ``locate`` the first differing instance is rerun alone with
    :func:`verify.sil.loop.run_sil` to report its first mismatch.

    Parameters
    ----------
    bb : BatchBinding
        The C (a module of :func:`build_batch_module`).
    twin : GpcController
        The scalar twin (:func:`verify.binding.twin.make_twin`); the batch twin is
        made from it, and the scalar rerun uses it.
    plant : codegen.study.plants.ArxPlant or PhysicalPlant
        The SIL plant (:func:`verify.sil.loop.make_plant`); batched by
        :func:`batch_plant`, used as is by the rerun.
    scenarios : sequence of Scenario
        One per instance, all of the same length (M = its length >= 1).
    u0, y0 : float
        The operating point (as :func:`verify.sil.loop.run_sil`).
    record : bool
        Keep the (n, M) signals and the C's structs of every sample.
    locate : bool
        Rerun the first differing instance through the scalar path.
    profile : bool
        Split the loop's time into plant, twin, C call, packing + comparison
        and the rest (a few timer calls per sample).

    Returns
    -------
    BatchSilRun

    Raises
    ------
    VerifyError
        No scenarios, scenarios of different lengths, a plant without a
        batch form, or a C struct the batch twin does not know.
    """
    scs = list(scenarios)
    if not scs:
        raise VerifyError("the batch needs at least one scenario (one per instance)")
    n, m = scs[0].n, len(scs)
    if any(sc.n != n for sc in scs):
        raise VerifyError("the scenarios of one batch must have the same number of samples")
    if not isinstance(twin, GpcController) or twin.dtype is not REAL[bb.numeric_type]:
        raise VerifyError(f"the twin must be a {bb.numeric_type} GpcController (verify.binding.twin.make_twin)")
    clock = time.perf_counter
    t_setup = clock()
    real = REAL[bb.numeric_type]
    f32 = real is np.float32
    lk = _stack(scs, real)
    bplant = batch_plant(plant, m)
    bt = BatchGpcController(twin, m)
    ca = bb.arrays(m)
    img = TwinImage(bb, m, _is_buffered(bb))
    cb, tb = ca.block, img.block
    c_state_words = cb.words[:cb.state_size // cb.words.itemsize]
    t_state_words = tb.words[:tb.state_size // tb.words.itemsize]
    c_words, t_words = cb.words, tb.words
    in_y, in_tau, in_new, in_r = (ca.inp[f] for f in ("y", "tau", "new_measurement", "r"))
    c_u = cb.out["u"]
    yr = np.empty((lk.y_ring + 1, m))
    yr[lk.y_ring] = float(y0)
    ur = np.empty((lk.u_ring + 1, m))
    ur[lk.u_ring] = float(u0)
    yr_flat, ur_flat = yr.reshape(-1), ur.reshape(-1)
    status_seen = np.zeros(m, dtype=np.int64)
    saturated = np.zeros(m, dtype=np.int64)
    rec = {}
    if record:
        rec = {"y": np.empty((n, m)), "y_in": np.empty((n, m), dtype=real), "u_applied": np.full((n, m), np.nan),
               "outputs": np.empty((n, m), dtype=bb.outputs.numpy_dtype()),
               "states": np.empty((n, m), dtype=bb.state.numpy_dtype())}
    step_many, inst_p, out_p, in_p = bb.step_many, ca.inst, ca.out, ca.inp_c
    frames = lk.frames
    y_gather, u_gather, tau, fresh, rr = lk.y_gather, lk.u_gather, lk.tau, lk.fresh, lk.r
    y_ring, u_ring = lk.y_ring, lk.u_ring

    bplant.reset()
    bb.init_many(inst_p, m)
    bt.reset(u0, y0)
    img.pack_state(bt)
    setup = clock() - t_setup
    found = None
    where = ""
    k_stop = -1
    yv = None
    if not np.array_equal(c_state_words, t_state_words):
        found = _differences(bb, cb, tb, with_outputs=False)
        if not found:
            img.take_padding(cb)  # padding only: take the C's from now on
            found = None
        else:
            where = "after init (C) / reset (twin): "
    t_plant = t_twin = t_c = t_cmp = 0.0
    cpu0 = time.process_time()
    t0 = clock()
    done = 0
    with np.errstate(over="ignore", invalid="ignore"):  # huge inputs overflow on purpose
        for k in range(n if found is None else 0):
            if profile:
                ta = clock()
            yk = bplant.output()
            if profile:
                t_plant += clock() - ta
            row_y = k % y_ring
            yr[row_y] = yk
            if k in frames:
                cols, vals = frames[k]
                yr[row_y, cols] = vals
            yv = yr_flat.take(y_gather[k])
            if f32:
                yv = yv.astype(np.float32)
            tk, nk, rk = tau[k], fresh[k], rr[k]
            in_y[...] = yv
            in_tau[...] = tk
            in_new[...] = nk
            in_r[...] = rk
            if profile:
                tb_ = clock()
            step_many(inst_p, in_p, out_p, m)
            if profile:
                tc = clock()
                t_c += tc - tb_
            ut = bt.step(yv, tk, nk, rk)
            if profile:
                td = clock()
                t_twin += td - tc
            if record:
                rec["y"][k] = yk
                rec["y_in"][k] = yv
                rec["outputs"][k] = cb.out
                rec["states"][k] = cb.state
            img.pack(bt, ut)
            if not np.array_equal(c_words, t_words):
                found = _differences(bb, cb, tb, with_outputs=True)
                if found:
                    k_stop = k
                    done = k + 1
                    break
                img.take_padding(cb)  # padding only: take the C's padding from now on
            if profile:
                te = clock()
                t_cmp += te - td
            os_ = bt.out_status
            status_seen |= os_
            saturated += os_ & STATUS_SATURATED
            ur[k % u_ring] = c_u
            ua = ur_flat.take(u_gather[k])
            if record:
                rec["u_applied"][k] = ua
            if profile:
                tf = clock()
            bplant.advance(ua)
            if profile:
                t_plant += clock() - tf
        else:
            done = n if found is None else 0
    seconds = clock() - t0
    cpu = time.process_time() - cpu0
    mismatch = None
    if found:
        i, o, s = found[0]
        if k_stop < 0:
            inputs = (y0, 0, False, y0)
        else:
            inputs = (yv[i], int(tau[k_stop, i]), bool(fresh[k_stop, i]), rr[k_stop, i])
        batched = Mismatch(k_stop, inputs, bb.numeric_type, o, s, where=where)
        mismatch = BatchMismatch(instance=i, sample=k_stop, instances=tuple(x[0] for x in found),
                                 scenario=scs[i].name, batched=batched)
        if locate:
            rerun = run_sil(bb.scalar, twin, plant, scs[i], u0=u0, y0=y0)
            mismatch = _located(mismatch, rerun)
    prof = {}
    if profile:
        prof = {"plant": t_plant, "twin": t_twin, "C call": t_c, "packing + comparison": t_cmp,
                "network + bookkeeping": seconds - t_plant - t_twin - t_c - t_cmp}
    if record:
        rec = {key: v[:done] for key, v in rec.items()}
    return BatchSilRun(scenarios=tuple(sc.name for sc in scs), numeric_type=bb.numeric_type, instances=m,
                       samples=done, n_planned=n, mismatch=mismatch, status_seen=status_seen,
                       saturated=saturated, seconds=seconds, setup_seconds=setup, profile=prof, cpu_seconds=cpu,
                       **rec)


def _located(mm: BatchMismatch, rerun: SilRun) -> BatchMismatch:
    m = rerun.mismatch
    return dataclasses.replace(mm, scalar=m, scalar_samples=rerun.n,
                               located=m is not None and m.sample == mm.sample)


# --- every scenario of codegen verify, batched ------------------------------------------------

BATCH_BUDGET = 20_000_000
"""Instance-samples of scenarios held at once by :func:`verify_batched` (about 0.8 GB with their links)."""


def verify_batched(cfg: Config, c_dir: Path | str, variant: CVariant, m: int, *, long_n: int = LONG_RUN,
                   only: tuple[str, ...] | None = None, scale: float = 1.0,
                   build_root: Path | str = DEFAULT_BUILD_ROOT, budget: int = BATCH_BUDGET,
                   locate: bool = True) -> dict[str, BatchSilRun]:
    """The SIL scenarios of ``codegen verify`` for one variant, each over m network seeds, batched.

    Instance i of every scenario is :func:`seeded_scenarios`' (instance 0 is
    the scalar verification's own scenario; network seed raised by i). The
    instances are run in groups small enough that the scenarios of a group
    hold at most ``budget`` instance-samples; the groups' results are
    merged: ``mismatch`` is the first (sample, then instance) over all
    groups, its instance numbered in the whole batch, ``samples`` the
    fewest any group ran, ``status_seen`` and ``saturated`` per instance.

    Parameters
    ----------
    cfg : Config
        The design config (as for :func:`verify.suite.verify_c_dir`).
    c_dir : path
        The folder of the generated C.
    variant : CVariant
        One variant of it (:func:`verify.binding.twin.detect_variants`), float32 or float64.
    m : int
        Instances (network seeds) per scenario, >= 1.
    long_n, only, scale
        As :func:`verify.sil.scenarios.default_scenarios`.
    build_root : path
        The cffi build cache.
    budget : int
        Instance-samples of scenarios built at once.
    locate : bool
        Rerun the first differing instance of a group through the scalar SIL.

    Returns
    -------
    dict
        Scenario name -> :class:`BatchSilRun`, in the order of ``default_scenarios``.

    Raises
    ------
    VerifyError
        A fixed-point variant, m < 1, or a C the batch twin does not fit.
    CBuildError
        When the C (with the runner) does not compile.
    """
    m = int(m)
    if m < 1:
        raise VerifyError(f"--batch: needs m >= 1 instances (got {m})")
    bb = BatchBinding(build_batch_module(c_dir, prefixes=[variant.prefix], build_root=build_root), variant.prefix,
                      variant.numeric_type)
    twin, plant = make_twin(cfg, variant.method, variant.numeric_type), make_plant(cfg)
    lengths = {sc.name: sc.n for sc in default_scenarios(cfg, long_n=long_n, only=only, scale=scale)}
    parts: dict[str, list[tuple[int, BatchSilRun]]] = {name: [] for name in lengths}
    # The long run alone, the short scenarios together: each pass in groups of instances within the budget.
    for names in ([k for k in lengths if k != "long"], [k for k in lengths if k == "long"]):
        if not names:
            continue
        group = max(1, min(m, int(budget) // max(1, sum(lengths[k] for k in names))))
        for first in range(0, m, group):
            count = min(group, m - first)
            scs = seeded_scenarios(cfg, count, first=first, long_n=long_n if "long" in names else 0,
                                   only=tuple(names), scale=scale)
            for name in names:
                parts[name].append((first, run_sil_batch(bb, twin, plant, scs.pop(name), u0=cfg.model.u0,
                                                         y0=cfg.model.y0, locate=locate)))
    return {name: _merge(runs) for name, runs in parts.items()}


def _merge(parts: list[tuple[int, BatchSilRun]]) -> BatchSilRun:
    """One run of several groups of instances (group g's instance 0 is instance ``first`` of the whole)."""
    if len(parts) == 1 and parts[0][0] == 0:
        return parts[0][1]
    found = [(r.mismatch.sample, first + r.mismatch.instance, first, r.mismatch)
             for first, r in parts if r.mismatch is not None]
    mismatch = None
    if found:
        sample, instance, _, mm = min(found, key=lambda x: (x[0], x[1]))
        same = sorted(first + i for k, _, first, x in found if k == sample for i in x.instances)
        mismatch = dataclasses.replace(mm, instance=instance, instances=tuple(same))
    runs = [r for _, r in parts]
    return BatchSilRun(
        scenarios=tuple(name for r in runs for name in r.scenarios), numeric_type=runs[0].numeric_type,
        instances=sum(r.instances for r in runs), samples=min(r.samples for r in runs),
        n_planned=runs[0].n_planned, mismatch=mismatch,
        status_seen=np.concatenate([r.status_seen for r in runs]),
        saturated=np.concatenate([r.saturated for r in runs]),
        seconds=sum(r.seconds for r in runs), setup_seconds=sum(r.setup_seconds for r in runs),
        cpu_seconds=sum(r.cpu_seconds for r in runs))
