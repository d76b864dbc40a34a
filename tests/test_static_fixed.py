"""Tests for verify.static on fixed-point variants: MISRA C:2012, clang-tidy, gcc -fanalyzer and the Frama-C proof.

The folders: every delay method in both formats the config offers (32-bit
words with a 64-bit accumulator, 16-bit words with a 32-bit one), unrolled
and as loops, and floor rounding (the other rounding branch) once in each
format. MISRA and both analyzers run on all of them: every MISRA finding is
in the deviation record the build wrote, and nothing else is found.

The proof runs on a few chosen to reach every kind of code (the committed
example generated_c/fixed/: gain-scheduled, 32/64, unrolled, through
``assure`` as ``codegen verify`` runs it; the buffered receiver in 16/32 as
loops) and on injected faults, each of which it must reject: the input range
check removed (a history leaves its range), the upper clamp removed (u
leaves [u_min, u_max], and the conversion back to the word may not fit), a
right shift of a negative value, an accumulator too narrow for the formats
(signed overflow), a division by zero in the receiver's interpolation. The
proofs run two at a time (about 1.5 minutes on two cores).
"""

from __future__ import annotations

import dataclasses
import functools
import re
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from tools import need_tool

from codegen.emit.build import RECORD_NAME, render_output
from codegen.base.config import load_config
from codegen.emit.deviations import unused_macros
from verify.static import proof
from verify.static.analyzers import run_clang_tidy, run_gcc_analyzer
from verify.static.misra import run_misra
from verify.static.proof import FIXED_WARN_FLAGS, harness_text, prove, read_variant

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
COMMITTED = ROOT / "generated_c" / "fixed"
METHODS = {"gs": "gain_scheduled", "avg": "average", "id": "identification", "buf": "buffered"}
# What the harness asserts after every step of a fixed-point variant; the window's or the receiver's.
STEP_PROPERTIES = {"u_range", "row", "delay", "yh_range", "duh_range", "u_prev_range", "r_prev_range"}
WINDOW_PROPERTIES = {"window", "window_start", "window_reset"}
BUFFER_PROPERTIES = {"yb_range", "yb_pos", "interpolated", "rounded"}


@functools.lru_cache(maxsize=None)
def _cfg(word: int = 32, rounding: str = "nearest-even"):
    cfg = load_config(CONFIG)
    fx = dataclasses.replace(cfg.fixed, word_length=word, accumulator=2 * word, rounding=rounding)
    return dataclasses.replace(cfg, fixed=fx)


# folder name -> (word length, rounding, unrolled)
FOLDERS = {
    "w32_unrolled": (32, "nearest-even", True),
    "w32_loops": (32, "nearest-even", False),
    "w16_unrolled": (16, "nearest-even", True),
    "w16_loops": (16, "nearest-even", False),
    "w32_floor_unrolled": (32, "floor", True),
    "w16_floor_loops": (16, "floor", False),
}


def _write(files: dict[str, str], folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    return folder


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    """The folders of FOLDERS: the four methods in fixed point (`codegen build --all` in that format), the record."""
    tmp = tmp_path_factory.mktemp("fixed")
    return {name: _write(render_output(_cfg(word, rounding), True, analyse=False, numeric_type="fixed",
                                       unroll=unroll), tmp / name)
            for name, (word, rounding, unroll) in FOLDERS.items()}


def test_the_folders_hold_every_fixed_point_branch(folders):
    texts = {name: {p.name: p.read_text() for p in d.iterdir()} for name, d in folders.items()}
    for name, files in texts.items():
        word, rounding, unroll = FOLDERS[name]
        assert sorted(f for f in files if f.endswith(".c")) == sorted(
            f"clutch_gpc_{s}{t}.c" for s in METHODS for t in ("", "_tables"))
        for s in METHODS:
            h, c = files[f"clutch_gpc_{s}.h"], files[f"clutch_gpc_{s}.c"]
            assert f"typedef int{word}_t clutch_gpc_{s}_real_t;" in h
            assert f"typedef int{2 * word}_t clutch_gpc_{s}_acc_t;" in c
            assert f"rounded {rounding}" in c and f"({METHODS[s]}, fixed)" in h[:400]
            assert ("for (i = 0u; i < CLUTCH_GPC_" in c.split("_step(")[-1]) is not unroll
        assert "clutch_gpc_buf_div_round(" in files["clutch_gpc_buf.c"]
        assert "assert interpolated:" in files["clutch_gpc_buf.c"]


# --- MISRA C:2012 ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def misra(folders):
    need_tool("cppcheck")
    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(folders, pool.map(run_misra, folders.values())))


