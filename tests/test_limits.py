"""Tests of codegen.base.limits and codegen.base.inputs: every bound is enforced at its value, stated in the README."""

from __future__ import annotations

from pathlib import Path

import pytest

from codegen.cli import main
from codegen.base.config import ConfigError, load_config, parse_config
from codegen.base.inputs import InputError, read_text_strict
from codegen.base.limits import LIMITS, limit, limits_markdown
from tools import design_doc

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_states_every_limit():
    assert limits_markdown() in (ROOT / "README.md").read_text(encoding="utf-8")
    assert len({lim.field for lim in LIMITS}) == len(LIMITS)


# (tables, accepted at the bound, rejected one past it, the message of the rejection)
EDGES = [
    ({"gpc": {"d_max": 125}}, {"gpc": {"d_max": 126}}, "gpc.d_max: d = 0..126 gives a gain table"),
    ({"gpc": {"d_max": 87}, "codegen": {"numeric_type": "float64"}},
     {"gpc": {"d_max": 88}, "codegen": {"numeric_type": "float64"}}, "gpc.d_max: d = 0..88"),
    ({"gpc": {"horizon_rule": "free", "hc": 200}}, {"gpc": {"horizon_rule": "free", "hc": 201}},
     "gpc.hc: 201 is over the limit of 200"),
    ({"gpc": {"horizon_rule": "free", "hp_after_delay": 2000}},
     {"gpc": {"horizon_rule": "free", "hp_after_delay": 2001}}, "gpc.hp_after_delay: 2001 is over"),
    ({"compare": {"runs": 10_000, "duration": 0.3}}, {"compare": {"runs": 10_001, "duration": 0.3}},
     "compare.runs: 10001 is over the limit of 10,000 runs"),
    ({"compare": {"runs": 1000, "duration": 10.0}}, {"compare": {"runs": 1000, "duration": 10.001}},
     "compare.runs: 1,000 runs x 10,001 samples"),
    ({"simulate": {"duration": 1000.0}}, {"simulate": {"duration": 1000.01}}, "simulate.duration: 1000.01 s"),
    ({"compare": {"spread": {"runs": 10_000}}}, {"compare": {"spread": {"runs": 10_001}}},
     "compare.spread.runs: 10001 is over"),
    ({"identification": {"prbs_bits": 10, "bit_hold": 977, "settle_time": 0.0}},
     {"identification": {"prbs_bits": 10, "bit_hold": 978, "settle_time": 0.0}},
     "identification.bit_hold: the experiment of 1,000,494 samples"),
    ({"model": {"A": [1.0] + [0.0] * 20}}, {"model": {"A": [1.0] + [0.0] * 21}}, "model.A: 22 coefficients"),
]


@pytest.mark.parametrize("ok, bad, message", EDGES)
def test_each_bound_is_accepted_at_its_value_and_refused_past_it(ok, bad, message):
    parse_config(design_doc(**ok), "c.toml")
    with pytest.raises(ConfigError) as err:
        parse_config(design_doc(**bad), "c.toml")
    assert str(err.value).startswith("c.toml: ") and message in str(err.value), str(err.value)
    assert "(README, Limits)" in str(err.value) and "\n" not in str(err.value)


def test_a_config_over_the_file_cap_or_a_device_is_refused_without_reading_it_all(tmp_path):
    big = tmp_path / "big.toml"
    text = (ROOT / "configs/dq250.toml").read_text()
    big.write_text(text + "#" * (limit("config file") - len(text.encode()) + 1))
    with pytest.raises(ConfigError, match="larger than the 1 MiB limit"):
        load_config(big)
    with pytest.raises(ConfigError, match="/dev/zero: not a regular file"):
        load_config("/dev/zero")
    with pytest.raises(ConfigError, match="is a folder"):
        load_config(tmp_path)


def test_deep_nesting_is_refused(tmp_path):
    for depth in (9, 100_000):
        p = tmp_path / f"deep{depth}.toml"
        body = (ROOT / "configs/dq250.toml").read_text().replace(
            "A = [1.0, -1.781, 0.8039]", "A = " + "[" * depth + "1.0" + "]" * depth)
        p.write_text(body)
        with pytest.raises(ConfigError, match="nested deeper than 8 levels"):
            load_config(p)


@pytest.mark.parametrize("blob, line, byte", [(b"a\nb\n\xff\n", 3, "0xff"), (b"\xc3(\n", 1, "0xc3"),
                                              (b"ok\n" * 5 + b"x\x80", 6, "0x80")])
def test_a_bad_byte_is_named_by_its_line(tmp_path, blob, line, byte):
    p = tmp_path / "f.csv"
    p.write_bytes(blob)
    with pytest.raises(InputError) as err:
        read_text_strict(p, 1000)
    assert str(err.value) == f"{p}: line {line}: not UTF-8 (byte {byte})"


def test_utf8_text_with_a_bom_reads_and_a_nul_is_refused(tmp_path):
    p = tmp_path / "f.csv"
    p.write_bytes("\ufeffsc,ca\nä\n".encode())
    assert read_text_strict(p, 1000) == "sc,ca\nä\n"
    p.write_bytes(b"a\n\x00b")
    with pytest.raises(InputError, match="line 2: a NUL character"):
        read_text_strict(p, 1000)


@pytest.mark.parametrize("argv, message", [
    (["verify", "--long", str(limit("verify --long") + 1)], "--long: 2,000,001 is over the limit"),
    (["verify", "--long", "-1"], "--long: must be >= 0"),
    (["compare", "--runs", str(limit("compare.runs, --runs") + 1)], "--runs: 10,001 is over the limit"),
])
def test_flags_over_their_bound_are_refused_before_any_work(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("codegen: error: ") and message in err and "\n" not in err
    assert not out.exists()
