"""app.ui.broadcast: a broadcast window is encoded once for all the connections that send it,
and what they receive is what viser's own producer sends (checked against viser's output on
real connections of one server: one connected with viser's producer, the others with ours)."""

from __future__ import annotations

import contextlib
import io
import threading
import time
from collections.abc import Iterator
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
import zstandard
from viser import _messages
from websockets.sync.client import connect

from app.ui import broadcast
from tests.waiting import wait_for

SUBPROTOCOL = f"viser-v{viser.__version__}"


class FrameReader:
    """A websocket client of a viser server that keeps every frame it receives, raw."""

    def __init__(self, port: int) -> None:
        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None)
        self.frames: list[bytes] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        camera = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -1.0, 1.0), fov=1.0, near=0.01,
            far=100.0, image_height=600, image_width=800, look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 0.0, 1.0),
        )  # fmt: skip
        self.ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))

    def _read(self) -> None:
        with contextlib.suppress(Exception):
            while True:
                data = self.ws.recv()
                if isinstance(data, bytes):
                    self.frames.append(data)

    def close(self) -> None:
        self.ws.close()


def decode(frame: bytes) -> tuple[list[Any], list[bytes]]:
    """(the messages and their buffers' lengths, the binary buffers) of one wire frame: all
    but the frame's timestamp (and the padding before the buffers, which follows the size of
    the compressed part)."""
    size = int.from_bytes(frame[:8], "little")
    csize = int.from_bytes(frame[8:16], "little")
    inner = msgspec.msgpack.decode(
        zstandard.ZstdDecompressor().decompress(frame[16 : 16 + csize], max_output_size=size)
    )
    buffers, at = [], 16 + csize
    for n in inner["binaryBufferLengths"]:
        at += (8 - at % 8) % 8
        buffers.append(frame[at : at + n])
        at += n
    assert at == len(frame)
    return [inner["messages"], inner["binaryBufferLengths"]], buffers


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    with contextlib.redirect_stdout(io.StringIO()):
        s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        yield s
    finally:
        broadcast.uninstall()
        s.stop()


def _frame(server: viser.ViserServer, handle: Any, x: float) -> None:
    """One frame of the broadcast scene: a pose and an array, in one atomic block."""
    with server.atomic():
        handle.position = (x, 0.5, 0.25)
        handle.points = np.full((1, 2, 3), x, dtype=np.float32)


def test_a_broadcast_window_is_encoded_once_and_sent_as_viser_sends_it(
    server: viser.ViserServer,
) -> None:
    arrow = server.scene.add_arrows("/force/measured", np.zeros((1, 2, 3)), (200, 40, 40))
    broadcast.uninstall()
    reference = FrameReader(server.get_port())  # viser's own producer
    wait_for(lambda: len(server.get_clients()) == 1)
    broadcast.install()
    readers = [FrameReader(server.get_port()) for _ in range(3)]  # the cached producer
    wait_for(lambda: len(server.get_clients()) == 4)
    time.sleep(0.3)  # every connection has sent its backlog
    counted = [len(r.frames) for r in (reference, *readers)]
    encoded, reused = broadcast.COUNTS.broadcast, broadcast.COUNTS.reused

    everyone = list(zip((reference, *readers), counted, strict=True))
    for i in range(5):
        _frame(server, arrow, 0.1 * (i + 1))
        # every connection takes the frame before the next one (one window a frame)
        wait_for(lambda i=i: all(len(r.frames) >= n + i + 1 for r, n in everyone))
    time.sleep(0.2)
    new = [r.frames[n:] for r, n in everyone]
    assert [len(f) for f in new] == [5] * 4

    # the three cached connections received the same bytes, encoded once a frame
    assert new[1] == new[2] == new[3]
    assert broadcast.COUNTS.broadcast - encoded == 5
    assert broadcast.COUNTS.reused - reused == 10
    # and what viser's own producer sent for the same windows, but for the frame's timestamp
    for mine, theirs in zip(new[1], new[0], strict=True):
        assert decode(mine) == decode(theirs)
    messages, binary = decode(new[1][-1])
    kinds = [m["type"] for m in messages[0]]
    assert kinds == ["SetPositionMessage", "SceneNodeUpdateMessage"], kinds
    assert messages[0][0]["position"] == [0.5, 0.5, 0.25]
    assert np.frombuffer(binary[-1], dtype=np.float32).tolist() == pytest.approx([0.5] * 6)
    for r in (reference, *readers):
        r.close()


def test_client_buffers_are_encoded_per_connection(server: viser.ViserServer) -> None:
    broadcast.install()
    readers = [FrameReader(server.get_port()) for _ in range(2)]
    wait_for(lambda: len(server.get_clients()) == 2)
    time.sleep(0.3)
    clients = list(server.get_clients().values())
    counted = [len(r.frames) for r in readers]
    reused = broadcast.COUNTS.reused
    for c in clients:  # the same content, each on its own connection's buffer
        c.scene.add_frame("/mine", position=(1.0, 2.0, 3.0))
    wait_for(lambda: all(len(r.frames) > n for r, n in zip(readers, counted, strict=True)))
    assert broadcast.COUNTS.reused == reused  # nothing reused from a per-client buffer
    for r in readers:
        r.close()


def test_install_is_what_viser_calls() -> None:
    """viser's websocket handler calls its module's `_message_producer` (a viser upgrade that
    binds it otherwise makes this fail: then the cache is not in use)."""
    from viser.infra import _infra

    try:
        broadcast.install()
        assert _infra._message_producer is broadcast.cached_message_producer
        assert broadcast.installed()
        code = _infra.WebsockServer._background_worker.__code__
        names = {c.co_names for c in code.co_consts if hasattr(c, "co_names")}
        assert any("_message_producer" in n for n in names)
    finally:
        broadcast.uninstall()
    assert _infra._message_producer is broadcast.VISER_PRODUCER


def test_messages_serialized_once_make_the_same_frames_in_any_window() -> None:
    """A message kept serialized (message_dict) goes into windows of other messages, its
    binary buffers after theirs: the frame is the one viser's serialization makes."""
    a = _messages.SceneNodeUpdateMessage("/a", {"points": np.arange(6, dtype=np.float32)})
    b = _messages.SceneNodeUpdateMessage("/b", {"points": np.full(6, 7.0, dtype=np.float32)})
    p = _messages.SetPositionMessage("/c", (1.0, 2.0, 3.0))
    for m in (a, b, p):
        m.owner = ""  # type: ignore[attr-defined]
    for window in ([a, p], [b, a, p], [p, b], [a, b]):  # a and b at other offsets each time
        kept = decode(broadcast.encode_window(window, keep=True))
        plain = decode(broadcast.encode_window(window))
        assert kept == plain
    assert "_forcelab_wire" in a.__dict__ and "_forcelab_wire" in p.__dict__
    messages, binary = decode(broadcast.encode_window([b, a], keep=True))
    assert [m["updates"]["points"]["__binary_index"] for m in messages[0]] == [0, 1]
    assert np.frombuffer(binary[1], dtype=np.float32).tolist() == list(range(6))
