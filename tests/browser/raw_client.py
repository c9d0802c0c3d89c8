"""A viser client without a browser: a websocket that says what a page says, for tests.

It speaks viser 1.1.1's protocol with viser's own message classes: a camera message (a client
is registered only after its first one), then GUI updates (a button click is an update of
`value`) by the uuid of a handle. What the server sends is read and dropped in a thread (a
page would draw it), so the server never waits on this client. For the unit tests of the lab
and for load measurements (many viewers cost little here; a Chromium page costs a core).
"""

from __future__ import annotations

import threading
from typing import Any

import msgspec
import zstandard
from viser import _messages
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "viser-v1.1.1"


class RawClient:
    def __init__(self, url: str, read_gui: bool = False) -> None:
        """`url`: ws://host:port of the viser server, or the lab's relayed websocket.

        read_gui: decode what arrives and keep the GUI elements by label (`uuid_of`), as a
        page knows its controls; off, frames are only counted (cheap: for many viewers).
        """
        self.ws: ClientConnection = connect(url, subprotocols=[SUBPROTOCOL], max_size=None)
        self.read_gui = read_gui
        self.gui: dict[str, str] = {}  # label -> uuid of the GUI elements seen
        self.all_gui: dict[str, list[str]] = {}  # label -> uuids of every element of that label
        self.contents: list[str] = []  # markdown contents sent to this client, in order
        #: every markdown text and every dropdown's options, as created or updated, in order
        self.texts: list[str] = []
        self.options: list[tuple[str, ...]] = []
        self.received_bytes = 0
        self.frames = 0
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()
        self.send(
            _messages.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0),
                position=(0.0, -1.0, 1.0),
                fov=1.0,
                near=0.01,
                far=100.0,
                image_height=900,
                image_width=1400,
                look_at=(0.0, 0.0, 0.4),
                up_direction=(0.0, 0.0, 1.0),
            )
        )

    def _drain(self) -> None:
        try:
            while not self._stop.is_set():
                data = self.ws.recv()
                self.received_bytes += len(data)
                self.frames += 1
                if self.read_gui and isinstance(data, bytes):
                    self._read(data)
        except Exception:  # closed
            return

    def _read(self, data: bytes) -> None:
        """viser's frame: sizes (2 x 8 bytes), zstd msgpack of {messages: ...}, binary."""
        size = int.from_bytes(data[:8], "little")
        compressed = int.from_bytes(data[8:16], "little")
        inner = zstandard.ZstdDecompressor().decompress(data[16 : 16 + compressed], size)
        for msg in msgspec.msgpack.decode(inner).get("messages", ()):
            props = msg.get("props") if isinstance(msg, dict) else None
            if isinstance(props, dict) and "label" in props and "uuid" in msg:
                self.gui.setdefault(str(props["label"]), str(msg["uuid"]))
                seen = self.all_gui.setdefault(str(props["label"]), [])
                if str(msg["uuid"]) not in seen:
                    seen.append(str(msg["uuid"]))
            updates = msg.get("updates") if isinstance(msg, dict) else None
            text = updates.get("_markdown") if isinstance(updates, dict) else None  # viser's key
            if isinstance(text, str):
                self.contents.append(text)
            for part in (props, updates):
                if isinstance(part, dict):
                    if isinstance(part.get("_markdown"), str):
                        self.texts.append(part["_markdown"])
                    if isinstance(part.get("options"), list | tuple):
                        self.options.append(tuple(str(o) for o in part["options"]))

    def uuid_of(self, label: str) -> str | None:
        return self.gui.get(label)

    def set_label(self, label: str, value: Any, which: int = -1) -> None:
        """Set the control labelled `label` to `value`, as this client's page would (`which`:
        of several elements with that label, e.g. a folder and a dropdown, the last by default)."""
        uuid = self.all_gui[label][which]
        self.send(_messages.GuiUpdateMessage(uuid=uuid, updates={"value": value}))

    def click_label(self, label: str) -> None:
        """Click the button labelled `label`, as this client's page would."""
        uuid = self.gui[label]
        self.send(_messages.GuiUpdateMessage(uuid=uuid, updates={"value": True}))

    def send(self, message: Any) -> None:
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def update(self, handle: Any, **updates: Any) -> None:
        """What the page sends when a control changes (a button click: value=True)."""
        self.send(_messages.GuiUpdateMessage(uuid=handle._impl.uuid, updates=updates))

    def click(self, handle: Any) -> None:
        self.update(handle, value=True)

    def close(self) -> None:
        self._stop.set()
        self.ws.close()
