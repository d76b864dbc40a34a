"""Atomic, all-or-nothing writing of output files and output folders.

A set of files is written into a fresh staging folder beside the target
folder, each file fsynced; the user's other files in the target are
hard-linked into the stage (they stay the same files), then stage and target
are exchanged in one ``renameat2(RENAME_EXCHANGE)`` and the old set is
removed. A crash at any point leaves the old set or the new set in the
target; a failed write leaves the old set and removes the stage. A stage
left by a killed run (its process gone) is removed by the next write there.
"""

from __future__ import annotations

import ctypes
import errno
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["OutputError", "write_files_atomic", "write_text_atomic", "write_folder_atomic", "check_output"]

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


class OutputError(OSError):
    """An output file could not be written; nothing was replaced."""


def write_files_atomic(files: dict[Path, bytes | str]) -> None:
    """Write every file or none.

    One file is written to a temporary file beside it and renamed into
    place. Several files are one set: they are written with
    :func:`write_folder_atomic` into the deepest folder that holds them all.

    Raises
    ------
    OutputError
        When a file cannot be written; every existing file is as it was.
    """
    paths = {Path(p): data for p, data in files.items()}
    if len(paths) == 1:
        (path, data), = paths.items()
        _write_one(path, _blob(data))
        return
    root = Path(os.path.commonpath([str(p.absolute().parent) for p in paths]))
    write_folder_atomic(root, {p.absolute().relative_to(root): data for p, data in paths.items()})


def write_text_atomic(path: Path | str, text: str) -> None:
    """Write one text file atomically."""
    _write_one(Path(path), text.encode("utf-8"))


def write_folder_atomic(folder: Path | str, files: dict[Path | str, bytes | str]) -> None:
    """Replace the files ``files`` (paths relative to ``folder``) as one set, keeping the folder's other files.

    Raises
    ------
    OutputError
        When the folder cannot be replaced (not a folder, holds the current
        folder, not writable); the old set stays and no staging folder is left.
    """
    root = Path(folder).absolute()
    rel = {Path(p): _blob(d) for p, d in files.items()}
    for p in rel:
        if p.is_absolute() or ".." in p.parts or not p.parts:
            raise OutputError(f"{root / p}: outside the output folder {root}")
    check_output(folder, folder=True)
    root = root.resolve()  # a symlinked output folder: replace the folder it points to
    try:
        root.parent.mkdir(parents=True, exist_ok=True)
        _remove_dead_stages(root)
        stage = Path(tempfile.mkdtemp(prefix=f"{_stage_prefix(root)}{os.getpid()}.", suffix=".stage",
                                      dir=root.parent))
    except OSError as exc:
        raise _output_error(exc) from None
    try:
        existed = root.is_dir()
        if existed:
            _link_others(root, stage, set(rel))
            shutil.copystat(root, stage)
        else:
            os.chmod(stage, 0o777 & ~_umask())
        for p, blob in rel.items():
            target = stage / p
            target.parent.mkdir(parents=True, exist_ok=True)
            _write_synced(target, blob)
        _fsync_dir(stage)
        if existed:
            _exchange(stage, root)
            shutil.rmtree(stage, ignore_errors=True)  # now the old set
        else:
            os.rename(stage, root)
        _fsync_dir(root.parent)
    except OSError as exc:
        shutil.rmtree(stage, ignore_errors=True)
        raise _output_error(exc) from None
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


def check_output(path: Path | str, *, folder: bool) -> None:
    """Raise :class:`OutputError` now when ``path`` cannot take the output (call it before long work).

    A folder output must not be an existing non-folder, nor the current folder
    or one holding it (the swap would move the shell's folder away); a file
    output must not be a folder or a device, pipe or socket (it would be
    replaced by a plain file). Either needs its nearest existing parent to be
    a writable folder.
    """
    p = Path(path)
    if folder:
        if os.path.lexists(p) and not p.is_dir():
            raise OutputError(f"{p}: exists and is not a folder")
        real, cwd = p.resolve(), Path.cwd().resolve()
        if real == cwd or real in cwd.parents:
            raise OutputError(f"{p}: holds the current folder, which cannot be replaced as a whole; "
                              f"name an output folder of its own")
    else:
        if p.is_dir():
            raise OutputError(f"cannot write {p}: is a folder")
        if os.path.lexists(p) and p.exists() and not p.resolve().is_file():
            raise OutputError(f"cannot write {p}: not a regular file (a device, pipe or socket is not replaced)")
    if len(p.absolute().name.encode()) > 255:
        raise OutputError(f"cannot write {p}: the name is longer than 255 bytes")
    parent = p.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"cannot write {p}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {p}: {parent} is not writable")


