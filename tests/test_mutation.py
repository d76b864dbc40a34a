"""The check can fail: faults injected into a copy of generated_c/ are reported by verify at the right sample.

Each expected sample index is computed without verify.sil.loop: the closed loop
of codegen.study.closedloop.run_closed_loop with the twin gives the trajectory
(identical to the C's up to the first difference), and a float32 replay
of the mutated arithmetic on the twin's history gives the first sample
whose output differs. The replay of the unmutated order is checked to
reproduce the twin bit for bit first, so the expectation is trustworthy.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from tools import need_tool

from codegen.study.closedloop import ArxPlant, run_closed_loop
from codegen.base.config import load_config
from codegen.law.gpc import GpcController
from codegen.design.rst_table import RstTable
from codegen.design.methods import design_method
from codegen.emit.context import c_real_literal
from verify.binding.cbuild import build_module
from verify.regression.golden import compare_golden, golden_path
from verify.sil.scenarios import default_scenarios
from verify.suite import VerifyOptions, verify_c_dir
from verify.binding.twin import CBinding, detect_variants

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
GENERATED = ROOT / "generated_c"
BUILD_ROOT = ROOT / "build" / "cffi"
F32 = np.float32


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG)


@pytest.fixture
def c_copy(tmp_path, cfg):
    need_tool()
    out = shutil.copytree(GENERATED, tmp_path / "generated_c")
    v = detect_variants(out, cfg)
    assert [(x.prefix, x.method, x.numeric_type) for x in v] == [("clutch_gpc", "gain_scheduled", "float32")], \
        "these tests mutate the committed default variant"
    return out


def _verify(cfg, c_dir, scenario):
    rep = verify_c_dir(cfg, c_dir, VerifyOptions(arm="off", long_n=0, only=(scenario,), regression=False, golden=False,
                                                 build_root=BUILD_ROOT))
    (s,) = rep.variants[0].scenarios
    return rep, s


# --- the independent expectation -------------------------------------------------------

class _Recorder(GpcController):
    """The twin, recording its history before each step and its status after."""

    def reset(self, u0=0.0, y0=0.0):
        super().reset(u0, y0)
        self.log = []

    def step(self, y, tau, new, r):
        before = (list(self.yh), list(self.duh), self.u_prev, self.r_prev)
        u = super().step(y, tau, new, r)
        self.log.append((before, self.row, self.yh[:], self.r_prev, u, self.status))
        return u


def _reference(cfg, sc):
    md = design_method(cfg, "gain_scheduled", check=False, analyse=False)
    g = cfg.gpc
    twin = _Recorder(md.table, u_min=cfg.actuator.u_min, u_max=cfg.actuator.u_max, scheduled=True,
                     window=g.schedule_window, tau_source=g.schedule_tau, dtype=F32)
    res = run_closed_loop(ArxPlant(cfg.model.A, cfg.model.B), twin, sc.net, sc.r, 0.0, 0.0)
    return md.table, twin.log, res


def _replay(log, coef, order, u_min, u_max):
    """First k whose float32 u, computed as ``order`` lists the terms, differs from the twin's (None: never).

    ``coef(row)`` gives (T, S, R[1..]) of a row as float32; ``order`` is a
    list of ("s", i) / ("r", i) terms after acc = T r.
    """
    u_min, u_max = F32(u_min), F32(u_max)
    for k, ((_yh, duh, u_prev, _), row, yh, r, u_twin, _st) in enumerate(log):
        T, S, R = coef(row)
        acc = T * r
        for kind, i in order:
            acc = acc - (S[i] * yh[i] if kind == "s" else R[i] * duh[i])
        u = u_prev + acc
        if u > u_max:
            u = u_max
        elif not u >= u_min:
            u = u_min
        if F32(u).view(np.uint32) != F32(u_twin).view(np.uint32):
            return k
    return None


def _coefs(table: RstTable, patch=None):
    rows = [(F32(t), [F32(v) for v in s], [F32(v) for v in r[1:]]) for t, s, r in zip(table.T, table.S, table.R)]
    if patch:
        patch(rows)
    return lambda row: rows[row]


def _order(table):
    return [("s", i) for i in range(table.n_y)] + [("r", i) for i in range(table.n_du)]


def test_the_replay_of_the_unmutated_order_reproduces_the_twin(cfg):
    sc = default_scenarios(cfg, only=("step_up",))[0]
    table, log, _ = _reference(cfg, sc)
    assert _replay(log, _coefs(table), _order(table), cfg.actuator.u_min, cfg.actuator.u_max) is None


# --- the mutations ----------------------------------------------------------------------

def _bump_literal(text: str, pattern: str, towards: float = np.inf) -> tuple[str, float, float]:
    m = re.search(pattern, text, re.S)
    assert m, pattern
    lit = m.group(1)
    old = F32(float.fromhex(lit.rstrip("f")))
    new = np.nextafter(old, F32(towards))
    new_lit = c_real_literal(float(new), "float32")
    assert new_lit != lit
    return text[:m.start(1)] + new_lit + text[m.end(1):], float(old), float(new)


def test_one_ulp_in_T_of_row_0_is_caught_at_the_first_setpoint_sample(cfg, c_copy):
    path = c_copy / "clutch_gpc_tables.c"
    sc = default_scenarios(cfg, only=("delays_zero",))[0]
    # Analytically: delays 0, so row 0 from k = 0; the plant is at rest until r steps at k0, where
    # y(k0) = 0 and the Δu history is 0, so u(k0) = fl(T·r) exactly: it differs iff the products
    # differ. One of the two neighbouring floats of T changes the product (the other may round away).
    k0 = int(np.argmax(sc.r != 0.0))
    r = F32(sc.r[k0])
    pat = r"/\* row 0: d = 0 \*/\s*(-?0x[0-9a-f.]+p[+-]\d+f), /\* T \*/"
    for towards in (np.inf, -np.inf):
        text, old, new = _bump_literal(path.read_text(), pat, towards)
        if F32(F32(old) * r) != F32(F32(new) * r):
            break
    else:
        pytest.fail("neither one-ulp neighbour of T changes fl(T r)")
    path.write_text(text)
    _, _, res = _reference(cfg, sc)
    assert res.y[k0] == 0.0 and not res.u[:k0].any() and set(res.d_hat[: k0 + 1]) == {0}
    rep, s = _verify(cfg, c_copy, "delays_zero")
    assert rep.exit_status == 1 and not s.bit_exact
    assert s.mismatch.sample == k0
    assert [f for f, _, _ in s.mismatch.outputs] == ["u"]
    assert {f for f, _, _ in s.mismatch.state} == {"u_prev", "duh"}


def test_one_ulp_in_S2_of_row_12_is_caught_where_the_replay_says(cfg, c_copy):
    path = c_copy / "clutch_gpc_tables.c"
    pat = r"/\* row 12: d = 12 \*/.*?/\* S \*/\s*-?0x[0-9a-f.]+p[+-]\d+f,\s*-?0x[0-9a-f.]+p[+-]\d+f,\s*(-?0x[0-9a-f.]+p[+-]\d+f)"
    text, old, new = _bump_literal(path.read_text(), pat)
    path.write_text(text)
    sc = default_scenarios(cfg, only=("delays_max",))[0]
    table, log, _ = _reference(cfg, sc)

    def patch(rows):
        assert rows[12][1][2] == F32(old)
        rows[12][1][2] = F32(new)

    expected = _replay(log, _coefs(table, patch), _order(table), cfg.actuator.u_min, cfg.actuator.u_max)
    assert expected is not None and expected > 100
    _, s = _verify(cfg, c_copy, "delays_max")
    assert s.mismatch is not None and s.mismatch.sample == expected


def _lines_of(text: str, what: str) -> list[int]:
    lines = text.split("\n")
    return [i for i, ln in enumerate(lines) if re.search(rf"clutch_gpc_mul\(coef->{what}\[\d+\]", ln)]


def test_a_swapped_loop_order_is_caught_where_the_replay_says(cfg, c_copy):
    path = c_copy / "clutch_gpc.c"
    lines = path.read_text().split("\n")
    s_lines = _lines_of("\n".join(lines), "s")
    assert len(s_lines) == 3
    i, j = s_lines[0], s_lines[1]
    lines[i], lines[j] = lines[j], lines[i]  # S[1] y(k-1) before S[0] y(k)
    path.write_text("\n".join(lines))
    sc = default_scenarios(cfg, only=("step_up",))[0]
    table, log, _ = _reference(cfg, sc)
    order = [("s", 1), ("s", 0), ("s", 2)] + [("r", i) for i in range(table.n_du)]
    expected = _replay(log, _coefs(table), order, cfg.actuator.u_min, cfg.actuator.u_max)
    assert expected is not None
    rep, s = _verify(cfg, c_copy, "step_up")
    assert rep.exit_status == 1 and s.mismatch.sample == expected


def test_a_reversed_increment_loop_is_caught_where_the_replay_says(cfg, c_copy):
    path = c_copy / "clutch_gpc.c"
    lines = path.read_text().split("\n")
    r_lines = _lines_of("\n".join(lines), "r")
    # The R terms: R[1] for every row, then R[i + 1] under its guard (n_r > i), one line or one
    # three-line block each; the blocks in reverse order multiply each row's terms from the last.
    assert len(r_lines) == 13
    units = [[r_lines[0]]] + [[i - 1, i, i + 1] for i in r_lines[1:]]
    assert all(lines[u[0]].strip().startswith("if (n_r >") for u in units[1:])
    first, last = units[0][0], units[-1][-1]
    assert [i for u in units for i in u] == list(range(first, last + 1))
    lines[first: last + 1] = [lines[i] for u in reversed(units) for i in u]
    path.write_text("\n".join(lines))
    sc = default_scenarios(cfg, only=("prbs",))[0]
    table, log, _ = _reference(cfg, sc)
    order = [("s", i) for i in range(table.n_y)] + [("r", i) for i in reversed(range(table.n_du))]
    expected = _replay(log, _coefs(table), order, cfg.actuator.u_min, cfg.actuator.u_max)
    assert expected is not None
    _, s = _verify(cfg, c_copy, "prbs")
    assert s.mismatch is not None and s.mismatch.sample == expected


def test_a_commuted_product_is_not_a_fault(cfg, c_copy):
    """IEEE multiplication is commutative bit for bit: swapping a product's operands changes nothing."""
    path = c_copy / "clutch_gpc.c"
    text = path.read_text()
    new = text.replace("clutch_gpc_mul(coef->s[0], inst->yh[0])", "clutch_gpc_mul(inst->yh[0], coef->s[0])")
    assert new != text
    path.write_text(new)
    rep, s = _verify(cfg, c_copy, "step_up")
    assert rep.exit_status == 0 and s.bit_exact


