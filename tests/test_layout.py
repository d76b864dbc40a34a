"""The package layout: stage order and circles (import-linter), no private names across modules, package data."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("codegen", "verify")


def _lint(tree: Path) -> subprocess.CompletedProcess:
    """lint-imports with the project's contracts on the packages under ``tree``."""
    shutil.copy(ROOT / "pyproject.toml", tree / "pyproject.toml")
    return subprocess.run([sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command as c; "
                           "sys.exit(c())", "--no-cache"], cwd=tree, env={"PYTHONPATH": str(tree), "PATH": ""},
                          capture_output=True, text=True)


def _copy_packages(tmp_path: Path) -> Path:
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.c", "*.csv"))
    return tmp_path


def test_the_contracts_hold_on_the_tree(tmp_path):
    res = _lint(_copy_packages(tmp_path))
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.count("KEPT") == 4 and "BROKEN" not in res.stdout, res.stdout


@pytest.mark.parametrize("module, line, contract", [
    ("codegen/base/errors.py", "import verify.report", "The library never imports the verifier"),
    ("codegen/model/plant.py", "from codegen.law import gpc", "Library stages"),
    ("codegen/study/figures.py", "from codegen.study import compare", "No import circles"),
    ("verify/binding/cbuild.py", "from verify import suite", "Verifier"),
])
def test_each_contract_fails_on_an_import_that_breaks_it(tmp_path, module, line, contract):
    tree = _copy_packages(tmp_path)
    path = tree / module
    path.write_text(path.read_text() + f"\n{line}  # injected\n")
    res = _lint(tree)
    assert res.returncode != 0
    broken = [ln for ln in res.stdout.splitlines() if "BROKEN" in ln or ln.startswith(contract)]
    assert any(contract in ln for ln in broken), res.stdout


def _private_imports() -> list[str]:
    found = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in PACKAGES:
                    found += [f"{path.relative_to(ROOT)}:{node.lineno}: {node.module}.{a.name}" for a in node.names
                              if a.name.startswith("_") and not a.name.startswith("__")]
    return found


def test_no_module_imports_a_private_name_of_another():
    assert _private_imports() == []


def test_the_shipped_data_is_package_data():
    from codegen.base.resources import package_path
    from codegen.emit.context import TEMPLATE_DIR

    assert TEMPLATE_DIR == package_path("codegen.emit.templates")
    assert sorted(p.name for p in TEMPLATE_DIR.glob("*.j2")) == sorted(p.name for p in (ROOT / "templates").glob("*.j2"))
    for name in ("dq250.toml", "dq250_identified.toml", "campaign_dq250.toml", "dq250.dbc"):
        assert package_path("codegen.configs", name).read_bytes() == (ROOT / "configs" / name).read_bytes()
    assert package_path("verify", "runner", "runner.c").is_file()
    assert package_path("verify", "golden", "dq250__clutch_gpc.csv").is_file()


def test_every_package_is_in_the_wheel():
    # The wheel lists its packages (two of them are folders mapped into the library); a package
    # missing from the list would install without it, which only the wheel smoke would show.
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py")}
    assert found - listed == set(), "add these packages to [tool.setuptools] packages in pyproject.toml"
    assert {"codegen.emit.templates", "codegen.configs"} <= listed
