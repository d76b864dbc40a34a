"""The report's ARMv7, PIL and Cortex-M4F lines say what ran and why the rest did not, for each --arm and --target."""

from pathlib import Path

import pytest

from codegen.base.config import load_config
from tools import need_tool
from verify.report import report_markdown, summary_table
from verify.suite import VerifyOptions, verify_c_dir

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "dq250.toml"
GENERATED = ROOT / "generated_c"
BUILD_ROOT = ROOT / "build" / "cffi"


def _run(arm: str, targets):
    opts = VerifyOptions(arm=arm, long_n=0, scale=0.2, build_root=BUILD_ROOT, only=("step_up",), targets=targets,
                         coverage=False)
    return verify_c_dir(load_config(CONFIG), GENERATED, opts)


@pytest.mark.parametrize("arm, targets, armv7, pil", [
    ("auto", ("host",), "ARMv7: not run (--target host)", "not run (--target host: no Cortex-M target)"),
    ("require", ("host",), "ARMv7: not run (--target host)", "not run (--target host: no Cortex-M target)"),
    ("off", None, "ARMv7: not run (--arm off)", "not run (--arm off)"),
    ("off", ("armv7",), "ARMv7: not run (--arm off)", "not run (--target armv7: no Cortex-M target)"),
])
def test_lines_of_what_did_not_run(arm, targets, armv7, pil):
    need_tool("cc")
    rep = _run(arm, targets)
    (vr,) = rep.variants
    assert rep.arm == armv7 and vr.pil is None and vr.pil_note == pil
    assert all(s.arm == armv7.removeprefix("ARMv7: ") for s in vr.scenarios)
    text, md = summary_table(rep), report_markdown(rep)
    assert armv7 in text and f"pil     clutch_gpc (gain_scheduled, f32): {pil}" in text and armv7 in md
    assert "--arm off" not in text or arm == "off"  # never a default it was not given
    if arm == "off":
        assert vr.cortex_m4_note == "not measured (--arm off)"
        assert "cortex-m4f: not checked (--arm off)" in vr.objects_notes


def test_lines_of_what_ran():
    for tool in ("cc", "arm-linux-gnueabihf-gcc", "qemu-arm", "arm-none-eabi-gcc", "qemu-system-arm"):
        need_tool(tool)
    rep = _run("require", ("armv7", "cortex-m0"))
    (vr,) = rep.variants
    assert rep.arm.startswith("ARMv7: arm-linux-gnueabihf-gcc ") and rep.arm.endswith("run under qemu-arm")
    assert [t.target for t in vr.pil.targets] == ["cortex-m0"] and vr.pil_note.startswith("scenario step_up")
    assert vr.scenarios[0].arm_ok is True and vr.branches_ran == ("host", "armv7", "cortex-m0")
    assert "not run" not in summary_table(rep).split("ARMv7:")[1].splitlines()[0]
