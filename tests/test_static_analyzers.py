"""Tests for verify.static.analyzers: clang-tidy and gcc -fanalyzer clean on every variant, and each catches a fault.

The variant folders are those of tests/test_static_misra.py (every method,
both real types, unrolled and as loops, and the other template branches).
Injected faults: a null dereference (clang-tidy's and gcc's analyzers), a
constant index past the end (clang's array bounds) and a loop one past the
end (gcc at -O2).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from test_static_misra import render_variant_folders
from tools import need_tool

from verify.static import Finding, ToolResult
from verify.static.analyzers import (GCC_OPT_LEVELS, TIDY_CHECKS, parse_clang_tidy, parse_gcc_json, run_clang_tidy,
                                     run_gcc_analyzer)

PREFIX = "clutch_gpc_gs"


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    return render_variant_folders(tmp_path_factory.mktemp("analyzers"))


def _report(r: ToolResult) -> str:
    return r.summary() + "\n" + "\n".join(f.text() for f in r.findings)


def test_clang_tidy_is_clean_on_every_variant(folders):
    need_tool("clang-tidy-19")
    for name, d in folders.items():
        r = run_clang_tidy(d, jobs=2)
        print(name, r.summary())
        assert r.tool == "clang-tidy" and "version 19" in r.version and len(r.files) == 10  # and the fixed-point one
        assert any(f.startswith("--checks=-*,clang-diagnostic-*,bugprone-*,cert-*,clang-analyzer-*,readability-*")
                   for f in r.flags)
        assert not r.findings and r.passed, _report(r)


def test_gcc_analyzer_is_clean_on_every_variant(folders):
    need_tool("gcc")
    for name, d in folders.items():
        r = run_gcc_analyzer(d, jobs=2)
        print(name, r.summary())
        assert r.tool == "gcc-fanalyzer" and r.version.startswith("gcc") and len(r.files) == 10
        assert r.flags[:2] == GCC_OPT_LEVELS and "-fanalyzer" in r.flags and "-std=c99" in r.flags
        assert not r.findings and r.passed, _report(r)


def _inject(folders, tmp_path: Path, old: str, new: str) -> tuple[Path, int]:
    """A copy of the float32 folder with ``old`` replaced by ``new`` once in the gain-scheduled .c;
    returns the folder and the line where ``new`` starts."""
    c_dir = shutil.copytree(folders["float32_unrolled"], tmp_path / "c")
    p = c_dir / f"{PREFIX}.c"
    text = p.read_text()
    assert text.count(old) == 1, old
    p.write_text(text.replace(old, new))
    return c_dir, text[:text.index(old)].count("\n") + 1


# In reset's body, before the first history loop.
_NULL = ("    inst->u_prev = u_start;\n",
         "    {\n        const uint32_t *none = NULL;\n        inst->row = *none;\n    }\n"
         "    inst->u_prev = u_start;\n")


def _at(r: ToolResult, rule: str) -> list[tuple[str, int]]:
    return [(f.file, f.line) for f in r.findings if f.rule == rule]


def test_a_null_dereference_is_found_by_both(folders, tmp_path):
    need_tool("clang-tidy-19")
    need_tool("gcc")
    c_dir, line = _inject(folders, tmp_path, *_NULL)
    deref = (f"{PREFIX}.c", line + 2)
    tidy = run_clang_tidy(c_dir)
    assert _at(tidy, "clang-analyzer-core.NullDereference") == [deref], _report(tidy)
    assert not tidy.passed
    gcc = run_gcc_analyzer(c_dir)
    assert _at(gcc, "-Wanalyzer-null-dereference") == [deref], _report(gcc)  # seen at -O0 only
    assert not gcc.passed


def test_writes_past_the_end_are_found(folders, tmp_path):
    need_tool("clang-tidy-19")
    need_tool("gcc")
    # A constant index one past the output history: clang's array-bounds check, in clang-tidy.
    c_dir, line = _inject(folders, tmp_path, "    inst->r_prev = y_start;\n",
                          "    inst->r_prev = y_start;\n    inst->yh[CLUTCH_GPC_GS_N_Y] = y_start;\n")
    tidy = run_clang_tidy(c_dir)
    assert _at(tidy, "clang-diagnostic-array-bounds") == [(f"{PREFIX}.c", line + 1)], _report(tidy)
    # A loop bound off by one: gcc at -O2 (value ranges), where -O0 and clang-tidy see nothing.
    shutil.rmtree(c_dir)
    loop = f"    for (i = 0u; i < {PREFIX.upper()}_N_Y; ++i) {{\n        inst->yh[i] = y_start;"
    c_dir, line = _inject(folders, tmp_path, loop, loop.replace(" < ", " <= "))
    gcc = run_gcc_analyzer(c_dir)
    assert f"{PREFIX}.c" in {f.file for f in gcc.findings} and not gcc.passed, _report(gcc)
    assert {f.rule for f in gcc.findings} & {"-Warray-bounds", "-Waggressive-loop-optimizations"}, _report(gcc)
    assert all(f.line in (line, line + 1) for f in gcc.findings), _report(gcc)


# --- without the tools ------------------------------------------------------------------

def test_the_readability_exclusions_are_the_three_justified_ones():
    excluded = [c[1:] for c in TIDY_CHECKS if c.startswith("-") and c != "-*"]
    assert excluded == ["readability-identifier-length", "readability-magic-numbers",
                        "readability-uppercase-literal-suffix"]
    assert TIDY_CHECKS[:6] == ("-*", "clang-diagnostic-*", "bugprone-*", "cert-*", "clang-analyzer-*",
                               "readability-*")


def test_parsers(tmp_path):
    text = (f"{tmp_path}/a.c:12:5: warning: Dereference of null pointer [clang-analyzer-core.NullDereference]\n"
            "   12 |     x = *p;\n"
            f"{tmp_path}/a.c:12:5: note: Dereference of null pointer\n"
            f"{tmp_path}/a.h:3:1: error: unknown type name 'foo' [clang-diagnostic-error]\n")
    assert parse_clang_tidy(text, tmp_path) == [
        Finding("a.c", 12, "clang-analyzer-core.NullDereference", "Dereference of null pointer", 5),
        Finding("a.h", 3, "clang-diagnostic-error", "unknown type name 'foo'", 1)]
    js = ('[{"kind": "warning", "message": "dereference of NULL \'p\'", "option": "-Wanalyzer-null-dereference", '
          f'"locations": [{{"caret": {{"file": "{tmp_path}/a.c", "line": 7, "column": 3}}}}], "children": []}}, '
          '{"kind": "note", "message": "n", "locations": []}]\n[]\n')
    assert parse_gcc_json(js, tmp_path) == [Finding("a.c", 7, "-Wanalyzer-null-dereference",
                                                    "dereference of NULL 'p'", 3)]
