"""The lab in a real browser: Debian's Chromium, headless, driven by Playwright.

One server (`python -m app.cli serve --port 0`), one page, one scenario, as a student would:
open /lab/, wait for the 3D scene to show (pixel variance of the canvas), move a gain slider
and see the server's gain change (GET /api/live), press Play and see the simulated time advance
and the force plot change (and its time axis follow), inject friction mid-run, switch the
surface and see the scene change. Screenshots are saved
under tmp/artifacts/ (or $FORCELAB_ARTIFACTS) to be looked at.

Skips only when /usr/bin/chromium is missing (run-tests installs it when it runs as root).
Playwright's own browsers are never used: `executable_path` points at the Debian package.
"""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import numpy as np
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip(
        "Chromium is not installed at /usr/bin/chromium (./run-tests installs it with apt-get "
        "when it runs as root; or `apt-get install chromium`)",
        allow_module_level=True,
    )

from lab_page import (  # noqa: E402
    ACTION_TIMEOUT_MS,
    ARTIFACTS,
    CLIENT_THROTTLE,
    MIN_SCENE_STD,
    SCENE_TIMEOUT,
    chromium,
    enter,
    grey,
    live,
    new_page,
    press_until,
    scene_shot,
    scene_unlike,
    sim_time_shown,
    wait_until,
)
from playwright.sync_api import Page  # noqa: E402

from tests.serving import TEACHER_HEADERS  # noqa: E402


def plot_x_range(page: Page) -> tuple[float, float]:
    """x range of the first live plot shown (plots in a hidden tab are not), from viser's uPlot
    test point."""
    ranges = page.evaluate(
        "() => Object.values(window.__viserTestpoints?.uplots ?? {})"
        ".filter(p => p.chart.root.offsetParent !== null)"
        ".map(p => [p.chart.scales.x.min, p.chart.scales.x.max,"
        " p.chart.root.getBoundingClientRect().top])"
    )
    assert ranges, "no uPlot chart registered"
    lo, hi, _ = min(ranges, key=lambda r: r[2])
    return float(lo), float(hi)


def test_a_student_session_in_chromium(server: str) -> None:
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        try:
            page = new_page(browser)
            page.goto(f"{server}/lab/")

            # The session exists once the client has sent its first camera message.
            wait_until("the live session", lambda: api.get("/api/live").json(), 60.0)
            first = live(api)
            assert first["preset"] == "exp1" and first["status"] == "paused"

            # The 3D scene shows: the canvas is no longer blank.
            wait_until(
                "the 3D scene to draw",
                lambda: scene_shot(page).std() > MIN_SCENE_STD,
                SCENE_TIMEOUT,
            )
            notice = page.locator(".mantine-Notification-root button")
            if notice.count():
                notice.first.click()
            time.sleep(1.0)
            plane_scene = scene_shot(page, "lab-loaded.png")

            # A gain slider moves in the page; the server's gain follows.
            page.get_by_text("Gains", exact=True).click()
            label = page.locator("label", has_text="log₁₀ ξ₂").first  # the paper's notation
            slider_id = label.get_attribute("for")
            box = page.locator(f'[id="{slider_id}"] + .mantine-NumberInput-root input')
            enter(box, "-2.5")
            xi2 = wait_until(
                "the server's xi2 to change",
                lambda: (g := live(api)["gains"]["xi2"]) != first["gains"]["xi2"] and g,
            )
            assert xi2 == pytest.approx(10**-2.5, rel=1e-3)
            assert page.locator("[role=slider]").count() >= 10
            text_box = page.locator(
                ".mantine-Flex-root", has=page.get_by_text("ξ₂", exact=True)
            ).last.locator("input")
            assert float(text_box.input_value()) == pytest.approx(xi2, rel=1e-3)

            # A value the analysis forbids is refused next to the control; the gain is kept.
            enter(text_box, "-1")
            warning = page.get_by_text("⚠").first
            warning.wait_for(timeout=ACTION_TIMEOUT_MS)
            assert "xi_2 > 0" in warning.inner_text()
            assert float(text_box.input_value()) == pytest.approx(xi2, rel=1e-3)
            assert live(api)["gains"]["xi2"] == xi2

            # Play: simulated time advances, in the status line and on the server; the force
            # plot is redrawn.
            # (the plots' panel, docked left of the scene: a chart in it is replaced by a new one
            # when its y range changes, so the shot is of the panel's region, not of one chart)
            plots_region = page.locator('[data-dock-region="left"]').first.bounding_box()
            assert plots_region is not None
            before_plot = grey(page.screenshot(clip=plots_region))
            page.get_by_role("button", name="Play").click()
            wait_until("simulated time to advance", lambda: live(api)["t"] > 0.3, 30.0)
            wait_until("the status line to show it", lambda: sim_time_shown(page) > 0.3)
            after_plot = grey(page.screenshot(clip=plots_region))
            # (the panel's texts may change its height by a pixel meanwhile: compare the overlap)
            h, w = np.minimum(before_plot.shape, after_plot.shape)
            change = np.abs(after_plot[:h, :w] - before_plot[:h, :w]).mean()
            assert change > 0.5, "the plots did not change"
            # ... and its time axis follows the simulated time (a moving window, not pinned).
            t_now = live(api)["t"]
            x_max = wait_until(
                "the plot's time axis to follow",
                lambda: (x := plot_x_range(page)[1]) > 0.5 * t_now and x,
            )
            assert x_max > 0.3
            # Inject friction mid-run: a model at once, then mu typed and Enter.
            page.get_by_label("Contact friction", exact=True).click()
            page.get_by_role("option", name="coulomb", exact=True).click()
            wait_until("coulomb friction", lambda: live(api)["friction"] == "coulomb")
            mu = page.locator(
                ".mantine-Flex-root", has=page.get_by_text("μ", exact=True)
            ).last.locator("input")
            enter(mu, "0.2")
            wait_until(
                "mu = 0.2 in force",
                lambda: any(e["detail"].get("mu") == 0.2 for e in live(api)["events"]),
                explain=lambda: live(api),
            )
            # exp1 with the lab's gains may have finished its 10 s already at 1x: that stops too
            stopped = ("paused", "failed", "finished")
            press_until(page, "Pause", lambda: live(api)["status"] in stopped)
            scene_shot(page, "lab-played.png")

            # Switch the surface: the server runs on the sphere and the scene shows it.
            page.get_by_label("Surface", exact=True).click()
            page.get_by_role("option", name="sphere").click()
            wait_until("the sphere", lambda: live(api)["surface"] == "sphere")
            # (plane -> sphere restarts the run: the timeline's first change names the surface)
            assert any("surface" in e["detail"] for e in live(api)["events"])
            scene_unlike(page, plane_scene, "the sphere in the scene", "lab-sphere.png", least=2.0)

            # Run Section 5: load sec5 (T = 0.1 ms) and play; its simulated time advances.
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_label("Preset", exact=True).click()
            page.get_by_role("option", name="sec5", exact=True).click()
            wait_until("sec5 loaded", lambda: live(api)["preset"] == "sec5")
            assert live(api)["T"] == pytest.approx(1e-4)
            press_until(page, "Play", lambda: live(api)["t"] > 0.2, tries=3)
            assert live(api)["status"] in ("playing", "finished")
            scene_shot(page, "lab-sec5-played.png")
        except BaseException:
            for i, pg in enumerate(browser.contexts[0].pages if browser.contexts else []):
                ARTIFACTS.mkdir(parents=True, exist_ok=True)
                pg.screenshot(path=ARTIFACTS / f"lab-failure-{i}.png", full_page=True)
            raise
