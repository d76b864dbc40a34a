"""Tests of codegen.emit.a2l (``codegen a2l``): the A2L of a Cortex-M4F link of examples/ecu_task, checked by others.

The writer reads the image with pyelftools. Everything it writes is checked here by other
implementations: pya2l (a Go parser) and a2ltool (Rust) parse and check the file; binutils
(``arm-none-eabi-nm -S``, ``readelf -h``) give the symbols' addresses and sizes and the byte order;
a probe compiled by the same arm-none-eabi-gcc, with the same target flags, from the generated headers
gives ``offsetof`` and ``sizeof`` of every object the A2L names. The probe's values are compile-time
constants the compiler stores in a section of its own object, which binutils' objcopy extracts: they are
the target ABI's layout (the instance struct mixes bool, uint16, uint32 and reals, so host offsets
would be an assumption) and no emulator is needed to print them.
"""

from __future__ import annotations

import re
import struct
import subprocess
from pathlib import Path

import pytest

from codegen.emit.build import build
from codegen.cli import main
from codegen.base.config import load_config
from tools import need_tool

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "ecu_task"
CFG = ROOT / "configs" / "dq250.toml"
M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
# A2L name of a variable -> its C type (the probe's offsetof base)
BASES = {"clutch_gpc_tables": "clutch_gpc_tables_t", "task": "ecu_task_t"}
A2L_BYTES = {"FLOAT32_IEEE": 4, "FLOAT64_IEEE": 8, "UBYTE": 1, "UWORD": 2, "ULONG": 4}

# (config, numeric_type): the default design in both real types, and the buffered one
# (one row, a receive ring instead of the delay window).
VARIANTS = {
    "gs-f32": ("dq250.toml", "float32"),
    "gs-f64": ("dq250.toml", "float64"),
    "buf-f32": ("dq250_identified.toml", "float32"),
}


def _config(tmp: Path, name: str, numeric_type: str, prefix: str = "clutch_gpc") -> Path:
    text = (ROOT / "configs" / name).read_text()
    text = re.sub(r'^numeric_type = "\w+"', f'numeric_type = "{numeric_type}"', text, flags=re.M)
    text = re.sub(r'^prefix = "\w+"', f'prefix = "{prefix}"', text, flags=re.M)
    path = tmp / f"{Path(name).stem}_{numeric_type}_{prefix}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def firmware(request, tmp_path_factory):
    """(config, generated C folder, ELF): the C of the config rendered afresh and linked for the Cortex-M4F."""
    need_tool("arm-none-eabi-gcc")
    need_tool("make")
    tmp = tmp_path_factory.mktemp(request.param)
    cfg_path = _config(tmp, *VARIANTS[request.param])
    gen = tmp / "gen"
    build(load_config(cfg_path), gen, analyse=False)
    out = tmp / "build"
    subprocess.run(["make", "-s", "-C", str(EXAMPLE), f"BUILD={out}", f"GEN={gen}", "m4f"], check=True,
                   capture_output=True, timeout=120)
    return cfg_path, gen, out / "ecu_task_m4f.elf"


@pytest.fixture(scope="module")
def written(firmware, tmp_path_factory):
    """The A2L written with --elf, and the one without, and the CLI's output of each."""
    cfg, _, elf = firmware
    tmp = tmp_path_factory.mktemp("a2l")
    out = {}
    for key, extra in (("elf", ["--elf", str(elf)]), ("placeholder", [])):
        path = tmp / f"{key}.a2l"
        assert main(["a2l", "--config", str(cfg), *extra, "--out", str(path)]) == 0
        out[key] = path
    return out


