"""The controllers of one's own a lab offers: one folder (`forcelab serve --controllers DIR`),
read again when its files change (the pattern of app.lessons.library).

    library = ControllerLibrary(Path("my-controllers"))
    library.current().names        # ('user:mine.py:Mine@1a2b3c4d5e6f', ...): the lab's choices
    resolve = library.resolver()   # one per live run: name -> its own Sandbox
    engine = Engine(settings, resolve(name))

A file's classes are found by reading it (the classes whose bases name UserController): no
code of a student runs in the server's process, only in a sandbox (app.controllers.sandbox).
A choice's name carries a hash of its file: when the file changes, the lab lists the new name
and a live run that picks it starts a fresh sandbox on the new code; a run on the old code goes
on with the sandbox it has until it restarts.

Nothing watches the folder in a thread: current() stats the files at most once every POLL_S
(app.folder_watch).
Bounded: at most MAX_FILES files of at most MAX_BYTES each (larger ones are a Problem).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from app.controllers.sandbox import Limits, Sandbox
from app.folder_watch import FolderWatch, Stamp, stamp_of
from sim.control.user import (
    ControllerSource,
    SampledController,
    controllers_in,
    is_user_name,
    source_of,
)
from sim.experiments import PresetError

POLL_S = 1.0
MAX_FILES = 50
MAX_BYTES = 256 * 1024


@dataclass(frozen=True)
class ControllerCatalogue:
    """What one look at the folder found: the sources by run name, and problems by file."""

    directory: Path
    sources: dict[str, ControllerSource] = field(default_factory=dict)
    problems: tuple[tuple[str, str], ...] = ()
    stamp: Stamp | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.sources)


def _files(directory: Path) -> list[Path]:
    return sorted(p for p in directory.glob("*.py") if p.is_file() and not p.name.startswith("_"))


def load_catalogue(directory: Path, stamp: Stamp | None = None) -> ControllerCatalogue:
    if not directory.is_dir():
        return ControllerCatalogue(directory, problems=((directory.name, "the folder is gone"),))
    stamp = stamp_of(_files(directory), MAX_FILES) if stamp is None else stamp
    sources: dict[str, ControllerSource] = {}
    problems = []
    for name, size, _ in stamp[:MAX_FILES]:
        if size > MAX_BYTES:
            problems.append((name, f"{size} bytes; a controller file has at most {MAX_BYTES}"))
            continue
        path = directory / name
        classes = controllers_in(path)
        if not classes:
            problems.append((name, "no class deriving from UserController (or a syntax error)"))
        for cls in classes:
            try:
                src = source_of(path, cls)
            except OSError as exc:
                problems.append((name, str(exc)))
                continue
            if not is_user_name(src.name):
                problems.append((name, "a file name of letters, digits, '.', '_' and '-' only"))
                break
            sources[src.name] = src
    return ControllerCatalogue(directory, sources, tuple(problems), stamp)


class ControllerLibrary:
    """One folder of controllers of one's own, read again when its files change."""

    def __init__(
        self,
        directory: Path,
        limits: Limits | None = None,
        poll_s: float = POLL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.directory = Path(directory)
        self.limits = limits if limits is not None else Limits()
        self._watch = FolderWatch(self.directory, _files, load_catalogue, MAX_FILES, poll_s, clock)

    def current(self) -> ControllerCatalogue:
        """The catalogue; the same object until a file of the folder changes."""
        return self._watch.current()

    def resolver(self) -> Callable[[str], SampledController]:
        """name -> a Sandbox of this run's own (kept per name; one process per live run)."""
        boxes: dict[str, Sandbox] = {}

        def resolve(name: str) -> SampledController:
            box = boxes.get(name)
            if box is not None:
                return box
            source = self.current().sources.get(name)
            if source is None:
                raise PresetError(
                    f"controller {name!r} is not in {self.directory.name}/ (its file changed "
                    "or is gone: choose it again from the list)"
                )
            for old in boxes.values():  # one process per run: the previous choice ends
                old.close()
            boxes.clear()
            box = boxes[name] = Sandbox(source, self.limits)
            return box

        return resolve


__all__ = ["ControllerCatalogue", "ControllerLibrary", "load_catalogue"]
