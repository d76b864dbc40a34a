"""Files the tool ships as package data (templates, C runners, golden vectors, starter configs), found with importlib.resources."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from codegen.base.errors import CodegenError

__all__ = ["package_path"]


def package_path(package: str, *parts: str) -> Path:
    """The file or folder ``parts`` of ``package``'s data, as a path on disk.

    The tool is installed unpacked (a wheel, an editable checkout), never run
    from a zip, so the data has a real path: compilers and Jinja read it there.

    Raises
    ------
    CodegenError
        When the package data is not on the file system (a zipped install).
    """
    ref = resources.files(package).joinpath(*parts)
    if not isinstance(ref, Path):
        raise CodegenError(f"{package}: package data is not on the file system ({ref!r}); install the tool unpacked")
    return ref
