"""The panel's "Sliding mode" plots: s and s_d, s1, sigma and a phase portrait, for one axis.

Section 3's sliding variables (eqs. 16, 30-32), every sample of the last ones
(app.lab.sliding.SlidingWindow, never decimated: sign(s1) of eq. (31) may switch at every
sample). The phase portrait puts x_bar_i (eq. 14) against its rate x_bar_dot_i, with the line
x_bar_dot_i = -Lambda_x,i x_bar_i: where s_p = Q_x (x_bar_dot + Lambda_x x_bar) of eq. (16)
is zero for an axis along the surface (on a plane's tangential axes Q_x leaves it whole; along
the normal, s holds the force part J_phix^+ xi2 Delta F instead).

Off until the student ticks "Show": the plots cost the browser nothing while hidden.

One implementation for both runs a student looks at: the live run's window (each snapshot's,
app.lab.snapshot) or a replayed run's, cut from its recorded columns at the replay's time
(app.runs.replay.StoredRun.sliding): `show(window, source)`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from app.lab.sliding import SlidingWindow

#: The axes of x = [p; phi_o] (eq. 4, Section 4), as the dropdown names them.
AXES = ("1: x", "2: y", "3: z", "4: φ_o,x", "5: φ_o,y", "6: φ_o,z")
HEIGHT = 170
#: Time plots: x is seconds, both axes follow the data (as app.ui.panel's live plots).
TIME_SCALES: dict[str, Any] = {"x": {"time": False, "auto": True}, "y": {"auto": True}}
T_SERIES: Any = {"label": "t [s]"}


def _unit(axis: int) -> tuple[str, str]:
    """(display unit of x_bar, of its rate) for an axis; the trace is in m or rad: x 1000."""
    return ("mm", "mm/s") if axis < 3 else ("mrad", "mrad/s")


def sign_changes(s1: np.ndarray) -> int:
    """How many times s1 changed sign between two samples (an exact 0 counts as positive), as
    sim.study.metrics counts them for s1_sign_changes_rate."""
    return int(np.count_nonzero(np.diff(np.signbit(s1))))


class SlidingPlots:
    """The "Sliding mode" folder of the lab's panel; `show(window)` redraws it."""

    def __init__(self, gui: viser.GuiApi) -> None:
        with gui.add_folder("Sliding mode", expand_by_default=False) as self.folder:
            self.enabled = gui.add_checkbox(
                "Show sliding-mode plots",
                False,
                hint="s, s_d, s1 and σ of eqs. (16), (30)-(32) for one axis, every sample of "
                "the last ones, and the phase portrait x̄ against its rate",
            )
            self.axis = gui.add_dropdown("Axis", AXES, initial_value=AXES[0])
            self.note = gui.add_markdown("")
            zeros, start = np.zeros(2), np.array([0.0, 1.0])
            self.plot_s = gui.add_uplot(
                (start, zeros, zeros),
                (
                    T_SERIES,
                    {"label": "s", "stroke": "#1f77b4", "width": 1.5},
                    {"label": "s_d", "stroke": "#2ca02c", "dash": (6.0, 4.0)},
                ),
                title="s (eq. 16) and s_d = s(0) e^(−k₁t) (eq. 30)",
                scales=TIME_SCALES,
                height=HEIGHT,
                visible=False,
            )
            self.plot_s1 = gui.add_uplot(
                (start, zeros, zeros),
                (
                    T_SERIES,
                    {"label": "s₁", "stroke": "#d62728"},
                    {"label": "0", "stroke": "#7f7f7f", "dash": (2.0, 3.0)},
                ),
                title="s₁ = s − s_d (eq. 32)",
                scales=TIME_SCALES,
                height=HEIGHT,
                visible=False,
            )
            self.plot_sigma = gui.add_uplot(
                (start, zeros),
                (T_SERIES, {"label": "σ [s]", "stroke": "#9467bd"}),
                title="σ = ∫(K_β s₁ + sign(s₁)) dt [s] (eq. 31)",
                scales=TIME_SCALES,
                height=HEIGHT,
                visible=False,
            )
            # x sorted ascending (uPlot's x scale reads the first and last value): the samples
            # as points, the sliding line through them
            self.plot_phase = gui.add_uplot(
                (start, zeros, zeros),
                (
                    {"label": "x̄"},
                    {
                        "label": "samples",
                        "stroke": "#ff7f0e",
                        "width": 0,
                        "points": {"show": True, "size": 3, "fill": "#ff7f0e"},
                    },
                    {"label": "s = 0: dx̄/dt = −Λ_x x̄", "stroke": "#000000", "dash": (6.0, 4.0)},
                ),
                title="phase portrait x̄ against dx̄/dt",
                scales={"x": {"time": False, "auto": True}, "y": {"auto": True}},
                height=HEIGHT + 60,
                visible=False,
            )
        self.plots = (self.plot_s, self.plot_s1, self.plot_sigma, self.plot_phase)
        #: the window drawn and whose it is ("" the live run, else the replayed run's words,
        #: markdown already escaped)
        self._last: tuple[SlidingWindow | None, str] = (None, "")
        self.enabled.on_update(lambda _: self._redraw())
        self.axis.on_update(lambda _: self._redraw())

    @property
    def axis_index(self) -> int:
        return AXES.index(self.axis.value)

    def show(self, window: SlidingWindow | None, source: str = "") -> None:
        """Draw the newest samples (call with every snapshot, or every frame of a replay with
        `source` naming the run; nothing is sent while off)."""
        self._last = (window, source)  # one assignment: a checkbox's redraw reads a pair
        self._redraw()

    def _redraw(self) -> None:
        on = bool(self.enabled.value)
        w, source = self._last
        i = self.axis_index
        # the samples checked only when the charts show (off, the default: every chart hidden
        # whatever the window; the check was a scan of the window every frame)
        recorded = on and w is not None and bool(np.all(np.isfinite(w.series["s1"][:, i])))
        for plot in self.plots:  # no chart of stale samples where there is nothing to draw
            if plot.visible != recorded:
                plot.visible = recorded
        if not on:
            return
        xu, vu = _unit(i)
        of = f"{source}: " if source else ""
        if w is None:
            self.note.content = f"{of}no sliding variable yet (fewer than 2 samples)."
            return
        if not recorded:
            self.note.content = (
                f"{of}s, s_d, s₁ and σ are **not recorded for this controller** (the "
                "model-based baseline has no sliding variable; a run stored before these "
                "columns has none either)."
            )
            return
        t = w.t
        ser = w.series
        s, sd, s1, sigma = (1e3 * ser["s"][:, i], 1e3 * ser["s_d"][:, i], 1e3 * ser["s1"][:, i],
                            ser["sigma"][:, i])  # fmt: skip
        self.plot_s.title = f"axis {AXES[i]}: s (eq. 16) and s_d (eq. 30) [{vu}]"
        self.plot_s.data = (t, s, sd)
        self.plot_s1.title = f"axis {AXES[i]}: s₁ = s − s_d (eq. 32) [{vu}]"
        self.plot_s1.data = (t, s1, np.zeros_like(t))
        self.plot_sigma.title = f"axis {AXES[i]}: σ = ∫(K_β s₁ + sign(s₁)) dt [s] (eq. 31)"
        self.plot_sigma.data = (t, sigma)
        xb, xbd = 1e3 * ser["x_bar"][:, i], 1e3 * ser["x_bar_dot"][:, i]
        order = np.argsort(xb, kind="stable")
        xs = xb[order]
        lam = float(w.lambda_x[i])
        self.plot_phase.title = (
            f"axis {AXES[i]}: phase portrait, x̄ [{xu}] against dx̄/dt [{vu}]; "
            f"dashed: s = 0, Λ_x = {lam:.4g}/s"
        )
        self.plot_phase.data = (xs, xbd[order], -lam * xs)
        n = len(t)
        changes = sign_changes(s1)
        span = n * float(t[1] - t[0]) if n > 1 else 0.0
        rate = changes / span if span > 0 else float("nan")
        self.note.content = of + (
            f"Axis {AXES[i]}, the last **{n} samples** ({span:.3g} s), every one shown: "
            f"s₁ changed sign **{changes}** times ({rate:.4g} per s; at most 1/T = "
            f"{1.0 / float(t[1] - t[0]):.4g}). Where s₁ keeps switching sign, the loop slides "
            "on s₁ = 0: sign(s₁) flips, and σ of eq. (31) turns at each flip, so the control "
            "of eq. (29) stays continuous."
        )