def _parse(path: Path) -> dict:
    """The A2L as pya2l reads it: characteristics, measurements, record layouts, byte order, sizes."""
    from pya2l.helpers.characteristic import characteristic_factory
    from pya2l.helpers.module import Module
    from pya2l.parser import A2lParser

    with A2lParser() as parser:
        tree = parser.tree_from_a2l(path.read_bytes(), enforce_version_check=True)
        warnings = list(parser.warnings)
    module = tree.PROJECT.MODULE[0]
    mod = Module(module)
    chars = {c.Name.Value: {"type": c.Type, "address": c.Address.Value, "symbol": c.SYMBOL_LINK.SymbolName.Value,
                            "layout": c.Deposit.Value,
                            "bytes": characteristic_factory(mod, c.Name.Value).protocol_data_size,
                            "axis_points": [a.FIX_AXIS_PAR_DIST.Numberapo.Value for a in c.AXIS_DESCR]}
             for c in module.CHARACTERISTIC}
    meas = {m.Name.Value: {"datatype": m.DataType.Value, "address": m.ECU_ADDRESS.Address.Value,
                           "symbol": m.SYMBOL_LINK.SymbolName.Value,
                           "bit_mask": None if m.BIT_MASK.is_none else m.BIT_MASK.Mask.Value}
            for m in module.MEASUREMENT}
    layouts = {r.Name.Value: r.FNC_VALUES.DataType.Value for r in module.RECORD_LAYOUT}
    return {"warnings": warnings, "characteristics": chars, "measurements": meas, "layouts": layouts,
            "byte_order": module.MOD_COMMON.BYTE_ORDER.ByteOrder}


@pytest.fixture(scope="module")
def parsed(written):
    return _parse(written["elf"])


def _nm(elf: Path) -> dict[str, tuple[int, int]]:
    """Object symbols with their address and size, from binutils."""
    text = subprocess.run(["arm-none-eabi-nm", "-S", str(elf)], check=True, capture_output=True, text=True).stdout
    out = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "bBdDrR":
            out[parts[3]] = (int(parts[0], 16), int(parts[1], 16))
    return out


def _designator(symbol: str) -> tuple[str, str]:
    """``task.gpc.yh[0]`` -> (``ecu_task_t``, ``gpc.yh[0]``)."""
    base, _, rest = symbol.partition(".")
    return BASES[base], rest


def _probe(gen: Path, tmp: Path, symbols: list[str], macros: list[str]) -> dict:
    """offsetof/sizeof of every symbol and the macros' values, as the target compiler lays them out."""
    lines = ["#include <stddef.h>", "#include <stdint.h>", '#include "ecu_task.h"', '#include "clutch_gpc_tables.h"',
             '__attribute__((used, section(".a2l_probe"))) const uint32_t a2l_probe[] = {']
    for s in symbols:
        t, d = _designator(s)
        lines.append(f"    (uint32_t)offsetof({t}, {d}), (uint32_t)sizeof((({t} *)0)->{d}),")
    lines.append("    (uint32_t)sizeof(clutch_gpc_real_t), (uint32_t)sizeof(ecu_task_t), "
                 "(uint32_t)sizeof(clutch_gpc_tables_t),")
    lines += [f"    (uint32_t)({m})," for m in macros]
    lines.append("};")
    src = tmp / "probe.c"
    src.write_text("\n".join(lines) + "\n")
    obj, blob = tmp / "probe.o", tmp / "probe.bin"
    subprocess.run(["arm-none-eabi-gcc", *M4F, "-std=c99", "-O0", "-c", f"-I{gen}", f"-I{EXAMPLE}", str(src), "-o",
                    str(obj)], check=True, capture_output=True)
    subprocess.run(["arm-none-eabi-objcopy", "-O", "binary", "--only-section=.a2l_probe", str(obj), str(blob)],
                   check=True, capture_output=True)
    data = blob.read_bytes()
    values = struct.unpack(f"<{len(data) // 4}I", data)
    n = len(symbols)
    return {"members": {s: (values[2 * i], values[2 * i + 1]) for i, s in enumerate(symbols)},
            "real": values[2 * n], "task": values[2 * n + 1], "tables": values[2 * n + 2],
            "macros": dict(zip(macros, values[2 * n + 3:]))}


def _status_macros(gen: Path) -> dict[str, int]:
    header = (gen / "clutch_gpc.h").read_text()
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^#define CLUTCH_GPC_STATUS_(\w+) (\d+)u$", header, re.M)}


@pytest.fixture(scope="module")
def probe(firmware, parsed, tmp_path_factory):
    _, gen, _ = firmware
    symbols = sorted({v["symbol"] for v in parsed["characteristics"].values()} |
                     {v["symbol"] for v in parsed["measurements"].values()})
    macros = [f"CLUTCH_GPC_STATUS_{b}" for b in sorted(_status_macros(gen))]
    return _probe(gen, tmp_path_factory.mktemp("probe"), symbols, macros)


