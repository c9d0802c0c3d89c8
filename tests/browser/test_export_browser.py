"""The exported replay page in Debian's Chromium, opened from a file:// URL with the network cut.

As a lecturer would use it: `forcelab export` writes the page, the browser opens the file, the
arm is drawn, the time slider moves the arm and the plots' cursor, and a comparison export shows
the second run (ghost arm, second series). Every request that is not file:// or data: is
aborted and recorded; none may happen. Screenshots go to tmp/artifacts/.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Page, Route

from app.cli import main as forcelab
from app.runs.jobs import RunExecutor
from app.runs.store import RunStore
from sim.engine.runner import run
from sim.experiments import PRESETS, with_overrides
from tests.browser.lab_page import (
    ACTION_TIMEOUT_MS,
    ARTIFACTS,
    MIN_SCENE_STD,
    chromium,
    new_page,
)

LOAD_TIMEOUT = ACTION_TIMEOUT_MS  # [ms] the page parses its inline data and draws once


@pytest.fixture(scope="module")
def pages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """exp1 alone and exp1 against exp1 without friction (as the paper draws Figs. 2 and 5)."""
    data = tmp_path_factory.mktemp("export-data")
    store = RunStore(data)
    ids = []
    for name, change in (("exp1, friction", {}), ("exp1, no friction", {"friction": "none"})):
        settings = {"duration": 4.0, **change}  # the printed gains, on the plausible plant
        trace = run(with_overrides(PRESETS["exp1"], settings))
        rid = store.create("exp1", "paper", settings, name=name)
        RunExecutor(store)._finish(rid, trace)
        ids.append(rid)
    out = tmp_path_factory.mktemp("export-pages")
    single, compared = out / "exp1.html", out / "exp1_vs_exp2.html"
    assert forcelab(["export", ids[0], "--out", str(single), "--data-dir", str(data)]) == 0
    args = ["export", ids[0], "--compare", ids[1], "--out", str(compared), "--data-dir", str(data)]
    assert forcelab(args) == 0
    return {"single": single, "compared": compared}


@pytest.fixture(scope="module")
def browser_page() -> Iterator[tuple[Page, list[str], list[str]]]:
    """A Chromium page that may load file:// and data: only; (page, requests, blocked)."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    requests: list[str] = []
    blocked: list[str] = []
    with chromium() as browser:
        page = new_page(browser)
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))

        def guard(route: Route) -> None:
            url = route.request.url
            requests.append(url)
            if url.startswith(("file://", "data:")):
                route.continue_()
            else:
                blocked.append(url)
                route.abort()

        page.route("**/*", guard)
        yield page, requests, blocked
        assert not errors, errors


def open_page(page: Page, path: Path) -> None:
    page.goto(path.resolve().as_uri())
    page.wait_for_function("() => document.body.dataset.ready === '1'", timeout=LOAD_TIMEOUT)


def shot(page: Page, selector: str, name: str | None = None) -> np.ndarray:
    png = page.locator(selector).screenshot()
    if name:
        (ARTIFACTS / name).write_bytes(png)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def set_time(page: Page, t: float) -> None:
    """Move the time slider as a person does (its input event), wait for the redraw."""
    draws = page.evaluate("window.forcelabReplay.state.draws")
    page.locator("#time").fill(f"{t:.3f}")
    page.wait_for_function(
        f"() => window.forcelabReplay.state.draws > {draws}", timeout=ACTION_TIMEOUT_MS
    )
    page.wait_for_timeout(100)


def arm_pixels_changed(a: np.ndarray, b: np.ndarray) -> int:
    """Pixels that changed where either image shows the arm's neutral grey (not the coloured
    trail, path or surface, not the near-white background)."""

    def grey(img: np.ndarray) -> np.ndarray:
        r, g, b_ = img[..., 0], img[..., 1], img[..., 2]
        return (abs(r - g) < 12) & (abs(g - b_) < 12) & (img.mean(axis=2) < 232)

    changed = np.abs(a - b).sum(axis=2) > 60
    return int((changed & (grey(a) | grey(b))).sum())


def cursor_column(img: np.ndarray) -> int:
    """x of the plot's cursor: the column with the most near-black pixels."""
    dark = (img < 60).all(axis=2).sum(axis=0)
    return int(np.argmax(dark))


