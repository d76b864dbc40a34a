"""End-to-end tests of ``codegen verify`` and verify.suite: what is verified, exit statuses, reports, golden vectors."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from tools import have_tool, need_tool, paper_identified

from codegen.emit.build import render_all, render_files
from codegen.cli import main
from codegen.base.config import load_config
from verify.regression.golden import GOLDEN_DIR, golden_path, read_golden
from verify.report import summary_table
from verify.suite import VerifyOptions, verify_c_dir
from verify.binding.twin import detect_variants, interface_problems

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "dq250.toml"
IDENT = ROOT / "configs" / "dq250_identified.toml"
GENERATED = ROOT / "generated_c"
BUILD_ROOT = ROOT / "build" / "cffi"


def _write(files: dict[str, str], out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (out / name).write_text(text)
    return out


def _quick(cfg, c_dir, **kw):
    kw = {"arm": "off", "long_n": 0, "scale": 0.2, "build_root": BUILD_ROOT, **kw}
    return verify_c_dir(cfg, c_dir, VerifyOptions(**kw))


def test_default_command_verifies_generated_c_with_the_long_run(tmp_path, capsys):
    """The one long run: `codegen verify` on generated_c/ (ARX plant), >= 100,000 samples, every check."""
    need_tool("cc")
    arm = have_tool("arm-linux-gnueabihf-gcc") and have_tool("qemu-arm")
    out = tmp_path / "report"
    argv = ["verify", "--c-dir", str(GENERATED), "--out", str(out), "--config", str(PAPER)]
    if not arm:
        argv += ["--arm", "off"]
    status = main(argv)
    text = capsys.readouterr().out
    assert status == 0, text
    head = text.splitlines()[0]
    for col in ("scenario", "samples", "bit-exact", "design", "saturated", "checked on"):
        assert col in head
    data = json.loads((out / "verify_report.json").read_text())
    assert data["ok"] and data["exit_status"] == 0 and data["plant"] == "arx"
    # The assurance section: every static tool ran clean (deviations documented), every property proved.
    a = data["assurance"]
    assert a["ok"] and not a["failures"] and {t["tool"] for t in a["tools"]} == {"cppcheck-misra", "clang-tidy", "gcc-fanalyzer"}
    assert all(t["counts"]["undocumented"] == 0 and t["passed"] for t in a["tools"])
    assert [p["proved"] for p in a["proofs"]] == [True] and a["proofs"][0]["counts"]["alarms"] == 0
    assert "## Assurance" in (out / "verify_report.md").read_text()
    (v,) = data["variants"]
    assert (v["prefix"], v["method"], v["numeric_type"]) == ("clutch_gpc", "gain_scheduled", "float32")
    scs = {s["scenario"]: s for s in v["scenarios"]}
    assert scs["long"]["samples"] >= 100_000 and scs["long"]["ran"] == scs["long"]["samples"]
    assert all(s["bit_exact"] and s["ok"] for s in scs.values())
    assert all(s["per_step_vs_design"]["violations"] == 0 for s in scs.values())
    assert scs["saturation"]["saturated"] > 0
    assert v["golden"]["ok"] and v["golden"]["samples"] > 0
    if arm:
        assert all(s["checked_on"] == "host+ARM" for s in scs.values())
    lti = [c for s in scs.values() for c in s["closed_loop"] if c["bound_du"] is not None]
    assert {c["a"] for c in lti} == {"C float32", "C float64"} and all(c["ok"] for c in lti)
    md = (out / "verify_report.md").read_text()
    assert "Result: **PASS**" in md and "| long | 100000 | yes |" in md


def test_every_variant_and_both_types_of_an_all_build(tmp_path):
    need_tool("cc")
    cfg = load_config(PAPER)
    for nt in ("float32", "float64"):
        c = dataclasses.replace(cfg, codegen=dataclasses.replace(cfg.codegen, numeric_type=nt))
        d = _write(render_all(c, True, analyse=False), tmp_path / nt)
        found = {(v.prefix, v.method, v.numeric_type) for v in detect_variants(d, cfg)}
        assert found == {("clutch_gpc_gs", "gain_scheduled", nt), ("clutch_gpc_avg", "average", nt),
                         ("clutch_gpc_id", "identification", nt), ("clutch_gpc_buf", "buffered", nt),
                         ("clutch_gpc_fx", "gain_scheduled", "fixed")}
        rep = _quick(cfg, d, only=("step_up", "faults", "delays_max"))
        assert rep.ok, summary_table(rep)
        for vr in rep.variants:
            assert len(vr.scenarios) == 3 and all(s.bit_exact for s in vr.scenarios)
            if vr.variant.numeric_type == "fixed":  # regressed against the float64 design only
                assert vr.other_type == "" and all(len(s.closed_loops) == 1 for s in vr.scenarios)
                continue
            other = "float64" if nt == "float32" else "float32"
            assert other in vr.other_type


def test_the_identified_design_around_the_physical_simulator(tmp_path):
    need_tool("cc")
    cfg = load_config(IDENT)
    d = _write(render_files(cfg, analyse=False), tmp_path / "c")
    rep = _quick(cfg, d, only=("step_up", "saturation", "loss_30", "faults"), scale=0.5)
    assert rep.plant == "physical" and rep.ok, summary_table(rep)
    sat = {s.scenario: s.saturated for s in rep.variants[0].scenarios}
    assert sat["saturation"] > 0
    assert all(c.why_no_bound == "nonlinear plant" for s in rep.variants[0].scenarios for c in s.closed_loops)


def test_a_stale_c_is_caught_at_the_first_sample_it_differs(tmp_path):
    """C rendered from another lambda has the same interface but other gains.

    Its files name another design hash: verify reports the stale set before
    running anything. With the hash comments removed (a hand-edited copy), the
    closed loop still catches it at the setpoint step.
    """
    need_tool("cc")
    cfg = load_config(PAPER)
    other = dataclasses.replace(cfg, gpc=dataclasses.replace(cfg.gpc, lam=2e-4))
    d = _write(render_files(other, analyse=False), tmp_path / "c")
    rep = _quick(cfg, d, only=("delays_zero",), scale=1.0)
    (vr,) = rep.variants
    assert rep.exit_status == 1 and not vr.scenarios
    assert any(p.startswith("stale file set: generated from design sha256:") for p in vr.problems)
    for path in d.iterdir():
        text = path.read_text()
        path.write_text(text.replace("from design sha256:", "from design hash:"))
    rep = _quick(cfg, d, only=("delays_zero",), scale=1.0)
    (s,) = rep.variants[0].scenarios
    assert rep.exit_status == 1 and not s.bit_exact
    assert s.mismatch.sample == 100  # y = 0 and the Δu history 0 before: u = T r differs
    assert "MISMATCH" in summary_table(rep)


def test_a_mixed_file_set_is_reported_before_anything_runs(tmp_path):
    """New .c/.h beside the _tables.c of another build: which file carries which hash."""
    need_tool("cc")
    cfg = load_config(PAPER)
    old = render_files(dataclasses.replace(cfg, gpc=dataclasses.replace(cfg.gpc, lam=2e-4)), analyse=False)
    d = _write(render_files(cfg, analyse=False), tmp_path / "c")
    (d / "clutch_gpc_tables.c").write_text(old["clutch_gpc_tables.c"])
    rep = _quick(cfg, d, only=("delays_zero",))
    (vr,) = rep.variants
    assert rep.exit_status == 1 and not vr.scenarios
    (msg,) = [p for p in vr.problems if "mixed" in p]
    assert "clutch_gpc_tables.c sha256:" in msg and "clutch_gpc.c sha256:" in msg
    # The matching set passes the file-set check.
    _write(render_files(cfg, analyse=False), d)
    (vr,) = _quick(cfg, d, only=("delays_zero",)).variants
    assert not vr.problems and vr.ok


def test_c_of_another_design_shape_is_an_interface_failure(tmp_path, capsys):
    need_tool("cc")
    d = _write(render_files(paper_identified(IDENT), analyse=False), tmp_path / "c")
    cfg = load_config(PAPER)
    problems = interface_problems(detect_variants(d, cfg)[0], cfg)
    assert any("N_Y is 4" in p for p in problems) and any("N_DU is 14" in p for p in problems)
    status = main(["verify", "--c-dir", str(d), "--out", str(tmp_path / "r"), "--arm", "off", "--long", "0",
                   "--static", "off"])
    assert status == 1
    assert "interface" in capsys.readouterr().out
    assert json.loads((tmp_path / "r" / "verify_report.json").read_text())["ok"] is False


@pytest.mark.parametrize("case", ["missing", "empty", "not_c", "broken"])
def test_bad_input_is_one_line_and_exit_2(tmp_path, case):
    if case == "broken":
        need_tool("cc")
    d = tmp_path / "c"
    if case != "missing":
        d.mkdir()
    if case == "not_c":
        for name in ("x.h", "x.c", "x_tables.c"):
            (d / name).write_text("int x;\n")
    if case == "broken":
        shutil.copytree(GENERATED, d, dirs_exist_ok=True)
        p = d / "clutch_gpc.c"
        p.write_text(p.read_text().replace("acc = clutch_gpc_mul(coef->t, r);", "acc = nonsense;"))
    out = tmp_path / "r"
    proc = subprocess.run([sys.executable, "-m", "codegen", "verify", "--c-dir", str(d), "--out", str(out),
                           "--arm", "off", "--long", "0"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if "warning" not in ln]
    assert len(errors) == 1 and errors[0].startswith("codegen: error: ")
    assert not out.exists()


def test_golden_vectors_are_committed_and_round_trip(tmp_path):
    need_tool("cc")
    cfg = load_config(PAPER)
    path = golden_path(cfg.source, "clutch_gpc")
    assert path.parent == GOLDEN_DIR and path.is_file(), "run `codegen verify --update-golden`"
    meta, blocks = read_golden(path)
    assert meta["numeric_type"] == "float32" and set(blocks) == {"step_up", "saturation", "faults"}
    # Writing from a run of the committed C reproduces the committed file byte for byte.
    gdir = tmp_path / "golden"
    rep = verify_c_dir(cfg, GENERATED, VerifyOptions(arm="off", long_n=0, only=("step_up", "saturation", "faults"),
                                                     regression=False, update_golden=True, golden_dir=gdir,
                                                     build_root=BUILD_ROOT))
    assert rep.ok and rep.variants[0].golden.ok
    assert (gdir / path.name).read_bytes() == path.read_bytes()


def test_an_empty_golden_file_does_not_pass():
    from verify.regression.golden import GoldenResult

    assert not GoldenResult("g.csv", samples=0, differing=0, first=None).ok
    assert GoldenResult("g.csv", samples=10, differing=0, first=None).ok


def test_targets_select_where_the_c_runs_and_a_bad_name_is_one_line(tmp_path, capsys):
    need_tool("cc")
    assert main(["verify", "--c-dir", str(GENERATED), "--out", str(tmp_path / "r"), "--config", str(PAPER),
                 "--target", "armv7,nonesuch"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("codegen: error: --target: unknown target(s) nonesuch")
    if not (have_tool("qemu-system-arm") and have_tool("arm-none-eabi-gcc")):
        return
    opts = VerifyOptions(arm="require", long_n=0, scale=0.2, build_root=BUILD_ROOT, only=("step_up", "prbs"),
                         targets=("cortex-m0",))
    rep = verify_c_dir(load_config(PAPER), GENERATED, opts)
    (vr,) = rep.variants
    assert rep.ok and [t.target for t in vr.pil.targets] == ["cortex-m0"]
    assert all(s.arm == "not run (--target cortex-m0)" for s in vr.scenarios)  # armv7 not chosen
    assert rep.arm == "ARMv7: not run (--target cortex-m0)" and vr.branches_ran == ("host", "cortex-m0")