def test_every_fixed_variant_has_no_undocumented_misra_finding(misra, folders):
    for name, r in misra.items():
        print(name, r.summary())
        assert r.flags == ("--addon=misra", "--std=c99") and len(r.files) == 8
        assert not r.undocumented, name + ":\n" + "\n".join(f.text() for f in r.undocumented)
        assert not r.stale and r.passed, (name, r.stale)
        # What remains is the interface-macro deviation (Rule 2.5), in the headers only: the
        # formats and both conversion macros of every variant among it.
        assert {f.rule for f in r.documented} == {"2.5"} and all(f.file.endswith(".h") for f in r.documented)
        record = (folders[name] / RECORD_NAME).read_text()
        for s in METHODS:
            for macro in ("FRAC_Y", "FRAC_ACC", "Y_TO_COUNTS", "U_FROM_COUNTS"):
                assert f"| `CLUTCH_GPC_{s.upper()}_{macro}` |" in record, (name, macro)


def test_the_record_of_a_fixed_point_build_says_what_its_macros_are(folders):
    record = (folders["w32_unrolled"] / RECORD_NAME).read_text()
    assert "| `clutch_gpc_gs` | gain_scheduled | fixed |" in record
    # The fixed-point wording: object-like constants and two function-like conversion macros.
    assert "Each object-like one holds one unsigned integer constant" in record
    assert "Each conversion macro" in record and "Directive 4.9" in record and "Rule 10.8" in record
    assert "Each is an object-like macro" not in record  # the float wording would be untrue here
    # Every macro the record lists really is one of those two kinds.
    for line in record.splitlines():
        m = re.match(r"\| 2\.5 \| (\S+):(\d+) \| `(\w+)` \|", line)
        if m:
            text = (folders["w32_unrolled"] / m[1]).read_text().splitlines()[int(m[2]) - 1]
            assert re.match(rf"#define {m[3]}(\(\w\) \(.*\)| \d+u)$", text), text


def test_function_like_macros_are_listed_like_object_like_ones():
    files = {"x.h": "#define X_A 1u\n#define X_F(c) ((double)(c) * 0x1p-26)\n#define X_G(c) (c)\n",
             "x.c": '#include "x.h"\nint g(int c) { return X_G(c) + (int)X_A; }\n'}
    assert unused_macros(files) == [("x.h", 2, "X_F")]


def test_a_right_shift_of_a_signed_value_is_a_misra_finding(folders, tmp_path):
    """The fault the proof rejects too (test_a_right_shift_of_a_negative_value_is_an_alarm): Rule 10.1."""
    need_tool("cppcheck")
    c_dir = shutil.copytree(folders["w16_unrolled"], tmp_path / "c")
    p = c_dir / "clutch_gpc_avg.c"
    p.write_text(_negative_shift(p.read_text(), "clutch_gpc_avg"))
    r = run_misra(c_dir)
    line = next(n for n, text in enumerate(p.read_text().splitlines(), 1) if "return v >> " in text)
    assert ("10.1", "clutch_gpc_avg.c", line) in {(f.rule, f.file, f.line) for f in r.undocumented}, r.findings
    assert not r.passed


# --- clang-tidy and gcc -fanalyzer -------------------------------------------------------

