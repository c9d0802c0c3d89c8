"""One thread per process for every session: its loop's turns and its display frames.

    Display thread: for each source that is due (or has a message waiting):
        a worker's turn (Worker.turn: the inbox, the samples due, a snapshot) --put--> SnapshotSlot
        a publisher's turn (Publisher.turn: a frame of the latest snapshot, if newer)

A thread per session's worker and one per session's publisher (as before) made a lab process
of 15 sessions run 30 threads beside viser's event loop, all taking turns at the interpreter's
lock. Each numpy call of a frame or a snapshot gives the lock up and queues for it again behind
the other threads, and the handing over counted as CPU: in a process of 8 sessions a snapshot
took 1.2 ms of CPU against 0.32 ms alone, a live turn 0.9 ms against 0.35 (30 clients on two
processes: 8 frames a second built per client, about one received). One thread for all of a
process's sessions does the same work without handing the lock to itself. The compiled loop
still runs without the lock (numba nogil), beside viser's event loop; the processes of a pool
(app.lab.pool) give the cores their parallel work.

A source's `turn(now)` does at most one step or frame and returns when it wants its next turn;
the display sleeps until the earliest of those (at most TICK) or until a source's inbox wakes
it, so a paused source costs nothing but its check. A turn that raises is logged and the
others go on. A student's controller of one's own runs in this thread too: its time budget
(sim.control.user) bounds what it can hold the other sessions of its process up.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Protocol

log = logging.getLogger(__name__)

#: Longest sleep of the display [s]: a new snapshot of a source that is due is shown within it.
TICK = 1.0 / 120.0


class FrameSource(Protocol):
    """What the display drives (app.lab.session.Publisher)."""

    name: str

    def turn(self, now: float) -> float:
        """Show a frame if one is due; return the time [perf_counter s] of the next turn."""
        ...


class Display:
    """The thread that shows all frame sources of this process (started with the first)."""

    def __init__(self, tick: float = TICK) -> None:
        self.tick = tick
        self._sources: dict[int, FrameSource] = {}
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self.turning: FrameSource | None = None  # the source being shown (remove waits for it)

    def add(self, source: FrameSource) -> None:
        with self._cond:
            self._sources[id(source)] = source
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(
                    target=self._run, name="forcelab-display", daemon=True
                )
                self._thread.start()
            self._cond.notify_all()

    def remove(self, source: FrameSource, timeout: float = 2.0) -> None:
        """No more turns for `source`; returns once a turn of it under way has ended (unless
        called from the display's own thread, i.e. from the source's turn)."""
        with self._cond:
            self._sources.pop(id(source), None)
            if threading.current_thread() is self._thread:
                return
            self._cond.wait_for(lambda: self.turning is not source, timeout)

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def __len__(self) -> int:
        with self._cond:
            return len(self._sources)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._sources:
                    self._cond.wait()
                sources = list(self._sources.values())
            earliest = time.perf_counter() + self.tick
            for source in sources:
                with self._cond:
                    if id(source) not in self._sources:
                        continue  # removed meanwhile
                    self.turning = source
                try:
                    earliest = min(earliest, source.turn(time.perf_counter()))
                except Exception:
                    log.exception("display: %s", source.name)
                finally:
                    with self._cond:
                        self.turning = None
                        self._cond.notify_all()
            wait = earliest - time.perf_counter()
            if wait > 0.0:
                with self._cond:
                    self._cond.wait(wait)


#: The display of this process: every session's publisher is one of its sources.
DISPLAY = Display()
