"""A lecture's shared run is drawn once for all its viewers (app.lab.session.LecturePublisher on
the server's scene, app.ui.scene.LabScene), encoded once (app.ui.broadcast), and every
viewer's page receives the same scene updates; a viewer that turns an overlay on or branches
draws its own nodes, and back on the lecture it shows the server's again. Real viser clients
(tests/browser/raw_client.py) on a real Lab."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import zstandard

from app.lab import messages as m
from app.lab.live import LiveRun
from app.lab.snapshot import SnapshotSlot, make_snapshot
from app.lab.viser_lab import Lab
from app.runs.jobs import RunExecutor
from app.runs.store import RunStore
from app.ui import broadcast
from app.ui.look import PageLook
from app.ui.scene import PROJECTOR_FACTOR
from tests.browser.raw_client import RawClient
from tests.waiting import wait_for

TOKEN = "lecture-broadcast-token"
VIEWERS = 4


class SceneReader(RawClient):
    """A raw client that keeps, per frame, the scene messages it received: (type, name,
    owner) and SetPositionMessage's position."""

    def __init__(self, url: str) -> None:
        self.scene_frames: list[list[tuple[str, str, str, Any]]] = []
        self._lock = threading.Lock()
        super().__init__(url, read_gui=True)

    def _read(self, data: bytes) -> None:
        super()._read(data)
        size = int.from_bytes(data[:8], "little")
        csize = int.from_bytes(data[8:16], "little")
        inner = zstandard.ZstdDecompressor().decompress(data[16 : 16 + csize], size)
        got = [
            (msg["type"], str(msg.get("name", "")), str(msg.get("owner", "")),
             msg.get("position"))
            for msg in msgspec.msgpack.decode(inner).get("messages", ())
            if "name" in msg and "owner" in msg
        ]  # fmt: skip
        if got:
            with self._lock:
                self.scene_frames.append(got)

    def messages(self) -> list[tuple[str, str, str, Any]]:
        with self._lock:
            return [x for f in self.scene_frames for x in f]


def test_a_lectures_scene_is_drawn_once_for_every_viewer(tmp_path: Path) -> None:
    lab = Lab(RunExecutor(RunStore(tmp_path)), lecture=True, teacher_token=TOKEN)
    lecture = lab.lecture
    assert lecture is not None and lecture.scene is not None and broadcast.installed()
    url = f"ws://127.0.0.1:{lab.port}"
    clients: list[SceneReader] = []
    try:
        clients = [SceneReader(url) for _ in range(VIEWERS)]
        wait_for(lambda: lab.session_count == VIEWERS)
        sessions = [lab.sessions[cid] for cid in sorted(lab.sessions)]
        assert all(s.scene.shared and not s.scene.own for s in sessions)
        reused = broadcast.COUNTS.reused
        lecture.loop.inbox.post(m.Play())  # as the teacher's Play
        wait_for(lambda: lecture.publisher is not None and lecture.publisher.frames >= 10)
        wait_for(lambda: all(s.publisher.frames >= 2 for s in sessions))

        # one build: the server's scene draws every frame, no viewer's scene draws one
        assert lecture.scene.drawn >= 10
        assert [s.scene.drawn for s in sessions] == [0] * VIEWERS
        # one encoding: the other connections sent the frames' bytes from the cache
        assert broadcast.COUNTS.reused - reused >= (VIEWERS - 1) * 5

        # every viewer's page receives the same scene updates, the server's (owner "")
        def moves(c: SceneReader) -> list[Any]:
            return [x[3] for x in c.messages() if x[:3] == ("SetPositionMessage", "/tool/R_n", "")]

        wait_for(lambda: all(len(moves(c)) >= 5 for c in clients))
        lecture.loop.inbox.post(m.Pause())
        time.sleep(0.5)  # the last frames reach every connection
        # the same updates: a connection that lagged took two frames in one window, where the
        # newer pose had replaced the older (viser's buffer keeps the latest of a node's)
        seen = sorted((moves(c) for c in clients), key=len)
        first = seen[-1]
        for other in seen:
            it = iter(first)
            assert all(any(p == q for q in it) for p in other), "in the same order"
            assert other[-1] == first[-1]
        assert len(set(map(tuple, first))) >= 3  # the tool moved
        assert not any(x[2] for c in clients for x in c.messages())  # no client's own nodes

        # a page that opens later sees the current state: the arm's meshes and its pose now
        late = SceneReader(url)
        clients.append(late)
        wait_for(lambda: lab.session_count == VIEWERS + 1)
        wait_for(lambda: bool(moves(late)) and moves(late)[-1] == first[-1])
        assert any(t == "MeshMessage" and n.startswith("/robot/") for t, n, _, _ in
                   late.messages())  # fmt: skip

        # an overlay: that viewer draws its own nodes (its client's), the others do not
        lecture.loop.inbox.post(m.Play())
        viewer = sessions[1]
        viewer.scene.set_overlays(contact=True)
        wait_for(lambda: viewer.scene.own and viewer.scene.drawn >= 2)
        owner = str(viewer.client.client_id)
        wait_for(lambda: any(x[2] == owner for x in clients[1].messages()))
        assert not any(x[2] for c in (clients[0], *clients[2:]) for x in c.messages())
        viewer.scene.set_overlays(contact=False)  # back: its nodes go, the server's show
        wait_for(lambda: not viewer.scene.own)

        def removed() -> list[tuple[str, str, str, Any]]:
            return [x for x in clients[1].messages() if x[0] == "RemoveSceneNodeMessage"]

        wait_for(lambda: {x[1] for x in removed()} >= {"/robot/link1", "/tool/R_n", "/trail"},
                 explain=lambda: sorted({x[0] for x in clients[1].messages()}))  # fmt: skip
        assert all(x[2] == owner for x in removed())

        # a replay of a stored run draws into the viewer's own nodes; Back to live drops them
        lecture.loop.inbox.post(m.SaveRun())  # as the teacher's Save run
        saved = wait_for(lambda: (x := lecture.loop.latest()) is not None and x.saved_run)
        replayer = sessions[3]
        wait_for(
            lambda: replayer.replay.open(str(saved)),
            every=0.2,
            explain=lambda: replayer.replay.info.content,
        )  # once the run is written
        wait_for(lambda: replayer.scene.own and replayer.scene.drawn >= 1)
        replayer.replay.leave()
        wait_for(lambda: not replayer.scene.own)

        # a branch draws its own loop's scene; back on the lecture it shows the server's
        brancher = sessions[2]
        assert brancher.branch() is None
        wait_for(lambda: brancher.scene.own and not brancher.scene.shared)
        assert brancher.back_to_lecture() is None
        wait_for(lambda: brancher.scene.shared and not brancher.scene.own)
        assert sessions[0].scene.drawn == 0
    finally:
        for c in clients:
            c.close()
        lab.stop()


