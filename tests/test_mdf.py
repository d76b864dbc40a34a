"""Tests of codegen.base.mdf and the --mdf traces of verify and compare: MDF 4.10 read back with asammdf, bit-exact."""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import numpy as np
from asammdf import MDF

from codegen.cli import main
from codegen.base.config import load_config
from codegen.base.mdf import Channel, TraceGroup, mdf_bytes
from tools import need_tool

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs/dq250.toml"


def _groups() -> list[TraceGroup]:
    rng = np.random.default_rng(3)
    n = 257
    return [TraceGroup("a.run", 1e-3, (
        Channel("u", "V", rng.standard_normal(n).astype(np.float32)),
        Channel("y", "m", rng.standard_normal(n)),
        Channel("status", "", rng.integers(0, 64, n).astype(np.uint32)),
        Channel("fresh", "", rng.integers(0, 2, n).astype(bool)),
    )), TraceGroup("b.run", 2e-3, (Channel("u", "V", np.array([np.nan, -0.0, np.inf, 1e-45], np.float32)),))]


def test_traces_read_back_bit_exact_with_units_and_sample_time():
    groups = _groups()
    blob = mdf_bytes(groups)
    mdf = MDF(io.BytesIO(blob))
    assert mdf.version == "4.10"
    for g in groups:
        for c in g.channels:
            s = mdf.get(f"{g.name}.{c.name}")
            want = c.samples.astype(np.uint8) if c.samples.dtype == bool else c.samples
            assert s.samples.dtype == want.dtype and s.unit == c.unit
            assert s.samples.tobytes() == want.tobytes()  # bits, NaN and -0 included
            assert np.array_equal(s.timestamps, np.arange(want.size) * g.T)


def test_the_same_traces_give_the_same_bytes_and_a_one_bit_change_shows():
    a, b = mdf_bytes(_groups()), mdf_bytes(_groups())
    assert a == b
    groups = _groups()
    u = groups[0].channels[0].samples.copy()
    u.view(np.uint32)[5] ^= 1
    changed = [TraceGroup(groups[0].name, groups[0].T, (Channel("u", "V", u), *groups[0].channels[1:])), groups[1]]
    back = MDF(io.BytesIO(mdf_bytes(changed))).get("a.run.u").samples
    assert back.tobytes() != _groups()[0].channels[0].samples.tobytes()


def test_verify_mdf_holds_the_c_outputs_of_every_run(tmp_path):
    need_tool("cc")
    from verify.suite import VerifyOptions, verify_c_dir
    from verify.sil.traces import sil_traces

    cfg = load_config(PAPER)
    opts = VerifyOptions(arm="off", only=("step_up", "loss_10"), long_n=0, regression=False, golden=False,
                         coverage=False, traces=True)
    rep = verify_c_dir(cfg, ROOT / "generated_c", opts)
    (v,) = rep.variants
    assert rep.ok and set(v.traces) == {"step_up", "loss_10"}
    mdf = MDF(io.BytesIO(mdf_bytes(sil_traces(v.variant.prefix, v.traces, cfg.T))))
    for name, run in v.traces.items():
        u = mdf.get(f"clutch_gpc.{name}.u")
        assert u.samples.dtype == np.float32 and u.unit == "V"
        assert u.samples.tobytes() == run.outputs["u"][:run.n].tobytes()
        assert mdf.get(f"clutch_gpc.{name}.status").samples.tobytes() == run.outputs["status"][:run.n].tobytes()


def test_compare_mdf_is_written_beside_the_csvs(tmp_path):
    cfg = tmp_path / "paper.toml"
    shutil.copy(PAPER, cfg)  # no identified design beside it: the ARX cases only
    out = tmp_path / "cmp"
    assert main(["compare", "--config", str(cfg), "--runs", "2", "--out", str(out), "--mdf"]) == 0
    assert (out / "metrics.csv").is_file()
    mdf = MDF(out / "traces.mf4")
    names = {c.name for g in mdf.groups for c in g.channels}
    assert "arx.gpc_scheduled.u" in names and "arx.pi.y" in names
    assert mdf.get("arx.pi.u").unit == "V"
