"""The paper's figures from lab Traces: Figs. 4-9, 11-13, 15-17 (Section 4), 19-25 (Section 5).

    from sim.study.figures import tracking_figure, save
    fig = tracking_figure([Series(tr1, "friction", "-"), Series(tr2, "no friction", ":")],
                          "Fig. 4 (lab): Experiments 1 and 2, tracking error")
    save(fig, "out/figures", "fig04")          # fig04.png (dpi 120) and fig04.svg

Each function returns a matplotlib `Figure` built with the object API (`Figure` and the Agg
canvas, never pyplot), so it is safe in threads and needs no display. matplotlib is imported
lazily, inside the functions, so that `import sim.study.figures` costs nothing and sim stays light.

Layouts (the OCR text has the captions, not the images; the arrangement is the lab's reading):
- six-entry vectors (Delta x, z, Delta x dot, z dot): 3 rows x 2 columns, the position part
  (entries 1-3, x y z of the base frame, mm or mm/s) on the left and the orientation part
  (entries 4-6, phi_o, rad or rad/s) on the right;
- force figures with (a)-(d): (a) desired (dashed) versus real force over the whole run,
  (b) the same in the window the paper opens (5.5 s to 6.5 s in Experiments 1, 2 and 5, its
  counterpart 16.5 s to 19.5 s in the three times slower Experiment 3), (c) and (d) the force
  error Delta lambda likewise. Figs. 9 and 17 have (a)-(d) with a single experiment, which only
  a window explains; Figs. 13 and 21 have (a) force and (b) error;
- Fig. 24: the nine entries of dR_n = 0R_d^T 0R_n in a 3 x 3 grid (column j is d x_n, d y_n,
  d z_n); Fig. 25: the nine entries of 0R_n (solid) against 0R_d (dashed).

A run that diverged is drawn up to its last sample; a red line marks the divergence time, the
rest of the run's time axis is shaded and the legend says "diverged at t = ... s". The y range
is taken from the part of the run before the blow-up (the last 0.3 s before the divergence are
left out), so that what the run did while it was healthy stays readable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sim.study.measure import BLOWUP_MARGIN, divergence_reason, divergence_time
from sim.study.style import STYLES, mpl_dash

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from sim.engine.runner import Trace

DPI = 120  # PNG resolution (slides)
MAX_POINTS = 2400  # per line after min/max decimation (keeps the peaks, keeps SVGs small)
DIVERGED_COLOR = "#c0392b"

SIX_LABELS_POS = (r"$\Delta x_1$ (x)", r"$\Delta x_2$ (y)", r"$\Delta x_3$ (z)")
SIX_LABELS_ORI = (r"$\Delta x_4$", r"$\Delta x_5$", r"$\Delta x_6$")


@dataclass(frozen=True)
class Series:
    """One run in a figure: the trace, its legend label, line style and colour."""

    trace: Trace
    label: str
    style: str = "-"
    color: str = "C0"
    time_scale: float = 1.0  # divide t by this (e.g. 3 to lay Experiment 3 over Experiment 1)

    @property
    def t(self) -> np.ndarray:
        return self.trace.data["t"] / self.time_scale

    @property
    def diverged_at(self) -> float | None:
        return divergence_time(self.trace)


def _new_figure(rows: int, cols: int, size: tuple[float, float], **kw: Any) -> tuple[Any, Any]:
    """A Figure on the Agg canvas with fixed margins (faster than constrained layout)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    w, h = size
    fig.subplots_adjust(
        left=0.85 / w,
        right=1.0 - 0.2 / w,
        bottom=0.55 / h,
        top=1.0 - 0.8 / h,
        wspace=0.42 if cols > 2 else 0.26,
        hspace=(0.16 if kw.get("sharex") else 0.42) if rows > 1 else 0.2,
    )
    return fig, axes


