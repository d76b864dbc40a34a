"""Tests of the configuration schema and its one-line errors."""

import tomllib
from pathlib import Path

import pytest

from codegen.base.config import ConfigError, load_config, parse_config
from codegen.base.config_toml import config_to_toml
from codegen.base.cnames import check_c_identifier
from tools import design_doc

ROOT = Path(__file__).resolve().parents[1]


def test_default_config_reproduces_the_paper():
    cfg = load_config(ROOT / "configs/dq250.toml")
    assert cfg.T == 1e-3
    assert cfg.model.source == "paper"
    assert cfg.model.A == (1.0, -1.781, 0.8039)
    assert cfg.model.B == (3.312e-5, 1.22e-4)
    assert (cfg.gpc.d_min, cfg.gpc.d_max) == (0, 12)
    assert cfg.gpc.hc == cfg.model.na + 1 == 3
    assert (cfg.gpc.hi_after_delay, cfg.gpc.hp_after_delay) == (1, cfg.gpc.hc)
    assert cfg.plant.K_q == 5.3418 and cfg.plant.alpha == 2e-5


def test_hc_and_hp_default_from_the_model_order():
    cfg = parse_config(design_doc(model={"A": [1.0, -0.5], "B": [1.0]}))
    assert cfg.gpc.hc == 2 and cfg.gpc.hp_after_delay == 2


def test_round_trip_through_toml():
    cfg = load_config(ROOT / "configs/dq250.toml")
    again = parse_config(tomllib.loads(config_to_toml(cfg)), source=cfg.source)
    assert again == cfg


def test_the_parsed_can_table_is_kept_but_changes_neither_equality_repr_nor_toml():
    from codegen.base.can_table import parse_can_table
    from codegen.network.can_frames import can_spec_of_config

    can = {"messages": [{"name": "SEN", "id": 0x100, "dlc": 2, "period": 0.001, "role": "sensor"},
                        {"name": "ACT", "id": 0x110, "dlc": 2, "period": 0.001, "role": "actuator"}]}
    plain = parse_config(design_doc())
    cfg = parse_config(design_doc(can=can))
    assert plain.can is None and cfg.can == parse_can_table(can, "<config>")
    assert can_spec_of_config(cfg) is cfg.can and can_spec_of_config(plain).sensor != "SEN"
    assert cfg == plain and repr(cfg) == repr(plain) and config_to_toml(cfg) == config_to_toml(plain)


def test_omega_warnings_name_omega_1_and_omega_3():
    cfg = load_config(ROOT / "configs/dq250.toml")
    warnings = cfg.plant.omega_warnings()
    assert len(warnings) == 2
    assert "omega_1" in warnings[0] and "1.17e+07" in warnings[0]
    assert "omega_3" in warnings[1] and "1.04e+04" in warnings[1]


def test_listed_omegas_rescale_the_volumes():
    cfg = parse_config(design_doc(plant={"omega_source": "listed"}))
    p = cfg.plant
    vc, vd, vt = p.effective_volumes()
    assert p.beta_e * p.K_1 / vc == pytest.approx(p.omega_1, rel=1e-12)
    assert p.beta_e * p.K_ce / vt == pytest.approx(p.omega_3, rel=1e-12)


