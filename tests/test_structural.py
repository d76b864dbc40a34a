"""Tests for verify.coverage.structural: statement, branch and MC/DC coverage of the generated C over the vectors run."""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest
from tools import need_tool

from codegen.emit.build import render_files
from codegen.base.config import load_config
from verify.targets.arm import ToolNotFoundError
from verify.coverage.structural import from_sequence, structural_coverage
from verify.coverage.tables import tau_pattern
from verify.coverage.structural_report import NOT_EXERCISED

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
PREFIX = "clutch_gpc"
N = 3000


def _need_all():
    for tool in ("gcc", "gcov", "clang-19", "llvm-profdata-19", "llvm-cov-19"):
        need_tool(tool)
    if importlib.util.find_spec("gcovr") is None:
        if os.environ.get("CI") == "true":
            pytest.fail("gcovr is required under CI=true but is not installed")
        pytest.skip("gcovr is not installed")


@pytest.fixture(scope="module")
def c_dir(tmp_path_factory) -> Path:
    _need_all()
    out = tmp_path_factory.mktemp("c")
    files = render_files(load_config(CONFIG), "gain_scheduled", numeric_type="float32", analyse=False)
    for name, text in files.items():
        (out / name).write_text(text)
    return out


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("structural")


def _line_of(c_dir: Path, text: str) -> int:
    """The 1-based line of the only line of <prefix>.c that holds ``text``."""
    hits = [i for i, s in enumerate((c_dir / f"{PREFIX}.c").read_text().splitlines(), start=1) if text in s]
    assert len(hits) == 1, (text, hits)
    return hits[0]


def _vector(name: str, seed: int, n: int = N, *, u0: float = 0.0, small: bool = False, y_bad=("nan", "+inf", "-inf"),
            r_bad=("nan", "+inf", "-inf"), huge: bool = True):
    """Random inputs as tests/test_cbuild.py's ``_inputs``: saturation both ways, NaN/±inf, τ beyond the table,
    missing frames (the first sample's frame missing too: `seen || new` false), huge finite values.

    ``small``: only inputs of 1e-5 around 0 (from u0 mid-range nothing saturates); ``y_bad``/``r_bad``:
    the non-finite kinds put into y / r.
    """
    rng = np.random.default_rng(seed)
    if small:
        y, r = rng.normal(0.0, 1e-5, n), rng.normal(0.0, 1e-5, n)
    else:
        y = rng.normal(0.0, 0.01, n)
        r = rng.uniform(0.0, 0.02, n)
        r[rng.random(n) < 0.05] = 1.0     # drives u to u_max
        r[rng.random(n) < 0.05] = -1.0    # and to u_min
    values = {"nan": np.nan, "+inf": np.inf, "-inf": -np.inf}
    for arr, kinds in ((y, y_bad), (r, r_bad)):
        for kind in kinds:
            arr[rng.integers(1, n, 4)] = values[kind]
    if huge and not small:
        big = float(np.finfo(np.float32).max)
        for arr in (y, r):
            arr[rng.integers(1, n, 2)] = big
            arr[rng.integers(1, n, 2)] = -big
        k = int(rng.integers(1, n - 2))
        y[k:k + 2] = big                  # S0·y − S1·y = inf − inf: a NaN sum, saturated to u_min
    tau = rng.integers(0, 16, n)
    tau[rng.random(n) < 0.01] = 65535     # beyond the table: the clamp
    new = rng.random(n) < 0.7
    # Every row of the table in turn (each has its own R terms): 20 frames whose window estimate is d.
    for d in range(13):
        k = 1 + 20 * d
        tau[k:k + 20] = tau_pattern(d, 10) * 2
        new[k:k + 20] = True
    new[0] = False                        # no frame yet: the empty window and `seen` false
    return (name, u0, 0.0, y, tau, new, r)


def _resets():
    """Resets reset must not take as given (NaN u0, inf y0, u0 above / below the 0..12 V limits), 3 quiet samples each:
    its fallback and clamps, without a saturation."""
    z, one = np.zeros(3), np.ones(3, dtype=int)
    return [(name, u0, y0, z, one, one.astype(bool), z)
            for name, u0, y0 in (("reset_nan", np.nan, 0.0), ("reset_inf", 0.0, np.inf), ("reset_high", 20.0, 0.0),
                                 ("reset_low", -1.0, 0.0))]


