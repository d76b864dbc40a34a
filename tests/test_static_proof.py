"""Tests for verify.static.proof: Frama-C proves every variant and real type, and fails on injected faults."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from codegen.emit.build import render_files, render_output, variants
from codegen.base.config import load_config
from verify.static import proof
from verify.static.proof import HARNESS_NAME, ProofError, harness_text, prove, read_variant

from tools import need_tool, other_branches_config

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
IDENTIFIED = ROOT / "configs" / "dq250_identified.toml"
METHODS = ("gain_scheduled", "average", "identification", "buffered")
TYPES = ("float32", "float64")
# What the harness asserts after every step, for every variant; the window's for the others.
STEP_PROPERTIES = {"u_finite", "u_range", "row", "delay", "yh_finite", "duh_finite", "u_prev_finite",
                   "r_prev_finite"}
BUFFER_PROPERTIES = {"yb_finite", "yb_pos"}
WINDOW_PROPERTIES = {"window", "window_start", "window_reset"}


def _need_frama_c(window: bool) -> None:
    need_tool("frama-c")
    if window:  # WP's SMT prover for the delay window's contract, through Why3
        need_tool("why3")
        need_tool("cvc4")


@functools.lru_cache(maxsize=None)
def _cfg(path: Path = CONFIG):
    return load_config(path)


def _write(files: dict[str, str], folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    return folder


def _variant(tmp: Path, method: str, numeric_type: str, edit=None) -> tuple[Path, str]:
    """One variant of the paper's config rendered into ``tmp`` (its C text passed through ``edit``)."""
    prefix = dict(variants(_cfg(), True))[method] + "_" + numeric_type[-2:]
    files = render_files(_cfg(), method, prefix, numeric_type=numeric_type, analyse=False)
    if edit is not None:
        c = f"{prefix}.c"
        edited = edit(files[c], prefix)
        assert edited != files[c], "the fault was not injected"
        files[c] = edited
    return _write(files, tmp), prefix


def _by_name(result) -> dict[str, list]:
    out: dict[str, list] = {}
    for p in result.properties:
        out.setdefault(p.name, []).append(p)
    return out


# --- every variant, every real type ----------------------------------------------------

@pytest.mark.parametrize("numeric_type", TYPES)
@pytest.mark.parametrize("method", METHODS)
def test_every_variant_and_real_type_is_proved(tmp_path, method, numeric_type):
    _need_frama_c(window=method != "buffered")
    c_dir, prefix = _variant(tmp_path, method, numeric_type)
    r = prove(c_dir, prefix)
    assert r.proved, "\n".join([r.summary(), *r.not_proved()])
    assert r.alarms == 0 and r.completed
    c = r.counts()
    assert c["valid"] == c["properties"] and c["unknown"] == c["invalid"] == 0
    named = _by_name(r)
    expected = STEP_PROPERTIES | (BUFFER_PROPERTIES if method == "buffered" else WINDOW_PROPERTIES)
    assert expected <= set(named), f"missing from the report: {sorted(expected - set(named))}"
    if method != "buffered":
        # The window function's own run-time-error assertions, proved by WP (EVA takes its contract).
        rte = [p for p in r.properties if p.function == f"{prefix}_window_push" and p.kind == "unsigned_overflow"]
        assert rte and all(p.status == "valid" for p in rte)
        assert r.provers and r.wp_goals[0] == r.wp_goals[1] > 0
    # Self-describing: what ran, and every property with its place.
    d = r.to_dict()
    assert d["tool"] == "Frama-C" and d["version"] and "-eva" in d["flags"] and d["proved"] is True
    assert all(p["file"] and p["line"] > 0 and p["status"] == "valid" for p in d["properties"])


def test_the_identified_configs_buffered_controller_is_proved(tmp_path):
    """The shipped identified config: the tuned buffered design (T-filter, its own d_b)."""
    _need_frama_c(window=False)
    cfg = _cfg(IDENTIFIED)
    assert cfg.codegen.method == "buffered"
    c_dir = _write(render_files(cfg, analyse=False), tmp_path)
    r = prove(c_dir)  # the only variant in the folder
    assert r.proved, "\n".join([r.summary(), *r.not_proved()])


