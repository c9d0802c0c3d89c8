"""A lab page in Chromium whose lab process is killed (`serve --lab-processes 2`, app.lab.pool):
viser's client reconnects by itself, and the new session's panel says that the process stopped
and the live run was lost. Slow: a server with two lab processes, Chromium, and restarts."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import ARTIFACTS, CHROMIUM, FLAGS, new_page, open_lab, wait_until  # noqa: E402
from playwright.sync_api import sync_playwright  # noqa: E402

from tests.serving import TEACHER_HEADERS, server_process  # noqa: E402
from tests.test_lab_processes import lab_children  # noqa: E402


@pytest.fixture(scope="module")
def pooled(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, int]]:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with (
        open(ARTIFACTS / "server-lab-processes-browser.log", "w") as log,
        server_process(tmp_path_factory.mktemp("pooled"), ("--lab-processes", "2"), log=log) as (
            url,
            proc,
        ),
    ):
        yield url, proc.pid


@pytest.mark.slow
def test_a_page_whose_process_was_killed_reconnects_and_is_told(
    pooled: tuple[str, int],
) -> None:
    url, server = pooled
    with (
        sync_playwright() as pw,
        httpx.Client(base_url=url, timeout=30.0, headers=TEACHER_HEADERS) as api,
    ):
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS)
        try:
            page = new_page(browser)
            open_lab(page, api, url)
            (before,) = [s["session"] for s in api.get("/api/live").json()]
            children = lab_children(server)
            assert len(children) == 2
            for pid in children:  # the page's process among them (which one: the pool's)
                os.kill(pid, signal.SIGKILL)
            notice = page.get_by_text("process for your session stopped at")
            wait_until("the page to reconnect and be told", lambda: notice.count() > 0, 120.0)
            assert page.get_by_text("your live run was lost").count() > 0
            assert page.get_by_text("Saved runs are kept").count() > 0
            after = wait_until(
                "its new session",
                lambda: [s["session"] for s in api.get("/api/live").json()],
                60.0,
            )
            assert after != [before]  # a new session, on a new process
            assert not set(children) & set(lab_children(server))
            page.screenshot(path=str(ARTIFACTS / "lab-process-stopped.png"))
            time.sleep(0.5)
        finally:
            browser.close()
