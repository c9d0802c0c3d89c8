"""Lesson 1 in a real browser, as a student walks it: Debian's Chromium, headless, Playwright.

Open /lab/, open the Lesson folder, type a name, choose lesson 1, press "Set up this step"
(the server loads exp1 with the lab's gains), answer the prediction, press Play and see the
step's three checkpoints turn green in the page, and the same checkpoints recorded as met in
the server's progress table (SQLite, DATA_DIR/forcelab.sqlite). Then Next, reload the page,
type the same name, choose lesson 1 again: the lesson opens at step 2 and step 1 shows its
checkpoints as met. Screenshots under tmp/artifacts/ (or $FORCELAB_ARTIFACTS).
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ACTION_TIMEOUT_MS,
    ARTIFACTS,
    CLIENT_THROTTLE,
    chromium,
    enter,
    live,
    new_page,
    wait_until,
)
from playwright.sync_api import Page  # noqa: E402

from app.lessons.lesson import LESSONS_DIR, load_lesson  # noqa: E402
from tests.serving import TEACHER_HEADERS, running_server  # noqa: E402

LESSON_1 = "1 · Friction does not matter: Experiments 1 and 2"
#: How many steps lesson 1 has (read from its file, as the panel counts them).
N_STEPS = len(load_lesson(LESSONS_DIR / "01-friction.md").steps)
STUDENT = "Ada L"
#: The checkpoints of lesson 1's first step, as the lesson file states them (lessons are data:
#: the test reads them, so a reworded lesson does not need a new test).
EXP1_CHECKS = tuple(
    cp.label.split(":")[0]
    for cp in load_lesson(LESSONS_DIR / "01-friction.md").steps[0].checkpoints
)


@pytest.fixture(scope="module")
def lesson_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    data = tmp_path_factory.mktemp("forcelab-lesson")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with (
        open(ARTIFACTS / "server-lesson-browser.log", "w") as log,
        running_server(data, log=log) as url,
    ):
        yield url, data


def progress_rows(data: Path) -> list[tuple[Any, ...]]:
    db = data / "forcelab.sqlite"
    if not db.exists():
        return []
    with sqlite3.connect(db) as con:
        try:
            # Kept under the browser's identity (id:...), the typed name as its label.
            return list(con.execute("SELECT label, lesson, step, met FROM lesson_progress"))
        except sqlite3.OperationalError:  # the table is created with the first session
            return []


def open_lesson(page: Page, api: httpx.Client, name: str) -> None:
    """The Lesson folder open, the name typed, lesson 1 chosen."""
    wait_until("the live session", lambda: api.get("/api/live").json(), 60.0)
    notice = page.locator(".mantine-Notification-root button")
    if notice.count():
        notice.first.click()
    page.get_by_text("Lesson", exact=True).first.click()
    box = page.locator(
        ".mantine-Flex-root", has=page.get_by_text("Your name", exact=True)
    ).last.locator("input")
    box.wait_for(timeout=ACTION_TIMEOUT_MS)
    enter(box, name)
    time.sleep(4 * CLIENT_THROTTLE)
    page.get_by_label("Lesson", exact=True).click()
    page.get_by_role("option", name=LESSON_1).click()
    page.get_by_text("Lesson 1: Friction does not matter").wait_for(timeout=ACTION_TIMEOUT_MS)


def checks_text(page: Page) -> str:
    """The Checkpoints paragraph of the Lesson folder as the page shows it."""
    block = page.locator("p", has_text="Checkpoints")
    return block.last.inner_text() if block.count() else ""


def panel_shot(page: Page, name: str) -> None:
    page.screenshot(path=ARTIFACTS / name, clip={"x": 960, "y": 0, "width": 440, "height": 900})


def test_lesson_1_from_set_up_to_green(lesson_server: tuple[str, Path]) -> None:
    server, data = lesson_server
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        try:
            page = new_page(browser)
            page.goto(f"{server}/lab/")
            open_lesson(page, api, STUDENT)
            first = page.get_by_text(f"Step 1 of {N_STEPS}: Experiment 1")
            first.wait_for(timeout=ACTION_TIMEOUT_MS)

            # Change the lab away from the step first: the panel must say it is not set up.
            page.get_by_label("Preset", exact=True).click()
            page.get_by_role("option", name="exp2", exact=True).click()
            wait_until("exp2 loaded", lambda: live(api)["preset"] == "exp2")
            page.get_by_text("The lab is not set up for this step").wait_for(
                timeout=ACTION_TIMEOUT_MS
            )

            # Set up this step: the server runs exp1 with the lab's gain set again.
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_role("button", name="Set up this step").click()
            wait_until("exp1 set up", lambda: live(api)["preset"] == "exp1", 15.0)
            wait_until(
                "the panel to accept the set-up",
                lambda: page.get_by_text("The lab is not set up for this step").count() == 0,
                15.0,
            )
            # Predict: the explanation appears once an answer is chosen.
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_label("Your prediction", exact=True).click()
            page.get_by_role("option", name="Of the same order (within a factor of 2)").click()
            page.get_by_text("as the lesson expects").wait_for(timeout=ACTION_TIMEOUT_MS)
            panel_shot(page, "lesson-1-set-up.png")

            # Play: the three checkpoints of step 1 turn green once 10 s have run.
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_role("button", name="Play").click()
            wait_until("the run to start", lambda: live(api)["t"] > 0.2, 30.0)
            for label in EXP1_CHECKS:
                wait_until(f"✓ {label}", lambda lb=label: f"✓ {lb}" in checks_text(page), 120.0)
            assert "✗" not in checks_text(page) and "…" not in checks_text(page)
            mark = page.locator("span", has_text="✓").first
            assert mark.evaluate("e => getComputedStyle(e).color") == "rgb(43, 138, 62)"  # green
            panel_shot(page, "lesson-1-green.png")
            page.screenshot(path=ARTIFACTS / "lesson-1-page.png")

            # The lesson saved the step's run in the run store (for the comparison view).
            state = page.locator("p", has_text="Measured: the run reached")
            text = wait_until(
                "the lesson to save the run",
                lambda: state.count() == 1 and "Saved as run" in (t := state.inner_text()) and t,
                30.0,
                explain=lambda: [p.inner_text() for p in state.all()],
            )
            run_id = text.split("Saved as run")[1].strip(" .")
            record = wait_until(
                "the saved run to be written",
                lambda: (r := api.get(f"/api/runs/{run_id}").json()).get("status") == "done" and r,
                60.0,
            )
            assert (record["preset"], record["source"]) == ("exp1", "live")

            # The server recorded the checkpoints as met, for this student and lesson.
            rows = wait_until("progress in the store", lambda: progress_rows(data), 15.0)
            ((student, lesson, step, met),) = rows
            assert (student, lesson, step) == (STUDENT, "friction", 0)
            met_labels = json.loads(met)["exp1"]
            assert len(met_labels) == 3
            assert all(any(m.startswith(x) for m in met_labels) for x in EXP1_CHECKS)

            # Next saves the step; after a reload the same name brings it back.
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_role("button", name="Next").click()
            page.get_by_text(f"Step 2 of {N_STEPS}").wait_for(timeout=ACTION_TIMEOUT_MS)
            wait_until("step 2 saved", lambda: progress_rows(data)[0][2] == 1, 15.0)
            page.reload()
            open_lesson(page, api, STUDENT)
            page.get_by_text(f"Step 2 of {N_STEPS}").wait_for(timeout=ACTION_TIMEOUT_MS)
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_role("button", name="Back").click()
            page.get_by_text(f"Step 1 of {N_STEPS}").wait_for(timeout=ACTION_TIMEOUT_MS)
            text = wait_until(
                "step 1's checkpoints met", lambda: (t := checks_text(page)).count("✓") == 3 and t
            )
            assert text.count("met in an earlier run") == 3
            panel_shot(page, "lesson-1-after-reload.png")
            # The theory recap: the paper's equations as Unicode text (no LaTeX in viser 1.1.1).
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_text("Theory recap", exact=True).click()
            recap = page.get_by_text("Theory recap: why friction needs no model")
            recap.wait_for(timeout=ACTION_TIMEOUT_MS)
            recap.scroll_into_view_if_needed()
            panel_shot(page, "lesson-1-theory.png")
        except BaseException:
            for i, pg in enumerate(browser.contexts[0].pages if browser.contexts else []):
                ARTIFACTS.mkdir(parents=True, exist_ok=True)
                pg.screenshot(path=ARTIFACTS / f"lesson-failure-{i}.png", full_page=True)
            raise
