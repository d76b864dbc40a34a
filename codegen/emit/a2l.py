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

Addresses come from an ELF's symbols and DWARF, or are placeholders (0) to fill
in with a2ltool: :mod:`codegen.emit.a2l_elf`. The characteristics,
measurements, units and limits are built by :mod:`codegen.emit.a2l_description`;
this module renders them through ``templates/gpc.a2l.j2``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import jinja2

from codegen import __version__
from codegen.base.config import Config
from codegen.emit.a2l_description import CALIBRATION_FACTOR, Description, conversions, number_text
from codegen.emit.a2l_elf import UPDATE_COMMAND, A2lError, placeholders, placement_from_elf
from codegen.emit.a2l_numbers import numbers_of
from codegen.emit.context import TEMPLATE_DIR

# A2lError is what a2l_file raises, wherever in the A2L stage it comes from.
__all__ = ["A2lError", "A2lFile", "a2l_file", "default_out"]

TEMPLATE = "gpc.a2l.j2"
_PATH = re.compile(r"[A-Za-z_]\w*((\.[A-Za-z_]\w*)|(\[\d+\]))*\Z")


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
        when there is none); without, the example firmware's :data:`codegen.emit.a2l_elf.EXAMPLE_INSTANCE`
        and :data:`codegen.emit.a2l_elf.EXAMPLE_OUTPUTS`. ``outputs=""`` leaves the outputs out.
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
        at = placement_from_elf(Path(elf), ctx, nums, instance, outputs)
    else:
        at = placeholders(ctx, instance, outputs, a2l_name)
    d = Description(cfg, ctx, nums, at)
    text = _render(_template_context(d, a2l_name))
    b = d.builder
    return A2lFile(text=text, characteristics=len(b.characteristics), measurements=len(b.measurements),
                   placeholder=at.placeholder, table_address=at.table_address, instance=at.instance,
                   outputs=at.outputs, byte_order="little" if at.little else "big", notes=at.notes)



def _template_context(d: Description, a2l_name: str) -> dict:
    """What templates/gpc.a2l.j2 sees."""
    ctx, at, b, lim = d.ctx, d.at, d.builder, d.lim
    compu_methods, vtabs = conversions(d)
    constants = [(k, str(v)) for k, v in ctx["layout"].constants]
    constants.append((f"{d.upper}_SAMPLE_TIME_S", number_text(d.cfg.T)))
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
        "calibration": [(k, number_text(v)) for k, v in (("u_min, u_max, u0", lim["u"]), ("y0", lim["y"]),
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