def test_full_vectors_cover_every_statement_branch_and_condition(c_dir, work):
    vectors = [_vector(f"status_{s}", s) for s in range(3)] + _resets()
    rep = structural_coverage(c_dir, PREFIX, "float32", vectors, work_dir=work)
    print("\n" + rep.format())
    print(f"one structural_coverage call: {rep.seconds:.2f} s")
    assert rep.vectors == 7 and rep.samples == 3 * N + 12
    assert rep.line_pct == 100.0 and rep.uncovered_lines == ()
    assert rep.lines_total > 100
    # Not required by the brief, but what these seeded vectors give on the default config:
    assert rep.branch_pct == 100.0 and rep.uncovered_branches == ()
    assert rep.mcdc_decisions == 5 and rep.mcdc_pct == 100.0
    assert rep.outputs_agree
    assert set(rep.tools) == {"gcc", "gcov", "gcovr", "clang", "llvm-profdata", "llvm-cov"}
    assert "| statements (lines) |" in rep.format()
    json.dumps(rep.as_dict())
    # The counters went to each measurement's own folder, which is gone: nothing stale is left to add up.
    assert not list(work.rglob("*.gcda")) and not list(work.rglob("*.profraw"))


def test_vector_that_never_saturates_leaves_the_saturation_uncovered(c_dir, work):
    # Everything but saturation: missing frames, NaN/±inf (rejected), τ beyond the table; u from 6 V of 0..12 V
    # moves by ~1e-3 V. Measured after the full vectors in the same work folder: nothing carries over.
    rep = structural_coverage(c_dir, PREFIX, "float32", [_vector("small", 7, u0=6.0, small=True), *_resets()],
                              work_dir=work)
    print("\n" + rep.format())
    f = f"{PREFIX}.c"
    hi = _line_of(c_dir, f"u = {PREFIX}_tables.u_max;")
    lo = _line_of(c_dir, f"u = {PREFIX}_tables.u_min;")
    if_hi = _line_of(c_dir, f"if (u > {PREFIX}_tables.u_max)")
    if_lo = _line_of(c_dir, f"else if (!({PREFIX}_is_finite(u) && (u >= {PREFIX}_tables.u_min)))")
    # The clamps and their status lines, and nothing else.
    assert {u.where for u in rep.uncovered_lines} == {f"{f}:{hi}", f"{f}:{hi + 1}", f"{f}:{lo}", f"{f}:{lo + 1}"}
    # The lower clamp's decision, !(is_finite(u) && u >= u_min): neither condition ever false.
    assert {(u.where, u.branch) for u in rep.uncovered_branches} == {(f"{f}:{if_hi}", 0), (f"{f}:{if_lo}", 2),
                                                                      (f"{f}:{if_lo}", 3)}
    assert rep.line_pct < 100.0 and rep.branch_pct < 100.0
    d = next(d for d in rep.decisions if d.line == if_lo)
    assert [c.text for c in d.conditions] == [f"{PREFIX}_is_finite(u)", f"(u >= {PREFIX}_tables.u_min)"]
    assert {c.where for c in rep.uncovered_conditions} == {c.where for c in d.conditions}
    text = rep.format()
    assert f"- {f}:{hi} `u = {PREFIX}_tables.u_max;`" in text
    assert f"- {f}:{if_lo} branch 2" in text


def _mcdc(rep, line: int, index: int):
    d = next(d for d in rep.decisions if d.line == line)
    return d, d.conditions[index - 1]


