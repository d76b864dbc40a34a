"""`codegen init`: the starter project, and the one-line hint when there is no config."""

from __future__ import annotations

from pathlib import Path

from codegen.base.starter import STARTER_CONFIGS, init_project
from codegen.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_init_writes_the_shipped_configs_and_a_readme(tmp_path, capsys):
    assert main(["init", str(tmp_path / "proj")]) == 0
    for name in STARTER_CONFIGS:
        assert (tmp_path / "proj/configs" / name).read_bytes() == (ROOT / "configs" / name).read_bytes()
    readme = (tmp_path / "proj/README.md").read_text()
    assert readme.startswith("# proj\n") and "codegen build" in readme and "codegen verify" in readme
    assert "wrote " in capsys.readouterr().out


def test_init_replaces_nothing_and_writes_nothing_when_a_file_exists(tmp_path, capsys):
    (tmp_path / "README.md").write_text("mine\n")
    assert main(["init", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == f"codegen: error: {tmp_path / 'README.md'}: exists already; codegen init writes a new project " \
                  "and replaces nothing\n"
    assert (tmp_path / "README.md").read_text() == "mine\n"
    assert not (tmp_path / "configs").exists()


def test_a_built_project_from_init_equals_the_committed_c(tmp_path, monkeypatch):
    init_project(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["build"]) == 0
    for path in (ROOT / "generated_c").glob("*.*"):
        assert (tmp_path / "generated_c" / path.name).read_bytes() == path.read_bytes(), path.name


def test_without_a_config_a_command_says_how_to_get_one(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["build"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "configs/dq250.toml: no such file here; run `codegen init`" in err
    assert list(tmp_path.iterdir()) == []
