"""`codegen compare` as one library call: which plant is simulated, whether the validation runs, the files and verdicts."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from codegen.base.config import Config, identified_path, load_config

__all__ = ["CompareRun", "find_identified", "run_compare"]

Progress = Callable[[str, int, int], None]  # (stage, done, total)


@dataclass(frozen=True)
class CompareRun:
    """What `codegen compare` writes and says.

    Attributes
    ----------
    files : dict of Path to bytes or str
        Every output file (metrics, figures, and with the validation the requirements files).
    summary : str
        The comparison's summary lines.
    verdict : str or None
        The requirements table and its summary line, when the validation ran.
    failure : str or None
        Why the configured controller misses a requirement (only with ``require``), else None.
    warnings : tuple of str
        One line each: a skipped physical simulation, a design that rises too slowly.
    unchecked : tuple of str
        With ``require`` and no failure: each requirement that was not run or not checked, one line each.
    """

    files: dict
    summary: str
    verdict: str | None
    failure: str | None
    warnings: tuple[str, ...]
    unchecked: tuple[str, ...] = ()


def find_identified(cfg: Config, config_path: Path, given: Path | None) -> tuple[Path, Config | None]:
    """The identified design of the physical-simulator comparison: (its path, the loaded config or None).

    ``given`` (``--identified``) must exist; without it the config's
    ``compare.identified_config`` is used when the file exists, else None (the
    physical simulation is skipped).
    """
    path = given or identified_path(config_path, cfg)
    if given is None and not path.exists():
        return path, None
    return path, load_config(path)


def run_compare(cfg: Config, identified: Config | None, identified_file: Path, out_dir: Path, *, runs: int,
                scenario: str, require: bool = False, mdf: bool = False,
                progress: Progress | None = None) -> CompareRun:
    """Compare the controllers and, on the physical plant (or with ``require`` on the ARX model), validate them.

    ``cfg`` brings ``[requirements]``, ``[compare]`` and ``[compare.spread]``; ``identified`` the
    controllers for the physical simulator (None: skipped). ``runs`` and ``scenario`` as
    :func:`codegen.study.compare.check_options` returns them.
    """
    from codegen.design.step_check import design_rise_warning
    from codegen.study.campaign.requirements import (
        evaluate,
        failure_message,
        requirements_files,
        summary_line,
        verdict_markdown,
    )
    from codegen.study.campaign.validation import check_validation
    from codegen.study.compare import compare, comparison_files, summary_text

    warnings = []
    skipped = None if identified is not None else f"{identified_file} not found; run codegen identify"
    if skipped:
        warnings.append(f"physical simulator skipped: {skipped}")
    # The validation runs on the physical plant when there is one; without it only for require, on the
    # ARX model (its files are written then).
    validating = identified is not None or require
    if validating:
        check_validation(cfg, identified)
    judged = identified if identified is not None else cfg
    stage = (lambda name: (lambda done, total: progress(name, done, total))) if progress else (lambda name: None)
    comp = compare(cfg, identified, runs=runs, scenario=scenario, progress=stage("compare"),
                   identified_name=identified_file.name if identified is not None else None, skipped=skipped)
    # After the designs succeeded: a design error is then the only line.
    slow = design_rise_warning(dataclasses.replace(judged, requirements=cfg.requirements))
    if slow:
        warnings.append(f"{Path(judged.source).name}: {slow}")
    files = comparison_files(comp, out_dir)
    if mdf:
        from codegen.base.mdf import mdf_bytes
        from codegen.study.compare_traces import comparison_traces

        files[Path(out_dir) / "traces.mf4"] = mdf_bytes(comparison_traces(comp))
    verdict = failure = None
    unchecked: tuple[str, ...] = ()
    if validating:
        report = evaluate(cfg, identified, runs=runs, progress=stage("validate"))
        files.update(requirements_files(report, out_dir))
        verdict = verdict_markdown(report) + summary_line(report) + "\n"
        failure = failure_message(report) if require else None
        if require and not failure:
            unchecked = tuple(f"{c.name} was not checked ({c.status})" for c in report.checks[report.configured]
                              if c.status in ("not run", "not checked"))
    return CompareRun(files=files, summary=summary_text(comp), verdict=verdict, failure=failure,
                      warnings=tuple(warnings), unchecked=unchecked)