def test_clang_tidy_and_gcc_analyzer_are_clean_on_every_fixed_variant(folders):
    need_tool("clang-tidy-19")
    need_tool("gcc")
    for name, d in folders.items():
        for run in (run_clang_tidy, run_gcc_analyzer):
            r = run(d, jobs=2)
            print(name, r.summary())
            assert len(r.files) == 8
            assert not r.findings and r.passed, r.summary() + "\n" + "\n".join(f.text() for f in r.findings)


# --- the proof ----------------------------------------------------------------------------

def _need_frama_c() -> None:
    need_tool("frama-c")
    for prover in ("why3", "cvc4", "z3"):  # WP: the window's and the interpolation's contracts, main's goals
        need_tool(prover)


def _range_check_removed(text: str, prefix: str) -> str:
    # The step accepts any y (the reset's check stays).
    return text.replace(f"{prefix}_in_range(y, {prefix.upper()}_Y_COUNT_MIN, {prefix.upper()}_Y_COUNT_MAX)",
                        "true", 1)


def _upper_clamp_removed(text: str, prefix: str) -> str:
    return text.replace(f"        u = {prefix}_tables.u_max;\n        status |=",
                        f"        u = ({prefix}_real_t)wide;\n        status |=", 1)


def _negative_shift(text: str, prefix: str) -> str:
    # The rounding on the magnitude replaced by a right shift of the signed accumulator.
    return text.replace(f"    return (v < 0) ? -({prefix}_acc_t)q : ({prefix}_acc_t)q;",
                        f"    return v >> {prefix.upper()}_ACC_SHIFT;", 1)


def _narrow_accumulator(text: str, prefix: str) -> str:
    # 32-bit words with a 32-bit accumulator: codegen.design.fixed_formats refuses the format; here it is forced.
    return (text.replace(f"typedef int64_t {prefix}_acc_t;", f"typedef int32_t {prefix}_acc_t;", 1)
            .replace(f"typedef uint64_t {prefix}_uacc_t;", f"typedef uint32_t {prefix}_uacc_t;", 1))


def _span_zero(text: str, prefix: str) -> str:
    # The gap's span one sample short: 0 for the oldest slot.
    p = prefix.upper()
    return text.replace(f"span = ({p}_BUFFER_DELAY + 2u) - a;", f"span = {p}_BUFFER_DELAY - a;", 1)


# name -> (folder, method suffix, fault or None)
PROOFS = {
    "buf16_loops": ("w16_loops", "buf", None),
    "range_check_removed": ("w32_loops", "avg", _range_check_removed),
    "upper_clamp_removed": ("w16_loops", "id", _upper_clamp_removed),
    "negative_shift": ("w16_unrolled", "avg", _negative_shift),
    "narrow_accumulator": ("w32_loops", "id", _narrow_accumulator),
    "span_zero": ("w32_unrolled", "buf", _span_zero),
}


def _one_variant(src: Path, prefix: str, folder: Path, fault) -> Path:
    folder.mkdir(parents=True)
    for suffix in (".h", ".c", "_tables.h", "_tables.c"):
        shutil.copyfile(src / f"{prefix}{suffix}", folder / f"{prefix}{suffix}")
    if fault is not None:
        c = folder / f"{prefix}.c"
        text = c.read_text()
        edited = fault(text, prefix)
        assert edited != text, "the fault was not injected"
        c.write_text(edited)
    return folder


@pytest.fixture(scope="module")
def proofs(folders, tmp_path_factory):
    """Every proof of PROOFS and the assurance of generated_c/fixed, two at a time."""
    _need_frama_c()
    from verify.static.assurance import assure
    from verify.binding.twin import detect_variants

    tmp = tmp_path_factory.mktemp("proofs")
    jobs = {}
    for name, (folder, s, fault) in PROOFS.items():
        prefix = f"clutch_gpc_{s}"
        jobs[name] = functools.partial(prove, _one_variant(folders[folder], prefix, tmp / name, fault), prefix)
    jobs["committed"] = lambda: assure(COMMITTED, detect_variants(COMMITTED, load_config(CONFIG)))
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {name: pool.submit(job) for name, job in jobs.items()}
        return {name: f.result() for name, f in futures.items()}


