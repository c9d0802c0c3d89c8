"""Send only what changed (app/ui/send.py), against a real viser server and client.

Every message that a handle queues is recorded on its way into viser's own message buffer
(the buffer's push, wrapped: the message is still pushed). The helpers must queue exactly the
message that viser's own setter queues for a change, and nothing where viser's setter would
send nothing; a frame drawn twice (the scene, a chart) sends nothing the second time.
"""

from __future__ import annotations

import asyncio
import dataclasses
import threading
import time
from collections.abc import Iterator
from typing import Any, get_type_hints

import msgspec
import numpy as np
import pytest
import viser
import zstandard
from viser import _messages
from viser.infra._messages import _prepare_for_serialization

from app.lab.live import LiveRun
from app.lab.messages import Inbox
from app.lab.snapshot import make_snapshot
from app.runs.replay import Pose
from app.ui.panel import LabPanel, events_markdown
from app.ui.plots import Plot, PlotsPanel, marks_md, marks_of
from app.ui.scene import LabScene
from app.ui.send import (
    _binary,
    _SetCameraLookAtMessage,
    _SetCameraPositionMessage,
    gui_update_message,
    orientation_message,
    position_message,
    scene_update_message,
    seed_hints,
    set_array,
    set_markdown,
    set_position,
    set_text,
    set_uplot_data,
    set_wxyz,
    translate_camera,
)
from sim.engine.runner import Event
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


def kind(message: Any) -> str:
    """The message's type on the wire (a quick class of app.ui.send or viser's own)."""
    return str(message.as_serializable_dict([])["type"])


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
    assert [kind(m) for m in sent] == ["SetPositionMessage"] * 2 + ["SetOrientationMessage"] * 2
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
    assert [kind(m) for m in sent] == ["GuiUpdateMessage"] * 2
    a, b = (m.as_serializable_dict(binary_buffers=[]) for m in sent)
    assert a["updates"].keys() == b["updates"].keys() == {"data"}
    assert a["updates"] == b["updates"]  # the same placeholders, in the same order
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
    assert [kind(m) for m in sent] == ["SetCameraPositionMessage", "SetCameraLookAtMessage"]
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
    assert [kind(m) for m in sent] == ["SetPositionMessage"]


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


# --- the quick messages' encoding against viser's own -----------------------------------------


def message_pairs(owner: str) -> list[tuple[Any, Any]]:
    """(app.ui.send's message, viser's own) with the same content, as the helpers make them."""
    rng = np.random.default_rng(7)
    arrow = rng.normal(size=(1, 2, 3)).astype(np.float32)
    trail = rng.normal(size=(501, 2, 3)).astype(np.float32)
    chart = (np.linspace(0.0, 3.0, 400), rng.normal(size=400), np.full(400, np.nan))
    p = tuple(float(x) for x in rng.normal(size=3))
    q = tuple(float(x) for x in rng.normal(size=4))
    pairs: list[tuple[Any, Any]] = [
        (position_message("/a/b", p), _messages.SetPositionMessage("/a/b", p)),  # type: ignore[arg-type]
        (orientation_message("/a/b", q), _messages.SetOrientationMessage("/a/b", q)),  # type: ignore[arg-type]
        (
            scene_update_message("/force", "points", arrow),
            _messages.SceneNodeUpdateMessage("/force", {"points": arrow}),
        ),
        (
            scene_update_message("/trail", "points", trail),
            _messages.SceneNodeUpdateMessage("/trail", {"points": trail}),
        ),
        (
            scene_update_message("/labels", "text", "λ 3.1 N\nforces: 1 cm = 2 N"),
            _messages.SceneNodeUpdateMessage("/labels", {"text": "λ 3.1 N\nforces: 1 cm = 2 N"}),
        ),
        (
            scene_update_message("/labels", "visible", False),
            _messages.SceneNodeUpdateMessage("/labels", {"visible": False}),
        ),
        (
            gui_update_message("u-1", "data", chart),
            _messages.GuiUpdateMessage("u-1", {"data": chart}),
        ),
        (
            gui_update_message("u-2", "_markdown", "**t = 1.000 s**"),
            _messages.GuiUpdateMessage("u-2", {"_markdown": "**t = 1.000 s**"}),
        ),
        (  # values the quick path leaves to viser's walk (a numpy scalar, a list)
            scene_update_message("/x", "scale", np.float64(0.5)),
            _messages.SceneNodeUpdateMessage("/x", {"scale": np.float64(0.5)}),
        ),
        (
            gui_update_message("u-3", "options", ["a", np.str_("b")]),
            _messages.GuiUpdateMessage("u-3", {"options": ["a", np.str_("b")]}),
        ),
        (_SetCameraPositionMessage(p), _messages.SetCameraPositionMessage(p)),  # type: ignore[arg-type]
        (_SetCameraLookAtMessage(p), _messages.SetCameraLookAtMessage(p)),  # type: ignore[arg-type]
    ]
    for mine, theirs in pairs:
        if hasattr(theirs, "owner"):
            mine.owner = theirs.owner = owner  # as a client scope's SceneApi stamps them
    return pairs


