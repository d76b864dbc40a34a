"""Per-row R terms: the step's products stop at a row's last nonzero R, in the C and in every twin.

The decision for a calibration: the padding after a row's last nonzero R is
not read by the step (the term counts are part of the code, not of the
table), so a value written there has no effect; the A2L marks that padding
READ_ONLY, and the image check names such a value as padding the step does
not read.
"""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from tools import build_m4f_image, need_tool

from codegen.base.config import load_config
from codegen.cli import main
from codegen.design.rst_table import RstTable, r_terms
from codegen.emit.build import render_files
from codegen.law.gpc import GpcController
from codegen.law.gpc_batch import BatchGpcController
from verify.binding.cbuild import build_module
from verify.binding.twin import CBinding, detect_variants, make_twin
from verify.regression.image import check_image
from verify.sil.loop import make_plant, run_sil
from verify.sil.scenarios import default_scenarios

ROOT = Path(__file__).resolve().parents[1]
CFG = ROOT / "configs" / "dq250.toml"
BUILD_ROOT = ROOT / "build" / "cffi"


def test_the_default_design_has_d_plus_one_r_terms_in_row_d():
    files = render_files(load_config(CFG), analyse=False)
    c = files["clutch_gpc.c"]
    counts = re.search(r"n_r_of_row\[CLUTCH_GPC_N_DELAYS\] = \{ ([0-9u, ]+) \};", c)[1]
    assert counts == ", ".join(f"{d + 1}u" for d in range(13))
    block = c[c.index("const uint16_t n_r = n_r_of_row[inst->row];"):]
    block = block[:block.index("\n    }\n")]
    # R[1] for every row, then R[i + 1] only where the row has more than i terms, in order.
    terms = re.findall(r"(?:if \(n_r > (\d+)u\) \{\s*)?acc = clutch_gpc_sub\(acc, clutch_gpc_mul\(coef->r\[(\d+)\]", block)
    assert terms == [("", "0")] + [(str(i), str(i)) for i in range(1, 13)]


def test_a_skipped_term_is_skipped_alike_in_the_scalar_and_the_array_twin():
    """-0.0 padding times +0 is -0; acc = -0 minus it would be +0. Skipped, acc and u stay -0 (both twins)."""
    table = RstTable(d=(0,), R=((1.0, 0.5, -0.0),), S=((0.25,),), T=(1.0,))
    assert r_terms([row[1:] for row in table.R]) == (1,)
    for dtype in (np.float32, np.float64):
        c = GpcController(table, u_min=0.0, u_max=10.0, scheduled=False, dtype=dtype)
        c.reset(-0.0, 0.0)
        u = c.step(0.0, 0, True, -0.0)
        assert np.signbit(u)  # T·(-0) - S·0 - R[1]·0 = -0, and u_prev (-0) + (-0) = -0
        # The check can fail: with the padding multiplied, -0 - (-0·0) is +0, and so is u.
        t, s, r1, pad = (dtype(v) for v in (1.0, 0.25, 0.5, -0.0))
        full = (((t * dtype(-0.0)) - s * dtype(0.0)) - r1 * dtype(0.0)) - pad * dtype(0.0)
        assert not np.signbit(dtype(-0.0) + full)
        b = BatchGpcController(c, 3)
        b.reset(-0.0, 0.0)
        ub = b.step(np.zeros(3, dtype), np.zeros(3, np.uint16), np.ones(3, bool), np.full(3, -0.0, dtype))
        assert np.signbit(ub).all()


