"""One look for every plot of a run: each quantity's colour, line style and label.

The live plots (app/ui/panel.py), the replay in the lab (app/runs/replay.py), the offline
replay page (app/runs/export.py passes `style_json()` to its JavaScript) and the matplotlib
figures (app/runs/figures.py, sim/study/figures.py) all read this table, so λ is the same blue
and Δx₁ the same colour wherever a student meets them. Plain data: no GUI, no plotting library.

Line styles say what a line is, one meaning each:
- solid: a measured or computed quantity of the run shown;
- dashed (DESIRED_DASH): a desired value (λ_d) or a bound (μλ);
- dotted and lighter (COMPARE): the same quantity of the second run of a comparison;
- thin vertical lines in the colour of their kind (EVENT_KINDS_SHOWN): a change during the run.

Dash patterns are in pixels (uPlot, canvas setLineDash); `mpl_dash` gives matplotlib's form.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

#: A desired value or a bound: long dashes.
DESIRED_DASH: tuple[float, ...] = (8.0, 4.0)
#: Run b of a comparison: dotted, thinner and lighter (never the desired value's dash).
COMPARE_DASH: tuple[float, ...] = (2.0, 3.0)


@dataclass(frozen=True)
class Style:
    """How one quantity is drawn: colour, dash ((): solid), width [px], label in the paper's
    notation (Unicode), the same in matplotlib's mathtext, and its display unit."""

    color: str
    label: str
    tex: str
    unit: str
    dash: tuple[float, ...] = ()
    width: float = 1.5

    @property
    def legend(self) -> str:
        """The label with its unit, as a legend shows it: 'λ [N]'."""
        return f"{self.label} [{self.unit}]" if self.unit else self.label

    @property
    def tex_legend(self) -> str:
        return f"{self.tex} [{self.unit}]" if self.unit else self.tex


def mpl_dash(dash: tuple[float, ...]) -> Any:
    """matplotlib's linestyle for a dash pattern in px (solid for ())."""
    return "-" if not dash else (0, tuple(d / 1.5 for d in dash))


#: One colour per component index of the 6-vectors Δx and z (eqs. 12, 13): Δx₁ and z₁ alike.
COMPONENT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")
_SUB = "₁₂₃₄₅₆"

STYLES: dict[str, Style] = {
    # the contact force (eq. 15): measured solid blue, desired dashed black
    "lambda": Style("#1f5fbf", "λ", r"$\lambda$", "N", width=1.8),
    "lambda_d": Style("#222222", "λ_d", r"$\lambda_d$", "N", DESIRED_DASH, 1.4),
    "delta_lambda": Style("#8e44ad", "Δλ = λ − λ_d", r"$\Delta\lambda$", "N"),
    # the friction force f_f of the contact, split at the surface normal n (eqs. 50-51)
    "f_t": Style("#e07b10", "|f_t| tangential", r"$|f_t|$", "N", width=1.8),
    "f_n": Style("#c0392b", "f_n = f_f·n normal", r"$f_n = f_f \cdot n$", "N"),
    "mu_lambda": Style("#7f7f7f", "μλ (cone)", r"$\mu\lambda$", "N", DESIRED_DASH, 1.2),
    # the angle of R_d^T R_n (eq. 44's quaternion)
    "orient_err": Style("#d62728", "angle of R_dᵀR_n", r"angle of $R_d^T R_n$", "rad"),
    **{
        f"dx{i + 1}": Style(
            COMPONENT_COLORS[i],
            f"Δx{_SUB[i]}",
            rf"$\Delta x_{i + 1}$",
            "mm" if i < 3 else "mrad",
        )
        for i in range(6)
    },
    **{
        f"z{i + 1}": Style(
            COMPONENT_COLORS[i], f"z{_SUB[i]}", rf"$z_{i + 1}$", "mm" if i < 3 else "mrad"
        )
        for i in range(6)
    },
}

#: How run b of a comparison is drawn: its quantity's colour, dotted, thinner, translucent.
COMPARE: dict[str, Any] = {"dash": COMPARE_DASH, "width": 1.2, "alpha": 0.6}

#: Projector mode (the lab's View folder): every line width of this table (plots, marks) times
#: PROJECTOR_WIDTH, and the lab's type PROJECTOR_FONT times larger, to be read at the back of
#: a room; the 3D scene's arrows, trail and labels take the width factor too.
PROJECTOR_WIDTH = 2.0
PROJECTOR_FONT = 1.4

#: The kinds of change marked on the plots (one colour and label each), in legend order.
EVENT_KINDS_SHOWN: dict[str, dict[str, str]] = {
    "friction": {"color": "#e07b10", "label": "friction change"},
    "gains": {"color": "#2a9d4b", "label": "gain change"},
    "surface": {"color": "#6b4fbb", "label": "surface/sensor change"},
    "run": {"color": "#555555", "label": "play/pause"},
}

