"""A teacher's own lessons in the lab (`forcelab serve --lessons DIR`), in Chromium: the folder's
lesson in the Lesson list, its broken file an error line with the loader's message shown as
text (the file's name holds markup: it must not become a tag), and a file added while the page
is open appearing in the list. Waits on what the page shows. Screenshot under tmp/artifacts/.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

if not Path("/usr/bin/chromium").exists():
    pytest.skip("Chromium is not installed at /usr/bin/chromium", allow_module_level=True)

from lab_page import ARTIFACTS, CLIENT_THROTTLE, chromium, new_page, wait_until  # noqa: E402

from app.lessons.lesson import LESSONS_DIR, load_lesson  # noqa: E402
from app.ui.lesson_panel import lesson_label  # noqa: E402
from tests.serving import TEACHER_HEADERS, running_server  # noqa: E402

BROKEN = "09-<b>broken.md"
FRICTION = "1 · Friction does not matter: Experiments 1 and 2"
SLOWER = "2 · Slower is better, and why: Experiment 3"
#: How the Lesson list names lesson 6 (read from its file).
QUATERNION = lesson_label(load_lesson(LESSONS_DIR / "06-quaternion.md"))


@pytest.fixture(scope="module")
def course_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    folder = tmp_path_factory.mktemp("course")
    shutil.copy(LESSONS_DIR / "01-friction.md", folder)
    (folder / BROKEN).write_text('+++\nid = "broken"\ntitle = "B"\n+++\n', encoding="utf-8")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with (
        open(ARTIFACTS / "server-lessons-folder-browser.log", "w") as log,
        running_server(tmp_path_factory.mktemp("data"), ("--lessons", str(folder)), log=log) as url,
    ):
        yield url, folder


def test_a_teachers_folder_in_the_lesson_list(course_server: tuple[str, Path]) -> None:
    server, folder = course_server
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        page = new_page(browser)
        page.goto(f"{server}/lab/")
        wait_until("the live session", lambda: api.get("/api/live").json(), 60.0)
        page.get_by_text("Lesson", exact=True).first.click()
        # the loader's message under the list, as text: the name's <b> is not a tag
        message = page.get_by_text("key 'number'", exact=False).first
        message.wait_for()
        assert BROKEN in message.inner_text()
        assert page.locator("b", has_text="broken").count() == 0
        time.sleep(4 * CLIENT_THROTTLE)
        page.get_by_label("Lesson", exact=True).click()
        page.get_by_role("option", name=FRICTION).wait_for()
        page.get_by_role("option", name=f"⚠ {BROKEN}: not loaded").wait_for()
        assert page.get_by_role("option", name=SLOWER).count() == 0  # lessons/ not shown
        page.screenshot(path=ARTIFACTS / "lessons-folder-list.png")
        page.keyboard.press("Escape")

        # the teacher adds a lesson while the page is open: the list follows
        shutil.copy(LESSONS_DIR / "02-slower.md", folder)

        def listed() -> bool:
            page.get_by_label("Lesson", exact=True).click()
            shown = page.get_by_role("option", name=SLOWER).count() > 0
            page.keyboard.press("Escape")
            return shown

        wait_until("the new lesson in the list", listed, 30.0)


def test_a_lessons_formulas_are_typeset(course_server: tuple[str, Path]) -> None:
    """Lesson 6's recap writes eqs. (44)-(46) as $...$: the page shows them as images of the
    formulas (SVG drawn by mathtext), not as wrapped text with dollars."""
    server, folder = course_server
    shutil.copy(LESSONS_DIR / "06-quaternion.md", folder)
    with (
        chromium() as browser,
        httpx.Client(base_url=server, timeout=10.0, headers=TEACHER_HEADERS) as api,
    ):
        page = new_page(browser)
        page.goto(f"{server}/lab/")
        wait_until("the live session", lambda: api.get("/api/live").json(), 60.0)
        page.get_by_text("Lesson", exact=True).first.click()
        time.sleep(4 * CLIENT_THROTTLE)

        def chosen() -> bool:
            page.get_by_label("Lesson", exact=True).click()
            option = page.get_by_role("option", name=QUATERNION)
            if option.count() == 0:
                page.keyboard.press("Escape")
                return False
            option.click()
            return True

        wait_until("lesson 6 in the list", chosen, 30.0)
        page.get_by_text("Theory recap", exact=True).click()
        formulas = page.locator("span.formula")
        wait_until(
            "the recap's formulas drawn",
            lambda: (
                formulas.count() >= 5
                and all(
                    formulas.nth(i).evaluate(
                        "e => getComputedStyle(e).backgroundImage.startsWith("
                        "'url(\"data:image/svg+xml')"
                    )
                    for i in range(formulas.count())
                )
            ),
            30.0,
        )
        recap = page.locator("p", has=formulas.first).first
        assert "$" not in recap.inner_text()  # no TeX source left in the page
        recap.scroll_into_view_if_needed()
        inline = formulas.first.bounding_box()
        assert inline is not None and 10 < inline["height"] < 40, inline  # a line's height
        assert inline["width"] < 200, inline  # its own width, not the panel's
        shown = formulas.nth(2).bounding_box()  # eq. (44), on a line of its own
        assert shown is not None and shown["width"] > 150, shown  # not shrunk to a smudge
        page.screenshot(path=ARTIFACTS / "lesson-formulas-1366.png")
        # the recap's formulas themselves (the panel scrolls them into view)
        recap.screenshot(path=ARTIFACTS / "lesson-formulas-recap.png")
