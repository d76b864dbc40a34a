"""Where the A2L's objects are: the table, instance and outputs in a linked image (symbols, DWARF), or placeholders.

With an ELF (``a2l_file(cfg, elf)``), from the linked image through pyelftools (already the image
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

Without one every address is 0 and the file says so; every object has a
SYMBOL_LINK to its C path, so the addresses are filled in later with
``a2ltool FILE.a2l --elffile FIRMWARE.elf --update ADDRESSES --update-mode
STRICT --output FIRMWARE.a2l`` (:data:`UPDATE_COMMAND`). The instance is then
assumed to be ``task.gpc`` and the outputs ``task.last`` (the example
firmware's) unless named. Byte order MSB_LAST (little-endian, Cortex-M);
with an ELF, its own.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

from codegen.base.errors import CodegenError
from codegen.emit.a2l_numbers import INT_TYPES
from codegen.emit.context import CField

__all__ = ["A2lError", "Placement", "EXAMPLE_INSTANCE", "EXAMPLE_OUTPUTS", "UPDATE_COMMAND", "placeholders",
           "placement_from_elf"]

# The example firmware's objects (examples/ecu_task): assumed without an ELF unless named.
EXAMPLE_INSTANCE = "task.gpc"
EXAMPLE_OUTPUTS = "task.last"
UPDATE_COMMAND = ("a2ltool {a2l} --elffile FIRMWARE.elf --update ADDRESSES --update-mode STRICT "
                  "--output FIRMWARE.a2l")

_DW_ATE_FLOAT = 0x04
_DW_OP_ADDR = 0x03
_DW_OP_PLUS_UCONST = 0x23


class A2lError(CodegenError):
    """The A2L cannot be written: an unreadable or unsuitable ELF, or an object that is not in it."""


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
        size, encoding = (real_bytes, real_encoding) if f.ctype == "real" else INT_TYPES[f.ctype][1:]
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



# --- where the objects are --------------------------------------------------------

@dataclass(frozen=True)
class Placement:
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


def placeholders(ctx: dict, instance: str | None, outputs: str | None, a2l_name: str) -> Placement:
    lay = ctx["layout"]
    return Placement(
        placeholder=True, table_address=0, little=True, instance=instance or EXAMPLE_INSTANCE, instance_address=0,
        instance_offsets={f.name: 0 for f in lay.instance},
        outputs=None if outputs == "" else (outputs or EXAMPLE_OUTPUTS), outputs_address=0,
        outputs_offsets={f.name: 0 for f in lay.outputs}, source=None,
        notes=(f"no --elf: every address is a placeholder (0); fill them in with "
               f"{UPDATE_COMMAND.format(a2l=a2l_name)}",))


def placement_from_elf(path: Path, ctx: dict, nums, instance: str | None, outputs: str | None) -> Placement:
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
    return Placement(
        placeholder=False, table_address=table_address, little=img.little, instance=inst.path,
        instance_address=inst.address, instance_offsets=inst_off,
        outputs=None if outs is None else outs.path, outputs_address=0 if outs is None else outs.address,
        outputs_offsets=outs_off, source={"elf": path.name, "elf_sha256": img.sha256}, notes=notes)

