"""Lesson 10's sweep step and lesson 13's initial error in a real browser, as a student walks
them: Debian's Chromium, headless, Playwright, the real server (conftest's `server`).

1. Lesson 10 (tuning), its μ-cliff step: press "Run the sweep", see the progress, then the
   table μ → whether the run stopped and the step's checkpoints ticked; the table and the
   checkpoints' values are those `forcelab lesson check tuning` reports for the step (read from
   the command's output here, never written down), and the table is saved with the step's
   progress (the teacher's /api/class shows it).
2. Lesson 13 (locality), its first step: Set up this step, then the Plant folder's "Start off
   the path" form (a start the step does not ask for: the panel says so; the step's start
   again: it does not), Play: the run starts off the path (the first checkpoint's initial
   position error, about 10 mm) and both checkpoints turn green.

Screenshots at 1366x768 under tmp/artifacts/ (or $FORCELAB_ARTIFACTS): lesson-sweep-*.png,
lesson-locality-*.png.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ACTION_TIMEOUT_MS,
    ARTIFACTS,
    CLIENT_THROTTLE,
    ROOT,
    choose,
    chromium,
    enter,
    live,
    new_page,
    open_lab,
    press_until,
    settled_shot,
    wait_until,
)
from playwright.sync_api import Page  # noqa: E402

from app.lessons.lesson import LESSONS_DIR, load_lessons  # noqa: E402
from app.ui.lesson_panel import lesson_label  # noqa: E402
from app.ui.plots import AXES_CHOICES  # noqa: E402
from sim.spec import SETTINGS  # noqa: E402
from tests.serving import TEACHER_HEADERS  # noqa: E402

pytestmark = pytest.mark.slow  # each walk takes a minute or more on 2 busy cores

LESSONS = load_lessons(LESSONS_DIR)
TUNING, LOCALITY = LESSONS["tuning"], LESSONS["locality"]
CLIFF = TUNING.steps[TUNING.step_index("mu_cliff")]
SMALL = LOCALITY.steps[0]
STUDENT = "Ada L"
#: The box of the Start off the path form, labelled as sim/spec.py labels it.
START_BOX = SETTINGS["position_error0"].form_label
#: The plots' y axes that show every value (the first 0.2 s too).
FIT_ALL = next(c for c in AXES_CHOICES if c.startswith("fit"))
#: The swept setting as the panel names it: the paper's symbol (μ), as the step's text does.
SWEPT = SETTINGS[CLIFF.sweep.setting].form_label if CLIFF.sweep else ""


def check_report(lesson: str, step: str) -> tuple[list[tuple[float, float]], dict[str, float]]:
    """What `forcelab lesson check LESSON` prints for one sweep step: its table (value, metric)
    and each checkpoint's value (by label), the step's own rows (not its negative control's)."""
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "lesson", "check", lesson],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    ).stdout
    values: dict[str, float] = {}
    table: list[tuple[float, float]] = []
    mine = False
    for line in out.splitlines():
        cells = re.split(r"\s{2,}", line.strip())
        if line.startswith(f"{step} "):
            mine = "negative control" not in line
            if mine:
                values[cells[1]] = float(cells[2])
        elif mine and cells[0].startswith("sweep "):
            table = [
                (float(v), float(x)) for v, x in (cell.split(":") for cell in cells[1].split(","))
            ]
            mine = False
    assert table and values, out
    return table, values


def open_lesson(page: Page, label: str, n_steps: int) -> None:
    """The Lesson folder open, the student's name typed, the lesson chosen: at its step 1."""
    page.get_by_text("Lesson", exact=True).first.click()
    box = page.locator(
        ".mantine-Flex-root", has=page.get_by_text("Your name", exact=True)
    ).last.locator("input")
    box.wait_for(timeout=ACTION_TIMEOUT_MS)
    enter(box, STUDENT)
    choose(page, "Lesson", label)
    page.get_by_text(f"Step 1 of {n_steps}").wait_for(timeout=ACTION_TIMEOUT_MS)


def checks_text(page: Page) -> str:
    block = page.locator("p", has_text="Checkpoints")
    return block.last.inner_text() if block.count() else ""


