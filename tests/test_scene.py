"""The scene's geometry (app/ui/scene.py): where arrows, labels, the cone and the cameras go.

Pure functions, checked at contacts of the presets' kind: the normal n points into the
material, the tool stands on the free side (-n) along its axis, the arm's base at the origin.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from app.ui.plots import axes_style, mark_series, series_style
from app.ui.scene import (
    CLOSE_UP_DISTANCE,
    CLOSE_UP_SHIFT,
    DESIRED_SIDE,
    FORCE_SIDE,
    GHOST_GROWTH,
    LABEL_ROWS,
    MAX_ARROW,
    ORIENT_MAX,
    ORIENT_MIN,
    ORIENT_TARGET,
    PROJECTOR_FACTOR,
    TOOL_CLEAR,
    close_up,
    cone_pose,
    force_arrows,
    friction_arrow,
    grown,
    label_anchor,
    label_text,
    nice_scale,
    orientation_arrow,
    outward,
    per_cm,
    unit_cone,
)
from sim.study.style import COMPARE, PROJECTOR_WIDTH, STYLES

#: (contact point, normal into the material): a table, a tilted plate, a wall, one above the base
CONTACTS = [
    (np.array([0.55, 0.0, 0.3]), np.array([0.0, 0.0, -1.0])),
    (np.array([0.45, -0.2, 0.35]), np.array([0.3, -0.2, -0.9])),
    (np.array([0.6, 0.25, 0.5]), np.array([1.0, 0.0, 0.0])),
    (np.array([0.0, 0.0, 0.6]), np.array([0.0, 0.0, -1.0])),
]


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def from_axis(p: np.ndarray, n: np.ndarray, q: np.ndarray) -> float:
    """Distance of q from the tool's axis (the line through p along n)."""
    d = q - p
    return float(np.linalg.norm(d - (d @ n) * n))