def _by_name(result) -> dict[str, list]:
    out: dict[str, list] = {}
    for p in result.properties:
        out.setdefault(p.name, []).append(p)
    return out


def _check_proved(r, buffered: bool) -> None:
    assert r.proved, "\n".join([r.summary(), *r.not_proved()])
    assert r.numeric_type == "fixed" and r.alarms == 0 and r.completed
    named = _by_name(r)
    expected = STEP_PROPERTIES | (BUFFER_PROPERTIES if buffered else WINDOW_PROPERTIES)
    assert expected <= set(named), f"missing from the report: {sorted(expected - set(named))}"
    assert all(p.status == "valid" for p in r.properties)
    assert set(FIXED_WARN_FLAGS) <= set(r.flags) and "-warn-special-float" not in r.flags
    assert "-eva-widening-delay" in r.flags and "-eva" in r.flags
    assert r.provers and r.wp_goals[0] == r.wp_goals[1] > 0


def test_the_committed_fixed_point_example_passes_the_assurance(proofs):
    """generated_c/fixed/ as `codegen verify` checks it: the three tools clean, the proof complete."""
    rep = proofs["committed"]
    assert rep.ok and not rep.failures, rep.failures
    assert [t.tool for t in rep.tools] == ["cppcheck-misra", "clang-tidy", "gcc-fanalyzer"]
    assert all(t.passed for t in rep.tools)
    (r,) = rep.proofs
    assert (r.prefix, r.method) == ("clutch_gpc", "gain_scheduled")
    _check_proved(r, buffered=False)
    from verify.static.assurance import assurance_markdown

    md = assurance_markdown(rep)
    assert "Result: **PASS**." in md and "| clutch_gpc | Frama-C" in md and "-warn-right-shift-negative" in md


def test_the_buffered_receiver_in_16_bit_words_as_loops_is_proved(proofs):
    r = proofs["buf16_loops"]
    _check_proved(r, buffered=True)
    named = _by_name(r)
    # The interpolation's relation, asserted in the C, proved by WP from div_round's contract.
    assert [p.file for p in named["interpolated"]] == ["clutch_gpc_buf.c"]
    assert all(p.kind == "postcondition" for p in named["rounded"])
    # The step's loops (the y history with S, the R terms up to the row's count, the du history's shift):
    # their assigns clauses, proved by WP.
    loops = [p for p in r.properties if p.file == "clutch_gpc_buf.c" and p.kind == "assigns clause"
             and p.function == "main"]
    assert len(loops) == 3 and all(p.status == "valid" for p in loops)


def _not_valid(r, name: str) -> bool:
    props = _by_name(r)[name]
    return bool(props) and all(p.status != "valid" for p in props)


def _alarms(r, kind: str) -> list:
    """EVA's alarms of one kind (they are properties of the C, listed with their kind)."""
    return [p for p in r.properties if p.kind == kind and p.status != "valid" and p.file.endswith(".c")]


def test_without_the_input_range_check_a_history_leaves_its_range(proofs):
    r = proofs["range_check_removed"]
    assert not r.proved
    assert _not_valid(r, "yh_range")
    assert all(p.status == "valid" for p in _by_name(r)["u_range"])  # the clamp still holds u


def test_without_the_upper_clamp_u_leaves_its_range(proofs):
    r = proofs["upper_clamp_removed"]
    assert not r.proved
    assert _not_valid(r, "u_range")
    assert all(p.status == "valid" for p in _by_name(r)["yh_range"])  # the rest still holds


