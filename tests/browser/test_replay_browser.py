"""Replay and comparison in a real browser (Debian's Chromium, headless, through Playwright).

As a student: record two runs in the lab (exp1 with its friction, then exp1 without friction;
each stored by itself when it finishes), open the first on the replay's time slider and see the
arm and every plot's cursor move together, overlay the second (a ghost arm in the scene, two
series per signal in the plots), and download the run's trace from the link in the page.
Screenshots go to tmp/artifacts/; the comparison view is the one docs/comparison.png shows.
"""

from __future__ import annotations

import json
import re
import time
import zipfile
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ARTIFACTS,
    CLIENT_THROTTLE,
    choose,
    chromium,
    enter,
    grey,
    live,
    new_page,
    open_lab,
    press_until,
    scene_unlike,
    settled_shot,
    slider_box,
    wait_until,
)
from playwright.sync_api import Page  # noqa: E402

from sim.study.style import EVENT_KINDS_SHOWN, PLOTS  # noqa: E402
from tests.serving import TEACHER_HEADERS  # noqa: E402

MARK_LABELS = [m["label"] for m in EVENT_KINDS_SHOWN.values()]


def replay_charts(page: Page) -> list[dict[str, Any]]:
    """The replay's uPlot charts: title, series labels, where the cursor and the data are."""
    charts: list[dict[str, Any]] = page.evaluate(
        """(MARKS) => Object.values(window.__viserTestpoints?.uplots ?? {}).map(p => {
            const c = p.chart;
            const title = c.root.querySelector('.u-title')?.textContent ?? '';
            const last = c.data[c.data.length - 1];
            let cursor = -1;
            for (let i = 0; i < last.length; i++) {
                if (last[i] !== null && !Number.isNaN(last[i])) { cursor = i; break; }
            }
            const finite = c.data.slice(1, -MARKS - 1).map(
                s => Array.from(s).filter(v => v !== null && !Number.isNaN(v)).length);
            return {title, labels: c.series.map(s => s.label), cursor, finite,
                    x: cursor >= 0 ? c.data[0][cursor] : null, top: c.root.offsetTop};
        })""",
        len(EVENT_KINDS_SHOWN),  # one series of marks per kind of change
    )
    return sorted((c for c in charts if "replay" in c["title"]), key=lambda c: c["top"])


def replay_time_shown(page: Page) -> float | None:
    text = page.locator("p", has_text="replay t =").first
    if not text.count():
        return None
    match = re.search(r"replay t = ([0-9.]+) s", text.inner_text())
    return float(match.group(1)) if match else None


def record_run(page: Page, api: httpx.Client, friction: str | None) -> None:
    """Play the loaded preset (from t = 0: Play restarts a finished run) to its end at full
    speed, optionally with another contact friction; it is stored by itself when it ends."""
    runs_before = len(api.get("/api/runs").json())
    if friction is not None:
        choose(page, "Contact friction", friction)
        wait_until(f"{friction} friction", lambda: live(api)["friction"] == friction)
    press_until(
        page,
        "Play",
        lambda: live(api)["status"] == "playing" or len(api.get("/api/runs").json()) > runs_before,
    )
    wait_until(
        "the finished run to be stored by itself",
        lambda: (
            len(runs := api.get("/api/runs").json()) == runs_before + 1
            and runs[0]["status"] == "done"
        ),
        120.0,
    )
    wait_until("the run to be finished", lambda: live(api)["status"] == "finished")


