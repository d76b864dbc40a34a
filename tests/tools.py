"""Real tools for the tests: a failure under CI=true when one is missing, a skip on a developer machine."""

import os
import shutil

import pytest

__all__ = ["have_tool", "need_tool", "paper_identified", "design_doc"]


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
    from codegen.closedloop import paper_design
    from codegen.config import load_config

    return paper_design(load_config(path))


def design_doc(**tables):
    """The required tables of a config (the paper's design) with ``tables`` merged in, for parse_config.

    A config must state the tables and fields that define the design
    (codegen.required); tests that vary one setting start from these.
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
