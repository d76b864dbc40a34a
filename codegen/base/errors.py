"""The base of every domain error, so the CLI can report them in one line and let real bugs surface."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

__all__ = ["CodegenError", "in_config"]


class CodegenError(ValueError):
    """Bad input or an impossible design: the message is one line naming what is wrong.

    ``field`` names the config field whose value causes the error (e.g.
    ``"gpc.lambda"``) when the raising code knows it but not the file;
    :func:`in_config` then puts ``FILE: FIELD:`` in front.
    """

    def __init__(self, message: str = "", *, field: str | None = None):
        super().__init__(message)
        self.field = field


@contextmanager
def in_config(source: str, rename: dict[str, str] | None = None) -> Iterator[None]:
    """Re-raise a :class:`CodegenError` that names a field as ``SOURCE: FIELD: message``.

    ``rename`` maps a generic field to the one the config actually sets
    (``gpc.lambda`` -> ``gpc.lambda_scheduled``).
    """
    try:
        yield
    except CodegenError as exc:
        if exc.field is None:
            raise
        field = (rename or {}).get(exc.field, exc.field)
        raise type(exc)(f"{source}: {field}: {exc}") from None