def rotate(wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, x, y, z = wxyz
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return np.asarray(v @ R.T)


@pytest.mark.parametrize(("p", "normal"), CONTACTS)
def test_the_labels_keep_clear_of_the_tool(p: np.ndarray, normal: np.ndarray) -> None:
    n = unit(normal)
    corner = label_anchor(p, normal)
    assert from_axis(p, n, corner) >= TOOL_CLEAR  # the block starts beside the tool ...
    _, desired = force_arrows(p, n, 20.0, 20.0, 0.0075)
    assert from_axis(p, n, corner) > from_axis(p, n, desired[0])  # ... beyond the arrows
    assert (corner - p) @ n < 0.0  # on the free side, not inside the surface
    assert (corner - p) @ outward(p, normal) > 0.0  # and reads away from the tool (close_up)


def test_the_labels_on_distinct_rows() -> None:
    rows = {"force": "λ 20.0 N", "frames": "R_n", "orientation": "θ 1 mrad", "scale": "1 cm"}
    lines = label_text(rows).split("\n")
    assert lines == ["θ 1 mrad", "λ 20.0 N", "1 cm", "R_n"]  # LABEL_ROWS, the first lowest
    assert set(LABEL_ROWS) >= set(rows)
    assert label_text({"frames": "R_n", "friction": ""}) == "R_n"  # no empty row


@pytest.mark.parametrize(("p", "normal"), CONTACTS)
def test_the_side_away_from_the_base(p: np.ndarray, normal: np.ndarray) -> None:
    side = outward(p, normal)
    assert np.linalg.norm(side) == pytest.approx(1.0)
    assert side @ unit(normal) == pytest.approx(0.0, abs=1e-12)  # in the tangent plane
    away = np.array([p[0], p[1], 0.0])
    assert side @ away >= 0.0  # never towards the arm's base


@pytest.mark.parametrize(("p", "normal"), CONTACTS)
def test_force_arrows_to_scale_beside_the_tool(p: np.ndarray, normal: np.ndarray) -> None:
    n = unit(normal)
    scale = 0.15 / 20.0  # [m/N]: 15 cm at 20 N, as app.lab.live sets it
    measured, desired = force_arrows(p, n, 12.0, 10.0, scale)
    for arrow, lam, side in ((measured, 12.0, FORCE_SIDE), (desired, 10.0, DESIRED_SIDE)):
        tail, head = arrow
        assert (head - p) @ n == pytest.approx(0.0, abs=1e-12)  # ends on the surface
        assert head - tail == pytest.approx(n * lam * scale)  # presses along +n, to scale
        assert from_axis(p, n, head) == pytest.approx(side)
        assert from_axis(p, n, tail) >= TOOL_CLEAR  # the whole shaft outside the tool
    assert from_axis(p, n, desired[1]) - from_axis(p, n, measured[1]) >= 0.015  # side by side
    huge, none = force_arrows(p, n, 1e6, float("nan"), scale)
    assert np.linalg.norm(huge[1] - huge[0]) == pytest.approx(MAX_ARROW)
    assert np.linalg.norm(none[1] - none[0]) == 0.0


def test_the_friction_arrow_at_the_tools_rim() -> None:
    p, n = CONTACTS[0]
    f_t = np.array([1.5, -2.0, 0.0])  # tangential: |f_t| = 2.5 N
    tail, head = friction_arrow(p, f_t, 0.01)
    assert np.linalg.norm(head - tail) == pytest.approx(0.025)  # 2.5 N at 1 cm/N
    assert unit(head - tail) == pytest.approx(unit(f_t))
    assert np.linalg.norm(head - p) == pytest.approx(TOOL_CLEAR)
    assert (tail - p) @ n == pytest.approx(0.0) and (head - p) @ n == pytest.approx(0.0)


@pytest.mark.parametrize(("p", "normal"), CONTACTS)
def test_the_friction_cone_opens_away_from_the_wrist(p: np.ndarray, normal: np.ndarray) -> None:
    n = unit(normal)
    mu, h = 0.3, 0.1
    position, q, scale = cone_pose(p, n, mu, h)
    vertices, _ = unit_cone()
    world = position + rotate(q, vertices * np.array(scale))
    assert world[0] == pytest.approx(p)  # the apex at the contact
    depth = (world - p) @ n
    assert np.all(depth >= -1e-12)  # into the surface: none on the tool's and wrist's side
    assert depth[1:] == pytest.approx(np.full(len(world) - 1, h))
    radius = np.array([from_axis(p, n, v) for v in world[1:]])
    assert radius == pytest.approx(np.full(len(radius), mu * h))  # half-angle atan(mu)


def test_the_orientation_scale_goes_in_1_2_5_steps() -> None:
    for angle in (3e-5, 1e-4, 7e-4, 2e-3, 0.05):
        s = nice_scale(angle)
        mantissa = s / 10.0 ** np.floor(np.log10(s))
        assert mantissa == pytest.approx(1.0) or mantissa in (pytest.approx(2.0), 5.0)
        assert ORIENT_TARGET <= angle * s < 2.5 * ORIENT_TARGET  # long enough, not much longer
    s = nice_scale(1e-3)
    assert nice_scale(1.5e-3, s) == s  # kept while the arrow stays in [ORIENT_MIN, ORIENT_MAX]
    assert ORIENT_MIN <= 1.5e-3 * s <= ORIENT_MAX
    assert nice_scale(1e-2, s) != s  # ... and chosen again once it would leave it
    assert nice_scale(0.0, s) == s
    assert per_cm(s * 1e-3) == f"1 cm = {0.01 / (s * 1e-3):.3g}"
    assert per_cm(0.005) == "1 cm = 2"  # 5 mm per N: 1 cm is 2 N


def test_the_orientation_arrow_beside_the_tool() -> None:
    p, n = CONTACTS[1]
    n = unit(n)
    axis = unit(np.array([0.2, 1.0, 0.1]))
    tail, head = orientation_arrow(p, n, axis, 2e-3, 50.0)  # 50 m/rad: 10 cm
    assert np.linalg.norm(head - tail) == pytest.approx(0.1)
    assert unit(head - tail) == pytest.approx(axis)
    assert from_axis(p, n, tail) >= TOOL_CLEAR
    assert (tail - p) @ n < 0.0  # above the surface


def test_the_ghost_is_a_shell_about_the_arm() -> None:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3], [1, 2, 3]], dtype=np.float32)
    g = grown(v)
    assert g.max(axis=0) - g.min(axis=0) == pytest.approx(GHOST_GROWTH * np.array([1, 2, 3]))
    assert 0.5 * (g.max(axis=0) + g.min(axis=0)) == pytest.approx([0.5, 1.0, 1.5])
    assert GHOST_GROWTH > 1.0  # never the same surface as the arm's


