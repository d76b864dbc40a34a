"""``codegen a2l``: the ASAP2 1.7 (A2L) description of the generated controller for INCA/CANape.

What the file describes, and with which ASAP2 constructs
--------------------------------------------------------
The gain table ``<prefix>_tables`` (a ``const`` struct of reals: ``u_min``,
``u_max``, ``u0``, ``y0``, then ``rows[N_DELAYS]`` of ``{t, s[N_Y], r[N_DU]}``)
is described as CHARACTERISTICs named by their C path, every byte once:

- ``u_min``, ``u_max``, ``u0``, ``y0``: VALUEs;
- per row (delay d = D_ROW0 + i): ``rows[i].t`` a VALUE (T, the setpoint
  coefficient), ``rows[i].s`` a CURVE of S[j] over the lag j = 0..N_Y-1 of
  y(k-j), ``rows[i].r`` a CURVE of R[j] over the lag j = 1..N_DU of du(k-j);
  both axes are FIX_AXIS (FIX_AXIS_PAR_DIST, nothing stored in memory), so the
  record layout is ``FNC_VALUES`` of the C's real type alone, contiguous, the
  exact layout of a C array.

A family over the delay (T as a curve over d, S as a map d x j) cannot be one
CURVE/MAP: in the C each row is ``t, s[], r[]`` contiguous, so one family's
values lie ``sizeof(row)`` apart, and an ASAP2 record layout has no element
stride (FNC_VALUES are one contiguous block, ROW_DIR/COLUMN_DIR only order
it; the ALTERNATE_* modes only interleave a curve with its own axis points).
A MAP over the whole ``rows[]`` block would be exact in memory but would put
T, S (V/m) and R (dimensionless) under one conversion. So the delay axis is
given by the rows themselves: one characteristic per row and family, and a
GROUP per family (``<prefix>.T``, ``.S``, ``.R``) listing the rows in order of
d, plus a GROUP per row (``<prefix>.d<d>``) with that design's T, S and R.
TYPEDEF_STRUCTURE/INSTANCE (ASAP2 1.7.1) could describe the struct as such,
but not every calibration tool loads it, and it gives no curve over d either.

Arrays are never described with MATRIX_DIM: pya2l 0.4 accepts only its
three-number 1.6 form (``MATRIX_DIM 13 1 1``), which a2ltool 3.4 in strict
update mode reports as a type change against the DWARF ``float[13]``.
Coefficient arrays are CURVEs (above), measured arrays one MEASUREMENT per
element (``task.gpc.yh[0]``, ...), each grouped per history.

The instance (``<prefix>_instance_t``: histories ``yh[]``, ``duh[]``, ``u_prev``,
the delay window or receive ring, ``row``, ``status``) and the outputs of the
last step (``<prefix>_out_t``: ``u``, ``delay``, ``row``, ``status``) are
MEASUREMENTs, their fields read from the rendered header (one source: the
header the firmware compiles), their units and ranges decided here. Each
status word is a MEASUREMENT with a COMPU_VTAB naming every combination of
the variant's STATUS_* bits ("SATURATED|DELAY_CLAMPED"), and each bit is a
MEASUREMENT of its own with a BIT_MASK (the header's macro value) and a
clear/set table, so a bit can be plotted alone.

Units (COMPU_METHODs, IDENTICAL: the ECU value is the physical value): y in
``model.y_unit`` (m), u in ``model.u_unit`` (V), T and S in u/y (V/m), R
dimensionless ("-"), delays, lags and tau in samples.

Calibration range (the characteristics' LowerLimit/UpperLimit): per family
(T, S, R over all rows; the voltages u_min, u_max, u0; the output y0) ±4
times the family's largest magnitude in the design, rounded up to two
significant digits; y0's magnitude is taken as at least the model's static
gain times the largest voltage limit (the output range the actuator can
reach), a family of zeros gets ±1. Measurements carry their value range (u
within [u_min, u_max], row 0..N_DELAYS-1, ...), y and its histories the type's
range (any finite input is accepted).

Addresses
---------
With ``elf``, from the linked image through pyelftools (already the image
check's reader: pure Python, raises instead of printing, so a bad file is a
one-line error):

- the table from the **symbol table**: ``<prefix>_tables`` is a global
  object; its value and size are the linker's, and the size must be the
  design's table size (an image of another design is refused);
- the instance and the outputs from **DWARF**: they are the application's
  variables, not the generator's, and in the example firmware the instance
  is ``task.gpc`` of a function-local ``static ecu_task_t task`` whose only
  symbol is a compiler-mangled local (``task.0``, ``task.2``). DWARF names it, gives its
  address (DW_OP_addr) and the member offsets the compiler chose (the
  instance mixes bool, uint16, uint32 and reals, so padding is the ABI's,
  not computed here). The objects are found by type (the one static object,
  or struct member of one, of type ``<prefix>_instance_t`` / ``_out_t``) or
  named with ``instance``/``outputs``. DWARF's members must match the
  header's (names, element sizes, counts), and the table's DWARF layout the
  row layout described, or the image is refused.

a2ltool could have been the reader, but it is the independent checker in the
tests (``--check``, and ``--update ADDRESSES --update-mode STRICT`` against
the same image), so the writer does not use it.

Without ``elf`` every address is 0 and the file says so; every object has a
SYMBOL_LINK to its C path, so the addresses are filled in later with
``a2ltool FILE.a2l --elffile FIRMWARE.elf --update ADDRESSES --update-mode
STRICT --output FIRMWARE.a2l`` (:data:`UPDATE_COMMAND`). The instance is then
assumed to be ``task.gpc`` and the outputs ``task.last`` (the example
firmware's) unless named. Byte order MSB_LAST (little-endian, Cortex-M);
with an ELF, its own.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field
from decimal import ROUND_CEILING, Decimal
from itertools import combinations
from pathlib import Path

import jinja2
import numpy as np

from codegen import __version__
from codegen.base.config import Config
from codegen.base.errors import CodegenError
from codegen.emit.a2l_numbers import numbers_of
from codegen.emit.context import NUMERIC_TYPES, TEMPLATE_DIR, CField

__all__ = ["A2lError", "A2lFile", "EXAMPLE_INSTANCE", "EXAMPLE_OUTPUTS", "UPDATE_COMMAND", "CALIBRATION_FACTOR",
           "a2l_file", "default_out"]

TEMPLATE = "gpc.a2l.j2"
# The example firmware's objects (examples/ecu_task): assumed without an ELF unless named.
EXAMPLE_INSTANCE = "task.gpc"
EXAMPLE_OUTPUTS = "task.last"
UPDATE_COMMAND = ("a2ltool {a2l} --elffile FIRMWARE.elf --update ADDRESSES --update-mode STRICT "
                  "--output FIRMWARE.a2l")
CALIBRATION_FACTOR = 4.0

# C type of a header field -> (A2L data type, bytes, DWARF base-type encoding)
_DW_ATE_BOOLEAN, _DW_ATE_FLOAT, _DW_ATE_UNSIGNED = 0x02, 0x04, 0x07
_INT_TYPES = {"uint16_t": ("UWORD", 2, _DW_ATE_UNSIGNED), "uint32_t": ("ULONG", 4, _DW_ATE_UNSIGNED),
              "bool": ("UBYTE", 1, _DW_ATE_BOOLEAN)}
_PATH = re.compile(r"[A-Za-z_]\w*((\.[A-Za-z_]\w*)|(\[\d+\]))*\Z")
_DW_OP_ADDR = 0x03
_DW_OP_PLUS_UCONST = 0x23


class A2lError(CodegenError):
    """The A2L cannot be written: an unreadable or unsuitable ELF, or an object that is not in it."""


@dataclass(frozen=True)
class A2lFile:
    """The rendered A2L and what it describes."""

    text: str
    characteristics: int
    measurements: int
    placeholder: bool                 # True: every address is 0 (no ELF)
    table_address: int
    instance: str                     # C path of the instance, e.g. "task.gpc"
    outputs: str | None               # C path of the outputs, or None when not described
    byte_order: str                   # "little" or "big"
    notes: tuple[str, ...] = ()       # one line each, for the CLI


def default_out(cfg: Config) -> Path:
    """``<prefix>.a2l`` in the current folder."""
    return Path(f"{cfg.codegen.prefix}.a2l")


# --- the ELF ------------------------------------------------------------------

@dataclass(frozen=True)
class _Type:
    """A DWARF type reduced to what the A2L needs."""

    kind: str                 # "base", "struct", "array", "other"
    size: int
    names: tuple[str, ...]    # typedef names on the way to it, outermost first
    encoding: int = 0
    members: tuple = ()       # struct: (name, offset, _Type)
    element: "_Type | None" = None
    count: int = 0            # array: element count (first dimension; further ones folded into element)


@dataclass(frozen=True)
class _Object:
    path: str
    address: int
    type: _Type


class _Elf:
    """Symbols and DWARF of a linked image (pyelftools)."""

    def __init__(self, path: Path):
        from elftools.common.exceptions import DWARFError, ELFError
        from elftools.elf.elffile import ELFFile

        self.path = path
        self._types: dict[int, _Type] = {}
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise A2lError(f"{path}: cannot read: {exc.strerror or exc}") from None
        self.sha256 = hashlib.sha256(data).hexdigest()
        try:
            import io

            elf = ELFFile(io.BytesIO(data))
            self.little = elf.little_endian
            self.machine = elf["e_machine"]
            symtab = elf.get_section_by_name(".symtab")
            self.symbols = {}
            if symtab is not None:
                for sym in symtab.iter_symbols():
                    if sym["st_info"]["type"] == "STT_OBJECT" and sym["st_info"]["bind"] == "STB_GLOBAL":
                        self.symbols[sym.name] = (int(sym["st_value"]), int(sym["st_size"]))
            self.variables = self._variables(elf) if elf.has_dwarf_info() else None
        except ELFError as exc:
            raise A2lError(f"{path}: not an ELF file ({' '.join(str(exc).split())})") from None
        except (DWARFError, KeyError, ValueError, IndexError, AttributeError) as exc:
            raise A2lError(f"{path}: unreadable DWARF debug information ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())})") from None

    # Variables with a static address: (name, address, type DIE).
    def _variables(self, elf) -> list[tuple[str, int, object]]:
        out = []
        for cu in elf.get_dwarf_info().iter_CUs():
            addr_size = cu["address_size"]
            for die in cu.iter_DIEs():
                if die.tag != "DW_TAG_variable" or "DW_AT_location" not in die.attributes:
                    continue
                loc = die.attributes["DW_AT_location"]
                if loc.form not in ("DW_FORM_exprloc", "DW_FORM_block1", "DW_FORM_block"):
                    continue
                expr = list(loc.value)
                if len(expr) != 1 + addr_size or expr[0] != _DW_OP_ADDR:
                    continue  # a register, a frame offset or an implicit value: no fixed address
                address = int.from_bytes(bytes(expr[1:]), "little" if self.little else "big")
                decl = die
                for ref in ("DW_AT_specification", "DW_AT_abstract_origin"):
                    if ref in die.attributes:
                        decl = die.get_DIE_from_attribute(ref)
                name = decl.attributes.get("DW_AT_name")
                if name is None or "DW_AT_type" not in decl.attributes:
                    continue
                out.append((name.value.decode("utf-8", "replace"), address,
                            decl.get_DIE_from_attribute("DW_AT_type")))
        return out

    def type_of(self, die, depth: int = 0) -> _Type:
        key = die.offset
        if key in self._types:
            return self._types[key]
        if depth > 32:
            raise A2lError(f"{self.path}: DWARF types nested too deeply")
        names = []
        while die.tag in ("DW_TAG_typedef", "DW_TAG_const_type", "DW_TAG_volatile_type", "DW_TAG_restrict_type",
                          "DW_TAG_atomic_type"):
            if die.tag == "DW_TAG_typedef":
                names.append(die.attributes["DW_AT_name"].value.decode("utf-8", "replace"))
            if "DW_AT_type" not in die.attributes:
                break
            die = die.get_DIE_from_attribute("DW_AT_type")
        size = int(die.attributes["DW_AT_byte_size"].value) if "DW_AT_byte_size" in die.attributes else 0
        if die.tag == "DW_TAG_base_type":
            t = _Type("base", size, tuple(names), encoding=int(die.attributes["DW_AT_encoding"].value))
        elif die.tag == "DW_TAG_structure_type":
            members = []
            for child in die.iter_children():
                if child.tag != "DW_TAG_member" or "DW_AT_name" not in child.attributes:
                    continue
                members.append((child.attributes["DW_AT_name"].value.decode("utf-8", "replace"),
                                _member_offset(child), self.type_of(child.get_DIE_from_attribute("DW_AT_type"),
                                                                    depth + 1)))
            t = _Type("struct", size, tuple(names), members=tuple(members))
        elif die.tag == "DW_TAG_array_type":
            dims = []
            for child in die.iter_children():
                if child.tag != "DW_TAG_subrange_type":
                    continue
                if "DW_AT_count" in child.attributes:
                    dims.append(int(child.attributes["DW_AT_count"].value))
                elif "DW_AT_upper_bound" in child.attributes:
                    low = int(child.attributes["DW_AT_lower_bound"].value) if "DW_AT_lower_bound" in \
                        child.attributes else 0
                    dims.append(int(child.attributes["DW_AT_upper_bound"].value) - low + 1)
                else:
                    dims.append(0)
            element = self.type_of(die.get_DIE_from_attribute("DW_AT_type"), depth + 1)
            for n in reversed(dims[1:]):  # float a[2][3]: an array of 2 arrays of 3
                element = _Type("array", element.size * n, (), element=element, count=n)
            n0 = dims[0] if dims else 0
            t = _Type("array", element.size * n0, tuple(names), element=element, count=n0)
        else:
            t = _Type("other", size, tuple(names))
        self._types[key] = t
        return t

    def objects(self) -> list[_Object]:
        from elftools.common.exceptions import DWARFError, ELFError

        try:
            return [_Object(name, addr, self.type_of(tdie)) for name, addr, tdie in self.variables]
        except (DWARFError, ELFError, KeyError, ValueError, IndexError, AttributeError) as exc:
            raise A2lError(f"{self.path}: unreadable DWARF debug information ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())})") from None


def _member_offset(die) -> int:
    if "DW_AT_data_member_location" not in die.attributes:
        return 0  # a union member, or the first member of a struct as some compilers write it
    value = die.attributes["DW_AT_data_member_location"].value
    if isinstance(value, int):
        return value
    expr = list(value)  # DWARF 2: a location expression DW_OP_plus_uconst ULEB128
    if not expr or expr[0] != _DW_OP_PLUS_UCONST:
        raise ValueError("member location is not a constant offset")
    out, shift = 0, 0
    for byte in expr[1:]:
        out |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            break
    return out


def _find_by_type(objs: list[_Object], type_name: str) -> list[_Object]:
    """Static objects, and struct members of them, whose type is the typedef ``type_name``."""
    found: dict[tuple[str, int], _Object] = {}

    def walk(path: str, address: int, t: _Type, depth: int) -> None:
        if type_name in t.names:
            found.setdefault((path, address), _Object(path, address, t))
            return
        if t.kind == "struct" and depth < 8:
            for name, offset, mt in t.members:
                walk(f"{path}.{name}", address + offset, mt, depth + 1)

    for o in objs:
        walk(o.path, o.address, o.type, 0)
    return sorted(found.values(), key=lambda o: (o.path, o.address))


def _resolve(elf: _Elf, objs: list[_Object], path: str, option: str) -> _Object:
    """The object at C path ``path`` (``task.gpc``, ``gpcs[1]``)."""
    head = re.match(r"[A-Za-z_]\w*", path).group(0)
    bases = {(o.address, o.type) for o in objs if o.path == head}
    if not bases:
        raise A2lError(f"{elf.path}: {option} {path}: no object {head} with a static address in the DWARF "
                       f"debug information")
    if len(bases) > 1:
        raise A2lError(f"{elf.path}: {option} {path}: {len(bases)} different static objects are named {head}")
    (address, t), = bases
    for m in re.finditer(r"\.([A-Za-z_]\w*)|\[(\d+)\]", path[len(head):]):
        if m.group(1) is not None:
            member = next((mm for mm in t.members if mm[0] == m.group(1)), None) if t.kind == "struct" else None
            if member is None:
                raise A2lError(f"{elf.path}: {option} {path}: no member {m.group(1)}")
            address, t = address + member[1], member[2]
        else:
            i = int(m.group(2))
            if t.kind != "array" or not i < t.count:
                raise A2lError(f"{elf.path}: {option} {path}: [{i}] is not an element")
            address, t = address + i * t.element.size, t.element
    return _Object(path, address, t)


def _locate(elf: _Elf, objs: list[_Object], path: str | None, type_name: str, option: str,
            required: bool) -> _Object | None:
    if path is not None:
        obj = _resolve(elf, objs, path, option)
        if type_name not in obj.type.names:
            raise A2lError(f"{elf.path}: {option} {path}: is not a {type_name}")
        return obj
    found = _find_by_type(objs, type_name)
    if len(found) > 1:
        raise A2lError(f"{elf.path}: {len(found)} static objects of type {type_name} "
                       f"({', '.join(o.path for o in found)}); name one with {option}")
    if not found:
        if required:
            raise A2lError(f"{elf.path}: no static object of type {type_name} (the controller instance must "
                           f"have a fixed address to be measured: a global or a static variable, or a member "
                           f"of one); or name it with {option}")
        return None
    return found[0]


def _check_struct(elf: _Elf, obj: _Object, fields: tuple[CField, ...], real_bytes: int,
                  real_encoding: int = _DW_ATE_FLOAT) -> dict[str, int]:
    """Member offsets of ``obj``, after checking its members are the header's fields."""
    t = obj.type
    where = f"{elf.path}: {obj.path} ({t.names[0] if t.names else 'struct'})"
    got = [m[0] for m in t.members]
    want = [f.name for f in fields]
    if t.kind != "struct" or got != want:
        raise A2lError(f"{where}: members {', '.join(got) or 'none'} differ from the generated header's "
                       f"{', '.join(want)} (an image built from other generated C?)")
    offsets = {}
    for f, (name, offset, mt) in zip(fields, t.members):
        elem = mt
        if f.count is not None:
            if mt.kind != "array" or mt.count != f.count:
                raise A2lError(f"{where}: {name} has {mt.count if mt.kind == 'array' else 1} elements, "
                               f"the header {f.count}")
            elem = mt.element
        size, encoding = (real_bytes, real_encoding) if f.ctype == "real" else _INT_TYPES[f.ctype][1:]
        if elem.kind != "base" or elem.size != size or elem.encoding != encoding:
            raise A2lError(f"{where}: {name} is not a {size}-byte {f.ctype}")
        offsets[name] = offset
    return offsets