def _stage_prefix(root: Path) -> str:
    # Short and fixed-length whatever the folder's name (a 255-byte name would overflow otherwise).
    return f".cg-{hashlib.sha256(os.fsencode(root.name)).hexdigest()[:10]}."


def _blob(data: bytes | str) -> bytes:
    return data.encode("utf-8") if isinstance(data, str) else data


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _output_error(exc: OSError) -> OutputError:
    return OutputError(f"cannot write {exc.filename or 'output'}: {exc.strerror or exc}")


def _write_synced(path: Path, blob: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(blob)
        fh.flush()
        os.fsync(fh.fileno())
    os.chmod(path, 0o666 & ~_umask())


def _write_one(path: Path, blob: bytes) -> None:
    check_output(path, folder=False)
    path = path.resolve() if path.is_symlink() else path  # a symlinked file: replace the file it points to
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".cg-", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as fh:
            fh.write(blob)
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp creates 0600 files; give them the mode a plain open() would.
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as exc:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        raise _output_error(exc) from None


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _link_others(root: Path, stage: Path, new: set[Path]) -> None:
    """Hard-link (else copy) every file of ``root`` that the new set does not replace into ``stage``."""
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        rel_dir = here.relative_to(root)
        for d in dirnames:
            src = here / d
            dst = stage / rel_dir / d
            if src.is_symlink():
                os.symlink(os.readlink(src), dst)
            else:
                dst.mkdir()
                shutil.copystat(src, dst)
        dirnames[:] = [d for d in dirnames if not (here / d).is_symlink()]
        for name in filenames:
            rel = rel_dir / name
            if rel in new:
                continue
            src, dst = here / name, stage / rel
            if src.is_symlink():
                os.symlink(os.readlink(src), dst)
                continue
            try:
                os.link(src, dst)
            except PermissionError:
                # Linux refuses links to immutable or append-only files; the file could then
                # not be kept as it is, nor the old set removed.
                raise OSError(errno.EPERM, "cannot be kept in place (immutable or append-only?)", str(src)) from None
            except OSError:
                shutil.copy2(src, dst)
    for rel in new:
        _check_replaceable(root / rel, stage)


def _check_replaceable(old: Path, stage: Path) -> None:
    """Raise when ``old`` exists but could not be removed with the old set (an immutable file)."""
    if not old.is_file() or old.is_symlink():
        return
    probe = stage / ".replace-probe"
    try:
        os.link(old, probe)
    except PermissionError:
        raise OSError(errno.EPERM, "cannot be replaced (immutable or append-only?)", str(old)) from None
    except OSError:
        return  # links not supported here: nothing to learn
    os.unlink(probe)


def _exchange(a: Path, b: Path) -> None:
    """Swap two folders in one step (Linux renameat2); elsewhere two renames with a rollback."""
    libc = ctypes.CDLL(None, use_errno=True)
    fn = getattr(libc, "renameat2", None)
    if fn is not None:
        if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
            return
        err = ctypes.get_errno()
        if err not in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
            raise OSError(err, os.strerror(err), str(b))
    _exchange_by_renames(a, b)


def _exchange_by_renames(a: Path, b: Path) -> None:
    """The fallback without renameat2: a short window without ``b``, its old set kept aside (restored by
    :func:`_remove_dead_stages` when a run dies inside the window)."""
    aside = a.with_name(a.name + ".old")
    os.rename(b, aside)
    try:
        os.rename(a, b)
    except OSError:
        os.rename(aside, b)
        raise
    os.rename(aside, a)


def _remove_dead_stages(root: Path) -> None:
    """Remove staging folders of ``root`` whose process has ended (a run killed before it cleaned up)."""
    prefix = _stage_prefix(root)
    for entry in root.parent.iterdir():
        name = entry.name
        if not (name.startswith(prefix) and (name.endswith(".stage") or name.endswith(".stage.old"))):
            continue
        pid_text = name[len(prefix):].split(".", 1)[0]
        if not pid_text.isdigit() or _alive(int(pid_text)):
            continue
        if name.endswith(".stage.old") and not os.path.lexists(root):
            os.rename(entry, root)  # killed inside the fallback exchange: put the old set back
            continue
        shutil.rmtree(entry, ignore_errors=True)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