def test_the_array_twin_with_rows_of_different_counts_is_the_scalar_twin():
    cfg = load_config(CFG)
    twin = make_twin(cfg, cfg.codegen.method, "float32")
    m = 13
    batch = BatchGpcController(twin, m)
    scalars = [make_twin(cfg, cfg.codegen.method, "float32") for _ in range(m)]
    rng = np.random.default_rng(7)
    batch.reset()
    for s in scalars:
        s.reset()
    for k in range(300):
        tau = np.array([(i + k // 50) % 7 for i in range(m)], dtype=np.uint16)  # each column its own rows
        y = rng.normal(0.0, 0.02, m).astype(np.float32)
        r = np.full(m, 0.01, np.float32)
        ub = batch.step(y, tau, np.ones(m, bool), r)
        us = np.array([s.step(y[i], int(tau[i]), True, r[i]) for i, s in enumerate(scalars)], dtype=np.float32)
        assert np.array_equal(ub.view(np.uint32), us.view(np.uint32)), k
    assert len(set(batch.row.tolist())) > 3


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    need_tool()
    cfg = load_config(CFG)
    return cfg, render_files(cfg, analyse=False)


def _run_with_table(cfg, files, tmp: Path, edit):
    for name, text in files.items():
        (tmp / name).write_text(edit(text) if name == "clutch_gpc_tables.c" else text)
    v = detect_variants(tmp, cfg)[0]
    b = CBinding(build_module(tmp, build_root=BUILD_ROOT), v.prefix, v.numeric_type)
    (sc,) = default_scenarios(cfg, long_n=0, only=("prbs",), scale=0.2)
    return run_sil(b, make_twin(cfg, v.method, v.numeric_type), make_plant(cfg), sc, u0=0.0, y0=0.0)


def _set_r(text: str, row: int, j: int, literal: str) -> str:
    """The tables.c text with R[j + 1] of ``row`` (its j-th R value) replaced by ``literal``."""
    start = text.index(f"/* row {row}: d = {row} */")
    r_at = text.index("{ /* R[1..] */", start)
    end = text.index("},", r_at)
    values = re.findall(r"-?0x[0-9a-fp.+-]+f?|-?\d+", text[r_at + len("{ /* R[1..] */"):end])
    values[j] = literal
    lines = [", ".join(values[i:i + 4]) for i in range(0, len(values), 4)]
    body = "\n" + "".join(f"                {ln},\n" for ln in lines) + "            "
    return text[:r_at + len("{ /* R[1..] */")] + body + text[end:]


def test_a_calibrated_padding_slot_has_no_effect_on_the_c(rendered, tmp_path):
    """Row 3 has R[1..4]; a large R[6] in its padding changes no output bit (the twin has the design's zero)."""
    cfg, files = rendered
    (tmp_path / "pad").mkdir()
    run = _run_with_table(cfg, files, tmp_path / "pad", lambda t: _set_r(t, 3, 5, "0x1p-1f"))
    assert run.bit_exact
    assert 3 in set(run.outputs["row"].tolist())  # the row was used


def test_the_same_value_in_a_term_the_row_multiplies_is_seen(rendered, tmp_path):
    """The check can fail: R[4] of row 3 (multiplied) changed the same way makes the C differ from the twin."""
    cfg, files = rendered
    (tmp_path / "used").mkdir()
    run = _run_with_table(cfg, files, tmp_path / "used", lambda t: _set_r(t, 3, 3, "0x1p-1f"))
    assert not run.bit_exact


def test_the_a2l_marks_the_padding_read_only_and_keeps_every_byte_described(tmp_path):
    out = tmp_path / "t.a2l"
    assert main(["a2l", "--config", str(CFG), "--out", str(out)]) == 0
    text = out.read_text()
    blocks = re.findall(r"/begin CHARACTERISTIC (\S+) .*?/end CHARACTERISTIC", text, re.S)
    bodies = dict(zip(blocks, re.findall(r"/begin CHARACTERISTIC \S+ (.*?)/end CHARACTERISTIC", text, re.S)))
    ro = sorted(n for n, body in bodies.items() if "READ_ONLY" in body)
    assert ro == sorted(f"clutch_gpc_tables.rows[{d}].r[{d + 1}]" for d in range(12))
    assert "FIX_AXIS_PAR_DIST 1 1 4" in bodies["clutch_gpc_tables.rows[3].r"]
    assert "FIX_AXIS_PAR_DIST 5 1 9" in bodies["clutch_gpc_tables.rows[3].r[4]"]
    assert "READ_ONLY" not in bodies["clutch_gpc_tables.rows[12].r"]
    proc = subprocess.run([need_tool("a2ltool"), str(out), "--check", "--strict"], capture_output=True, text=True)
    assert proc.returncode == 0 and "No problems found" in proc.stdout


@pytest.fixture(scope="module")
def image(tmp_path_factory) -> Path:
    return build_m4f_image(tmp_path_factory)


def test_the_image_check_names_a_value_in_the_padding_as_not_read(image, tmp_path):
    cfg = load_config(CFG)
    rep0 = check_image(cfg, image)
    patched = tmp_path / "patched.elf"
    shutil.copy(image, patched)
    blob = bytearray(patched.read_bytes())
    # The table's file offset: the design's first values (u_min, u_max) found as bytes.
    head = struct.pack("<4f", 0.0, 12.0, 0.0, 0.0)
    offset = bytes(blob).index(head)
    index = 4 + 3 * 17 + 1 + 3 + 5  # rows[3].r[5]: R[6] of d = 3, padding
    struct.pack_into("<f", blob, offset + 4 * index, 0.5)
    patched.write_bytes(bytes(blob))
    rep = check_image(cfg, patched)
    assert rep0.ok and not rep.ok
    assert [(d.name, d.read) for d in rep.diffs] == [("rows[3].r[5] (d = 3)", False)]
    assert "padding after a row's last nonzero R, which the step does not read" in rep.summary()
    assert rep.stability[0].stable  # the loop the C runs: the design's row


def test_table_coverage_counts_the_padding_apart():
    """143 multiplied nonzero coefficients (T 13, S 39, R 1 + 2 + ... + 13) and 78 padding slots never read."""
    from verify.coverage.tables import table_coverage
    from codegen.design.methods import design_method

    cfg = load_config(CFG)
    md = design_method(cfg, cfg.codegen.method, check=False, analyse=False)
    cov = table_coverage(md.table, "float32", cfg.actuator.u_min, cfg.actuator.u_max, runs=[])
    assert cov.coefficients_total == 13 + 39 + 91 and cov.not_read == 78