def _check_table_layout(elf: _Elf, objs: list[_Object], symbol: str, address: int, ctx: dict) -> None:
    """The table's DWARF layout must be the one described: reals only, rows of t, s[N_Y], r[N_DU]."""
    mine = [o for o in objs if o.path == symbol and o.address == address]
    if not mine:
        raise A2lError(f"{elf.path}: {symbol} has no DWARF description (compile {ctx['files']['tables_c']} "
                       f"with -g)")
    t, s = mine[0].type, ctx["real_bytes"]
    n_y, n_du, n_rows = ctx["n_y"], ctx["n_du"], ctx["n_delays"]
    want = [("u_min", 0, None), ("u_max", s, None), ("u0", 2 * s, None), ("y0", 3 * s, None),
            ("rows", 4 * s, n_rows)]
    row_want = [("t", 0, None), ("s", s, n_y), ("r", (1 + n_y) * s, n_du)]

    def same(st: _Type, spec) -> bool:
        if st.kind != "struct" or len(st.members) != len(spec):
            return False
        for (name, off, mt), (wn, wo, wc) in zip(st.members, spec):
            if name != wn or off != wo or (wc is not None and (mt.kind != "array" or mt.count != wc)):
                return False
        return True

    rows = t.members[4][2] if t.kind == "struct" and len(t.members) == 5 else None
    ok = (same(t, want) and rows is not None and rows.element.size == (1 + n_y + n_du) * s
          and same(rows.element, row_want) and t.size == ctx["table_bytes"])
    if not ok:
        raise A2lError(f"{elf.path}: {symbol}: the DWARF layout is not {n_rows} rows of t, s[{n_y}], r[{n_du}] "
                       f"after u_min, u_max, u0, y0 in {s}-byte reals (an image of another design?)")


