"""The A2L of a fixed-point variant: counts as SLONG/SWORD with one LINEAR conversion per format, checked by pya2l and a2ltool."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
from test_a2l import _a2ltool, _parse
from tools import need_tool

from codegen.cli import main

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"
FIXED_C = ROOT / "generated_c" / "fixed"
M4F = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")
_MAIN = """#include "clutch_gpc.h"
clutch_gpc_instance_t gpc;
clutch_gpc_out_t last;
int main(void)
{
    clutch_gpc_in_t in = {0, 0u, true, 0};
    clutch_gpc_init(&gpc);
    clutch_gpc_step(&gpc, &in, &last);
    return (int)last.status;
}
"""


def _fixed_config(tmp: Path, extra: str = "") -> Path:
    path = tmp / "fixed.toml"
    path.write_text(CONFIG.read_text().replace('numeric_type = "float32"', 'numeric_type = "fixed"')
                    .replace('identified_config = "dq250_identified.toml"', 'identified_config = "x.toml"') + extra)
    return path


@pytest.fixture(scope="module")
def firmware(tmp_path_factory):
    """A Cortex-M4F image of generated_c/fixed with one instance `gpc` and its outputs `last`, with DWARF."""
    cc = need_tool("arm-none-eabi-gcc")
    tmp = tmp_path_factory.mktemp("fw")
    (tmp / "main.c").write_text(_MAIN)
    elf = tmp / "fw.elf"
    subprocess.run([cc, *M4F, "-std=c99", "-O1", "-g", "--specs=nosys.specs", f"-I{FIXED_C}", str(tmp / "main.c"),
                    str(FIXED_C / "clutch_gpc.c"), str(FIXED_C / "clutch_gpc_tables.c"), "-o", str(elf)],
                   check=True, capture_output=True, timeout=120)
    return _fixed_config(tmp), elf


@pytest.fixture(scope="module")
def written(firmware, tmp_path_factory):
    cfg, elf = firmware
    path = tmp_path_factory.mktemp("a2l") / "fx.a2l"
    assert main(["a2l", "--config", str(cfg), "--elf", str(elf), "--instance", "gpc", "--outputs", "last",
                 "--out", str(path)]) == 0
    return path


def _frac(name: str) -> int:
    m = re.search(rf"^#define CLUTCH_GPC_FRAC_{name} (\d+)u$", (FIXED_C / "clutch_gpc.h").read_text(), re.M)
    return int(m.group(1))


def test_counts_are_described_by_linear_conversions_of_the_formats(written):
    text = written.read_text()
    for compu, frac in (("y", "Y"), ("u", "U"), ("gain", "S"), ("ratio", "R")):
        m = re.search(rf"/begin COMPU_METHOD clutch_gpc\.{compu} \"[^\"]*\"\s+LINEAR \"[^\"]*\" \"[^\"]*\"\s+"
                      r"COEFFS_LINEAR (\S+) 0\s", text)
        assert m is not None, compu
        assert float(m.group(1)) == 2.0 ** -_frac(frac)
    parsed = _parse(written)
    assert parsed["warnings"] == [] and set(parsed["layouts"].values()) == {"SLONG"}
    assert parsed["measurements"]["gpc.u_prev"]["datatype"] == "SLONG"
    assert parsed["characteristics"]["clutch_gpc_tables.rows[0].s"]["bytes"] == 3 * 4


def test_a2ltool_checks_it_and_its_strict_update_changes_no_address_or_type(firmware, written, tmp_path):
    proc = _a2ltool(str(written), "--check", "--strict")
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr
    _, elf = firmware
    updated = tmp_path / "updated.a2l"
    proc = _a2ltool(str(written), "--elffile", str(elf), "--update", "ADDRESSES", "--update-mode", "STRICT",
                    "--output", str(updated))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    a, b = _parse(written), _parse(updated)
    assert {k: v["address"] for k, v in a["characteristics"].items()} == \
        {k: v["address"] for k, v in b["characteristics"].items()}
    assert {k: (v["address"], v["datatype"]) for k, v in a["measurements"].items()} == \
        {k: (v["address"], v["datatype"]) for k, v in b["measurements"].items()}


def test_a_float_image_is_refused_for_the_fixed_point_description(tmp_path, firmware):
    """The DWARF says float where the header says int32 counts: one line, nothing written."""
    cfg, _ = firmware
    cc = need_tool("arm-none-eabi-gcc")
    (tmp_path / "main.c").write_text(_MAIN)
    gen = ROOT / "generated_c"
    elf = tmp_path / "float.elf"
    subprocess.run([cc, *M4F, "-std=c99", "-O1", "-g", "--specs=nosys.specs", f"-I{gen}", str(tmp_path / "main.c"),
                    str(gen / "clutch_gpc.c"), str(gen / "clutch_gpc_tables.c"), "-o", str(elf)], check=True,
                   capture_output=True, timeout=120)
    out = tmp_path / "x.a2l"
    assert main(["a2l", "--config", str(cfg), "--elf", str(elf), "--instance", "gpc", "--outputs", "last",
                 "--out", str(out)]) == 2
    assert not out.exists()


def test_16_bit_words_are_swords(tmp_path):
    cfg = _fixed_config(tmp_path, "\n[codegen.fixed]\nword_length = 16\naccumulator = 32\n")
    out = tmp_path / "w16.a2l"
    assert main(["a2l", "--config", str(cfg), "--out", str(out)]) == 0
    parsed = _parse(out)
    assert parsed["warnings"] == [] and set(parsed["layouts"].values()) == {"SWORD"}
    proc = _a2ltool(str(out), "--check", "--strict")
    assert proc.returncode == 0 and "No problems found" in proc.stdout


def _table_offset(elf: Path, symbol: str) -> tuple[int, int]:
    """(file offset, size) of ``symbol``'s bytes in ``elf``."""
    from elftools.elf.elffile import ELFFile

    with open(elf, "rb") as fh:
        e = ELFFile(fh)
        sym = e.get_section_by_name(".symtab").get_symbol_by_name(symbol)[0]
        sec = e.get_section(sym["st_shndx"])
        return sec["sh_offset"] + sym["st_value"] - sec["sh_addr"], sym["st_size"]


def test_the_image_check_compares_the_counts_and_names_a_changed_one(firmware, tmp_path):
    cfg, elf = firmware
    out = tmp_path / "ok"
    assert main(["verify", "--config", str(cfg), "--elf", str(elf), "--out", str(out)]) == 0
    assert "bit-identical to the design" in (out / "image_report.md").read_text()
    # One count more in S[0] of row 3 (u_min, u_max, u0, y0, then rows of t, s[3], r[13]).
    off, size = _table_offset(elf, "clutch_gpc_tables")
    index = 4 + 3 * (1 + 3 + 13) + 1
    data = bytearray(elf.read_bytes())
    value = int.from_bytes(data[off + 4 * index: off + 4 * index + 4], "little", signed=True)
    data[off + 4 * index: off + 4 * index + 4] = (value + 1).to_bytes(4, "little", signed=True)
    bad = tmp_path / "bad.elf"
    bad.write_bytes(bytes(data))
    out = tmp_path / "bad"
    assert main(["verify", "--config", str(cfg), "--elf", str(bad), "--out", str(out)]) == 1
    text = (out / "image_report.md").read_text()
    assert "| value | design | image | counts |" in text and "rows[3].s[0] (d = 3)" in text
    assert "| 1 |" in text and "stay stable" in text
