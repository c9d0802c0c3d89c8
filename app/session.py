"""A session: one browser client's own live run (sandbox mode).

    GUI callbacks --post--> Inbox --take--> Worker (owns the LiveRun) --put--> SnapshotSlot
                                                                                  |
    client scene and plots <--show-- Publisher (~30 Hz, latest snapshot only) <---+

Three threads per session: viser's callback pool (shared), the worker, the publisher. The
publisher drops snapshots it has no time for; the worker never waits for it.
"""

from __future__ import annotations

import logging
import threading
import time

import viser

from app.jobs import RunExecutor
from app.lesson_panel import LessonPanel
from app.live import LiveRun
from app.messages import Inbox
from app.pacing import DEFAULT_SPEED, SPEEDS
from app.panel import LabPanel
from app.scene import LabScene
from app.snapshot import Snapshot, SnapshotSlot
from app.worker import Worker

log = logging.getLogger(__name__)

#: Frames per second pushed to the browser at most.
DISPLAY_HZ = 30.0
DEFAULT_PRESET = "exp1"


class Publisher(threading.Thread):
    """Shows the latest snapshot in the client's scene and panel, at most DISPLAY_HZ times/s."""

    def __init__(self, slot: SnapshotSlot, scene: LabScene, panel: LabPanel, name: str) -> None:
        super().__init__(name=name, daemon=True)
        self.slot = slot
        self.scene = scene
        self.panel = panel
        self.frames = 0
        self.show_time = 0.0  # [s] spent showing, in all
        self._stop_event = threading.Event()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop_event.set()
        if self.is_alive():
            self.join(timeout)

    def run(self) -> None:
        seq = 0
        period = 1.0 / DISPLAY_HZ
        while not self._stop_event.is_set():
            snap = self.slot.wait_newer(seq, timeout=0.25)
            if snap is None:
                continue
            start = time.perf_counter()
            try:
                self.scene.show(snap)
                self.panel.show(snap)
            except Exception:  # a closing client may refuse messages: stop quietly
                if self._stop_event.is_set():
                    return
                log.exception("publisher")
            seq = snap.seq
            self.frames += 1
            spent = time.perf_counter() - start
            self.show_time += spent
            self._stop_event.wait(max(0.0, period - spent))


class Session:
    """The live run of one client, with its GUI and scene."""

    def __init__(
        self,
        client: viser.ClientHandle,
        executor: RunExecutor | None = None,
        preset: str = DEFAULT_PRESET,
    ) -> None:
        self.client = client
        self.inbox = Inbox()
        self.slot = SnapshotSlot()
        self.live = LiveRun(preset)
        self.scene = LabScene(client)
        self.panel = LabPanel(client, self.inbox, self.scene)
        cid = client.client_id
        self.worker = Worker(
            self.live,
            self.inbox,
            self.slot,
            speed=SPEEDS[DEFAULT_SPEED],
            on_save=executor.save_live if executor is not None else None,
            name=f"forcelab-worker-{cid}",
        )
        self.publisher = Publisher(self.slot, self.scene, self.panel, f"forcelab-publish-{cid}")
        self.lesson_panel = LessonPanel.for_session(self, executor)  # the Lesson folder

    def start(self) -> None:
        self.worker.start()
        self.publisher.start()
        self.scene.camera_overview()

    def close(self) -> None:
        """End the loop (the tab was closed): first stop showing, then stop computing."""
        self.publisher.stop()
        self.worker.stop()

    def latest(self) -> Snapshot | None:
        return self.slot.latest()
