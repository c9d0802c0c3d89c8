"""A controller of one's own in the lab (`forcelab serve --controllers DIR`), in Chromium: the
folder's classes in the Controller list, the worked answer playing, and a broken one stopping
its run with its traceback shown as text in the panel's note. Waits on what the page and
GET /api/live show. Screenshot under tmp/artifacts/.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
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
    press_until,
    wait_until,
)

from sim.control.user import source_of  # noqa: E402
from tests.serving import ROOT, TEACHER_HEADERS, running_server  # noqa: E402

LOG = {"FORCELAB_LOG": "INFO"}
PAPER = ROOT / "lessons" / "controllers" / "paper.py"
BROKEN = ROOT / "tests" / "user_controllers" / "broken.py"


@pytest.fixture(scope="module")
def own_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    folder = tmp_path_factory.mktemp("controllers")
    shutil.copy(PAPER, folder / "paper.py")
    shutil.copy(BROKEN, folder / "broken.py")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with (
        open(ARTIFACTS / "server-own-controller-browser.log", "w") as log,
        running_server(
            tmp_path_factory.mktemp("data"), ("--controllers", str(folder)), log=log, env=LOG
        ) as url,
    ):
        yield url, folder


def test_the_lab_runs_a_students_controller(own_server: tuple[str, Path]) -> None:
    server, folder = own_server
    paper = source_of(folder / "paper.py", "Paper").name
    raises = source_of(folder / "broken.py", "Raises").name
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        page = new_page(browser)
        open_lab(page, api, server)
        choose(page, "Controller", paper)
        wait_until("the worked answer chosen", lambda: live(api)["controller"] == paper, 60.0)
        # (its process starts first: seconds on a busy machine)
        press_until(page, "Play", lambda: live(api)["t"] > 0.3, patience=60.0)
        assert live(api)["failure"] == ""
        choose(page, "Controller", raises)
        wait_until("the broken one chosen", lambda: live(api)["controller"] == raises, 60.0)
        press_until(page, "Play", lambda: live(api)["status"] == "failed", patience=60.0)
        assert "a bug of mine" in live(api)["failure"]
        # its traceback, as text, beside the run
        page.get_by_text('raise ValueError("a bug of mine")', exact=False).first.wait_for()
        page.screenshot(path=ARTIFACTS / "own-controller-failed.png")
        # the session goes on: the paper's controller runs again
        choose(page, "Controller", "paper")
        wait_until("back to paper", lambda: live(api)["controller"] == "paper", 60.0)
        press_until(page, "Play", lambda: live(api)["status"] == "playing")