def test_replay_and_compare_two_runs_in_chromium(server: str) -> None:
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        try:
            page = new_page(browser, accept_downloads=True)
            open_lab(page, api, server)
            choose(page, "Speed", "as fast as possible")
            wait_until("full speed", lambda: live(api)["speed"] is None)

            # Two runs, each stored by itself when it finishes: with exp1's friction, without.
            record_run(page, api, None)
            record_run(page, api, "none")
            runs = api.get("/api/runs").json()
            without, with_f = runs[0], runs[1]  # newest first
            assert with_f["preset"] == without["preset"] == "exp1"
            assert with_f["source"] == "live" and without["source"] == "live"
            # named for people by what defines them (the friction taken away before the run)
            assert without["label"].startswith("exp1 · printed gains · no friction")
            assert with_f["label"] != without["label"]
            kinds = [e["kind"] for e in with_f["events"]]
            assert "play" in kinds and "finished" in kinds  # the timeline of the live run

            # Open the first run on the replay's time slider.
            page.get_by_text("Replay & compare", exact=True).click()
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_role("button", name="Refresh list").click()
            choose(page, "Stored run", with_f["id"], exact=False)
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_role("button", name="Load").click()
            wait_until("the replay plots", lambda: len(replay_charts(page)) == len(PLOTS), 30.0)
            wait_until("the replay at t = 0", lambda: replay_time_shown(page) == 0.0)
            charts = replay_charts(page)
            assert charts[0]["labels"][1:] == ["λ [N]", "λ_d [N]", *MARK_LABELS, "cursor"]
            assert charts[0]["x"] == 0.0  # the cursor at t = 0 (marks at t = 0 come first)
            scene0 = settled_shot(page, "replay-t0.png")
            plot = page.locator(".uplot").filter(has_text="replay").first
            plot.scroll_into_view_if_needed()
            plot0 = grey(plot.screenshot())

            # Move the slider: the replay time, the arm and every plot's cursor follow together.
            enter(slider_box(page, "Replay time [s]"), "6")
            wait_until(
                "the replay at t = 6 s",
                lambda: (t := replay_time_shown(page)) is not None and abs(t - 6.0) < 0.02,
            )
            wait_until(
                "every cursor at 6 s",
                lambda: all(
                    c["x"] is not None and abs(c["x"] - 6.0) < 0.1 for c in replay_charts(page)
                ),
                explain=lambda: replay_charts(page),
            )
            scene6 = scene_unlike(page, scene0, "the arm to move with the slider", "replay-t6.png")
            wait_until(
                "the plot's cursor to move",
                lambda: np.abs(grey(plot.screenshot()) - plot0).mean() > 0.05,
            )

            # Play the replay: its time advances and the slider follows.
            page.get_by_role("button", name="Play replay").click()
            wait_until("the replay to play", lambda: (replay_time_shown(page) or 0.0) > 6.5, 20.0)
            page.get_by_role("button", name="Pause replay").click()
            time.sleep(1.0)
            paused_at = replay_time_shown(page)
            time.sleep(1.0)
            assert replay_time_shown(page) == paused_at
            enter(slider_box(page, "Replay time [s]"), "3")
            wait_until(
                "the replay at t = 3 s",
                lambda: (t := replay_time_shown(page)) is not None and abs(t - 3.0) < 0.02,
            )
            alone = scene_unlike(page, scene6, "the arm back at t = 3 s")

            # Overlay the run without friction: ghost arm in the scene, two series per signal.
            choose(page, "Compare with", without["id"], exact=False)
            wait_until(
                "two series in every plot",
                lambda: (
                    len(c := replay_charts(page)) == len(PLOTS)
                    and c[0]["labels"][1:5]
                    == [
                        "λ [N]",
                        "λ_d [N]",
                        f"λ [N] ({without['label']})",
                        f"λ_d [N] ({without['label']})",
                    ]
                ),
                30.0,
                explain=lambda: replay_charts(page),
            )
            charts = replay_charts(page)
            # (μλ, the friction cone's radius, exists only for a model with a cone)
            assert all(
                f > 0
                for c in charts
                for f, label in zip(c["finite"], c["labels"][1:], strict=False)
                if not label.startswith("μλ")
            ), "a series is empty"
            scene_unlike(page, alone, "the ghost arm in the scene", "replay-compare-scene.png")
            first_plot = page.locator(".uplot").filter(has_text="replay").first
            first_plot.evaluate("e => e.scrollIntoView({block: 'start'})")
            settled_shot(page, "replay-comparison.png", scene=False)

            # The contact and orientation overlays at the replay time: arrows, the friction cone
            # of exp1's LuGre contact (mu_c = 0.47), the quaternion's sign and norm drift.
            page.get_by_text("Contact force parts", exact=True).scroll_into_view_if_needed()
            page.get_by_text("Contact force parts", exact=True).click()
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_text("Orientation error", exact=True).click()
            page.get_by_text("sign in use: η ≥ 0").wait_for(timeout=15000)
            assert page.get_by_text("rounding only", exact=False).count() == 1
            time.sleep(4 * CLIENT_THROTTLE)
            page.get_by_role("button", name="Contact close-up").click()
            settled_shot(page, "replay-overlays.png")  # the camera's move to the close-up
            page.get_by_role("button", name="Overview").click()

            # The difference a - b replaces the overlays.
            page.get_by_text("Difference a − b", exact=True).click()
            # the force chart, found by its series (the charts are ordered by their place in the
            # page, which moves for a moment while a chart is made again for a new range)
            force = wait_until(
                "a − b plotted",
                lambda: next(
                    (c for c in replay_charts(page) if c["labels"][1:2] == ["λ [N] a−b"]), None
                ),
                explain=lambda: replay_charts(page),
            )
            # t, two a−b, a series of marks per kind of change, the cursor
            assert len(force["labels"]) == 3 + len(MARK_LABELS) + 1, force
            first_plot.evaluate("e => e.scrollIntoView({block: 'start'})")
            settled_shot(page, "replay-difference.png", scene=False)

            # Download the run's trace from its link in the page (a real HTTP download).
            link = page.get_by_role("link", name="trace.csv").last
            assert link.get_attribute("href") == f"/api/runs/{with_f['id']}/trace.csv"
            assert page.get_by_role("link", name="bundle.zip").count() >= 1
            with page.expect_download() as info:
                link.click()
            path = info.value.path()
            header = Path(path).read_text().splitlines()[0]
            assert header.startswith("t,") and "lambda" in header
            # ... and the whole bundle (one archive: run.json, trace, figures, replay.html).
            bundle = page.get_by_role("link", name="bundle.zip").last
            assert bundle.get_attribute("href") == f"/api/runs/{with_f['id']}/bundle.zip"
            with page.expect_download(timeout=120_000) as info:
                bundle.click()
            with zipfile.ZipFile(info.value.path()) as zf:
                members = set(zf.namelist())
                run = json.loads(zf.read("run.json"))
            assert {"run.json", "trace.npz", "replay.html", "README.txt"} <= members
            assert run["id"] == with_f["id"] and run["events"], run

            # Back to live: the live plots return.
            page.get_by_role("button", name="Back to live").click()
            wait_until("the replay plots to go", lambda: not replay_charts(page), 20.0)
        except BaseException:
            for i, pg in enumerate(browser.contexts[0].pages if browser.contexts else []):
                ARTIFACTS.mkdir(parents=True, exist_ok=True)
                pg.screenshot(path=ARTIFACTS / f"replay-failure-{i}.png", full_page=True)
            raise