def test_a_right_shift_of_a_negative_value_is_an_alarm(proofs):
    r = proofs["negative_shift"]
    assert not r.proved and r.alarms > 0
    shifts = _alarms(r, "shift")
    assert shifts and all(p.function == "clutch_gpc_avg_rescale" for p in shifts), r.not_proved()


def test_an_accumulator_too_narrow_for_the_formats_overflows(proofs):
    r = proofs["narrow_accumulator"]
    assert not r.proved and r.alarms > 0
    overflows = _alarms(r, "signed_overflow")
    assert any(p.function == "clutch_gpc_id_mul" for p in overflows), r.not_proved()


def test_a_zero_span_in_the_interpolation_is_not_proved(proofs):
    r = proofs["span_zero"]
    assert not r.proved
    den = [p for p in r.properties if "0u < den" in p.text]
    assert den and any(p.status != "valid" for p in den), r.not_proved()


# --- without frama-c: the harness -------------------------------------------------------

def test_read_variant_and_the_harness_of_a_fixed_point_variant(folders):
    v = read_variant(folders["w16_loops"], "clutch_gpc_buf")
    assert (v.numeric_type, v.real, v.acc, v.buffered, v.fixed) == ("fixed", "int16_t", "int32_t", True, True)
    assert v.macros["Y_COUNT_MIN"] == -v.macros["Y_COUNT_MAX"] < 0  # the signed range macros are read
    text = harness_text(v)
    assert "\\is_finite" not in text and "Frama_C_float_interval" not in text
    assert "static int32_t clutch_gpc_buf_div_round(int32_t num, uint32_t den);" in text
    for name in STEP_PROPERTIES | {"yb_range", "yb_pos", "rounded"}:
        assert f" {name}:" in text
    # y in three classes: within the range, below, above; together every int16_t.
    assert "Frama_C_interval((-32768), CLUTCH_GPC_BUF_Y_COUNT_MIN - 1)" in text
    assert "Frama_C_interval(CLUTCH_GPC_BUF_Y_COUNT_MAX + 1, 32767)" in text
    w = read_variant(folders["w32_unrolled"], "clutch_gpc_gs")
    assert (w.real, w.acc, w.buffered) == ("int32_t", "int64_t", False)
    assert "inst->tau_sum ==" in harness_text(w)


def test_the_fixed_point_flags(folders):
    v = read_variant(folders["w32_loops"], "clutch_gpc_avg")
    flags = proof._main_flags(v, proof._Provers(window="cvc4", floats="z3"))
    assert flags[flags.index("-inline-calls") + 1] == "clutch_gpc_avg_in_range,clutch_gpc_avg_step"
    assert flags[flags.index("-eva-widening-delay") + 1] == str(max(v.n("N_Y"), v.n("N_DU"), v.n("WINDOW")) + 3)
    assert "-warn-special-float" not in flags
    b = read_variant(folders["w32_loops"], "clutch_gpc_buf")
    bflags = proof._main_flags(b, proof._Provers(window="cvc4", floats="z3"))
    assert "interpolated,rounded,@assigns" in bflags


def test_a_buffered_receiver_whose_y_range_excludes_zero_is_proved(tmp_path):
    """Empty ring slots hold Y_COUNT_MIN, not 0: every slot stays in the stated range, whatever it is."""
    _need_frama_c()
    cfg = load_config(CONFIG)
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, y0=0.05),
                              fixed=dataclasses.replace(cfg.fixed, y_range=(0.01, 0.16), r_range=(0.01, 0.16)))
    from codegen.emit.build import render_files

    folder = _write(render_files(cfg, "buffered", "clutch_gpc_buf", numeric_type="fixed", analyse=False),
                    tmp_path / "c")
    assert "inst->yb[i] = CLUTCH_GPC_BUF_Y_COUNT_MIN;" in (folder / "clutch_gpc_buf.c").read_text()
    _check_proved(prove(folder, "clutch_gpc_buf"), buffered=True)
