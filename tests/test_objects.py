"""Tests for verify.coverage.objects: the object-code rules of the generated C, and faults of each kind they catch."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from tools import have_tool, need_tool

from codegen.emit.build import render_files
from codegen.base.config import load_config
from verify.coverage.objects import STEP_STACK_LIMIT, check_objects
from verify.suite import VerifyOptions, verify_c_dir

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "dq250.toml"
BUILD_ROOT = ROOT / "build" / "cffi"
STEP_OPEN = "void clutch_gpc_step(clutch_gpc_instance_t *inst, const clutch_gpc_in_t *in, clutch_gpc_out_t *out)\n{\n"


def _c_dir(tmp_path: Path, name: str = "c") -> Path:
    d = tmp_path / name
    d.mkdir()
    for fname, text in render_files(load_config(PAPER), analyse=False).items():
        (d / fname).write_text(text)
    return d


def _targets() -> list[str]:
    need_tool("cc")
    return ["host"] + (["cortex-m4f"] if have_tool("arm-none-eabi-gcc") else [])


def test_the_generated_c_keeps_every_rule_on_every_target(tmp_path):
    d = _c_dir(tmp_path)
    for target in _targets():
        rep = check_objects(d, "clutch_gpc", target)
        assert rep.ok, rep.violations
        assert rep.writable == {} and set(rep.undefined) <= {"memset", "memcpy"}
        assert 0 <= rep.step_stack <= STEP_STACK_LIMIT


def _inject(d: Path, old: str, new: str) -> None:
    path = d / "clutch_gpc.c"
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


@pytest.mark.parametrize("fault, expect", [
    ("counter", "writable static data"),        # state outside the instance: .bss
    ("initialised", "writable static data"),    # .data
    ("libm", "undefined symbols"),
    ("stack", "bytes of stack"),
])
def test_each_kind_of_fault_is_caught(tmp_path, fault, expect):
    d = _c_dir(tmp_path)
    if fault == "counter":
        _inject(d, STEP_OPEN, "static uint32_t calls;\n" + STEP_OPEN + "    calls++;\n")
    elif fault == "initialised":
        _inject(d, STEP_OPEN, "static uint32_t calls = 7u;\n" + STEP_OPEN + "    calls++;\n")
    elif fault == "libm":
        _inject(d, '#include "clutch_gpc.h"\n', '#include "clutch_gpc.h"\n#include <math.h>\n')
        _inject(d, "    out->u = u;\n", "    out->u = (clutch_gpc_real_t)sqrt((double)u);\n")
    else:
        _inject(d, STEP_OPEN, STEP_OPEN + "    volatile uint32_t scratch[200];\n    scratch[in->tau % 200u] = 1u;\n")
    for target in _targets():
        rep = check_objects(d, "clutch_gpc", target)
        assert not rep.ok and any(expect in v for v in rep.violations), (target, rep.violations)


def test_a_violation_fails_codegen_verify_and_is_reported(tmp_path):
    d = _c_dir(tmp_path)
    _inject(d, STEP_OPEN, "static uint32_t calls;\n" + STEP_OPEN + "    calls++;\n")
    rep = verify_c_dir(load_config(PAPER), d, VerifyOptions(arm="off", long_n=0, scale=0.2, build_root=BUILD_ROOT,
                                                            only=("step_up",)))
    (vr,) = rep.variants
    assert all(s.bit_exact for s in vr.scenarios)  # the counter does not change the bits here
    assert not vr.ok and rep.exit_status == 1
    assert any("writable static data" in v for o in vr.objects for v in o.violations)


def test_a_missing_cross_compiler_is_a_failure_when_arm_is_required(tmp_path, monkeypatch):
    need_tool("cc")
    d = _c_dir(tmp_path)
    real_which = shutil.which
    monkeypatch.setattr(shutil, "which", lambda name: None if name.startswith("arm-none-eabi") else real_which(name))
    from verify.suite import target_checks

    reports, notes = target_checks.object_rules(d, type("V", (), {"prefix": "clutch_gpc", "numeric_type": "float32"})(), "require")
    assert [r.target for r in reports] == ["host"]
    assert any(n.startswith("failed: cortex-m4f") for n in notes)
    reports, notes = target_checks.object_rules(d, type("V", (), {"prefix": "clutch_gpc", "numeric_type": "float32"})(), "auto")
    assert any("skipped" in n for n in notes) and not any(n.startswith("failed") for n in notes)
