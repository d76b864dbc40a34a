"""A study folder (``codegen compare`` or ``codegen campaign`` output) as the report includes it: its figures and its summaries."""

from __future__ import annotations

import re
from pathlib import Path

from verify.html.evidence import ReportError

__all__ = ["read_study"]

_FIGURES = (".png", ".svg")
_TEXTS = (".md",)
_MAX_BYTES = 20_000_000  # a study's figures and summaries, not its raw traces


def read_study(folder: Path | str) -> dict:
    """``{"name", "anchor", "figures", "texts", "files"}`` of ``folder``'s top-level figures and markdown summaries."""
    p = Path(folder)
    if not p.is_dir():
        raise ReportError(f"--study {p}: not a folder")
    name = p.resolve().name
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "-", name)
    figures, texts, files, total = [], [], {}, 0
    for f in sorted(p.iterdir()):
        if not f.is_file() or f.suffix.lower() not in _FIGURES + _TEXTS:
            continue
        blob = f.read_bytes()
        total += len(blob)
        if total > _MAX_BYTES:
            raise ReportError(f"--study {p}: its figures and summaries exceed {_MAX_BYTES // 1_000_000} MB")
        if f.suffix.lower() in _FIGURES:
            rel = f"studies/{slug}/{f.name}"
            files[rel] = blob
            figures.append(rel)
        else:
            texts.append((f.name, blob.decode("utf-8", errors="replace")))
    if not figures and not texts:
        raise ReportError(f"--study {p}: no figures (.png, .svg) or summaries (.md) in it")
    return {"name": name, "anchor": f"study-{slug}", "figures": figures, "texts": texts, "files": files}
