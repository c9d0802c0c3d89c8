"""One look (issue 17, item 3): the live plots, the replay, the offline page and the figures read
one style table (sim.study.style); change marks; the steady-state axes; the friction's parts."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest

from app.runs import replay as rp
from app.runs.export import TEMPLATE, replay_html
from app.runs.figures import FIGURES, Other, render
from app.runs.store import RunRecord, RunStore
from app.ui.plots import TABS, series_style
from sim.model.surfaces import Plane
from sim.study.contact import friction_parts
from sim.study.style import (
    AXES_FIT_ALL,
    AXES_STEADY,
    COMPARE_DASH,
    DESIRED_DASH,
    EVENT_KINDS_SHOWN,
    PLOT_BY_KEY,
    STYLES,
    axis_range,
    event_family,
    with_marks,
)
from tests.test_bundles import replay_data, store_run

GROUPS = rp.SETTING_GROUPS


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunStore, RunRecord, RunRecord]:
    store = RunStore(tmp_path_factory.mktemp("style"))
    a = store_run(store, "exp1", {"duration": 0.3, "friction": "coulomb", "mu": 0.3})
    b = store_run(store, "exp2", {"duration": 0.25})
    return store, a, b


def svg_style(svg: str, gid: str) -> str:
    """The style attribute of the first path of the element with id `gid` in a figure's SVG."""
    match = re.search(rf'<g id="{gid}">\s*<path[^>]*style="([^"]*)"', svg)
    assert match, f"no line {gid} in the figure"
    return match.group(1)


def test_lambda_has_one_colour_in_the_live_plots_the_replay_the_page_and_the_figures(
    runs: tuple[RunStore, RunRecord, RunRecord],
) -> None:
    store, a, _ = runs
    blue = STYLES["lambda"].color
    # live: the first plot of the first tab draws its quantities with series_style
    first = PLOT_BY_KEY[TABS["Force & position"][0]]
    assert first.quantities[0] == "lambda" and series_style("lambda")["stroke"] == blue
    # replay in the lab: the force plot's first series is λ, drawn as the table says
    force = rp.Comparison(rp.load_run(store, a.id)).plots(0.1)[0]
    assert force.names[0] == "lambda"
    assert series_style(force.names[0], force.labels[0])["stroke"] == blue
    # the offline page: the table travels in its data, and its script reads it
    data = replay_data(replay_html(store, a))
    assert data["style"]["styles"]["lambda"]["color"] == blue
    page = TEMPLATE.read_text()
    assert "DATA.style" in page and "const COLORS" not in page  # no colours of its own
    # the figures: λ's line has the table's colour, λ_d its dash
    svg = render("force", store.load_arrays(a.id), a.events or [], "t", "svg").decode()
    assert f"stroke: {blue}" in svg_style(svg, "a-lambda")
    assert "stroke-dasharray" in svg_style(svg, "a-lambda_d")
    assert "stroke-dasharray" not in svg_style(svg, "a-lambda")


def test_the_second_run_is_not_drawn_with_the_desired_values_dash(
    runs: tuple[RunStore, RunRecord, RunRecord],
) -> None:
    store, a, b = runs
    assert COMPARE_DASH != DESIRED_DASH
    other = Other(store.load_arrays(b.id), b.events or [], "b")
    svg = render("force", store.load_arrays(a.id), [], "t", "svg", other).decode()
    desired = re.search(r"stroke-dasharray: ([0-9.,\s]+)", svg_style(svg, "a-lambda_d"))
    second = re.search(r"stroke-dasharray: ([0-9.,\s]+)", svg_style(svg, "b-lambda"))
    assert desired and second and desired.group(1) != second.group(1)
    assert "stroke-opacity" in svg_style(svg, "b-lambda")  # and lighter
    live_b = series_style("lambda", compare=True)
    assert live_b["dash"] != series_style("lambda_d")["dash"] and live_b["alpha"] < 1


def test_every_change_kind_has_its_mark() -> None:
    assert event_family("plant", {"friction": "coulomb", "mu": 0.47}, GROUPS) == "friction"
    assert event_family("plant", {"perturbation_amplitude": 2.0}, GROUPS) == "friction"
    assert event_family("gains", {"k_beta": 0.02}, GROUPS) == "gains"
    assert event_family("plant", {"surface": "plate_r1"}, GROUPS) == "surface"
    assert event_family("pause", {}, GROUPS) == "run"
    assert event_family("load", {"preset": "exp1"}, GROUPS) is None
    # a mark is a vertical line from the axis' bottom to its top at the change's time
    x = np.linspace(0.0, 1.0, 11)
    x2, (y2,), marks = with_marks(x, [2.0 * x], [(0.35, "friction")], -1.0, 5.0)
    line = np.flatnonzero(np.isfinite(marks["friction"]))
    assert list(x2[line]) == [0.35] * 3 and np.all(np.diff(x2) >= 0)
    above, below, back = marks["friction"][line]  # across the whole axis, then back up
    assert above > 5.0 and below < -1.0 and back == above
    assert y2[line] == pytest.approx([0.7] * 3)
    assert np.isnan(marks["gains"]).all()


