"""Tests for verify.sil.batched and codegen.law.gpc_batch: M instances of the real C per call, bit for bit the scalar SIL.

Every method in both real types is compiled (gcc, cffi) with the batch
runner; a batch of M instances over M network seeds must agree with the
C bit for bit, and each instance must equal its scalar run_sil exactly
(plant output, applied voltage, every output and state field). An
injected one-ulp change of one table coefficient (and of the operating
point) must be caught by the batched comparison and located by the scalar
rerun at the instance and sample that independent scalar runs find first.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import numpy as np
import pytest
from tools import need_tool

from codegen.law.gpc_batch import BatchGpcController
from codegen.emit.build import render_files
from codegen.base.config import load_config
from codegen.design.methods import METHODS, design_method
from codegen.law.gpc import gpc_controller
from verify.sil.batched import (
    BatchBinding,
    build_batch_module,
    run_sil_batch,
    seeded_scenarios,
    verify_batched,
    with_networks,
)
from verify.sil.scenarios import default_scenarios
from verify.sil.loop import make_plant, run_sil
from verify.binding.twin import detect_variants, make_twin

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "dq250.toml"
IDENT = ROOT / "configs" / "dq250_identified.toml"
BUILD_ROOT = ROOT / "build" / "cffi"
TYPES = ("float32", "float64")
M = 4


@functools.lru_cache(maxsize=None)
def _cfg(path: Path):
    return load_config(path)


def _render(cfg, out: Path, method: str | None = None, numeric_type: str | None = None) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for name, text in render_files(cfg, method, numeric_type=numeric_type, analyse=False).items():
        (out / name).write_text(text)
    return out


def _binding(cfg, c_dir: Path) -> tuple[BatchBinding, object]:
    v = detect_variants(c_dir, cfg)[0]
    return BatchBinding(build_batch_module(c_dir, build_root=BUILD_ROOT), v.prefix, v.numeric_type), v


@pytest.fixture(scope="module")
def variants(tmp_path_factory):
    """(method, numeric_type) -> (BatchBinding, variant) of the default config's C, rendered and compiled."""
    need_tool()
    cfg = _cfg(PAPER)
    base = tmp_path_factory.mktemp("batched")
    return {(m, nt): _binding(cfg, _render(cfg, base / f"{m}_{nt}", m, nt)) for m in METHODS for nt in TYPES}


def _same_bits(a: np.ndarray, b: np.ndarray, layout) -> bool:
    """Every field equal bit for bit (reals as raw bits, padding ignored)."""
    bits = layout.numpy_dtype(bits=True)
    a, b = np.ascontiguousarray(a).view(bits), np.ascontiguousarray(b).view(bits)
    return all(np.array_equal(a[f], b[f]) for f in bits.names)


def _scalar_equal(bb, v, cfg, batch, scs) -> None:
    """Each instance of a recorded batch equals the scalar SIL of its scenario, bit for bit."""
    twin, plant = make_twin(cfg, v.method, v.numeric_type), make_plant(cfg)
    bits = np.uint32 if v.numeric_type == "float32" else np.uint64
    for i, sc in enumerate(scs):
        run = run_sil(bb.scalar, twin, plant, sc, u0=cfg.model.u0, y0=cfg.model.y0)
        assert run.bit_exact
        assert np.array_equal(run.y.view(np.uint64), batch.y[:, i].view(np.uint64))
        assert np.array_equal(run.u_applied.view(np.uint64), batch.u_applied[:, i].view(np.uint64))
        assert np.array_equal(run.y_in.view(bits), np.ascontiguousarray(batch.y_in[:, i]).view(bits))
        assert _same_bits(run.outputs, batch.outputs[:, i], bb.outputs)
        assert _same_bits(run.states, batch.states[:, i], bb.state)
        assert run.status_seen == batch.status_seen[i] and run.saturated == batch.saturated[i]


def _run(bb, v, cfg, scs, **kw):
    return run_sil_batch(bb, make_twin(cfg, v.method, v.numeric_type), make_plant(cfg), scs, u0=cfg.model.u0,
                         y0=cfg.model.y0, **kw)


# --- the array twin alone -----------------------------------------------------------------------

