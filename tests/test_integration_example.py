"""The worked ECU-integration example of docs/guide.md, run as written in a scratch copy of the project."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from tools import need_tool

ROOT = Path(__file__).resolve().parents[1]
MARK = "<!-- worked example: run by tests/test_integration_example.py -->"


def _commands() -> list[str]:
    text = (ROOT / "docs/guide.md").read_text(encoding="utf-8")
    block = re.search(re.escape(MARK) + r"\n```sh\n(.*?)```", text, re.S)
    assert block, "the worked example is missing from docs/guide.md"
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_the_worked_example_runs_and_checks_the_image(tmp_path):
    need_tool("arm-none-eabi-gcc")
    need_tool("make")
    work = tmp_path / "project"
    shutil.copytree(ROOT, work, ignore=shutil.ignore_patterns(".git", "build", "__pycache__", "*_out",
                                                             "verify_report", ".hypothesis"))
    for cmd in _commands():
        r = subprocess.run(cmd, shell=True, cwd=work, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, f"{cmd}: exit {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    assert "bit-identical to the design" in (work / "build/image/image_report.md").read_text()
    assert "ASAP2_VERSION 1 71" in (work / "build/clutch_gpc.a2l").read_text()
    from asammdf import MDF

    assert "clutch_gpc.step_up.u" in {c.name for g in MDF(work / "build/verify/traces.mf4").groups
                                      for c in g.channels}