def save(fig: Figure, out_dir: Path | str, stem: str, svg: bool = True) -> list[Path]:
    """Write stem.png (dpi 120, 128-colour palette) and, if svg, stem.svg; return the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{stem}.png"]
    fig.savefig(paths[0], dpi=DPI)
    _compact_png(paths[0])
    if svg:
        paths.append(out / f"{stem}.svg")
        fig.savefig(paths[1])
    return paths


def _compact_png(path: Path) -> None:
    """Re-save with a 128-colour palette (a third of the size; lines and text look the same)."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - matplotlib depends on Pillow
        return
    with Image.open(path) as im:
        rgb = im.convert("RGB")
    q = rgb.quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    q.save(path, optimize=True)


# --- helpers ----------------------------------------------------------------------------------
def decimate(t: np.ndarray, y: np.ndarray, n: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """At most about n points: per bucket the min and the max in time order (peaks survive)."""
    m = len(t)
    if m <= n:
        return t, y
    buckets = max(1, n // 2)
    size = -(-m // buckets)  # ceil
    pad = buckets * size - m
    yy = np.concatenate((np.asarray(y, dtype=float), np.full(pad, np.nan))).reshape(buckets, size)
    finite = np.isfinite(yy)
    lo = np.where(finite, yy, np.inf).argmin(axis=1)
    hi = np.where(finite, yy, -np.inf).argmax(axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    base = np.arange(buckets) * size
    idx = np.stack((base + first, base + second), axis=1).ravel()
    idx = np.minimum(idx, m - 1)
    return t[idx], np.asarray(y)[idx]


def _healthy(s: Series) -> np.ndarray:
    """Mask of the samples used for the y range (before the blow-up of a diverged run)."""
    t = s.t
    td = s.diverged_at
    mask = np.ones(len(t), dtype=bool)
    if td is not None:
        cut = td / s.time_scale - BLOWUP_MARGIN
        mask = t < cut
        if not np.any(mask):  # diverged almost at once: keep the first half
            mask = np.arange(len(t)) < max(1, len(t) // 2)
    return mask


def _sym_limit(values: Sequence[np.ndarray], floor: float, robust: bool = False) -> float:
    """1.15 x the largest |value|; robust (diverged runs): at most 2 x the 98th percentile."""
    peak = 0.0
    for v in values:
        v = np.abs(v[np.isfinite(v)])
        if v.size:
            top = float(np.max(v))
            if robust:
                top = min(top, 2.0 * float(np.percentile(v, 98.0)) / 1.15)
            peak = max(peak, top)
    return max(peak * 1.15, floor)


def _any_diverged(series: Sequence[Series]) -> bool:
    return any(s.diverged_at is not None for s in series)


def _t_end(series: Sequence[Series], t_end: float | None) -> float:
    if t_end is not None:
        return t_end
    ends = [
        float(s.trace.settings.get("duration", s.t[-1] if len(s.t) else 1.0)) / s.time_scale
        for s in series
    ]
    return max(ends) if ends else 1.0


def _mark_divergence(ax: Axes, series: Sequence[Series], t_end: float) -> None:
    """A red line at each divergence and the rest of the time axis shaded (legend: the time)."""
    for s in series:
        td = s.diverged_at
        if td is None:
            continue
        td = td / s.time_scale
        ax.axvline(td, color=DIVERGED_COLOR, lw=1.0, ls=s.style)
        ax.axvspan(td, max(t_end, td), color=DIVERGED_COLOR, alpha=0.06, lw=0)


def _legend_label(s: Series) -> str:
    td = s.diverged_at
    return s.label if td is None else f"{s.label} (diverged at t = {td / s.time_scale:.2f} s)"


def _plot(ax: Axes, s: Series, y: np.ndarray, label: str | None = None, **kw: Any) -> None:
    t, yy = decimate(s.t, y)
    kw.setdefault("color", s.color)
    kw.setdefault("ls", s.style)
    kw.setdefault("lw", 1.0)
    ax.plot(t, yy, label=label, **kw)


def _finish_axes(ax: Axes, t_end: float, xlabel: bool) -> None:
    ax.set_xlim(0.0, t_end)
    ax.grid(alpha=0.3)
    if xlabel:
        ax.set_xlabel("t [s]")


# --- six-entry vectors: Delta x, z, Delta x dot, z dot ------------------------------------------
_SIX = {
    # key: (symbol, position unit and factor, orientation unit, description)
    "dx": (r"\Delta x", "mm", 1e3, "rad"),
    "z": (r"z", "mm", 1e3, "rad"),
    "dxdot": (r"\Delta \dot x", "mm/s", 1e3, "rad/s"),
    "zdot": (r"\dot z", "mm/s", 1e3, "rad/s"),
}

Limits = list[float]  # six symmetric y limits, in the plotted units


def six_limits(series: Sequence[Series], key: str) -> Limits:
    """Symmetric y limits of the six subplots from the healthy part of every run."""
    _, _, factor, _ = _SIX[key]
    limits = []
    for i in range(6):
        f = factor if i < 3 else 1.0
        vals = [s.trace.data[key][_healthy(s), i] * f for s in series]
        limits.append(_sym_limit(vals, floor=1e-3 if i < 3 else 1e-5, robust=_any_diverged(series)))
    return limits


def six_figure(
    series: Sequence[Series],
    key: str,
    title: str,
    limits: Limits | None = None,
    t_end: float | None = None,
    note: str | None = None,
) -> Figure:
    """Six subplots of Delta x, z, Delta x dot or z dot (key 'dx', 'z', 'dxdot', 'zdot')."""
    sym, pos_unit, factor, ori_unit = _SIX[key]
    t_end = _t_end(series, t_end)
    lims = six_limits(series, key) if limits is None else list(limits)
    fig, axes = _new_figure(3, 2, (10.0, 7.2), sharex=True)
    for i in range(6):
        row, col = (i, 0) if i < 3 else (i - 3, 1)
        ax = axes[row][col]
        f = factor if i < 3 else 1.0
        for s in series:
            _plot(ax, s, s.trace.data[key][:, i] * f, label=_legend_label(s))
        ax.set_ylim(-lims[i], lims[i])
        unit = pos_unit if i < 3 else ori_unit
        axis = "xyz"[i] if i < 3 else None
        name = rf"${sym}_{i + 1}$" + (f" ({axis})" if axis else "")
        ax.set_ylabel(f"{name} [{unit}]")
        _mark_divergence(ax, series, t_end)
        _finish_axes(ax, t_end, xlabel=(row == 2))
    if len(series) > 1 or _any_diverged(series):
        axes[0][1].legend(loc="upper right", fontsize=7)
    axes[0][0].set_title("position part", fontsize=9)
    axes[0][1].set_title(r"orientation part ($\phi_o$)", fontsize=9)
    _suptitle(fig, title, note)
    return fig


def _suptitle(fig: Figure, title: str, note: str | None) -> None:
    fig.suptitle(title if not note else f"{title}\n{note}", fontsize=10)


# --- force figures ------------------------------------------------------------------------------
START_SKIP = 0.03  # the first 3 % of a run are left out of the y ranges of force figures


def _later(s: Series, t_end: float) -> np.ndarray:
    return _healthy(s) & (s.t >= START_SKIP * t_end)


def _force_limits(series: Sequence[Series], t_end: float) -> tuple[tuple[float, float], float]:
    """y ranges of force and force error: the healthy samples after the start transient."""
    robust = _any_diverged(series)
    lam = np.concatenate([s.trace.data["lambda"][_later(s, t_end)] for s in series])
    lam = lam[np.isfinite(lam)]
    lam_d = np.concatenate([s.trace.data["lambda_d"] for s in series])
    lam_hi = float(np.max(lam_d)) if lam_d.size else 1.0
    lam_lo = 0.0
    if lam.size:
        top, bottom = float(np.max(lam)), float(np.min(lam))
        if robust:  # clip the blow-up at 2 x the 98th (2nd) percentile
            top = min(top, 2.0 * float(np.percentile(lam, 98.0)))
            bottom = max(bottom, 2.0 * float(np.percentile(lam, 2.0)))
        lam_hi, lam_lo = max(lam_hi, top), min(lam_lo, bottom)
    errs = [(s.trace.data["lambda"] - s.trace.data["lambda_d"])[_later(s, t_end)] for s in series]
    return (lam_lo * 1.1, max(lam_hi * 1.15, 1.0)), _sym_limit(errs, floor=0.05, robust=robust)


def _note_clipped(
    ax: Axes, series: Sequence[Series], values: str, limit: float, unit: str = "N"
) -> None:
    """Say so when the start transient goes beyond the y range."""
    peak = 0.0
    for s in series:
        d = s.trace.data
        v = d["lambda"] - d["lambda_d"] if values == "error" else d["lambda"]
        v = np.abs(v[_healthy(s)])
        v = v[np.isfinite(v)]
        if v.size:
            peak = max(peak, float(np.max(v)))
    if peak > limit * 1.001:
        ax.text(
            0.99,
            0.03,
            f"start transient up to {peak:.3g} {unit}: clipped",
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=7,
            color="0.35",
        )


def _force_panels(
    ax_f: Axes,
    ax_e: Axes,
    series: Sequence[Series],
    window: tuple[float, float] | None,
    t_end: float,
    flim: tuple[float, float],
    elim: float,
    tag: str,
    desired: bool = True,
) -> None:
    lo, hi = (0.0, t_end) if window is None else window
    first = series[0]
    if desired:
        _plot(
            ax_f,
            first,
            first.trace.data["lambda_d"],
            label=STYLES["lambda_d"].tex + " (desired)",
            color=STYLES["lambda_d"].color,  # the lab's one look (sim.study.style)
            ls=mpl_dash(STYLES["lambda_d"].dash),
            lw=1.0,
        )
    for s in series:
        d = s.trace.data
        _plot(ax_f, s, d["lambda"], label=_legend_label(s))
        _plot(ax_e, s, d["lambda"] - d["lambda_d"], label=_legend_label(s))
    ax_f.set_ylim(*flim)
    ax_e.set_ylim(-elim, elim)
    ax_f.set_ylabel(r"$\lambda$ [N]")
    ax_e.set_ylabel(r"$\Delta\lambda$ [N]")
    for ax in (ax_f, ax_e):
        _mark_divergence(ax, series, t_end)
        ax.set_xlim(lo, hi)
        ax.grid(alpha=0.3)
        ax.set_xlabel("t [s]")
    if window is None:
        _note_clipped(ax_f, series, "force", flim[1])
        _note_clipped(ax_e, series, "error", elim)
    if window is not None:
        vals = []
        for s in series:
            m = (s.t >= lo) & (s.t <= hi) & _healthy(s)
            vals += [s.trace.data["lambda"][m], s.trace.data["lambda_d"][m]]
        vals = [v[np.isfinite(v)] for v in vals if v.size]
        if vals:
            a, b = min(float(np.min(v)) for v in vals), max(float(np.max(v)) for v in vals)
            pad = max(0.5, 0.15 * (b - a))
            ax_f.set_ylim(a - pad, b + pad)
        gone = [
            f"{s.label}: no data (diverged at t = {s.diverged_at / s.time_scale:.2f} s)"
            for s in series
            if s.diverged_at is not None and s.diverged_at / s.time_scale < lo
        ]
        if gone:
            for ax in (ax_f, ax_e):
                ax.text(
                    0.5,
                    0.5,
                    "\n".join(gone),
                    transform=ax.transAxes,
                    ha="center",
                    va="center",
                    fontsize=8,
                    color=DIVERGED_COLOR,
                )
        # the window's own error range, if the run was healthy there
        vals = []
        for s in series:
            m = (s.t >= lo) & (s.t <= hi) & _healthy(s)
            vals.append((s.trace.data["lambda"] - s.trace.data["lambda_d"])[m])
        if any(v.size for v in vals):
            wl = _sym_limit(vals, floor=0.05)
            ax_e.set_ylim(-wl, wl)
    ax_f.set_title(f"({tag[0]})", fontsize=9, loc="left")
    ax_e.set_title(f"({tag[1]})", fontsize=9, loc="left")


def force_figure(
    series: Sequence[Series],
    title: str,
    window: tuple[float, float] | None = None,
    t_end: float | None = None,
    note: str | None = None,
) -> Figure:
    """Desired (dashed) versus real force and the force error Delta lambda.

    With a window: (a) force, (b) force in the window, (c) error, (d) error in the window (a 2 x 2
    grid, as Figs. 6, 9 and 17). Without: (a) force, (b) error (Figs. 13 and 21).
    """
    t_end = _t_end(series, t_end)
    flim, elim = _force_limits(series, t_end)
    if window is None:
        fig, axes = _new_figure(2, 1, (9.0, 6.0))
        _force_panels(axes[0][0], axes[1][0], series, None, t_end, flim, elim, "ab")
        axes[0][0].legend(loc="upper right", fontsize=7)
    else:
        fig, axes = _new_figure(2, 2, (11.0, 6.6))
        _force_panels(axes[0][0], axes[1][0], series, None, t_end, flim, elim, "ac")
        _force_panels(axes[0][1], axes[1][1], series, window, t_end, flim, elim, "bd")
        axes[0][0].legend(loc="upper right", fontsize=7)
        for ax in (axes[0][0], axes[1][0]):
            ax.axvspan(window[0], window[1], color="0.5", alpha=0.12, lw=0)
    _suptitle(fig, title, note)
    return fig


# --- Section 5: orientation matrices ------------------------------------------------------------
def rotation_grid_figure(
    series: Sequence[Series],
    title: str,
    key: str = "dR",
    reference: Series | None = None,
    reference_key: str = "Rd",
    note: str | None = None,
    t_end: float | None = None,
) -> Figure:
    """The nine entries of a rotation matrix (3 x 3 grid, entry (i, j) in row i, column j).

    key 'dR' (Fig. 24: dR_n), or 'Rn' with reference key 'Rd' drawn dashed (Fig. 25).
    """
    t_end = _t_end(series, t_end)
    fig, axes = _new_figure(3, 3, (10.0, 7.2), sharex=True)
    names = {"dR": r"{}^d R_n", "Rn": r"{}^0 R_n", "Rd": r"{}^0 R_d"}
    for i in range(3):
        for j in range(3):
            ax = axes[i][j]
            k = 3 * i + j
            for s in series:
                kw = {"lw": 2.4, "alpha": 0.75} if reference is not None else {}
                _plot(ax, s, s.trace.data[key][:, k], label=_legend_label(s), **kw)
            if reference is not None:
                _plot(
                    ax,
                    reference,
                    reference.trace.data[reference_key][:, k],
                    label=f"${names[reference_key]}$",
                    color="k",
                    ls="--",
                    lw=1.0,
                )
            ax.set_ylim(-1.1, 1.1)
            sym = names[key] if reference is None else r"{}^0 R"
            ax.set_ylabel(rf"$({sym})_{{{i + 1}{j + 1}}}$")
            _mark_divergence(ax, series, t_end)
            _finish_axes(ax, t_end, xlabel=(i == 2))
    cols = ("x", "y", "z")
    sup = "d" if key == "dR" else "0"
    for j in range(3):
        axes[0][j].set_title(rf"column {j + 1}: ${{}}^{sup} {cols[j]}_n$", fontsize=9)
    if reference is not None:
        axes[0][2].legend(loc="lower right", fontsize=7)
    _suptitle(fig, title, note)
    return fig


# --- comparisons of controllers (baselines) ----------------------------------------------------
def comparison_figure(
    series: Sequence[Series],
    title: str,
    note: str | None = None,
    t_end: float | None = None,
    log_position: bool = True,
) -> Figure:
    """|Delta p| [mm], orientation error [rad] and Delta lambda [N] of several runs."""
    t_end = _t_end(series, t_end)
    fig, axes = _new_figure(3, 1, (9.0, 7.6), sharex=True)
    ax_p, ax_o, ax_f = axes[0][0], axes[1][0], axes[2][0]
    for s in series:
        d = s.trace.data
        pos = np.linalg.norm(d["dx"][:, :3], axis=1) * 1e3
        _plot(ax_p, s, np.maximum(pos, 1e-6) if log_position else pos, label=_legend_label(s))
        _plot(ax_o, s, d["orient_err"], label=_legend_label(s))
        _plot(ax_f, s, d["lambda"] - d["lambda_d"], label=_legend_label(s))
    if log_position:
        ax_p.set_yscale("log")
        vals = [np.linalg.norm(s.trace.data["dx"][_healthy(s), :3], axis=1) * 1e3 for s in series]
        hi = _sym_limit(vals, floor=1e-3) * 3.0
        ax_p.set_ylim(1e-4, hi)
    ax_p.set_ylabel(r"$|\Delta p|$ [mm]")
    ax_o.set_ylabel(r"angle of ${}^d R_n$ [rad]")
    ax_f.set_ylabel(r"$\Delta\lambda$ [N]")

    # y ranges without the first 2 % of the run (the start transient would flatten the rest)
    def later(s: Series) -> np.ndarray:
        return _healthy(s) & (s.t >= 0.02 * t_end)

    ax_o.set_ylim(0.0, _sym_limit([s.trace.data["orient_err"][later(s)] for s in series], 1e-4))
    elim = _sym_limit(
        [(s.trace.data["lambda"] - s.trace.data["lambda_d"])[later(s)] for s in series], 0.05
    )
    ax_f.set_ylim(-elim, elim)
    for k, ax in enumerate((ax_p, ax_o, ax_f)):
        _mark_divergence(ax, series, t_end)
        _finish_axes(ax, t_end, xlabel=(k == 2))
    ax_p.legend(loc="lower right", fontsize=7)
    _suptitle(fig, title, note)
    return fig


# --- the sampling-time sweep -------------------------------------------------------------------
def sweep_figure(rows: Sequence[dict[str, Any]], title: str, note: str | None = None) -> Figure:
    """Best reachable force and position error against T (log axes); diverged T marked.

    rows: dicts with T [s], status ('finished'/'diverged'), diverged_at, force_p90 [N],
    position_p90 [m], and optionally best_force_p90, best_position_p90 (the best of every
    candidate tried at that T, each for its own metric).
    """
    fig, axes = _new_figure(1, 2, (11.0, 4.6))
    ax_f, ax_p = axes[0][0], axes[0][1]
    for ax, key, best_key, scale, unit, name in (
        (ax_f, "force_p90", "best_force_p90", 1.0, "N", r"$|\Delta\lambda|$, 90th percentile"),
        (ax_p, "position_p90", "best_position_p90", 1e3, "mm", r"$|\Delta p|$, 90th percentile"),
    ):
        ok = [r for r in rows if r["status"] == "finished" and math.isfinite(r[key])]
        bad = [r for r in rows if r not in ok]
        if ok:
            Ts = [r["T"] * 1e3 for r in ok]
            ax.plot(
                Ts, [r[key] * scale for r in ok], "o-", color="C0", label="chosen gains, whole path"
            )
            best = [
                (r["T"] * 1e3, r[best_key] * scale)
                for r in ok
                if math.isfinite(r.get(best_key, math.nan))
            ]
            if best:
                ax.plot(
                    *zip(*best, strict=True),
                    "s:",
                    color="C2",
                    ms=4,
                    lw=1.0,
                    label="best candidate for this metric alone",
                )
        ax.set_xscale("log")
        ax.set_yscale("log")
        if bad:
            y_top = ax.get_ylim()[1] if ok else 1.0
            for r in bad:
                ax.plot([r["T"] * 1e3], [y_top], "x", color=DIVERGED_COLOR, ms=9, mew=2)
                td = r.get("diverged_at")
                ax.annotate(
                    "diverged" + (f"\nt = {td:.2f} s" if td is not None else ""),
                    (r["T"] * 1e3, y_top),
                    textcoords="offset points",
                    xytext=(0, -22),
                    ha="center",
                    fontsize=7,
                    color=DIVERGED_COLOR,
                )
        ticks = sorted({r["T"] * 1e3 for r in rows})
        ax.set_xticks(ticks, [f"{x:g}" for x in ticks])
        from matplotlib.ticker import FuncFormatter, NullFormatter

        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("sampling time T [ms]")
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3, which="both")
        ax.invert_xaxis()
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=7)
    _suptitle(fig, title, note)
    return fig


__all__ = [
    "DPI",
    "Series",
    "comparison_figure",
    "decimate",
    "divergence_reason",
    "divergence_time",
    "force_figure",
    "rotation_grid_figure",
    "save",
    "six_figure",
    "six_limits",
    "sweep_figure",
]
