"""Tests of codegen.base.files: an output set is replaced whole or not at all, under kills and failed writes."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from codegen.base import files
from codegen.base.files import OutputError, write_files_atomic, write_folder_atomic

ROOT = Path(__file__).resolve().parents[1]
N_FILES = 12


def _set(tag: str) -> dict[str, str]:
    return {f"f{i}.c": f"{tag} {i}\n" for i in range(N_FILES)}


def _seed_folder(out: Path) -> None:
    write_folder_atomic(out, _set("old"))
    (out / "notes.txt").write_text("the user's own file\n")
    (out / "user").mkdir()
    (out / "user" / "keep.txt").write_text("kept\n")


def _state(out: Path) -> str:
    """'old' or 'new' when the folder holds exactly that set and the user's files; else what is wrong."""
    if not out.is_dir():
        return "missing"
    tags = {(out / name).read_text().split()[0] for name in _set("x") if (out / name).exists()}
    present = sum((out / name).exists() for name in _set("x"))
    if present != N_FILES or len(tags) != 1:
        return f"mixed ({present} files, tags {sorted(tags)})"
    if (out / "notes.txt").read_text() != "the user's own file\n" or (out / "user/keep.txt").read_text() != "kept\n":
        return "user files lost"
    return tags.pop()


def _stages(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(".cg-"))


def test_the_set_is_replaced_and_the_users_other_files_stay_the_same_files(tmp_path):
    out = tmp_path / "out"
    _seed_folder(out)
    inode = (out / "notes.txt").stat().st_ino
    write_files_atomic({out / name: text for name, text in _set("new").items()})
    assert _state(out) == "new"
    assert (out / "notes.txt").stat().st_ino == inode  # hard-linked, not copied
    assert _stages(out) == []
    mode = (out / "f0.c").stat().st_mode & 0o777
    assert mode == 0o666 & ~_umask()


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_a_failed_write_leaves_the_old_set_and_no_staging_folder(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _seed_folder(out)
    calls = {"n": 0}
    real = os.fsync

    def failing_fsync(fd):
        calls["n"] += 1
        if calls["n"] == 5:
            raise OSError(28, "No space left on device")
        real(fd)

    monkeypatch.setattr(os, "fsync", failing_fsync)
    with pytest.raises(OutputError, match="No space left on device"):
        write_files_atomic({out / name: text for name, text in _set("new").items()})
    assert _state(out) == "old"
    assert _stages(out) == []


def test_a_failed_exchange_leaves_the_old_set(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _seed_folder(out)

    def refuse(a, b):
        raise OSError(1, "Operation not permitted", str(b))

    monkeypatch.setattr(files, "_exchange", refuse)
    with pytest.raises(OutputError, match="Operation not permitted"):
        write_files_atomic({out / name: text for name, text in _set("new").items()})
    assert _state(out) == "old" and _stages(out) == []


@pytest.mark.parametrize("target, message", [
    ("/proc/codegen_out", "cannot write"),           # procfs refuses even root
    ("{tmp}/plain_file/out", "cannot write"),        # a parent that is a file
    ("{tmp}/plain_file", "exists and is not a folder"),
])
def test_unwritable_targets_are_one_line_errors_and_create_nothing(tmp_path, target, message):
    (tmp_path / "plain_file").write_text("x")
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(OutputError, match=message):
        write_files_atomic({Path(target.format(tmp=tmp_path)) / n: t for n, t in _set("new").items()})
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (tmp_path / "plain_file").read_text() == "x"


def test_the_current_folder_is_not_replaced(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputError, match="holds the current folder"):
        write_files_atomic({Path(n): t for n, t in _set("new").items()})
    assert list(tmp_path.iterdir()) == []


_CHILD = r"""
import os, sys, time
from pathlib import Path
import codegen.base.files as files
out, slow, mode = Path(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
real_fsync, real_rename = os.fsync, os.rename
def slow_fsync(fd):
    time.sleep(slow)
    real_fsync(fd)
def slow_rename(a, b):
    time.sleep(4 * slow)
    real_rename(a, b)
    time.sleep(4 * slow)
os.fsync, os.rename = slow_fsync, slow_rename
if mode == "renames":  # the fallback without renameat2
    files._exchange = files._exchange_by_renames
files.write_files_atomic({out / f"f{i}.c": f"new {i}\n" for i in range(12)})
"""


@pytest.mark.parametrize("mode", ["exchange", "renames"])
def test_a_kill_at_any_point_leaves_the_old_set_or_the_new_set(tmp_path, mode):
    out = tmp_path / "out"
    _seed_folder(out)
    rng = random.Random(1234)
    seen = set()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for trial in range(10):
        child = subprocess.Popen([sys.executable, "-c", _CHILD, str(out), "0.02", mode], env=env)
        time.sleep(rng.uniform(0.05, 0.9))
        child.send_signal(signal.SIGKILL)
        child.wait()
        files._remove_dead_stages(out.resolve())  # what the next write does first
        state = _state(out)
        assert state in ("old", "new"), f"trial {trial}: {state}"
        seen.add(state)
        assert _stages(out) == [], f"trial {trial}: staging left after cleanup: {_stages(out)}"
        write_folder_atomic(out, _set("old"))
    # The kill points cover both sides of the replacement.
    assert seen == {"old", "new"}


def _cli(*args, cwd=ROOT):
    return subprocess.Popen([sys.executable, "-m", "codegen", *args], cwd=cwd,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_killing_codegen_build_leaves_a_complete_generated_folder(tmp_path):
    cfg_new = tmp_path / "new.toml"
    cfg_new.write_text((ROOT / "configs/dq250.toml").read_text().replace("lambda = 1e-4", "lambda = 2e-4"))
    out = tmp_path / "gen"
    assert subprocess.run([sys.executable, "-m", "codegen", "build", "--out", str(out)], cwd=ROOT,
                          capture_output=True).returncode == 0
    old = {p.name: p.read_bytes() for p in out.iterdir()}
    subprocess.run([sys.executable, "-m", "codegen", "build", "--config", str(cfg_new), "--out",
                    str(tmp_path / "ref")], cwd=ROOT, check=True, capture_output=True)
    new = {p.name: p.read_bytes() for p in (tmp_path / "ref").iterdir()}
    assert old != new
    rng = random.Random(99)
    for trial in range(6):
        child = _cli("build", "--config", str(cfg_new), "--out", str(out))
        time.sleep(rng.uniform(0.3, 1.5))
        child.send_signal(signal.SIGKILL)
        child.wait()
        now = {p.name: p.read_bytes() for p in out.iterdir()}
        assert now in (old, new), f"trial {trial}: a mixed set"
        subprocess.run([sys.executable, "-m", "codegen", "build", "--out", str(out)], cwd=ROOT, check=True,
                       capture_output=True)
        assert {p.name: p.read_bytes() for p in out.iterdir()} == old
        assert _stages(out) == []


def _chattr(flag: str, path: Path) -> bool:
    try:
        return subprocess.run(["chattr", flag, str(path)], capture_output=True).returncode == 0
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("name", ["f3.c", "notes.txt"])
def test_an_immutable_file_in_the_folder_fails_the_write_and_leaves_the_old_set(tmp_path, name):
    out = tmp_path / "out"
    _seed_folder(out)
    if not _chattr("+i", out / name):
        pytest.skip("chattr +i needs root and a file system with attributes")
    try:
        with pytest.raises(OutputError, match="immutable or append-only"):
            write_files_atomic({out / n: t for n, t in _set("new").items()})
        assert _state(out) == "old" and _stages(out) == []
    finally:
        _chattr("-i", out / name)