# --- numbers ------------------------------------------------------------------

def _num(x: float | int) -> str:
    """A number for the A2L: integers as they are, reals as the shortest text that reads back the same double."""
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    v = float(x)
    if not math.isfinite(v):
        raise A2lError(f"cannot write the non-finite number {v!r} into the A2L")
    text = repr(v)
    return "0" if v == 0.0 else text


def _ceil2(x: float) -> float:
    """The smallest number with two significant decimal digits that is >= x > 0."""
    d = Decimal(repr(float(x)))
    e = d.adjusted() - 1
    k = d.scaleb(-e).to_integral_value(rounding=ROUND_CEILING)
    return float(k.scaleb(e))


def _calibration_limit(values, real_max: float, floor: float = 0.0) -> float:
    m = max([abs(float(v)) for v in values] + [floor])
    if m == 0.0:
        return 1.0
    return min(_ceil2(CALIBRATION_FACTOR * m), real_max)


def _text(s: str) -> str:
    """A string for the A2L (double quotes and backslashes would end or escape it)."""
    return " ".join(s.replace("\\", "/").replace('"', "'").split())


def _hex(address: int) -> str:
    return f"0x{address:08X}"


# --- the context ----------------------------------------------------------------

@dataclass
class _Builder:
    layout: str        # the record layout of the real type
    placeholder: bool  # every address 0
    characteristics: list = field(default_factory=list)
    measurements: list = field(default_factory=list)
    groups: list = field(default_factory=list)

    def characteristic(self, path: str, address: int, kind: str, text: str, compu: str, limit: float,
                       display: str, axis: dict | None = None) -> str:
        self.characteristics.append({
            "name": path, "text": _text(text), "kind": kind, "address": _hex(0 if self.placeholder else address),
            "layout": self.layout, "compu": compu, "lower": _num(-limit), "upper": _num(limit), "axis": axis, "display": display,
            "symbol": path,
        })
        return path

    def measurement(self, name: str, symbol: str, address: int, datatype: str, text: str, compu: str,
                    lower: float, upper: float, bit_mask: int | None = None) -> str:
        self.measurements.append({
            "name": name, "text": _text(text), "datatype": datatype, "compu": compu, "lower": _num(lower),
            "upper": _num(upper), "address": _hex(0 if self.placeholder else address),
            "bit_mask": None if bit_mask is None else f"0x{bit_mask:X}", "symbol": symbol,
        })
        return name

    def group(self, name: str, text: str, characteristics=(), measurements=(), sub_groups=(), root=False) -> str:
        self.groups.append({"name": name, "text": _text(text), "root": root, "characteristics": list(characteristics),
                            "measurements": list(measurements), "sub_groups": list(sub_groups)})
        return name