@pytest.mark.parametrize(("p", "normal"), CONTACTS)
def test_the_close_up_frames_the_contact_from_the_free_side(
    p: np.ndarray, normal: np.ndarray
) -> None:
    n = unit(normal)
    eye, at, up = close_up(p, normal)
    side = outward(p, normal)
    assert up == pytest.approx(-n)  # the tool upright on the screen
    assert np.linalg.norm(eye - at) == pytest.approx(CLOSE_UP_DISTANCE)
    assert (at - p) @ side == pytest.approx(CLOSE_UP_SHIFT)  # the arrows' and labels' side
    assert (eye - p) @ n < 0.0  # not from inside the surface
    right = unit(np.cross(at - eye, up))
    assert side @ right == pytest.approx(1.0)  # the labels right of the tool, read rightwards
    assert (eye - p) @ n < -0.1  # from above the surface, not along it
    view = unit(at - eye)
    arrows = np.vstack(force_arrows(p, n, 20.0, 20.0, 0.0075))
    for q in [p, *arrows, label_anchor(p, n)]:
        off = np.linalg.norm(np.cross(view, q - eye)) / ((q - eye) @ view)
        assert off < np.tan(np.radians(25.0))  # within a 50 degree cone about the view


def test_projector_mode_thickens_the_plots_lines_and_type() -> None:
    assert PROJECTOR_FACTOR == PROJECTOR_WIDTH > 1.0
    s = STYLES["lambda"]
    assert series_style("lambda")["width"] == s.width
    assert series_style("lambda", factor=PROJECTOR_WIDTH)["width"] == s.width * PROJECTOR_WIDTH
    b = series_style("lambda", compare=True, factor=2.0)
    assert b["width"] == COMPARE["width"] * 2.0 and b["dash"] == [2 * d for d in COMPARE["dash"]]
    assert [m["width"] for m in mark_series(2.0)] == [2 * m["width"] for m in mark_series()]
    assert axes_style(1.0) is None  # uPlot's own axes
    x, y = axes_style(2.0)
    assert x["font"].startswith("24px") and y["size"] == 100


def test_a_lab_served_for_a_projector_opens_every_page_in_projector_mode() -> None:
    """`forcelab serve --projector --graphics fast`: the page's checkboxes ticked, the scene and
    the plots set."""
    from app.lab.viser_lab import Lab
    from app.ui.look import PageLook
    from app.ui.panel import PROJECTOR_CSS
    from tests.browser.raw_client import RawClient

    lab = Lab(look=PageLook(projector=True, graphics="fast"))
    client = None
    try:
        client = RawClient(f"ws://127.0.0.1:{lab.port}")
        deadline = time.monotonic() + 60.0
        while lab.session_count < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        session = next(iter(lab.sessions.values()))
        panel = session.panel
        assert panel.projector.value is True
        assert panel.projector_css.content == PROJECTOR_CSS
        assert session.scene.factor == PROJECTOR_FACTOR
        assert panel.plots.factor == PROJECTOR_WIDTH
        assert all(plot.factor == PROJECTOR_WIDTH for plot in panel.plots.live)
        assert panel.fast_graphics.value is True
        fill = session.scene.fill_light  # the hemisphere light in place of the sky's
        assert fill is not None and fill.visible
    finally:
        if client is not None:
            client.close()
        lab.stop()
    parser_help = subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "--projector" in parser_help and "--graphics {full,fast}" in parser_help