def _open_loop_difference(method: str, numeric_type: str, perturb: bool = False):
    """The first (sample, instance) where the batch twin and scalar GpcControllers differ in any C field, or None.

    Open loop on random inputs with faults (NaN, ±inf and huge values, τ beyond the table and 65535).
    With ``perturb`` the batch twin's S[0] of every row is one ulp higher (the comparison must see it).
    """
    cfg = _cfg(PAPER)
    real = np.float32 if numeric_type == "float32" else np.float64
    bits = np.uint32 if real is np.float32 else np.uint64
    md = design_method(cfg, method, check=False, analyse=False)
    m, n = 5, 500
    scalar = [gpc_controller(cfg, md, dtype=real) for _ in range(m)]
    batch = BatchGpcController(gpc_controller(cfg, md, dtype=real), m)
    if perturb:
        batch.coef[1] = np.nextafter(batch.coef[1], real(np.inf))
    rng = np.random.default_rng(7)
    y = rng.normal(0.003, 0.003, (n, m))
    y[50, 1], y[60, 2], y[70:72, 3], y[80, 0] = np.nan, np.inf, 3e38, -1e300
    r = np.full((n, m), 0.004)
    r[90, 4], r[100:110, 1] = np.nan, 1.0
    tau = rng.integers(0, 8, (n, m))
    tau[120, 0], tau[130, 1] = 65535, 40
    new = rng.random((n, m)) < 0.7
    with np.errstate(over="ignore", invalid="ignore"):
        yr, rr = y.astype(real), r.astype(real)
    for c in scalar:
        c.reset(0.0, 0.0)
    batch.reset(0.0, 0.0)

    def b(v):
        return np.asarray(v, dtype=real).view(bits)

    def same(c, i, u, ub) -> bool:
        ok = (b(u) == b(ub[i]) and (c.status, c.out_status, c.row, c.seen) == (
            batch.status[i], batch.out_status[i], batch.row[i], batch.seen[i])
            and np.array_equal(b(c.yh), b(batch.yh[:, i])) and np.array_equal(b(c.duh), b(batch.duh[:, i]))
            and b(c.u_prev) == b(batch.u_prev[i]) and b(c.r_prev) == b(batch.r_prev[i]))
        if c.buffer is None:
            w = c.window
            return ok and (list(w.ring), w.total, w.pos, w.count) == (
                batch.tau_ring[i].tolist(), batch.tau_sum[i], batch.tau_pos[i], batch.tau_count[i])
        return (ok and np.array_equal(b(c.buffer.y), b(batch.yb[:, i]))
                and list(c.buffer.have) == batch.yb_have[:, i].tolist() and c.buffer.pos == batch.yb_pos[i])

    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n):
            ub = batch.step(yr[k], tau[k].astype(np.uint16), new[k], rr[k])
            for i, c in enumerate(scalar):
                u = c.step(yr[k, i], int(tau[k, i]), bool(new[k, i]), rr[k, i])
                if not same(c, i, u, ub):
                    return k, i
    return None


@pytest.mark.parametrize("numeric_type", TYPES)
@pytest.mark.parametrize("method", METHODS)
def test_the_batch_twin_is_the_scalar_twin_bit_for_bit(method, numeric_type):
    """Every column is a scalar GpcController in every C field, raw bits, faults included."""
    assert _open_loop_difference(method, numeric_type) is None


@pytest.mark.parametrize("method", ("gain_scheduled", "buffered"))
def test_the_twin_comparison_sees_a_one_ulp_coefficient_change(method):
    assert _open_loop_difference(method, "float32", perturb=True) is not None


# --- batched SIL on the compiled C --------------------------------------------------------------

@pytest.mark.parametrize("numeric_type", TYPES)
@pytest.mark.parametrize("method", METHODS)
def test_batched_sil_is_bit_exact_and_each_instance_is_its_scalar_run(variants, method, numeric_type):
    cfg = _cfg(PAPER)
    bb, v = variants[(method, numeric_type)]
    groups = seeded_scenarios(cfg, M, long_n=0, only=("loss_30", "saturation"), scale=0.15)
    for name, scs in groups.items():
        assert len({sc.net.sc_delay.tobytes() for sc in scs}) == M  # M different networks
        res = _run(bb, v, cfg, scs, record=True)
        assert res.bit_exact and res.mismatch is None, res.mismatch and res.mismatch.message()
        assert (res.instances, res.samples, res.instance_samples) == (M, scs[0].n, M * scs[0].n)
        _scalar_equal(bb, v, cfg, res, scs)


