"""Bounds on what one client may ask of the server: request body size and request rate.

An ASGI middleware in front of everything (FastAPI, the lab's page, the relay):

* a request body over MAX_BODY_BYTES is answered 413 (by its Content-Length at once, or as
  soon as a streamed body passes the bound) and never reaches a route;
* more than RATE_PER_S HTTP requests per second from one client address, sustained beyond a
  burst of BURST, are answered 429 with Retry-After (a token bucket per address).

Websocket connections are not rate-limited here: each one is a lab session, and the lab bounds
those (app.lab.viser_lab.MAX_SESSIONS: "the lab is full"). Nothing here reads the file system.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

#: Largest request body [bytes]; a POST /api/runs is under 1 kB.
MAX_BODY_BYTES = 64 * 1024
#: Largest websocket message a browser may send to the lab [bytes] (uvicorn's ws_max_size; its
#: default is 16 MiB). The lab's client sends GUI updates and camera moves: the largest in
#: tests/browser/test_plant_browser.py was 223 bytes (app.web.relay logs each socket's largest);
#: a typed name or gain is at most a few hundred. A larger message closes that socket (1009).
MAX_WS_MESSAGE = 64 * 1024
#: Sustained HTTP requests per second per client address, and the burst allowed above it.
RATE_PER_S = 20.0
BURST = 60.0
#: Addresses tracked at most (oldest forgotten first): the table cannot grow without bound.
MAX_TRACKED = 10_000

#: For the OpenAPI spec: any route may answer these (FastAPI(responses=...)).
LIMIT_RESPONSES: dict[int | str, dict[str, Any]] = {
    413: {"description": f"the request body is over {MAX_BODY_BYTES} bytes"},
    429: {"description": "too many requests (or runs): try again after Retry-After seconds"},
}


class TokenBucket:
    """Per-key token buckets: `take(key)` is 0.0 if allowed, else the seconds to wait."""

    def __init__(
        self,
        rate: float = RATE_PER_S,
        burst: float = BURST,
        clock: Callable[[], float] = time.monotonic,
        max_keys: int = MAX_TRACKED,
    ) -> None:
        if not (rate > 0.0 and burst >= 1.0):
            raise ValueError(f"rate must be > 0 and burst >= 1, got {rate}, {burst}")
        self.rate, self.burst, self.clock, self.max_keys = rate, burst, clock, max_keys
        self._buckets: dict[str, tuple[float, float]] = {}  # key -> (tokens, time)
        self._lock = threading.Lock()

    def take(self, key: str) -> float:
        now = self.clock()
        with self._lock:
            tokens, then = self._buckets.pop(key, (self.burst, now))
            tokens = min(self.burst, tokens + (now - then) * self.rate)
            if tokens >= 1.0:
                wait, tokens = 0.0, tokens - 1.0
            else:
                wait = (1.0 - tokens) / self.rate
            self._buckets[key] = (tokens, now)  # re-inserted: dict order is recency
            while len(self._buckets) > self.max_keys:
                del self._buckets[next(iter(self._buckets))]
        return wait


async def _answer(send: Send, status: int, detail: str, headers: dict[str, str]) -> None:
    body = json.dumps({"detail": detail}).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.encode(), v.encode()) for k, v in headers.items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


class LimitsMiddleware:
    """The bounds above around an ASGI app."""

    def __init__(
        self,
        app: ASGIApp,
        max_body: int = MAX_BODY_BYTES,
        rate: float = RATE_PER_S,
        burst: float = BURST,
        large_bodies: dict[str, int] | None = None,
    ) -> None:
        self.app = app
        self.max_body = max_body
        #: Paths that take bigger bodies (a bundle upload), each with its own bound.
        self.large_bodies = dict(large_bodies or {})
        self.bucket = TokenBucket(rate, burst)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        client = scope.get("client")
        key = str(client[0]) if client else "unknown"
        wait = self.bucket.take(key)
        if wait > 0.0:
            await _answer(
                send,
                429,
                f"too many requests from {key}: at most {self.bucket.rate:g} per second "
                f"(bursts of {self.bucket.burst:g}); try again in {wait:.1f} s",
                {"retry-after": str(max(1, math.ceil(wait)))},
            )
            return
        max_body = self.large_bodies.get(scope.get("path", ""), self.max_body)
        length = _content_length(scope)
        if length is not None and length > max_body:
            await self._too_large(send, length, max_body)
            return
        seen = 0
        answered = False  # the 413 is sent: what the app sends after it is dropped

        async def limited_receive() -> Message:
            nonlocal seen, answered
            message = await receive()
            if message["type"] == "http.request" and not answered:
                seen += len(message.get("body", b""))
                if seen > max_body:
                    answered = True
                    await self._too_large(send, seen, max_body)
                    return {"type": "http.disconnect"}  # the app stops reading here
            return message

        async def guarded_send(message: Message) -> None:
            if not answered:
                await send(message)

        try:
            await self.app(scope, limited_receive, guarded_send)
        except Exception:
            if not answered:
                raise
            # the app's own error at the cut-off body (ClientDisconnect, ...): already answered

    async def _too_large(self, send: Send, length: int, max_body: int) -> None:
        await _answer(
            send,
            413,
            f"the request body is {length} bytes or more; at most {max_body} bytes",
            {"connection": "close"},
        )


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", ()):
        if name.lower() == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None


__all__ = ["BURST", "LIMIT_RESPONSES", "MAX_BODY_BYTES", "RATE_PER_S", "LimitsMiddleware"]
