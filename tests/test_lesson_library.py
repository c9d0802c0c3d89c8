"""A teacher's own lessons folder (`forcelab serve --lessons DIR`): read file by file, a broken
file an error line of the list (the loader's message, escaped), read again when a file changes;
in the real server's lab and GET /api/lessons (issue 17, item 7)."""

from __future__ import annotations

import re
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest

from app.lessons import library as library_module
from app.lessons.lesson import LESSONS_DIR
from app.lessons.library import LessonLibrary, load_catalogue
from tests.browser.raw_client import RawClient
from tests.serving import running_server

FRICTION = LESSONS_DIR / "01-friction.md"
SLOWER = LESSONS_DIR / "02-slower.md"
#: A file whose name holds markup, with no lesson number: the loader's message names both.
BROKEN = "09-<b>broken.md"
BROKEN_TEXT = '+++\nid = "broken"\ntitle = "Broken"\n+++\nno number, no steps\n'


def course(tmp_path: Path) -> Path:
    folder = tmp_path / "course"
    folder.mkdir()
    shutil.copy(FRICTION, folder / FRICTION.name)
    (folder / BROKEN).write_text(BROKEN_TEXT, encoding="utf-8")
    return folder


def wait_until(what: str, ok: Callable[[], bool], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not ok():
        if time.monotonic() > deadline:
            pytest.fail(f"waited {timeout} s for {what}")
        time.sleep(0.1)


# --- the folder, read file by file ------------------------------------------------------------
def test_a_broken_file_is_a_problem_and_the_others_load(tmp_path: Path) -> None:
    folder = course(tmp_path)
    catalogue = load_catalogue(folder)
    assert list(catalogue.lessons) == ["friction"]
    (problem,) = catalogue.problems
    assert problem.file == BROKEN
    assert "number" in problem.message and BROKEN in problem.message  # the loader's own words


def test_the_same_id_or_number_twice_is_a_problem_of_the_later_file(tmp_path: Path) -> None:
    folder = tmp_path / "twice"
    folder.mkdir()
    shutil.copy(FRICTION, folder / "01-a.md")
    shutil.copy(FRICTION, folder / "01-b.md")  # later by name: the one refused
    text = SLOWER.read_text(encoding="utf-8")
    number = re.search(r"^number = (\d+)", text, re.M)
    assert number is not None
    friction = re.search(r"^number = (\d+)", FRICTION.read_text(encoding="utf-8"), re.M)
    assert friction is not None
    (folder / "02-same-number.md").write_text(
        text.replace(number.group(0), friction.group(0)), encoding="utf-8"
    )
    catalogue = load_catalogue(folder)
    assert list(catalogue.lessons) == ["friction"]
    problems = {p.file: p.message for p in catalogue.problems}
    assert "used twice" in problems["01-b.md"]
    assert "is used by friction" in problems["02-same-number.md"]


def test_large_files_are_not_read_and_a_missing_folder_is_said(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = course(tmp_path)
    monkeypatch.setattr(library_module, "MAX_BYTES", FRICTION.stat().st_size - 1)
    catalogue = load_catalogue(folder)
    assert catalogue.lessons == {}
    assert any("at most" in p.message for p in catalogue.problems if p.file == FRICTION.name)
    gone = load_catalogue(tmp_path / "nowhere")
    assert gone.lessons == {} and gone.problems[0].message == "the folder is gone"


def test_the_library_reads_the_folder_again_when_a_file_changes(tmp_path: Path) -> None:
    folder = course(tmp_path)
    now = [0.0]
    library = LessonLibrary(folder, poll_s=1.0, clock=lambda: now[0])
    first = library.current()
    now[0] = 5.0
    assert library.current() is first  # nothing changed: the same catalogue, nothing read
    shutil.copy(SLOWER, folder / SLOWER.name)
    assert library.current() is first  # looked at 5 s: the next look is at 6 s at the earliest
    now[0] = 6.5
    second = library.current()
    assert list(second.lessons) == ["friction", "slower"]
    (folder / BROKEN).unlink()
    now[0] = 8.0
    assert library.current().problems == ()


def test_serve_refuses_a_lessons_folder_that_is_not_one(tmp_path: Path) -> None:
    from app.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["serve", "--lessons", str(tmp_path / "nowhere")])
    args = build_parser().parse_args(["serve", "--lessons", str(tmp_path)])
    assert args.lessons == tmp_path.resolve()


# --- the real server -----------------------------------------------------------------------------
def test_the_lab_serves_a_teachers_folder_and_follows_its_changes(tmp_path: Path) -> None:
    folder = course(tmp_path)
    with (
        running_server(tmp_path / "data", ("--lessons", str(folder))) as server,
        httpx.Client(base_url=server, timeout=30.0) as http,
    ):
        listed = http.get("/api/lessons").json()
        assert listed["folder"] == "course"
        assert [x["id"] for x in listed["lessons"]] == ["friction"]  # in place of lessons/
        assert [p["file"] for p in listed["problems"]] == [BROKEN]

        client = RawClient(re.sub(r"^http", "ws", server) + "/lab", read_gui=True)
        try:
            # the lab's lesson list: the teacher's lesson, then the broken file as an error line
            def listed_broken() -> list[tuple[str, ...]]:
                return [o for o in client.options if any(BROKEN in x for x in o)]

            wait_until("the lesson list", lambda: bool(listed_broken()))
            options = listed_broken()[0]
            assert any("friction" in x.lower() for x in options[1:])
            assert not any("Slower" in x for x in options)
            # ... and the loader's message under it, escaped: no tag reaches the page
            shown = [t for t in client.texts if "broken" in t and "number" in t]
            assert shown, client.texts
            assert "&lt;b&gt;broken" in shown[-1] and "<b>" not in shown[-1]

            # the teacher fixes the file (here: replaces it with a good lesson)
            (folder / BROKEN).unlink()
            shutil.copy(SLOWER, folder / SLOWER.name)
            wait_until(
                "the API's list to follow the folder",
                lambda: (
                    [x["id"] for x in http.get("/api/lessons").json()["lessons"]]
                    == ["friction", "slower"]
                ),
            )
            assert http.get("/api/lessons").json()["problems"] == []
            wait_until(
                "the lab's list to follow the folder",
                lambda: (
                    bool(client.options)
                    and any("slower" in x.lower() for x in client.options[-1])
                    and not any(BROKEN in x for x in client.options[-1])
                ),
            )
        finally:
            client.close()
