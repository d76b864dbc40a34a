"""Real tools for the tests: a failure under CI=true when one is missing, a skip on a developer machine."""

import os
import shutil

import pytest

__all__ = ["have_tool", "need_tool", "paper_identified", "design_doc", "other_branches_config"]


def have_tool(name: str) -> bool:
    """True when ``name`` is on PATH; under CI=true a missing tool fails the test instead."""
    if shutil.which(name):
        return True
    if os.environ.get("CI") == "true":
        pytest.fail(f"{name} is required under CI=true but is not installed")
    return False


def need_tool(name: str = "cc") -> str:
    """``name`` itself when it is on PATH; otherwise a failure under CI=true, else a skip."""
    if not have_tool(name):
        pytest.skip(f"{name} is not installed")
    return name


def paper_identified(path):
    """The identified config at ``path`` as the paper designs it (horizon rule, no T-filter, gain scheduling).

    The shipped identified config is the tuned (buffered) design; tests of the
    paper's rows and of the gain-scheduled interface use this form of it.
    """
    from codegen.study.closedloop import paper_design
    from codegen.base.config import load_config

    return paper_design(load_config(path))


def design_doc(**tables):
    """The required tables of a config (the paper's design) with ``tables`` merged in, for parse_config.

    A config must state the tables and fields that define the design
    (codegen.base.required); tests that vary one setting start from these.
    """
    doc = {
        "sampling": {"T": 1e-3},
        "plant": {},
        "model": {"A": [1.0, -1.781, 0.8039], "B": [3.312e-5, 1.22e-4]},
        "gpc": {"d_min": 0, "d_max": 12},
        "actuator": {"u_min": 0.0, "u_max": 12.0},
        "codegen": {"method": "gain_scheduled", "numeric_type": "float32"},
    }
    for name, body in tables.items():
        doc[name] = {**doc.get(name, {}), **body}
    return doc


def other_branches_config(tmp) -> "Path":
    """The shipped config with d_min = 2 (the estimate's low clamp) and tau as the age of the held frame:
    the template branches the default config does not emit."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = (root / "configs" / "dq250.toml").read_text()
    for old, new in (("d_min = 0\n", "d_min = 2\n"), ('schedule_tau = "message"', 'schedule_tau = "age"'),
                     ("sc_delay = [0, 6]", "sc_delay = [1, 6]"), ("ca_delay = [0, 6]", "ca_delay = [1, 6]")):
        if text.count(old) != 1:
            raise AssertionError(f"the shipped config no longer holds {old!r}")
        text = text.replace(old, new)
    path = Path(tmp) / "other_branches.toml"
    path.write_text(text)
    return path


def build_m4f_image(tmp_path_factory) -> "Path":
    """The Cortex-M4F image of examples/ecu_task, linked in a fresh folder (for the image check's tests)."""
    import subprocess
    from pathlib import Path

    need_tool("arm-none-eabi-gcc")
    need_tool("make")
    build = tmp_path_factory.mktemp("m4f")
    subprocess.run(["make", "-s", "-C", str(Path(__file__).resolve().parents[1] / "examples/ecu_task"),
                    f"BUILD={build}", "m4f"], check=True, capture_output=True)
    return build / "ecu_task_m4f.elf"
