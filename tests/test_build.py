"""Tests for codegen.emit.build and `codegen build`: strict compiles, atomic writes, the drift check."""

from __future__ import annotations

import dataclasses
import functools
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from tools import need_tool

import codegen.emit.build as build_mod
from codegen.emit.build import build, check, render_all, variants
from codegen.cli import main
from codegen.base.config import load_config
from codegen.base.cnames import RenderError
from codegen.emit.context import render_variant

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
STRICT = ["-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion",
          "-Wdouble-promotion", "-Wshadow", "-Wcast-qual", "-Wfloat-equal", "-Werror"]


@functools.lru_cache(maxsize=None)
def _cfg(numeric_type: str = "float32"):
    cfg = load_config(CONFIG)
    return dataclasses.replace(cfg, codegen=dataclasses.replace(cfg.codegen, numeric_type=numeric_type))


@functools.lru_cache(maxsize=None)
def _all(numeric_type: str) -> dict:
    return render_all(_cfg(numeric_type), True, analyse=False)


# Two instances of every variant side by side in one program.
_MAIN = r"""
#include <stdio.h>
#include "clutch_gpc_gs.h"
#include "clutch_gpc_avg.h"
#include "clutch_gpc_id.h"
#include "clutch_gpc_buf.h"

#define RUN(P, inst, k, out) do { \
        P##_in_t in_; \
        in_.y = (P##_real_t)(k % 7) * (P##_real_t)0.001f; in_.tau = (uint16_t)(k % 5); \
        in_.new_measurement = (k % 3) != 0; in_.r = (P##_real_t)0.01f; \
        P##_step(&inst, &in_, &out); \
    } while (0)

int main(void)
{
    clutch_gpc_gs_instance_t g1, g2;
    clutch_gpc_avg_instance_t a1, a2;
    clutch_gpc_id_instance_t i1, i2;
    clutch_gpc_buf_instance_t b1;
    clutch_gpc_buf_out_t bo;
    clutch_gpc_gs_out_t go;
    clutch_gpc_avg_out_t ao;
    clutch_gpc_id_out_t io;
    unsigned k;
    clutch_gpc_gs_init(&g1); clutch_gpc_gs_init(&g2);
    clutch_gpc_avg_init(&a1); clutch_gpc_avg_init(&a2);
    clutch_gpc_id_init(&i1); clutch_gpc_id_init(&i2);
    clutch_gpc_buf_init(&b1);
    for (k = 0u; k < 1000u; ++k) {
        RUN(clutch_gpc_gs, g1, k, go); RUN(clutch_gpc_avg, a1, k, ao); RUN(clutch_gpc_id, i1, k, io);
        RUN(clutch_gpc_buf, b1, k, bo);
        if (go.u < (clutch_gpc_gs_real_t)0.0f || ao.row != 0u || io.delay != CLUTCH_GPC_ID_D_ROW0
                || bo.delay != CLUTCH_GPC_BUF_D_ROW0) {
            return 1;
        }
    }
    clutch_gpc_gs_reset(&g2, (clutch_gpc_gs_real_t)1.0f, (clutch_gpc_gs_real_t)0.0f);
    (void)a2; (void)i2;
    printf("gs %u %u avg %u id %u\n", (unsigned)go.row, (unsigned)go.status, (unsigned)ao.delay,
           (unsigned)io.delay);
    return g2.row == CLUTCH_GPC_GS_N_DELAYS - 1u ? 0 : 2;
}
"""


