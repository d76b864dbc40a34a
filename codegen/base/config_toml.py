"""The TOML writer of a config: ``config_to_toml``, which :func:`codegen.base.config.load_config` reads back equal."""

from __future__ import annotations

import dataclasses
from typing import Any

from codegen.base.config import TOML_NAMES, Config, IdentDataSpec

__all__ = ["config_to_toml"]


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # shortest repr round-trips exactly
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v))  # pragma: no cover


def config_to_toml(cfg: Config, header: str = "") -> str:
    """Serialise a configuration to TOML that :func:`load_config` reads back equal."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    if lines:
        lines.append("")
    sections = [
        ("plant", cfg.plant), ("model", cfg.model), ("identification", cfg.identification),
        # Written only when set, so a config without recordings reads as before.
        *([("identification.data", cfg.ident_data)] if cfg.ident_data != IdentDataSpec() else []),
        ("gpc", cfg.gpc), ("actuator", cfg.actuator), ("codegen", cfg.codegen),
        ("codegen.fixed", cfg.fixed), ("simulate", cfg.simulate), ("pi", cfg.pi), ("compare", cfg.compare),
        ("compare.spread", cfg.spread), ("requirements", cfg.requirements), ("tune", cfg.tune),
    ]
    lines += ["[sampling]", f"T = {_toml_value(cfg.T)}", ""]
    for name, obj in sections:
        lines.append(f"[{name}]")
        for f in dataclasses.fields(obj):
            if getattr(obj, f.name) == ():
                continue  # an empty list means "not set" (e.g. codegen.fixed.y_range: derived)
            lines.append(f"{TOML_NAMES.get(f.name, f.name)} = {_toml_value(getattr(obj, f.name))}")
        lines.append("")
    net = cfg.network
    if net is not None:
        lines.append("[network]")
        for key in ("distribution", "sc_delay", "ca_delay", "loss_sc", "loss_ca", "seed", "trace"):
            lines.append(f"{key} = {_toml_value(getattr(net, key))}")
        lines.append("")
    return "\n".join(lines)
