"""Send only what changed (app/ui/send.py), against a real viser server and client.

Every message that a handle queues is recorded on its way into viser's own message buffer
(the buffer's push, wrapped: the message is still pushed). The helpers must queue exactly the
message that viser's own setter queues for a change, and nothing where viser's setter would
send nothing; a frame drawn twice (the scene, a chart) sends nothing the second time.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Iterator
from typing import Any, get_type_hints

import numpy as np
import pytest
import viser
from viser import _messages

from app.lab.live import LiveRun
from app.lab.snapshot import make_snapshot
from app.runs.replay import Pose
from app.ui.plots import Plot, PlotsPanel
from app.ui.scene import LabScene
from app.ui.send import (
    seed_hints,
    set_array,
    set_position,
    set_uplot_data,
    set_wxyz,
    translate_camera,
)
from tests.load.viser_client import LabClient


class Recorder:
    """The messages pushed into a viser message buffer from now on."""

    def __init__(self, buffer: Any) -> None:
        self.messages: list[Any] = []
        push = buffer.push

        def recording(message: Any) -> None:
            self.messages.append(message)
            push(message)

        buffer.push = recording

    def take(self) -> list[Any]:
        out, self.messages = self.messages, []
        return out


def wire(message: Any) -> dict[str, Any]:
    """A message as it goes on the wire, without the node's name or the element's uuid."""
    d = message.as_serializable_dict()
    d.pop("name", None)
    d.pop("uuid", None)
    return d


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


@pytest.fixture(scope="module")
def client(server: viser.ViserServer) -> Iterator[viser.ClientHandle]:
    """A client connected through viser's websocket protocol (tests/load/viser_client.py)."""
    stop = threading.Event()
    url = f"ws://127.0.0.1:{server.get_port()}/"

    def run() -> None:
        async def main() -> None:
            c = LabClient(url, name="test_send")
            await c.connect()
            while not stop.is_set():
                await asyncio.sleep(0.05)
            await c.close()

        asyncio.run(main())

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30.0
    while not server.get_clients() and time.monotonic() < deadline:
        time.sleep(0.05)
    clients = list(server.get_clients().values())
    assert clients, "the client did not connect"
    yield clients[0]
    stop.set()
    thread.join(10.0)


@pytest.fixture
def broadcast(server: viser.ViserServer) -> Recorder:
    return Recorder(server._websock_server.get_message_buffer())


def test_pose_sent_as_viser_sends_it(server: viser.ViserServer, broadcast: Recorder) -> None:
    mine = server.scene.add_frame("/send/mine", show_axes=False)
    theirs = server.scene.add_frame("/send/theirs", show_axes=False)
    broadcast.take()
    q = np.array([0.8, 0.2, -0.4, 0.4])
    q /= np.linalg.norm(q)
    for value_mine, value_theirs in (((0.1, -0.2, 0.3), np.array([0.1, -0.2, 0.3])),):
        assert set_position(mine, value_mine)
        theirs.position = value_theirs
    assert set_wxyz(mine, q.tolist())
    theirs.wxyz = q
    sent = broadcast.take()
    assert [type(m) for m in sent] == [
        _messages.SetPositionMessage,
        _messages.SetPositionMessage,
        _messages.SetOrientationMessage,
        _messages.SetOrientationMessage,
    ]
    assert wire(sent[0]) == wire(sent[1]) and wire(sent[2]) == wire(sent[3])
    assert sent[0].owner == sent[1].owner  # the scope's owner, stamped as viser stamps it
    np.testing.assert_array_equal(mine.position, theirs.position)
    np.testing.assert_array_equal(mine.wxyz, theirs.wxyz)


def test_unchanged_pose_sends_nothing(server: viser.ViserServer, broadcast: Recorder) -> None:
    frame = server.scene.add_frame("/send/still", show_axes=False)
    set_position(frame, (0.5, 0.5, 0.5))
    broadcast.take()
    assert not set_position(frame, (0.5, 0.5, 0.5))
    assert not set_position(frame, (0.5 + 1e-9, 0.5, 0.5))  # within np.allclose, as viser
    frame.position = (0.5 + 1e-9, 0.5, 0.5)
    assert broadcast.take() == []
    assert set_position(frame, (0.5 + 1e-4, 0.5, 0.5))
    assert set_position(frame, (float("nan"), 0.5, 0.5))  # a NaN is a change (np.allclose)
    assert len(broadcast.take()) == 2


def test_array_sent_once(server: viser.ViserServer, broadcast: Recorder) -> None:
    points = np.array([[[0.0, 0.0, 0.0], [0.1, 0.2, 0.3]]])
    mine = server.scene.add_arrows("/send/arrow_mine", np.zeros((1, 2, 3)), (255, 0, 0))
    theirs = server.scene.add_arrows("/send/arrow_theirs", np.zeros((1, 2, 3)), (255, 0, 0))
    broadcast.take()
    assert set_array(mine, "points", points)
    theirs.points = points
    sent = broadcast.take()
    assert len(sent) == 2 and wire(sent[0]) == wire(sent[1])
    assert mine.points.dtype == theirs.points.dtype == np.float32
    np.testing.assert_array_equal(mine.points, theirs.points)
    assert not set_array(mine, "points", points)  # unchanged: nothing
    assert broadcast.take() == []
    points[0, 1, 0] = 0.5  # the caller's array is not the one queued or stored
    assert mine.points[0, 1, 0] == np.float32(0.1)
    longer = np.zeros((3, 2, 3))
    assert set_array(mine, "points", longer)  # another shape: sent
    assert mine.points.shape == (3, 2, 3)
    mine.remove()
    with pytest.raises(RuntimeError):
        set_array(mine, "points", points)


