"""`codegen verify --log`: logs written by the twin and by the generated C (the stand-in ECU) in closed loop, checked.

The C logs come from the committed generated_c (or a copy with one table coefficient one ulp off),
compiled through verify.binding.cbuild as the SIL does, in closed loop with the config's plant and
the scenario's network (verify.sil.loop's links). Each expected first row is found without the
checker: where the faulty log first differs from the unfaulty one (the inputs agree up to there).
"""

from __future__ import annotations

import dataclasses
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from tools import need_tool

from codegen.base.config import load_config
from codegen.base.mdf import Channel, TraceGroup, mdf_bytes
from codegen.cli import main
from codegen.emit.context import c_real_literal
from verify.binding.cbuild import build_module
from verify.binding.numeric import codec_of
from verify.binding.twin import CBinding, make_twin
from verify.replay.check import CLogStepper, TwinStepper
from verify.replay.log import ControllerLog, LogError, MDF_NAMES, log_csv_text, read_log
from verify.replay.record import record_log
from verify.replay.report import log_report_markdown
from verify.replay.run import check_log
from verify.sil.scenarios import default_scenarios

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
GENERATED = ROOT / "generated_c"
BUILD_ROOT = ROOT / "build" / "cffi"
F32 = np.float32


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG)


@pytest.fixture(scope="module")
def sc(cfg):
    return default_scenarios(cfg, only=("loss_10",))[0]


@pytest.fixture(scope="module")
def twin(cfg):
    return make_twin(cfg, "gain_scheduled", "float32")


def _c_stepper(c_dir):
    need_tool()
    return CLogStepper(CBinding(build_module(c_dir, build_root=BUILD_ROOT), "clutch_gpc", "float32"))


@pytest.fixture(scope="module")
def c_log(cfg, sc, twin):
    return record_log(cfg, _c_stepper(GENERATED), sc, codec_of(twin))


def _check(cfg, tmp_path, log: ControllerLog, name="log.csv", **kw):
    path = tmp_path / name
    path.write_text(log_csv_text(log, **{k: kw.pop(k) for k in ("with_reset", "with_k") if k in kw}))
    return check_log(cfg, path, GENERATED, build_root=BUILD_ROOT, **kw)


def _take(log: ControllerLog, idx) -> ControllerLog:
    idx = np.asarray(idx)
    return dataclasses.replace(log, **{f: getattr(log, f)[idx] for f in
                                       ("y", "r", "tau", "new", "u", "status", "reset", "u0", "y0", "k")})


# --- the unchanged logs agree -------------------------------------------------------------

def test_a_log_of_the_twin_in_closed_loop_agrees(cfg, sc, twin, tmp_path):
    log = record_log(cfg, TwinStepper(make_twin(cfg, "gain_scheduled", "float32")), sc, codec_of(twin))
    assert log.n == sc.n and np.count_nonzero(log.status & 2) > 0  # losses: frames missing
    chk = _check(cfg, tmp_path, log)
    assert chk.ok and chk.exit_status == 0 and chk.twin.diagnosis.kind == "agree"


def test_a_log_of_the_c_agrees_with_the_twin_and_the_c(cfg, c_log, tmp_path):
    chk = _check(cfg, tmp_path, c_log, with_c=True)
    assert chk.ok and chk.twin.n_diff == 0 and chk.c.n_diff == 0


def test_the_cli_writes_the_report_and_exits_0(cfg, c_log, tmp_path, capsys):
    path = tmp_path / "log.csv"
    path.write_text(log_csv_text(c_log))
    out = tmp_path / "rep"
    assert main(["verify", "--config", str(CONFIG), "--log", str(path), "--out", str(out), "--log-c"]) == 0
    text = (out / "log_report.md").read_text()
    assert "**agree**" in text and (out / "log_report.png").read_bytes()[:4] == b"\x89PNG"
    assert "rows agree" in capsys.readouterr().out
    # Deterministic: a second run writes the same report, byte for byte (no replay time in it).
    again = tmp_path / "rep2"
    assert main(["verify", "--config", str(CONFIG), "--log", str(path), "--out", str(again), "--log-c"]) == 0
    assert (again / "log_report.md").read_bytes() == (out / "log_report.md").read_bytes()


