"""verify.binding.isolation: a C step that segfaults, aborts or hangs fails its variant with a report; the verifier survives.

Faults are injected into a copy of the C rendered from configs/dq250.toml, at
the first sample whose delay stamp τ has a chosen value, so that they strike
after some samples of a scenario (or of a directed vector). Each must come back
as a failed verification naming the fault, the phase, the sample and the step's
inputs — which must equal the inputs of that sample in a clean run.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from tools import need_tool

from codegen.emit.build import render_all, render_files
from codegen.cli import main
from codegen.base.config import load_config
from verify.binding import isolation
from verify.binding.cbuild import build_module
from verify.coverage.tables import directed_vectors
from verify.binding.isolation import Timeout
from verify.report import report_json, summary_table
from verify.sil.scenarios import default_scenarios
from verify.sil.loop import make_plant, prepare_links, run_sil
from verify.suite import VerifyOptions, verify_c_dir
from verify.binding.twin import CBinding, make_twin

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "dq250.toml"
BUILD_ROOT = ROOT / "build" / "cffi"
SCALE = 0.2
TAU = 6          # the first sample of step_up with τ = 6 after the setpoint step is hit
AFTER_STEP = "in->r > 0.0f"
QUICK = {"arm": "off", "long_n": 0, "scale": SCALE, "only": ("step_up",), "regression": False,
         "coverage": False, "golden": False, "build_root": BUILD_ROOT}
# A hang is found by its phase's timeout; the load phase (a cache hit: the test builds first) needs far less.
SHORT = Timeout(base=6.0, per_sample=1e-3)

FAULTS = {
    # An out-of-bounds write 4 GiB past the instance.
    "segfault": "((volatile float *)(void *)inst)[1u << 30] = 0.0f;",
    "abort": "abort();",
    "hang": "for (;;) { spin = spin + 1u; }",
}
SIGNAL = {"segfault": "SIGSEGV", "abort": "SIGABRT", "hang": "timeout after"}


@pytest.fixture(scope="module")
def cfg():
    return load_config(PAPER)


def _inject(files: dict[str, str], prefix: str, kind: str, tau: int, also: str = AFTER_STEP) -> dict[str, str]:
    """The files with ``kind`` at the start of ``<prefix>_step`` when ``in->tau == tau`` (and ``also``)."""
    name = f"{prefix}.c"
    text = files[name]
    head = re.compile(rf"(void {prefix}_step\([^)]*\)\n\{{\n)")
    assert len(head.findall(text)) == 1
    cond = f"in->tau == {tau}u" + (f" && {also}" if also else "")
    body = f"    if ({cond}) {{\n        volatile uint32_t spin = 0u;\n        (void)spin;\n" \
           f"        {FAULTS[kind]}\n    }}\n"
    text = head.sub(lambda m: m.group(1) + body, text)
    text = text.replace(f'#include "{prefix}.h"\n', f'#include <stdlib.h>\n#include "{prefix}.h"\n', 1)
    return {**files, name: text}


def _write(files: dict[str, str], out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (out / name).write_text(text)
    build_module(out, build_root=BUILD_ROOT)   # compiled (and cached) here, so the child's load is quick
    return out


def _first_hit(run) -> int:
    """The sample at which the injected condition first holds."""
    return int(np.argmax((run.tau == TAU) & (run.r_in > 0)))


def _clean_run(cfg, sc_name: str = "step_up", scale: float = SCALE):
    """The scenario on the unmodified C: the inputs each sample must have had."""
    d = ROOT / "generated_c"
    b = CBinding(build_module(d, build_root=BUILD_ROOT), "clutch_gpc", "float32")
    sc = default_scenarios(cfg, long_n=0, only=(sc_name,), scale=scale)[0]
    run = run_sil(b, make_twin(cfg, "gain_scheduled", "float32"), make_plant(cfg), sc, u0=cfg.model.u0,
                  y0=cfg.model.y0, links=prepare_links(sc))
    assert run.bit_exact
    return run


def _check_fault(f, kind: str, phase: str, name: str, k: int, want: tuple) -> None:
    assert f.detail.startswith(SIGNAL[kind]), f.message()
    assert f.kind == {"segfault": "signal", "abort": "signal", "hang": "timeout"}[kind]
    assert (f.phase.kind, f.phase.name, f.sample) == (phase, name, k), f.message()
    y, tau, new, r = f.inputs
    assert (np.float32(y).view(np.uint32), int(tau), bool(new), np.float32(r).view(np.uint32)) == \
        (np.float32(want[0]).view(np.uint32), int(want[1]), bool(want[2]), np.float32(want[3]).view(np.uint32))
    assert f.prefix == "clutch_gpc" and f"sample {k}" in f.message() and f"tau={int(tau)}" in f.message()


@pytest.mark.parametrize("kind", ["segfault", "abort", "hang"])
def test_a_faulting_step_fails_the_variant_with_the_sample_and_its_inputs(tmp_path, cfg, kind):
    need_tool("cc")
    clean = _clean_run(cfg)
    k = _first_hit(clean)
    assert clean.tau[k] == TAU and k > 100, "the fault must strike after some samples"
    d = _write(_inject(render_files(cfg, analyse=False), "clutch_gpc", kind, TAU), tmp_path / "c")
    rep = verify_c_dir(cfg, d, VerifyOptions(**QUICK, timeout=SHORT))
    assert rep.exit_status == 1
    (vr,) = rep.variants
    _check_fault(vr.fault, kind, "scenario", "step_up", k,
                 (clean.y_in[k], clean.tau[k], clean.new[k], clean.r_in[k]))
    (s,) = vr.scenarios
    assert not s.bit_exact and s.mismatch.sample == k and s.ran == k
    text = summary_table(rep)
    assert "FAIL" in text and "FAULT" in text and SIGNAL[kind] in text and f"sample {k}" in text
    data = json.loads(report_json(rep))
    fj = data["variants"][0]["fault"]
    assert fj["detail"].startswith(SIGNAL[kind]) and (fj["phase"], fj["name"], fj["sample"], fj["tau"]) == \
        ("scenario", "step_up", k, TAU)
    if kind == "hang":
        assert vr.fault.seconds >= SHORT.budget(s.samples)


@pytest.mark.parametrize("kind", ["segfault", "abort", "hang"])
def test_codegen_verify_exits_1_and_writes_the_report(tmp_path, cfg, kind, monkeypatch, capsys):
    need_tool("cc")
    monkeypatch.setattr(isolation, "DEFAULT_TIMEOUT", SHORT)
    d = _write(_inject(render_files(cfg, analyse=False), "clutch_gpc", kind, TAU), tmp_path / "c")
    out = tmp_path / "report"
    status = main(["verify", "--c-dir", str(d), "--out", str(out), "--config", str(PAPER), "--arm", "off",
                   "--long", "0", "--static", "off"])
    text = capsys.readouterr().out
    assert status == 1, text
    k = _first_hit(_clean_run(cfg, scale=1.0))
    assert "FAULT" in text and SIGNAL[kind] in text and "scenario step_up" in text and f"sample {k}" in text
    data = json.loads((out / "verify_report.json").read_text())
    assert data["ok"] is False and data["exit_status"] == 1
    fj = data["variants"][0]["fault"]
    assert (fj["phase"], fj["name"], fj["sample"], fj["tau"]) == ("scenario", "step_up", k, TAU)
    md = (out / "verify_report.md").read_text()
    assert "Result: **FAIL**" in md and "**Fault**" in md and SIGNAL[kind] in md and f"sample {k}" in md


def test_a_fault_in_a_directed_vector_names_the_vector(tmp_path, cfg):
    """A τ beyond the table occurs only in the directed 'statuses' vector: the crash is reported there."""
    need_tool("cc")
    twin = make_twin(cfg, "gain_scheduled", "float32")
    tau = 2 * twin.window.d_max + 3
    vectors = directed_vectors(twin, cfg.model.u0, cfg.model.y0, abs(cfg.compare.step) or 1e-3)
    hits = [(name, i, inp) for name, _, _, seq in vectors for i, inp in enumerate(seq) if inp[1] == tau]
    name, k, inp = hits[0]
    assert name == "statuses"
    d = _write(_inject(render_files(cfg, analyse=False), "clutch_gpc", "segfault", tau, also=""), tmp_path / "c")
    rep = verify_c_dir(cfg, d, VerifyOptions(**{**QUICK, "coverage": True}))
    (vr,) = rep.variants
    assert rep.exit_status == 1 and all(s.bit_exact for s in vr.scenarios)
    f = vr.fault
    assert (f.detail, f.phase.kind, f.phase.name, f.sample) == ("SIGSEGV", "directed", "statuses", k)
    assert int(f.inputs[1]) == tau and bool(f.inputs[2]) == bool(inp[2])
    assert np.float32(f.inputs[0]).view(np.uint32) == np.float32(inp[0]).view(np.uint32)
    assert any(n == "statuses" and m is not None and m.sample == k for n, _, m in vr.directed)
    assert "directed statuses" in summary_table(rep)


def test_the_other_variants_still_run(tmp_path, cfg):
    """--all build: the gain-scheduled variant segfaults; the others (and the fixed-point one) pass, each in its own child."""
    need_tool("cc")
    files = render_all(cfg, True, analyse=False)
    d = _write(_inject(files, "clutch_gpc_gs", "segfault", TAU), tmp_path / "c")
    rep = verify_c_dir(cfg, d, VerifyOptions(**QUICK))
    by = {v.variant.prefix: v for v in rep.variants}
    assert set(by) == {"clutch_gpc_gs", "clutch_gpc_avg", "clutch_gpc_id", "clutch_gpc_buf", "clutch_gpc_fx"}
    assert rep.exit_status == 1
    assert by["clutch_gpc_gs"].fault is not None and by["clutch_gpc_gs"].fault.detail == "SIGSEGV"
    for p in ("clutch_gpc_avg", "clutch_gpc_id", "clutch_gpc_buf", "clutch_gpc_fx"):
        assert by[p].fault is None and by[p].ok, summary_table(rep)
        assert all(s.bit_exact for s in by[p].scenarios)


def test_the_normal_path_is_bit_exact_with_every_check(cfg):
    """The committed C through the child: scenarios, regression, coverage and golden, all as before."""
    need_tool("cc")
    opts = VerifyOptions(arm="off", long_n=0, scale=SCALE, build_root=BUILD_ROOT)
    rep = verify_c_dir(cfg, ROOT / "generated_c", opts)
    assert rep.ok, summary_table(rep)
    (vr,) = rep.variants
    assert vr.fault is None and vr.golden.ok and vr.coverage.complete and vr.other_type
    assert all(s.bit_exact and s.per_step.ok and s.closed_loops for s in vr.scenarios)
    assert json.loads(report_json(rep))["variants"][0]["fault"] is None


def test_an_exception_in_the_child_is_raised_in_the_parent():
    with pytest.raises(ZeroDivisionError) as info:
        isolation.run_isolated(_divide, 1, 0)
    assert any("in the isolated child process" in n for n in getattr(info.value, "__notes__", []))
    assert isolation.run_isolated(_divide, 6, 3).result == 2.0


def _divide(probe, a, b):
    probe.phase("divide", "", 1)
    return a / b


def test_a_child_that_crashes_while_it_ends_is_a_fault_with_its_result():
    """Heap corruption often shows only when the process frees its memory: the result stands, the fault too."""
    out = isolation.run_isolated(_abort_at_exit)
    assert out.result == "sent" and out.fault is not None
    assert (out.fault.detail, out.fault.phase.kind) == ("SIGABRT", "exit") and "while it ended" in out.fault.message()


def _abort_at_exit(probe):
    import atexit
    import os

    atexit.register(os.abort)
    return "sent"
