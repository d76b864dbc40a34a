"""Identification of the simulator: fit quality on validation data, the written config, bad operating points."""

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from codegen.base.config import load_config, parse_config
from codegen.model.arx import IdentError
from codegen.design.identified import identified_config, identified_config_text
from codegen.model.identification import identify_from_config
from codegen.model.plant import PlantModel

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cfg():
    return load_config(ROOT / "configs/dq250.toml")


@pytest.fixture(scope="module")
def result(cfg):
    return identify_from_config(cfg)


def test_third_order_arx_fits_validation_data(result):
    assert result.fit_validation > 95.0
    assert np.all(np.abs(result.model.poles()) < 1.0)


def test_dc_gain_matches_the_simulator_equilibria(cfg, result):
    plant = PlantModel(cfg.plant)
    u0, du = cfg.identification.u0, cfg.identification.amplitude
    slope = (plant.equilibrium(u0 + du)[7] - plant.equilibrium(u0 - du)[7]) / (2 * du)
    assert result.model.dc_gain == pytest.approx(slope, rel=0.05)


def test_second_order_fit_depends_on_the_prbs(cfg):
    fits = []
    for hold in (10, 100):
        c = dataclasses.replace(cfg, identification=dataclasses.replace(
            cfg.identification, na=2, nb=2, bit_hold=hold, prbs_bits=8))
        fits.append(identify_from_config(c).fit_validation)
    assert fits[0] < 50.0 < fits[1]


def test_written_config_reads_back_and_designs(cfg, result):
    text = identified_config_text(cfg, result)
    again = parse_config(tomllib.loads(text), source="identified.toml")
    expected = identified_config(cfg, result)
    assert again.model == expected.model and again.gpc == expected.gpc
    assert again.model.source == "identified"
    assert again.gpc.hc == len(result.model.A)
    assert again.actuator.u_max == pytest.approx(PlantModel(cfg.plant).operating_range().u_max)


def test_operating_point_in_the_chatter_band_is_rejected(cfg):
    band = PlantModel(cfg.plant).operating_range().chatter_u
    c = dataclasses.replace(cfg, identification=dataclasses.replace(cfg.identification, u0=sum(band) / 2))
    with pytest.raises(IdentError, match="identification.u0: .* no valve equilibrium"):
        identify_from_config(c)
