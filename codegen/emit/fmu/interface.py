"""What the FMU of a variant offers: its variables, units, sample time, description and instantiation token.

The modelDescription.xml and the C glue are both rendered from this one
:class:`FmuInterface`, so the value references, types and start values the
XML declares are the ones the C implements.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

from codegen import __version__
from codegen.base.errors import CodegenError

__all__ = ["FMI_VERSIONS", "FmuError", "FmuVariable", "FmuUnit", "FmuInterface", "fmu_interface"]

FMI_VERSIONS = (2, 3)

# SI base-unit exponents of the units a config commonly names (FMI's <BaseUnit>); another unit is
# declared by name only, which the standard allows.
_BASE_UNITS = {
    "m": ({"m": 1}, 1.0),
    "mm": ({"m": 1}, 1e-3),
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, 1.0),
    "mV": ({"kg": 1, "m": 2, "s": -3, "A": -1}, 1e-3),
    "A": ({"A": 1}, 1.0),
    "s": ({"s": 1}, 1.0),
}


class FmuError(CodegenError):
    """An FMU cannot be made as asked (FMI version, output name, host platform, compiler)."""


@dataclass(frozen=True)
class FmuVariable:
    """One variable of the FMU.

    Attributes
    ----------
    name : str
        Its name in modelDescription.xml and the member of the glue's instance struct.
    vr : int
        Value reference (unique over all types, in FMI 2 as in FMI 3).
    causality, variability : str
        FMI attributes: ``input``/``parameter``/``output``/``independent``;
        ``discrete``/``tunable``/``continuous``.
    role : str
        ``real`` (a physical value: y, r, u, u0, y0), ``tau`` (the uint16 age), ``flag`` (a Boolean) or
        ``word`` (a uint32 of the step's outputs), which fixes its type in each FMI version.
    start : float, int, bool or None
        Start value (None for a calculated output and for time).
    unit : str or None
        Unit name (declared in the unit definitions).
    description : str
        Its description attribute.
    """

    name: str
    vr: int
    causality: str
    variability: str
    role: str
    start: float | int | bool | None
    unit: str | None
    description: str

    @property
    def initial(self) -> str | None:
        """FMI's ``initial``: exact for inputs and parameters, calculated for outputs, none for time."""
        return {"output": "calculated", "independent": None}.get(self.causality, "exact")


@dataclass(frozen=True)
class FmuUnit:
    """A unit definition: its name, SI base-unit exponents and factor (empty: declared by name only)."""

    name: str
    exponents: tuple[tuple[str, int], ...]
    factor: float


@dataclass(frozen=True)
class FmuInterface:
    """The FMU of one variant in one FMI version, as data.

    Attributes
    ----------
    fmi : int
        2 or 3.
    model_identifier : str
        The C prefix (also the shared library's name).
    model_name, description : str
        modelDescription attributes; the description states the design digest and, for fixed
        point, the conversions at the interface.
    token : str
        FMI 2 ``guid`` / FMI 3 ``instantiationToken``, derived from everything the binary fixes.
    T, stop_time : float
        Sample time (the only communication step size) and the default experiment's stop time.
    numeric_type, method, sha256 : str
        The variant's real type, delay method and design digest.
    real_type : str
        The FMI type of the physical variables (``Real``; ``Float32`` or ``Float64``).
    variables : tuple of FmuVariable
        In modelDescription order (FMI 2's index is the position + 1).
    units : tuple of FmuUnit
    conversion : str or None
        For fixed point, the sentence on how the physical interface meets the counts.
    """

    fmi: int
    model_identifier: str
    model_name: str
    description: str
    token: str
    T: float
    stop_time: float
    numeric_type: str
    method: str
    sha256: str
    real_type: str
    variables: tuple[FmuVariable, ...]
    units: tuple[FmuUnit, ...]
    conversion: str | None

    def variable(self, name: str) -> FmuVariable:
        """The variable called ``name``."""
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    def fmi_type(self, v: FmuVariable) -> str:
        """The FMI type element of ``v`` in this version (``Real``, ``Integer``, ``Float32``, ``UInt16``, ...)."""
        if v.role == "real":
            return self.real_type
        if self.fmi == 2:
            return "Boolean" if v.role == "flag" else "Integer"
        return {"tau": "UInt16", "flag": "Boolean", "word": "UInt32", "time": "Float64"}[v.role]


def _physical_op(ctx: dict) -> tuple[float, float]:
    """u0, y0 as the C's reset receives them at init, in V and m (float: the rounded reals; fixed: the counts)."""
    if ctx["fixed"]:
        frac = ctx["fixed_frac"]
        return math.ldexp(int(ctx["u0"]), -frac["u"]), math.ldexp(int(ctx["y0"]), -frac["y"])
    return float(ctx["u0"]), float(ctx["y0"])


def _conversion(ctx: dict, y_unit: str, u_unit: str) -> str | None:
    if not ctx["fixed"]:
        return None
    p, frac, word = ctx["prefix"].upper(), ctx["fixed_frac"], ctx["fixed_word"]
    return (f"fixed point behind a physical interface: y, r and y0 [{y_unit}] are rounded to the nearest count "
            f"of 2^-{frac['y']} {y_unit} (ties to even), saturated to the {word}-bit word (NaN: the most negative "
            f"count) and passed through {p}_Y_TO_COUNTS; u0 [{u_unit}] the same in counts of 2^-{frac['u']} "
            f"{u_unit}; u [{u_unit}] is {p}_U_FROM_COUNTS of the step's counts (exact)")


def _token(parts: list[str]) -> str:
    h = hashlib.sha256("\n".join(parts).encode("utf-8")).hexdigest()
    return f"{{{h[0:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}}}"


def fmu_interface(ctx: dict, *, T: float, fmi: int, y_unit: str = "m", u_unit: str = "V") -> FmuInterface:
    """The FMU interface of the variant whose render context is ``ctx``.

    Parameters
    ----------
    ctx : dict
        A variant's render context (:func:`codegen.emit.build.variant_context`).
    T : float
        Sample time [s] of the design: one ``doStep`` is one step over T.
    fmi : int
        FMI version, 2 or 3.
    y_unit, u_unit : str
        Units of the measurement and the command (the config's ``model.y_unit``, ``model.u_unit``).

    Returns
    -------
    FmuInterface

    Raises
    ------
    FmuError
        For an FMI version other than 2 or 3, or a sample time that is not positive and finite.

    Examples
    --------
    >>> from codegen.base.config import load_config
    >>> from codegen.emit.build import variant_context
    >>> cfg = load_config("configs/dq250.toml")  # doctest: +SKIP
    >>> fmu_interface(variant_context(cfg), T=cfg.T, fmi=2).variable("u").unit  # doctest: +SKIP
    'V'
    """
    if fmi not in FMI_VERSIONS:
        raise FmuError(f"--fmi: must be 2 or 3 (got {fmi!r})")
    if not (math.isfinite(T) and T > 0.0):
        raise FmuError(f"sampling.T: the FMU's step size must be positive and finite (got {T!r})")
    u0, y0 = _physical_op(ctx)
    prefix, nt = ctx["prefix"], ctx["numeric_type"]
    variables = []
    if fmi == 3:
        variables.append(FmuVariable("time", 0, "independent", "continuous", "time", None, "s",
                                     "simulation time"))
    variables += [
        FmuVariable("y", 1, "input", "discrete", "real", y0, y_unit,
                    "newest received measurement (clutch piston displacement)"),
        FmuVariable("r", 2, "input", "discrete", "real", y0, y_unit, "setpoint"),
        FmuVariable("tau", 3, "input", "discrete", "tau", 0, None,
                    "age of the measurement in samples (0..65535)"),
        FmuVariable("new_measurement", 4, "input", "discrete", "flag", False, None,
                    "a new frame arrived this sample"),
        FmuVariable("reset", 5, "input", "discrete", "flag", False, None,
                    f"true at a step: {prefix}_reset(u0, y0) before that step"),
        FmuVariable("u0", 6, "parameter", "tunable", "real", u0, u_unit,
                    "voltage before the first step, used by every reset"),
        FmuVariable("y0", 7, "parameter", "tunable", "real", y0, y_unit,
                    "output and setpoint before the first step, used by every reset"),
        FmuVariable("u", 8, "output", "discrete", "real", None, u_unit,
                    "voltage to apply over the sample, within the design's limits"),
        FmuVariable("status", 9, "output", "discrete", "word", None, None,
                    f"OR of the {prefix.upper()}_STATUS_* bits of the step"),
        FmuVariable("row", 10, "output", "discrete", "word", None, None, "index of the gain-table row used"),
    ]
    real_type = "Real" if fmi == 2 else ("Float32" if nt == "float32" else "Float64")
    units = []
    for name in sorted({y_unit, u_unit} | ({"s"} if fmi == 3 else set())):
        exps, factor = _BASE_UNITS.get(name, ({}, 1.0))
        units.append(FmuUnit(name, tuple(sorted(exps.items())), factor))
    conversion = _conversion(ctx, y_unit, u_unit)
    kind = {"float32": "float32", "float64": "float64", "fixed": "fixed point"}[nt]
    description = (f"Networked GPC of an electro-hydraulic wet clutch: {prefix} ({ctx['method']}, {kind}), "
                   f"design sha256:{ctx['sha256']}. One doStep is one {prefix}_step over the sample time "
                   f"T = {T!r} s, the only step size accepted.")
    if conversion:
        description += f" Interface: {conversion}."
    token = _token([f"codegen {__version__}", f"fmi {fmi}", ctx["sha256"], nt, prefix, T.hex(),
                    *(f"{v.vr} {v.name} {v.causality} {v.role} {v.start!r} {v.unit}" for v in variables)])
    return FmuInterface(fmi=fmi, model_identifier=prefix, model_name=prefix, description=description, token=token,
                        T=float(T), stop_time=1000 * float(T), numeric_type=nt, method=ctx["method"],
                        sha256=ctx["sha256"], real_type=real_type, variables=tuple(variables), units=tuple(units),
                        conversion=conversion)