@pytest.mark.parametrize("method", ("gain_scheduled", "buffered"))
def test_batched_sil_with_faults_sets_the_status_bits_and_stays_exact(variants, method):
    """NaN, ±inf and huge frames and setpoints, out-of-table stamps: the batch agrees with C and scalar runs."""
    cfg = _cfg(PAPER)
    bb, v = variants[(method, "float32")]
    scs = seeded_scenarios(cfg, 3, long_n=0, only=("faults",))["faults"]
    res = _run(bb, v, cfg, scs, record=True)
    assert res.bit_exact
    want = 1 | 2 | 8 | (4 if method == "gain_scheduled" else 16)
    assert np.all(res.status_seen & want == want)
    _scalar_equal(bb, v, cfg, res, scs)


def test_batched_sil_around_the_physical_simulator(tmp_path):
    """The identified (buffered) design around the valve-clutch simulator, batched and scalar alike."""
    need_tool()
    cfg = _cfg(IDENT)
    bb, v = _binding(cfg, _render(cfg, tmp_path / "ident"))
    assert make_plant(cfg).kind == "physical"
    scs = seeded_scenarios(cfg, 3, long_n=0, only=("loss_10",), scale=0.1)["loss_10"]
    res = _run(bb, v, cfg, scs, record=True)
    assert res.bit_exact
    _scalar_equal(bb, v, cfg, res, scs)


def test_one_instance_is_the_scalar_run(variants):
    cfg = _cfg(PAPER)
    bb, v = variants[("gain_scheduled", "float64")]
    sc = seeded_scenarios(cfg, 1, long_n=0, only=("step_up",), scale=0.2)["step_up"]
    res = _run(bb, v, cfg, sc, record=True)
    assert res.bit_exact and res.instances == 1 and res.y.shape == (sc[0].n, 1)
    _scalar_equal(bb, v, cfg, res, sc)


def test_a_module_without_the_runner_or_a_fixed_point_variant_is_refused(variants):
    from verify.binding.cbuild import build_module
    from verify.binding.twin import VerifyError

    _, v = variants[("gain_scheduled", "float32")]
    plain = build_module(v.c_dir, build_root=BUILD_ROOT)
    with pytest.raises(VerifyError, match="no batch runner"):
        BatchBinding(plain, v.prefix, v.numeric_type)
    with pytest.raises(VerifyError, match="float32 and float64"):
        BatchBinding(plain, v.prefix, "fixed")


def test_scenarios_of_different_lengths_are_refused(variants):
    from verify.binding.twin import VerifyError

    cfg = _cfg(PAPER)
    bb, v = variants[("average", "float32")]
    a = seeded_scenarios(cfg, 1, long_n=0, only=("step_up", "ramp"), scale=0.1)
    with pytest.raises(VerifyError, match="same number of samples"):
        _run(bb, v, cfg, a["step_up"] + a["ramp"])
    with pytest.raises(VerifyError, match="network realisation"):
        with_networks(a["step_up"][0], [a["ramp"][0].net])


# --- an injected one-ulp fault ------------------------------------------------------------------

_LITERAL = r"(-?0x[0-9a-fA-F]+(?:\.[0-9a-fA-F]*)?p[+-]?\d+)(f?)"
_ANY = r"-?0x[0-9a-fA-F.]+p[+-]?\d+f?"


def _one_ulp(text: str, pattern: str, numeric_type: str) -> str:
    """``text`` with the hex literal that ``pattern`` (a regex with {lit}) names moved up by one ulp."""
    real = np.float32 if numeric_type == "float32" else np.float64
    rx = re.compile(pattern.format(lit=_LITERAL, any=_ANY))
    m = rx.search(text)
    assert m is not None, pattern
    old = real(float.fromhex(m.group(1)))
    new = np.nextafter(old, real(np.inf))
    assert new != old
    return text[:m.start(1)] + float(new).hex() + text[m.end(1):]


def _faulty_copy(src: Path, dst: Path, pattern: str, numeric_type: str) -> Path:
    dst.mkdir(parents=True, exist_ok=True)
    for f in src.iterdir():
        text = f.read_text()
        if f.name.endswith("_tables.c"):
            changed = _one_ulp(text, pattern, numeric_type)
            assert changed != text
            text = changed
        (dst / f.name).write_text(text)
    return dst