def a2l_file(cfg: Config, elf: str | Path | None = None, *, instance: str | None = None,
             outputs: str | None = None, name: str | None = None) -> A2lFile:
    """The ASAP2 1.7 description of ``cfg``'s controller (see the module docstring).

    Parameters
    ----------
    cfg : Config
        ``codegen.method``, ``prefix`` and ``numeric_type`` choose the generated C described.
    elf : path, optional
        A linked image of that C with DWARF (``-g``): addresses, sizes and byte order are read from
        it. Without it every address is 0 (placeholders for ``a2ltool --update``).
    instance, outputs : str, optional
        C paths of the ``<prefix>_instance_t`` and ``<prefix>_out_t`` objects (``task.gpc``,
        ``task.last``). Default: with an ELF, the one static object of that type (outputs are left out
        when there is none); without, the example firmware's :data:`EXAMPLE_INSTANCE` and
        :data:`EXAMPLE_OUTPUTS`. ``outputs=""`` leaves the outputs out.
    name : str, optional
        The file name written in the A2L's comments (default ``<prefix>.a2l``).

    Returns
    -------
    A2lFile
        The text and a summary.

    Raises
    ------
    A2lError
        One line: an unreadable or non-ELF file, no table symbol or one of another size, no DWARF,
        no (or more than one) instance, members other than the header's.
    codegen.base.cnames.RenderError, codegen.design.gpc.DesignError
        From the design, as for ``codegen build``.

    Examples
    --------
    >>> from codegen.base.config import load_config
    >>> a = a2l_file(load_config("configs/dq250.toml"))            # doctest: +SKIP
    >>> a.placeholder, a.instance                                   # doctest: +SKIP
    (True, 'task.gpc')
    """
    from codegen.emit.build import variant_context

    for option, value in (("--instance", instance), ("--outputs", outputs)):
        if value and not _PATH.match(value):
            raise A2lError(f"{option}: {value!r} is not a C object path like task.gpc, gpc or gpcs[1]")
    ctx = variant_context(cfg, analyse=False)
    nums = numbers_of(ctx)
    a2l_name = name or f"{ctx['prefix']}.a2l"
    if elf is not None:
        at = _placement_from_elf(Path(elf), ctx, nums, instance, outputs)
    else:
        at = _placeholders(ctx, instance, outputs, a2l_name)
    d = _Description(cfg, ctx, nums, at, _Builder(f"{ctx['prefix']}.{nums.datatype}", at.placeholder))
    text = _render(_template_context(d, a2l_name))
    b = d.builder
    return A2lFile(text=text, characteristics=len(b.characteristics), measurements=len(b.measurements),
                   placeholder=at.placeholder, table_address=at.table_address, instance=at.instance,
                   outputs=at.outputs, byte_order="little" if at.little else "big", notes=at.notes)