def test_marks_insert_as_np_insert_does() -> None:
    """with_marks lays the inserted points out once for every series (issue 19): the same
    arrays as np.insert with np.interp per series, for marks anywhere (before, inside, on a
    sample, just past the end), NaN samples and holes."""
    rng = np.random.default_rng(19)
    fams = list(EVENT_KINDS_SHOWN)
    for trial in range(60):
        n = int(rng.integers(2, 300))
        x = np.linspace(0.0, 3.0, n) if trial % 2 else np.sort(rng.uniform(0.0, 3.0, n))
        ys = [rng.normal(size=n) for _ in range(3)]
        ys[0][rng.integers(0, n)] = np.nan
        hole = rng.normal(size=n)
        at = np.r_[x, rng.uniform(-1.0, 4.0, 4), x[-1] + 1e-3]
        marks = [(float(rng.choice(at)), fams[int(rng.integers(0, len(fams)))])
                 for _ in range(int(rng.integers(1, 6)))]  # fmt: skip
        x2, out, _ = with_marks(x, ys, marks, -1.0, 1.0, holes=[hole])
        step = x[-1] - x[-2]
        ins = np.repeat(sorted(t for t, _ in marks if x[0] <= t <= x[-1] + 1.5 * step), 3)
        pos = np.searchsorted(x, ins, side="left")
        np.testing.assert_array_equal(x2, np.insert(x, pos, ins))
        for y, y2 in zip(ys, out[:3], strict=True):
            np.testing.assert_array_equal(y2, np.insert(y, pos, np.interp(ins, x, y)))
        np.testing.assert_array_equal(out[3], np.insert(hole, pos, np.nan))


def test_the_steady_state_axes_leave_the_start_spike_out() -> None:
    """sec5's start: λ = 147 N at t = 0 against a ±0.4 N error later (issue 17)."""
    t = np.arange(0.0, 4.0, 1e-3)
    lam = 10.0 + 0.4 * np.sin(2 * np.pi * t)
    lam[t < 0.05] = 147.0
    lo, hi = axis_range(t, [lam], AXES_STEADY)
    assert 9.0 < lo < 9.6 and 10.4 < hi < 11.0  # the error fills the plot
    lo_all, hi_all = axis_range(t, [lam], AXES_FIT_ALL)
    assert lo_all < 9.6 and hi_all > 147.0


def test_the_friction_force_splits_at_the_surface_normal(
    runs: tuple[RunStore, RunRecord, RunRecord],
) -> None:
    plane = Plane(point=(0.5, 0.0, 0.0), normal_vector=(0.0, 0.0, 1.0))
    f = np.array([[3.0, 4.0, 2.0], [0.0, 0.0, -1.0]])
    p = np.array([[0.5, 0.1, 0.0], [0.4, 0.0, 0.0]])
    f_n, f_t = friction_parts(f, p, [(0.0, plane)], np.array([0.0, 0.1]))
    assert f_n == pytest.approx([2.0, -1.0]) and f_t == pytest.approx([5.0, 0.0])
    # a Coulomb contact of a real run: the friction lies in the tangent plane, inside the cone
    store, a, _ = runs
    s: dict[str, Any] = rp.load_run(store, a.id).series
    scale = max(float(np.max(s["f_t"])), 1.0)
    assert np.max(np.abs(s["f_n"])) < 1e-6 * scale
    assert float(np.max(s["f_t"])) > 0.5  # it acts
    assert np.all(s["f_t"] <= s["mu_lambda"] * (1 + 1e-6) + 1e-9)


def test_every_plot_of_the_lab_has_a_figure_colour_for_each_quantity() -> None:
    for spec in PLOT_BY_KEY.values():
        for q in spec.quantities:
            assert STYLES[q].color.startswith("#") and STYLES[q].label
    for fig in FIGURES.values():
        for panel in fig.panels:
            for series in panel.series:
                key = {"dlambda": "delta_lambda"}.get(series.key, series.key)
                assert series.color == STYLES[key].color, (fig.title, series.key)


def test_a_change_while_paused_is_marked_at_the_next_sample() -> None:
    """Paused after sample k, a change acts from sample k + 1, which is not recorded yet."""
    x = np.arange(0.0, 1.0, 0.01)
    x2, _, marks = with_marks(x, [x], [(1.0, "friction"), (1.5, "gains")], 0.0, 1.0)
    assert np.isfinite(marks["friction"]).sum() == 3 and x2[-1] == pytest.approx(1.0)
    assert np.isnan(marks["gains"]).all()  # beyond the data: not drawn
