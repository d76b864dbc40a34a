"""Tests for verify.coverage.tables: rows and coefficients observed by the vectors, and the faults that coverage now catches."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from tools import need_tool

from codegen.emit.build import render_files
from codegen.base.config import load_config
from codegen.design.methods import design_method
from codegen.emit.context import c_real_literal
from verify.coverage.tables import Recorded, table_coverage
from verify.suite import VerifyOptions, verify_c_dir

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "dq250.toml"
BUILD_ROOT = ROOT / "build" / "cffi"
CFG = load_config(PAPER)
TABLE = design_method(CFG, "gain_scheduled", check=False, analyse=False).table


def _c_dir(tmp_path: Path) -> Path:
    d = tmp_path / "c"
    d.mkdir()
    for name, text in render_files(CFG, analyse=False).items():
        (d / name).write_text(text)
    return d


def _verify(d: Path, **kw):
    kw = {"arm": "off", "long_n": 0, "build_root": BUILD_ROOT, "golden": False, "regression": False, **kw}
    return verify_c_dir(CFG, d, VerifyOptions(**kw))


def _literal(value: float) -> str:
    return c_real_literal(float(np.float32(value)), "float32")


def _replace_in_row(d: Path, row: int, old: float, new: float) -> None:
    """Replace the literal ``old`` by ``new`` inside row ``row`` of the gain table."""
    path = d / "clutch_gpc_tables.c"
    text = path.read_text()
    start = text.index(f"/* row {row}: d = {TABLE.d[row]} */")
    end = text.find("/* row ", start + 1)
    end = len(text) if end < 0 else end
    block = text[start:end]
    lit = _literal(old)
    assert block.count(lit) >= 1, (row, lit)
    path.write_text(text[:start] + block.replace(lit, _literal(new), 1) + text[end:])


def test_the_closed_loops_alone_leave_rows_and_coefficients_unobserved_and_say_which():
    """The measurement itself: without the directed vectors the report names what is missing."""
    need_tool("cc")
    from verify.binding.cbuild import build_module
    from verify.sil.scenarios import default_scenarios
    from verify.sil.loop import make_plant, run_sil
    from verify.binding.twin import CBinding, make_twin

    b = CBinding(build_module(ROOT / "generated_c", build_root=BUILD_ROOT), "clutch_gpc", "float32")
    twin = make_twin(CFG, "gain_scheduled", "float32")
    runs = []
    for sc in default_scenarios(CFG, long_n=0, only=("step_up", "delays_zero")):
        run = run_sil(b, twin, make_plant(CFG), sc, u0=0.0, y0=0.0)
        runs.append(Recorded(sc.name, run.outputs, run.states, run.init_state))
    cov = table_coverage(TABLE, "float32", CFG.actuator.u_min, CFG.actuator.u_max, runs)
    assert not cov.complete and cov.rows_pct < 100.0 and cov.coefficients_pct < 100.0
    assert all(re.fullmatch(r"row \d+ \(d = \d+\)", u) for u in cov.unselected)
    assert all(re.fullmatch(r"row \d+ \(d = \d+\) (T|S\[\d+\]|R\[\d+\])", u) for u in cov.unobserved)
    # Observability is exact: a coefficient of a row never selected cannot be observed.
    for u in cov.unselected:
        assert any(o.startswith(u) for o in cov.unobserved)


def test_default_verify_reports_full_coverage(tmp_path):
    need_tool("cc")
    rep = _verify(_c_dir(tmp_path))
    (vr,) = rep.variants
    assert vr.coverage.complete and not vr.paths_missed and rep.ok
    assert vr.coverage.rows_pct == 100.0 and vr.coverage.coefficients_pct == 100.0
    assert len(vr.coverage.rows_selected) == len(TABLE.d)


@pytest.mark.parametrize("row", [10, 11])
def test_a_calibration_error_in_a_row_the_closed_loops_never_select_is_caught(tmp_path, row):
    """0.1 % on S[0] of rows 10 and 11 passed before the directed vectors."""
    need_tool("cc")
    d = _c_dir(tmp_path)
    s0 = TABLE.S[row][0]
    _replace_in_row(d, row, s0, s0 * 1.001)
    rep = _verify(d)
    (vr,) = rep.variants
    assert not rep.ok
    bad = [m for _, _, m in vr.directed if m is not None]
    assert bad and all(s.bit_exact for s in vr.scenarios)


def test_one_ulp_changes_of_nonzero_coefficients_are_all_caught(tmp_path):
    """A sample of 12 nonzero coefficients over all rows and families, each nudged by one float32 ulp."""
    need_tool("cc")
    rng = np.random.default_rng(8)
    coefs = [(r, fam, i, v) for r in range(len(TABLE.d))
             for fam, vals in (("T", [TABLE.T[r]]), ("S", TABLE.S[r]), ("R", TABLE.R[r][1:]))
             for i, v in enumerate(vals) if np.float32(v) != 0]
    pick = [coefs[i] for i in rng.choice(len(coefs), 12, replace=False)]
    for r, fam, i, v in pick:
        d = tmp_path / f"{r}_{fam}_{i}"
        d.mkdir()
        for name, text in render_files(CFG, analyse=False).items():
            (d / name).write_text(text)
        f = np.float32(v)
        nudged = np.nextafter(f, np.float32(np.inf) if f > 0 else np.float32(-np.inf))
        _replace_in_row(d, r, float(f), float(nudged))
        rep = _verify(d, only=("step_up", "delays_max"))
        assert not rep.ok, (r, fam, i)
        (vr,) = rep.variants
        caught = [s for s in vr.scenarios if not s.bit_exact] or [m for _, _, m in vr.directed if m is not None]
        assert caught, (r, fam, i)
