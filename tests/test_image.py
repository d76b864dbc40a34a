"""Tests of verify.regression.image: the table of a Cortex-M4F image of examples/ecu_task against the design."""

from __future__ import annotations

import shutil
import struct
import subprocess
from pathlib import Path

import pytest

from codegen.cli import main
from codegen.base.config import load_config
from tools import build_m4f_image, need_tool
from verify.regression.image import ImageError, check_image

ROOT = Path(__file__).resolve().parents[1]
CFG = ROOT / "configs/dq250.toml"


@pytest.fixture(scope="module")
def image(tmp_path_factory) -> Path:
    return build_m4f_image(tmp_path_factory)


def _table_offset(elf: Path, symbol: str = "clutch_gpc_tables") -> tuple[int, int]:
    """File offset and address of the symbol, read with binutils (independent of the module under test)."""
    nm = subprocess.run(["arm-none-eabi-nm", str(elf)], check=True, capture_output=True, text=True).stdout
    addr = next(int(line.split()[0], 16) for line in nm.splitlines() if line.endswith(" " + symbol))
    sections = subprocess.run(["arm-none-eabi-readelf", "-SW", str(elf)], check=True, capture_output=True,
                              text=True).stdout
    for line in sections.splitlines():
        parts = line.replace("[ ", "[").split()
        if len(parts) > 5 and parts[2] == "PROGBITS":
            start, off, size = int(parts[3], 16), int(parts[4], 16), int(parts[5], 16)
            if start <= addr < start + size:
                return off + addr - start, addr
    raise AssertionError("symbol in no section")


def test_a_fresh_image_holds_the_design_bit_for_bit(image):
    rep = check_image(load_config(CFG), image)
    assert rep.ok and rep.values == 4 + 13 * (1 + 3 + 13) and rep.size == rep.values * 4
    assert rep.byte_order == "little" and rep.address == _table_offset(image)[1]


def test_a_patched_float_is_named_with_its_ulps_and_the_rows_stability(image, tmp_path, capsys):
    patched = tmp_path / "patched.elf"
    shutil.copy(image, patched)
    offset, _ = _table_offset(patched)
    index = 4 + 3 * 17 + 1 + 1  # rows[3].s[1]
    blob = bytearray(patched.read_bytes())
    (value,) = struct.unpack_from("<f", blob, offset + 4 * index)
    bits = struct.unpack_from("<I", blob, offset + 4 * index)[0]
    struct.pack_into("<I", blob, offset + 4 * index, bits + 3)  # 3 ulps away
    patched.write_bytes(bytes(blob))
    rep = check_image(load_config(CFG), patched)
    assert [d.name for d in rep.diffs] == ["rows[3].s[1] (d = 3)"]
    assert rep.diffs[0].design == value and rep.diffs[0].ulps == 3
    assert [s.row for s in rep.stability] == [3] and rep.stability[0].stable
    # Through the CLI: exit 1, the coefficient named.
    assert main(["verify", "--config", str(CFG), "--elf", str(patched), "--out", str(tmp_path / "r")]) == 1
    assert "rows[3].s[1] (d = 3)" in capsys.readouterr().out
    assert "rows[3].s[1]" in (tmp_path / "r/image_report.md").read_text()


def test_a_large_edit_that_destabilises_the_row_is_said(image, tmp_path):
    patched = tmp_path / "big.elf"
    shutil.copy(image, patched)
    offset, _ = _table_offset(patched)
    blob = bytearray(patched.read_bytes())
    index = 4 + 3 * 17 + 1 + 1
    (value,) = struct.unpack_from("<f", blob, offset + 4 * index)
    struct.pack_into("<f", blob, offset + 4 * index, value * 1.5)
    patched.write_bytes(bytes(blob))
    rep = check_image(load_config(CFG), patched)
    assert not rep.stability[0].stable and "UNSTABLE for row(s) 3" in rep.summary()


def test_a_hex_file_of_the_calibration_area_is_checked_too(image, tmp_path):
    need_tool("arm-none-eabi-objcopy")
    hexfile = tmp_path / "cal.hex"
    srec = tmp_path / "cal.s19"
    subprocess.run(["arm-none-eabi-objcopy", "-O", "ihex", "-j", ".rodata", str(image), str(hexfile)], check=True)
    subprocess.run(["arm-none-eabi-objcopy", "-O", "srec", "-j", ".rodata", str(image), str(srec)], check=True)
    cfg = load_config(CFG)
    for f in (hexfile, srec):
        assert check_image(cfg, f, elf_for_address=image).ok
    _, addr = _table_offset(image)
    assert check_image(cfg, hexfile, table_address=addr).ok
    assert not check_image(cfg, hexfile, table_address=addr + 4).ok  # shifted by one value
    with pytest.raises(ImageError, match="does not hold the 900 table bytes"):
        check_image(cfg, hexfile, table_address=0x1000_0000)


def test_images_of_something_else_are_one_line_errors(image, tmp_path):
    cfg = load_config(CFG)
    stripped = tmp_path / "stripped.elf"
    subprocess.run(["arm-none-eabi-strip", "-o", str(stripped), str(image)], check=True)
    with pytest.raises(ImageError, match="no symbol table"):
        check_image(cfg, stripped)
    with pytest.raises(ImageError, match="not an ELF file"):
        check_image(cfg, CFG)
    other = load_config(ROOT / "configs/dq250_identified.toml")
    with pytest.raises(ImageError, match="no symbol|bytes, the design's table"):
        check_image(other, image)