#: The paper's names of the gains (Section 3), as labels show them.
GAIN_SYMBOLS: dict[str, str] = {
    "kd": "k_d",
    "lambda_z": "Λ_z",
    "lambda_x": "Λ_x",
    "Kp": "K_p",
    "xi1": "ξ₁",
    "xi2": "ξ₂",
    "k_eps": "k_ε",
    "k_gamma": "K_γ",
    "k_beta": "K_β",
    "k1": "k₁",
    "K_D0": "K_D0",
    "K_P0": "K_P0",
}

#: Setting groups (sim.spec SETTINGS[name].group) whose change is a "friction" mark.
_FRICTION_GROUPS = frozenset({"friction"})
_RUN_KINDS = frozenset({"play", "pause", "finished", "failed", "lift_off", "touch_down"})


def event_family(kind: str, detail: Mapping[str, Any], groups: Mapping[str, str]) -> str | None:
    """Which mark of EVENT_KINDS_SHOWN an event is: 'friction', 'gains', 'surface', 'run', or
    None (the start of a run, which every run has). `groups`: setting name -> its group."""
    if kind in ("load", "reset"):
        return None
    if kind in _RUN_KINDS:
        return "run"
    if kind == "gains" or kind == "gain_set":
        return "gains"
    if any(groups.get(k) in _FRICTION_GROUPS for k in detail):
        return "friction"
    if any(groups.get(k) == "gains" for k in detail):
        return "gains"
    return "surface"


def event_text(
    kind: str, detail: Mapping[str, Any], symbols: Mapping[str, str] = GAIN_SYMBOLS
) -> str:
    """A short label of a change: 'μ = 0.47, friction = coulomb', 'K_β = 0.02', 'pause'."""
    if not detail:
        return kind.replace("_", " ")
    parts = []
    for k, v in list(detail.items())[:3]:
        name = {"mu": "μ", **symbols}.get(k, k)
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, tuple | list):
            v = f"{float(v[0]):.4g}" if v and all(x == v[0] for x in v) else "…"
        parts.append(f"{name} = {str(v)[:24]}")
    more = " …" if len(detail) > 3 else ""
    return ", ".join(parts) + more


def style_json() -> str:
    """The table as JSON for a page's JavaScript (the offline replay): styles, compare, marks."""
    return json.dumps(
        {
            "styles": {k: asdict(s) for k, s in STYLES.items()},
            "compare": COMPARE,
            "events": EVENT_KINDS_SHOWN,
        },
        ensure_ascii=False,
    )


# --- which quantities each plot shows (the lab's live plots and replay, in this order) -------
@dataclass(frozen=True)
class PlotSpec:
    key: str
    title: str
    quantities: tuple[str, ...]  # keys of STYLES


PLOTS: tuple[PlotSpec, ...] = (
    PlotSpec("force", "contact force λ and λ_d [N] (eq. 15)", ("lambda", "lambda_d")),
    PlotSpec("dlam", "force error Δλ = λ − λ_d [N]", ("delta_lambda",)),
    PlotSpec("dxp", "position error Δx₁ Δx₂ Δx₃ [mm] (eq. 12)", ("dx1", "dx2", "dx3")),
    PlotSpec(
        "friction",
        "friction force f_f at the contact [N] (eqs. 50-51)",
        ("f_t", "f_n", "mu_lambda"),
    ),
    PlotSpec("dxo", "orientation error Δx₄ Δx₅ Δx₆ [mrad] (eqs. 12, 44)", ("dx4", "dx5", "dx6")),
    PlotSpec(
        "z", "observation error z = x − x̂ (eq. 13) [mm, mrad]", tuple(f"z{i}" for i in range(1, 7))
    ),
)
PLOT_BY_KEY = {p.key: p for p in PLOTS}


# --- axis ranges: fit all, or the steady state ------------------------------------------------
#: The two choices of the plots' y axes.
AXES_FIT_ALL = "fit all"
AXES_STEADY = "steady state"
AXES_CHOICES = (AXES_STEADY, AXES_FIT_ALL)
#: [s] The start-up transient left out of the steady-state range (λ starts at rest).
STEADY_AFTER = 0.2
#: Share of the samples left out at each end of the steady-state range (isolated spikes).
STEADY_QUANTILE = 0.01


