"""Figures of a stored run, in the spirit of the paper's Figs. 4-6 and 19-25 (matplotlib, PNG).

Built with matplotlib's object API (`Figure` + the Agg canvas, no pyplot), which is safe to use
from the server's threads. Events of the run (gain changes, friction injected, ...) are drawn as
thin vertical lines so a figure shows when a student changed what.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

Arrays = dict[str, np.ndarray]


def _events(ax: Axes, events: Sequence[dict[str, Any]]) -> None:
    for e in events:
        if e.get("kind") in ("load",) or e.get("t", 0.0) <= 0.0:
            continue
        ax.axvline(float(e["t"]), color="0.6", lw=0.8, ls=":")


def _force(fig: Figure, d: Arrays, events: Sequence[dict[str, Any]]) -> None:
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(d["t"], d["lambda"], label=r"$\lambda$ (measured)")
    ax1.plot(d["t"], d["lambda_d"], "--", label=r"$\lambda_d$ (desired)")
    ax1.set_ylabel("contact force [N]")
    ax1.legend(loc="best")
    ax2.plot(d["t"], d["lambda"] - d["lambda_d"], color="C3")
    ax2.set_ylabel(r"$\Delta\lambda$ [N]")
    ax2.set_xlabel("t [s]")
    for ax in (ax1, ax2):
        _events(ax, events)
        ax.grid(alpha=0.3)
    ax1.set_title("Contact force (eq. 15)")


def _tracking(fig: Figure, d: Arrays, events: Sequence[dict[str, Any]]) -> None:
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for i, axis in enumerate("xyz"):
        ax1.plot(d["t"], d["dx"][:, i] * 1e3, label=rf"$\Delta x_{i + 1}$ ({axis})")
    ax1.set_ylabel("position error [mm]")
    ax1.legend(loc="best")
    ax2.plot(d["t"], d["orient_err"], color="C4")
    ax2.set_ylabel(r"angle of $R_d^T R_n$ [rad]")
    ax2.set_xlabel("t [s]")
    for ax in (ax1, ax2):
        _events(ax, events)
        ax.grid(alpha=0.3)
    ax1.set_title(r"Tracking errors $\Delta x = x - x_a$ (eq. 12)")


def _orientation(fig: Figure, d: Arrays, events: Sequence[dict[str, Any]]) -> None:
    ax = fig.subplots()
    for i in range(3, 6):
        ax.plot(d["t"], d["dx"][:, i] * 1e3, label=rf"$\Delta x_{i + 1}$")
    ax.set_ylabel("orientation part of $\\Delta x$ [mrad]")
    ax.set_xlabel("t [s]")
    ax.legend(loc="best")
    _events(ax, events)
    ax.grid(alpha=0.3)
    ax.set_title(r"Orientation error, $\phi_o$ part of $\Delta x$ (eqs. 4, 44)")


def _observer(fig: Figure, d: Arrays, events: Sequence[dict[str, Any]]) -> None:
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for i in range(3):
        ax1.plot(d["t"], d["z"][:, i] * 1e3, label=rf"$z_{i + 1}$")
        ax2.plot(d["t"], d["z"][:, i + 3] * 1e3, label=rf"$z_{i + 4}$")
    ax1.set_ylabel("position part [mm]")
    ax2.set_ylabel("orientation part [mrad]")
    ax2.set_xlabel("t [s]")
    for ax in (ax1, ax2):
        ax.legend(loc="best")
        _events(ax, events)
        ax.grid(alpha=0.3)
    ax1.set_title(r"Observation error $z = x - \hat{x}$ (eq. 13)")


#: The figures a run offers: name -> (what it shows, how to draw it).
FIGURES: dict[str, tuple[str, Callable[[Figure, Arrays, Sequence[dict[str, Any]]], None]]] = {
    "force": ("measured and desired contact force, and their difference", _force),
    "tracking": ("position error (mm) and orientation error angle (rad)", _tracking),
    "orientation": ("orientation part of Delta x (mrad)", _orientation),
    "observer": ("observation error z (mm, mrad)", _observer),
}


def render(name: str, arrays: Arrays, events: Sequence[dict[str, Any]], title: str) -> bytes:
    """The PNG bytes of figure `name` (a key of FIGURES)."""
    _, draw = FIGURES[name]
    fig = Figure(figsize=(8.0, 5.5), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    draw(fig, arrays, events)
    fig.suptitle(title, fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
