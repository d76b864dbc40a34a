"""verify.targets.branches and the verdict on target-only code: what a run did not exercise is named, and fails when required."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tools import need_tool
from verify.suite.target_checks import arm_tools
from verify.targets.branches import branch_map, code_branches, compiled_lines, target_commands

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "dq250.toml"
FIXED = ROOT / "generated_c" / "fixed"
FILES = ("clutch_gpc.c", "clutch_gpc.h", "clutch_gpc_tables.c", "clutch_gpc_tables.h")

SAMPLE = """\
#include <stdint.h>
#if defined(__GNUC__)
#pragma GCC diagnostic push
#endif
/* a comment-only line */
#if defined(TARGET_A)
static int width(void)
{
    return 64;
}
#elif defined(TARGET_B)
# if defined(TARGET_THUMB)
static int width(void) { return 16; }
# endif
#else
static int width(void)
{
    return 0; /* other */
}
#endif
int use(void) { return width(); }
"""


def test_code_branches_skips_directive_only_branches_and_splits_nesting():
    got = [(b.line, b.directive, b.code_lines, b.functions) for b in code_branches(SAMPLE, "s.c")]
    assert got == [
        (6, "#if defined(TARGET_A)", (7, 8, 9, 10), ("width",)),
        (12, "# if defined(TARGET_THUMB)", (13,), ()),
        (15, "#else", (16, 17, 18, 19), ("width",)),
    ]


def test_compiled_lines_follow_the_targets_preprocessor(tmp_path):
    need_tool("cc")
    (tmp_path / "s.c").write_text(SAMPLE)
    lines = compiled_lines(("cc", "-std=c99", "-DTARGET_A"), tmp_path, "s.c")
    assert {7, 8, 9, 10, 21} <= lines and not lines & {13, 16, 17, 18, 19}
    lines = compiled_lines(("cc", "-std=c99", "-DTARGET_B", "-DTARGET_THUMB"), tmp_path, "s.c")
    assert {13, 21} <= lines and not lines & {7, 8, 9, 10, 16, 17, 18, 19}
    lines = compiled_lines(("cc", "-std=c99"), tmp_path, "s.c")
    assert {16, 17, 18, 19, 21} <= lines and not lines & {7, 8, 9, 10, 13}


def test_the_thumb1_product_is_compiled_by_the_cortex_m0_alone():
    for tool in ("cc", "arm-linux-gnueabihf-gcc", "arm-none-eabi-gcc"):
        need_tool(tool)
    bm = branch_map(FIXED, FILES)
    only = {b.directive: ts for b, ts in bm.target_only()}
    assert only["#if defined(__thumb__) && !defined(__thumb2__)"] == ("cortex-m0",)
    assert set(only["#else"]) == {"host", "armv7", "cortex-m4f", "cortex-m7", "cortex-m3"}
    assert set(target_commands()) == {"host", "armv7", "cortex-m4f", "cortex-m7", "cortex-m3", "cortex-m0"}
    # the C++ linkage lines are compiled by no C target: not target code
    assert all(ts for _, ts in bm.target_only())
    assert [b.label for b, _ in bm.not_exercised({"host", "armv7"})] == [
        next(b.label for b, ts in bm.target_only() if ts == ("cortex-m0",))]


@pytest.mark.parametrize("mode, chosen, on, text", [
    ("auto", ("host",), False, "ARMv7: not run (--target host)"),
    ("require", ("cortex-m0",), False, "ARMv7: not run (--target cortex-m0)"),
    ("off", ("armv7", "cortex-m0"), False, "ARMv7: not run (--arm off)"),
    ("off", ("host",), False, "ARMv7: not run (--target host)"),
])
def test_the_armv7_line_says_why_it_did_not_run(mode, chosen, on, text):
    assert arm_tools(mode, chosen) == (on, text)


@pytest.mark.parametrize("mode", ["auto", "require"])
def test_the_armv7_line_names_the_tools_when_it_runs(mode):
    need_tool("arm-linux-gnueabihf-gcc")
    need_tool("qemu-arm")
    on, text = arm_tools(mode, ("armv7",))
    assert on and text.startswith("ARMv7: arm-linux-gnueabihf-gcc ") and text.endswith("run under qemu-arm")


MUTANT_LINE = '"sbcs %R[s], %[b]\\n\\t"'


@pytest.fixture(scope="module")
def mutant(tmp_path_factory):
    """The fixed-point C with the Thumb-1 multiply-subtract's last subtract-with-carry deleted (a wrong high word
    whenever a0 b1 >= 2^16)."""
    c_dir = tmp_path_factory.mktemp("mutant") / "c"
    shutil.copytree(FIXED, c_dir)
    c = c_dir / "clutch_gpc.c"
    text = c.read_text()
    lines = [ln for ln in text.splitlines(keepends=True) if ln.strip() != MUTANT_LINE]
    assert len(lines) == text.count("\n") - 1, "the Thumb-1 product no longer has the line this mutant deletes"
    c.write_text("".join(lines))
    return c_dir


def _verify(c_dir, out, *flags, ci=False):
    env = {k: v for k, v in __import__("os").environ.items() if k != "CI"}
    if ci:
        env["CI"] = "true"
    proc = subprocess.run([sys.executable, "-m", "codegen", "verify", "--config", str(CONFIG), "--c-dir", str(c_dir),
                           "--out", str(out), "--static", "off", "--long", "0", *flags],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    return proc, json.loads((out / "verify_report.json").read_text()) if (out / "verify_report.json").exists() else None


def test_the_mutant_passes_the_host_only_with_the_exception_stated(mutant, tmp_path):
    need_tool("cc")
    need_tool("arm-none-eabi-gcc")
    proc, data = _verify(mutant, tmp_path / "a", "--target", "host")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    verdict = proc.stdout.strip().splitlines()[-2]
    assert verdict.startswith("PASS, except: clutch_gpc.c:") and "clutch_gpc_mul" in verdict
    assert verdict.split(": ", 1)[1].split(":")[-2].endswith("not exercised (needs cortex-m0)")
    assert data["verdict"].startswith("PASS, except:") and data["ok"] is True
    (branch,) = [b for b in data["variants"][0]["branches"]["target_only"] if not b["exercised"]]
    assert branch["compiled_by"] == ["cortex-m0"] and branch["functions"] == ["clutch_gpc_msub", "clutch_gpc_mul"]
    md = (tmp_path / "a" / "verify_report.md").read_text()
    assert "Result: **PASS, except: clutch_gpc.c:" in md and "ARMv7: not run (--target host)" in md


@pytest.mark.parametrize("how", ["flag", "ci"])
def test_the_mutant_fails_when_every_branch_is_required(mutant, tmp_path, how):
    need_tool("cc")
    need_tool("arm-none-eabi-gcc")
    flags = ("--target", "host") + (("--require-all-branches",) if how == "flag" else ())
    proc, data = _verify(mutant, tmp_path / "b", *flags, ci=how == "ci")
    assert proc.returncode == 1 and data["ok"] is False and data["verdict"] == "FAIL"
    assert "NOT EXERCISED (required)" in proc.stdout


def test_the_mutant_fails_on_the_cortex_m0(mutant, tmp_path):
    for tool in ("cc", "arm-none-eabi-gcc", "qemu-system-arm"):
        need_tool(tool)
    proc, data = _verify(mutant, tmp_path / "c", "--target", "cortex-m0", "--arm", "require")
    assert proc.returncode == 1, proc.stdout[-2000:]
    (t,) = data["variants"][0]["pil"]["targets"]
    assert t["target"] == "cortex-m0" and t["mismatch"] and "cortex-m0" in t["mismatch"]
    assert data["arm"] == "ARMv7: not run (--target cortex-m0)"


def test_the_committed_fixed_c_passes_with_every_branch_required(tmp_path):
    for tool in ("cc", "arm-none-eabi-gcc", "qemu-system-arm"):
        need_tool(tool)
    proc, data = _verify(FIXED, tmp_path / "d", "--target", "host,cortex-m0", "--require-all-branches")
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert data["verdict"] == "PASS" and data["variants"][0]["branches"]["not_exercised"] == []


def test_target_only_code_is_covered_on_its_target_and_a_line_never_run_fails(tmp_path):
    """A line added to the Thumb-1 product that no input reaches: the Cortex-M0's instruction trace finds it
    not executed (the host's gcov never compiles it), and the run fails."""
    for tool in ("cc", "arm-none-eabi-gcc", "qemu-system-arm"):
        need_tool(tool)
    c_dir = tmp_path / "c"
    shutil.copytree(FIXED, c_dir)
    c = c_dir / "clutch_gpc.c"
    text = c.read_text()
    (thumb,) = [b for b in code_branches(text, "clutch_gpc.c") if "__thumb__" in b.directive]
    lines = text.splitlines(keepends=True)
    # The opening brace of the branch's last function, the setpoint term's product: one inlined copy (the
    # multiply-subtract before it has one per term, whose copies share line-table rows).
    body = [n for n in thumb.code_lines if lines[n - 1].startswith("{")][-1]
    # A volatile statement: the compiler can neither drop the branch nor execute it unconditionally.
    lines.insert(body, "    if (a == 0x7ffffff1) {\n        __asm__ volatile(\"nop\");\n    }\n")
    c.write_text("".join(lines))
    proc, data = _verify(c_dir, tmp_path / "r", "--target", "cortex-m0", "--arm", "require")
    assert proc.returncode == 1, proc.stdout[-2000:]
    gaps = data["variants"][0]["branches"]["target_gaps"]
    assert gaps and all(g.endswith("not executed on cortex-m0") for g in gaps)
    assert any(g.startswith(f"clutch_gpc.c:{body + 2} ") for g in gaps), gaps  # the nop line
    assert "UNCOVERED clutch_gpc (gain_scheduled, fixed): clutch_gpc.c:" in proc.stdout
    (t,) = data["variants"][0]["pil"]["targets"]
    assert t["bit_exact"]  # the outputs agree: only the coverage finds it
    # The unchanged C on the same target: every line of the Thumb-1 product executed.
    proc, data = _verify(FIXED, tmp_path / "s", "--target", "cortex-m0", "--arm", "require")
    assert proc.returncode == 0 and data["variants"][0]["branches"]["target_gaps"] == []
    (cov,) = [x for x in data["variants"][0]["branches"]["target_coverage"] if x["target"] == "cortex-m0"]
    assert cov["lines_with_code"] and cov["lines_executed"] == cov["lines_with_code"]