BAD = [
    ({"gpc": {"lambda": -1.0}}, "gpc.lambda: must be >= 0"),
    ({"gpc": {"horizon_rule": "free", "hi_after_delay": 3, "hp_after_delay": 2}}, "gpc.hp_after_delay: hp < hi"),
    ({"gpc": {"hc": 5}}, "gpc.hc: 5 breaks horizon_rule = \"paper\""),
    ({"gpc": {"t_filter": [1.0, -1.2]}}, "gpc.t_filter: roots must lie inside the unit circle"),
    ({"gpc": {"t_filter": [0.5, -0.2]}}, "gpc.t_filter: must be monic"),
    ({"compare": {"spread": {"parameters": ["nope"]}}}, "compare.spread.parameters: 'nope' is not"),
    ({"requirements": {"rise_time_max": -1.0}}, "requirements.rise_time_max: must be >= 0"),
    ({"codegen": {"method": "bogus"}}, "codegen.method: must be one of"),
    ({"gpc": {"t_filter": [1.0] + [0.0] * 7}}, "gpc.t_filter: at most 6 roots"),
    ({"compare": {"spread": {"percent": 60.0}}}, "compare.spread.percent: must be in [0, 50]"),
    ({"compare": {"spread": {"parameters": ["w"]}}}, "compare.spread.parameters: 'w' does not enter"),
    ({"compare": {"spread": {"parameters": []}}}, "compare.spread.parameters: no spread plants"),
    ({"gpc": {"d_max": 3000}}, "gpc.d_max: 3000 is over the limit of 1,000 samples"),
    # 127 rows x (T + 3 S + 127 R) x 4 bytes = 66,548 > 65,536
    ({"gpc": {"d_max": 126}}, "gpc.d_max: d = 0..126 gives a gain table of at least 66,548 bytes"),
    ({"actuator": {"u_max": 1e39}}, "actuator.u_max: 1e+39 is outside float32's finite range"),
    ({"model": {"u0": 50.0}}, "model.u0: 50.0 V is outside the actuator range"),
    ({"tune": {"t_order": [7.0]}}, "tune.t_order: values must be integers in [0, 6]"),
    ({"gpc": {"d_min": 5, "d_max": 2}}, "gpc.d_max: delay range is empty"),
    ({"sampling": {"T": -1e-3}}, "sampling.T: must be in [1e-6, 1] s"),
    ({"plant": {"P_S": 1e300}}, "plant.P_S: 1e+300 is outside 1e-6..1e6 x Table 1"),
    ({"identification": {"validation_seed": 0}}, "identification.validation_seed: must be in 1..2^prbs_bits - 1"),
    ({"codegen": {"prefix": "clutch_"}}, "codegen.prefix: prefix 'clutch_' must not end with"),
    ({"gpc": {"lamda": 1.0}}, "gpc.lamda: unknown key"),
    ({"gpc": {"hc": 2.5}}, "gpc.hc: must be an integer"),
    ({"gpc": {"hc": True}}, "gpc.hc: must be an integer"),
    ({"plant": {"R": "0.2"}}, "plant.R: must be a number"),
    ({"plant": {"L": 0.0}}, "plant.L: must be > 0"),
    ({"model": {"A": [2.0, 1.0]}}, "model.A: must be monic"),
    ({"model": {"B": [1.0, -1.0]}}, "model.B: B(1) = 0"),
    ({"model": {"source": "magic"}}, "model.source: must be"),
    ({"codegen": {"prefix": "1abc"}}, "codegen.prefix"),
    ({"codegen": {"prefix": "static"}}, "is a C keyword"),
    ({"codegen": {"numeric_type": "int8"}}, "codegen.numeric_type"),
    ({"actuator": {"u_min": 5.0, "u_max": 1.0}}, "actuator.u_max"),
    ({"networks": {}}, "networks: unknown table"),
    ({"network": {"loss_sc": 1.0}}, "network.loss_sc: must be a probability in [0, 1)"),
    ({"network": {"sc_delay": [0, 9]}}, "network.sc_delay: round-trip delay up to 15 samples is outside"),
    ({"gpc": {"schedule_window": 0}}, "gpc.schedule_window: N must be in 1..1000"),
    ({"can": {"bit_rate": -1}}, "can.bit_rate"),
    ({"gpc": {"reference_alpha": 1.0}}, "gpc.reference_alpha"),
]


@pytest.mark.parametrize("data, message", BAD)
def test_bad_fields_give_one_line_naming_file_and_field(data, message):
    with pytest.raises(ConfigError) as err:
        parse_config(design_doc(**data), source="bad.toml")
    text = str(err.value)
    assert text.startswith("bad.toml: ")
    assert message in text
    assert "\n" not in text


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[gpc\nhc = 3\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


@pytest.mark.parametrize(
    "name",
    ["", "1abc", "_x", "a b", "x;system(\"\")", "caf\u00e9", "int", "while", "a__b", "x" * 25, "a-b"],
)
def test_prefix_rejects_non_identifiers(name):
    assert check_c_identifier(name) is not None


@pytest.mark.parametrize("name", ["clutch_gpc", "ecu1_ctrl", "G"])
def test_prefix_accepts_identifiers(name):
    assert check_c_identifier(name) is None


def test_round_trip_below_the_table_is_rejected():
    with pytest.raises(ConfigError, match="network.sc_delay: round-trip delay down to 0 samples is outside"):
        parse_config(design_doc(gpc={"d_min": 5, "d_max": 12}), source="bad.toml")
    cfg = parse_config(design_doc(gpc={"d_min": 2, "d_max": 12}, network={"sc_delay": [1, 6], "ca_delay": [1, 6]}))
    assert cfg.network.min_round_trip == 2
