"""The teacher's class view in a real browser (app.web.classview), at a projector's 1366x768.

Three students are raw websocket clients through the relay (tests/browser/raw_client.py), each
with an identity of its own: they type a name (one with markup in it), open the tour, choose a
prediction and write an answer; one goes on to the next step, one stores a run. The teacher's
Chromium context sends the teacher token: its lab page is the teacher's, and /class lists the
three students, shows the markup as text, follows a change within about a second, and its
"Compare in my lab" opens the student's run in the teacher's lab. A student who closes the tab
stays listed, marked "left at HH:MM", with the step and run (app.web.classview).
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import ARTIFACTS, VIEWPORT, chromium, open_lab, wait_until  # noqa: E402
from raw_client import RawClient  # noqa: E402

from tests.serving import TEACHER_HEADERS  # noqa: E402

TOUR = "0 · A tour of the lab: the A465, its frames, the surface and the contact force"
NAMES = ["Ada", "Grace <b>bold</b>", "Emmy"]


def test_the_class_view_lists_the_students_and_follows_them(server: str) -> None:
    students: list[RawClient] = []
    ws_url = re.sub(r"^http", "ws", server) + "/lab"
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        try:
            assert httpx.get(f"{server}/class").status_code == 403  # no token: refused
            for name in NAMES:
                raw = RawClient(ws_url, read_gui=True)
                students.append(raw)
                # the session is up (its callbacks bound) once its first snapshot is shown
                wait_until(
                    "a student's session",
                    lambda r=raw: any("real-time factor" in t for t in r.texts),
                    60.0,
                )
                raw.set_label("Your name", name)
                raw.set_label("Lesson", TOUR)
                wait_until("the tour's prediction", lambda r=raw: "Your prediction" in r.all_gui)
            students[0].set_label("Your prediction", "It stays at 20 N")
            students[0].set_label("Your answer", "The motors already hold the 20 N.")
            students[1].set_label("Your prediction", "It stays at zero until the arm moves")
            students[2].click_label("Next")
            students[2].click_label("Step")
            students[2].click_label("Save run")

            context = browser.new_context(viewport=VIEWPORT, extra_http_headers=TEACHER_HEADERS)
            lab = context.new_page()
            lab.set_default_timeout(60_000)
            open_lab(lab, api, server, sessions=4)  # the teacher's lab: the token on its upgrade
            page = context.new_page()
            page.set_default_timeout(60_000)
            page.goto(f"{server}/class")
            rows = page.locator("#rows tr")
            wait_until("three students and the teacher", lambda: rows.count() == 4, 60.0)
            body = page.locator("#rows")
            wait_until("the names", lambda: all(n in body.inner_text() for n in NAMES))
            assert page.locator("#rows b").count() == 0  # the markup is text, not a tag
            wait_until("Ada's answer", lambda: "The motors already hold" in body.inner_text())
            wait_until("Emmy's step", lambda: "Step 2 of" in body.inner_text())
            wait_until("Emmy's run", lambda: page.get_by_text("Compare in my lab").count() == 1)
            # a change by a student shows within the page's poll (0.7 s) and the fetch
            start = time.monotonic()
            students[1].set_label("Your answer", "λ jumps, then settles")
            wait_until("Grace's answer", lambda: "λ jumps, then settles" in body.inner_text(), 10.0)
            took = time.monotonic() - start
            print(f"class view page followed a student's answer in {took:.2f} s")
            page.screenshot(path=str(ARTIFACTS / "class-view-1366x768.png"))
            assert took < 2.0  # 0.7 s poll + a round trip; under load a little more
            run = next(r["run"]["id"] for r in api.get("/api/class").json()["sessions"] if r["run"])
            page.get_by_text("Compare in my lab").click()
            note = page.locator("#note")
            wait_until("the compare note", lambda: "opened in your lab" in note.inner_text())
            trace_link = lab.locator(f'a[href="/api/runs/{run}/trace.csv"]')
            wait_until("the run replayed in the teacher's lab", lambda: trace_link.count() > 0)
            lab.screenshot(path=str(ARTIFACTS / "class-view-teacher-lab.png"))
            # Emmy closes her tab: her row stays, marked as left, with her step and run
            students[2].close()
            left = page.locator("#rows tr.left")
            wait_until("Emmy's row marked as left", lambda: left.count() == 1, 15.0)
            summary = page.locator("#summary")
            wait_until("the summary", lambda: "2 connected, 1 left today" in summary.inner_text())
            assert rows.count() == 4 and "Emmy" in left.inner_text()
            assert re.search(r"left at \d\d:\d\d", left.inner_text())
            assert "Step 2 of" in left.inner_text() and "Compare in my lab" in left.inner_text()
            page.screenshot(path=str(ARTIFACTS / "class-view-left-1366x768.png"))
        finally:
            for raw in students:
                raw.close()