@pytest.mark.parametrize("numeric_type", TYPES)
def test_a_one_ulp_coefficient_fault_is_caught_and_located_at_its_instance_and_sample(variants, tmp_path,
                                                                                      numeric_type):
    cfg = _cfg(PAPER)
    good_bb, v = variants[("gain_scheduled", numeric_type)]
    m = 6
    scs = seeded_scenarios(cfg, m, long_n=0, only=("loss_30",), scale=0.3)["loss_30"]
    good = _run(good_bb, v, cfg, scs, record=True)
    assert good.bit_exact
    # S[0] of a row in frequent use that instance 0 is not the first to use: the fault's first instance is then
    # found by the data, not by the order of the batch.
    rows = good.outputs["row"]
    first = {j: [int(np.argmax(rows[:, i] == j)) if np.any(rows[:, i] == j) else rows.shape[0] for i in range(m)]
             for j in np.unique(rows).tolist()}
    row = max((j for j, ks in first.items() if int(np.argmin(ks)) != 0), key=lambda j: int(np.sum(rows == j)))
    bad_dir = _faulty_copy(v.c_dir, tmp_path / "bad",
                           rf"/\* row {row}: d = \d+ \*/\s*{{any}}, /\* T \*/\s*\{{{{ /\* S \*/\s*{{lit}}",
                           numeric_type)
    bb, _ = _binding(cfg, bad_dir)
    res = _run(bb, v, cfg, scs)
    assert not res.bit_exact and res.mismatch is not None
    # Ground truth: each instance alone through the scalar SIL; the first (sample, instance) is where the batch
    # must stop and which instance it must name.
    truth = []
    for i, sc in enumerate(scs):
        run = run_sil(bb.scalar, make_twin(cfg, v.method, numeric_type), make_plant(cfg), sc, u0=cfg.model.u0,
                      y0=cfg.model.y0)
        if run.mismatch is not None:
            truth.append((run.mismatch.sample, i))
    assert truth, "the fault changes no instance: it would not test the comparison"
    sample, instance = min(truth)
    mm = res.mismatch
    assert (mm.sample, mm.instance) == (sample, instance)
    assert mm.instances == tuple(sorted(i for k, i in truth if k == sample))
    assert res.samples == sample + 1
    assert mm.located and mm.scalar is not None and mm.scalar.sample == sample
    assert {"u"} <= {f for f, _, _ in mm.scalar.outputs} and {"u_prev", "duh"} <= {f for f, _, _ in mm.scalar.state}
    assert mm.scalar.outputs == mm.batched.outputs and mm.scalar.state == mm.batched.state
    assert mm.message().startswith(f"instance {instance} of the batch (scenario loss_30)")
    assert f"sample {sample}: inputs y=" in mm.message()
    assert mm.to_dict()["located"] is True


def test_a_one_ulp_operating_point_fault_is_caught_after_init(variants, tmp_path):
    cfg = _cfg(PAPER)
    _, v = variants[("average", "float32")]
    bad_dir = _faulty_copy(v.c_dir, tmp_path / "bad", r"{lit}, /\* u0 \*/", "float32")
    bb, _ = _binding(cfg, bad_dir)
    scs = seeded_scenarios(cfg, 2, long_n=0, only=("step_up",), scale=0.1)["step_up"]
    res = _run(bb, v, cfg, scs)
    mm = res.mismatch
    assert not res.bit_exact and res.samples == 0
    assert (mm.sample, mm.instance, mm.instances) == (-1, 0, (0, 1))
    assert mm.located and mm.scalar.sample == -1 and [f for f, _, _ in mm.scalar.state] == ["u_prev"]



def _coefficient_fault(v, tmp_path, row: int) -> Path:
    return _faulty_copy(v.c_dir, tmp_path / f"bad_row{row}",
                        rf"/\* row {row}: d = \d+ \*/\s*{{any}}, /\* T \*/\s*\{{{{ /\* S \*/\s*{{lit}}", v.numeric_type)


# --- codegen verify's scenarios, batched -------------------------------------------------------