def test_mcdc_of_the_nonfinite_decision_with_and_without_nan_in_r(c_dir, work):
    step = _line_of(c_dir, f"if (!({PREFIX}_is_finite(y) && {PREFIX}_is_finite(r)))")
    fin = _line_of(c_dir, "return (v == v) && (v >= -")

    # Non-finite y only (NaN and ±inf), r always finite: `is_finite(r)` is never the one that decides.
    no_r = structural_coverage(c_dir, PREFIX, "float32", [_vector("y_only", 3, r_bad=(), huge=False), *_resets()],
                               work_dir=work)
    d, c1 = _mcdc(no_r, step, 1)
    _, c2 = _mcdc(no_r, step, 2)
    print("\nwithout non-finite r:", d.text, d.vectors, [(c.text, c.shown, c.pair) for c in d.conditions])
    assert d.text == f"{PREFIX}_is_finite(y) && {PREFIX}_is_finite(r)"
    assert (c1.text, c2.text) == (f"{PREFIX}_is_finite(y)", f"{PREFIX}_is_finite(r)")
    assert c1.shown and c1.pair is not None
    assert not c2.shown and c2.pair is None
    assert set(d.vectors) == {"F - = F", "T T = T"}
    # ... and, without a NaN or -inf sum, nor is `is_finite(u)` of the saturation.
    sat = next(d for d in no_r.decisions if d.text.startswith(f"{PREFIX}_is_finite(u)"))
    assert [c.where for c in no_r.uncovered_conditions] == [c2.where, sat.conditions[0].where]
    assert c2.where == f"{PREFIX}.c:{step}:{c2.column}"
    assert no_r.mcdc_shown == no_r.mcdc_conditions - 2
    # The caller classifies it: feasible (a NaN in r with a finite y shows it), so not exercised.
    marked = no_r.with_reasons({c2.where: NOT_EXERCISED})
    assert marked.condition(c2.where).reason == NOT_EXERCISED
    assert f"{c2.where} C2 `{PREFIX}_is_finite(r)`" in marked.format() and NOT_EXERCISED in marked.format()

    # NaN in r as well (with a finite y): T F = F pairs with T T = T, and C2 is shown.
    with_r = structural_coverage(c_dir, PREFIX, "float32", [_vector("y_and_r", 3, r_bad=("nan",), huge=False)],
                                 work_dir=work)
    d, c1 = _mcdc(with_r, step, 1)
    _, c2 = _mcdc(with_r, step, 2)
    print("with NaN in r:", d.vectors, [(c.text, c.shown, c.pair) for c in d.conditions])
    assert c1.shown and c2.shown
    assert "T F = F" in d.vectors
    assert d.vectors[c2.pair[0] - 1] == "T F = F" and d.vectors[c2.pair[1] - 1] == "T T = T"

    # Inside is_finite: NaN fails the first test, v == v, so the range tests are shown only by -inf and +inf.
    nan_only = structural_coverage(c_dir, PREFIX, "float32",
                                   [_vector("nan_only", 3, y_bad=("nan",), r_bad=("nan",), huge=False)],
                                   work_dir=work)
    d, c1 = _mcdc(nan_only, fin, 1)
    _, c2 = _mcdc(nan_only, fin, 2)
    _, c3 = _mcdc(nan_only, fin, 3)
    print("NaN only, is_finite:", d.text, d.vectors, [(c.text, c.shown) for c in d.conditions])
    assert c1.shown and c1.text == "(v == v)" and not c2.shown and not c3.shown
    assert c3.text == f"(v <= {PREFIX}_real_max)"
    assert with_r.condition(c2.where).shown and with_r.condition(c3.where).shown  # -inf and +inf are among those


def test_suite_sequences_convert_and_missing_tools_raise(c_dir, work):
    seq = [(0.0, 3, True, 0.0)] * 5
    v = from_sequence("flat", 0.0, 0.0, seq)
    assert v[0] == "flat" and len(v) == 7 and list(v[4]) == [3] * 5
    with pytest.raises(ToolNotFoundError, match="clang-no-such-99"):
        structural_coverage(c_dir, PREFIX, "float32", [v], work_dir=work, clang="clang-no-such-99")
    with pytest.raises(ToolNotFoundError, match="gcc-no-such-99"):
        structural_coverage(c_dir, PREFIX, "float32", [v], work_dir=work, gcc="gcc-no-such-99")
    with pytest.raises(ValueError, match="declares float32"):
        structural_coverage(c_dir, PREFIX, "float64", [v], work_dir=work)
    # Statements and branches alone need no LLVM tool.
    rep = structural_coverage(c_dir, PREFIX, None, [v], work_dir=work, mcdc=False, clang="clang-no-such-99")
    assert rep.decisions is None and rep.mcdc_pct is None and "MC/DC | not measured" in rep.format()
    assert 0 < rep.lines_covered < rep.lines_total
    assert rep.no_code == (f"{PREFIX}_tables.c",)


def test_same_sources_in_another_folder_are_measured_there(c_dir, work, tmp_path):
    # The instrumented objects record the sources' absolute paths, so the build cache is keyed by the folder
    # too: identical files elsewhere get their own build, not counters that gcovr would filter away.
    other = tmp_path / "copy"
    other.mkdir()
    for p in c_dir.iterdir():
        (other / p.name).write_bytes(p.read_bytes())
    v = [_vector("status_0", 0, 1000)]
    a = structural_coverage(c_dir, PREFIX, "float32", v, work_dir=work)
    b = structural_coverage(other, PREFIX, "float32", v, work_dir=work)
    assert a.lines_total == b.lines_total > 100 and a.mcdc_conditions == b.mcdc_conditions == 11
    assert (a.lines_covered, a.branches_covered, a.mcdc_shown) == (b.lines_covered, b.branches_covered, b.mcdc_shown)
