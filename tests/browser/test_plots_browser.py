"""The scene and the plots side by side at 1366 x 768, in Chromium (issue 17, items 1-3, 10).

One server, one page at a laptop's and a projector's 1366 x 768: the 3D scene and the force and
position plots are on screen together, nothing scrolled (element boxes against the viewport);
a friction change during the run draws a mark in the force plot, in the colour the one style
table (sim.study.style) gives to a friction change; the y axes' choice "fit all" widens the
force plot's range to the start's transient that "steady state" leaves out; λ is drawn in the
table's colour. Screenshots of each part of the panel are kept under tmp/artifacts/plots-*.png.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ARTIFACTS,
    VIEWPORT,
    choose,
    chromium,
    live,
    new_page,
    open_lab,
    press_until,
    wait_until,
)
from playwright.sync_api import Page  # noqa: E402

from sim.study.style import EVENT_KINDS_SHOWN, STYLES  # noqa: E402
from tests.serving import TEACHER_HEADERS  # noqa: E402

#: The lab as students see it (tests/browser/conftest.py): shadows and the sky's light.
GRAPHICS = "full"


#: Each live chart of the page: title, y range, box, whether shown, its series (label, stroke)
#: and how many finite points each has.
CHARTS_JS = """() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(({chart}) => {
  const r = chart.root.getBoundingClientRect();
  return {
    title: chart.root.querySelector('.u-title')?.textContent ?? '',
    ymin: chart.scales.y.min, ymax: chart.scales.y.max,
    box: [r.left, r.top, r.right, r.bottom], shown: chart.root.offsetParent !== null,
    series: chart.series.map((s, i) => [s.label, String(s._stroke ?? s.stroke),
      (chart.data[i] ?? []).filter((v) => v !== null && Number.isFinite(v)).length]),
  };
})"""


def charts(page: Page) -> list[dict[str, Any]]:
    return [c for c in page.evaluate(CHARTS_JS) if c["shown"]]


def chart(page: Page, title: str) -> dict[str, Any] | None:
    return next((c for c in charts(page) if c["title"].startswith(title)), None)


def inside(box: list[float], viewport: dict[str, int]) -> bool:
    left, top, right, bottom = box
    return left >= 0 and top >= 0 and right <= viewport["width"] and bottom <= viewport["height"]


def shot(page: Page, name: str) -> None:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"plots-{name}.png"))


def test_scene_and_plots_side_by_side_with_marks_and_axes(server: str) -> None:
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        page = new_page(browser)
        open_lab(page, api, server)

        # 1. The scene and the force and position plots, together, nothing scrolled.
        canvas = page.locator("canvas[data-engine]").first.bounding_box()
        assert canvas is not None
        force = wait_until("the force plot", lambda: chart(page, "contact force λ"), 60.0)
        position = chart(page, "position error Δx₁")
        assert position is not None
        left, right = canvas["x"], canvas["x"] + canvas["width"]
        assert canvas["width"] >= 450 and canvas["height"] >= 600, canvas
        assert inside([left, canvas["y"], right, canvas["y"] + canvas["height"]], VIEWPORT)
        for c in (force, position):
            assert inside(c["box"], VIEWPORT), c  # on screen without scrolling
            beside = c["box"][2] <= left + 1 or c["box"][0] >= right - 1
            assert beside, (c, canvas)  # beside the scene, not over it
            assert c["box"][2] - c["box"][0] >= 380, c  # wide enough to read
        assert page.evaluate("() => document.scrollingElement.scrollTop") == 0
        # λ in the colour of the one style table; Δx₁ in the position plot
        assert ["λ [N]", STYLES["lambda"].color] == force["series"][1][:2]
        assert position["series"][1][0] == "Δx₁ [mm]"
        shot(page, "1-run")

        # 2. Play, pause; a friction change marks the force plot in the friction's colour.
        # (at 0.1x: exp1's 10 s last 100 s of wall time, a busy machine's slow clicks too)
        choose(page, "Speed", "0.1x")
        wait_until("0.1x", lambda: live(api)["speed"] == 0.1, 60.0)
        press_until(page, "Play", lambda: live(api)["status"] == "playing")
        wait_until("t > 0.5 s", lambda: live(api)["t"] > 0.5, 120.0)
        stopped = ("paused", "finished")  # a slow click may come after the run's 10 s
        press_until(page, "Pause", lambda: live(api)["status"] in stopped)
        choose(page, "Contact friction", "coulomb")
        wait_until("the friction change", lambda: live(api)["friction"] == "coulomb", 60.0)
        label = EVENT_KINDS_SHOWN["friction"]["label"]

        def marked() -> bool:
            c = chart(page, "contact force λ")
            return c is not None and any(
                s[0] == label and s[1] == EVENT_KINDS_SHOWN["friction"]["color"] and s[2] >= 2
                for s in c["series"]
            )

        wait_until("a friction mark in the force plot", marked, 60.0, lambda: charts(page))
        page.get_by_text("Changes marked on the plots").first.wait_for()
        shot(page, "2-friction-mark")

        # 3. sec5 starts with λ = 147 N against λ_d = 200 N: the steady state (the default)
        # leaves that out and shows the error of a few tenths of a newton; fit all takes it.
        choose(page, "Preset", "sec5")
        wait_until("sec5", lambda: live(api)["preset"] == "sec5", 60.0)
        press_until(page, "Play", lambda: live(api)["status"] == "playing")
        wait_until("t > 0.4 s", lambda: live(api)["t"] > 0.4, 240.0)
        press_until(page, "Pause", lambda: live(api)["status"] in stopped)

        def span(c: dict[str, Any] | None) -> float:
            return float(c["ymax"] - c["ymin"]) if c is not None else float("nan")

        steady = wait_until(
            "the steady-state range of Δλ",
            lambda: (c := chart(page, "force error Δλ")) is not None and span(c) < 5.0 and c,
            60.0,
            lambda: chart(page, "force error Δλ"),
        )
        shot(page, "3-steady-state")
        choose(page, "y axes", "fit all")
        fit = wait_until(
            "the fit-all range of Δλ",
            lambda: (c := chart(page, "force error Δλ")) is not None and span(c) > 100.0 and c,
            60.0,
            lambda: chart(page, "force error Δλ"),
        )
        assert fit["ymin"] <= steady["ymin"] and fit["ymax"] >= steady["ymax"]
        shot(page, "3-fit-all")

        # 4. Each part of the panel, to be looked at.
        page.get_by_role("tab", name="Friction").first.click()
        page.get_by_text("friction force f_f at the contact").first.wait_for()
        shot(page, "4-friction-tab")
        page.get_by_text("Contact friction", exact=True).first.scroll_into_view_if_needed()
        shot(page, "5-world")
        page.get_by_text("Gains", exact=True).first.click()
        page.get_by_text("log₁₀ ξ₁", exact=True).first.scroll_into_view_if_needed()
        shot(page, "6-gains")
        page.get_by_text("Replay & compare", exact=True).first.click()
        page.get_by_role("button", name="Refresh list").scroll_into_view_if_needed()
        shot(page, "7-replay")