# --- where the objects are --------------------------------------------------------

@dataclass(frozen=True)
class _Placement:
    """Addresses of the table, the instance and the outputs, and the member offsets, from an ELF or placeholders."""

    placeholder: bool
    table_address: int
    little: bool
    instance: str
    instance_address: int
    instance_offsets: dict
    outputs: str | None
    outputs_address: int
    outputs_offsets: dict
    source: dict | None
    notes: tuple[str, ...]


def _placeholders(ctx: dict, instance: str | None, outputs: str | None, a2l_name: str) -> _Placement:
    lay = ctx["layout"]
    return _Placement(
        placeholder=True, table_address=0, little=True, instance=instance or EXAMPLE_INSTANCE, instance_address=0,
        instance_offsets={f.name: 0 for f in lay.instance},
        outputs=None if outputs == "" else (outputs or EXAMPLE_OUTPUTS), outputs_address=0,
        outputs_offsets={f.name: 0 for f in lay.outputs}, source=None,
        notes=(f"no --elf: every address is a placeholder (0); fill them in with "
               f"{UPDATE_COMMAND.format(a2l=a2l_name)}",))


def _placement_from_elf(path: Path, ctx: dict, nums, instance: str | None, outputs: str | None) -> _Placement:
    """The objects in the image, after checking the table's size and layout and the structs' members."""
    names, lay, real_bytes = ctx["names"], ctx["layout"], ctx["real_bytes"]
    img = _Elf(path)
    symbol = names["tables"]
    if symbol not in img.symbols:
        raise A2lError(f"{img.path}: no global object {symbol} in the symbol table (an image of another "
                       f"controller or prefix, or a stripped one?)")
    table_address, size = img.symbols[symbol]
    if size != ctx["table_bytes"]:
        raise A2lError(f"{img.path}: {symbol} is {size} bytes, the design's table {ctx['table_bytes']} "
                       f"(an image of another design)")
    if img.variables is None:
        raise A2lError(f"{img.path}: no DWARF debug information (link with -g): the instance's address and "
                       f"member offsets come from it")
    objs = img.objects()
    _check_table_layout(img, objs, symbol, table_address, ctx)
    inst = _locate(img, objs, instance, names["instance_t"], "--instance", True)
    outs = None if outputs == "" else _locate(img, objs, outputs or None, names["out_t"], "--outputs",
                                              outputs is not None)
    inst_off = _check_struct(img, inst, lay.instance, real_bytes, nums.encoding)
    outs_off = _check_struct(img, outs, lay.outputs, real_bytes, nums.encoding) if outs is not None else {}
    notes = ()
    if outs is None:
        notes = (f"{img.path}: no static {names['out_t']}: the outputs of the step are not described "
                 f"(u_prev, row and status of the instance are)",)
    return _Placement(
        placeholder=False, table_address=table_address, little=img.little, instance=inst.path,
        instance_address=inst.address, instance_offsets=inst_off,
        outputs=None if outs is None else outs.path, outputs_address=0 if outs is None else outs.address,
        outputs_offsets=outs_off, source={"elf": path.name, "elf_sha256": img.sha256}, notes=notes)