def test_the_other_template_branches_are_proved(tmp_path):
    """tau as the age of the held frame and the estimate's low clamp; Qed needs z3 for that window loop."""
    _need_frama_c(window=True)
    need_tool("z3")
    cfg = load_config(other_branches_config(tmp_path))
    c_dir = _write(render_files(cfg, "gain_scheduled", "clutch_gpc_gs", analyse=False), tmp_path / "c")
    r = prove(c_dir, "clutch_gpc_gs")
    assert r.proved, "\n".join([r.summary(), *r.not_proved()])


def test_a_step_emitted_with_loops_is_proved(tmp_path):
    _need_frama_c(window=True)
    files = render_output(_cfg(), False, analyse=False, unroll=False)
    r = prove(_write(files, tmp_path), _cfg().codegen.prefix)
    assert r.proved, "\n".join([r.summary(), *r.not_proved()])


# --- injected faults ------------------------------------------------------------------

def _upper_clamp_removed(text: str, prefix: str) -> str:
    return text.replace(f"        u = {prefix}_tables.u_max;\n        status |=", "        status |=", 1)


def _window_index_off_by_one(text: str, prefix: str) -> str:
    # The ring position wraps one slot late: tau_ring[N] is written.
    return text.replace(f"(pos == {prefix.upper()}_WINDOW)", f"(pos > {prefix.upper()}_WINDOW)", 1)


def _slot_off_by_one(text: str, prefix: str) -> str:
    return text.replace(f"if (i >= {prefix.upper()}_N_BUF)", f"if (i > {prefix.upper()}_N_BUF)", 1)


def _nan_test_removed(text: str, prefix: str) -> str:
    return text.replace("return (v == v) && ", "return ", 1)


def test_removing_the_upper_clamp_leaves_the_output_range_unproved(tmp_path):
    _need_frama_c(window=True)
    c_dir, prefix = _variant(tmp_path, "gain_scheduled", "float32", _upper_clamp_removed)
    r = prove(c_dir, prefix)
    assert not r.proved
    named = _by_name(r)
    assert all(p.status != "valid" for p in named["u_range"]) and all(p.status != "valid" for p in named["u_finite"])
    assert all(p.status == "valid" for p in named["row"])  # the rest still holds
    assert any("u_range" in line for line in r.not_proved())


def test_a_window_index_off_by_one_breaks_the_windows_contract(tmp_path):
    """The ring position wraps one slot late: tau_pos = N is left for the next push to write tau_ring[N]."""
    _need_frama_c(window=True)
    c_dir, prefix = _variant(tmp_path, "average", "float32", _window_index_off_by_one)
    r = prove(c_dir, prefix)
    assert not r.proved
    push = f"{prefix}_window_push"
    bad = [p for p in r.properties if p.status != "valid"]
    assert any(p.function == push and p.kind == "postcondition" and p.name == "window" for p in bad)


def test_a_buffer_slot_off_by_one_is_an_eva_alarm(tmp_path):
    _need_frama_c(window=False)
    c_dir, prefix = _variant(tmp_path, "buffered", "float32", _slot_off_by_one)
    r = prove(c_dir, prefix)
    assert not r.proved and r.alarms > 0
    assert any("alarm" in line for line in r.not_proved())


def test_without_the_nan_self_test_a_nan_output_cannot_be_excluded(tmp_path):
    """Why is_finite tests v == v: with ordered comparisons alone EVA keeps NaN in u and the state."""
    _need_frama_c(window=True)
    c_dir, prefix = _variant(tmp_path, "identification", "float32", _nan_test_removed)
    r = prove(c_dir, prefix)
    assert not r.proved and r.alarms == 0  # no run-time error either way, but the NaN is not excluded
    named = _by_name(r)
    assert any(p.status != "valid" for p in named["u_finite"])


# --- without frama-c: the harness and the report --------------------------------------

