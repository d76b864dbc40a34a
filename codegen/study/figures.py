"""Figures in the style of the paper, rendered to PNG bytes (written atomically by the caller)."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["fig4b_pressures", "fig5_valve_clutch", "png_bytes"]

# Fixed metadata keeps the PNG bytes identical from run to run.
_PNG_META = {"Software": None}


def png_bytes(fig) -> bytes:
    """Render a figure to PNG bytes and close it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata=_PNG_META)
    plt.close(fig)
    return buf.getvalue()


def fig4b_pressures(run) -> bytes:
    """P_R and P_L against time, as the paper's Fig. 4b."""
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    axes[0].step(run.t[:-1], run.u, where="post", color="k", lw=1)
    axes[0].set_ylabel("u [V]" if run.input_kind == "voltage" else "i [A]")
    axes[0].set_title(run.description)
    axes[1].plot(run.t, run.states[:, 5] / 1e5, label="P_R (reduced)")
    axes[1].plot(run.t, run.states[:, 6] / 1e5, "--", label="P_L (clutch)")
    axes[1].set_ylabel("pressure [bar]")
    axes[1].set_xlabel("t [s]")
    axes[1].legend(loc="best")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return png_bytes(fig)


def fig5_valve_clutch(run) -> bytes:
    """Plunger displacement, clutch flow and piston displacement, as Fig. 5a–c."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axes[0].plot(run.t, run.states[:, 1] * 1e3)
    axes[0].set_ylabel("x [mm]")
    axes[0].set_title("(a) valve plunger displacement")
    axes[1].plot(run.t, run.Q_L * 1e6)
    axes[1].set_ylabel("Q_L [cm³/s]")
    axes[1].set_title("(b) clutch flow")
    axes[2].plot(run.t, run.states[:, 7] * 1e3)
    axes[2].set_ylabel("x_p [mm]")
    axes[2].set_title("(c) clutch piston displacement")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return png_bytes(fig)