def test_the_replay_plays_offline_and_the_slider_moves_arm_and_cursor(
    pages: dict[str, Path], browser_page: tuple[Page, list[str], list[str]]
) -> None:
    page, requests, blocked = browser_page
    open_page(page, pages["single"])
    replay: dict[str, Any] = page.evaluate(
        "({t0: window.forcelabReplay.t0, t1: window.forcelabReplay.t1,"
        " runs: window.forcelabReplay.runs})"
    )
    assert replay["runs"] == 1
    assert replay["t1"] == pytest.approx(3.99, abs=0.02)
    set_time(page, 0.3)
    page.screenshot(path=str(ARTIFACTS / "export-single-early.png"))
    view_early = shot(page, "#view", "export-view-early.png")
    plot_early = shot(page, 'canvas[data-plot="position"]')
    assert view_early.mean(axis=2).std() > MIN_SCENE_STD  # the arm is drawn, not a blank canvas
    set_time(page, 3.7)
    page.screenshot(path=str(ARTIFACTS / "export-single-late.png"))
    view_late = shot(page, "#view", "export-view-late.png")
    plot_late = shot(page, 'canvas[data-plot="position"]')
    assert arm_pixels_changed(view_early, view_late) > 200
    x0, x1 = cursor_column(plot_early), cursor_column(plot_late)
    width = plot_late.shape[1]
    assert 0.55 * width < x1 - x0 < 0.9 * width  # 3.4 s of 4 s, inside the plot's margins
    assert "t = 3.700 s" in page.locator("#clock").inner_text()
    for words in ("exp1, friction", "duration", "max position error after settling"):
        assert words in page.locator("body").inner_text()
    # the close-up follows the tool: the trail and the desired path on the plate
    page.select_option("#camera", "close")
    set_time(page, 3.0)
    close = shot(page, "#view", "export-view-close-up.png")
    assert arm_pixels_changed(view_late, close) > 2000
    page.select_option("#camera", "overview")
    # play: time advances by itself
    page.locator("#time").fill("0")
    page.locator("#play").click()
    page.wait_for_function("() => window.forcelabReplay.state.t > 0.2", timeout=ACTION_TIMEOUT_MS)
    page.locator("#play").click()
    assert page.locator("#play").inner_text() == "Play"
    assert not blocked, blocked
    assert requests and all(u.startswith(("file://", "data:")) for u in requests)


def test_the_comparison_export_shows_both_runs(
    pages: dict[str, Path], browser_page: tuple[Page, list[str], list[str]]
) -> None:
    page, requests, blocked = browser_page
    open_page(page, pages["single"])
    set_time(page, 2.0)
    single_view = shot(page, "#view")
    single_plot = shot(page, 'canvas[data-plot="position"]')
    open_page(page, pages["compared"])
    assert page.evaluate("window.forcelabReplay.runs") == 2
    set_time(page, 2.0)
    page.screenshot(path=str(ARTIFACTS / "export-compared.png"))
    page.screenshot(path=str(ARTIFACTS / "export-compared-full.png"), full_page=True)
    compared_view = shot(page, "#view")
    compared_plot = shot(page, 'canvas[data-plot="position"]', "export-compared-plot.png")
    legend = page.locator("#legend").inner_text()
    assert "exp1, friction" in legend and "exp1, no friction" in legend

    # the ghost arm: translucent blue where the single page has none
    def bluish(img: np.ndarray) -> int:
        return int(((img[..., 2] - img[..., 0]) > 40).sum())

    assert bluish(compared_view) > bluish(single_view) + 500
    # the second series: the same plot (same size, same time) differs from the single run's
    assert compared_plot.shape == single_plot.shape
    assert (np.abs(compared_plot - single_plot).sum(axis=2) > 60).sum() > 500

    # ... by more line pixels, not only a rescaled axis: b's lines (dotted, thinner and
    # translucent: sim.study.style.COMPARE) are ink where the single page has none
    def tinted(img: np.ndarray) -> np.ndarray:
        return np.asarray((img.max(axis=2) - img.min(axis=2)) > 40)

    new_ink = int((tinted(compared_plot) & ~tinted(single_plot)).sum())
    assert new_ink > 200, new_ink  # measured: 470 (of 2443 tinted in the single plot)
    assert not blocked, blocked
    assert all(u.startswith(("file://", "data:")) for u in requests)
