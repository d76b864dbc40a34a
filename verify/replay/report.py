"""The report of a log check: ``log_report.md`` and the figure of both u traces around the first difference."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from verify.binding.twin import hex_real
from verify.replay.run import LogCheck, Replayed

__all__ = ["log_report_markdown", "log_figure_png", "log_report_files", "summary_line", "FIGURE_HALF_WIDTH"]

FIGURE_HALF_WIDTH = 50  # rows shown on each side of the first difference


def _value(v, numeric_type: str) -> str:
    if numeric_type == "fixed":
        return f"{int(v)} counts"
    return f"{float(v)!r} ({hex_real(v, numeric_type)})"


def _first_row_table(chk: LogCheck, rep: Replayed) -> list[str]:
    log, nt, i = chk.log, chk.log.numeric_type, rep.first
    y, tau, new, r = log.inputs(i)
    lines = ["| | value |", "| --- | --- |", f"| row | {i} |"]
    if log.k is not None:
        lines.append(f"| k (the log's sample index) | {int(log.k[i])} |")
    if log.reset[i]:
        lines.append(f"| reset before the step | u0 = {_value(log.u0[i], nt)}, y0 = {_value(log.y0[i], nt)} |")
    lines += [f"| y | {_value(y, nt)} |", f"| tau | {tau} |", f"| new_measurement | {int(new)} |",
              f"| r | {_value(r, nt)} |",
              f"| u: {rep.name} | {_value(rep.u[i], nt)} |", f"| u: log | {_value(log.u[i], nt)} |",
              f"| status: {rep.name} | {int(rep.status[i])} |", f"| status: log | {int(log.status[i])} |"]
    return lines


def _section(chk: LogCheck, rep: Replayed) -> list[str]:
    n = chk.log.n
    head = f"## The {rep.name} against the log"
    # No replay time here: the same log and C give the same report, byte for byte.
    if rep.n_diff == 0:
        return [head, "", f"**Agree**: every one of the {n} rows' u and status equal bit for bit.", ""]
    d = rep.diagnosis
    lines = [head, "", f"**Differ**: {rep.n_diff} of {n} rows differ; the first is row {rep.first}.", "",
             *_first_row_table(chk, rep), "", f"**Diagnosis: {d.kind}.** {d.text[:1].upper()}{d.text[1:]}.", ""]
    return lines


def log_report_markdown(chk: LogCheck, figure: str | None = None) -> str:
    """The Markdown report of ``chk`` (``figure``: the PNG's file name, linked when given)."""
    v = chk.variant
    lines = ["# Log check", "",
             f"Log `{chk.log.source}` ({chk.log.n} rows) against the design of `{chk.config}` for the variant "
             f"{v.label} of `{v.c_dir}`: the log's inputs drive the bit-exact twin"
             f"{' and the generated C' if chk.c is not None else ''}; every row's u and status must equal the "
             f"log's bit for bit.", "",
             f"Result: **{'agree' if chk.ok else 'differ'}**.", ""]
    if chk.notes:
        lines += ["Notes:", "", *(f"- {n}" for n in chk.notes), ""]
    lines += _section(chk, chk.twin)
    if chk.c is not None:
        lines += _section(chk, chk.c)
    if figure is not None:
        lines += [f"![u of the twin and of the log around the first difference]({figure})", ""]
    return "\n".join(lines)


def log_figure_png(chk: LogCheck) -> bytes:
    """Both u traces (twin and log) around the twin's first difference, and where the rows differ."""
    from codegen.study.figures import png_bytes  # first: selects the Agg backend
    import matplotlib.pyplot as plt

    rep, log = chk.twin, chk.log
    i = rep.first or 0
    lo, hi = max(0, i - FIGURE_HALF_WIDTH), min(log.n, i + FIGURE_HALF_WIDTH + 1)
    rows = np.arange(lo, hi)
    fig, (ax, axd) = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True, height_ratios=(3, 1))
    ax.step(rows, log.u[lo:hi].astype(np.float64), where="post", color="k", lw=1.4, label="log")
    ax.step(rows, rep.u[lo:hi].astype(np.float64), where="post", color="tab:red", lw=0.9, ls="--", label="twin")
    ax.axvline(i, color="0.6", lw=0.8)
    ax.set_ylabel("u [counts]" if log.numeric_type == "fixed" else "u [V]")
    ax.legend(loc="best")
    ax.set_title(f"first difference at row {i}" if rep.first is not None else "all rows agree")
    axd.step(rows, rep.diff[lo:hi].astype(int), where="post", color="tab:red", lw=1)
    axd.set_ylabel("differs")
    axd.set_yticks([0, 1])
    axd.set_xlabel("log row")
    fig.tight_layout()
    return png_bytes(fig)


def log_report_files(chk: LogCheck, out: Path | str) -> dict[Path, bytes | str]:
    """The files of the report in ``out``: ``log_report.md`` and ``log_report.png``."""
    out = Path(out)
    return {out / "log_report.md": log_report_markdown(chk, "log_report.png"),
            out / "log_report.png": log_figure_png(chk)}


def summary_line(chk: LogCheck) -> str:
    """One line for the terminal."""
    parts = []
    for rep in (chk.twin, chk.c):
        if rep is None:
            continue
        if rep.n_diff == 0:
            parts.append(f"{rep.name}: all {chk.log.n} rows agree")
        else:
            parts.append(f"{rep.name}: {rep.n_diff} of {chk.log.n} rows differ, first at row {rep.first} "
                         f"({rep.diagnosis.kind})")
    return f"{chk.log.source}: " + "; ".join(parts)
