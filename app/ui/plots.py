"""The plots of one client, in their own panel beside the scene: live traces, replay, more tabs.

The panel is a viser dockable panel (docked at the left of the scene, the control panel at its
right; the user can resize it, float it or minimise it). Its tabs group the plots of
sim.study.style.PLOTS:
"Force & position" first (λ and λ_d, Δλ, Δx₁₋₃: what a student watches together with the arm),
then "Friction" (|f_t|, f_n, μλ), "Orientation & observer" (Δx₄₋₆, z). Another view may add a
tab of its own (`tab(label)`). Every plot takes its colours, dashes and labels from
sim.study.style, marks each change of the run with a vertical line in the colour of its kind,
and has its y axis set here: the steady state (the default: a start spike does not flatten the
error) or fit all, as the Axes choice says.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import viser

from app.ui.send import seed_hints, set_uplot_data
from app.ui.text import md_text, plain_text
from sim.engine.runner import Event
from sim.spec import SETTINGS
from sim.study.style import (
    AXES_CHOICES,
    AXES_STEADY,
    COMPARE,
    EVENT_KINDS_SHOWN,
    PLOT_BY_KEY,
    STYLES,
    axis_range,
    event_family,
    event_text,
    nice_range,
    with_marks,
)

#: Height of one plot's drawing area [px]: three of them, their titles and legends fit in the
#: panel beside the scene at 1366 x 768.
PLOT_HEIGHT = 134
#: Width of the plots' panel [px] at first (the user may drag its edge).
PANEL_WIDTH = 480
#: Width of the control panel [px] beside them.
CONTROL_WIDTH = 360
#: The tabs of the plots' panel and the plots of each (keys of sim.study.style.PLOTS).
TABS: dict[str, tuple[str, ...]] = {
    "Force & position": ("force", "dlam", "dxp"),
    "Friction": ("friction", "force"),
    "Orientation & observer": ("dxo", "z"),
}
#: uPlot scales: x is seconds, not a date, and follows the data (a fixed-tuple x range makes
#: viser 1.1.1 pin the x axis to the first data: the window would not move); y is set here.
X_SCALE: Any = {"time": False, "auto": True}
T_SERIES: Any = {"label": "t [s]"}
GROUPS = {name: s.group for name, s in SETTINGS.items()}
#: Legends name the lines only (no values: one row, the plot keeps its height).
LEGEND: Any = {"live": False}


def y_scales(lo: float, hi: float) -> Any:
    """uPlot scales: x follows the data, y is [lo, hi] (viser keeps a y tuple range fixed)."""
    return {"x": X_SCALE, "y": {"auto": False, "range": [lo, hi]}}


def series_style(
    key: str, label: str | None = None, compare: bool = False, factor: float = 1.0
) -> Any:
    """The uPlot series of quantity `key` (sim.study.style), its label made inert; its width
    times `factor` (projector mode: PROJECTOR_WIDTH)."""
    s = STYLES[key]
    out: dict[str, Any] = {"label": plain_text(label or s.legend), "stroke": s.color}
    out["width"] = s.width * factor
    if s.dash:
        out["dash"] = [d * factor for d in s.dash]
    if compare:
        out.update(
            dash=[d * factor for d in COMPARE["dash"]],
            width=COMPARE["width"] * factor,
            alpha=COMPARE["alpha"],
        )
    return out


def mark_series(factor: float = 1.0) -> list[Any]:
    """One series per kind of change: thin vertical lines, in the kind's colour."""
    return [
        {
            "label": plain_text(m["label"]),
            "stroke": m["color"],
            "width": MARK_WIDTH * factor,
            "points": {"show": False},
        }
        for m in EVENT_KINDS_SHOWN.values()
    ]


#: uPlot's axis type (12 px) and the room its ticks take [px], at factor 1.
AXIS_FONT_PX = 12
AXIS_SIZE = {"x": 30, "y": 50}
MARK_WIDTH = 1.2


def axes_style(factor: float = 1.0) -> Any:
    """uPlot's axes: None (its own) at factor 1, else type and tick room times `factor`."""
    if factor == 1.0:
        return None
    font = f"{round(AXIS_FONT_PX * factor)}px system-ui, sans-serif"
    return tuple({"font": font, "size": round(AXIS_SIZE[a] * factor)} for a in ("x", "y"))


def marks_of(events: Sequence[Event]) -> list[tuple[float, str]]:
    """(t, family) of the events that are marked."""
    out = []
    for e in events:
        fam = event_family(e.kind, e.detail, GROUPS)
        if fam is not None:
            out.append((float(e.t), fam))
    return out