def test_instance_0_of_the_seeded_scenarios_is_the_verify_scenario():
    cfg = _cfg(PAPER)
    ref = {sc.name: sc for sc in default_scenarios(cfg, long_n=500, scale=0.1)}
    seeded = seeded_scenarios(cfg, 2, long_n=500, scale=0.1)
    assert list(seeded) == list(ref)
    for name, (a, b) in seeded.items():
        sc = ref[name]
        assert np.array_equal(a.r, sc.r) and (a.y_frames, a.r_faults, a.tau_faults) == (
            sc.y_frames, sc.r_faults, sc.tau_faults)
        for f in ("sc_delay", "ca_delay", "sc_lost", "ca_lost"):
            assert np.array_equal(getattr(a.net, f), getattr(sc.net, f))
        assert np.array_equal(b.r, sc.r)
        if not sc.constant_network:  # another seed, another draw
            assert any(not np.array_equal(getattr(b.net, f), getattr(sc.net, f))
                       for f in ("sc_delay", "ca_delay", "sc_lost", "ca_lost"))
    later = seeded_scenarios(cfg, 1, first=1, long_n=500, scale=0.1)
    assert all(np.array_equal(later[k][0].net.sc_delay, seeded[k][1].net.sc_delay) for k in seeded)


def test_verify_batched_runs_the_scenarios_and_its_groups_merge_to_one_batch(variants, tmp_path):
    cfg = _cfg(PAPER)
    _, v = variants[("gain_scheduled", "float32")]
    good = verify_batched(cfg, v.c_dir, v, 3, long_n=300, only=("step_up", "faults", "long"), scale=0.2,
                          build_root=BUILD_ROOT)
    assert list(good) == ["step_up", "faults", "long"]
    assert all(r.bit_exact and r.instances == 3 for r in good.values())
    bad_dir = _coefficient_fault(v, tmp_path, 3)
    bv = detect_variants(bad_dir, cfg)[0]
    kw = dict(long_n=0, only=("loss_30",), scale=0.3, build_root=BUILD_ROOT)
    whole = verify_batched(cfg, bad_dir, bv, 6, **kw)["loss_30"]
    groups = verify_batched(cfg, bad_dir, bv, 6, budget=2 * 900, **kw)["loss_30"]  # 3 groups of 2
    assert not whole.bit_exact and not groups.bit_exact
    a, b = whole.mismatch, groups.mismatch
    assert (a.sample, a.instance, a.instances, a.located) == (b.sample, b.instance, b.instances, b.located)
    assert b.located and a.scalar == b.scalar
    assert (groups.instances, groups.samples) == (6, whole.samples)


def test_codegen_verify_batch_runs_the_batches_and_fails_on_a_one_ulp_fault(variants, tmp_path):
    """`codegen verify --batch M`: each scenario over M seeds in the child; a fault fails the variant, located."""
    from verify.report import summary_table
    from verify.suite import VerifyOptions, verify_c_dir

    cfg = _cfg(PAPER)
    _, v = variants[("average", "float32")]
    quick = dict(arm="off", long_n=0, scale=0.2, only=("step_up", "loss_30"), regression=False, coverage=False,
                 golden=False, build_root=BUILD_ROOT, batch=5)
    rep = verify_c_dir(cfg, v.c_dir, VerifyOptions(**quick))
    (vr,) = rep.variants
    assert rep.ok and [b["scenario"] for b in vr.batch] == ["step_up", "loss_30"]
    assert all(b["bit_exact"] and b["instances"] == 5 for b in vr.batch)
    assert "batch   " in summary_table(rep) and "5 instances per scenario" in vr.batch_note
    bad = verify_c_dir(cfg, _coefficient_fault(v, tmp_path, 0), VerifyOptions(**quick))
    (bvr,) = bad.variants
    assert bad.exit_status == 1 and not all(b["bit_exact"] for b in bvr.batch)
    assert any(b["mismatch"] and b["mismatch"].startswith("instance ") for b in bvr.batch)


def test_codegen_verify_rejects_a_batch_out_of_range(tmp_path):
    import subprocess
    import sys

    for m in ("-1", "100001"):
        proc = subprocess.run([sys.executable, "-m", "codegen", "verify", "--batch", m, "--out", str(tmp_path / "r")],
                              capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 2 and "--batch" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "r").exists()