def shown_value(text: str, label: str) -> float:
    """The value the Checkpoints paragraph shows for a checkpoint: "✓ LABEL: 1.1 (needs ...)"."""
    match = re.search(re.escape(label) + r": ([-0-9.e+]+|no value)", text)
    assert match, (label, text)
    return math.nan if match.group(1) == "no value" else float(match.group(1))


def no_session(api: httpx.Client) -> None:
    """The walk before this one closed its page: its session has left the server's list."""
    wait_until("no live session", lambda: not api.get("/api/live").json(), 60.0)


def panel_shot(page: Page, name: str) -> None:
    """The control panel (the right of the page) at the lab's 1366x768."""
    page.screenshot(path=ARTIFACTS / name, clip={"x": 1000, "y": 0, "width": 366, "height": 768})


def failure_shots(browser: object, name: str) -> None:
    for i, pg in enumerate(browser.contexts[0].pages if browser.contexts else []):  # type: ignore[attr-defined]
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        pg.screenshot(path=ARTIFACTS / f"{name}-failure-{i}.png", full_page=True)


def test_lesson_10_runs_the_mu_sweep_and_shows_its_table(server: str) -> None:
    cli_table, cli_values = check_report("tuning", CLIFF.id)
    assert CLIFF.sweep is not None
    assert [v for v, _ in cli_table] == list(CLIFF.sweep.values)
    n = len(TUNING.steps)
    k = TUNING.step_index(CLIFF.id) + 1
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        try:
            page = new_page(browser)
            open_lab(page, api, server)
            open_lesson(page, lesson_label(TUNING), n)
            for i in range(2, k + 1):  # Next, step after step, to the μ-cliff step
                press_until(
                    page, "Next", lambda i=i: page.get_by_text(f"Step {i} of {n}").count() > 0
                )
            page.get_by_text(f"Step {k} of {n}: {CLIFF.title}").wait_for(timeout=ACTION_TIMEOUT_MS)
            assert checks_text(page).count("press Run the sweep") == len(CLIFF.checkpoints)

            # Every text the page shows while the sweep runs, kept by the page itself: the
            # progress line may last only a few frames.
            page.evaluate(
                """() => {
                  window.__seen = [];
                  new MutationObserver(() => {
                    for (const p of document.querySelectorAll('p')) {
                      if (p.innerText.startsWith('Sweeping')) window.__seen.push(p.innerText);
                    }
                  }).observe(document.body, {subtree: true, childList: true,
                                             characterData: true});
                }"""
            )
            table = page.locator("table", has_text=CLIFF.sweep.metric)
            press_until(
                page,
                "Run the sweep",
                lambda: page.evaluate("window.__seen.length") > 0 or table.count() > 0,
                patience=10.0,
            )
            table.first.wait_for(timeout=ACTION_TIMEOUT_MS)
            seen = page.evaluate("window.__seen")
            assert seen and re.fullmatch(
                rf"Sweeping {SWEPT}: \d+ % of {len(cli_table)} runs\.", seen[0]
            ), seen

            # The table: one row per μ, the value and its metric as the check computed them.
            head = [th.inner_text().strip() for th in table.first.locator("th").all()]
            assert head == [SWEPT, CLIFF.sweep.metric], head
            rows = [
                [c.inner_text().strip() for c in tr.locator("td").all()]
                for tr in table.first.locator("tbody tr").all()
            ]
            shown = [(float(v), float(x.split()[0])) for v, x in rows]
            assert shown == cli_table, (shown, cli_table)
            # ... in words too: "1 (the run stopped)", "0 (ran to its end)"
            assert all(("stopped" in x) == (float(x.split()[0]) > 0.5) for _, x in rows), rows

            # The step's checkpoints, ticked, with the values the check reports (3 digits).
            text = wait_until(
                "the sweep's checkpoints",
                lambda: (t := checks_text(page)).count("✓") == len(CLIFF.checkpoints) and t,
                30.0,
                explain=lambda: checks_text(page),
            )
            assert "✗" not in text and "…" not in text
            for cp in CLIFF.checkpoints:
                want = cli_values[cp.label]
                assert math.isclose(shown_value(text, cp.label), want, rel_tol=5e-3), cp.label

            # The table fits the panel: no cell wider than its box, nothing scrolled sideways.
            fits = table.first.evaluate(
                "t => t.getBoundingClientRect().right <= "
                "t.parentElement.getBoundingClientRect().right + 1 && t.scrollWidth <= "
                "t.parentElement.clientWidth + 1"
            )
            assert fits, "the sweep's table is wider than the panel"
            table.first.scroll_into_view_if_needed()
            time.sleep(4 * CLIENT_THROTTLE)
            settled_shot(page, "lesson-sweep-page.png", scene=False)
            panel_shot(page, "lesson-sweep-panel.png")
            page.locator("p", has_text="Checkpoints").last.scroll_into_view_if_needed()
            settled_shot(page, scene=False)
            panel_shot(page, "lesson-sweep-checkpoints.png")

            # Saved with the step's progress: the teacher's class view lists the table.
            def saved_line() -> str:
                for row in api.get("/api/class").json().get("sessions", []):
                    step = row.get("step") or {}
                    if step.get("id") == CLIFF.id and step.get("sweep"):
                        return str(step["sweep"])
                return ""

            line = wait_until("the table in the class view", saved_line, 30.0)
            cells = line.split(": ", 1)[1].split(", ")
            assert [tuple(float(x) for x in c.split(": ")) for c in cells] == cli_table
        except BaseException:
            failure_shots(browser, "lesson-sweep")
            raise


