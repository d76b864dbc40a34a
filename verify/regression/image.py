"""The gain table in a linked or flashed image, compared bit for bit with the config's design.

An ECU team flashes an image, or a calibrator edits values with INCA/CANape
and writes the calibration area back as Intel HEX or S-record. This module
reads the ``const`` table symbol's bytes from an ELF (pyelftools: symbol
value and size, the section that holds it, the file's byte order), or the
same address range from a HEX/S-record file (bincopy reads both formats),
and names every coefficient that differs from the design: its place in the
C struct, the design value, the image value and the distance in ulps. When
the image differs, each changed row's closed loop is solved with the
image's coefficients, to say whether the edited table is still stable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codegen.base.config import Config
from codegen.base.errors import CodegenError

__all__ = ["ImageError", "CoefficientDiff", "RowStability", "ImageReport", "table_layout", "check_image",
           "image_markdown"]

_HEX_SUFFIXES = {".hex", ".ihex", ".ihx", ".s19", ".s28", ".s37", ".srec", ".mot", ".sx"}
_REAL = {"float32": (np.float32, np.uint32, 4), "float64": (np.float64, np.uint64, 8)}


class ImageError(CodegenError):
    """The image cannot be read, or holds no table of this design."""


@dataclass(frozen=True)
class CoefficientDiff:
    """One value of the image that differs from the design."""

    name: str            # its place in the C struct, e.g. "rows[3].s[1]" (d = 3)
    design: float
    image: float
    ulps: int | None     # None when either is NaN
    read: bool = True    # False: padding after the row's last nonzero R, which the step does not read


@dataclass(frozen=True)
class RowStability:
    """Closed loop of one changed row with the image's coefficients, on the design model."""

    row: int
    d: int
    spectral_radius: float

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0


@dataclass
class ImageReport:
    """What the image holds against what the design expects."""

    source: str
    symbol: str
    address: int
    size: int
    byte_order: str
    numeric_type: str
    values: int
    diffs: list[CoefficientDiff] = field(default_factory=list)
    stability: list[RowStability] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.diffs

    def summary(self) -> str:
        head = (f"image {self.source}: {self.symbol} at 0x{self.address:08x}, {self.size} bytes, "
                f"{self.byte_order}-endian {self.numeric_type}")
        if self.ok:
            return f"{head}: all {self.values} values bit-identical to the design"
        unstable = [s for s in self.stability if not s.stable]
        verdict = (f"closed loop UNSTABLE for row(s) {', '.join(str(s.row) for s in unstable)}" if unstable
                   else f"the {len(self.stability)} changed row(s) stay stable")
        unread = sum(1 for d in self.diffs if not d.read)
        if unread:
            verdict += (f"; {unread} of them in the padding after a row's last nonzero R, which the step does not "
                        "read (no effect: regenerate the C from a design that has those terms)")
        return f"{head}: {len(self.diffs)} of {self.values} values differ; {verdict}"


def table_layout(ctx: dict) -> tuple[list[str], list[float]]:
    """The names and design values of the table struct in memory order (the render context's rounding).

    The struct holds reals only (u_min, u_max, u0, y0, then per row t, s[], r[]),
    so it has no padding on any target.
    """
    names = ["u_min", "u_max", "u0", "y0"]
    values = [ctx["u_min"], ctx["u_max"], ctx["u0"], ctx["y0"]]
    for i, row in enumerate(ctx["rows"]):
        s = [v for line in row["s_lines"] for v in line]
        r = [v for line in row["r_lines"] for v in line]
        names += [f"rows[{i}].t"] + [f"rows[{i}].s[{j}]" for j in range(len(s))] \
            + [f"rows[{i}].r[{j}]" for j in range(len(r))]
        values += [row["t"], *s, *r]
    return names, values