_UPPER = re.compile(r"    if \(u > clutch_gpc_tables\.u_max\) \{\n.*?\n    \} else if \(", re.S)


def test_a_removed_upper_saturation_is_caught_at_the_first_clamp(cfg, c_copy):
    path = c_copy / "clutch_gpc.c"
    text, n = _UPPER.subn("    if (", path.read_text())
    assert n == 1
    path.write_text(text)
    sc = default_scenarios(cfg, only=("saturation",))[0]
    _, log, res = _reference(cfg, sc)
    u_max = cfg.actuator.u_max
    # The first sample at which the twin clamps to u_max (status SATURATED with u = u_max).
    expected = next(k for k, e in enumerate(log) if e[5] & 1 and e[4] == u_max)
    assert res.u[expected] == u_max and (res.u[:expected] < u_max).all()
    rep, s = _verify(cfg, c_copy, "saturation")
    assert rep.exit_status == 1 and s.mismatch.sample == expected
    assert {f for f, _, _ in s.mismatch.outputs} == {"u", "status"}


def test_a_removed_lower_saturation_is_caught_at_the_first_clamp(cfg, c_copy):
    path = c_copy / "clutch_gpc.c"
    text = path.read_text()
    pat = re.compile(r" else if \(!\(clutch_gpc_is_finite\(u\) && \(u >= clutch_gpc_tables\.u_min\)\)\) \{\n.*?\n    \}",
                     re.S)
    text, n = pat.subn("", text)
    assert n == 1
    path.write_text(text)
    sc = default_scenarios(cfg, only=("saturation",))[0]
    _, log, _ = _reference(cfg, sc)
    u_min = cfg.actuator.u_min
    expected = next(k for k, e in enumerate(log) if e[5] & 1 and e[4] == u_min)
    _, s = _verify(cfg, c_copy, "saturation")
    assert s.mismatch is not None and s.mismatch.sample == expected


def test_the_golden_vectors_catch_a_changed_step(cfg, c_copy):
    path = c_copy / "clutch_gpc.c"
    lines = path.read_text().split("\n")
    s_lines = _lines_of("\n".join(lines), "s")
    lines[s_lines[0]], lines[s_lines[1]] = lines[s_lines[1]], lines[s_lines[0]]
    path.write_text("\n".join(lines))
    v = detect_variants(c_copy, cfg)[0]
    b = CBinding(build_module(c_copy, build_root=BUILD_ROOT), v.prefix, v.numeric_type)
    res = compare_golden(b, v, golden_path(cfg.source, v.prefix))
    assert not res.ok and res.differing > 0 and res.first.startswith("step_up sample ")
