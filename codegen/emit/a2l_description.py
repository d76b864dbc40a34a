"""What the A2L says about one variant: its characteristics, measurements and groups, units and calibration limits."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from decimal import ROUND_CEILING, Decimal
from itertools import combinations

import numpy as np

from codegen.base.config import Config
from codegen.emit.a2l_elf import A2lError, Placement
from codegen.emit.a2l_numbers import INT_TYPES
from codegen.emit.context import NUMERIC_TYPES, CField

__all__ = ["CALIBRATION_FACTOR", "Description", "conversions", "number_text"]

CALIBRATION_FACTOR = 4.0


def number_text(x: float | int) -> str:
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


@dataclass
class _Builder:
    layout: str        # the record layout of the real type
    placeholder: bool  # every address 0
    characteristics: list = field(default_factory=list)
    measurements: list = field(default_factory=list)
    groups: list = field(default_factory=list)

    def characteristic(self, path: str, address: int, kind: str, text: str, compu: str, limit: float,
                       display: str, axis: dict | None = None, read_only: bool = False) -> str:
        self.characteristics.append({
            "name": path, "text": _text(text), "kind": kind, "address": _hex(0 if self.placeholder else address),
            "layout": self.layout, "compu": compu, "lower": number_text(-limit), "upper": number_text(limit), "axis": axis, "display": display,
            "symbol": path, "read_only": read_only,
        })
        return path

    def measurement(self, name: str, symbol: str, address: int, datatype: str, text: str, compu: str,
                    lower: float, upper: float, bit_mask: int | None = None) -> str:
        self.measurements.append({
            "name": name, "text": _text(text), "datatype": datatype, "compu": compu, "lower": number_text(lower),
            "upper": number_text(upper), "address": _hex(0 if self.placeholder else address),
            "bit_mask": None if bit_mask is None else f"0x{bit_mask:X}", "symbol": symbol,
        })
        return name

    def group(self, name: str, text: str, characteristics=(), measurements=(), sub_groups=(), root=False) -> str:
        self.groups.append({"name": name, "text": _text(text), "root": root, "characteristics": list(characteristics),
                            "measurements": list(measurements), "sub_groups": list(sub_groups)})
        return name


class Description:
    """The characteristics, measurements and groups of one variant, built into ``builder`` in file order."""

    def __init__(self, cfg: Config, ctx: dict, nums, at: Placement):
        prefix = ctx["prefix"]
        builder = _Builder(f"{prefix}.{nums.datatype}", at.placeholder)
        self.cfg, self.ctx, self.nums, self.at, self.builder = cfg, ctx, nums, at, builder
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
               *((b.group(f"{prefix}.R_padding", "the zero padding after each row's last nonzero R: not read by "
                          "the step, read-only", characteristics=per_family["padding"]),)
                 if per_family["padding"] else ()),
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
        per_family: dict[str, list[str]] = {"T": [], "S": [], "R": [], "padding": []}
        row_groups = []
        r_terms = ctx["r_terms"]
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
            # The step multiplies R[1..n] only (its last nonzero R); the padding after it is a read-only
            # curve of its own: a calibration there would have no effect (docs/verification.md#a2l).
            n = r_terms[i]
            r_base = base + (1 + n_y) * s
            names = [t_name, s_name]
            if n > 0:
                pad_note = f"; R[{n + 1}..{n_du}] are padding the step does not read" if n < n_du else ""
                names.append(b.characteristic(
                    f"{tp}.rows[{i}].r", r_base, "CURVE",
                    f"R[1..{n}] of the design for {where}: coefficients of du(k-j) over the lag j (R[0] = 1 is "
                    f"not stored{pad_note})", cm["ratio"], lim["R"], f"{prefix}.R_d{d}",
                    {"compu": cm["samples"], "n": n, "lower": 1, "upper": n, "offset": 1}))
                per_family["R"].append(names[-1])
            if n < n_du:
                names.append(b.characteristic(
                    f"{tp}.rows[{i}].r" + (f"[{n}]" if n else ""), r_base + n * s, "CURVE",
                    f"R[{n + 1}..{n_du}] of the design for {where}: zero padding after the row's last nonzero R; "
                    f"the step does not read it (read-only)", cm["ratio"], lim["R"], f"{prefix}.R_d{d}_padding",
                    {"compu": cm["samples"], "n": n_du - n, "lower": n + 1, "upper": n_du, "offset": n + 1},
                    read_only=True))
                per_family["padding"].append(names[-1])
            for family, name in (("T", t_name), ("S", s_name)):
                per_family[family].append(name)
            row_groups.append(b.group(f"{prefix}.d{d}", f"the design for {where}: T, S, R",
                                      characteristics=names))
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
                datatype, size = INT_TYPES[f.ctype][0], INT_TYPES[f.ctype][1]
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


def conversions(d: Description) -> tuple[list[dict], list[dict]]:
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
        {"name": cm["samples"], "text": f"delay, lag or age in samples of T = {number_text(d.cfg.T)} s",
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
            c["kind"], c["coeffs"] = "LINEAR", f"{number_text(sc[family])} 0"
            c["text"] = _text(c["text"] + f", counts of 2^-{int(round(-math.log2(sc[family])))}")
    return compu_methods, vtabs
