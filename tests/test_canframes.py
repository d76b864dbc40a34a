"""Tests of codegen.network.can_frames and the CAN frames of examples/ecu_task: the DBC, the cantools C, its twin, the loop."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from decimal import Decimal, localcontext
from fractions import Fraction
from pathlib import Path

import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen.base.can_table import default_can_spec, load_dbc, parse_can_table
from codegen.network.can_bounds import delay_bounds
from codegen.network.can_frames import (
    CanFramesError,
    check_can_c,
    f32_of_decimal,
    load_loop_frames,
    render_can_c,
    write_can_c,
)
from codegen.cli import main
from codegen.base.config import load_config
from tools import need_tool

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "configs" / "dq250.dbc"
CFG = ROOT / "configs" / "dq250.toml"
EXAMPLE = ROOT / "examples" / "ecu_task"
CAN_DIR = EXAMPLE / "can"
STRICT = ["-std=c99", "-ffp-contract=off", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wdouble-promotion",
          "-Wshadow", "-Wcast-qual", "-Wfloat-equal", "-Werror"]


def _twin_module():
    spec = importlib.util.spec_from_file_location("ecu_task_twin", EXAMPLE / "twin.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up
    spec.loader.exec_module(mod)
    return mod


twin = _twin_module()


@pytest.fixture(scope="module")
def frames():
    return load_loop_frames(DBC, u_range=(0.0, 12.0))


# --- the DBC is the message set of the delay analysis ------------------------------------------

def test_the_dbc_is_the_default_message_set():
    assert load_dbc(DBC) == default_can_spec().messages  # names, ids, lengths, periods, order
    spec = parse_can_table({"dbc": DBC.name, "sensor": "CLUTCH_SENSOR", "actuator": "CLUTCH_VALVE_CMD"},
                           "<test>", base_dir=DBC.parent)
    assert delay_bounds(spec, 1e-3).d_max == delay_bounds(default_can_spec(), 1e-3).d_max


def test_the_loop_signals(frames):
    y, u = frames.y, frames.u
    assert (frames.sensor.frame_id, frames.sensor.length, frames.actuator.frame_id, frames.actuator.length) == \
        (0x100, 4, 0x110, 4)
    assert (y.start, y.length, y.signed, y.scale_f, y.unit) == (0, 24, True, np.float32(2.0 ** -26), "m")
    assert (u.start, u.length, u.signed, u.scale_f, u.unit) == (0, 24, False, np.float32(2.0 ** -20), "V")
    for idx in (frames.sensor_index, frames.actuator_index):
        assert (idx.start, idx.length, idx.signed, idx.scale, idx.offset) == (24, 8, False, 1, 0)


# --- the twin's arithmetic -------------------------------------------------------------------

def test_f32_of_decimal_rounds_once_like_the_compiler(tmp_path):
    # 1 + 2^-24 + 2^-60: above the midpoint between 1 and 1 + 2^-23, but the double nearest to it
    # is the midpoint itself, which rounds to even (1.0): rounding twice is one ulp off.
    with localcontext() as ctx:
        ctx.prec = 80  # exact: 2^-60 has 60 decimal places
        text = str(Decimal(1) + Decimal(2) ** -24 + Decimal(2) ** -60)
    assert Fraction(text) == 1 + Fraction(1, 2 ** 24) + Fraction(1, 2 ** 60)
    assert np.float32(float(text)) == np.float32(1.0)
    assert f32_of_decimal(text) == np.nextafter(np.float32(1.0), np.float32(2.0))
    cc = need_tool("gcc")
    src = tmp_path / "lit.c"
    src.write_text('#include <stdio.h>\n#include <string.h>\n#include <stdint.h>\n'
                   f'int main(void) {{ float f = {text}f; uint32_t b; memcpy(&b, &f, 4); '
                   'printf("%08x\\n", (unsigned)b); return 0; }\n')
    subprocess.run([cc, *STRICT, "-o", str(tmp_path / "lit"), str(src)], check=True)
    out = subprocess.run([str(tmp_path / "lit")], capture_output=True, text=True, check=True).stdout.strip()
    assert int(out, 16) == int(np.asarray(f32_of_decimal(text)).view(np.uint32))


_DB = cantools.database.load_file(DBC)
_FRAMES = load_loop_frames(DBC)


@settings(max_examples=200, deadline=None)
@given(pos=st.integers(-(1 << 23), (1 << 23) - 1), volt=st.integers(0, (1 << 24) - 1),
       i=st.integers(0, 255), j=st.integers(0, 255))
def test_raw_packing_equals_cantools(pos, volt, i, j):
    db, f = _DB, _FRAMES
    for codec, raw in ((f.sensor, {"PISTON_POS": pos, "SAMPLE_INDEX": i}),
                       (f.actuator, {"VALVE_VOLTAGE": volt, "SAMPLE_INDEX": j})):
        msg = db.get_message_by_name(codec.name)
        data = codec.pack(raw)
        assert data == msg.encode(raw, scaling=False)
        assert codec.unpack(data) == msg.decode(data, scaling=False) == raw


def test_cantools_python_rounds_where_the_generated_c_truncates(frames):
    # Why the twin is not cantools' encode_message: 1.75 quanta is 2 there and 1 in the C.
    msg = cantools.database.load_file(DBC).get_message_by_name("CLUTCH_SENSOR")
    q = 2.0 ** -26
    assert msg.decode(msg.encode({"PISTON_POS": 1.75 * q, "SAMPLE_INDEX": 0}), scaling=False)["PISTON_POS"] == 2
    assert frames.y.encode(np.float32(1.75 * q)) == 1 and frames.y.encode(np.float32(-1.75 * q)) == -1


_HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "dq250_can.h"

static unsigned long fbits(float v) { uint32_t b; memcpy(&b, &v, sizeof(b)); return (unsigned long)b; }

int main(void)
{
    char line[128];
    while (fgets(line, (int)sizeof(line), stdin) != NULL) {
        char *end;
        const float v = strtof(line + 2, &end);
        const long n = strtol(line + 2, &end, 10);
        uint8_t d[8] = { 0u };
        if (line[0] == 'Y') {
            printf("%ld %d\n", (long)dq250_can_clutch_sensor_piston_pos_encode(v),
                   dq250_can_clutch_sensor_piston_pos_is_in_phys_range(v) ? 1 : 0);
        } else if (line[0] == 'U') {
            printf("%lu %d\n", (unsigned long)dq250_can_clutch_valve_cmd_valve_voltage_encode(v),
                   dq250_can_clutch_valve_cmd_valve_voltage_is_in_phys_range(v) ? 1 : 0);
        } else if (line[0] == 'y') {
            struct dq250_can_clutch_sensor_t m, back;
            m.piston_pos = (int32_t)n;
            m.sample_index = (uint8_t)(n & 0xff);
            (void)dq250_can_clutch_sensor_pack(d, &m, sizeof(d));
            (void)dq250_can_clutch_sensor_unpack(&back, d, 4u);
            printf("%08lx %02x%02x%02x%02x %ld\n", fbits(dq250_can_clutch_sensor_piston_pos_decode(back.piston_pos)),
                   d[0], d[1], d[2], d[3], (long)back.piston_pos);
        } else {
            struct dq250_can_clutch_valve_cmd_t m, back;
            m.valve_voltage = (uint32_t)n;
            m.sample_index = (uint8_t)(n & 0xff);
            (void)dq250_can_clutch_valve_cmd_pack(d, &m, sizeof(d));
            (void)dq250_can_clutch_valve_cmd_unpack(&back, d, 4u);
            printf("%08lx %02x%02x%02x%02x %lu\n", fbits(dq250_can_clutch_valve_cmd_valve_voltage_decode(back.valve_voltage)),
                   d[0], d[1], d[2], d[3], (unsigned long)back.valve_voltage);
        }
    }
    return 0;
}
"""