def marks_md(events: Sequence[Event], limit: int = 8) -> str:
    """The changes marked on the plots, newest last, as a short list."""
    shown = [e for e in events if event_family(e.kind, e.detail, GROUPS) is not None][-limit:]
    if not shown:
        return ""
    lines = []
    for e in shown:
        fam = event_family(e.kind, e.detail, GROUPS) or "run"
        color = EVENT_KINDS_SHOWN[fam]["color"]
        text = md_text(event_text(e.kind, e.detail), 120)
        lines.append(f"<span style='color:{color}'>┃</span> t = {e.t:.2f} s · {text}")
    return "**Changes marked on the plots**  \n" + "  \n".join(lines)


class Plot:
    """One uPlot of sim.study.style.PLOTS: its series, marks and y range."""

    def __init__(
        self, gui: viser.GuiApi, key: str, container: Any = None, suffix: str = ""
    ) -> None:
        self.spec = PLOT_BY_KEY[key]
        self.gui, self.container, self.suffix = gui, container, suffix
        self.range: tuple[float, float] | None = None
        self.factor = 1.0  # line widths and axis type (projector mode: PROJECTOR_WIDTH)
        #: The data last sent (None: the placeholder): an unchanged frame sends nothing.
        self._shown: tuple[np.ndarray, ...] | None = None
        self.handle = self._make(-1.0, 1.0, inside=True)  # made inside its tab's `with`

    def _make(
        self,
        lo: float,
        hi: float,
        order: float | None = None,
        inside: bool = False,
        data: tuple[np.ndarray, ...] | None = None,
    ) -> viser.GuiUplotHandle:
        """A new chart with y range [lo, hi], showing `data` (None: the placeholder)."""
        n = len(self.spec.quantities)
        nan = np.full(2, np.nan)
        args: Any = dict(
            title=self.spec.title + self.suffix,
            scales=y_scales(lo, hi),
            axes=axes_style(self.factor),
            height=PLOT_HEIGHT,
            legend=LEGEND,
            padding=(10, 20, 0, 0),  # room for the top tick's label
            order=order,
        )
        if data is None:
            data = (np.array([0.0, 1.0]), *((np.zeros(2),) * n), *((nan,) * len(EVENT_KINDS_SHOWN)))
        f = self.factor
        series = (
            T_SERIES,
            *(series_style(q, factor=f) for q in self.spec.quantities),
            *mark_series(f),
        )
        if self.container is None or inside:
            return seed_hints(self.gui.add_uplot(data, series, **args))
        with self.container:
            return seed_hints(self.gui.add_uplot(data, series, **args))

    def _new_range(self, lo: float, hi: float, data: tuple[np.ndarray, ...] | None = None) -> None:
        """A new y range: a new chart in the old one's place, made with its data (one message,
        not a placeholder and then the data). (Changing a chart's scales makes the page
        re-create it, and viser 1.1.1 then carries the old chart's x window over to the new
        data: the time axis ran to 16 s for 3 s of data. A new chart starts clean.)"""
        old = self.handle
        self.handle = self._make(lo, hi, order=old.order, data=data)
        self.handle.visible = old.visible
        old.remove()
        self._shown = data

    def set_factor(self, factor: float) -> None:
        """Line widths and axis type times `factor` from now on: a new chart (as a new range)."""
        if factor != self.factor:
            self.factor = factor
            self._new_range(*(self.range or (-1.0, 1.0)))

    def show(
        self,
        t: np.ndarray,
        series: Mapping[str, np.ndarray],
        marks: list[tuple[float, str]],
        mode: str,
        memo: dict[Any, Any] | None = None,
    ) -> None:
        """Draw the series over t with the marks. `memo` (one per frame) shares the work of
        plots of the same quantities (the force plot is in two tabs)."""
        memo = {} if memo is None else memo
        key = self.spec.key
        if (key, mode) not in memo:
            ys = [series[q] for q in self.spec.quantities]
            memo[key, mode] = (ys, axis_range(t, ys, mode))
        ys, (lo, hi) = memo[key, mode]
        cur = self.range
        # A new range re-creates the chart in the page: kept while the data fit in it and
        # fill at least a third of it.
        new = cur is None or lo < cur[0] or hi > cur[1] or (cur[1] - cur[0]) > 3.0 * (hi - lo)
        if new:
            self.range = nice_range(lo, hi)
        lo, hi = self.range  # type: ignore[misc]
        if (key, lo, hi) not in memo:
            x, ys2, m = with_marks(t, ys, marks, lo, hi)
            memo[key, lo, hi] = (x, *ys2, *m.values())
        data = memo[key, lo, hi]
        if new:
            self._new_range(lo, hi, data)
        elif not same_data(data, self._shown):
            set_uplot_data(self.handle, data)
            self._shown = data

    def clear(self) -> None:
        nan = np.full(2, np.nan)
        self.handle.data = (
            np.array([0.0, 1.0]),
            *((np.zeros(2),) * len(self.spec.quantities)),
            *((nan,) * len(EVENT_KINDS_SHOWN)),
        )
        self._shown = None


_memo: tuple[Any, dict[Any, Any]] = (None, {})


