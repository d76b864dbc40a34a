"""Tests for verify.regression.bounds: the matrix-form design GPC, and the derived bounds (hold, and are not vacuous)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st
from tools import need_tool

from codegen.base.config import load_config
from codegen.law.gpc import GpcController
from codegen.design.methods import MethodDesign, design_method
from codegen.design.gpc import characteristic_polynomial, closed_loop_arx
from verify.regression import bounds as rg
from verify.regression import closed_loop as crg
from verify.regression import design_law as dl
from verify.sil.scenarios import default_scenarios
from verify.sil.loop import make_plant, run_loop

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "dq250.toml"
REAL = {"float32": np.float32, "float64": np.float64}


@pytest.fixture(scope="module")
def cfg():
    return load_config(PAPER)


@pytest.fixture(scope="module")
def gs(cfg):
    return design_method(cfg, "gain_scheduled", check=False, analyse=False)


def test_gamma_n():
    assert dl.gamma_n(1, 2.0 ** -53) == pytest.approx(2.0 ** -53)
    assert dl.gamma_n(17, 2.0 ** -24) > 17 * 2.0 ** -24


@pytest.mark.parametrize("d", [0, 5, 12])
def test_the_matrix_form_equals_the_rst_law_on_the_design_model(cfg, gs, d):
    """Two independent forms of the same law: DesignGpc (γ, F, H) and closed_loop_arx (R, S, T)."""
    row = gs.rows[d]
    n = 400
    r = np.where(np.arange(n) >= 20, 0.01, 0.0)
    y_ref, u_ref = closed_loop_arx(cfg.model.A, cfg.model.B, d, row, r, n, u0=0.0, y0=0.0)
    c = dl.DesignGpc([row], u_min=-1e9, u_max=1e9, scheduled=False, window=1, tau_source="message",
                     d_min=d, d_max=d)
    c.reset(0.0, 0.0)
    A, B = cfg.model.A, cfg.model.B
    y, u = np.zeros(n), np.zeros(n)
    for k in range(n):
        yk = 0.0
        for i in range(1, len(A)):
            yk -= A[i] * (y[k - i] if k - i >= 0 else 0.0)
        for s in range(len(B)):
            j = k - 1 - d - s
            yk += B[s] * (u[j] if j >= 0 else 0.0)
        y[k] = yk
        u[k] = c.step(yk, 0, True, r[k])[0]
    scale = np.max(np.abs(u_ref))
    assert np.max(np.abs(u - u_ref)) <= 1e-12 * scale
    assert np.max(np.abs(y - y_ref)) <= 1e-12 * np.max(np.abs(y_ref))


def _one_step_states(md1: MethodDesign, nt: str, rng, scale_y: float, scale_du: float):
    """A twin of one row stepped once from a random history: (states, init_state) as per_step reads them."""
    real = REAL[nt]
    table = md1.table
    twin = GpcController(table, u_min=0.0, u_max=12.0, scheduled=False, dtype=real)
    twin.reset(0.0, 0.0)
    c = twin.cast
    twin.yh = [c(v) for v in rng.normal(0.0, scale_y, table.n_y)]
    twin.duh = [c(v) for v in rng.normal(0.0, scale_du, table.n_du)]
    twin.u_prev = c(rng.uniform(0.0, 12.0))
    duh0, up0 = list(twin.duh), twin.u_prev
    y, r = c(rng.normal(0.0, scale_y)), c(rng.normal(0.0, scale_y))
    twin.step(y, 0, True, r)
    dt = np.dtype([("yh", real, (table.n_y,)), ("duh", real, (table.n_du,)), ("u_prev", real), ("r_prev", real),
                   ("row", np.uint32)])
    states = np.array([(twin.yh, twin.duh, twin.u_prev, twin.r_prev, 0)], dtype=dt)
    init = np.array([(twin.yh, duh0, up0, 0.0, 0)], dtype=dt)
    return states, init


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), d=st.integers(0, 12), nt=st.sampled_from(["float32", "float64"]),
       sy=st.sampled_from([1e-6, 1e-3, 1e-2, 1.0]), sdu=st.sampled_from([1e-6, 1e-3, 1e-1, 3.0]))
def test_the_per_step_bound_holds_for_any_history(gs, seed, d, nt, sy, sdu):
    """The twin (the C's arithmetic, bit for bit) never leaves the derived bound around the matrix form."""
    md1 = MethodDesign("average", gs.B, gs.lam, (gs.rows[d],))
    tab = dl.RowTables.of(md1)
    states, init = _one_step_states(md1, nt, np.random.default_rng(seed), sy, sdu)
    res = rg.per_step(tab, nt, states, init, 0.0, 12.0)
    assert res.violations == 0, res


def _design_run(cfg, md, sc):
    c = dl.design_controller(cfg, md.method, md)
    return run_loop(c, make_plant(cfg), sc, u0=0.0, y0=0.0)


def test_the_bounds_catch_a_design_that_is_off_by_a_little(cfg, gs):
    """A design with λ 1 % off passes no per-step bound and no closed-loop bound of the unperturbed one."""
    other = design_method(dataclasses.replace(cfg, gpc=dataclasses.replace(cfg.gpc, lam=1.01e-4)),
                          "gain_scheduled", check=False, analyse=False)
    tab = dl.RowTables.of(gs)
    sc = default_scenarios(cfg, only=("delays_zero",))[0]
    good, bad = _design_run(cfg, gs, sc), _design_run(cfg, other, sc)
    a = {"name": "design", "run": good, "eps": crg.eps_of_design_run(tab, good.states, good.rows)}
    b = {"name": "perturbed", "run": bad, "eps": crg.eps_of_design_run(tab, bad.states, bad.rows)}
    cl = crg.closed_loop(cfg, gs, tab, sc, "arx", a, b)
    assert cl.bound_du is not None and not cl.ok and cl.worst_du > 100 * cl.bound_du
    same = crg.closed_loop(cfg, gs, tab, sc, "arx", a, a)
    assert same.ok and same.worst_du == 0.0


def test_the_closed_loop_bound_needs_a_time_invariant_loop(cfg, gs):
    tab = dl.RowTables.of(gs)
    for name, why in (("step_up", "time-varying delays or losses"), ("faults", "injected faults"),
                      ("saturation", "time-varying delays or losses")):
        sc = default_scenarios(cfg, only=(name,), scale=0.2)[0]
        run = _design_run(cfg, gs, sc)
        x = {"name": "a", "run": run, "eps": crg.eps_of_design_run(tab, run.states, run.rows)}
        cl = crg.closed_loop(cfg, gs, tab, sc, "arx", x, x)
        assert cl.bound_du is None and cl.why_no_bound == why
    sc = default_scenarios(cfg, only=("delays_max",))[0]
    run = _design_run(cfg, gs, sc)
    x = {"name": "a", "run": run, "eps": crg.eps_of_design_run(tab, run.states, run.rows)}
    cl = crg.closed_loop(cfg, gs, tab, sc, "physical", x, x)
    assert cl.why_no_bound == "nonlinear plant"
    cl = crg.closed_loop(cfg, gs, tab, sc, "arx", x, x)
    assert cl.why_no_bound == "" and cl.detail["lti"]["plant_delay"] == cl.detail["lti"]["row_delay"] == 12


@pytest.mark.parametrize("nt", ["float32", "float64"])
def test_the_per_step_bound_is_not_vacuous(cfg, gs, tmp_path, nt):
    """On a closed-loop run of the C the worst deviation reaches at least 1 % of the bound (it is tight-ish)."""
    from codegen.emit.build import render_files
    from verify.binding.cbuild import build_module
    from verify.sil.loop import CStepper
    from verify.binding.twin import CBinding

    need_tool()
    for name, text in render_files(cfg, numeric_type=nt, analyse=False).items():
        (tmp_path / name).write_text(text)
    b = CBinding(build_module(tmp_path, build_root=ROOT / "build" / "cffi"), cfg.codegen.prefix, nt)
    sc = default_scenarios(cfg, only=("prbs",))[0]
    run = run_loop(CStepper(b), make_plant(cfg), sc, u0=0.0, y0=0.0, real=REAL[nt])
    res = rg.per_step(dl.RowTables.of(gs), nt, run.states, run.init_state, 0.0, 12.0)
    assert res.ok and res.excluded == 0
    assert 0.01 < res.worst_ratio <= 1.0


# --- with a T-filter ------------------------------------------------------------------------

IDENT = ROOT / "configs" / "dq250_identified.toml"
BUILD = ROOT / "build" / "cffi"
T_FILTER = (1.0, -1.8, 0.81)                 # (1 − 0.9 q⁻¹)²
IDENT_FREE = dict(horizon_rule="free", hc=2, hp_after_delay=50, lam=0.1)
_HEX = re.compile(r"-?0x[0-9a-fA-F.]+p[+-]\d+f?")


def _t_cfg(path, method="gain_scheduled", nt="float32", **gpc):
    c = load_config(path)
    return dataclasses.replace(c, gpc=dataclasses.replace(c.gpc, t_filter=T_FILTER, **gpc),
                               codegen=dataclasses.replace(c.codegen, method=method, numeric_type=nt))


@pytest.fixture(scope="module")
def paper_t():
    return _t_cfg(PAPER)


@pytest.fixture(scope="module")
def ident_t():
    return _t_cfg(IDENT, **IDENT_FREE)


def _arx_loop(A, B, d, step, r, u0, y0):
    """A y(k) = B u(k−1−d) around (u0, y0), at rest before k = 0; ``step(y, r) -> u``."""
    n = r.size
    y, u = np.zeros(n), np.zeros(n)
    for k in range(n):
        yk = y0
        for i in range(1, len(A)):
            yk -= A[i] * ((y[k - i] if k - i >= 0 else y0) - y0)
        for s in range(len(B)):
            j = k - 1 - d - s
            yk += B[s] * ((u[j] if j >= 0 else u0) - u0)
        y[k] = yk
        u[k] = step(yk, r[k])
    return y, u


@pytest.mark.parametrize("which,d", [("paper", 0), ("paper", 5), ("paper", 12), ("ident", 0), ("ident", 9)])
def test_the_filtered_design_gpc_equals_the_rst_law_on_the_design_model(paper_t, ident_t, which, d):
    """DesignGpc runs y/T, Δu/T, r/T with F_j, Γ_j; closed_loop_arx runs R, S, T_ref: the same loop."""
    cfg = paper_t if which == "paper" else ident_t
    row = design_method(cfg, "gain_scheduled", check=False, analyse=False).rows[d]
    assert row.t_filter == T_FILTER and len(row.S) == (4 if which == "ident" else 3)
    A, B = cfg.model.A, cfg.model.B
    u0 = cfg.model.u0
    y0 = sum(B) / sum(A) * u0                 # at rest: the identified loop starts at its operating point
    n = 600
    r = np.where(np.arange(n) >= 20, y0 + (1e-2 if which == "paper" else 1e-3), y0)
    y_ref, u_ref = closed_loop_arx(A, B, d, row, r, n, u0=u0, y0=y0)
    c = dl.DesignGpc([row], u_min=-1e9, u_max=1e9, scheduled=False, window=1, tau_source="message",
                     d_min=d, d_max=d)
    c.reset(u0, y0)
    y, u = _arx_loop(A, B, d, lambda yk, rk: c.step(yk, 0, True, rk)[0], r, u0, y0)
    # Paper (y0 = 0): the two forms agree to rounding.  Identified: y_f = y/T sits at
    # y0/T(1) = 44 with |F_j| ~ 300, so the filtered form carries ~1e4 times the
    # magnitude of Δu in its sums (measured 7e-9 of the step's Δu range).
    tol = 1e-12 if which == "paper" else 1e-7
    assert np.max(np.abs(u - u_ref)) <= tol * np.max(np.abs(u_ref - u0))
    assert np.max(np.abs(y - y_ref)) <= tol * np.max(np.abs(y_ref - y0))


@pytest.mark.parametrize("which,method,name", [("paper", "gain_scheduled", "saturation"),
                                               ("paper", "buffered", "saturation"),
                                               ("ident", "gain_scheduled", "step_up"),
                                               ("ident", "buffered", "saturation")])
def test_the_filtered_law_is_the_rst_law_on_its_own_history(paper_t, ident_t, which, method, name):
    """At every sample, clamps and row switches included, DesignGpc's u is the RST law on its own history.

    Within its recorded ε_D plus the float64 RST evaluation and the design's
    rounding of R, S, T_ref: the anti-windup term Σ t_i (v(k−i) − Δu(k−i))
    makes the filtered law the C's law for any history (Δu = v alone is off
    by up to volts here).
    """
    cfg = paper_t if which == "paper" else ident_t
    md = design_method(cfg, method, check=False, analyse=False)
    tab = dl.RowTables.of(md)
    assert tab.filtered
    sc = default_scenarios(cfg, only=(name,), scale=0.3)[0]
    run = run_loop(dl.design_controller(cfg, method, md), make_plant(cfg), sc, u0=cfg.model.u0, y0=cfg.model.y0)
    rec, row = run.states, run.rows
    assert run.saturated.any() and (method == "buffered" or np.unique(row).size > 1)
    du, mag = dl.rst_form(tab, row, rec["yh"], rec["duh_before"], rec["r"])
    u_rst = dl.clamp_voltage(rec["u_before"] + du, cfg.actuator.u_min, cfg.actuator.u_max)
    x = (tab.cT[row] * np.abs(rec["r"]) + np.sum(tab.cS[row] * np.abs(rec["yh"]), axis=1)
         + np.sum(tab.cR[row] * np.abs(rec["duh_before"]), axis=1))
    g = dl.gamma_n(1 + tab.n_y + tab.n_du, dl.UNIT_ROUNDOFF["float64"])
    bound = (rec["eps"] + g * mag + dl.UNIT_ROUNDOFF["float64"] * (np.abs(rec["u_before"]) + mag)
             + dl.gamma_n(tab.nj + 2, dl.UNIT_ROUNDOFF["float64"]) * x)
    assert np.all(np.isfinite(bound))
    assert np.all(np.abs(run.u - u_rst) <= bound)


@pytest.fixture(scope="module")
def gs_t(paper_t):
    return design_method(paper_t, "gain_scheduled", check=False, analyse=False)


@pytest.fixture(scope="module")
def gs_ident_t(ident_t):
    return design_method(ident_t, "gain_scheduled", check=False, analyse=False)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), d=st.integers(0, 12), nt=st.sampled_from(["float32", "float64"]),
       sy=st.sampled_from([1e-6, 1e-3, 1e-2, 1.0]), sdu=st.sampled_from([1e-6, 1e-3, 1e-1, 3.0]),
       model=st.sampled_from(["paper", "ident"]))
