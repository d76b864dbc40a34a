"""``codegen identify --data``: the identification of a bench recording as one library call.

The model stage does the work (:mod:`codegen.model.data_ident`); this module writes what it found:
the identified design config (:func:`codegen.design.identified.identified_config_text`), and a
report folder with ``identify_report.md`` and two figures, the validation fit and the residual
tests. Nothing in them depends on the date or the machine, so the same data give the same bytes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from codegen.base.config import Config
from codegen.base.files import check_output, write_folder_atomic, write_text_atomic
from codegen.design.identified import identified_config_text
from codegen.model.data_ident import DataIdentOptions, DataIdentResult, identify_from_recordings
from codegen.study.figures import png_bytes

__all__ = ["REPORT_NAME", "FIG_VALIDATION", "FIG_RESIDUALS", "PLOT_SAMPLES", "report_markdown", "fig_validation",
           "fig_residuals", "report_files", "run_identify_data"]

REPORT_NAME = "identify_report.md"
FIG_VALIDATION = "identify_validation.png"
FIG_RESIDUALS = "identify_residuals.png"
RESAMPLED = {"zoh": "zero-order hold, the last sample at or before each k·T",
             "linear": "linear interpolation between the samples around each k·T"}
PLOT_SAMPLES = 5000  # samples of the validation data in its figure


def _vec(xs) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in xs) + "]"


def _cvec(zs) -> str:
    return "[" + ", ".join(f"{z.real:.6g}" if abs(z.imag) < 1e-12 else f"{z.real:.6g}{z.imag:+.6g}j"
                           for z in zs) + "]"


def _data_lines(r: DataIdentResult, T: float) -> list[str]:
    o, e, v = r.options, r.estimation, r.validation
    if len(o.data) == 1:
        split = f"one file, split at {o.split:g}: the first part for estimation, the rest for validation"
    else:
        split = "two files: the first for estimation, the second for validation"
    return [
        f"- data: {', '.join(f'`{p}`' for p in o.data)} ({split}); channels t = `{o.names[0]}`, "
        f"u = `{o.names[1]}` (V), y = `{o.names[2]}` (m); sample time T = {T:g} s ("
        f"{'not resampled' if o.resample is None else 'resampled to T: ' + RESAMPLED[o.resample]})",
        (f"- trimmed: samples {o.trim[0]} to {'the end' if o.trim[1] is None else o.trim[1] - 1} of each file kept"
         if o.trim is not None else "- trimmed: no (every sample of each file)"),
        (f"- operating point: given, u0 = {e.u0:.9g} V, y0 = {e.y0:.9g} m, subtracted (no samples set aside)"
         if o.operating_point is not None else
         f"- operating point: the means of the first {o.op_window} samples of each file, subtracted "
         f"(those samples are not fitted): u0 = {e.u0:.9g} V, y0 = {e.y0:.9g} m"
         + ("" if len(o.data) == 1 else f"; validation file u0 = {v.u0:.9g} V, y0 = {v.y0:.9g} m")),
        "- detrend: " + ("a least-squares line removed from y of each segment" if o.detrend else "none"),
        f"- estimation: {e.u.size} samples from index {e.first} of `{e.path}`; "
        f"validation: {v.u.size} samples from index {v.first} of `{v.path}`",
    ]


def _candidate_table(r: DataIdentResult) -> list[str]:
    rows = ["| na | nb | nk | parameters | validation fit % | AIC | FPE |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for c in sorted(r.candidates, key=lambda c: (-c.fit_validation, c.parameters, c.orders)):
        mark = " **chosen**" if c is r.chosen else ""
        na, nb, nk = c.orders
        rows.append(f"| {na} | {nb} | {nk} | {c.parameters}{mark} | {c.fit_validation:.3f} | {c.aic:.6g} | "
                    f"{c.fpe:.6g} |")
    return rows


def _residual_lines(r: DataIdentResult) -> list[str]:
    t = r.residuals
    lines = [
        f"One-step residuals of the chosen model on the validation data ({t.samples} samples); 99 % band "
        f"±2.576/√N = ±{t.band:.4g}.",
        "",
        f"- autocorrelation, lags 1..{t.auto.size}: {100 * t.auto_inside:.0f} % of the lags inside the band "
        f"(largest |r| = {np.max(np.abs(t.auto)):.4g})",
        f"- input–residual cross-correlation, lags 0..{t.cross.size - 1}: {100 * t.cross_inside:.0f} % inside "
        f"(largest |r| = {np.max(np.abs(t.cross)):.4g})",
        "",
        "| lag | autocorrelation | cross-correlation |", "| --- | --- | --- |",
    ]
    for k in range(t.cross.size):
        auto = f"{t.auto[k - 1]:+.4f}" if k >= 1 else ""
        lines.append(f"| {k} | {auto} | {t.cross[k]:+.4f} |")
    return lines


def report_markdown(r: DataIdentResult, T: float) -> str:
    """``identify_report.md``: the data and pre-processing, the order search, the chosen model, the tests."""
    m = r.chosen.model
    na, nb, nk = r.chosen.orders
    how = "the orders of [identification] alone (--no-search)" if not r.options.search else (
        "ARX(na, nb, nk) for na, nb in 1..4, nk in 1..3; the best validation fit, ties to fewer parameters")
    out = ["# Identification from a recording", "", "## Data", "", *_data_lines(r, T), ""]
    if r.warnings:
        out += ["## Warnings", "", *[f"- {w}" for w in r.warnings], ""]
    out += ["## Order search", "", f"Candidates: {how}. AIC = N ln V + 2d and FPE = V (1 + d/N)/(1 − d/N) on the "
            "estimation data (V the mean squared one-step error, d = na + nb); the fit is "
            "100 (1 − ‖y − ŷ‖/‖y − ȳ‖) of the simulated output on the validation data.", "",
            *_candidate_table(r), "",
            "## Chosen model", "",
            f"ARX({na}, {nb}, {nk}): A(q⁻¹) y(k) = B(q⁻¹) u(k − {nk}), in deviations from the operating point.", "",
            f"- A = {_vec(m.A)}", f"- B = {_vec(m.B)}",
            f"- fit: {r.fit_estimation:.2f} % on estimation data, {r.chosen.fit_validation:.2f} % on validation data",
            f"- poles = {_cvec(m.poles())}, |poles| = {_vec(np.abs(m.poles()))}",
            f"- zeros = {_cvec(m.zeros())}", f"- DC gain = {m.dc_gain:.6g} m/V", "",
            f"![measured and simulated output on the validation data]({FIG_VALIDATION})", "",
            "## Residual tests", "", *_residual_lines(r), "",
            f"![residual tests]({FIG_RESIDUALS})", ""]
    return "\n".join(out)


def fig_validation(r: DataIdentResult, T: float) -> bytes:
    """The measured and the simulated output on the validation data."""
    import matplotlib.pyplot as plt

    v = r.validation
    n = min(v.y.size, PLOT_SAMPLES)  # a longer trace is a solid band at this size
    t = (v.first + np.arange(n)) * T
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    axes[0].set_title(f"validation data: the first {n} of {v.y.size} samples")
    axes[0].plot(t, v.y[:n], color="k", lw=0.8, label="measured")
    axes[0].plot(t, r.y_simulated[:n], "--", color="C1", lw=0.8,
                 label=f"ARX{r.chosen.orders}, fit {r.chosen.fit_validation:.2f} % (all samples)")
    axes[0].set_ylabel("y − y0 [m]")
    axes[0].legend(loc="best")
    axes[1].step(t, v.u[:n], where="post", color="C0", lw=0.8)
    axes[1].set_ylabel("u − u0 [V]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return png_bytes(fig)


def fig_residuals(r: DataIdentResult) -> bytes:
    """The residual autocorrelation and the input–residual cross-correlation with the 99 % band."""
    import matplotlib.pyplot as plt

    t = r.residuals
    fig, axes = plt.subplots(2, 1, figsize=(7, 5))
    for ax, lags, vals, title in ((axes[0], np.arange(1, t.auto.size + 1), t.auto, "residual autocorrelation"),
                                  (axes[1], np.arange(t.cross.size), t.cross, "input–residual cross-correlation")):
        ax.vlines(lags, 0.0, vals, color="k")
        ax.plot(lags, vals, "o", color="k", ms=3)
        ax.axhspan(-t.band, t.band, color="C0", alpha=0.2, label="99 % band")
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
    axes[1].set_xlabel("lag [samples]")
    fig.tight_layout()
    return png_bytes(fig)


def report_files(r: DataIdentResult, T: float) -> dict[str, bytes | str]:
    """The report folder's files by name."""
    return {REPORT_NAME: report_markdown(r, T), FIG_VALIDATION: fig_validation(r, T), FIG_RESIDUALS: fig_residuals(r)}