def axis_range(t: Any, ys: Sequence[Any], mode: str = AXES_STEADY) -> tuple[float, float]:
    """The y range that shows `ys` (arrays over the times t): every finite value (fit all), or
    in the steady state those after STEADY_AFTER s, without the extreme 1 % at each end and
    widened by a third of their span, so a start spike does not flatten a ±0.4 N error.
    (Computed for every chart of every frame: one partition, not np.quantile's sort.)"""
    import numpy as np

    t = np.asarray(t, dtype=float)
    arrays = [np.asarray(y, dtype=float) for y in ys]
    if mode == AXES_STEADY and arrays:
        late = t >= STEADY_AFTER
        vals = np.concatenate([y[late] for y in arrays])
        vals = vals[np.isfinite(vals)]
        n = len(vals)
        if n >= 4:
            # np.quantile's linear interpolation at q and 1 - q, from the order statistics
            at = np.array([STEADY_QUANTILE, 1.0 - STEADY_QUANTILE]) * (n - 1)
            below = np.floor(at).astype(int)
            above = np.minimum(below + 1, n - 1)
            order = np.partition(vals, np.unique(np.concatenate(([0, n - 1], below, above))))
            frac = at - below
            lo, hi = order[below] + frac * (order[above] - order[below])
            span = max(float(hi - lo), 1e-6 * max(1.0, abs(float(hi))))
            lo = max(float(order[0]), float(lo) - span / 3)
            hi = min(float(order[-1]), float(hi) + span / 3)
            return _padded(lo, hi)
    vals = np.concatenate(arrays) if arrays else np.zeros(0)
    vals = vals[np.isfinite(vals)]
    if len(vals) == 0:
        return -1.0, 1.0
    return _padded(float(vals.min()), float(vals.max()))


def _padded(lo: float, hi: float, pad: float = 0.06) -> tuple[float, float]:
    span = hi - lo
    if span <= 1e-9 * max(1.0, abs(hi)):
        w = max(1e-3, 0.05 * abs(hi))
        return lo - w, hi + w
    return lo - pad * span, hi + pad * span


def nice_range(lo: float, hi: float) -> tuple[float, float]:
    """lo, hi widened to a grid of a fifth of the span's decade (fewer axis redraws)."""
    import math

    span = hi - lo
    step = 10.0 ** math.floor(math.log10(span)) / 5.0 if span > 0 else 1.0
    return math.floor(lo / step) * step, math.ceil(hi / step) * step


def with_marks(
    x: Any,
    ys: Sequence[Any],
    marks: Sequence[tuple[float, str]],
    lo: float,
    hi: float,
    holes: Sequence[Any] = (),
) -> tuple[Any, list[Any], dict[str, Any]]:
    """The plot's arrays with a vertical line across the axis [lo, hi] at each mark (t, family):
    three points at x = t are inserted (each series takes its value there; each of `holes`,
    appended to the series returned, NaN), and each family of EVENT_KINDS_SHOWN is one series,
    NaN but at its marks. uPlot draws a line across NaN (only null is a gap, and a typed array
    has none), so a mark goes from far above the axis to far below and back up: the line that
    joins two marks runs above the plot, where uPlot's clipping hides it."""
    import numpy as np

    x = np.asarray(x, dtype=float)
    # a change acts from the next sample, not recorded yet while paused: one step past the end
    step = float(x[-1] - x[-2]) if len(x) >= 2 else 0.0
    shown = [m for m in marks if len(x) and x[0] <= m[0] <= x[-1] + 1.5 * step]
    times = np.array([m[0] for m in shown], dtype=float)
    fams = [m[1] for m in shown]
    if len(times) == 0:
        nan = np.full(len(x), np.nan)
        same = [np.asarray(y, dtype=float) for y in (*ys, *holes)]
        return x, same, {f: nan for f in EVENT_KINDS_SHOWN}
    order = np.argsort(times, kind="stable")
    times = times[order]
    fams = [fams[i] for i in order]
    ins = np.repeat(times, 3)
    pos = np.searchsorted(x, ins, side="left")
    # where the inserted points go in x2 (before x[pos], as np.insert puts them) and where
    # the old ones go: one layout for every series (with np.insert per series the whole call
    # took 58 us, now 34, for three series of 500 points and two marks)
    at = pos + np.arange(len(ins))
    old = np.ones(len(x) + len(ins), dtype=bool)
    old[at] = False

    def inserted(y: Any, values: Any) -> Any:
        y2 = np.empty(len(old))
        y2[old] = y
        y2[at] = values
        return y2

    x2 = inserted(x, ins)
    out = []
    for y in ys:
        y = np.asarray(y, dtype=float)
        out.append(inserted(y, np.interp(ins, x, y)))
    for y in holes:
        out.append(inserted(np.asarray(y, dtype=float), np.nan))
    far = 10.0 * max(hi - lo, 1e-9)
    row = {fam: i for i, fam in enumerate(EVENT_KINDS_SHOWN)}
    rows = np.repeat([row.get(f, -1) for f in fams], 3)
    heights = np.tile([hi + far, lo - far, hi + far], len(fams))  # above, below, above
    mine = rows >= 0
    lines = np.full((len(EVENT_KINDS_SHOWN), len(x2)), np.nan)
    lines[rows[mine], at[mine]] = heights[mine]
    marks_out: dict[str, Any] = dict(zip(EVENT_KINDS_SHOWN, lines, strict=True))
    return x2, out, marks_out