def test_the_per_step_bound_holds_for_any_history_with_a_t_filter(gs_t, gs_ident_t, seed, d, nt, sy, sdu, model):
    """With a T-filter the per-step reference is the design's float64 RST law: any history, not only from rest."""
    md = gs_t if model == "paper" else gs_ident_t
    md1 = MethodDesign("average", md.B, md.lam, (md.rows[d],))
    tab = dl.RowTables.of(md1)
    states, init = _one_step_states(md1, nt, np.random.default_rng(seed), sy, sdu)
    res = rg.per_step(tab, nt, states, init, 0.0, 12.0)
    assert res.violations == 0, res


def _perturb_largest_s(tables_c: str, row: int, rel: float, nt: str) -> str:
    """The tables file with the largest |S_i| of ``row`` times (1 + rel), rounded to the C's type."""
    head = tables_c.index(f"{{ /* row {row}: d = ")
    start = tables_c.index("{ /* S */", head) + len("{ /* S */")
    end = tables_c.index("}", start)
    lits = list(_HEX.finditer(tables_c, start, end))
    m = max(lits, key=lambda x: abs(float.fromhex(x.group().rstrip("f"))))
    new = float(REAL[nt](float.fromhex(m.group().rstrip("f")) * (1.0 + rel)))
    assert new != float.fromhex(m.group().rstrip("f"))
    return tables_c[:m.start()] + new.hex() + ("f" if nt == "float32" else "") + tables_c[m.end():]


