"""The FMU's XML: ``modelDescription.xml`` (FMI 2.0 or 3.0) and, for FMI 3.0, ``sources/buildDescription.xml``."""

from __future__ import annotations

from codegen import __version__
from codegen.emit.fmu.interface import FmuInterface
from codegen.emit.fmu.render import render_template

__all__ = ["COMPILER_OPTIONS", "model_description", "build_description"]

# What a source FMU's importer must compile with for the bit-exact step (docs/controller-step.md).
COMPILER_OPTIONS = "-std=c99 -ffp-contract=off"


def _indices(md: FmuInterface, causality: str) -> list[int]:
    """FMI 2.0 names a variable in ModelStructure by its index (position + 1), FMI 3.0 by its value reference."""
    return [i + 1 if md.fmi == 2 else v.vr for i, v in enumerate(md.variables) if v.causality == causality]


def model_description(md: FmuInterface, sources: list[str]) -> str:
    """``modelDescription.xml`` of interface ``md``; ``sources`` are the C files to compile (FMI 2.0 lists them).

    The outputs have no direct feedthrough (``dependencies=""``): after a doStep they hold that
    step's values whatever is set next. At initialisation they follow the parameters u0 and y0.
    """
    return render_template(f"modelDescription{md.fmi}.xml.j2", {
        "md": md, "tool": f"codegen {__version__}", "sources": sources,
        "outputs": _indices(md, "output"), "parameters": _indices(md, "parameter")})


def build_description(md: FmuInterface, sources: list[str]) -> str:
    """``sources/buildDescription.xml`` (FMI 3.0): the C files, C99 and :data:`COMPILER_OPTIONS`."""
    return render_template("buildDescription.xml.j2", {
        "md": md, "tool": f"codegen {__version__}", "sources": sources, "compiler_options": COMPILER_OPTIONS})
