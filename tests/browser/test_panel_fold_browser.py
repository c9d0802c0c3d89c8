"""The controls a student needs while a run plays are above the fold at 1366 x 768 (issue 17,
item 1), in Chromium.

One server, one page at lab_page's 1366 x 768: after the page loads, without scrolling the panel,
the Run folder's Play, Pause and Speed and the Friction folder's Contact friction choice and its
Inject button lie inside the viewport (their bounding boxes against the viewport's height), and
Inject sits right under the choice (choosing and injecting together). Pressing Inject there
injects (the live run's friction changes). The shot is tmp/artifacts/panel-fold.png.
"""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ARTIFACTS,
    CLIENT_THROTTLE,
    VIEWPORT,
    choose,
    chromium,
    live,
    new_page,
    open_lab,
    wait_until,
)
from playwright.sync_api import Locator  # noqa: E402

from tests.serving import TEACHER_HEADERS  # noqa: E402


def box_of(what: str, locator: Locator) -> dict[str, float]:
    box = locator.bounding_box()
    assert box is not None, f"{what} is not drawn"
    return {"top": box["y"], "bottom": box["y"] + box["height"], "left": box["x"]}


def test_play_speed_friction_and_inject_are_above_the_fold(server: str) -> None:
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        page = new_page(browser)
        open_lab(page, api, server)
        inject = page.get_by_role("button", name="Inject", exact=True)
        wait_until("the Inject button", lambda: inject.count() == 1 and inject.is_visible())
        boxes = {
            "Play": box_of("Play", page.get_by_role("button", name="Play", exact=True)),
            "Pause": box_of("Pause", page.get_by_role("button", name="Pause", exact=True)),
            "Speed": box_of("Speed", page.get_by_label("Speed", exact=True)),
            "Contact friction": box_of(
                "Contact friction", page.get_by_label("Contact friction", exact=True)
            ),
            "Inject": box_of("Inject", inject),
        }
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "panel-fold.png"))
        assert page.evaluate("() => document.scrollingElement.scrollTop") == 0
        for name, box in boxes.items():
            assert 0 <= box["top"] and box["bottom"] <= VIEWPORT["height"], (name, boxes)
        # Inject right under the choice: nothing of the folder between them
        choice, button = boxes["Contact friction"], boxes["Inject"]
        assert 0 <= button["top"] - choice["bottom"] <= 24, boxes
        mu = page.locator(".mantine-Flex-root", has=page.get_by_text("μ", exact=True)).last.locator(
            "input"
        )
        assert box_of("μ", mu)["top"] > button["bottom"], boxes  # the numbers follow
        # and it injects from where it is: a model, then mu typed (no Enter) and Inject
        choose(page, "Contact friction", "coulomb")
        wait_until("coulomb", lambda: live(api)["friction"] == "coulomb", 60.0)
        mu.fill("0.3")
        time.sleep(4 * CLIENT_THROTTLE)  # (lab_page.CLIENT_THROTTLE: a person's pause)
        inject.click()
        wait_until(
            "mu = 0.3 injected",
            lambda: any(e["detail"].get("mu") == 0.3 for e in live(api)["events"]),
            60.0,
            explain=lambda: live(api)["events"],
        )