def run_identify_data(cfg: Config, opts: DataIdentOptions, out: Path,
                      report_dir: Path) -> tuple[str, tuple[str, ...]]:
    """Identify from the recordings, write the identified config and the report folder.

    Returns the summary lines and the warnings (a clipped sensor).

    Nothing is written when a recording fails a check.

    Raises
    ------
    codegen.model.recording.RecordingError
        One line ``FILE: reason``.
    """
    check_output(out, folder=False)
    check_output(report_dir, folder=True)
    r = identify_from_recordings(opts, cfg.T)
    origin = "the recording " + " + ".join(opts.data)
    text = identified_config_text(cfg, r.ident_result(), origin=origin)
    files = report_files(r, cfg.T)
    write_folder_atomic(report_dir, files)
    write_text_atomic(out, text)
    na, nb, nk = r.chosen.orders
    lines = [f"ARX({na}, {nb}, {nk}) of {len(r.candidates)} candidates: fit {r.chosen.fit_validation:.2f} % on "
             f"validation data, {r.fit_estimation:.2f} % on estimation data; residuals "
             f"{100 * r.residuals.auto_inside:.0f} % (auto) and {100 * r.residuals.cross_inside:.0f} % (cross) "
             f"of the lags inside the 99 % band",
             f"wrote {report_dir / REPORT_NAME}, {report_dir / FIG_VALIDATION}, {report_dir / FIG_RESIDUALS}",
             f"wrote {out}"]
    return "\n".join(lines), r.warnings
