"""Figures of a stored run, in the spirit of the paper's Figs. 4-6 and 19-25 (matplotlib, PNG, SVG).

Built with matplotlib's object API (`Figure` + the Agg canvas, no pyplot), which is safe to use
from the server's threads. Events of the run (gain changes, friction injected, pauses, ...) are
drawn as thin vertical lines so a figure shows when a student changed what.

A figure is a list of panels, each a list of series computed from the trace's arrays, so the
same description draws one run, two runs overlaid (the paper draws exp1 and exp2 so: friction
against no friction) or their difference a - b. The second run is aligned in time: its series
are interpolated linearly onto the first run's sample times; where the first run's time lies
outside the second's, the difference is undefined and not drawn. In SVG output every line of a
series carries an id (`a-<series>`, `b-<series>` or `diff-<series>`).
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_svg import FigureCanvasSVG
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from sim.spec import SETTINGS
from sim.study.style import COMPARE, EVENT_KINDS_SHOWN, STYLES, event_family, mpl_dash

#: setting name -> its group (which kind of change an event is)
SETTING_GROUPS = {name: s.group for name, s in SETTINGS.items()}

Arrays = dict[str, np.ndarray]
Format = Literal["png", "svg"]


@dataclass(frozen=True)
class Series:
    """One curve: its id, legend label, values from the arrays, colour and line style."""

    key: str
    label: str
    values: Callable[[Arrays], np.ndarray]
    color: str
    style: str = "-"


@dataclass(frozen=True)
class Panel:
    ylabel: str
    series: tuple[Series, ...]
    legend: bool = True


@dataclass(frozen=True)
class FigureSpec:
    description: str
    title: str
    panels: tuple[Panel, ...]


def _col(key: str, i: int, scale: float = 1.0) -> Callable[[Arrays], np.ndarray]:
    return lambda d: np.asarray(d[key])[:, i] * scale


def _scalar(key: str) -> Callable[[Arrays], np.ndarray]:
    return lambda d: np.asarray(d[key])


def _styled(
    quantity: str, values: Callable[[Arrays], np.ndarray], extra: str = "", key: str = ""
) -> Series:
    """A curve of `quantity` as sim.study.style draws it (colour, dash, the paper's symbol)."""
    s = STYLES[quantity]
    return Series(key or quantity, s.tex + extra, values, s.color, mpl_dash(s.dash))


#: The figures a run offers, by name.
FIGURES: dict[str, FigureSpec] = {
    "force": FigureSpec(
        "measured and desired contact force, and their difference",
        "Contact force (eq. 15)",
        (
            Panel(
                "contact force [N]",
                (
                    _styled("lambda", _scalar("lambda"), " (measured)"),
                    _styled("lambda_d", _scalar("lambda_d"), " (desired)"),
                ),
            ),
            Panel(
                r"$\Delta\lambda$ [N]",
                (
                    _styled(
                        "delta_lambda",
                        lambda d: np.asarray(d["lambda"]) - np.asarray(d["lambda_d"]),
                        key="dlambda",
                    ),
                ),
                legend=False,
            ),
        ),
    ),
    "tracking": FigureSpec(
        "position error (mm) and orientation error angle (rad)",
        r"Tracking errors $\Delta x = x - x_a$ (eq. 12)",
        (
            Panel(
                "position error [mm]",
                tuple(
                    _styled(f"dx{i + 1}", _col("dx", i, 1e3), f" ({a})")
                    for i, a in enumerate("xyz")
                ),
            ),
            Panel(
                r"angle of $R_d^T R_n$ [rad]",
                (_styled("orient_err", _scalar("orient_err")),),
                legend=False,
            ),
        ),
    ),
    "orientation": FigureSpec(
        "orientation part of Delta x (mrad)",
        r"Orientation error, $\phi_o$ part of $\Delta x$ (eqs. 4, 44)",
        (
            Panel(
                "orientation part of $\\Delta x$ [mrad]",
                tuple(_styled(f"dx{i + 1}", _col("dx", i, 1e3)) for i in range(3, 6)),
            ),
        ),
    ),
    "observer": FigureSpec(
        "observation error z (mm, mrad)",
        r"Observation error $z = x - \hat{x}$ (eq. 13)",
        (
            Panel(
                "position part [mm]",
                tuple(_styled(f"z{i + 1}", _col("z", i, 1e3)) for i in range(3)),
            ),
            Panel(
                "orientation part [mrad]",
                tuple(_styled(f"z{i + 4}", _col("z", i + 3, 1e3)) for i in range(3)),
            ),
        ),
    ),
}


@dataclass(frozen=True)
class Other:
    """The second run of a comparison: its arrays, events and a short label."""

    arrays: Arrays
    events: Sequence[dict[str, Any]]
    label: str


#: Most points a line of a figure is drawn with: above, each of ENVELOPE_BUCKETS equal runs of
#: samples is drawn by its first, lowest, highest and last sample (an 800 px wide figure shows
#: the same line; sec5's 80 000 samples drew in 2 s a figure, now a tenth of that).
ENVELOPE_BUCKETS = 1000


def envelope(
    t: np.ndarray, y: np.ndarray, buckets: int = ENVELOPE_BUCKETS
) -> tuple[np.ndarray, np.ndarray]:
    """The samples of (t, y) that draw the same line at a figure's resolution: every sample for
    a short line, else the first, lowest, highest and last of each run of samples (a NaN, a gap
    in the line, counts as lowest and highest of its run, so gaps stay)."""
    n = len(y)
    if n <= 4 * buckets:
        return t, y
    k = n // buckets
    m = buckets * k
    rows = np.asarray(y[:m]).reshape(buckets, k)
    start = np.arange(buckets) * k
    keep = np.concatenate(
        [
            start,
            start + np.argmin(rows, axis=1),
            start + np.argmax(rows, axis=1),
            start + k - 1,
            np.arange(m, n),
        ]
    )
    idx = np.unique(keep)
    return t[idx], y[idx]


def aligned(t_a: np.ndarray, t_b: np.ndarray, y_b: np.ndarray) -> np.ndarray:
    """y_b interpolated onto the times t_a (NaN outside t_b's range)."""
    return np.interp(t_a, t_b, y_b, left=np.nan, right=np.nan)


#: Most event lines drawn in one panel: the times are rounded to a 1/MAX_EVENT_LINES of the run
#: first (a line per pixel column at most), so 200 000 imported events cost what 200 do.
MAX_EVENT_LINES = 400


def event_times(events: Sequence[dict[str, Any]], t_end: float | None = None) -> np.ndarray:
    """The distinct times of the events drawn (not the load at t = 0), at most MAX_EVENT_LINES."""
    times = np.array(
        [
            float(e["t"])
            for e in events
            if e.get("kind") != "load" and isinstance(e.get("t"), int | float)
        ],
        dtype=float,
    )
    times = times[np.isfinite(times) & (times > 0.0)]
    if t_end is not None and t_end > 0:
        times = times[times <= t_end]  # beyond the trace: outside the axes anyway
    if len(times) == 0:
        return times
    span = float(t_end) if t_end is not None and t_end > 0 else float(times.max())
    quantum = max(span, 1e-9) / MAX_EVENT_LINES
    return np.unique(np.round(times / quantum)) * quantum if len(times) > 1 else times


def _events(
    ax: Axes,
    events: Sequence[dict[str, Any]],
    t_end: float | None = None,
    alpha: float = 0.9,
) -> list[str]:
    """Each change as a thin vertical line in its kind's colour (sim.study.style); returns the
    kinds drawn."""
    drawn = []
    by_kind: dict[str, list[dict[str, Any]]] = {}
    for e in events:  # each event classified once (an import may hold 200 000)
        fam = event_family(str(e.get("kind", "")), e.get("detail") or {}, SETTING_GROUPS)
        if fam is not None:
            by_kind.setdefault(fam, []).append(e)
    for fam, mark in EVENT_KINDS_SHOWN.items():
        times = event_times(by_kind.get(fam, []), t_end)
        if len(times):  # one collection for all lines (a line each cost minutes for 200 000)
            ax.vlines(
                times, 0, 1, transform=ax.get_xaxis_transform(), colors=mark["color"], lw=0.9,
                alpha=alpha,
            )  # fmt: skip
            drawn.append(fam)
    return drawn


def plain(text: str, limit: int = 200) -> str:
    """Text as matplotlib draws it literally: '$' would start mathtext (an unbalanced one made
    the figure fail), so it is escaped; at most `limit` characters."""
    text = str(text)[:limit]
    return text.replace("$", r"\$")


def draw(
    fig: Figure,
    spec: FigureSpec,
    arrays: Arrays,
    events: Sequence[dict[str, Any]],
    other: Other | None = None,
    diff: bool = False,
    label: str = "a",
) -> None:
    """The panels of `spec` on `fig`: run a, a and b overlaid, or a - b (`diff`)."""
    if diff and other is None:
        raise ValueError("the difference needs a second run")
    axes = fig.subplots(len(spec.panels), 1, sharex=True, squeeze=False)[:, 0]
    t = np.asarray(arrays["t"])
    for ax, panel in zip(axes, spec.panels, strict=True):
        for s in panel.series:
            y = s.values(arrays)
            if diff and other is not None:
                yb = aligned(t, np.asarray(other.arrays["t"]), s.values(other.arrays))
                (line,) = ax.plot(*envelope(t, y - yb), color=s.color, label=f"{s.label}: a - b")
                line.set_gid(f"diff-{s.key}")
                continue
            two = other is not None
            (line,) = ax.plot(
                *envelope(t, y),
                color=s.color,
                ls=s.style,
                lw=1.4,
                label=f"{s.label}, {label}" if two else s.label,
            )
            line.set_gid(f"a-{s.key}")
            if other is not None:  # run b: dotted and lighter (a dash means "desired")
                (line_b,) = ax.plot(
                    *envelope(np.asarray(other.arrays["t"]), s.values(other.arrays)),
                    color=s.color,
                    ls=mpl_dash(COMPARE["dash"]),
                    lw=COMPARE["width"],
                    alpha=COMPARE["alpha"],
                    label=f"{s.label}, {other.label}",
                )
                line_b.set_gid(f"b-{s.key}")
        ax.set_ylabel(panel.ylabel + (" (a - b)" if diff else ""))
        t_end = float(t[-1]) if len(t) else None
        kinds = _events(ax, events, t_end=t_end)
        if other is not None:
            kinds += _events(ax, other.events, t_end=t_end, alpha=0.35)
        if panel.legend or other is not None or kinds:
            handles, _ = ax.get_legend_handles_labels()
            for fam in dict.fromkeys(kinds):  # the marks, labelled once per kind
                mark = EVENT_KINDS_SHOWN[fam]
                handles.append(Line2D([], [], color=mark["color"], lw=0.9, label=mark["label"]))
            ax.legend(handles=handles, loc="best", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    if diff and other is not None:
        axes[0].set_title(f"{spec.title}: difference {label} - {other.label}")
    else:
        axes[0].set_title(spec.title)


def render_formats(
    name: str,
    arrays: Arrays,
    events: Sequence[dict[str, Any]],
    title: str,
    fmts: Sequence[Format] = ("png", "svg"),
    other: Other | None = None,
    diff: bool = False,
    label: str = "a",
) -> dict[Format, bytes]:
    """Figure `name` (a key of FIGURES), of one run or two, in each of `fmts`: drawn once, laid
    out once (the constrained layout of the first format is kept for the others: half the
    cost of rendering each format on its own)."""
    for fmt in fmts:
        if fmt not in ("png", "svg"):
            raise ValueError(f"figures are png or svg, not {fmt!r}")
    fig = Figure(figsize=(8.0, 5.5), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    if other is not None:
        other = Other(other.arrays, other.events, plain(other.label))
    draw(fig, FIGURES[name], arrays, events, other, diff, plain(label))
    fig.suptitle(plain(title, 400), fontsize=10)
    out: dict[Format, bytes] = {}
    for fmt in fmts:
        buf = io.BytesIO()
        if fmt == "svg":
            FigureCanvasSVG(fig)
        else:
            FigureCanvasAgg(fig)
        fig.savefig(buf, format=fmt, metadata={"Date": None} if fmt == "svg" else None)
        out[fmt] = buf.getvalue()
        fig.set_layout_engine("none")  # laid out by the first savefig: keep those positions
    return out


def render(
    name: str,
    arrays: Arrays,
    events: Sequence[dict[str, Any]],
    title: str,
    fmt: Format = "png",
    other: Other | None = None,
    diff: bool = False,
    label: str = "a",
) -> bytes:
    """The PNG or SVG bytes of figure `name` (a key of FIGURES), of one run or two."""
    return render_formats(name, arrays, events, title, (fmt,), other, diff, label)[fmt]
