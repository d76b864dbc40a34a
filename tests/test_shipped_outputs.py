"""The shipped outputs (generated C, golden vectors, example CSV/Parquet) are those of the committed checksums."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from codegen.cli import main

ROOT = Path(__file__).resolve().parents[1]
CHECKSUMS = ROOT / "tests/data/shipped_outputs.sha256"


def _sums() -> dict[str, str]:
    return {name: digest for digest, name in (ln.split("  ", 1) for ln in CHECKSUMS.read_text().splitlines())}


@pytest.mark.parametrize("name", sorted(_sums()))
def test_each_shipped_output_has_its_recorded_checksum(name):
    assert hashlib.sha256((ROOT / name).read_bytes()).hexdigest() == _sums()[name]


def test_the_campaign_example_regenerates_byte_for_byte(tmp_path):
    out = tmp_path / "out"
    assert main(["campaign", "--spec", str(ROOT / "examples/campaign/campaign_small.toml"), "--out", str(out),
                 "--workers", "1"]) == 0
    shipped = [n for n in _sums() if n.startswith("examples/campaign/out/")]
    assert shipped
    for name in shipped:
        assert (out / name.removeprefix("examples/campaign/out/")).read_bytes() == (ROOT / name).read_bytes(), name