def test_the_twin_codec_equals_the_generated_c(tmp_path, frames):
    cc = need_tool("gcc")
    (tmp_path / "h.c").write_text(_HARNESS)
    exe = tmp_path / "h"
    subprocess.run([cc, "-O2", *STRICT, "-Wno-double-promotion", f"-I{CAN_DIR}", "-o", str(exe), str(tmp_path / "h.c"),
                    str(CAN_DIR / "dq250_can.c")], check=True)
    rng = np.random.default_rng(5)
    q_y, q_u = 2.0 ** -26, 2.0 ** -20
    ys = [0.0, -0.0, 0.125, -0.125, 0.125 - q_y, 0.13, -0.1251, 1.5 * q_y, -1.5 * q_y, 0.01, 0.015, 1e-30,
          *rng.uniform(-0.13, 0.13, 300), *(rng.integers(-(1 << 23), 1 << 23, 100) + 0.5) * q_y]
    us = [0.0, -0.0, 12.0, 16.0 - q_u, -1e-9, -3.0, 0.5 * q_u, 1.5 * q_u, 2.2174, *rng.uniform(-1.0, 16.0, 300)]
    ys32 = [np.float32(v) for v in ys]
    us32 = [np.float32(v) for v in us]
    y_raw = [int(v) for v in rng.integers(-(1 << 23), 1 << 23, 300)] + [-(1 << 23), (1 << 23) - 1, -1, 0]
    u_raw = [int(v) for v in rng.integers(0, 1 << 24, 300)] + [0, (1 << 24) - 1]
    lines = ([f"Y {float(v).hex()}" for v in ys32] + [f"U {float(v).hex()}" for v in us32]
             + [f"y {v}" for v in y_raw] + [f"u {v}" for v in u_raw])
    out = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True,
                         check=True).stdout.splitlines()
    expect = []
    for sig, values in ((frames.y, ys32), (frames.u, us32)):
        expect.extend(f"{sig.encode(v)} {int(sig.in_phys_range(v))}" for v in values)
    for codec, sig, raws in ((frames.sensor, frames.y, y_raw), (frames.actuator, frames.u, u_raw)):
        for n in raws:
            data = codec.pack({sig.name: n, "SAMPLE_INDEX": n & 0xFF})
            back = codec.unpack(data)[sig.name]
            bits = int(np.asarray(sig.decode(back)).view(np.uint32))
            expect.append(f"{bits:08x} {data.hex()} {back}")
    assert out == expect
    # Outside the range too (where C defines the conversion): 0.13 m is beyond 24 bits, and a
    # voltage below 0 encodes as 0 (cantools_unsigned_from_double), as in the C.
    assert frames.y.encode(np.float32(0.13)) > (1 << 23) and frames.u.encode(np.float32(-3.0)) == 0


