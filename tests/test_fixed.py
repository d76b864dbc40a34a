"""Fixed point: derived formats, the integer rounding rules, the C bit for bit against the integer twin, regression."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen.emit.build import render_files, typed_variants
from codegen.base.config import ConfigError, load_config
from codegen.design.methods import design_method
from codegen.design.fixed_formats import FixedError, derive_formats, div_round, rescale, signal_ranges
from codegen.design.fixed_formats import fixed_design
from verify.binding.cbuild import build_module
from verify.sil.scenarios import default_scenarios
from verify.sil.loop import make_plant, run_sil
from verify.binding.twin import CBinding, detect_variants, interface_problems, make_twin

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
METHODS = ("gain_scheduled", "average", "identification", "buffered")


def _cfg(word=32, acc=64, rounding="nearest-even"):
    cfg = load_config(CONFIG)
    return dataclasses.replace(cfg, fixed=dataclasses.replace(cfg.fixed, word_length=word, accumulator=acc,
                                                              rounding=rounding))


def _exact(v: int, den: int, rounding: str) -> int:
    q = Fraction(v, den)
    if rounding == "floor":
        return math.floor(q)
    return round(q)  # Fraction rounds half to even


@settings(max_examples=400, deadline=None)
@given(st.integers(-(1 << 63), (1 << 63) - 1), st.integers(0, 62), st.sampled_from(["nearest-even", "floor"]))
def test_rescale_is_the_exact_rounded_quotient(v, shift, rounding):
    assert rescale(v, shift, rounding) == _exact(v, 1 << shift, rounding)


@settings(max_examples=300, deadline=None)
@given(st.integers(-(1 << 40), 1 << 40), st.integers(1, 1001), st.sampled_from(["nearest-even", "floor"]))
def test_div_round_is_the_exact_rounded_quotient(num, den, rounding):
    assert div_round(num, den, rounding) == _exact(num, den, rounding)


@pytest.mark.parametrize("word,acc", [(32, 64), (16, 32), (16, 64)])
@pytest.mark.parametrize("method", METHODS)
def test_formats_fit_and_the_sum_cannot_overflow(word, acc, method):
    cfg = _cfg(word, acc)
    table = design_method(cfg, method, check=False, analyse=False).table
    fd = fixed_design(cfg, table)
    fmt, qt, lines = fd.formats, fd.table, fd.derivation
    wmax = (1 << (word - 1)) - 1
    for row_s, t, row_r in zip(qt.S, qt.T, qt.R):
        assert t == sum(row_s)  # exact zero steady-state error by construction
        assert max(abs(v) for v in (*row_s, t, *row_r)) <= wmax
    assert fmt.acc_frac == fmt.s.frac + fmt.y.frac == fmt.r.frac + fmt.u.frac
    assert fmt.shift == fmt.acc_frac - fmt.u.frac >= 0
    smax = (1 << (word - 2)) - 1
    assert max(abs(fmt.y_min), abs(fmt.y_max), abs(fmt.r_min), abs(fmt.r_max), abs(qt.u_min), abs(qt.u_max)) <= smax
    # The bound recomputed independently: every accepted input's worst sum.
    yc, duc = max(abs(fmt.y_min), abs(fmt.y_max)), 2 * smax
    rc = max(abs(fmt.r_min), abs(fmt.r_max), yc)  # after a reset, r_prev = y0 may be any y in range
    worst = max(abs(t) * rc + sum(map(abs, s)) * yc + sum(map(abs, r)) * duc for t, s, r in zip(qt.T, qt.S, qt.R))
    assert worst + smax == fmt.acc_bound < (1 << (acc - 1))
    assert any("cannot overflow" in line for line in lines)


def test_impossible_settings_are_named():
    table = design_method(_cfg(), "gain_scheduled", check=False, analyse=False).table
    with pytest.raises(FixedError, match="accumulator"):
        derive_formats(table, word=32, acc=32, rounding="floor", y_range=(-1, 1), r_range=(-1, 1), u_min=0, u_max=12)
    with pytest.raises(FixedError, match="16 or 32"):
        derive_formats(table, word=24, acc=64, rounding="floor", y_range=(-1, 1), r_range=(-1, 1), u_min=0, u_max=12)


@pytest.mark.parametrize("body,field", [
    ("word_length = 24", "codegen.fixed.word_length"),
    ('rounding = "up"', "codegen.fixed.rounding"),
    ("y_range = [0.1, 0.2]", "model.y0"),
    ("r_range = [0.2, 0.1]", "codegen.fixed.r_range"),
    ("colour = 1", "codegen.fixed.colour"),
])
def test_bad_fixed_settings_give_one_line_errors(tmp_path, body, field):
    text = CONFIG.read_text().replace('numeric_type = "float32"', 'numeric_type = "fixed"')
    assert 'numeric_type = "fixed"' in text
    path = tmp_path / "c.toml"
    path.write_text(text + f"\n[codegen.fixed]\n{body}\n")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "codegen", "build", "--config", str(path), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and field in proc.stderr, proc.stderr
    assert not out.exists()
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_config(path)


def test_derived_ranges_cover_the_scenarios():
    cfg = _cfg()
    y_range, r_range, how = signal_ranges(cfg)
    assert how.startswith("derived")
    for sc in default_scenarios(cfg, long_n=0, scale=0.2):
        assert r_range[0] <= float(np.min(sc.r)) and float(np.max(sc.r)) <= r_range[1], sc.name


def test_all_variants_include_fixed_point():
    assert typed_variants(_cfg(), True)[-1] == ("gain_scheduled", "clutch_gpc_fx", "fixed")


def _render(tmp_path: Path, cfg, methods=METHODS, unroll=None, edit=None) -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    for m in methods:
        for name, text in render_files(cfg, m, f"fx_{m[:3]}", numeric_type="fixed", unroll=unroll).items():
            if edit is not None:
                text = edit(name, text)
            (tmp_path / name).write_text(text)
    return tmp_path


@pytest.mark.parametrize("word,acc,rounding,unroll", [(32, 64, "nearest-even", None), (16, 32, "floor", False)])
def test_c_is_bit_exact_with_the_integer_twin(tmp_path, word, acc, rounding, unroll):
    cfg = _cfg(word, acc, rounding)
    c_dir = _render(tmp_path / "c", cfg, unroll=unroll)
    variants = detect_variants(c_dir, cfg)
    assert {v.numeric_type for v in variants} == {"fixed"}
    module = build_module(c_dir, prefixes=[v.prefix for v in variants])
    plant = make_plant(cfg)
    for v in variants:
        assert interface_problems(v, cfg) == []
        b = CBinding(module, v.prefix, "fixed")
        twin = make_twin(cfg, v.method, "fixed")
        for sc in default_scenarios(cfg, long_n=0, scale=0.25):
            run = run_sil(b, twin, plant, sc, u0=cfg.model.u0, y0=cfg.model.y0)
            assert run.bit_exact, (v.label, sc.name, run.mismatch and run.mismatch.message())
            if sc.name == "faults":
                assert run.status_seen & 8  # inputs outside the stated range were rejected


def _one_count_more(name: str, text: str) -> str:
    if not name.endswith("_tables.c"):
        return text
    lines = text.split("\n")
    i = next(i for i, ln in enumerate(lines) if ln.strip().endswith("/* T */"))  # row 0's T
    value = int(lines[i].strip().split(",")[0])
    lines[i] = lines[i].replace(str(value), str(value + 1), 1)
    return "\n".join(lines)


def _truncate(name: str, text: str) -> str:
    """The rescale's rounding increment dropped: truncation towards zero instead of nearest."""
    if name.endswith("_tables.c") or not name.endswith(".c"):
        return text
    assert "q += 1u;" in text
    return text.replace("q += 1u;", "q += 0u;", 1)