def test_a_decimal_log_with_9_significant_digits_agrees(cfg, c_log, tmp_path):
    text = log_csv_text(c_log)
    hexes = re.compile(r"-?0x[0-9a-f.]+p[+-]\d+")
    text = hexes.sub(lambda m: f"{float.fromhex(m.group(0)):.9g}", text)
    path = tmp_path / "dec.csv"
    path.write_text(text)
    assert "0x" not in text and check_log(cfg, path, GENERATED, build_root=BUILD_ROOT).ok


def test_an_mdf_log_with_the_a2l_names_agrees(cfg, c_log, tmp_path):
    chans = []
    for name, values in (("y", c_log.y), ("r", c_log.r), ("tau", c_log.tau.astype(np.uint16)),
                         ("new_measurement", c_log.new.astype(np.uint8)), ("u", c_log.u),
                         ("status", c_log.status.astype(np.uint32)), ("k", c_log.k)):
        chans.append(Channel(MDF_NAMES[name].removeprefix("task."), "", np.asarray(values)))
    path = tmp_path / "log.mf4"
    path.write_bytes(mdf_bytes([TraceGroup("task", 0.001, tuple(chans))]))
    log = read_log(path, "float32")
    assert log.y.view(np.uint32).tolist() == c_log.y.view(np.uint32).tolist()
    assert check_log(cfg, path, GENERATED, build_root=BUILD_ROOT).ok


def test_nan_bursts_in_y_still_agree(cfg, sc, twin, tmp_path):
    bursts = {k: float("nan") for k in [*range(700, 706), *range(1900, 1903)]}
    log = record_log(cfg, _c_stepper(GENERATED), sc, codec_of(twin), y_values=bursts)
    assert np.isnan(log.y[700:706]).all() and np.all(log.status[700:706] & 8)
    chk = _check(cfg, tmp_path, log, with_c=True)
    assert chk.ok


def test_a_logged_reset_agrees(cfg, sc, twin, tmp_path):
    resets = {1500: (cfg.model.u0 + 0.25, cfg.model.y0)}
    log = record_log(cfg, _c_stepper(GENERATED), sc, codec_of(twin), resets=resets)
    assert log.reset.sum() == 1
    assert _check(cfg, tmp_path, log, with_c=True).ok


# --- what must fail ----------------------------------------------------------------------

def test_one_ulp_in_a_single_logged_u_fails_at_that_row(cfg, c_log, tmp_path):
    u = c_log.u.copy()
    u[1234] = np.nextafter(u[1234], F32(np.inf))
    chk = _check(cfg, tmp_path, dataclasses.replace(c_log, u=u))
    assert chk.exit_status == 1 and chk.twin.first == 1234 and chk.twin.n_diff == 1
    assert chk.twin.diagnosis.kind == "unexplained"


def _bump_t_row0(path: Path, r: float) -> None:
    """T of row 0 one ulp off, towards the neighbour that changes fl(T·r) (the other may round away)."""
    text = path.read_text()
    m = re.search(r"/\* row 0: d = 0 \*/\s*(-?0x[0-9a-f.]+p[+-]\d+f), /\* T \*/", text)
    old = F32(float.fromhex(m.group(1).rstrip("f")))
    for towards in (np.inf, -np.inf):
        new = np.nextafter(old, F32(towards))
        if F32(new * F32(r)) != F32(old * F32(r)):
            break
    path.write_text(text[:m.start(1)] + c_real_literal(float(new), "float32") + text[m.end(1):])
    assert path.read_text() != text