def test_a_projector_lecture_draws_the_shared_scene_large_once(tmp_path: Path) -> None:
    """`forcelab serve --lecture --projector`: the server's scene is in projector sizes, and
    the viewers (whose pages open in projector mode) show it instead of drawing their own."""
    look = PageLook(projector=True, graphics="fast")
    lab = Lab(RunExecutor(RunStore(tmp_path)), lecture=True, teacher_token=TOKEN, look=look)
    lecture = lab.lecture
    assert lecture is not None and lecture.scene is not None
    assert lecture.scene.factor == PROJECTOR_FACTOR
    clients: list[SceneReader] = []
    try:
        clients = [SceneReader(f"ws://127.0.0.1:{lab.port}") for _ in range(2)]
        wait_for(lambda: lab.session_count == 2)
        sessions = lab.session_list()
        lecture.loop.inbox.post(m.Play())
        wait_for(lambda: all(s.publisher.frames >= 3 for s in sessions))
        assert all(s.scene.factor == PROJECTOR_FACTOR for s in sessions)
        assert [s.scene.drawn for s in sessions] == [0, 0] and lecture.scene.drawn > 0
        sessions[0].scene.set_projector(False)  # that page turns projector mode off: its own
        wait_for(lambda: sessions[0].scene.own)
        assert not sessions[1].scene.own
    finally:
        for c in clients:
            c.close()
        lab.stop()


def test_a_newer_snapshot_is_taken_without_the_slots_lock() -> None:
    """A viewer's publisher that comes back for a frame finds the newer snapshot without
    queueing on the slot's lock (held here by another thread, as 200 threads of a lecture
    took turns on it); only one that is up to date waits."""
    slot = SnapshotSlot()
    snap = make_snapshot(LiveRun("exp1"), seq=3, status="paused", speed=1.0, rate=None)
    slot.put(snap)
    got: list[object] = []
    with slot._cond:  # the lock busy
        reader = threading.Thread(target=lambda: got.append(slot.wait_newer(2, timeout=5.0)))
        reader.start()
        reader.join(2.0)
        assert got == [snap]
    assert slot.wait_newer(3, timeout=0.05) is None  # none newer: waited, then nothing
