"""Tests for codegen.emit.context: hex-float literals, name validation, the context and the templates."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen import __version__
from codegen.emit.build import render_files
from codegen.base.config import load_config
from codegen.design.methods import METHODS, design_method
from codegen.base.cnames import RenderError, check_prefix, file_names
from codegen.emit.context import VariantDesign, c_real, c_real_literal, render_context, render_variant

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
LITERAL = re.compile(r"-?0x[0-9a-f]+(?:\.[0-9a-f]+)?p[+-]\d+f?")


@functools.lru_cache(maxsize=None)
def _cfg(numeric_type: str = "float32"):
    cfg = load_config(CONFIG)
    return dataclasses.replace(cfg, codegen=dataclasses.replace(cfg.codegen, numeric_type=numeric_type))


@functools.lru_cache(maxsize=None)
def _files(method: str, numeric_type: str) -> dict:
    return render_files(_cfg(numeric_type), method, analyse=False)


# --- literals -----------------------------------------------------------------

def test_literal_examples():
    assert c_real_literal(12.0, "float32") == "0x1.8p+3f"
    assert c_real_literal(12.0, "float64") == "0x1.8p+3"
    assert c_real_literal(0.0, "float32") == "0x0p+0f"
    assert c_real_literal(-0.0, "float64") == "-0x0p+0"
    assert c_real_literal(1.0, "float64") == "0x1p+0"
    assert c_real_literal(0.1, "float32") == "0x1.99999ap-4f"
    assert c_real_literal(5e-324, "float64") == "0x0.0000000000001p-1022"
    assert c_real([1.0, -2.0], "float32") == "0x1p+0f, -0x1p+1f"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers_are_refused(bad):
    with pytest.raises(RenderError, match="non-finite"):
        c_real_literal(bad, "float64")


def test_float32_overflow_is_refused():
    with pytest.raises(RenderError, match="overflows float32"):
        c_real_literal(1e39, "float32")


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_float64_literals_parse_back_exactly(x):
    lit = c_real_literal(x, "float64")
    assert LITERAL.fullmatch(lit)
    back = float.fromhex(lit)
    assert back == x and math.copysign(1.0, back) == math.copysign(1.0, x)


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-3.4e38, max_value=3.4e38))
def test_float32_literals_are_the_rounded_value_exactly(x):
    lit = c_real_literal(x, "float32")
    assert lit.endswith("f") and LITERAL.fullmatch(lit)
    want = np.float32(x)
    back = float.fromhex(lit[:-1])
    assert np.float32(back) == want and back == float(want)
    assert np.asarray([back], np.float32).view(np.uint32)[0] == np.asarray([want]).view(np.uint32)[0]


# --- names --------------------------------------------------------------------

@pytest.mark.parametrize("name", [
    "int", "static", "_Bool", "bool", "1abc", "9", "", "clütch", "ĉ", "x;system(\"\")", "x y", "x-y",
    "_clutch", "clutch_", "a__b", "isready", "tolerant", "strength", "memo_gpc", "wcsx", "int_gpc",
    "uint8", "atomic_x", "thrd_x", "foo_tables", "FOO_TABLES", "x" * 25, "x\n", "x/*", "x\x00",
])
def test_bad_prefixes_are_rejected(name):
    with pytest.raises(RenderError, match="prefix"):
        check_prefix(name)


@pytest.mark.parametrize("name", ["clutch_gpc", "ecu_gpc", "engine", "a", "To_gpc", "Gpc1", "x" * 24, "tables"])
def test_good_prefixes_are_accepted(name):
    check_prefix(name)


def test_a_prefix_too_long_for_every_external_name_is_rejected():
    md = design_method(_cfg(), "average", check=False, analyse=False)
    kw = dict(method="average", scheduled=False, numeric_type="float32", u_min=0.0, u_max=12.0, u0=0.0,
              y0=0.0, window=10, tau_source="message", d_min=0, d_max=12, lam=1e-4)
    render_context(VariantDesign(md.table, prefix="x" * 24, **kw))
    with pytest.raises(RenderError, match="at most 24 characters"):
        render_context(VariantDesign(md.table, prefix="x" * 24 + "_avg", **kw))  # as `--all` would name it


def test_prefix_is_validated_when_rendering():
    with pytest.raises(RenderError, match="C keyword"):
        render_files(_cfg(), "average", prefix="double", analyse=False)
    with pytest.raises(RenderError):
        render_files(_cfg(), "average", prefix='x;system("")', analyse=False)


# --- rendered files -----------------------------------------------------------

def _expected_numbers(method: str, numeric_type: str) -> list[float]:
    """u_min, u_max, u0, y0, then per row T, S..., R[1..], rounded as the C must hold them."""
    cfg = _cfg(numeric_type)
    t = design_method(cfg, method, check=False, analyse=False).table
    vals = [cfg.actuator.u_min, cfg.actuator.u_max, cfg.model.u0, cfg.model.y0]
    for T, S, R in zip(t.T, t.S, t.R):
        vals += [T, *S, *R[1:]]
    if numeric_type == "float32":
        return [float(np.float32(v)) for v in vals]
    return [float(v) for v in vals]


@pytest.mark.parametrize("numeric_type", ["float32", "float64"])
@pytest.mark.parametrize("method", METHODS)
def test_every_coefficient_parses_back_to_the_design_value(method, numeric_type):
    files = _files(method, numeric_type)
    assert list(files) == list(file_names("clutch_gpc"))
    tables = files["clutch_gpc_tables.c"]
    body = tables[tables.index("clutch_gpc_tables = {"):]
    body = re.sub(r"/\*.*?\*/", "", body, flags=re.S)
    lits = LITERAL.findall(body)
    suffix = numeric_type == "float32"
    assert all(lit.endswith("f") == suffix for lit in lits)
    got = [float.fromhex(lit.rstrip("f")) for lit in lits]
    want = _expected_numbers(method, numeric_type)
    assert len(got) == len(want)
    assert np.array_equal(np.asarray(got).view(np.uint64), np.asarray(want).view(np.uint64))
    # No other number form anywhere in the initializer.
    rest = LITERAL.sub("", body)
    assert not re.search(r"\d\.\d|\de[+-]?\d", rest)


@pytest.mark.parametrize("numeric_type", ["float32", "float64"])
@pytest.mark.parametrize("method", METHODS)
def test_files_follow_the_c_discipline(method, numeric_type):
    files = _files(method, numeric_type)
    allowed = {"<stdint.h>", "<stdbool.h>", "<stddef.h>", '"clutch_gpc.h"', '"clutch_gpc_tables.h"'}
    for name, text in files.items():
        code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
        assert set(re.findall(r"#include\s+(\S+)", code)) <= allowed, name
        for bad in ("malloc", "free(", "math.h", "static int", "float.h", "printf", "goto"):
            assert bad not in code, (name, bad)
        assert all(ord(c) < 128 for c in text), name
        assert "\t" not in text and text.endswith("\n") and not text.endswith("\n\n")
        # No file-scope mutable object: every file-scope definition is const or a function.
        for line in code.splitlines():
            if re.match(r"(static\s+)?[A-Za-z_][\w ]*\s+\w+\s*(\[.*\])?\s*=", line):
                assert "const" in line, (name, line)
    h = files["clutch_gpc.h"]
    real = "float" if numeric_type == "float32" else "double"
    assert f"typedef {real} clutch_gpc_real_t;" in h
    assert "#if defined(__FLT_EVAL_METHOD__) && (__FLT_EVAL_METHOD__ != 0)" in h
    assert "#if defined(__FAST_MATH__)" in h and "-ffp-contract=off" in h
    for macro in ("N_DELAYS", "N_DU", "N_Y", "WINDOW", "D_MIN", "D_MAX", "STATUS_SATURATED"):
        assert f"#define CLUTCH_GPC_{macro} " in h
    # Doxygen on every public function parameter.
    for fn, params in (("init", ["inst"]), ("reset", ["inst", "u0", "y0"]), ("step", ["inst", "in", "out"])):
        doc = h[: h.index(f"void clutch_gpc_{fn}(")].rsplit("/**", 1)[1]
        for p in params:
            assert re.search(rf"@param\[(in|out|in,out)\] {p} ", doc), (fn, p)


def test_provenance_names_the_tool_and_design_hash_and_no_date():
    files = _files("gain_scheduled", "float32")
    digests = set()
    for name, text in files.items():
        first = text.splitlines()[0]
        m = re.fullmatch(rf"/\* {re.escape(name)}: generated by codegen {re.escape(__version__)} "
                         r"from design sha256:([0-9a-f]{64})", first)
        assert m, first
        digests.add(m.group(1))
        assert not re.search(r"\b(19|20)\d\d-\d\d-\d\d\b|\d\d:\d\d:\d\d", text)
    assert len(digests) == 1
    # The hash is of the design: another prefix keeps it, another number changes it.
    other = render_files(_cfg(), "gain_scheduled", prefix="ecu_gpc", analyse=False)
    assert digests.pop() in other["ecu_gpc.h"].splitlines()[0]
    cfg2 = dataclasses.replace(_cfg(), actuator=dataclasses.replace(_cfg().actuator, u_max=11.0))
    assert files["clutch_gpc.h"].splitlines()[0] != render_files(cfg2, analyse=False)["clutch_gpc.h"].splitlines()[0]


def test_variants_differ_only_where_the_method_does():
    gs = _files("gain_scheduled", "float32")["clutch_gpc.c"]
    avg = _files("average", "float32")["clutch_gpc.c"]
    assert "window_estimate" in gs and "window_estimate" not in avg
    assert "inst->row = 0u;" in avg


def _declared(header: str, names: dict):
    """(integer macros in order, {struct: [(name, type, count, comment)]}) read back from a rendered header."""
    macros = [(m.group(1), int(m.group(2))) for m in re.finditer(r"^#define (\w+) (\d+)u$", header, re.M)]
    values = dict(macros)
    structs = {}
    for key in ("instance_t", "out_t"):
        m = re.search(r"^typedef struct \{\n((?:[^}\n]*\n)*?)\} " + re.escape(names[key]) + ";$", header, re.M)
        assert m is not None, key
        fields = []
        for line in m.group(1).rstrip("\n").splitlines():
            f = re.match(r"\s+(\w+) (\w+)(?:\[(\w+)\])?;\s*/\*\*< (.*?) \*/\s*\Z", line)
            assert f is not None, line
            ctype = "real" if f.group(1) == names["real_t"] else f.group(1)
            count = None if f.group(3) is None else values[f.group(3)]
            fields.append((f.group(2), ctype, count, f.group(4)))
        structs[key] = fields
    return macros, structs


@pytest.mark.parametrize("numeric_type", ["float32", "float64", "fixed"])
def test_the_context_layout_is_what_the_rendered_header_declares(numeric_type):
    """The A2L describes the C from ctx["layout"]: it must be the header's macros, bits and members exactly."""
    from codegen.emit.build import typed_variants, variant_context

    cfg = _cfg(numeric_type)
    for method, prefix, nt in typed_variants(cfg, True, numeric_type):
        ctx = variant_context(cfg, method, prefix, numeric_type=nt, analyse=False)
        lay, names = ctx["layout"], ctx["names"]
        macros, structs = _declared(render_variant(ctx)[ctx["files"]["h"]], names)
        assert list(lay.constants) == macros, prefix
        status = prefix.upper() + "_STATUS_"
        assert list(lay.status_bits) == sorted((v, k[len(status):]) for k, v in macros if k.startswith(status))
        for key, fields in (("instance_t", lay.instance), ("out_t", lay.outputs)):
            assert [(f.name, f.ctype, f.count, f.doc) for f in fields] == structs[key], (prefix, key)