# --- codegen can-c ------------------------------------------------------------------------

def test_the_committed_c_is_what_can_c_generates(capsys):
    assert check_can_c(DBC, CAN_DIR) == ""
    assert main(["can-c", "--config", str(CFG), "--dbc", str(DBC), "--out", str(CAN_DIR), "--check"]) == 0
    assert "is up to date" in capsys.readouterr().out


def test_can_c_is_deterministic_and_undated(tmp_path):
    a, b = render_can_c(DBC), render_can_c(DBC)
    assert a == b and set(a) == {"dq250_can.h", "dq250_can.c"}
    for text in a.values():
        assert not re.search(r"\b(Mon|Tue|Wed|Thu|Fri|Sat|Sun) (Jan|Feb|Mar|Apr|May|Jun|Jul|Aug|Sep|Oct|Nov|Dec)\b", text)
        assert f"from dq250.dbc (sha256:" in text and "by codegen can-c" in text
    out = tmp_path / "can"
    write_can_c(DBC, out)
    assert {p.name: p.read_text() for p in out.iterdir()} == a


def test_can_c_check_fails_with_a_diff_on_drift(tmp_path, capsys):
    out = tmp_path / "can"
    shutil.copytree(CAN_DIR, out)
    src = out / "dq250_can.c"
    src.write_text(src.read_text().replace("((float)value * 1.4901161193847656e-08f)", "((float)value * 1.4901162e-08f)"))
    assert main(["can-c", "--config", str(CFG), "--dbc", str(DBC), "--out", str(out), "--check"]) == 1
    cap = capsys.readouterr()
    assert "-    return ((float)value * 1.4901162e-08f);" in cap.out
    assert cap.err.strip().endswith("run `codegen can-c` and commit the result")
    # A changed DBC (even a comment) changes the header: the check names the DBC's hash.
    dbc = tmp_path / "dq250.dbc"
    dbc.write_text(DBC.read_text().replace("about 15 nm", "about 14.9 nm"))
    assert "sha256:" in check_can_c(dbc, CAN_DIR)
    assert main(["can-c", "--config", str(CFG), "--dbc", str(dbc), "--out", str(out)]) == 0
    assert check_can_c(dbc, out) == ""