def test_harness_names_the_variant_and_expands_the_window_invariant(tmp_path):
    c_dir, prefix = _variant(tmp_path, "gain_scheduled", "float64")
    v = read_variant(c_dir, prefix)
    assert (v.method, v.numeric_type, v.buffered) == ("gain_scheduled", "float64", False)
    text = harness_text(v)
    assert f'#include "{prefix}.c"' in text and f"{prefix}_step(&inst, &in, &out);" in text
    n = v.macros["WINDOW"]
    sum_terms = " + ".join(f"inst->tau_ring[{i}]" for i in range(n))
    assert f"inst->tau_sum == {sum_terms};" in text
    assert "while (Frama_C_nondet(0, 1) != 0)" in text  # an unbounded loop, not unrolled steps
    for name in STEP_PROPERTIES | WINDOW_PROPERTIES:
        assert f" {name}:" in text
    assert "yb_finite" not in text


def test_buffered_harness_asserts_the_receive_ring(tmp_path):
    c_dir, prefix = _variant(tmp_path, "buffered", "float32")
    v = read_variant(c_dir, prefix)
    text = harness_text(v)
    assert v.buffered and "window_push" not in text and "yb_pos:" in text
    assert " && ".join(f"\\is_finite(inst->yb[{i}])" for i in range(v.macros["N_BUF"])) in text


def test_read_variant_needs_a_name_among_several_and_a_generated_header(tmp_path):
    _variant(tmp_path, "average", "float32")
    _variant(tmp_path, "average", "float64")
    with pytest.raises(ProofError, match="name the variant"):
        read_variant(tmp_path)
    with pytest.raises(ProofError, match="no generated variant"):
        read_variant(tmp_path, "nope")


def test_report_statuses_map_to_valid_unknown_invalid():
    csv_text = "\n".join([
        "directory\tfile\tline\tfunction\tproperty kind\tstatus\tproperty",
        f".\t{HARNESS_NAME}\t3\tcheck_step\tuser assertion\tValid\t\\is_finite(out->u)",
        f".\t{HARNESS_NAME}\t4\tcheck_step\tuser assertion\tUnknown\tout->u <= 1",
        f".\t{HARNESS_NAME}\t5\tcheck_step\tuser assertion\tPartially proven\tx",
        f".\t{HARNESS_NAME}\t6\tcheck_step\tuser assertion\tDead\ty",
        f".\t{HARNESS_NAME}\t7\tmain\tloop invariant\tInvalid or unreachable\twindow: a ==",
        "  b",
        "FRAMAC_SHARE/libc\t__fc_builtin.h\t40\tFrama_C_nondet\tassigns clause\tConsidered valid\tassigns \\result;",
    ])
    props = proof._parse_report(csv_text, {HARNESS_NAME}, {3: "u_finite", 7: "window"})
    assert [p.status for p in props] == ["valid", "unknown", "unknown", "unknown", "invalid"]
    assert props[0].name == "u_finite" and props[4].name == "window" and props[4].text == "window: a == b"
    assert props[3].frama_c_status == "Dead"  # an unreachable property is not a proved one


def test_a_property_missing_from_the_report_is_not_proved():
    """An annotation the front end dropped must not pass for a proved one."""
    ok = proof.Property(HARNESS_NAME, 3, "check_step", "user assertion", "valid", "Valid", "x", "u_finite")
    base = dict(prefix="p", method="average", numeric_type="float32", tool="Frama-C", version="25", flags=(),
                window_flags=(), provers="", properties=(ok,), alarms=0, wp_goals=(0, 0), seconds=0.0,
                completed=True)
    assert proof.ProofResult(**base).proved
    missing = proof.ProofResult(**base, missing=("u_range",))
    assert not missing.proved and any("u_range" in line for line in missing.not_proved())
    assert not proof.ProofResult(**{**base, "alarms": 1}).proved
    assert not proof.ProofResult(**{**base, "completed": False}).proved
    assert proof._labels("x\n  /*@ assert u_range: a; */\n  /*@ loop invariant window: b; */") == {2: "u_range",
                                                                                                  3: "window"}
