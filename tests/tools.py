"""Real tools for the tests: a failure under CI=true when one is missing, a skip on a developer machine."""

import os
import shutil

import pytest

__all__ = ["have_tool", "need_tool"]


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
    """The identified config at ``path`` with the paper's settings: horizon rule, no T-filter, gain scheduling.

    The shipped identified config is the tuned (buffered) design; tests of the
    paper's rows and of the gain-scheduled interface use this form of it.
    """
    import dataclasses

    from codegen.closedloop import paper_settings
    from codegen.config import load_config

    cfg = paper_settings(load_config(path))
    lam = cfg.gpc.lambda_scheduled if cfg.gpc.lambda_scheduled >= 0 else cfg.gpc.lam
    return dataclasses.replace(cfg, gpc=dataclasses.replace(cfg.gpc, lam=lam),
                               codegen=dataclasses.replace(cfg.codegen, method="gain_scheduled"))
