"""A folder read again when its files change, without a thread: the pattern behind the lab's
lesson folder (app.lessons.library) and controllers folder (app.controllers.library).

    watch = FolderWatch(directory, files=lesson_files, load=load_catalogue, max_files=100)
    watch.current()     # what load() made of the folder; the same object until a file changes

`current()` looks at the files' names, sizes and modification times at most once every poll_s
(a stat of each file, no read) and calls load(directory, stamp) only when they differ. The
stamp lists at most max_files + 1 files, so a caller can tell "more than max_files".
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Generic, Protocol, TypeVar

#: Name, size and modification time (ns) of each file: what a change changes.
Stamp = tuple[tuple[str, int, int], ...]


class Stamped(Protocol):
    @property
    def stamp(self) -> Stamp | None: ...


C = TypeVar("C", bound=Stamped)


def stamp_of(files: list[Path], max_files: int) -> Stamp:
    """The stamp of the first max_files + 1 of `files`."""
    out = []
    for path in files[: max_files + 1]:
        try:
            st = path.stat()
        except OSError:
            continue  # removed between the listing and the stat: the next look sees it gone
        out.append((path.name, st.st_size, st.st_mtime_ns))
    return tuple(out)


class FolderWatch(Generic[C]):
    """One folder and what load() made of it, read again when its files change."""

    def __init__(
        self,
        directory: Path,
        files: Callable[[Path], list[Path]],
        load: Callable[[Path, Stamp | None], C],
        max_files: int,
        poll_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.directory = Path(directory)
        self.poll_s = poll_s
        self.clock = clock
        self._files = files
        self._load = load
        self._max_files = max_files
        self._lock = threading.Lock()
        self._value = load(self.directory, None)
        self._looked = clock()

    def stamp(self) -> Stamp:
        return stamp_of(self._files(self.directory), self._max_files)

    def current(self) -> C:
        with self._lock:
            now = self.clock()
            if now - self._looked < self.poll_s:
                return self._value
            self._looked = now
            stamp = self.stamp() if self.directory.is_dir() else None
            if stamp != self._value.stamp:
                self._value = self._load(self.directory, stamp)
            return self._value


__all__ = ["FolderWatch", "Stamp", "stamp_of"]