@pytest.mark.parametrize("method", ["buffered", "gain_scheduled"])
@pytest.mark.parametrize("nt", ["float32", "float64"])
def test_the_regression_passes_with_a_t_filter_and_fails_on_a_perturbed_table(tmp_path, method, nt):
    """Identified model, hc = 2, hp − d = 50, λ = 0.1, T = (1 − 0.9q⁻¹)²: verify passes on the rendered C.

    One coefficient of the C's table 1e-3 off (relative) fails the per-step
    regression. The largest |S_i| of the row in use: the float32 bound is
    dominated by Σ|S_i y_i| (|S| ~ 300, y ~ 0.44), so a 1e-3 error of a small
    coefficient (T_ref, R_i) can lie below it.
    """
    from codegen.emit.build import render_files
    from verify.binding.cbuild import build_module
    from verify.report import summary_table
    from verify.sil.loop import CStepper
    from verify.suite import VerifyOptions, verify_c_dir
    from verify.binding.twin import CBinding

    need_tool()
    cfg = _t_cfg(IDENT, method, nt, **IDENT_FREE)
    files = render_files(cfg, analyse=False)
    good = tmp_path / "good"
    good.mkdir()
    for name, text in files.items():
        (good / name).write_text(text)
    rep = verify_c_dir(cfg, good, VerifyOptions(arm="off", long_n=0, scale=0.3, golden=False, coverage=False,
                                                build_root=BUILD,
                                                only=("step_up", "saturation", "delays_max", "faults")))
    assert rep.ok, summary_table(rep)
    (vr,) = rep.variants
    assert (vr.variant.method, vr.variant.numeric_type) == (method, nt)
    for s in vr.scenarios:
        assert s.bit_exact and s.per_step.ok and s.per_step_other.ok
        assert 1e-3 < s.per_step.worst_ratio <= 1.0 and 1e-3 < s.per_step_other.worst_ratio <= 1.0
        if s.scenario == "delays_max":
            # Constant delays: the float64 C and the filtered design-level law stay together.
            c64_design = s.closed_loops[1]
            assert c64_design.b == "design"
            assert c64_design.worst_du <= 1e-9 * (cfg.actuator.u_max - cfg.actuator.u_min)

    # delays_max: every frame 6 + 6 samples late, d̂ = 2·6 = d_M; the buffered method has one row.
    row = 0 if method == "buffered" else cfg.gpc.d_max - cfg.gpc.d_min
    prefix = cfg.codegen.prefix
    bad = tmp_path / "bad"
    bad.mkdir()
    for name, text in files.items():
        if name == f"{prefix}_tables.c":
            text = _perturb_largest_s(text, row, 1e-3, nt)
        (bad / name).write_text(text)
    b = CBinding(build_module(bad, build_root=BUILD), prefix, nt)
    sc = default_scenarios(cfg, only=("delays_max",), scale=0.3)[0]
    run = run_loop(CStepper(b), make_plant(cfg), sc, u0=cfg.model.u0, y0=cfg.model.y0, real=REAL[nt])
    assert np.all(run.rows == row)
    md = design_method(cfg, method, check=False, analyse=False)
    res = rg.per_step(dl.RowTables.of(md), nt, run.states, run.init_state, cfg.actuator.u_min, cfg.actuator.u_max)
    assert not res.ok and res.violations > 0.9 * res.n and res.worst_ratio > 10.0


