"""The lab's Sliding mode plots in Chromium: switched on, they show s, s1, sigma and the phase
portrait of the running loop, every sample; another axis redraws them.

As a student: open /lab/, press Play (exp1), open the Sliding mode folder, tick "Show
sliding-mode plots" and read the four charts (viser's uPlot test point gives their titles and
data); choose axis 2 and see the titles and the data follow. Screenshots at 1366x768 in
tmp/artifacts/sliding-plots.png (s, s1, sigma) and sliding-phase.png (the phase portrait).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ARTIFACTS,
    CLIENT_THROTTLE,
    choose,
    chromium,
    live,
    new_page,
    open_lab,
    settled_shot,
    wait_until,
)
from playwright.sync_api import Page  # noqa: E402

from tests.serving import TEACHER_HEADERS  # noqa: E402


def charts(page: Page) -> list[dict[str, Any]]:
    """Every uPlot chart on the page: title, and per series its count of finite values, its
    spread (max - min) and its length."""
    found: list[dict[str, Any]] = page.evaluate(
        """() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(p => {
            const c = p.chart;
            const title = c.root.querySelector('.u-title')?.textContent ?? '';
            const stats = c.data.map(s => {
                const v = Array.from(s).filter(x => x !== null && Number.isFinite(x));
                return {n: s.length, finite: v.length,
                        spread: v.length ? Math.max(...v) - Math.min(...v) : 0};
            });
            const visible = c.root.offsetParent !== null;
            return {title, stats, visible};
        })"""
    )
    return found


def sliding_charts(page: Page, axis: str) -> dict[str, dict[str, Any]] | None:
    """The four sliding-mode charts of `axis` ("1: x", ...), visible and carrying samples."""
    want = {
        "s": f"axis {axis}: s (eq. 16)",
        "s1": f"axis {axis}: s₁ = s − s_d",
        "sigma": f"axis {axis}: σ",
        "phase": f"axis {axis}: phase portrait",
    }
    got: dict[str, dict[str, Any]] = {}
    for c in charts(page):
        for key, prefix in want.items():
            if c["title"].startswith(prefix) and c["visible"]:
                got[key] = c
    if len(got) < 4:
        return None
    # more than the placeholder's two points, every value finite, and the signals moving
    for c in got.values():
        if c["stats"][0]["n"] <= 2 or any(s["finite"] != s["n"] for s in c["stats"]):
            return None
        if c["stats"][1]["spread"] <= 0.0:
            return None
    return got


def test_the_sliding_mode_plots_switch_on_and_carry_the_runs_samples(server: str) -> None:
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        try:
            page = new_page(browser, viewport={"width": 1366, "height": 768})
            open_lab(page, api, server)
            page.get_by_role("button", name="Play").click()
            wait_until("simulated time to advance", lambda: live(api)["t"] > 0.5, 60.0)

            # hidden until switched on: no sliding chart is shown
            assert not any(c["visible"] and "eq. 32" in c["title"] for c in charts(page))
            # the group is a tab of the plots' panel (app/ui/plots.py), its folder inside
            page.get_by_role("tab", name="Sliding mode").click()
            page.get_by_text("Sliding mode", exact=True).last.click()
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_text("Show sliding-mode plots", exact=True).click()
            got = wait_until(
                "the sliding-mode charts with the run's samples",
                lambda: sliding_charts(page, "1: x"),
                60.0,
                explain=lambda: [c["title"] for c in charts(page)],
            )
            # the phase portrait: the samples and the sliding line x_bar_dot = -Lambda_x x_bar
            assert "Λ_x" in got["phase"]["title"]
            assert got["phase"]["stats"][2]["spread"] > 0.0
            note = page.get_by_text("s₁ changed sign", exact=False).first
            note.wait_for()
            assert "samples" in note.inner_text()

            # another axis: the titles and data follow
            choose(page, "Axis", "2: y")
            wait_until("axis 2's charts", lambda: sliding_charts(page, "2: y"), 60.0)
            # the picture: the charts from s1 down (the panel scrolls; s and s_d just above)
            page.locator(".u-title", has_text="s₁ = s − s_d").first.scroll_into_view_if_needed()
            settled_shot(page, "sliding-plots.png", scene=False)  # uPlot's drawing finished
            page.locator(".u-title", has_text="phase portrait").first.scroll_into_view_if_needed()
            settled_shot(page, "sliding-phase.png", scene=False)
        except BaseException:
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            for i, pg in enumerate(browser.contexts[0].pages if browser.contexts else []):
                pg.screenshot(path=ARTIFACTS / f"sliding-failure-{i}.png", full_page=True)
            raise
