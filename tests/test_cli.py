"""End-to-end tests of the codegen command: outputs, one-line errors, nothing written on failure."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from codegen.cli import main
from tools import design_doc

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "configs/dq250.toml"


def run_cli(*args, cwd=None):
    """The installed entry point in a fresh process, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "codegen", *args], cwd=cwd or ROOT,
                          capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "0"})


def test_design_writes_every_delay(tmp_path):
    out = tmp_path / "design.json"
    assert main(["design", "--config", str(DEFAULT), "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["model"]["A"] == [1.0, -1.781, 0.8039]
    assert data["model"]["B"] == [3.312e-05, 0.000122]
    assert (data["model"]["d_m"], data["model"]["d_M"], data["model"]["T"]) == (0, 12, 0.001)
    assert [row["d"] for row in data["delays"]] == list(range(13))
    for row in data["delays"]:
        assert len(row["gamma"]) == 3 and row["R"][0] == 1.0 and len(row["R"]) == row["d"] + 2
        assert len(row["S"]) == 3 and len(row["T"]) == 1
        assert row["spectral_radius"] < 1.0
        assert sum(row["S"]) == pytest.approx(row["T"][0], rel=1e-12)


def test_design_output_is_deterministic(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    r1 = run_cli("design", "--out", str(a))
    r2 = subprocess.run([sys.executable, "-m", "codegen", "design", "--out", str(b)], cwd=ROOT,
                        capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "123"})
    assert r1.returncode == 0 and r2.returncode == 0
    assert a.read_bytes() == b.read_bytes()


def test_omega_disagreement_is_one_warning_line_unless_omega_source_is_chosen(tmp_path):
    # The shipped config chooses plant.omega_source: no warning.
    r = run_cli("design", "--out", str(tmp_path / "d.json"))
    assert r.returncode == 0 and r.stderr == ""
    implicit = tmp_path / "implicit.toml"
    implicit.write_text("\n".join(line for line in DEFAULT.read_text().splitlines()
                                  if not line.startswith("omega_source")))
    r = run_cli("design", "--config", str(implicit), "--out", str(tmp_path / "d2.json"))
    assert r.returncode == 0
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("codegen: warning: plant: ")
    assert "omega_1" in lines[0] and "omega_3" in lines[0] and "omega_2" not in lines[0]


def test_unstable_design_is_an_error_and_keeps_the_old_file(tmp_path):
    cfg = tmp_path / "lam0.toml"
    cfg.write_text(DEFAULT.read_text().replace("lambda = 1e-4", "lambda = 0.0"))
    out = tmp_path / "design.json"
    out.write_text("previous")
    r = run_cli("design", "--config", str(cfg), "--out", str(out))
    assert r.returncode == 2
    lines = [l for l in r.stderr.splitlines() if "error" in l]
    assert len(lines) == 1 and "unstable" in lines[0] and "-3.68" in lines[0]
    assert "Traceback" not in r.stderr
    assert out.read_text() == "previous"


@pytest.mark.parametrize("edit, field", [
    (("lambda = 1e-4", "lambda = -1e-4"), "gpc.lambda"),
    (("T = 1e-3", "T = -1e-3"), "sampling.T"),
    (("prefix = \"clutch_gpc\"", "prefix = \"x;system(\\\"\\\")\""), "codegen.prefix"),
    (("d_max = 12", "d_max = -1"), "gpc.d_max"),
    (("[gpc]", "[gpc]\nfoo = 1"), "gpc.foo: unknown key"),
])
def test_bad_config_one_line_exit_2_nothing_written(tmp_path, edit, field):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(DEFAULT.read_text().replace(*edit))
    out = tmp_path / "design.json"
    r = run_cli("design", "--config", str(cfg), "--out", str(out))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].startswith(f"codegen: error: {cfg}: {field}")
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_simulate_writes_csv_and_figures(tmp_path):
    out = tmp_path / "sim"
    assert main(["simulate", "--config", str(DEFAULT), "--out", str(out)]) == 0
    lines = (out / "open_loop.csv").read_text().splitlines()
    assert lines[0].split(",")[:3] == ["t", "u", "i"] and "Q_L" in lines[0]
    assert len(lines) == 1 + 401
    for name in ("fig4b_pressures.png", "fig5_valve_clutch.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_reads_a_current_csv(tmp_path):
    csv = tmp_path / "i.csv"
    csv.write_text("t,i\n0.0,0.2\n0.05,0.4\n0.1,0.4\n")
    cfg = tmp_path / "c.toml"
    cfg.write_text(DEFAULT.read_text().replace('input = "step"', 'input = "csv"\ncsv = "i.csv"\ncsv_signal = "current"'))
    out = tmp_path / "sim"
    assert main(["simulate", "--config", str(cfg), "--out", str(out)]) == 0
    rows = (out / "open_loop.csv").read_text().splitlines()
    assert rows[0].startswith("t,i_in,") and len(rows) == 1 + 101


def test_simulate_bad_csv_is_one_line_and_writes_nothing(tmp_path):
    csv = tmp_path / "bad.csv"
    csv.write_text("t,u\n0.0,abc\n")
    out = tmp_path / "sim"
    r = run_cli("simulate", "--input", "csv", "--csv", str(csv), "--out", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "bad.csv: line 2" in r.stderr
    assert not out.exists()


def test_the_identified_config_is_found_next_to_the_config_by_one_rule(tmp_path):
    """identify --out, compare and tune share codegen.base.config.identified_path."""
    from codegen.base.config import identified_path, load_config, parse_config

    cfg = load_config(ROOT / "configs" / "dq250.toml")
    assert identified_path(ROOT / "configs" / "dq250.toml", cfg) == ROOT / "configs" / "dq250_identified.toml"
    mine = tmp_path / "sub" / "mine.toml"
    plain = parse_config(design_doc())
    assert identified_path(mine, plain) == tmp_path / "sub" / "mine_identified.toml"
    named = parse_config(design_doc(compare={"identified_config": "other.toml"}))
    assert identified_path(mine, named) == tmp_path / "sub" / "other.toml"
    ident = load_config(ROOT / "configs" / "dq250_identified.toml")
    assert identified_path(ROOT / "configs" / "dq250_identified.toml", ident) == \
        ROOT / "configs" / "dq250_identified.toml"
    bad = tmp_path / "bad.toml"
    bad.write_text('[compare]\nidentified_config = "/abs/x.toml"\n')
    assert main(["identify", "--config", str(bad)]) == 2