def check_image(cfg: Config, image: str | Path, *, table_address: int | None = None,
                elf_for_address: str | Path | None = None) -> ImageReport:
    """Compare the gain table in ``image`` (ELF, Intel HEX or S-record) with ``cfg``'s design.

    Parameters
    ----------
    cfg : Config
        The design: ``codegen.method``, ``prefix`` and ``numeric_type`` name the table.
    image : path
        A linked ELF, or a HEX/S-record file (by suffix: .hex, .s19, .srec, .mot, ...).
    table_address : int, optional
        Where the table starts in a HEX/S-record file; default: the ELF's symbol when
        ``elf_for_address`` is given, else the file's lowest address (a calibration area).

    Raises
    ------
    ImageError
        One line: unreadable file, no such symbol, a size other than the design's
        table, or an address range the file does not hold.
    """
    from codegen.emit.build import variant_context

    ctx = variant_context(cfg, analyse=False)
    names, design_values = table_layout(ctx)
    if ctx["fixed"]:  # counts: compared as the word's bits; a difference is reported in counts
        size = ctx["real_bytes"]
        real, bits_t = (np.int16, np.uint16) if size == 2 else (np.int32, np.uint32)
    else:
        real, bits_t, size = _REAL[ctx["numeric_type"]]
    scale = _physical_scale(ctx, names)
    symbol = ctx["names"]["tables"]
    n_bytes = len(design_values) * size
    path = Path(image)
    if path.suffix.lower() in _HEX_SUFFIXES:
        if table_address is None and elf_for_address is not None:
            table_address, _, _, _ = _elf_table(Path(elf_for_address), symbol, n_bytes)
        address, blob, little = _hex_table(path, table_address, n_bytes)
    else:
        address, blob, little, _ = _elf_table(path, symbol, n_bytes)
    dtype = np.dtype(real).newbyteorder("<" if little else ">")
    got = np.frombuffer(blob, dtype=dtype).astype(real)
    want = np.asarray(design_values, dtype=np.int64 if ctx["fixed"] else np.float64).astype(real)
    got_bits = got.view(bits_t)
    want_bits = want.view(bits_t)
    rep = ImageReport(source=str(path), symbol=symbol, address=address, size=n_bytes,
                      byte_order="little" if little else "big", numeric_type=ctx["numeric_type"],
                      values=len(design_values))
    unread = _padding(ctx)
    for i in np.flatnonzero(got_bits != want_bits):
        if ctx["fixed"]:  # physical values; the distance in counts (one count is one lsb)
            rep.diffs.append(CoefficientDiff(_named(names[i], ctx), float(want[i]) * scale[i],
                                             float(got[i]) * scale[i], abs(int(got[i]) - int(want[i])),
                                             read=int(i) not in unread))
        else:
            rep.diffs.append(CoefficientDiff(_named(names[i], ctx), float(want[i]), float(got[i]),
                                             _ulps(int(want_bits[i]), int(got_bits[i]), size, want[i], got[i]),
                                             read=int(i) not in unread))
    if rep.diffs:
        # The loop the image runs: the C multiplies a row's R only up to the design's last nonzero one.
        effective = got.astype(np.float64) * scale
        effective[sorted(unread)] = 0.0
        rep.stability = _changed_rows(cfg, ctx, effective, {int(i) for i in np.flatnonzero(got_bits != want_bits)})
    return rep


def _padding(ctx: dict) -> set[int]:
    """Indices (in :func:`table_layout` order) of the R slots after each row's last nonzero R: not read by the step."""
    n_y, n_du = ctx["n_y"], ctx["n_du"]
    per_row = 1 + n_y + n_du
    out = set()
    for i, n in enumerate(ctx["r_terms"]):
        start = 4 + i * per_row + 1 + n_y
        out.update(range(start + n, start + n_du))
    return out


def _physical_scale(ctx: dict, names: list[str]) -> np.ndarray:
    """Per table value, the physical value of one stored unit: 1 for floats, 2^-FRAC of its family in fixed point."""
    if not ctx["fixed"]:
        return np.ones(len(names))
    f = ctx["fixed_frac"]
    family = {"u_min": f["u"], "u_max": f["u"], "u0": f["u"], "y0": f["y"], "t": f["s"], "s": f["s"], "r": f["r"]}
    out = []
    for n in names:
        key = n.rsplit(".", 1)[-1].split("[")[0]
        out.append(math.ldexp(1.0, -family[key]))
    return np.asarray(out)


def _named(name: str, ctx: dict) -> str:
    if name.startswith("rows["):
        i = int(name[5:name.index("]")])
        return f"{name} (d = {ctx['rows'][i]['d']})"
    return name


def _ulps(a: int, b: int, size: int, x, y) -> int | None:
    if math.isnan(float(x)) or math.isnan(float(y)):
        return None
    sign = 1 << (8 * size - 1)

    def ordered(v: int) -> int:  # IEEE bits to a monotonic integer line (-0 and +0 adjacent at 0)
        return v if v < sign else sign - v

    return abs(ordered(a) - ordered(b))