@pytest.mark.parametrize("fault", [_one_count_more, _truncate])
def test_a_one_count_fault_is_caught(tmp_path, fault):
    cfg = _cfg()
    c_dir = _render(tmp_path / "c", cfg, methods=("average",), edit=fault)
    module = build_module(c_dir, prefixes=["fx_ave"])
    b = CBinding(module, "fx_ave", "fixed")
    twin = make_twin(cfg, "average", "fixed")
    sc = default_scenarios(cfg, long_n=0, only=("prbs",), scale=0.3)[0]
    run = run_sil(b, twin, make_plant(cfg), sc, u0=cfg.model.u0, y0=cfg.model.y0)
    assert not run.bit_exact and run.mismatch is not None
    assert "u" in {f for f, _, _ in run.mismatch.outputs} or run.mismatch.state


def test_zero_steady_state_error_is_exact():
    cfg = _cfg()
    for method in METHODS:
        twin = make_twin(cfg, method, "fixed")
        fmt = twin.fmt
        for level in (fmt.y_min, -12345, 0, 987654, fmt.y_max):
            twin.reset(twin.u0, level)
            u = [twin.step(level, 0, True, level) for _ in range(60)]
            assert len(set(u)) == 1  # acc = T_q r - sum S_q y = 0 exactly: u never moves