def encode(messages: list[Any]) -> tuple[bytes, list[bytes]]:
    """The msgpack of the messages and their binary buffers, as viser's producer makes them."""
    buffers: list[memoryview] = []
    payload = msgspec.msgpack.encode(tuple(m.as_serializable_dict(buffers) for m in messages))
    return payload, [bytes(b) for b in buffers]


def test_quick_messages_encode_as_viser_does() -> None:
    """Each quick message gives viser's dict (keys in viser's order), so the same msgpack bytes
    and binary buffers, with or without binary buffers; and viser's redundancy key."""
    pairs = message_pairs("client-3")
    for mine, theirs in pairs:
        assert type(mine) is not type(theirs) and isinstance(mine, type(theirs))
        a, b = mine.as_serializable_dict([]), theirs.as_serializable_dict([])
        assert list(a.items()) == list(b.items()), type(theirs).__name__
        assert mine.redundancy_key() == theirs.redundancy_key()
        inline_a = msgspec.msgpack.encode(mine.as_serializable_dict())
        assert inline_a == msgspec.msgpack.encode(theirs.as_serializable_dict())
    assert encode([m for m, _ in pairs]) == encode([t for _, t in pairs])  # one frame's window
    a_buffers = encode([m for m, _ in pairs])[1]
    assert len(a_buffers) == 2 + 3  # the two point arrays and the chart's three series
    strided = np.arange(12.0).reshape(3, 4)[:, ::2]  # not contiguous: copied, as viser does
    mine_buffers: list[memoryview] = []
    theirs_buffers: list[memoryview] = []
    assert _binary(strided, mine_buffers) == _prepare_for_serialization(
        strided, Any, theirs_buffers
    )
    assert bytes(mine_buffers[0]) == bytes(theirs_buffers[0]) == strided.tobytes()
    assert bytes(_binary(strided, None)) == strided.tobytes()


def test_client_messages_decode_as_viser_classes() -> None:
    """The quick classes are not in viser's map of message names (their names begin with "_"):
    a client's GuiUpdateMessage still decodes as viser's own class, which viser's handlers are
    registered for by exact type."""
    names = _messages.Message._subclass_from_type_string()
    assert names["GuiUpdateMessage"] is _messages.GuiUpdateMessage
    assert names["SetPositionMessage"] is _messages.SetPositionMessage
    raw = msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": "u", "updates": {"value": 1}})
    assert type(_messages.Message.deserialize(raw)) is _messages.GuiUpdateMessage


class FrameClient:
    """A client speaking viser's protocol (tests/load/viser_client.py) that keeps every frame
    the server sends it, undecoded."""

    def __init__(self, url: str) -> None:
        self.frames: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main(url)), daemon=True)
        self._thread.start()

    async def _main(self, url: str) -> None:
        client = LabClient(url, name="test_send_frames")
        client.decode = False
        await client.connect()
        assert client._reader is not None
        client._reader.cancel()  # read here instead
        while not self._stop.is_set():
            try:
                raw = await asyncio.wait_for(client._ws.recv(), 0.1)
            except TimeoutError:
                continue
            if isinstance(raw, bytes):
                self.frames.append(raw)
        await client.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10.0)


def frame_parts(raw: bytes) -> tuple[bytes, list[bytes]]:
    """A server frame's messages (msgpack, as encoded alone) and binary buffers: viser's layout
    (_infra.py _message_producer): sizes, zstd(msgpack), buffers each 8-byte aligned."""
    size = int.from_bytes(raw[0:8], "little")
    csize = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + csize], max_output_size=size)
    frame = msgspec.msgpack.decode(inner)
    offset, buffers = 16 + csize, []
    for n in frame["binaryBufferLengths"]:
        offset += (8 - offset % 8) % 8
        buffers.append(raw[offset : offset + n])
        offset += n
    assert offset == len(raw)
    return msgspec.msgpack.encode(frame["messages"]), buffers


