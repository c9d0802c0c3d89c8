"""Lecture mode in a real browser: `forcelab serve --lecture --teacher-token ...`.

One Chromium page and one raw websocket client (tests/browser/raw_client.py) watch the shared
run. The page, without the token, finds the loop controls disabled and pressing Play does
nothing; the raw client, which sends Play anyway (no page disables its button), is refused with
a message and the run stays at t = 0. The page then types the teacher token: its controls
enable and Play runs the shared run, which the other client still cannot pause. The token
appears nowhere but in the server's start-up line: not in the log, the API or the pages.
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import (  # noqa: E402
    ARTIFACTS,
    chromium,
    enter,
    live,
    new_page,
    open_lab,
    press_until,
    sim_time_shown,
    wait_until,
)
from raw_client import RawClient  # noqa: E402

from tests.serving import running_server  # noqa: E402

TOKEN = "lecture-token-Zq81"


@pytest.fixture(scope="module")
def lecture_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    data = tmp_path_factory.mktemp("forcelab-lecture")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    log_path = ARTIFACTS / "server-lecture.log"
    with (
        open(log_path, "w") as log,
        running_server(
            data,
            ("--lecture", "--teacher-token", TOKEN),
            log=log,
            env={"FORCELAB_LOG": os.environ.get("FORCELAB_LOG", "DEBUG")},
        ) as url,
    ):
        yield url, log_path


def test_only_the_teacher_controls_a_lecture(lecture_server: tuple[str, Path]) -> None:
    server, log_path = lecture_server
    other: RawClient | None = None
    with chromium() as browser, httpx.Client(base_url=server, timeout=10.0) as api:
        try:
            page = new_page(browser)
            open_lab(page, api, server)
            ws_url = re.sub(r"^http", "ws", server) + "/lab"
            other = RawClient(ws_url, read_gui=True)
            wait_until("the other client's controls", lambda: other.uuid_of("Play") is not None)
            assert len(api.get("/api/live").json()) == 1  # the shared run, once
            assert live(api)["t"] == 0.0 and live(api)["status"] == "paused"

            # A viewer: the loop controls are disabled in the page ...
            play = page.get_by_role("button", name="Play", exact=True)
            assert play.is_disabled()
            assert page.get_by_label("Preset", exact=True).is_disabled()
            page.screenshot(path=ARTIFACTS / "lecture-viewer.png")
            # Pressing it does nothing: the run stays at t = 0.
            play.click(force=True)
            time.sleep(1.0)
            assert live(api)["t"] == 0.0 and live(api)["status"] == "paused"
            assert sim_time_shown(page) == 0.0
            assert page.get_by_text("the teacher controls it").count() == 1
            # A client that sends Play anyway (not through a disabled button: its own socket)
            # is refused with a message, the run unchanged.
            other.click_label("Play")
            wait_until(
                "the refusal sent to that client",
                lambda: any("only the teacher controls" in c for c in other.contents),
                15.0,
            )
            time.sleep(1.0)
            assert live(api)["t"] == 0.0 and live(api)["status"] == "paused"
            page.screenshot(path=ARTIFACTS / "lecture-refused.png")

            # A wrong token changes nothing; the right one makes this page the teacher. The
            # token box waits in a closed "Teacher" folder (a student has no use for it).
            assert not page.get_by_text("Teacher token", exact=True).is_visible()
            teacher_folder = page.get_by_text("Teacher", exact=True)
            teacher_folder.click()
            box = page.locator(
                ".mantine-Flex-root", has=page.get_by_text("Teacher token", exact=True)
            ).last.locator("input")
            enter(box, "guess")
            press_until(
                page,
                "I am the teacher",
                lambda: page.get_by_text("not the teacher token").count() > 0,
            )
            assert play.is_disabled() or not page.get_by_role("button", name="Play").is_enabled()
            enter(box, TOKEN)
            press_until(
                page, "I am the teacher", lambda: page.get_by_text("you are the teacher").count()
            )
            wait_until("the controls to enable", lambda: play.is_enabled())
            wait_until(
                "the Teacher folder gone",
                lambda: not any(x.is_visible() for x in teacher_folder.all()),
            )
            play.click()
            wait_until("the shared run to play", lambda: live(api)["t"] > 0.3, 30.0)
            wait_until("the page to show it", lambda: sim_time_shown(page) > 0.3)
            other.click_label("Pause")  # the other client is still a viewer
            time.sleep(1.0)
            assert live(api)["status"] == "playing"
            page.screenshot(path=ARTIFACTS / "lecture-teacher.png")

            # The token is in no page, log line or API answer.
            assert TOKEN not in page.content()
            for path in ("/api/live", "/api/health", "/api/runs", "/openapi.json"):
                assert TOKEN not in api.get(path).text, path
        except BaseException:
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            for i, pg in enumerate(browser.contexts[0].pages if browser.contexts else []):
                pg.screenshot(path=ARTIFACTS / f"lecture-failure-{i}.png", full_page=True)
            raise
        finally:
            if other is not None:
                other.close()
    log_lines = log_path.read_text().splitlines()
    assert sum(TOKEN in line for line in log_lines) == 1  # the start-up line only
    assert any(line.strip() == f"teacher token: {TOKEN}" for line in log_lines)