def _changed_rows(cfg: Config, ctx: dict, got: np.ndarray, changed: set[int]) -> list[RowStability]:
    from codegen.design.methods import design_method
    from codegen.design.gpc import characteristic_polynomial

    md = design_method(cfg, cfg.codegen.method, check=False, analyse=False)
    n_y, n_du = ctx["n_y"], ctx["n_du"]
    per_row = 1 + n_y + n_du
    out = []
    for i, row in enumerate(ctx["rows"]):
        start = 4 + i * per_row
        if not any(start <= j < start + per_row for j in changed):
            continue
        coef = got[start:start + per_row].astype(np.float64)
        S, R = coef[1:1 + n_y], np.concatenate([[1.0], coef[1 + n_y:]])
        if not (np.all(np.isfinite(S)) and np.all(np.isfinite(R))):
            out.append(RowStability(i, row["d"], math.inf))
            continue
        P = characteristic_polynomial(cfg.model.A, md.B, row["d"], R, S)
        P = np.trim_zeros(P, "b")
        rho = float(np.max(np.abs(np.roots(P)))) if P.size > 1 else 0.0
        out.append(RowStability(i, int(row["d"]), rho))
    return out


def _elf_table(path: Path, symbol: str, n_bytes: int) -> tuple[int, bytes, bool, str]:
    from elftools.common.exceptions import ELFError
    from elftools.elf.constants import SH_FLAGS
    from elftools.elf.elffile import ELFFile

    try:
        with open(path, "rb") as fh:
            elf = ELFFile(fh)
            symtab = elf.get_section_by_name(".symtab")
            if symtab is None:
                raise ImageError(f"{path}: no symbol table (a stripped image); give the HEX of the calibration area")
            syms = symtab.get_symbol_by_name(symbol)
            if not syms:
                raise ImageError(f"{path}: no symbol {symbol} (an image of another controller or prefix?)")
            sym = syms[0]
            addr, size = int(sym["st_value"]), int(sym["st_size"])
            if size != n_bytes:
                raise ImageError(f"{path}: {symbol} is {size} bytes, the design's table {n_bytes} "
                                 f"(an image of another design)")
            for sec in elf.iter_sections():
                start = int(sec["sh_addr"])
                if (sec["sh_flags"] & SH_FLAGS.SHF_ALLOC and sec["sh_type"] != "SHT_NOBITS"
                        and start <= addr and addr + size <= start + int(sec["sh_size"])):
                    data = sec.data()[addr - start:addr - start + size]
                    return addr, bytes(data), elf.little_endian, sec.name
            raise ImageError(f"{path}: {symbol} at 0x{addr:08x} lies in no loaded section with contents")
    except OSError as exc:
        raise ImageError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except ELFError as exc:
        raise ImageError(f"{path}: not an ELF file ({' '.join(str(exc).split())})") from None


def _hex_table(path: Path, address: int | None, n_bytes: int) -> tuple[int, bytes, bool]:
    import bincopy

    bf = bincopy.BinFile()
    try:
        bf.add_file(str(path))
    except OSError as exc:
        raise ImageError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except Exception as exc:  # noqa: BLE001 - bincopy raises its own errors on malformed records
        raise ImageError(f"{path}: not an Intel HEX or S-record file ({' '.join(str(exc).split())})") from None
    if bf.minimum_address is None:
        raise ImageError(f"{path}: holds no data")
    start = bf.minimum_address if address is None else address
    covered = any(seg.minimum_address <= start and start + n_bytes <= seg.maximum_address for seg in bf.segments)
    if not covered:
        raise ImageError(f"{path}: does not hold the {n_bytes} table bytes at 0x{start:08x}")
    # Cortex-M images are little-endian; a HEX file carries no byte order.
    return start, bytes(bf.as_binary(minimum_address=start, maximum_address=start + n_bytes)), True


def image_markdown(rep: ImageReport) -> str:
    """The image check as a Markdown section."""
    lines = ["## Image check", "", rep.summary(), ""]
    if rep.diffs:
        unit = "counts" if rep.numeric_type == "fixed" else "ulps"
        lines += [f"| value | design | image | {unit} |", "| --- | --- | --- | --- |"]
        for d in rep.diffs:
            name = d.name if d.read else f"{d.name}, padding: not read by the step"
            lines.append(f"| {name} | {d.design!r} ({float(d.design).hex()}) | {d.image!r} "
                         f"({float(d.image).hex()}) | {d.ulps if d.ulps is not None else 'NaN'} |")
        lines += ["", "| row | d | spectral radius | stable |", "| --- | --- | --- | --- |"]
        for s in rep.stability:
            lines.append(f"| {s.row} | {s.d} | {s.spectral_radius:.6g} | {'yes' if s.stable else 'NO'} |")
        lines.append("")
    return "\n".join(lines)