def test_the_closed_loop_bounds_hold_with_a_t_filter(tmp_path, paper_t):
    """ARX plant, constant delays: the ℓ1 bounds (P = AΔR + q^(−1−d)BS = T·P_c) hold, C32/C64 and C64/design."""
    from codegen.emit.build import render_files
    from verify.report import summary_table
    from verify.suite import VerifyOptions, verify_c_dir

    need_tool()
    d = tmp_path / "c"
    d.mkdir()
    for name, text in render_files(paper_t, analyse=False).items():
        (d / name).write_text(text)
    rep = verify_c_dir(paper_t, d, VerifyOptions(arm="off", long_n=0, golden=False, coverage=False, build_root=BUILD,
                                                 only=("delays_zero", "delays_max")))
    assert rep.ok, summary_table(rep)
    for s in rep.variants[0].scenarios:
        c32_c64, c64_design = s.closed_loops
        for cl in s.closed_loops:
            assert cl.why_no_bound == "" and cl.ok
            # the loop's poles include T's double root at 0.9: ‖A/P‖₁ carries 1/T
            assert cl.detail["lti"]["l1_A_over_P"] > 1.0
        assert c32_c64.worst_du > 1e-2 * c32_c64.bound_du


def test_the_filtered_bounds_catch_a_design_that_is_off_by_a_little(paper_t, gs_t):
    other = design_method(dataclasses.replace(paper_t, gpc=dataclasses.replace(paper_t.gpc, lam=1.01e-4)),
                          "gain_scheduled", check=False, analyse=False)
    tab = dl.RowTables.of(gs_t)
    sc = default_scenarios(paper_t, only=("delays_zero",))[0]
    good, bad = _design_run(paper_t, gs_t, sc), _design_run(paper_t, other, sc)
    a = {"name": "design", "run": good, "eps": crg.eps_of_design_run(tab, good.states, good.rows)}
    b = {"name": "perturbed", "run": bad, "eps": crg.eps_of_design_run(tab, bad.states, bad.rows)}
    cl = crg.closed_loop(paper_t, gs_t, tab, sc, "arx", a, b)
    assert cl.bound_du is not None and not cl.ok and cl.worst_du > 100 * cl.bound_du
    same = crg.closed_loop(paper_t, gs_t, tab, sc, "arx", a, a)
    assert same.ok and same.worst_du == 0.0


