"""Viser's browser client under /lab/ on the public port, its websocket relayed to viser.

Viser serves HTTP and websockets itself (the `websockets` library, its own thread) and cannot
be mounted in FastAPI. So viser listens on an internal loopback port and FastAPI

* serves the client's static build (viser/client/build, one self-contained index.html) under
  /lab/, gzipped when the browser accepts it, and
* relays the websocket: the client derives its URL from the page (http://h/lab/ ->
  ws://h/lab), so /lab is a websocket route that opens the same socket to viser, forwards the
  `viser-v<version>` subprotocol the client asks for and pumps bytes both ways until either
  side closes. A closed tab closes the viser connection, which ends the client's session.
"""

from __future__ import annotations

import asyncio
import gzip
import logging
import mimetypes
import secrets
from functools import cache
from pathlib import Path
from typing import Protocol

import viser
import websockets
from fastapi import APIRouter, HTTPException, Request, WebSocket
from fastapi.responses import RedirectResponse, Response
from starlette.websockets import WebSocketDisconnect, WebSocketState
from websockets.asyncio.client import connect
from websockets.typing import Subprotocol

log = logging.getLogger(__name__)

CLIENT_BUILD = Path(viser.__file__).resolve().parent / "client" / "build"
SUBPROTOCOL_PREFIX = "viser-v"
#: How long the relay waits for viser to accept a connection [s].
UPSTREAM_OPEN_TIMEOUT = 10.0


#: How long the relay waits for the lab to take a visitor (a lab process answering its pipe) [s].
ADMIT_TIMEOUT = 15.0


class Doorman(Protocol):
    """What the relay tells the lab of a connection before viser sees it (app.lab.viser_lab.Lab,
    or app.lab.pool.LabPool for lab processes): under the one-time `ticket` (the path of the
    upstream websocket) the client's identity (app.web.guard's signed cookie), its address, and
    whether it sent the teacher token. `admit` answers the port of the viser server that takes
    the connection. Both may block (a pool asks a process): the relay calls them in a thread."""

    def admit(self, ticket: str, identity: str, address: str, teacher: bool) -> int: ...

    def forget_ticket(self, ticket: str) -> None: ...


@cache
def _read(path: Path) -> tuple[bytes, bytes]:
    raw = path.read_bytes()
    return raw, gzip.compress(raw, compresslevel=6)


def _client_file(relpath: str) -> Path:
    segments = [s for s in relpath.replace("\\", "/").split("/") if s and s != "."]
    if any(s == ".." for s in segments):
        raise HTTPException(status_code=404, detail="not found")
    path = CLIENT_BUILD.joinpath(*segments) if segments else CLIENT_BUILD / "index.html"
    if not path.is_file():
        raise HTTPException(status_code=404, detail="not found")
    return path


def make_router(doorman: Doorman, prefix: str = "/lab") -> APIRouter:
    """Routes for the lab: GET {prefix}/..., websocket {prefix}.

    Viser learns nothing of the HTTP upgrade (no cookie, no address), so the relay opens the
    upstream socket at a one-time path `/?ticket=<random>` and tells `doorman` first who is
    behind that ticket (which also says which viser port takes it); the lab reads the path of
    the connection viser accepted.
    """
    router = APIRouter()

    @router.get(prefix, include_in_schema=False)
    def lab_redirect() -> RedirectResponse:
        return RedirectResponse(f"{prefix}/")

    @router.get(prefix + "/{relpath:path}", include_in_schema=False)
    def lab_file(relpath: str, request: Request) -> Response:
        path = _client_file(relpath)
        raw, zipped = _read(path)
        media = "text/html; charset=utf-8" if path.suffix == ".html" else None
        media = media or mimetypes.guess_type(path.name)[0] or "application/octet-stream"
        headers = {"Cache-Control": "no-cache"}
        if "gzip" in request.headers.get("accept-encoding", ""):
            headers["Content-Encoding"] = "gzip"
            return Response(zipped, media_type=media, headers=headers)
        return Response(raw, media_type=media, headers=headers)

    @router.websocket(prefix)
    async def lab_socket(ws: WebSocket) -> None:
        offered = list(ws.scope.get("subprotocols") or [])
        wanted = [p for p in offered if p.startswith(SUBPROTOCOL_PREFIX)]
        state = ws.scope.get("state") or {}
        ticket = secrets.token_urlsafe(16)
        client = ws.scope.get("client")
        try:
            port = await asyncio.wait_for(
                asyncio.to_thread(
                    doorman.admit,
                    ticket,
                    str(state.get("identity", "")),
                    str(client[0]) if client else "unknown",
                    bool(state.get("teacher", False)),
                ),
                ADMIT_TIMEOUT,
            )
        except Exception as exc:  # no lab process took it (starting again after a crash)
            log.warning("lab relay: the lab did not take the connection: %r", exc)
            await asyncio.to_thread(doorman.forget_ticket, ticket)
            await ws.close(code=1011, reason="the lab is not running")
            return
        try:
            up = await connect(
                f"ws://127.0.0.1:{port}/?ticket={ticket}",
                subprotocols=[Subprotocol(p) for p in wanted] or None,
                max_size=None,
                compression=None,
                open_timeout=UPSTREAM_OPEN_TIMEOUT,
                ping_interval=None,
            )
        except (OSError, TimeoutError, websockets.exceptions.WebSocketException) as exc:
            log.warning("lab relay: viser is not reachable: %s", exc)
            await asyncio.to_thread(doorman.forget_ticket, ticket)
            await ws.close(code=1011, reason="the lab is not running")
            return
        await ws.accept(subprotocol=up.subprotocol)

        largest = 0  # [bytes] the largest message of this client (app.web.limits.MAX_WS_MESSAGE)

        async def browser_to_viser() -> None:
            nonlocal largest
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    return
                data = msg.get("bytes")
                payload = data if data is not None else msg.get("text") or ""
                largest = max(largest, len(payload))
                await up.send(payload)

        async def viser_to_browser() -> None:
            async for data in up:
                if isinstance(data, bytes):
                    await ws.send_bytes(data)
                else:
                    await ws.send_text(data)

        tasks = [
            asyncio.create_task(browser_to_viser()),
            asyncio.create_task(viser_to_browser()),
        ]
        try:
            done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in pending:
                task.cancel()
            for task in done:
                error = task.exception()
                if error is not None and not isinstance(
                    error, WebSocketDisconnect | websockets.exceptions.ConnectionClosed
                ):
                    log.debug("lab relay ended: %r", error)
        finally:
            log.debug("lab relay closed: largest message from the browser %d bytes", largest)
            await asyncio.to_thread(doorman.forget_ticket, ticket)
            await up.close()
            if ws.client_state == WebSocketState.CONNECTED:
                try:
                    await ws.close()
                except RuntimeError:
                    pass

    return router