def test_strict_undefined_turns_a_missing_value_into_an_error():
    md = design_method(_cfg(), "average", check=False, analyse=False)
    ctx = render_context(VariantDesign(md.table, method="average", scheduled=False, prefix="clutch_gpc",
                                       numeric_type="float32", u_min=0.0, u_max=12.0, u0=0.0, y0=0.0, window=10,
                                       tau_source="message", d_min=0, d_max=12, lam=1e-4))
    del ctx["n_du"]
    with pytest.raises(RenderError, match="n_du"):
        render_variant(ctx)


_RENDER_SCRIPT = """
import hashlib, json, sys
from codegen.emit.build import render_all
from codegen.base.config import load_config
cfg = load_config(sys.argv[1])
files = render_all(cfg, True, analyse=False)
print(json.dumps({n: hashlib.sha256(t.encode()).hexdigest() for n, t in files.items()}))
"""


def test_output_is_byte_identical_across_processes_and_hash_seeds():
    procs = []
    for seed in ("1", "4242"):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        procs.append(subprocess.Popen([sys.executable, "-c", _RENDER_SCRIPT, str(CONFIG)], cwd=ROOT, env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        outs.append(json.loads(out))
    assert outs[0] == outs[1] and len(outs[0]) == 20  # four methods and the fixed-point variant × four files
    from codegen.emit.build import render_all
    here = {n: hashlib.sha256(t.encode()).hexdigest() for n, t in render_all(load_config(CONFIG), True,
                                                                             analyse=False).items()}
    assert here == outs[0]
