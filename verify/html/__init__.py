"""The HTML code-generation and verification report: one static, self-contained folder linking every claim to its evidence.

:func:`html_report` makes the folder's files from a verify run's JSON
(:mod:`verify.report`), the C folder and the config; ``codegen report`` and
``codegen verify --html`` write them.
"""

from __future__ import annotations

from pathlib import Path

from codegen.base.config import Config
from verify.html.evidence import ReportError, load_inputs, read_verify_json
from verify.html.pages import render_report
from verify.html.studies import read_study

__all__ = ["ReportError", "html_report", "read_verify_json", "read_study"]


def html_report(cfg: Config, c_dir: Path | str, verify: dict, studies: tuple[Path, ...] = ()) -> dict[str, str | bytes]:
    """``{path relative to the report folder: content}`` of the report.

    Parameters
    ----------
    cfg : Config
        The config the C was built from (its design is traced).
    c_dir : path
        The folder of the generated C that was verified.
    verify : dict
        The verify run, as verify_report.json holds it.
    studies : tuple of path
        Folders of ``codegen compare`` or ``codegen campaign`` output to include (figures and summaries).

    Raises
    ------
    ReportError
        When the inputs are missing or do not belong to one build.
    """
    inputs = load_inputs(cfg, c_dir, verify)
    return render_report(inputs, c_dir, tuple(read_study(p) for p in studies))