def _bad(tmp_path, old, new, count=1):
    text = DBC.read_text()
    assert old in text
    p = tmp_path / "bad.dbc"
    p.write_text(text.replace(old, new, count))
    return p


@pytest.mark.parametrize("old, new, reason", [
    ("SG_ PISTON_POS :", "SG_ PISTON_X :", r"CLUTCH_SENSOR\.PISTON_POS: missing \(the measured displacement y\)"),
    ('"m" TCU', '"mm" TCU', r"CLUTCH_SENSOR\.PISTON_POS: unit 'mm', the design's is 'm'"),
    ("SG_ SAMPLE_INDEX : 24|8@1+ (1,0) [0|255] \"\" TCU", "SG_ SAMPLE_INDEX : 24|8@1- (1,0) [-128|127] \"\" TCU",
     r"CLUTCH_SENSOR\.SAMPLE_INDEX: must be an unsigned 8-bit counter"),
    ("[0|15.99999904632568359375]", "[0|9.5]",
     r"CLUTCH_VALVE_CMD\.VALVE_VOLTAGE: range \[0, 9\.5\] V does not hold actuator\.u_min\.\.u_max \[0, 12\] V"),
    ("0|24@1- (1.490116119384765625E-08,0) [-0.125|0.124999985098838806152343750]",
     "0|24@1- (1.490116119384765625E-08,0) [-0.25|0.25]", r"CLUTCH_SENSOR\.PISTON_POS: range end -0\.25 m does not fit 24"),
    ("SG_ VALVE_VOLTAGE : 0|24@1+", "SG_ VALVE_VOLTAGE : 7|24@0+",
     r"CLUTCH_VALVE_CMD\.VALVE_VOLTAGE: byte order big_endian: the frame twin models Intel"),
    ("BO_ 256 CLUTCH_SENSOR: 4 CPS", "BO_ 256 CLUTCH_SENSOR: 8 CPS",
     r"CLUTCH_SENSOR: id 0x100, 8 bytes, period 0\.001 s differ from the message set's id 0x100, 4 bytes"),
    ("BO_ 272 CLUTCH_VALVE_CMD: 4 TCU", "BO_ 273 CLUTCH_VALVE_CMD: 4 TCU", r"bad\.dbc: "),
    ('BA_ "GenMsgCycleTime" BO_ 256 1;', "", r"message 'CLUTCH_SENSOR': no cycle time"),
])
def test_bad_dbc_is_one_line_exit_2(tmp_path, capsys, old, new, reason):
    bad = _bad(tmp_path, old, new)
    assert main(["can-c", "--config", str(CFG), "--dbc", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"codegen: error: {bad}: ")
    assert re.search(reason, err), err
    assert not (tmp_path / "out").exists()


def test_a_float_signal_is_refused(tmp_path):
    bad = _bad(tmp_path, 'BA_DEF_ BO_ "GenMsgCycleTime"',
               'SIG_VALTYPE_ 272 VALVE_VOLTAGE : 1;\nBA_DEF_ BO_ "GenMsgCycleTime"')
    text = bad.read_text().replace("0|24@1+ (9.5367431640625E-07,0)", "0|32@1- (1,0)")
    bad.write_text(text.replace(' SG_ SAMPLE_INDEX : 24|8@1+ (1,0) [0|255] "" VDU\n', ""))
    with pytest.raises(CanFramesError, match=r"VALVE_VOLTAGE: an IEEE float signal \(SIG_VALTYPE_\)"):
        load_loop_frames(bad)


# --- the example's closed loop, through the encoded frames, bit for bit ----------------------

def _copy_example(dst: Path) -> Path:
    shutil.copytree(EXAMPLE, dst, ignore=shutil.ignore_patterns("build", "__pycache__"))
    return dst


def _make(example: Path, build: Path, target: str, *extra: str) -> subprocess.CompletedProcess:
    need_tool("make")
    proc = subprocess.run(["make", "-C", str(example), f"BUILD={build}", f"GEN={ROOT / 'generated_c'}", *extra,
                           target], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "warning" not in proc.stderr
    return proc


@pytest.fixture(scope="module")
def clean_twin(frames):
    return twin.EcuLoopTwin(load_config(CFG), frames).run()


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_the_host_loop_through_the_frames_equals_the_twin_bit_for_bit(tmp_path, compiler, clean_twin):
    cc = need_tool(compiler)
    _make(EXAMPLE, tmp_path, "host", f"CC={cc}")
    c = twin.run_c(tmp_path / "ecu_task")
    assert len(c) == twin.TICKS
    assert twin.first_mismatch(c, clean_twin) is None
    # The run is a real closed loop: new frames and missing ones, several delay rows, three setpoints.
    assert {t.delay for t in c} >= {4, 5, 6} and any(t.status & 2 for t in c) and not all(t.status & 2 for t in c)


def test_the_cortex_m4f_image_links_warning_free(tmp_path):
    need_tool("arm-none-eabi-gcc")
    proc = _make(EXAMPLE, tmp_path, "m4f")
    assert "-mfpu=fpv4-sp-d16" in proc.stdout and "-Werror" in proc.stdout
    assert (tmp_path / "ecu_task_m4f.elf").is_file()


def _first_twin_difference(a, b) -> int:
    return next(x.k for x, y in zip(a, b) if x != y)


class _FlipLsb(twin.EcuLoopTwin):
    def decode_y(self, raw):
        return self.frames.y.decode(raw ^ 1)


class _IndexOneOld(twin.EcuLoopTwin):
    def age(self, now8, index):
        return (now8 - index + 1) & 0xFF


@pytest.mark.parametrize("where, old, new, faulty", [
    # one bit of the decoded displacement (the generated decoder reads PISTON_POS with its LSB flipped)
    ("can/dq250_can.c", "return ((float)value * 1.4901161193847656e-08f);",
     "return ((float)(value ^ 1) * 1.4901161193847656e-08f);", _FlipLsb),
    # a wrong frame index: the task takes each frame for one sample older than it is
    ("ecu_task.c", "(uint8_t)(now8 - m.sample_index)", "(uint8_t)(now8 - m.sample_index + 1u)", _IndexOneOld),
])
def test_the_comparison_fails_on_an_injected_fault(tmp_path, frames, clean_twin, where, old, new, faulty):
    need_tool("gcc")
    example = _copy_example(tmp_path / "ecu_task")
    src = example / where
    text = src.read_text()
    assert text.count(old) == 1
    src.write_text(text.replace(old, new))
    _make(example, tmp_path / "build", "host", "CC=gcc")
    c = twin.run_c(tmp_path / "build" / "ecu_task")
    bad = twin.first_mismatch(c, clean_twin)
    assert bad is not None
    # Caught at the tick predicted independently: where the twin with the same fault first differs.
    faulted = faulty(load_config(CFG), frames).run()
    assert bad[0] == _first_twin_difference(faulted, clean_twin)
    assert twin.first_mismatch(c, faulted) is None  # and the faulty C is exactly the faulty twin


def test_the_loop_in_float64(tmp_path):
    need_tool("gcc")
    text = CFG.read_text()
    assert text.count('numeric_type = "float32"') == 1
    cfg_path = tmp_path / "dq250_f64.toml"
    cfg_path.write_text(text.replace('numeric_type = "float32"', 'numeric_type = "float64"'))
    gen = tmp_path / "gen"
    assert main(["build", "--config", str(cfg_path), "--out", str(gen)]) == 0
    proc = subprocess.run(["make", "-C", str(EXAMPLE), f"BUILD={tmp_path / 'b'}", f"GEN={gen}", "CC=gcc", "host"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    c = twin.run_c(tmp_path / "b" / "ecu_task")
    cfg = load_config(cfg_path)
    t = twin.EcuLoopTwin(cfg, load_loop_frames(DBC, u_range=(0.0, 12.0))).run()
    assert twin.first_mismatch(c, t) is None and len(c) == twin.TICKS
    assert any(x.u > 0xFFFFFFFF for x in c)  # 64-bit reals in the trace


def test_make_check_runs_the_comparison(tmp_path):
    need_tool("gcc")
    proc = _make(EXAMPLE, tmp_path, "check", "CC=gcc", f"PYTHON={sys.executable}")
    assert "bit-exact: 3000 ticks" in proc.stdout
