"""`codegen init`: a starter project (the shipped configs, the DBC, a README stub) written into a folder."""

from __future__ import annotations

from pathlib import Path

from codegen.base.errors import CodegenError
from codegen.base.files import check_output, write_folder_atomic, write_text_atomic
from codegen.base.resources import package_path

__all__ = ["STARTER_CONFIGS", "InitError", "init_project", "starter_readme"]

# What a starter project holds under configs/: the paper's design, the identified design that
# `codegen identify` rewrites, the campaign spec and the CAN message set.
STARTER_CONFIGS = ("dq250.toml", "dq250_identified.toml", "campaign_dq250.toml", "dq250.dbc")


class InitError(CodegenError):
    """The folder cannot take a starter project (a file of it exists already)."""


def starter_readme(folder_name: str) -> str:
    """The README stub of a new project: the commands from config to verified C."""
    return f"""# {folder_name}

Controller project of clutch-gpc-codegen, started with `codegen init`.

- `configs/dq250.toml`: the design (plant, model, GPC, network, actuator, code generation), commented
  field by field; `configs/dq250_identified.toml`: the design identified from the simulator;
  `configs/campaign_dq250.toml`: a robustness campaign; `configs/dq250.dbc`: the CAN message set.

```sh
codegen build                    # design, then the C into generated_c/
codegen verify --target host     # the C against the design, bit for bit, in closed loop
codegen a2l                      # the ASAP2 description for the calibration tool
```

Every command reads `configs/dq250.toml` unless given `--config FILE`.
"""


def init_project(folder: Path | str) -> list[Path]:
    """Write the starter project into ``folder`` (created if missing); return the files written.

    Nothing the folder holds is replaced: when one of the files exists
    already, nothing is written.

    Raises
    ------
    InitError
        When a starter file exists already in ``folder``.
    OutputError
        When the folder cannot be written.
    """
    root = Path(folder)
    configs = root / "configs"
    targets = [configs / name for name in STARTER_CONFIGS] + [root / "README.md"]
    check_output(configs, folder=True)
    for path in targets:
        if path.exists() or path.is_symlink():
            raise InitError(f"{path}: exists already; codegen init writes a new project and replaces nothing")
    write_folder_atomic(configs, {name: package_path("codegen.configs", name).read_bytes() for name in STARTER_CONFIGS})
    write_text_atomic(root / "README.md", starter_readme(root.resolve().name))
    return targets