def _a2ltool(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([need_tool("a2ltool"), *args], capture_output=True, text=True, timeout=120)


# --- parsed by others -----------------------------------------------------------

def test_pya2l_and_a2ltool_read_the_file_without_a_complaint(written, parsed):
    assert parsed["warnings"] == []  # pya2l, with the version check of ASAP2 1.71 enforced
    for path in written.values():
        proc = _a2ltool(str(path), "--check", "--strict")
        assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr
    assert written["elf"].read_text().startswith("/* elf.a2l: generated by codegen ")
    assert "\nASAP2_VERSION 1 71\n" in written["elf"].read_text()


def test_a2ltool_strict_update_from_the_image_changes_no_address_or_type(firmware, written, parsed, tmp_path):
    # STRICT: an object whose type, size or dimension differs from the DWARF is an error
    # (a2ltool's own reader of the image, Rust gimli, not pyelftools).
    _, _, elf = firmware
    for mode in ("ADDRESSES", "FULL"):
        out = tmp_path / f"{mode}.a2l"
        proc = _a2ltool(str(written["elf"]), "--elffile", str(elf), "--update", mode, "--update-mode", "STRICT",
                        "--check", "--strict", "--output", str(out))
        assert proc.returncode == 0, proc.stdout + proc.stderr
        again = _parse(out)
        assert {k: v["address"] for k, v in again["characteristics"].items()} == \
            {k: v["address"] for k, v in parsed["characteristics"].items()}
        assert {k: (v["address"], v["datatype"], v["bit_mask"]) for k, v in again["measurements"].items()} == \
            {k: (v["address"], v["datatype"], v["bit_mask"]) for k, v in parsed["measurements"].items()}


# --- addresses and sizes against binutils and the compiled probe ------------------

def _mismatches(parsed: dict, elf: Path, probe: dict) -> list[str]:
    """Every object whose address or size is not the symbol's (nm) plus the probe's offsetof / sizeof."""
    symbols = _nm(elf)
    table_addr, _ = symbols["clutch_gpc_tables"]
    (task,) = [name for name in symbols if re.fullmatch(r"task(\.\d+)?", name)]  # a function-local static
    task_addr, _ = symbols[task]
    bad = []
    for name, c in parsed["characteristics"].items():
        offset, size = probe["members"][c["symbol"]]
        if c["type"] == "CURVE" and (c["symbol"].endswith("].r") or re.search(r"\.r\[\d+\]$", c["symbol"])):
            # R of a row is split at its last nonzero R: the curve of the terms the step multiplies, then the
            # read-only padding from the element after it; each lies within the array (and the test below
            # checks that together they cover every byte of the table once).
            head, _, _ = c["symbol"].rpartition(".r")
            arr_offset, arr_size = probe["members"][head + ".r"]
            size = c["axis_points"][0] * probe["real"]
            if offset + size > arr_offset + arr_size:
                bad.append(name)
        axis_ok = c["type"] != "CURVE" or c["axis_points"] == [size // probe["real"]]
        # pya2l's size: the record layout's values times the axis points
        if not (name == c["symbol"] and c["address"] == table_addr + offset and c["bytes"] == size and axis_ok):
            bad.append(name)
    for name, m in parsed["measurements"].items():
        offset, size = probe["members"][m["symbol"]]
        if m["bit_mask"] is None:
            ok = m["symbol"] == name
        else:
            bit = name.rsplit(".", 1)[1]
            ok = m["symbol"] + "." + bit == name and m["bit_mask"] == probe["macros"][f"CLUTCH_GPC_STATUS_{bit}"]
        if not (ok and m["address"] == task_addr + offset and A2L_BYTES[m["datatype"]] == size):
            bad.append(name)
    return bad


def test_every_address_and_size_is_the_symbols_plus_its_offsetof_and_sizeof(firmware, parsed, probe):
    _, gen, elf = firmware
    assert _mismatches(parsed, elf, probe) == []
    symbols = _nm(elf)
    table_addr, table_size = symbols["clutch_gpc_tables"]
    assert table_size == probe["tables"]
    assert [size for name, (_, size) in symbols.items() if re.fullmatch(r"task(\.\d+)?", name)] == [probe["task"]]
    # Every byte of the table is described exactly once, in memory order.
    chars = parsed["characteristics"]
    spans = sorted((c["address"], c["bytes"]) for c in chars.values())
    ends = [table_addr] + [a + n for a, n in spans]
    assert [a for a, _ in spans] == ends[:-1] and ends[-1] == table_addr + table_size
    n_rows = sum(1 for n in chars if n.endswith(".t"))
    padded = [n for n in chars if re.search(r"\.r\[\d+\]$", n)]
    assert len(chars) == 4 + 3 * n_rows + len(padded)
    # Each status word has one measurement per bit the header defines.
    bits = _status_macros(gen)
    for word in ("task.gpc.status", "task.last.status"):
        assert {n.rsplit(".", 1)[1] for n, m in parsed["measurements"].items()
                if m["bit_mask"] is not None and m["symbol"] == word} == set(bits)


def test_the_address_check_fails_on_a_wrong_address_a_size_or_a_bit(firmware, parsed, probe):
    _, _, elf = firmware
    wrong = {"characteristics": {k: dict(v) for k, v in parsed["characteristics"].items()},
             "measurements": {k: dict(v) for k, v in parsed["measurements"].items()}}
    wrong["characteristics"]["clutch_gpc_tables.rows[0].s"]["address"] += probe["real"]
    wrong["characteristics"]["clutch_gpc_tables.y0"]["bytes"] *= 2
    wrong["measurements"]["task.gpc.duh[1]"]["address"] -= 1
    wrong["measurements"]["task.last.status.SATURATED"]["bit_mask"] = 2
    assert sorted(_mismatches(wrong, elf, probe)) == ["clutch_gpc_tables.rows[0].s", "clutch_gpc_tables.y0",
                                                        "task.gpc.duh[1]", "task.last.status.SATURATED"]


def test_every_field_of_the_instance_and_outputs_is_measured(firmware, parsed, tmp_path):
    # a2ltool lists the members of task.gpc and task.last from the image's DWARF on its own.
    _, _, elf = firmware
    out = tmp_path / "members.a2l"
    proc = _a2ltool("--create", "--elffile", str(elf), "--measurement-regex", r"task\.(gpc|last)\..*",
                    "--output", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    theirs = set(re.findall(r"/begin MEASUREMENT (\S+)", out.read_text()))
    ours = {re.sub(r"\[\d+\]$", "", m["symbol"]) for m in parsed["measurements"].values()}
    assert ours == theirs and "task.gpc.yh" in ours and "task.gpc.duh" in ours and "task.last.u" in ours


def test_record_layouts_and_byte_order_are_the_c_types_and_the_images(firmware, parsed, probe):
    _, _, elf = firmware
    real = {4: "FLOAT32_IEEE", 8: "FLOAT64_IEEE"}[probe["real"]]
    assert set(parsed["layouts"].values()) == {real}
    assert {c["layout"] for c in parsed["characteristics"].values()} == set(parsed["layouts"])
    header = subprocess.run(["arm-none-eabi-readelf", "-h", str(elf)], check=True, capture_output=True,
                            text=True).stdout
    assert "little endian" in header and parsed["byte_order"] == "MSB_LAST"
    floats = {m["datatype"] for n, m in parsed["measurements"].items() if ".yh[" in n or n.endswith(".u")}
    assert floats == {real}


# --- without an ELF ---------------------------------------------------------------

def test_without_an_elf_every_address_is_a_placeholder_and_the_file_says_how_to_fill_them(
        firmware, written, parsed, tmp_path, capsys):
    cfg, _, elf = firmware
    placeholder = _parse(written["placeholder"])
    assert placeholder["warnings"] == []
    assert {c["address"] for c in placeholder["characteristics"].values()} == {0}
    assert {m["address"] for m in placeholder["measurements"].values()} == {0}
    text = written["placeholder"].read_text()
    assert "ADDRESSES ARE PLACEHOLDERS" in text and "(placeholder addresses)" in text
    assert "a2ltool placeholder.a2l --elffile FIRMWARE.elf --update ADDRESSES --update-mode STRICT" in text
    assert "ADDRESSES ARE PLACEHOLDERS" not in written["elf"].read_text()
    # The CLI says so too.
    assert main(["a2l", "--config", str(cfg), "--out", str(tmp_path / "p.a2l")]) == 0
    cap = capsys.readouterr()
    assert "placeholder addresses (0)" in cap.out and "a2ltool p.a2l --elffile FIRMWARE.elf" in cap.err
    # The documented update step gives exactly the addresses --elf writes.
    updated = tmp_path / "updated.a2l"
    proc = _a2ltool(str(written["placeholder"]), "--elffile", str(elf), "--update", "ADDRESSES", "--update-mode",
                    "STRICT", "--check", "--strict", "--output", str(updated))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got = _parse(updated)
    assert {k: v["address"] for k, v in got["characteristics"].items()} == \
        {k: v["address"] for k, v in parsed["characteristics"].items()}
    assert {k: v["address"] for k, v in got["measurements"].items()} == \
        {k: v["address"] for k, v in parsed["measurements"].items()}


# --- determinism and errors ----------------------------------------------------------

def test_the_same_input_gives_the_same_bytes(firmware, written, tmp_path):
    cfg, _, elf = firmware
    again = tmp_path / "elf.a2l"
    assert main(["a2l", "--config", str(cfg), "--elf", str(elf), "--out", str(again)]) == 0
    assert again.read_bytes() == written["elf"].read_bytes()
    named = tmp_path / "named" / "elf.a2l"
    named.parent.mkdir()
    assert main(["a2l", "--config", str(cfg), "--elf", str(elf), "--instance", "task.gpc", "--outputs", "task.last",
                 "--out", str(named)]) == 0
    assert named.read_bytes() == written["elf"].read_bytes()
    placeholder = tmp_path / "placeholder.a2l"
    assert main(["a2l", "--config", str(cfg), "--out", str(placeholder)]) == 0
    assert placeholder.read_bytes() == written["placeholder"].read_bytes()
    assert not re.search(r"\b20\d\d-\d\d-\d\d\b", placeholder.read_text())


def _bad_elves(firmware, tmp: Path) -> dict[str, tuple[list[str], str]]:
    cfg, _, elf = firmware
    text = tmp / "notes.elf"
    text.write_text("not an image\n")
    stripped = tmp / "stripped.elf"
    subprocess.run(["arm-none-eabi-objcopy", "--strip-debug", str(elf), str(stripped)], check=True)
    other = _config(tmp, "dq250.toml", "float32", prefix="other_gpc")
    return {
        "not an ELF": (["--config", str(cfg), "--elf", str(text)], "not an ELF file"),
        "missing": (["--config", str(cfg), "--elf", str(tmp / "absent.elf")], "cannot read"),
        "missing symbol": (["--config", str(other), "--elf", str(elf)], "no global object other_gpc_tables"),
        "no DWARF": (["--config", str(cfg), "--elf", str(stripped)], "no DWARF"),
        "other design": (["--config", str(_config(tmp, "dq250.toml", "float64")), "--elf", str(elf)],
                         "clutch_gpc_tables is 900 bytes, the design's table 1800"),
        "no such instance": (["--config", str(cfg), "--elf", str(elf), "--instance", "task.nothing"],
                             "no member nothing"),
        "not an instance": (["--config", str(cfg), "--elf", str(elf), "--instance", "task.last"],
                            "is not a clutch_gpc_instance_t"),
    }


def test_a_bad_elf_is_one_line_exit_2_and_writes_nothing(firmware, tmp_path, capsys):
    if not firmware[0].name.startswith("dq250_float32_"):
        pytest.skip("once, on the default design")
    capsys.readouterr()
    kept = tmp_path / "kept.a2l"
    kept.write_text("my file\n")
    for case, (args, reason) in _bad_elves(firmware, tmp_path).items():
        for out in (tmp_path / f"{case}.a2l", kept):
            assert main(["a2l", *args, "--out", str(out)]) == 2, case
            err = capsys.readouterr().err
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("codegen: error: ") and reason in lines[0], (case, err)
        assert not (tmp_path / f"{case}.a2l").exists()
        assert kept.read_text() == "my file\n"
    assert not list(tmp_path.glob(".*.tmp"))


def test_outputs_can_be_left_out(firmware, tmp_path):
    if not firmware[0].name.startswith("dq250_float32_"):
        pytest.skip("once, on the default design")
    cfg, _, elf = firmware
    out = tmp_path / "no_outputs.a2l"
    assert main(["a2l", "--config", str(cfg), "--elf", str(elf), "--outputs", "", "--out", str(out)]) == 0
    got = _parse(out)
    assert got["warnings"] == [] and not any(n.startswith("task.last") for n in got["measurements"])
    assert any(n.startswith("task.gpc.") for n in got["measurements"])
    proc = _a2ltool(str(out), "--check", "--strict")
    assert proc.returncode == 0, proc.stdout + proc.stderr
