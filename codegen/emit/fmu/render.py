"""The Jinja environment of the FMU's templates (``templates/fmu/``) and its number and XML filters."""

from __future__ import annotations

import functools
from xml.sax.saxutils import escape

import jinja2

from codegen.base.cnames import RenderError
from codegen.emit.context import TEMPLATE_DIR, c_real_literal, template_environment

__all__ = ["render_template", "xml_text", "xml_number", "xml_start"]


def xml_text(value) -> str:
    """``value`` as XML attribute text (``&``, ``<``, ``>`` and ``"`` escaped)."""
    return escape(str(value), {'"': "&quot;"})


def xml_number(value: float) -> str:
    """A float as the shortest decimal that reads back as the same binary64 (Python's repr)."""
    return repr(float(value))


def xml_start(value) -> str:
    """A start value as FMI writes it: ``true``/``false``, an integer, or :func:`xml_number`."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return xml_number(value)


@functools.lru_cache(maxsize=None)
def _environment(template_dir: str) -> jinja2.Environment:
    env = template_environment(template_dir)
    env.filters["c_double"] = functools.partial(c_real_literal, numeric_type="float64")
    env.filters["xml"] = xml_text
    env.filters["number"] = xml_number
    env.filters["start"] = xml_start
    return env


def render_template(name: str, ctx: dict) -> str:
    """Render ``fmu/<name>`` of the package's templates with ``ctx``.

    Raises
    ------
    RenderError
        When the template is missing or fails (jinja2's errors, wrapped).
    """
    try:
        return _environment(str(TEMPLATE_DIR)).get_template(f"fmu/{name}").render(ctx)
    except jinja2.TemplateError as exc:
        raise RenderError(f"template fmu/{name}: {exc}") from None