@pytest.mark.parametrize("numeric_type", ["float32", "float64"])
@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_every_variant_compiles_warning_free_and_links_side_by_side(tmp_path, compiler, numeric_type):
    cc = need_tool(compiler)
    for name, text in _all(numeric_type).items():
        (tmp_path / name).write_text(text)
    (tmp_path / "main.c").write_text(_MAIN)
    sources = sorted(str(p) for p in tmp_path.glob("clutch_gpc_*.c"))
    assert len(sources) == 10  # four methods and the fixed-point variant, two .c each
    exe = tmp_path / "prog"
    proc = subprocess.run([cc, *STRICT, "-I", str(tmp_path), *sources, str(tmp_path / "main.c"), "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=30)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.startswith("gs ") and " avg 6 id 0" in run.stdout


@pytest.mark.parametrize("flag", ["-ffast-math", "-Ofast"])
def test_the_header_refuses_fast_math(tmp_path, flag):
    cc = need_tool("gcc")
    for name, text in _all("float32").items():
        (tmp_path / name).write_text(text)
    proc = subprocess.run([cc, *STRICT, flag, "-c", str(tmp_path / "clutch_gpc_gs.c"), "-o", os.devnull],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "must not be compiled with -ffast-math" in proc.stderr


def test_variants_are_named_after_the_method():
    cfg = _cfg()
    assert variants(cfg) == [("gain_scheduled", "clutch_gpc")]
    assert variants(cfg, True) == [("gain_scheduled", "clutch_gpc_gs"), ("average", "clutch_gpc_avg"),
                                   ("identification", "clutch_gpc_id"), ("buffered", "clutch_gpc_buf")]


# --- writing and checking --------------------------------------------------------

def test_build_then_check_is_clean_and_a_one_character_change_shows(tmp_path):
    out = tmp_path / "gen"
    written = build(_cfg(), out, analyse=False).paths
    assert [p.name for p in written] == ["clutch_gpc.h", "clutch_gpc.c", "clutch_gpc_tables.h",
                                         "clutch_gpc_tables.c", "MISRA_DEVIATIONS.md"]
    assert check(_cfg(), out, analyse=False) == ""
    p = out / "clutch_gpc_tables.c"
    text = p.read_text()
    i = text.index("0x1.8p+3f")  # u_max
    p.write_text(text[:i] + "0x1.9p+3f" + text[i + 9:])
    diff = check(_cfg(), out, analyse=False)
    assert diff.startswith(f"--- {p.as_posix()}\n+++ {p.as_posix()}\n")
    assert "\n-    0x1.9p+3f, /* u_max */\n+    0x1.8p+3f, /* u_max */\n" in diff
    # A missing file and a stale generated file show too; a foreign file does not.
    (out / "clutch_gpc.h").unlink()
    shutil.copy(out / "clutch_gpc.c", out / "old_prefix.c")
    (out / "README.txt").write_text("mine\n")
    (out / "user.c").write_text("int x;\n")
    diff = check(_cfg(), out, analyse=False)
    assert "--- /dev/null\n" in diff and "+++ /dev/null" in diff and "old_prefix.c" in diff
    assert "user.c" not in diff and "README" not in diff


def test_cli_check_exit_status_and_diff(tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["build", "--config", str(CONFIG), "--out", str(out)]) == 0
    assert main(["build", "--config", str(CONFIG), "--out", str(out), "--check"]) == 0
    capsys.readouterr()
    p = out / "clutch_gpc.c"
    p.write_text(p.read_text().replace("acc = ", "acc  = ", 1))
    assert main(["build", "--config", str(CONFIG), "--out", str(out), "--check"]) == 1
    cap = capsys.readouterr()
    assert "\n-    /* 5. acc  = T r" in cap.out and "\n+    /* 5. acc = T r" in cap.out
    assert "differs" in cap.err and "codegen build" in cap.err
    # --all writes the four variants and the fixed-point one; --check --all sees them as current.
    assert main(["build", "--config", str(CONFIG), "--out", str(tmp_path / "all"), "--all"]) == 0
    assert main(["build", "--config", str(CONFIG), "--out", str(tmp_path / "all"), "--all", "--check"]) == 0
    assert len(list((tmp_path / "all").glob("clutch_gpc_*"))) == 20  # and the fixed-point variant


def test_cli_errors_are_one_line_with_exit_status_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(CONFIG.read_text().replace('prefix = "clutch_gpc"', 'prefix = "foo_tables"'))
    assert main(["build", "--config", str(bad), "--out", str(tmp_path / "gen")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"codegen: error: {bad}: codegen.prefix: prefix 'foo_tables' ends with '_tables'")
    assert not (tmp_path / "gen").exists()
    long = tmp_path / "long.toml"
    long.write_text(CONFIG.read_text().replace('prefix = "clutch_gpc"', 'prefix = "' + "p" * 22 + '"'))
    assert main(["build", "--config", str(long), "--out", str(tmp_path / "gen"), "--all"]) == 2
    assert "at most 24 characters" in capsys.readouterr().err


def test_a_render_error_leaves_the_output_folder_unchanged(tmp_path, monkeypatch):
    out = tmp_path / "gen"
    build(_cfg(), out, analyse=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # A broken template (an undefined name, caught by StrictUndefined) for the
    # last file of the second variant: the first variant rendered fine.
    broken = tmp_path / "templates"
    shutil.copytree(ROOT / "templates", broken)
    t = broken / "gpc_tables.c.j2"
    t.write_text(t.read_text().replace("{{ row.t | c_real }}", "{{ row.no_such_field | c_real }}"))
    calls = []

    def flaky(ctx, template_dir=None):
        calls.append(ctx["prefix"])
        return render_variant(ctx, broken if len(calls) == 2 else ROOT / "templates")

    monkeypatch.setattr(build_mod, "render_variant", flaky)
    with pytest.raises(RenderError, match="no_such_field"):
        build(_cfg(), out, all_variants=True, analyse=False)
    assert calls == ["clutch_gpc_gs", "clutch_gpc_avg"]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_committed_generated_c_is_current():
    """What CI's `codegen build --check` enforces: generated_c/ is what the code emits."""
    gen = ROOT / "generated_c"
    if not (gen / "clutch_gpc.h").is_file():
        pytest.fail("generated_c/ is missing: run `codegen build` and commit it")
    assert check(load_config(CONFIG), gen) == ""