def test_a_log_of_a_c_with_one_coefficient_one_ulp_off_fails_at_its_first_difference(cfg, twin, tmp_path):
    bad_dir = shutil.copytree(GENERATED, tmp_path / "bad_c")
    sc0 = default_scenarios(cfg, only=("delays_zero",))[0]
    _bump_t_row0(bad_dir / "clutch_gpc_tables.c", sc0.r[int(np.argmax(sc0.r != sc0.r[0]))])
    good = record_log(cfg, _c_stepper(GENERATED), sc0, codec_of(twin))
    bad = record_log(cfg, _c_stepper(bad_dir), sc0, codec_of(twin))
    expected = int(np.flatnonzero(good.u.view(np.uint32) != bad.u.view(np.uint32))[0])
    chk = _check(cfg, tmp_path, bad)
    assert chk.exit_status == 1 and chk.twin.first == expected and chk.twin.n_diff > 1
    assert f"the first is row {expected}" in log_report_markdown(chk)
    assert chk.twin.diagnosis.kind in ("different design", "drift")


def test_a_skipped_sample_is_named(cfg, c_log, tmp_path):
    log = _take(c_log, np.delete(np.arange(c_log.n), 1000))
    chk = _check(cfg, tmp_path, log)
    d = chk.twin.diagnosis
    assert not chk.ok and d.kind == "skipped sample" and d.row == 1000 and chk.twin.first >= 1000
    no_k = _check(cfg, tmp_path, log, with_k=False)
    assert not no_k.ok and no_k.twin.diagnosis.kind != "skipped sample"


def test_a_reordered_pair_of_rows_is_named(cfg, c_log, tmp_path):
    idx = np.arange(c_log.n)
    idx[[1000, 1001]] = [1001, 1000]
    chk = _check(cfg, tmp_path, _take(c_log, idx))
    assert not chk.ok and chk.twin.diagnosis.kind == "reordered rows" and chk.twin.diagnosis.row == 1000


def test_a_reset_the_log_does_not_show_is_named(cfg, sc, twin, tmp_path):
    resets = {1500: (cfg.model.u0, cfg.model.y0)}
    log = record_log(cfg, _c_stepper(GENERATED), sc, codec_of(twin), resets=resets, log_resets=False)
    assert not log.reset.any()
    chk = _check(cfg, tmp_path, log)
    assert not chk.ok and chk.twin.first == 1500
    assert chk.twin.diagnosis.kind == "reset not in the log" and chk.twin.diagnosis.row == 1500


# --- bad logs ------------------------------------------------------------------------------

