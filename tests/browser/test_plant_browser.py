"""The lab's Plant folder and hostile names, in Chromium.

A student switches the plant's parameter set (sim.spec's `plant` setting, issue 15) in the
panel: the run restarts at t = 0 on that plant and the status line names it. A run named
`<img src=x onerror=alert(1)>` is listed in the panel's Replay & compare and shown in an
exported page: no element and no script comes of it (issue 16). The page is shot at 1366x768.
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
    choose,
    chromium,
    live,
    new_page,
    open_lab,
    wait_until,
)
from playwright.sync_api import Page  # noqa: E402

from app.cli import main as forcelab  # noqa: E402
from app.runs.jobs import RunExecutor  # noqa: E402
from app.runs.store import RunStore  # noqa: E402
from sim.engine.runner import run  # noqa: E402
from sim.experiments import PRESETS, with_overrides  # noqa: E402
from tests.serving import TEACHER_HEADERS  # noqa: E402

HOSTILE = "<img src=x onerror=alert(1)>"


def status_line(page: Page) -> str:
    return page.locator("p", has_text="real-time factor").first.inner_text()


def test_the_plant_switches_and_the_run_restarts_on_it(server: str) -> None:
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=30.0, headers=TEACHER_HEADERS) as api,
    ):
        dialogs: list[str] = []
        page = new_page(browser)
        page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
        open_lab(page, api, server)
        wait_until("the plant named", lambda: "plausible plant" in status_line(page))
        page.get_by_role("button", name="Play").click()
        wait_until("the run to advance", lambda: live(api)["t"] > 0.2, 60.0)

        choose(page, "plant", "printed")
        restarted = wait_until(
            "a restart on the printed plant",
            lambda: [
                e
                for e in live(api)["events"]
                if e["kind"] == "settings" and e["detail"].get("plant") == "printed"
            ],
            60.0,
        )
        assert restarted[0]["t"] == 0.0  # logged at t = 0 of the new run
        wait_until("the status line to name it", lambda: "printed plant" in status_line(page))
        page.get_by_text("Plant", exact=True).first.scroll_into_view_if_needed()
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "lab-plant-printed-1366.png"))

        # A stored run with a hostile name, listed in Replay & compare: shown as text.
        rid = api.post("/api/runs", json={"preset": "exp1", "set": {"duration": 0.2}})
        assert rid.status_code in (200, 201, 202), rid.text
        run_id = rid.json()["id"]
        wait_until(
            "the run to be stored",
            lambda: api.get(f"/api/runs/{run_id}").json()["status"] == "done",
            120.0,
        )
        renamed = api.patch(f"/api/runs/{run_id}", json={"name": HOSTILE})
        assert renamed.status_code == 200, renamed.text
        page.get_by_text("Replay & compare", exact=True).click()
        page.get_by_role("button", name="Refresh list").click()
        time.sleep(0.3)  # a person's pause before the next control (viser's throttle)
        page.get_by_label("Stored run", exact=True).click()
        option = page.get_by_role("option").filter(has_text="onerror")
        option.first.wait_for()
        assert HOSTILE in option.first.inner_text()  # shown as text, as it is
        assert page.locator('img[src="x"]').count() == 0
        page.screenshot(path=str(ARTIFACTS / "lab-hostile-name-1366.png"))
        assert not dialogs, dialogs


def test_an_exported_page_shows_a_hostile_name_as_text(tmp_path: Path) -> None:
    store = RunStore(tmp_path / "data")
    settings = {"duration": 0.3}
    rid = store.create("exp1", "paper", settings, name=HOSTILE)
    RunExecutor(store)._finish(rid, run(with_overrides(PRESETS["exp1"], settings)))
    other = store.create("exp1", "paper", settings, name=HOSTILE + " b")
    RunExecutor(store)._finish(other, run(with_overrides(PRESETS["exp1"], settings)))
    out = tmp_path / "page.html"
    args = ["export", rid, "--compare", other, "--out", str(out)]
    assert forcelab([*args, "--data-dir", str(tmp_path / "data")]) == 0
    with chromium() as browser:
        dialogs: list[str] = []
        page = new_page(browser)
        page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
        page.goto(out.resolve().as_uri())
        page.wait_for_function("() => document.body.dataset.ready === '1'")
        assert HOSTILE in page.locator("#title").inner_text()
        assert HOSTILE in page.locator("#legend").inner_text()
        assert page.locator('img[src="x"]').count() == 0
        page.screenshot(path=str(ARTIFACTS / "export-hostile-name-1366.png"))
        assert not dialogs, dialogs