# --- the description ------------------------------------------------------------------

class _Description:
    """The characteristics, measurements and groups of one variant, built into ``builder`` in file order."""

    def __init__(self, cfg: Config, ctx: dict, nums, at: _Placement, builder: _Builder):
        self.cfg, self.ctx, self.nums, self.at, self.builder = cfg, ctx, nums, at, builder
        prefix = ctx["prefix"]
        self.prefix, self.upper = prefix, prefix.upper()
        self.cm = {k: f"{prefix}.{k}" for k in ("y", "u", "gain", "ratio", "samples", "count", "bool", "status",
                                                  "bit")}
        self.bits = list(ctx["layout"].status_bits)
        self.lim = _limits(cfg, ctx, nums)
        limits, per_family, row_groups = self._table()
        inst_sc, inst_arr, inst_bits = self._struct("instance", at.instance, at.instance_address,
                                                    at.instance_offsets, "instance")
        b = builder
        sub = [b.group(f"{prefix}.limits", "voltage limits and operating point", characteristics=limits),
               *(b.group(f"{prefix}.{k}", f"{k} of every design row, in order of the delay d",
                         characteristics=per_family[k]) for k in ("T", "S", "R")),
               b.group(f"{prefix}.rows", "one group per design row (delay d)", sub_groups=row_groups),
               b.group(f"{prefix}.instance", f"state of the controller instance {at.instance}",
                       measurements=inst_sc + inst_bits, sub_groups=inst_arr)]
        if at.outputs is not None:
            out_sc, out_arr, out_bits = self._struct("outputs", at.outputs, at.outputs_address,
                                                     at.outputs_offsets, "outputs")
            sub.append(b.group(f"{prefix}.outputs", f"outputs of the last step, {at.outputs}",
                               measurements=out_sc + out_bits, sub_groups=out_arr))
        b.groups.insert(0, {"name": prefix, "text": _text(f"networked GPC {prefix} ({ctx['method']}, "
                                                           f"{ctx['numeric_type']})"),
                            "root": True, "characteristics": [], "measurements": [], "sub_groups": sub})
        b.groups = _reader_order(b.groups, prefix)

    def _table(self) -> tuple[list[str], dict[str, list[str]], list[str]]:
        """The gain table: the limits, then per row T, S, R; (limit names, names per family, row groups)."""
        ctx, b, cm, lim, prefix = self.ctx, self.builder, self.cm, self.lim, self.prefix
        tp, s, address = ctx["names"]["tables"], ctx["real_bytes"], self.at.table_address
        n_y, n_du = ctx["n_y"], ctx["n_du"]
        row_bytes = (1 + n_y + n_du) * s
        limits = [
            b.characteristic(f"{tp}.u_min", address, "VALUE", "lower voltage limit u_min", cm["u"], lim["u"],
                             f"{prefix}.u_min"),
            b.characteristic(f"{tp}.u_max", address + s, "VALUE", "upper voltage limit u_max", cm["u"],
                             lim["u"], f"{prefix}.u_max"),
            b.characteristic(f"{tp}.u0", address + 2 * s, "VALUE", "operating-point voltage u0 (used by init)",
                             cm["u"], lim["u"], f"{prefix}.u0"),
            b.characteristic(f"{tp}.y0", address + 3 * s, "VALUE", "operating-point output y0 (used by init)",
                             cm["y"], lim["y"], f"{prefix}.y0"),
        ]
        s_axis = {"compu": cm["samples"], "n": n_y, "lower": 0, "upper": n_y - 1, "offset": 0}
        r_axis = {"compu": cm["samples"], "n": n_du, "lower": 1, "upper": n_du, "offset": 1}
        per_family: dict[str, list[str]] = {"T": [], "S": [], "R": []}
        row_groups = []
        for i, row in enumerate(ctx["rows"]):
            d = row["d"]
            base = address + 4 * s + i * row_bytes
            where = f"d = {d} samples (row {i})"
            t_name = b.characteristic(f"{tp}.rows[{i}].t", base, "VALUE",
                                      f"T of the design for {where}: coefficient of the setpoint r(k)", cm["gain"],
                                      lim["T"], f"{prefix}.T_d{d}")
            s_name = b.characteristic(f"{tp}.rows[{i}].s", base + s, "CURVE",
                                      f"S[0..{n_y - 1}] of the design for {where}: coefficients of y(k-j) over "
                                      f"the lag j", cm["gain"], lim["S"], f"{prefix}.S_d{d}", dict(s_axis))
            r_name = b.characteristic(f"{tp}.rows[{i}].r", base + (1 + n_y) * s, "CURVE",
                                      f"R[1..{n_du}] of the design for {where}: coefficients of du(k-j) over "
                                      f"the lag j (R[0] = 1 is not stored)", cm["ratio"], lim["R"],
                                      f"{prefix}.R_d{d}", dict(r_axis))
            for family, n in (("T", t_name), ("S", s_name), ("R", r_name)):
                per_family[family].append(n)
            row_groups.append(b.group(f"{prefix}.d{d}", f"the design for {where}: T, S, R",
                                      characteristics=[t_name, s_name, r_name]))
        return limits, per_family, row_groups

    def _semantics(self, struct: str, f: CField) -> tuple[str, float, float]:
        """(conversion, lower, upper) of a struct member: its unit and its value range."""
        ctx, nums, cm, sc = self.ctx, self.nums, self.cm, self.nums.scale
        n_rows = ctx["n_delays"]
        if nums.linear:
            du_span = (ctx["u_max"] - ctx["u_min"]) * sc["u"]
        else:
            real = NUMERIC_TYPES[ctx["numeric_type"]][3]
            du_span = float(real(ctx["u_max"]) - real(ctx["u_min"]))
        y_max = nums.physical_max("y")
        u_lo, u_hi = ctx["u_min"] * sc["u"], ctx["u_max"] * sc["u"]
        status_max = 0
        for v, _ in self.bits:
            status_max |= v
        table = {
            "yh": (cm["y"], -y_max, y_max), "r_prev": (cm["y"], -y_max, y_max),
            "yb": (cm["y"], -y_max, y_max),
            "duh": (cm["u"], -du_span, du_span),
            "u_prev": (cm["u"], u_lo, u_hi), "u": (cm["u"], u_lo, u_hi),
            "tau_ring": (cm["samples"], 0, 65535), "tau_sum": (cm["samples"], 0, 65535 * ctx["window"]),
            "tau_pos": (cm["count"], 0, ctx["window"] - 1), "tau_count": (cm["count"], 0, ctx["window"]),
            "seen": (cm["bool"], 0, 1), "yb_have": (cm["bool"], 0, 1),
            "yb_pos": (cm["count"], 0, max(ctx["buffer_delay"], 0)),
            "row": (cm["count"], 0, n_rows - 1),
            "delay": (cm["samples"], ctx["d_row0"], ctx["d_row0"] + n_rows - 1),
            "status": (cm["status"], 0, status_max),
        }
        if f.name not in table:
            raise A2lError(f"{ctx['names'][struct]}.{f.name}: codegen.emit.a2l has no unit or range for this field")
        compu, lo, hi = table[f.name]
        # A display range must not be empty (one table row: row 0..0): a2ltool reads equal
        # limits as unset, and a plot cannot scale to them.
        return compu, lo, hi if hi > lo else lo + 1

    def _struct(self, which: str, path: str, base: int, offsets: dict[str, int], what: str):
        """(scalar measurements, array groups, status bit measurements) of the instance or the outputs."""
        b, prefix, real_bytes = self.builder, self.prefix, self.ctx["real_bytes"]
        struct, fields = (("instance_t", self.ctx["layout"].instance) if which == "instance" else
                          ("out_t", self.ctx["layout"].outputs))
        scalars, arrays, bit_names = [], [], []
        for f in fields:
            compu, lo, hi = self._semantics(struct, f)
            if f.ctype == "real":
                datatype, size = self.nums.datatype, real_bytes
            else:
                datatype, size = _INT_TYPES[f.ctype][0], _INT_TYPES[f.ctype][1]
            doc = f"{what} {f.name}: {f.doc}"
            if f.count is None:
                scalars.append(b.measurement(f"{path}.{f.name}", f"{path}.{f.name}", base + offsets[f.name],
                                             datatype, doc, compu, lo, hi))
            else:
                elems = [b.measurement(f"{path}.{f.name}[{j}]", f"{path}.{f.name}[{j}]",
                                       base + offsets[f.name] + j * size, datatype,
                                       f"{doc} (element {j})", compu, lo, hi) for j in range(f.count)]
                arrays.append(b.group(f"{prefix}.{what}.{f.name}", f"{what} {f.name}[0..{f.count - 1}]: {f.doc}",
                                      measurements=elems))
            if f.name == "status":
                for v, bit in self.bits:
                    bit_names.append(b.measurement(f"{path}.status.{bit}", f"{path}.status",
                                                   base + offsets["status"], datatype,
                                                   f"{what} status bit {self.upper}_STATUS_{bit} ({v})",
                                                   self.cm["bit"], 0, 1, bit_mask=v))
        return scalars, arrays, bit_names