def test_quick_messages_reach_a_client_as_viser_sends_them(server: viser.ViserServer) -> None:
    """Through a real server and client: a frame of the quick messages and a frame of viser's
    own with the same content arrive as the same bytes (messages and binary buffers)."""
    before = set(server.get_clients())
    client = FrameClient(f"ws://127.0.0.1:{server.get_port()}/")
    try:
        deadline = time.monotonic() + 30.0
        while not set(server.get_clients()) - before and time.monotonic() < deadline:
            time.sleep(0.05)
        (cid,) = set(server.get_clients()) - before
        handle = server.get_clients()[cid]
        connection = handle._websock_connection
        owner = handle.scene._owner_id  # type: ignore[attr-defined]
        received: list[tuple[bytes, list[bytes]]] = []
        for side in (1, 0):  # viser's own first, then the quick ones
            time.sleep(0.3)  # the connection's first frames have arrived
            count = len(client.frames)
            with handle.atomic():
                for pair in message_pairs(owner):
                    connection.queue_message(pair[side])
            deadline = time.monotonic() + 10.0
            while len(client.frames) == count and time.monotonic() < deadline:
                time.sleep(0.02)
            assert len(client.frames) == count + 1, "one frame, one window"
            received.append(frame_parts(client.frames[-1]))
        assert received[0] == received[1]
        assert received[1] == encode([m for m, _ in message_pairs(owner)])
    finally:
        client.close()


def test_text_helpers_send_as_viser_setters(client: viser.ClientHandle) -> None:
    """set_text and set_markdown change the handle as viser's setters do and queue the same
    update; an unchanged text sends nothing."""
    record = Recorder(client._websock_connection.get_message_buffer())
    mine = client.scene.add_label("/send/label_mine", "a")
    theirs = client.scene.add_label("/send/label_theirs", "a")
    md_mine = client.gui.add_markdown("x")
    md_theirs = client.gui.add_markdown("x")
    record.take()
    assert set_text(mine, "text", "λ 1.0 N")
    theirs.text = "λ 1.0 N"
    assert set_markdown(md_mine, "**t = 0.1 s** [runs](/api/runs)")
    md_theirs.content = "**t = 0.1 s** [runs](/api/runs)"
    sent = record.take()
    assert [kind(m) for m in sent] == ["SceneNodeUpdateMessage"] * 2 + ["GuiUpdateMessage"] * 2
    assert wire(sent[0]) == wire(sent[1]) and wire(sent[2]) == wire(sent[3])
    assert sent[0].owner == sent[1].owner != ""
    assert mine.text == theirs.text and md_mine.content == md_theirs.content
    assert not set_text(mine, "text", "λ 1.0 N")
    assert not set_markdown(md_mine, "**t = 0.1 s** [runs](/api/runs)")
    assert not set_text(md_mine, "content", "**t = 0.1 s** [runs](/api/runs)")
    assert record.take() == []
    assert set_text(md_mine, "content", "t = 0.2 s")  # a handle's own property: its setter
    assert md_mine.content == "t = 0.2 s" and len(record.take()) == 1
    mine.remove()
    with pytest.raises(RuntimeError):
        set_text(mine, "text", "b")


def test_event_texts_made_when_the_events_change(client: viser.ClientHandle) -> None:
    """The panel's list of recent events and the plots' marks follow the snapshot's events;
    a frame with the same events sends neither again."""
    live = LiveRun("exp1")
    live.advance(300)
    snap = make_snapshot(live, seq=1, status="paused", speed=1.0, rate=None)
    scene = LabScene(client)
    panel = LabPanel(client, Inbox(), scene)
    record = Recorder(client._websock_connection.get_message_buffer())
    panel.show(snap)
    assert panel.events_md.content == events_markdown(snap.recent_events)
    record.take()
    panel.show(snap)
    assert record.take() == []
    gain = Event(snap.t, "gains", {"Kf": 2.0})
    window = dataclasses.replace(snap.window, events=(*snap.window.events, gain))
    later = dataclasses.replace(
        snap, seq=2, recent_events=(*snap.recent_events, gain), window=window
    )
    panel.show(later)
    assert panel.events_md.content == events_markdown(later.recent_events)
    assert "Kf=2" in panel.events_md.content
    plots = panel.plots
    assert plots._marks[1] == marks_of(window.events)
    assert all(md.content == marks_md(window.events) for md in plots.events_md)


def test_sliding_charts_hidden_while_off(client: viser.ClientHandle) -> None:
    """The sliding-mode charts (off by default) stay hidden and unsent whatever the window;
    turned on, a recorded window shows them."""
    live = LiveRun("sec5")
    live.advance(300)
    snap = make_snapshot(live, seq=1, status="paused", speed=1.0, rate=None)
    assert snap.sliding is not None
    panel = LabPanel(client, Inbox(), LabScene(client))
    sliding = panel.sliding
    record = Recorder(client._websock_connection.get_message_buffer())
    sliding.show(snap.sliding)
    assert not any(p.visible for p in sliding.plots)
    assert record.take() == []
    sliding.enabled.value = True
    sliding.show(snap.sliding)
    assert all(p.visible for p in sliding.plots)
    sliding.enabled.value = False
    sliding.show(snap.sliding)
    assert not any(p.visible for p in sliding.plots)
