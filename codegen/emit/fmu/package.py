"""The .fmu file: a ZIP of the FMU's files with sorted entries and fixed metadata, so equal input gives equal bytes."""

from __future__ import annotations

import io
import zipfile

__all__ = ["ZIP_DATE", "fmu_archive"]

ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the earliest a ZIP can state: no build date in the file


def fmu_archive(files: dict[str, bytes | str]) -> bytes:
    """The ZIP of ``files`` (``{archive path: content}``), deflated, entries in sorted order.

    Every entry has the same timestamp (:data:`ZIP_DATE`), Unix permissions (0644, binaries
    0755) and no extra fields; paths use ``/``.

    Raises
    ------
    ValueError
        For an absolute path, a ``..`` part or a backslash (FMI forbids it).
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        for name in sorted(files):
            if name.startswith("/") or "\\" in name or ".." in name.split("/"):
                raise ValueError(f"{name}: not a relative archive path")
            data = files[name]
            info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3  # Unix, so that the permissions below mean what they say
            mode = 0o755 if name.startswith("binaries/") else 0o644
            info.external_attr = (0o100000 | mode) << 16
            zf.writestr(info, data.encode("utf-8") if isinstance(data, str) else data, compresslevel=9)
    return buf.getvalue()