def _bad(tmp_path, capsys, text: str) -> str:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    out = tmp_path / "rep"
    assert main(["verify", "--config", str(CONFIG), "--log", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and not out.exists()
    return err


def test_bad_logs_give_one_line(tmp_path, capsys, c_log):
    good = log_csv_text(c_log, with_reset=False, with_k=False).splitlines()[:4]
    missing = "\n".join(",".join(ln.split(",")[:-1]) for ln in good) + "\n"
    assert "no column 'status'" in _bad(tmp_path, capsys, missing)
    nonnum = "\n".join(good[:2] + [good[2].replace(good[2].split(",")[0], "abc", 1)]) + "\n"
    assert "line 3: y = 'abc' is not a number" in _bad(tmp_path, capsys, nonnum)
    short = "\n".join(good[:2] + [",".join(good[2].split(",")[:-2])]) + "\n"
    assert "line 3: 4 fields, the header has 6" in _bad(tmp_path, capsys, short)
    assert "empty" in _bad(tmp_path, capsys, "")
    tau = "\n".join(good[:2] + [",".join(good[2].split(",")[:2] + ["70000"] + good[2].split(",")[3:])]) + "\n"
    assert "tau = 70000" in _bad(tmp_path, capsys, tau)


def test_read_log_errors_name_the_file(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("y,r,tau,new_measurement,u\n1,2,3,1,4\n")
    with pytest.raises(LogError, match=rf"^{re.escape(str(path))}: no column 'status'"):
        read_log(path, "float32")


def test_a_log_map_renames_columns(cfg, c_log, tmp_path):
    text = log_csv_text(c_log).replace("y,r,tau", "sensor,r,tau", 1)
    path = tmp_path / "m.csv"
    path.write_text(text)
    assert check_log(cfg, path, GENERATED, mapping={"y": "sensor"}, build_root=BUILD_ROOT).ok


class _Recalibrated:
    """The ECU's controller continued, from row ``at`` on, by a C with another table (its state copied over)."""

    def __init__(self, before: CLogStepper, after: CLogStepper, at: int):
        self.before, self.after, self.at, self.k = before, after, at, 0

    def init(self):
        self.before.init()

    def reset(self, u0, y0):
        self.before.reset(u0, y0)

    def step(self, y, tau, new, r):
        if self.k == self.at:
            self.after.b.inst_buf[:] = self.before.b.inst_buf[:]
            self.before = self.after
        self.k += 1
        return self.before.step(y, tau, new, r)


def _bump_every_s0(path: Path) -> None:
    """S[0] of every row one ulp up: it multiplies y(k), so a moving y shows it (a steady one may absorb it)."""
    def bump(m):
        new = np.nextafter(F32(float.fromhex(m.group(2).rstrip("f"))), F32(np.inf))
        return m.group(1) + c_real_literal(float(new), "float32")

    text = path.read_text()
    path.write_text(re.sub(r"(/\* S \*/\s*)(-?0x[0-9a-f.]+p[+-]\d+f)", bump, text))
    assert path.read_text() != text


def test_a_calibration_changed_mid_log_is_drift(cfg, twin, tmp_path):
    sc0 = default_scenarios(cfg, only=("prbs",))[0]
    bad_dir = shutil.copytree(GENERATED, tmp_path / "bad_c")
    _bump_every_s0(bad_dir / "clutch_gpc_tables.c")
    at = int(0.6 * sc0.n)
    log = record_log(cfg, _Recalibrated(_c_stepper(GENERATED), _c_stepper(bad_dir), at), sc0, codec_of(twin))
    good = record_log(cfg, _c_stepper(GENERATED), sc0, codec_of(twin))
    expected = int(np.flatnonzero(good.u.view(np.uint32) != log.u.view(np.uint32))[0])
    assert expected >= at
    chk = _check(cfg, tmp_path, log)
    assert chk.twin.first == expected and chk.twin.diagnosis.kind == "drift"


# --- fixed point: counts --------------------------------------------------------------------

def test_a_fixed_point_log_in_counts_agrees_and_one_count_off_fails(cfg, sc, tmp_path):
    need_tool()
    fixed_twin = make_twin(cfg, "gain_scheduled", "fixed")
    binding = CBinding(build_module(GENERATED / "fixed", build_root=BUILD_ROOT), "clutch_gpc", "fixed")
    log = record_log(cfg, CLogStepper(binding), sc, codec_of(fixed_twin))
    assert log.u.dtype == np.int64 and "0x" not in log_csv_text(log)
    path = tmp_path / "fixed.csv"
    path.write_text(log_csv_text(log))
    chk = check_log(cfg, path, GENERATED / "fixed", with_c=True, build_root=BUILD_ROOT)
    assert chk.ok
    u = log.u.copy()
    u[999] += 1
    path.write_text(log_csv_text(dataclasses.replace(log, u=u)))
    chk = check_log(cfg, path, GENERATED / "fixed", build_root=BUILD_ROOT)
    assert chk.twin.first == 999 and chk.twin.n_diff == 1


# --- the command line's other errors ----------------------------------------------------------

def test_log_flags_without_a_log_and_a_bad_map_are_one_line_errors(tmp_path, capsys, c_log):
    assert main(["verify", "--config", str(CONFIG), "--log-c", "--out", str(tmp_path / "r")]) == 2
    assert "only with --log" in capsys.readouterr().err
    path = tmp_path / "log.csv"
    path.write_text(log_csv_text(c_log))
    assert main(["verify", "--config", str(CONFIG), "--log", str(path), "--log-map", "speed=v",
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--log-map: 'speed=v'" in err and "\n" not in err and not (tmp_path / "r").exists()


def test_the_cli_exits_1_and_names_the_first_row(tmp_path, capsys, c_log):
    u = c_log.u.copy()
    u[42] = np.nextafter(u[42], F32(-np.inf))
    path = tmp_path / "log.csv"
    path.write_text(log_csv_text(dataclasses.replace(c_log, u=u)))
    out = tmp_path / "rep"
    assert main(["verify", "--config", str(CONFIG), "--log", str(path), "--out", str(out)]) == 1
    text = (out / "log_report.md").read_text()
    assert "1 of 3000 rows differ; the first is row 42" in text and "Diagnosis: unexplained" in text
    assert "first at row 42" in capsys.readouterr().out


def test_an_mdf_log_with_plain_names_and_a_not_mdf_file(cfg, c_log, tmp_path):
    chans = tuple(Channel(name, "", np.asarray(v)) for name, v in
                  (("y", c_log.y), ("r", c_log.r), ("tau", c_log.tau), ("new_measurement", c_log.new.astype(np.uint8)),
                   ("u", c_log.u), ("status", c_log.status)))
    data = mdf_bytes([TraceGroup("ecu", 0.001, chans)])
    path = tmp_path / "plain.mf4"
    # mdf_bytes names channels GROUP.NAME; the plain names come through --log-map.
    path.write_bytes(data)
    mapping = {n: f"ecu.{n}" for n in ("y", "r", "tau", "new_measurement", "u", "status")}
    assert check_log(cfg, path, GENERATED, mapping=mapping, build_root=BUILD_ROOT).ok
    with pytest.raises(LogError, match="no channel 'y' or 'task.in.y'"):
        read_log(path, "float32")
    broken = tmp_path / "broken.mf4"
    broken.write_bytes(data[:200])
    with pytest.raises(LogError, match=rf"^{re.escape(str(broken))}: "):
        read_log(broken, "float32")


# --- float64, and a log that starts with a reset -----------------------------------------------

def test_a_float64_log_in_17_digit_decimals_agrees(cfg, sc, tmp_path):
    from codegen.emit.build import build

    need_tool()
    cfg64 = dataclasses.replace(cfg, codegen=dataclasses.replace(cfg.codegen, numeric_type="float64"))
    c_dir = tmp_path / "c64"
    build(cfg64, c_dir, analyse=False)
    twin64 = make_twin(cfg, "gain_scheduled", "float64")
    binding = CBinding(build_module(c_dir, build_root=BUILD_ROOT), "clutch_gpc", "float64")
    log = record_log(cfg, CLogStepper(binding), sc, codec_of(twin64))
    assert log.u.dtype == np.float64
    text = re.sub(r"-?0x[0-9a-f.]+p[+-]\d+", lambda m: f"{float.fromhex(m.group(0)):.17g}", log_csv_text(log))
    path = tmp_path / "log64.csv"
    path.write_text(text)
    chk = check_log(cfg, path, c_dir, with_c=True, build_root=BUILD_ROOT)
    assert chk.ok and chk.variant.numeric_type == "float64"
    u = log.u.copy()
    u[7] = np.nextafter(u[7], np.inf)
    path.write_text(log_csv_text(dataclasses.replace(log, u=u)))
    assert check_log(cfg, path, c_dir, build_root=BUILD_ROOT).twin.first == 7


def test_a_log_that_starts_with_a_reset_starts_there(cfg, sc, twin, tmp_path):
    resets = {0: (cfg.model.u0 + 0.5, cfg.model.y0 + 0.001)}
    log = record_log(cfg, _c_stepper(GENERATED), sc, codec_of(twin), resets=resets)
    assert log.reset[0] and _check(cfg, tmp_path, log, with_c=True).ok
    unmarked = dataclasses.replace(log, reset=np.zeros(log.n, dtype=bool))
    chk = _check(cfg, tmp_path, unmarked)
    assert chk.twin.first == 0  # from init instead: differs at once