def frame_memo(window: Any) -> dict[Any, Any]:
    """The charts' memo of one snapshot window (Plot.show's ranges and data), shared by every
    panel that shows it: a lecture's viewers show the same snapshots, whose charts were
    computed once per viewer (docs/performance.md). The newest window's only; the window is
    kept with it, so that its identity stays its own."""
    global _memo
    held, memo = _memo
    if held is not window:
        memo = {}
        _memo = (window, memo)  # one assignment: a thread sees the old pair or the new one
    return memo


def same_data(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...] | None) -> bool:
    """The same chart data (each series the same object or equal, NaN equal to NaN)."""
    if b is None or len(a) != len(b):
        return False
    return all(x is y or (x.shape == y.shape and np.array_equal(x, y, equal_nan=True))
               for x, y in zip(a, b, strict=True))  # fmt: skip


class PlotsPanel:
    """The plots' panel of one client: live plots in tabs, the replay's plots, an Axes choice."""

    def __init__(self, client: viser.ClientHandle) -> None:
        gui = client.gui
        self.gui = gui
        # plots | scene | controls: viser docks each panel at the outer side of its edge
        self.panel = gui.add_panel()
        self.panel.dock_left()
        self.panel.set_width(PANEL_WIDTH)
        gui.main_panel.dock_right()
        gui.main_panel.set_width(CONTROL_WIDTH)
        self.mode = AXES_STEADY
        self.factor = 1.0  # projector mode: PROJECTOR_WIDTH
        self.on_mode: Callable[[], None] | None = None  # draw again with the new axes
        self.axes: list[viser.GuiDropdownHandle[str]] = []
        self.plots: dict[str, list[Plot]] = {}
        self.events_md: list[viser.GuiMarkdownHandle] = []
        self.tabs: dict[str, viser.GuiTabHandle] = {}
        self.live: list[Plot] = []
        #: The events last marked, their marks and their list (marks_of, marks_md).
        self._marks: tuple[tuple[Event, ...], list[tuple[float, str]], str] = ((), [], "")
        for label, keys in TABS.items():
            with self.tab(label):
                if label == next(iter(TABS)):
                    # the replay's plots go first in the first tab (shown while replaying)
                    self.replay_box = gui.add_folder("Replay", visible=False)
                self._axes_choice(gui)
                for key in keys:
                    plot = Plot(gui, key, self.tabs[label])
                    self.live.append(plot)
                    self.plots.setdefault(key, []).append(plot)
                self.events_md.append(gui.add_markdown(""))

    def tab(self, label: str, icon: Any = None) -> viser.GuiTabHandle:
        """The tab `label` of the plots' panel (made on first use): `with plots.tab("..."):`."""
        if label not in self.tabs:
            self.tabs[label] = self.panel.add_tab(label, icon)
        return self.tabs[label]

    def _axes_choice(self, gui: viser.GuiApi) -> None:
        box = gui.add_dropdown(
            "y axes",
            AXES_CHOICES,
            initial_value=self.mode,
            hint="steady state: the range after the first 0.2 s without the extreme 1 % (the "
            "start's spike would flatten the error); fit all: every value",
        )
        self.axes.append(box)

        async def changed(event: viser.GuiEvent) -> None:
            if event.client is None or box.value not in AXES_CHOICES:
                return
            self.mode = str(box.value)
            for other in self.axes:  # one choice, shown in every tab
                if other is not box and other.value != self.mode:
                    other.value = self.mode  # type: ignore[misc]
            for plot in self.live:
                plot.range = None
            if self.on_mode is not None:
                self.on_mode()

        box.on_update(changed)

    def set_factor(self, factor: float) -> None:
        """Projector mode (PROJECTOR_WIDTH) or not (1): every live plot drawn again."""
        self.factor = factor
        for plot in self.live:
            plot.set_factor(factor)

    def set_live_visible(self, visible: bool) -> None:
        """Hide the live plots while a replay shows its own (and back)."""
        for plot in self.live:
            if plot.handle.visible != visible:
                plot.handle.visible = visible
        self.replay_box.visible = not visible

    def show(
        self,
        t: np.ndarray,
        series: Mapping[str, np.ndarray],
        events: Sequence[Event],
        memo: dict[Any, Any] | None = None,
    ) -> None:
        """Every live plot of t and series. `memo`: the charts' data of this window (shared by
        the panels that show the same window: frame_memo), else computed here."""
        if tuple(events) != self._marks[0]:  # the marks and their list: made when they change
            self._marks = (tuple(events), marks_of(events), marks_md(events))
        _, marks, text = self._marks
        memo = {} if memo is None else memo
        for plot in self.live:
            plot.show(t, series, marks, self.mode, memo)
        for md in self.events_md:
            if md.content != text:
                md.content = text

    def clear(self) -> None:
        for plot in self.live:
            plot.clear()
            plot.range = None
