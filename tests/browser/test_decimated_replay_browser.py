"""An imported decimated bundle, replayed in the lab, says so (issue 17, item 9), in Chromium.

A bundle of exp1 (2 s, 200 samples) is made in this process with app.runs.bundle.BUDGET scaled
down so that its whole trace does not fit (tests/test_bundle_budget.py: the same rule as sec5's
10 MB), posted to the real server's POST /api/imports, then chosen in Replay & compare: the run
list names it decimated, and once loaded the replay's text says "every k-th sample of 200".
The offline page of the imported run says it too. The shot is tmp/artifacts/replay-decimated.png.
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
    choose,
    chromium,
    new_page,
    open_lab,
    wait_until,
)

from app.runs import bundle as bundle_module  # noqa: E402
from app.runs.bundle import bundle_file  # noqa: E402
from app.runs.jobs import RunExecutor  # noqa: E402
from app.runs.store import RunStore, decimation_text  # noqa: E402
from sim.engine.runner import run  # noqa: E402
from sim.experiments import PRESETS, with_overrides  # noqa: E402
from tests.serving import TEACHER_HEADERS  # noqa: E402


def decimated_bundle(folder: Path, monkeypatch: pytest.MonkeyPatch) -> bytes:
    store = RunStore(folder)
    rid = store.create("exp1", "paper", {"duration": 2.0}, name="thinned exp1")
    RunExecutor(store)._finish(rid, run(with_overrides(PRESETS["exp1"], {"duration": 2.0})))
    rec = store.get(rid)
    assert rec is not None
    whole = bundle_file(store, rec, full=True).stat().st_size
    npz = store.trace_npz(rid).stat().st_size
    monkeypatch.setattr(bundle_module, "BUDGET", whole - int(0.6 * npz))
    return bundle_file(store, rec).read_bytes()


def test_an_imported_decimated_run_is_marked_in_the_list_and_the_replay(
    server: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    archive = decimated_bundle(tmp_path, monkeypatch)
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=60.0, headers=TEACHER_HEADERS) as api,
    ):
        r = api.post("/api/imports", content=archive, headers={"content-type": "application/zip"})
        assert r.status_code == 201, r.text
        info = r.json()
        dec = info["decimation"]
        assert dec is not None and dec["samples"] == 200 and dec["every"] >= 2
        said = decimation_text(dec)  # "every 3rd sample of 200 (T = 10 ms)"
        assert said.startswith("every ") and "of 200" in said
        page_html = api.get(f"/api/runs/{info['id']}/replay.html").text
        assert said in page_html and "imported from a bundle decimated" in page_html
        page = new_page(browser)
        open_lab(page, api, server)
        page.get_by_text("Replay & compare", exact=True).click()
        time.sleep(4 * CLIENT_THROTTLE)
        page.get_by_role("button", name="Refresh list").click()
        choose(page, "Stored run", info["id"], exact=False)
        chosen = page.get_by_label("Stored run", exact=True)
        wait_until(
            "the list to name it decimated",
            lambda: "decimated: every" in (chosen.input_value() or ""),
            30.0,
            explain=lambda: chosen.input_value(),
        )
        time.sleep(4 * CLIENT_THROTTLE)
        page.get_by_role("button", name="Load").click()
        told = page.get_by_text("imported from a bundle decimated to fit")
        wait_until("the replay to say it is decimated", lambda: told.count() >= 1, 60.0)
        text = told.first.inner_text()
        assert said in text, text
        told.first.scroll_into_view_if_needed()
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "replay-decimated.png"))
