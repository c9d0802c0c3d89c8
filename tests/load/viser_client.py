"""A browser-like lab client without a browser: viser's websocket protocol, spoken directly.

What a viser 1.1 client does, as read from viser/infra/_infra.py and viser/_viser.py:

* opens ws://HOST/lab with the subprotocol `viser-v<version>` (the server refuses others);
* sends a ViewerCameraMessage: the server registers a client (and the lab starts its session)
  only after the first camera message;
* receives frames: [8 bytes msgpack size][8 bytes zstd size][zstd(msgpack)][binary buffers],
  the msgpack holding {"messages": [{"type": ..., ...}, ...]};
* clicks a button by sending GuiUpdateMessage {"uuid": <the button's>, "updates": {"value":
  true}}; the button's uuid comes in the GuiButtonMessage that created it (props.label);
* chooses in a dropdown the same way, {"value": <the option>}, the dropdown's uuid coming in
  its GuiDropdownMessage (props.label, props.options).

Client messages are plain msgpack of the message's fields plus "type". Frames are decoded
only until what the test waits for is seen; afterwards they are only counted (a real browser
decodes them, but it is not the server's cost).
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import Any

import msgspec
import viser
import websockets
import zstandard
from websockets.typing import Subprotocol

SUBPROTOCOL = Subprotocol(f"viser-v{viser.__version__}")
CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (1.2, -1.2, 0.9),
    "fov": 0.9,
    "near": 0.01,
    "far": 100.0,
    "image_height": 720,
    "image_width": 1280,
    "look_at": (0.4, 0.0, 0.2),
    "up_direction": (0.0, 0.0, 1.0),
}


def decode_frame(raw: bytes) -> list[dict[str, Any]]:
    """The messages of one server frame."""
    size = int.from_bytes(raw[0:8], "little")
    csize = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + csize], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


@dataclass
class LabClient:
    """One websocket client of the lab; `frames` counts what the server pushed."""

    url: str  # ws://127.0.0.1:PORT/lab
    name: str = "client"
    frames: int = 0
    bytes_in: int = 0
    buttons: dict[str, str] = field(default_factory=dict)  # label -> uuid
    texts: dict[str, str] = field(default_factory=dict)  # text boxes: label -> uuid
    dropdowns: dict[str, str] = field(default_factory=dict)  # label -> uuid
    options: dict[str, tuple[str, ...]] = field(default_factory=dict)  # a dropdown's, by label
    markdown: list[str] = field(default_factory=list)
    notifications: list[str] = field(default_factory=list)  # "title: body" of each shown
    decode: bool = True
    decode_every: int = 1  # once playing, decode one frame in this many (the rest: counted)
    closed_reason: str = ""
    status: str = ""  # the panel's latest status line (markdown)
    restarts: int = 0
    first_frame_at: float | None = None
    #: Sent with the handshake, as a browser's (e.g. the identity cookie: {"Cookie": ...}).
    headers: dict[str, str] = field(default_factory=dict)
    _ws: Any = None
    _reader: asyncio.Task[None] | None = None

    async def connect(self, timeout: float = 60.0) -> None:
        self._ws = await websockets.connect(
            self.url,
            subprotocols=[SUBPROTOCOL],
            max_size=None,
            open_timeout=timeout,
            ping_interval=None,
            compression=None,
            additional_headers=self.headers or None,
        )
        await self.send(CAMERA)
        self._reader = asyncio.create_task(self._read())

    async def send(self, message: dict[str, Any]) -> None:
        await self._ws.send(msgspec.msgpack.encode(message))

    async def click(self, label: str) -> None:
        await self.send(
            {"type": "GuiUpdateMessage", "uuid": self.buttons[label], "updates": {"value": True}}
        )

    async def wait_for(self, predicate: Any, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        while not predicate(self):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.name}: waited {timeout} s ({self.closed_reason})")
            if self._reader is not None and self._reader.done():
                raise ConnectionError(f"{self.name}: closed ({self.closed_reason})")
            await asyncio.sleep(0.1)

    async def _read(self) -> None:
        try:
            async for raw in self._ws:
                if not isinstance(raw, bytes):
                    continue
                self.frames += 1
                self.bytes_in += len(raw)
                if self.first_frame_at is None:
                    self.first_frame_at = time.monotonic()
                if self.decode and self.frames % self.decode_every == 0:
                    self._look(decode_frame(raw))
        except websockets.ConnectionClosed as exc:
            self.closed_reason = f"{exc.code} {exc.reason}"

    def _look(self, messages: list[dict[str, Any]]) -> None:
        for msg in messages:
            kind = msg.get("type", "")
            props = msg.get("props") or {}
            if kind == "GuiButtonMessage":
                self.buttons[str(props.get("label"))] = str(msg["uuid"])
            elif kind == "GuiDropdownMessage":
                self.dropdowns[str(props.get("label"))] = str(msg["uuid"])
                self.options[str(props.get("label"))] = tuple(map(str, props.get("options", ())))
            elif kind == "GuiTextMessage":
                self.texts[str(props.get("label"))] = str(msg["uuid"])
            elif kind == "GuiMarkdownMessage":
                self._markdown(str(props.get("_markdown", "")))
            elif kind == "NotificationShowMessage":
                self.notifications.append(f"{props.get('title', '')}: {props.get('body', '')}")
                del self.notifications[:-20]
            elif kind == "GuiUpdateMessage" and "_markdown" in (msg.get("updates") or {}):
                self._markdown(str(msg["updates"]["_markdown"]))

    def _markdown(self, text: str) -> None:
        self.markdown.append(text)
        del self.markdown[:-50]  # the latest texts only
        if "real-time factor" in text:  # the panel's status line
            self.status = text

    @property
    def preset(self) -> str:
        """The preset the panel's status line names (it begins "**exp1** · ...")."""
        head = self.status.split(" · ", 1)[0]
        return head.strip("*") if head.startswith("**") else ""

    async def choose_preset(self, preset: str, attempts: int = 10, wait: float = 3.0) -> None:
        """Choose `preset` in the panel's Preset dropdown, as a browser does (a
        GuiUpdateMessage with the option), until the status line names it. A choice made
        before the panel is wired is lost (as a click is, `play`): chosen again."""
        await self.wait_for(lambda c: "Inject" in c.buttons and "Preset" in c.dropdowns)
        if preset not in self.options["Preset"]:
            raise ValueError(f"{preset!r} is not offered: {self.options['Preset']}")
        await self.wait_for(lambda c: bool(c.preset))  # the panel shows its session
        for _ in range(attempts):
            if self.preset == preset:
                return
            uuid = self.dropdowns["Preset"]
            await self.send(
                {"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": preset}}
            )
            try:
                await self.wait_for(lambda c: c.preset == preset, timeout=wait)
                return
            except TimeoutError:
                continue
        raise TimeoutError(
            f"{self.name}: {preset} not loaded after {attempts} tries: {self.status!r}"
        )

    @property
    def playing(self) -> bool:
        return "**playing**" in self.status

    @property
    def finished(self) -> bool:
        return "**finished**" in self.status

    async def play(self, attempts: int = 4, wait: float = 15.0) -> None:
        """Click Play until the panel says playing (the panel wires its buttons last, and a
        click before that is lost, as a person's would be: they click again)."""
        await self.wait_for(lambda c: "Inject" in c.buttons)  # the panel is built
        for _ in range(attempts):
            await self.click("Play")
            try:
                await self.wait_for(lambda c: c.playing, timeout=wait)
                return
            except TimeoutError:
                continue
        raise TimeoutError(f"{self.name}: not playing after {attempts} clicks: {self.status!r}")

    async def become_teacher(self, token: str, attempts: int = 4, wait: float = 15.0) -> None:
        """Type the token into the panel's "Teacher token" box and press "I am the teacher", as
        a lecturer does (lecture mode), until the panel says the controls are theirs."""
        await self.wait_for(
            lambda c: "I am the teacher" in c.buttons and "Teacher token" in c.texts
        )
        for _ in range(attempts):
            uuid = self.texts["Teacher token"]
            await self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": token}})
            await asyncio.sleep(0.3)  # the page's throttle: a person types, then clicks
            await self.click("I am the teacher")
            try:
                await self.wait_for(
                    lambda c: any("you are the teacher" in t for t in c.markdown), timeout=wait
                )
                return
            except TimeoutError:
                continue
        raise TimeoutError(f"{self.name}: the token was not taken after {attempts} tries")

    async def close(self) -> None:
        if self._ws is not None:
            await self._ws.close()
        if self._reader is not None:
            await asyncio.gather(self._reader, return_exceptions=True)
