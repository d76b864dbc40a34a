"""The report's figures as SVG text: the closed-loop poles of every delay's design and its margins, byte-identical for the same design."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from codegen.design.gpc import DelayDesign  # noqa: E402

__all__ = ["poles_svg", "margins_svg"]

# Text stays text (the browser's font), and ids come from a fixed salt: the same design, the same bytes.
_RC = {"svg.fonttype": "none", "svg.hashsalt": "clutch-gpc-report", "font.size": 9}


def _svg(fig) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    plt.close(fig)
    return buf.getvalue()


def poles_svg(rows: tuple[DelayDesign, ...], title: str) -> str:
    """Closed-loop poles of each row in the z-plane, with the unit circle."""
    with plt.rc_context(_RC):
        fig, ax = plt.subplots(figsize=(4.8, 4.4))
        th = np.linspace(0.0, 2.0 * np.pi, 361)
        ax.plot(np.cos(th), np.sin(th), color="0.6", lw=0.8)
        cmap = plt.get_cmap("viridis")
        for k, r in enumerate(rows):
            p = np.asarray(r.poles or (), dtype=complex)
            ax.plot(p.real, p.imag, "x", color=cmap(k / max(len(rows) - 1, 1)), ms=5, label=f"d = {r.d}")
        ax.set_aspect("equal")
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        ax.set_title(title)
        ax.grid(True, lw=0.3)
        if len(rows) <= 14:
            ax.legend(fontsize=6, ncol=2, loc="lower left")
        return _svg(fig)


def margins_svg(rows: tuple[DelayDesign, ...], title: str) -> str:
    """Gain margin, phase margin and spectral radius over the delay of each row."""
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(3, 1, figsize=(4.8, 5.2), sharex=True)
        d = [r.d for r in rows]
        for ax, values, label in zip(axes, ([r.gain_margin for r in rows], [r.phase_margin_deg for r in rows],
                                            [r.spectral_radius for r in rows]),
                                     ("gain margin", "phase margin [deg]", "spectral radius")):
            ax.plot(d, [np.nan if v is None else v for v in values], "o-", ms=3, lw=1)
            ax.set_ylabel(label)
            ax.grid(True, lw=0.3)
        axes[-1].set_xlabel("delay d [samples]")
        axes[0].set_title(title)
        fig.tight_layout()
        return _svg(fig)
