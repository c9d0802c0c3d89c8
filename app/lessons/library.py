"""The lessons a server shows: one folder (the built-in lessons/, or a teacher's own given by
`forcelab serve --lessons DIR`), read file by file and read again when its files change.

    library = LessonLibrary(Path("my-course"))
    catalogue = library.current()     # the lessons that load, and one Problem per file that not
    catalogue.lessons["my-lesson"]    # app.lessons.lesson.Lesson, by id, in the order of numbers
    catalogue.problems                # (file name, the loader's message) of each broken file

A teacher's folder replaces the built-in lessons (it is not added to them): the lab shows that
course and nothing else, so a teacher's numbering never collides with ours; to keep a built-in
lesson, copy its file into the folder.

Nothing watches the folder in a thread. `current()` looks at the files' names, sizes and
modification times at most once every POLL_S (a stat of each file, no read) and reads the
folder again only when they differ; the lab's lesson panels and GET /api/lessons call it when
they show the list. One broken file never hides the others: it becomes a Problem, shown as an
error line in the list with the loader's message (escaped where it is shown: app.ui.text). A
file the same id or number as an earlier one (by number, then name) is a Problem too.

Bounded: at most MAX_FILES lesson files are read (the rest is one Problem), none larger than
MAX_BYTES (a Problem, never read).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from app.folder_watch import FolderWatch, Stamp, stamp_of
from app.lessons.lesson import LESSONS_DIR, Lesson, lesson_files, load_lesson

#: Least time between two looks at the folder [s].
POLL_S = 1.0
#: Most lesson files read from one folder.
MAX_FILES = 100
#: Largest lesson file read [bytes] (the longest built-in lesson is about 12 kB).
MAX_BYTES = 256 * 1024
#: Longest message kept of a broken file [characters].
MAX_MESSAGE = 600


@dataclass(frozen=True)
class Problem:
    """A lesson file that could not be shown: its name and why (the loader's message)."""

    file: str
    message: str


@dataclass(frozen=True)
class Catalogue:
    """What one look at the folder found."""

    directory: Path
    lessons: dict[str, Lesson] = field(default_factory=dict)
    problems: tuple[Problem, ...] = ()
    #: What the folder's files looked like when read (None: there was no folder).
    stamp: Stamp | None = None


def load_catalogue(directory: Path, stamp: Stamp | None = None) -> Catalogue:
    """Every lesson of `directory` that loads, and a Problem for each file that does not
    (`stamp`: the files as the watch saw them just now, if the caller has looked)."""
    if not directory.is_dir():
        return Catalogue(directory, problems=(Problem(directory.name, "the folder is gone"),))
    if stamp is None:
        stamp = stamp_of(lesson_files(directory), MAX_FILES)
    problems: list[Problem] = []
    loaded: list[Lesson] = []
    for name, size, _ in stamp[:MAX_FILES]:
        if size > MAX_BYTES:
            problems.append(Problem(name, f"{size} bytes; a lesson file has at most {MAX_BYTES}"))
            continue
        try:
            loaded.append(load_lesson(directory / name))
        except Exception as exc:  # any fault of one file (LessonError, bad UTF-8, TOML, I/O)
            problems.append(Problem(name, str(exc)[:MAX_MESSAGE] or type(exc).__name__))
    if len(stamp) > MAX_FILES:
        problems.append(Problem("…", f"more than {MAX_FILES} lesson files: the first are shown"))
    lessons: dict[str, Lesson] = {}
    numbers: dict[int, str] = {}
    for lesson in sorted(loaded, key=lambda x: (x.number, x.path.name)):
        file = lesson.path.name
        if lesson.id in lessons:
            problems.append(Problem(file, f"key 'id': {lesson.id!r} is used twice"))
        elif lesson.number in numbers:
            problems.append(
                Problem(file, f"key 'number': {lesson.number} is used by {numbers[lesson.number]}")
            )
        else:
            lessons[lesson.id] = lesson
            numbers[lesson.number] = lesson.id
    problems.sort(key=lambda p: p.file)
    return Catalogue(directory, lessons, tuple(problems), stamp)


class LessonLibrary:
    """One folder of lessons, read again when its files change (see the module docstring)."""

    def __init__(
        self,
        directory: Path = LESSONS_DIR,
        poll_s: float = POLL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.directory = Path(directory)
        self._watch = FolderWatch(
            self.directory, lesson_files, load_catalogue, MAX_FILES, poll_s, clock
        )

    def current(self) -> Catalogue:
        """The catalogue; the same object until a file of the folder changes."""
        return self._watch.current()


_DEFAULT: LessonLibrary | None = None
_DEFAULT_LOCK = threading.Lock()


def default_library() -> LessonLibrary:
    """The built-in lessons/ (one library for every panel that is given none)."""
    global _DEFAULT
    with _DEFAULT_LOCK:
        if _DEFAULT is None:
            _DEFAULT = LessonLibrary()
        return _DEFAULT


__all__ = [
    "MAX_BYTES",
    "MAX_FILES",
    "POLL_S",
    "Catalogue",
    "LessonLibrary",
    "Problem",
    "default_library",
    "load_catalogue",
]
