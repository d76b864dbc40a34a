"""examples/ecu_task --log: the host build's controller log, checked by `codegen verify --log` (twin and C)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from tools import need_tool

from codegen.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "ecu_task"
CONFIG = ROOT / "configs" / "dq250.toml"
HEADER = "k,y,r,tau,new_measurement,u,status"


@pytest.fixture(scope="module")
def ecu_log(tmp_path_factory):
    need_tool("make")
    cc = need_tool("gcc")
    build = tmp_path_factory.mktemp("ecu_build")
    proc = subprocess.run(["make", "-s", "-C", str(EXAMPLE), f"CC={cc}", f"BUILD={build}", "host"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    log = build / "ecu_log.csv"
    run = subprocess.run([str(build / "ecu_task"), "--log", str(log)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and run.stdout.endswith("OK\n"), run.stdout + run.stderr
    return log


def _verify(log: Path, out: Path, *extra: str) -> int:
    return main(["verify", "--config", str(CONFIG), "--c-dir", str(ROOT / "generated_c"), "--log", str(log),
                 "--out", str(out), *extra])


def test_the_ecu_tasks_log_agrees_with_the_twin_and_the_c(ecu_log, tmp_path, capsys):
    lines = ecu_log.read_text().splitlines()
    assert lines[0] == HEADER and len(lines) == 1 + 3000
    assert "0x" in lines[1]  # hex floats: exact
    assert _verify(ecu_log, tmp_path / "rep", "--log-c") == 0
    assert "all 3000 rows agree; C: all 3000 rows agree" in capsys.readouterr().out
    assert "Result: **agree**." in (tmp_path / "rep" / "log_report.md").read_text()


@pytest.mark.parametrize("row", [1, 1500])
def test_one_u_one_ulp_off_fails_at_that_row(ecu_log, tmp_path, capsys, row):
    lines = ecu_log.read_text().splitlines()
    fields = lines[1 + row].split(",")
    u = np.float32(float.fromhex(fields[5]))
    fields[5] = float(np.nextafter(u, np.float32(np.inf))).hex()  # the next float32 up
    lines[1 + row] = ",".join(fields)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    assert _verify(bad, tmp_path / "rep") == 1
    assert f"1 of 3000 rows differ, first at row {row}" in capsys.readouterr().out
    text = (tmp_path / "rep" / "log_report.md").read_text()
    assert "Result: **differ**." in text and f"| row | {row} |" in text