def test_lesson_13_starts_off_the_path_from_the_plant_folder(server: str) -> None:
    n = len(LOCALITY.steps)
    want = SMALL.setup.settings().position_error0 if SMALL.setup else None
    assert want and want > 0
    cause = SMALL.checkpoints[0]
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        try:
            page = new_page(browser)
            no_session(api)
            open_lab(page, api, server)
            open_lesson(page, lesson_label(LOCALITY), n)
            press_until(page, "Set up this step", lambda: live(api)["preset"] == SMALL.setup.preset)

            # The Plant folder (open from the start) and its form: it shows the step's start.
            box = page.get_by_label(START_BOX, exact=True)
            box.wait_for(timeout=ACTION_TIMEOUT_MS)
            box.scroll_into_view_if_needed()
            wait_until(
                "the form to show the step's start",
                lambda: float(box.input_value() or "nan") == want,
                30.0,
                explain=box.input_value,
            )
            not_set_up = page.get_by_text("The lab is not set up for this step")
            # Another start: the panel says the run is not the step's ...
            enter(box, f"{2 * want:g}")
            wait_until("the panel to see another start", lambda: not_set_up.count() > 0, 30.0)
            assert "initial position error" in not_set_up.first.inner_text()
            # ... and the step's start again, from the form: it is.
            enter(box, f"{want:g}")
            wait_until("the step's start again", lambda: not_set_up.count() == 0, 30.0)

            press_until(page, "Play", lambda: live(api)["t"] > 0.05, patience=10.0)
            for cp in SMALL.checkpoints:
                wait_until(
                    f"✓ {cp.label}",
                    lambda lb=cp.label: f"✓ {lb}" in checks_text(page),
                    180.0,
                    explain=lambda: checks_text(page),
                )
            text = checks_text(page)
            assert "✗" not in text and "…" not in text
            # The run started off the path: the initial position error is the form's [mm].
            initial = shown_value(text, cause.label)
            assert 0.8 * want * 1e3 < initial <= 1.05 * want * 1e3, initial
            # Pause, as a student does to read the plots: then the page stops changing.
            press_until(page, "Pause", lambda: live(api)["status"] != "running", patience=10.0)
            # The plots' y axes fit every value: the start's error is on the chart (the
            # default, steady state, leaves out the first 0.2 s).
            choose(page, "y axes", FIT_ALL)
            page.locator("p", has_text="Checkpoints").last.scroll_into_view_if_needed()
            settled_shot(page, "lesson-locality-page.png", scene=False)
            panel_shot(page, "lesson-locality-panel.png")
        except BaseException:
            failure_shots(browser, "lesson-locality")
            raise