def test_uplot_data_as_viser_sends_it(server: viser.ViserServer, broadcast: Recorder) -> None:
    data = (np.linspace(0.0, 1.0, 5), np.arange(5.0), np.full(5, np.nan))
    series: Any = ({"label": "t"}, {"label": "y"}, {"label": "mark"})
    mine = seed_hints(server.gui.add_uplot(data, series))
    theirs = server.gui.add_uplot(data, series)
    assert vars(mine)["_prop_hints"] == get_type_hints(type(mine._impl.props))
    broadcast.take()
    new = (np.linspace(1.0, 2.0, 5), np.arange(5.0) ** 2, np.full(5, np.nan))
    set_uplot_data(mine, new)
    theirs.data = new
    sent = broadcast.take()
    assert [type(m) for m in sent] == [_messages.GuiUpdateMessage] * 2
    a, b = (m.as_serializable_dict(binary_buffers=[]) for m in sent)
    assert a["updates"].keys() == b["updates"].keys() == {"data"}
    for x, y in zip(mine.data, theirs.data, strict=True):
        np.testing.assert_array_equal(x, y)
        assert x.dtype == y.dtype == np.float64
    mine.visible = False  # the seeded hints serve the handle's own setters
    assert broadcast.take()


def test_translate_camera_keeps_viser_state(client: viser.ClientHandle) -> None:
    cam = client.camera
    cam.up_direction = (0.0, 0.0, 1.0)
    cam.position = (1.0, -1.0, 0.8)
    cam.look_at = (0.4, 0.0, 0.3)
    wxyz = np.array(cam.wxyz)
    record = Recorder(client._websock_connection.get_message_buffer())
    d = np.array([0.01, -0.02, 0.005])
    assert translate_camera(cam, np.array(cam.position) + d, np.array(cam.look_at) + d)
    sent = record.take()
    assert [type(m) for m in sent] == [
        _messages.SetCameraPositionMessage,
        _messages.SetCameraLookAtMessage,
    ]
    np.testing.assert_allclose(cam.position, (1.01, -1.02, 0.805))
    np.testing.assert_allclose(cam.look_at, (0.41, -0.02, 0.305))
    cam._update_wxyz()  # what viser's own setters would have computed: the same orientation
    np.testing.assert_allclose(cam.wxyz, wxyz, atol=1e-12)
    assert not translate_camera(cam, (np.nan, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert record.take() == []


def test_scene_frame_drawn_twice_sends_nothing(client: viser.ClientHandle) -> None:
    """A frame of an unchanged snapshot (paused, redrawn) sends no message; a moved arm sends
    its poses."""
    live = LiveRun("exp1")
    live.advance(200)
    snap = make_snapshot(live, seq=1, status="paused", speed=1.0, rate=None)
    scene = LabScene(client)
    record = Recorder(client._websock_connection.get_message_buffer())
    scene.show(snap)
    first = record.take()
    assert any(isinstance(m, _messages.SetPositionMessage) for m in first)
    scene.show(snap)
    assert record.take() == []
    moved = {k: v.copy() for k, v in snap.link_poses.items()}
    moved["link6"][:3, 3] += 0.01
    pose = Pose(link_poses=moved, p=snap.p, R_n=snap.R_n, R_d=snap.R_d, normal=snap.normal,
                lam=snap.lam, lam_d=snap.lam_d, f_f=snap.f_f, mu=snap.mu,
                trail=snap.window.trail, stick=snap.window.stick,
                eta_used=snap.eta_used)  # fmt: skip
    scene.draw(snap.world, pose)
    sent = record.take()
    assert [type(m) for m in sent] == [_messages.SetPositionMessage]


def test_chart_sends_changes_only(client: viser.ClientHandle) -> None:
    """A chart's unchanged data sends nothing; a new y range makes one chart with its data
    (no placeholder update after it); the force plot in two tabs shows the same."""
    panel = PlotsPanel(client)
    record = Recorder(client._websock_connection.get_message_buffer())
    t = np.linspace(0.0, 2.0, 200)
    series = {k: np.sin(t + i) for i, k in enumerate(
        ("lambda", "lambda_d", "delta_lambda", "dx1", "dx2", "dx3", "f_t", "f_n", "mu_lambda",
         "dx4", "dx5", "dx6", "z1", "z2", "z3", "z4", "z5", "z6"))}  # fmt: skip
    panel.show(t, series, [])
    first = record.take()
    made = [m for m in first if isinstance(m, _messages.GuiUplotMessage)]
    assert len(made) == len(panel.live)  # each chart re-made for its first range, with data
    assert not any(isinstance(m, _messages.GuiUpdateMessage) and "data" in m.updates
                   for m in first)  # fmt: skip
    force = panel.plots["force"]
    assert len(force) == 2 and force[0].range == force[1].range
    for a, b in zip(force[0].handle.data, force[1].handle.data, strict=True):
        np.testing.assert_array_equal(a, b)  # one computation, the same chart in both tabs
    panel.show(t, series, [])
    assert not any(isinstance(m, _messages.GuiUplotMessage | _messages.GuiUpdateMessage)
                   for m in record.take())  # fmt: skip
    series2 = {k: v * 0.99 for k, v in series.items()}  # fits the ranges: data updates only
    panel.show(t, series2, [])
    updates = [m for m in record.take() if isinstance(m, _messages.GuiUpdateMessage)]
    assert len(updates) == len(panel.live)
    plot: Plot = panel.live[0]
    np.testing.assert_array_equal(plot.handle.data[1], series2["lambda"])