def _limits(cfg: Config, ctx: dict, nums) -> dict[str, float]:
    """Calibration limits per family (T, S, R over all rows; u: the voltages; y: y0) in physical units."""
    sc = nums.scale
    rows = ctx["rows"]
    fam = {
        "T": [r["t"] for r in rows],
        "S": [v for r in rows for line in r["s_lines"] for v in line],
        "R": [v for r in rows for line in r["r_lines"] for v in line],
    }
    # Physical values (a fixed-point table holds counts); the limits stay within what the word holds.
    fam_of = {"T": "gain", "S": "gain", "R": "ratio"}
    lim = {k: _calibration_limit([x * sc[fam_of[k]] for x in v], nums.physical_max(fam_of[k]))
           for k, v in fam.items()}
    volts = [ctx["u_min"] * sc["u"], ctx["u_max"] * sc["u"], ctx["u0"] * sc["u"]]
    lim["u"] = _calibration_limit(volts, nums.physical_max("u"))
    a_sum, b_sum = float(sum(cfg.model.A)), float(sum(cfg.model.B))
    reach = abs(b_sum / a_sum) * max(abs(ctx["u_min"]), abs(ctx["u_max"])) if a_sum != 0.0 else 0.0
    lim["y"] = _calibration_limit([ctx["y0"] * sc["y"]], nums.physical_max("y"),
                                  floor=min(reach, nums.physical_max("y")) if math.isfinite(reach) else 0.0)
    return lim