@pytest.mark.parametrize("d", [0, 6, 12])
def test_the_l1_gain_of_a_law_error_is_attained_with_a_t_filter(gs_t, paper_t, d):
    """An error ε injected into R·Δu = T_ref·r − S·y moves u by (A/P)·ε, P with the longer R and S.

    With ε(k) = e·sign(h(K − k)), h the impulse response of A/P, the
    deviation at K is e·‖A/P‖₁ (to the truncation): the bound's gain is
    right and attained, T's poles included.
    """
    row = gs_t.rows[d]
    A, B = np.asarray(paper_t.model.A), np.asarray(paper_t.model.B)
    P = characteristic_polynomial(A, B, d, row.R, row.S)
    n, K, e = 1500, 1400, 1e-4
    imp = np.zeros(n)
    imp[0] = 1.0
    h = scipy.signal.lfilter(A, P, imp)
    eps = np.zeros(n)
    eps[:K + 1] = e * np.sign(h[K::-1])
    R, S, T0 = list(row.R), list(row.S), row.T[0]

    def run(inject: bool) -> np.ndarray:
        # The RST law in float64 on the ARX plant (at rest at 0), with ε added to the law.
        y, u, du = np.zeros(n), np.zeros(n), np.zeros(n)
        for k in range(n):
            y[k] = (-sum(A[i] * y[k - i] for i in range(1, A.size) if k - i >= 0)
                    + sum(B[s] * u[k - 1 - d - s] for s in range(B.size) if k - 1 - d - s >= 0))
            v = T0 * 0.01 - sum(S[i] * y[k - i] for i in range(len(S)) if k - i >= 0)
            v -= sum(R[i] * du[k - i] for i in range(1, len(R)) if k - i >= 0)
            du[k] = v + (eps[k] if inject else 0.0)
            u[k] = (u[k - 1] if k else 0.0) + du[k]
        return u

    dev = np.abs(run(True) - run(False))
    l1 = crg._l1(A, P)
    assert l1 > 10.0                                  # 1/T alone has ‖·‖₁ = 100
    assert np.all(dev <= e * l1 * (1.0 + 1e-9))
    assert dev[K] >= 0.999 * e * l1