def test_codegen_verify_passes_a_16_bit_build_with_full_structural_coverage(tmp_path):
    """word_length 16: the runner takes 16-bit counts for every vector, the directed ones included."""
    from verify.suite import VerifyOptions, verify_c_dir

    cfg = _cfg(16, 32)
    c_dir = tmp_path / "c"
    c_dir.mkdir()
    for name, text in render_files(cfg, numeric_type="fixed").items():
        (c_dir / name).write_text(text)
    rep = verify_c_dir(cfg, c_dir, VerifyOptions(arm="off", long_n=0, scale=0.2, only=("step_up", "faults"),
                                                 golden=False))
    (vr,) = rep.variants
    assert rep.ok, [s.mismatch for s in vr.scenarios]
    st = vr.structural
    assert st is not None, vr.structural_note
    assert st.line_pct == 100.0 and st.branch_pct == 100.0 and st.mcdc_pct == 100.0


def test_a_y_range_without_zero_is_bit_exact_in_the_buffered_receiver(tmp_path):
    cfg = _cfg()
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, y0=0.05),
                              fixed=dataclasses.replace(cfg.fixed, y_range=(0.01, 0.16), r_range=(0.01, 0.16)))
    c_dir = _render(tmp_path / "c", cfg, methods=("buffered",))
    b = CBinding(build_module(c_dir, prefixes=["fx_buf"]), "fx_buf", "fixed")
    twin = make_twin(cfg, "buffered", "fixed")
    assert twin.buffer.empty == twin.fmt.y_min and twin.fmt.y_min > 0
    for sc in default_scenarios(cfg, long_n=0, only=("loss_30", "faults"), scale=0.3):
        run = run_sil(b, twin, make_plant(cfg), sc, u0=cfg.model.u0, y0=cfg.model.y0)
        assert run.bit_exact, run.mismatch and run.mismatch.message()
        assert int(run.states["yb"].min()) >= twin.fmt.y_min


def test_design_json_and_build_carry_the_derivation(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(CONFIG.read_text().replace('numeric_type = "float32"', 'numeric_type = "fixed"')
                    .replace('identified_config = "dq250_identified.toml"', 'identified_config = "x.toml"'))
    import json

    out = tmp_path / "design.json"
    subprocess.run([sys.executable, "-m", "codegen", "design", "--config", str(path), "--out", str(out)],
                   check=True, capture_output=True, cwd=ROOT)
    fp = json.loads(out.read_text())["fixed_point"]
    cfg = load_config(path)
    fd = fixed_design(cfg, design_method(cfg, "gain_scheduled", check=False, analyse=False).table)
    fmt, qt, lines = fd.formats, fd.table, fd.derivation
    assert fp["derivation"] == list(lines) and fp["shift"] == fmt.shift
    assert [r["T"] for r in fp["counts"]["rows"]] == list(qt.T)
    proc = subprocess.run([sys.executable, "-m", "codegen", "build", "--config", str(path), "--out",
                           str(tmp_path / "c")], check=True, capture_output=True, text=True, cwd=ROOT)
    assert [ln for ln in proc.stdout.splitlines() if ln.startswith("fixed point clutch_gpc: ")] == \
        [f"fixed point clutch_gpc: {ln}" for ln in lines]
    assert all(ln in (tmp_path / "c" / "clutch_gpc.c").read_text() for ln in lines)
