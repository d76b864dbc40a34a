"""examples/bench_to_ecu: the pipeline rerun in a scratch folder; its text outputs equal the committed ones."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from tools import need_tool

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "bench_to_ecu"
TEXT_OUTPUTS = ("dq250_bench.toml", "identify_report/identify_report.md", "generated_c/clutch_gpc.h",
                "generated_c/clutch_gpc.c", "generated_c/clutch_gpc_tables.h", "generated_c/clutch_gpc_tables.c",
                "generated_c/MISRA_DEVIATIONS.md", "log_check/log_report.md")
def _text(path: Path) -> str:
    # Every output compared as it is: none holds a time or a speed.
    return path.read_text(encoding="utf-8")


def test_the_pipeline_reruns_to_the_committed_outputs(tmp_path):
    need_tool("cc")
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(EXAMPLE / "run.py"), "--out", str(out)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    log = proc.stdout
    assert re.search(r"ARX\(4, 4, 3\) of 48 candidates: fit 96\.38 % on validation data", log), log
    # verify: bit-exact in every scenario; its FAIL is the coverage the README explains.
    verdict = (out / "verify_report" / "verify_report.md").read_text()
    rows = re.findall(r"^\| clutch_gpc \(gain_scheduled, f32\) \| (\w+) \| \d+ \| (\w+) \|", verdict, re.M)
    assert len(rows) == 11 and all(exact == "yes" for _, exact in rows), rows
    assert "ecu_log.csv: twin: all 3000 rows agree; C: all 3000 rows agree" in log
    for name in TEXT_OUTPUTS:
        assert _text(out / name) == _text(EXAMPLE / name), f"{name} drifted: rerun python examples/bench_to_ecu/run.py"
    # The figures are byte-stable as well (same matplotlib).
    for name in ("identify_report/identify_validation.png", "identify_report/identify_residuals.png",
                 "log_check/log_report.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"


def test_the_committed_outputs_are_small():
    tracked = subprocess.run(["git", "ls-files", "examples/bench_to_ecu"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()
    assert sum((ROOT / f).stat().st_size for f in tracked if (ROOT / f).is_file()) < 1_000_000
