"""Reading input files: a size cap before any byte is decoded, strict UTF-8, errors that name the line."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from codegen.base.errors import CodegenError

__all__ = ["InputError", "read_capped", "read_text_strict", "read_toml"]


class InputError(CodegenError):
    """An input file cannot be read, is too large, or is not UTF-8 text."""


def read_capped(path: str | Path, cap: int) -> bytes:
    """The bytes of ``path``, at most ``cap`` of them.

    Reads ``cap + 1`` bytes at most, so a device or a growing file
    (``/dev/zero``) cannot exhaust memory.

    Raises
    ------
    InputError
        When the file cannot be read, is a folder, or holds more than ``cap`` bytes.
    """
    p = Path(path)
    if "\x00" in str(p):
        raise InputError(f"{str(p)!r}: the path holds a NUL character")
    try:
        mode = os.stat(p).st_mode
        if stat.S_ISDIR(mode):
            raise InputError(f"{p}: is a folder, not a file")
        if not stat.S_ISREG(mode):
            # A FIFO would block until a writer comes, a device never ends: only plain files are read.
            raise InputError(f"{p}: not a regular file")
        with open(p, "rb") as fh:
            blob = fh.read(cap + 1)
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if len(blob) > cap:
        raise InputError(f"{p}: larger than the {_size(cap)} limit for this kind of file")
    return blob


def read_text_strict(path: str | Path, cap: int) -> str:
    """The text of ``path``: at most ``cap`` bytes of strict UTF-8 (a leading BOM is dropped).

    Raises
    ------
    InputError
        As :func:`read_capped`, and ``FILE: line N: not UTF-8`` at the first bad byte.
    """
    blob = read_capped(path, cap)
    try:
        text = blob.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = blob.count(b"\n", 0, exc.start) + 1
        raise InputError(f"{path}: line {line}: not UTF-8 (byte 0x{blob[exc.start]:02x})") from None
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise InputError(f"{path}: line {line}: a NUL character; not a text file")
    return text[1:] if text.startswith("\ufeff") else text


def _size(n: int) -> str:
    return f"{n // (1 << 20)} MiB" if n >= 1 << 20 else f"{n // 1024} KiB"


def read_toml(path: str | Path, cap: int) -> dict:
    """The TOML document of ``path`` (read as :func:`read_text_strict`), its nesting within the stated limit.

    Raises
    ------
    InputError
        One line: unreadable, too large, not UTF-8, not TOML, or nested too deeply.
    """
    import tomllib

    from codegen.base.limits import LimitError, check_nesting, limit

    text = read_text_strict(path, cap)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise InputError(f"{path}: document: nested deeper than {limit('TOML nesting')} levels") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise InputError(f"{path}: not valid TOML: {' '.join(str(exc).split())[:200]}") from None
    try:
        check_nesting(data, str(path))
    except LimitError as exc:
        raise InputError(str(exc)) from None
    return data
