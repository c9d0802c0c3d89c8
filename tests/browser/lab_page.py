"""What the browser tests share: Chromium's flags, waiting, screenshots, the live session."""

from __future__ import annotations

import io
import os
import re
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Browser, FloatRect, Locator, Page, sync_playwright

from tests.waiting import wait_for

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = Path(os.environ.get("FORCELAB_ARTIFACTS", ROOT / "tmp" / "artifacts"))
#: The flags that give WebGL2 through SwiftShader in headless Debian Chromium.
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
#: A student's laptop (and a projector's common resolution).
VIEWPORT = {"width": 1366, "height": 768}
#: The 3D scene's canvas (three.js marks it data-engine); the plots and the control panel are
#: docked beside it (app/ui/plots.py), so a shot of the scene is clipped to the canvas's box.
SCENE_CANVAS = "canvas[data-engine]"
SCENE_TIMEOUT = 90.0  # [s] the 3D scene took 8-13 s on 2 busy cores
MIN_SCENE_STD = 10.0  # grey-level standard deviation of a drawn scene (blank: about 0-3)
#: [ms] The deadline of one browser action (a click, a screenshot, a navigation). Not a wait:
#: an action returns as soon as it is done. A screenshot needs a new WebGL frame, drawn on the
#: CPU by SwiftShader; at a load of 8 on 2 cores one took more than Playwright's default 30 s.
ACTION_TIMEOUT_MS = 180_000


@contextmanager
def chromium() -> Iterator[Browser]:
    """Debian's Chromium, headless with FLAGS, closed when the walk ends (or fails)."""
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS)
        try:
            yield browser
        finally:
            browser.close()


def new_page(browser: Browser, **options: Any) -> Page:
    """A page with the lab's viewport and deadlines that hold on a busy machine."""
    options.setdefault("viewport", VIEWPORT)
    page = browser.new_page(**options)
    page.set_default_timeout(ACTION_TIMEOUT_MS)
    page.set_default_navigation_timeout(ACTION_TIMEOUT_MS)
    return page


def wait_until(
    what: str,
    cond: Callable[[], Any],
    timeout: float = 30.0,
    explain: Callable[[], Any] | None = None,
) -> Any:
    """tests.waiting.wait_for in the walks' order (what first), polled as a page changes."""
    return wait_for(cond, timeout, every=0.25, what=what, explain=explain)


#: Viser's client sends all GUI messages through one throttle (50 ms) that keeps only the
#: latest message: a message followed within 50 ms by another is lost. Focusing a box can make
#: the control that loses focus send its value (blur); typing into the new box at once, or
#: pressing Enter (the form's submit) at once after typing, would then drop the typed value. A
#: person is slower than that; the tests wait as long.
CLIENT_THROTTLE = 0.05  # [s]


def enter(box: Locator, text: str) -> None:
    """Focus an input, type `text`, press Enter: with a person's pauses (see CLIENT_THROTTLE)."""
    box.click()
    time.sleep(4 * CLIENT_THROTTLE)
    box.fill(text)
    time.sleep(4 * CLIENT_THROTTLE)
    box.press("Enter")


def press_until(
    page: Page, button: str, done: Callable[[], Any], tries: int = 3, patience: float = 5.0
) -> None:
    """Click a button until the server shows its effect, as a person clicks again.

    The viser client sends GUI messages through one 50 ms throttle that keeps only the latest
    (CLIENT_THROTTLE): a click that follows another message within it (the blur of a text box,
    say) is dropped. A student sees nothing happen and clicks again; so does this, after
    `patience` seconds. A click whose effect takes longer to show (a controller of one's own
    starts its process first) needs more patience: a second Play on a run that failed
    meanwhile starts it again.
    """
    for _ in range(tries):
        time.sleep(4 * CLIENT_THROTTLE)
        page.get_by_role("button", name=button).click()
        deadline = time.monotonic() + patience
        while time.monotonic() < deadline:
            if done():
                return
            time.sleep(0.25)
    pytest.fail(f"pressing {button!r} {tries} times had no effect on the server")


def grey(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)


def scene_box(page: Page) -> FloatRect:
    """The scene canvas's box in the page (where the dock layout put it)."""
    box = page.locator(SCENE_CANVAS).first.bounding_box()
    assert box is not None and box["width"] > 0, "no scene canvas"
    return box


def scene_shot(page: Page, name: str | None = None) -> np.ndarray:
    png = page.screenshot(clip=scene_box(page))
    if name is not None:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        (ARTIFACTS / name).write_bytes(png)
    return grey(png)


#: Two shots whose grey levels differ by less than this on average show the same picture.
ALIKE = 0.05


def settled_shot(
    page: Page, name: str | None = None, scene: bool = True, timeout: float = 60.0
) -> np.ndarray:
    """The scene (or the whole page) once it stopped changing: two shots in a row alike. A
    wait on what is drawn (a camera's move, a chart's redraw), not a pause of fixed length."""
    before: np.ndarray | None = None
    deadline = time.monotonic() + timeout
    while True:
        png = page.screenshot(clip=scene_box(page)) if scene else page.screenshot()
        now = grey(png)
        if before is not None and before.shape == now.shape:
            if np.abs(now - before).mean() < ALIKE:
                break
        if time.monotonic() > deadline:
            pytest.fail(f"the {'scene' if scene else 'page'} kept changing for {timeout} s")
        before = now
        time.sleep(0.25)
    if name is not None:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        (ARTIFACTS / name).write_bytes(png)
    return now


def scene_unlike(
    page: Page, before: np.ndarray, what: str, name: str | None = None, least: float = 0.3
) -> np.ndarray:
    """The scene once it differs from `before` by more than `least` grey levels on average
    (waited for: the server's change is drawn a few frames later), then settled."""

    def changed() -> bool:
        now = scene_shot(page)
        return now.shape == before.shape and float(np.abs(now - before).mean()) > least

    wait_until(what, changed, 60.0)
    return settled_shot(page, name)


def live(client: httpx.Client) -> dict[str, Any]:
    sessions = client.get("/api/live").json()
    assert len(sessions) == 1, sessions
    session: dict[str, Any] = sessions[0]
    return session


def sim_time_shown(page: Page) -> float:
    text = page.locator("p", has_text="real-time factor").first.inner_text()
    match = re.search(r"t = ([0-9.]+) s", text)
    assert match, text
    return float(match.group(1))


def open_lab(page: Page, api: httpx.Client, server: str, sessions: int = 1) -> None:
    """Open /lab/, wait for the session (its first camera message) and the drawn 3D scene."""
    page.goto(f"{server}/lab/")
    wait_until(
        "the live session",
        lambda: len(api.get("/api/live").json()) >= sessions,
        60.0,
    )
    wait_until(
        "the 3D scene to draw", lambda: scene_shot(page).std() > MIN_SCENE_STD, SCENE_TIMEOUT
    )
    notice = page.locator(".mantine-Notification-root button")
    if notice.count():
        notice.first.click()
    time.sleep(1.0)


def choose(page: Page, label: str, option: str, exact: bool = True) -> None:
    """Pick `option` in the dropdown labelled `label` (a substring of it if not exact)."""
    time.sleep(4 * CLIENT_THROTTLE)
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=exact).first.click()


def slider_box(page: Page, label: str) -> Locator:
    """The number box beside the slider labelled `label`."""
    slider_id = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f'[id="{slider_id}"] + .mantine-NumberInput-root input')
