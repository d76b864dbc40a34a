"""Tests for codegen.design.methods: the average-delay, identification (B̃) and gain-scheduling designs."""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen.base.config import load_config
from codegen.design.methods import (
    PAPER_METHODS,
    average_delay,
    b_tilde,
    design_method,
    design_methods,
)
from codegen.design.gpc import design_delay

CFG = load_config(Path(__file__).resolve().parents[1] / "configs/dq250.toml")
A, B = CFG.model.A, CFG.model.B
FIELDS = ("d", "hi", "hp", "hc", "lam", "alpha", "gamma", "F", "H", "G", "R", "S", "T")


def same_design(a, b) -> bool:
    """Bit-for-bit equality of the gains (floats compared as bit patterns)."""
    for f in FIELDS:
        x, y = np.asarray(getattr(a, f), dtype=float), np.asarray(getattr(b, f), dtype=float)
        if x.shape != y.shape or not np.array_equal(x.view(np.uint64), y.view(np.uint64)):
            return False
    return True


def single(cfg, B_, d, lam):
    g = cfg.gpc
    return design_delay(A, B_, d, g.hc, g.hi_after_delay, g.hp_after_delay, lam, g.reference_alpha,
                        cfg.T, check=False, analyse=False)


# --- B̃ ---------------------------------------------------------------------------

def test_b_tilde_of_the_paper_has_14_equal_coefficients_summing_to_b1():
    bt = b_tilde(B, 0, 12)
    assert len(bt) == 14  # n_B + d_M - d_m + 1 with n_B = 1 (degree of b0 + b1 q^-1)
    assert len(set(bt)) == 1
    assert bt[0] == sum(B) / 14
    assert math.fsum(bt) == pytest.approx(sum(B), rel=4 * np.finfo(float).eps)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False).filter(lambda v: abs(v) > 1e-6), min_size=1, max_size=5),
       st.integers(0, 20), st.integers(0, 30))
def test_b_tilde_keeps_the_steady_state_gain(Bs, d_min, span):
    d_max = d_min + span
    bt = b_tilde(Bs, d_min, d_max)
    assert len(bt) == (len(Bs) - 1) + d_max - d_min + 1
    assert len(set(bt)) == 1
    # B̃(1) = B(1) up to the one rounding of B(1)/(n_B̃ + 1): n equal values
    # of s/n (each within half an ulp) sum, exactly, to within n/2 ulps of
    # s/n of s, i.e. about eps·|s|.
    s = sum(Bs)
    assert abs(math.fsum(bt) - s) <= 2 * np.finfo(float).eps * abs(s)


# --- average delay ------------------------------------------------------------------

@pytest.mark.parametrize("lo, hi, d", [(0, 12, 6), (0, 11, 6), (1, 4, 3), (3, 3, 3), (0, 1, 1), (2, 7, 5)])
def test_average_delay_rounds_halves_up(lo, hi, d):
    assert average_delay(lo, hi) == d


@given(st.integers(0, 10_000), st.integers(0, 10_000))
def test_average_delay_is_the_rounded_mean(lo, span):
    hi = lo + span
    assert average_delay(lo, hi) == math.floor(Fraction(lo + hi, 2) + Fraction(1, 2))


# --- the three methods ---------------------------------------------------------------

def test_gain_scheduling_rows_equal_the_single_delay_designs():
    md = design_method(CFG, "gain_scheduled", check=False, analyse=False)
    assert md.scheduled and md.B == B
    assert [r.d for r in md.rows] == list(range(CFG.gpc.d_min, CFG.gpc.d_max + 1))
    for row in md.rows:
        assert same_design(row, single(CFG, B, row.d, CFG.gpc.lam)), f"row d = {row.d}"


def test_average_method_is_one_design_at_the_mean_delay():
    md = design_method(CFG, "average", check=False, analyse=False)
    assert not md.scheduled and len(md.rows) == 1 and md.rows[0].d == 6
    assert same_design(md.rows[0], single(CFG, B, 6, CFG.gpc.lam))


def test_identification_method_designs_b_tilde_at_the_minimum_delay():
    md = design_method(CFG, "identification", check=False, analyse=False)
    assert md.B == b_tilde(B, 0, 12) and md.rows[0].d == 0
    assert same_design(md.rows[0], single(CFG, md.B, 0, CFG.gpc.lam))
    # R acts on Δu(k) … Δu(k - d - n_B̃): one longer than B̃ at d = 0.
    assert len(md.rows[0].R) == 14 + 0


def test_lambda_per_method_overrides_the_common_one():
    gpc = dataclasses.replace(CFG.gpc, lambda_identification=1e-7, lambda_scheduled=3e-4)
    cfg = dataclasses.replace(CFG, gpc=gpc)
    mds = design_methods(cfg, check=False, analyse=False)
    assert tuple(mds) == PAPER_METHODS
    assert mds["average"].lam == CFG.gpc.lam
    assert mds["identification"].lam == 1e-7 and mds["identification"].rows[0].lam == 1e-7
    assert mds["gain_scheduled"].lam == 3e-4
    assert all(r.lam == 3e-4 for r in mds["gain_scheduled"].rows)
    assert same_design(mds["gain_scheduled"].rows[4], single(cfg, B, 4, 3e-4))


def test_table_pads_the_shorter_rows_with_zeros():
    table = design_method(CFG, "gain_scheduled", check=False, analyse=False).table
    assert table.d == tuple(range(13))
    assert table.n_du == 13 and table.n_y == 3
    for d, R in zip(table.d, table.R):
        assert R[0] == 1.0
        assert all(v == 0.0 for v in R[d + 2:])  # a row for d has d + n_B + 1 = d + 2 terms


def test_every_method_designs_with_the_configured_t_filter():
    t = (1.0, -0.8)
    cfg = dataclasses.replace(CFG, gpc=dataclasses.replace(CFG.gpc, t_filter=t))
    for name, md in design_methods(cfg, check=False, analyse=False).items():
        for row in md.rows:
            g = cfg.gpc
            ref = design_delay(A, md.B, row.d, g.hc, g.hi_after_delay, g.hp_after_delay, md.lam,
                               g.reference_alpha, cfg.T, check=False, analyse=False, t_filter=t)
            assert row.t_filter == t and same_design(row, ref), f"{name}, d = {row.d}"
            assert not same_design(row, single(cfg, md.B, row.d, md.lam))  # T = 1 differs


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="unknown method 'smith'"):
        design_method(CFG, "smith")