def _reader_order(groups: list[dict], root: str) -> list[dict]:
    """Groups in the order a reader meets them: each after the group that holds it."""
    by_name = {g["name"]: g for g in groups}
    ordered: list[dict] = []

    def visit(g: dict) -> None:
        ordered.append(g)
        for n in g["sub_groups"]:
            visit(by_name[n])

    visit(by_name[root])
    return ordered


def _conversions(d: _Description) -> tuple[list[dict], list[dict]]:
    """(COMPU_METHODs, COMPU_VTABs): the units of y, u, the coefficients, samples, counts and the status."""
    cm, nums, upper, sc = d.cm, d.nums, d.upper, d.nums.scale
    y_unit, u_unit = d.cfg.model.y_unit, d.cfg.model.u_unit
    fmt_real = nums.fmt
    compu_methods = [
        {"name": cm["y"], "text": f"output y [{y_unit}]", "kind": "IDENTICAL", "format": fmt_real, "unit": y_unit},
        {"name": cm["u"], "text": f"voltage u [{u_unit}]", "kind": "IDENTICAL", "format": fmt_real, "unit": u_unit},
        {"name": cm["gain"], "text": f"T and S coefficients [{u_unit}/{y_unit}]", "kind": "IDENTICAL",
         "format": fmt_real, "unit": f"{u_unit}/{y_unit}"},
        {"name": cm["ratio"], "text": "R coefficients (du per du, dimensionless)", "kind": "IDENTICAL",
         "format": fmt_real, "unit": "-"},
        {"name": cm["samples"], "text": f"delay, lag or age in samples of T = {_num(d.cfg.T)} s",
         "kind": "IDENTICAL", "format": "%6.0", "unit": "samples"},
        {"name": cm["count"], "text": "index or count", "kind": "IDENTICAL", "format": "%6.0", "unit": ""},
        {"name": cm["bool"], "text": "false / true", "kind": "TAB_VERB", "format": "%1.0", "unit": "",
         "vtab": f"{cm['bool']}.table"},
        {"name": cm["status"], "text": f"OR of the {upper}_STATUS_* bits", "kind": "TAB_VERB", "format": "%3.0",
         "unit": "", "vtab": f"{cm['status']}.table"},
        {"name": cm["bit"], "text": "one status bit", "kind": "TAB_VERB", "format": "%1.0", "unit": "",
         "vtab": f"{cm['bit']}.table"},
    ]
    combos = []
    for k in range(len(d.bits) + 1):
        for chosen in combinations(d.bits, k):
            combos.append((sum(v for v, _ in chosen), "|".join(n for _, n in chosen) or "OK"))
    vtabs = [
        {"name": f"{cm['bool']}.table", "text": "bool", "entries": [("0", "false"), ("1", "true")], "default": None},
        {"name": f"{cm['status']}.table", "text": "every combination of the status bits",
         "entries": [(str(v), t) for v, t in sorted(combos)], "default": "undefined bits"},
        {"name": f"{cm['bit']}.table", "text": "status bit", "entries": [("0", "clear"), ("1", "set")],
         "default": None},
    ]
    for c in compu_methods:
        c["text"] = _text(c["text"])
        c.setdefault("vtab", None)
        c.setdefault("coeffs", None)
    if nums.linear:  # counts: physical = 2^-f * counts per family
        for c, family in zip(compu_methods, ("y", "u", "gain", "ratio")):
            c["kind"], c["coeffs"] = "LINEAR", f"{_num(sc[family])} 0"
            c["text"] = _text(c["text"] + f", counts of 2^-{int(round(-math.log2(sc[family])))}")
    return compu_methods, vtabs


def _template_context(d: _Description, a2l_name: str) -> dict:
    """What templates/gpc.a2l.j2 sees."""
    ctx, at, b, lim = d.ctx, d.at, d.builder, d.lim
    compu_methods, vtabs = _conversions(d)
    constants = [(k, str(v)) for k, v in ctx["layout"].constants]
    constants.append((f"{d.upper}_SAMPLE_TIME_S", _num(d.cfg.T)))
    return {
        "file_name": a2l_name,
        "tool": f"codegen {__version__}",
        "sha256": ctx["sha256"],
        "prefix": d.prefix,
        "method": ctx["method"],
        "numeric_type": ctx["numeric_type"],
        "placeholder": at.placeholder,
        "source": at.source,
        "update_command": UPDATE_COMMAND.format(a2l=a2l_name),
        "instance": at.instance,
        "outputs": at.outputs,
        "calibration_factor": f"{CALIBRATION_FACTOR:g}",
        "calibration": [(k, _num(v)) for k, v in (("u_min, u_max, u0", lim["u"]), ("y0", lim["y"]),
                                                   ("T", lim["T"]), ("S", lim["S"]), ("R", lim["R"]))],
        "byte_order": "MSB_LAST" if at.little else "MSB_FIRST",
        "record_layouts": [{"name": b.layout, "datatype": d.nums.datatype}],
        "compu_methods": compu_methods,
        "compu_vtabs": vtabs,
        "constants": constants,
        "characteristics": b.characteristics,
        "measurements": b.measurements,
        "groups": b.groups,
        "units": {"y": d.cfg.model.y_unit, "u": d.cfg.model.u_unit},
    }


def _render(ctx: dict, template_dir: Path | str = TEMPLATE_DIR) -> str:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(template_dir)), undefined=jinja2.StrictUndefined,
                             keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True, autoescape=False)
    try:
        return env.get_template(TEMPLATE).render(ctx)
    except jinja2.TemplateError as exc:
        raise A2lError(f"template {TEMPLATE}: {exc}") from None
