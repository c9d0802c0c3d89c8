"""Who is asking, from where, and how: the checks in front of every route (an ASGI middleware).

In order, for every HTTP request and websocket handshake:

* **Host allow-list** (DNS rebinding): the `Host` header must name this server: a loopback name
  (localhost, 127.0.0.1, ::1), an address literal when the server listens on a wildcard
  (`--host 0.0.0.0`: an address cannot be re-bound, a name can), the `--host` given, or the host
  of `--public-url`. Anything else is 421 (websocket: closed 1008).
* **Same-origin writes**: POST, PUT, PATCH and DELETE with an `Origin` (or a
  `Sec-Fetch-Site: cross-site`) that is not this server's are 403; a websocket handshake from a
  foreign Origin is closed (1008). A request without Origin is not from a page of another site
  (browsers send it on every cross-origin write), so scripts and curl pass.
* **Content types**: a write with a body must say what it is: JSON for POST /api/runs and
  PATCH, a zip (application/zip) for POST /api/imports; otherwise 415. A page on another site
  can only send text/plain, form or multipart bodies without a CORS preflight, and this server
  answers no preflight.
* **Identity**: every client gets a random id in a signed cookie (`forcelab_id`, HMAC-SHA256
  with the server's secret, HttpOnly, SameSite=Strict) on its first response; a cookie whose
  signature does not verify is replaced. The id is in `scope["state"]["identity"]`; the relay
  hands it to the lab session of the websocket.
* **Teacher**: the header `X-Teacher-Token` equal to the teacher token (compared in constant time)
  sets `scope["state"]["teacher"]`; wrong guesses are throttled per address (429 beyond
  TOKEN_GUESS_BURST, then TOKEN_GUESS_RATE per second).
* **Body read timeout**: a request body that stalls for BODY_TIMEOUT seconds between two chunks
  is answered 408 and the connection closed.
* **Security headers** on every answer: Content-Security-Policy (no framing, no outside
  origins), X-Frame-Options DENY, X-Content-Type-Options nosniff, Referrer-Policy.
"""

from __future__ import annotations

import asyncio
import fcntl
import hashlib
import hmac
import ipaddress
import json
import math
import os
import re
import secrets
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from app.web.limits import ASGIApp, Message, Receive, Scope, Send, TokenBucket

COOKIE = "forcelab_id"
TEACHER_HEADER = "x-teacher-token"
#: Seconds a request body may stall between two chunks.
BODY_TIMEOUT = 15.0
#: Wrong teacher tokens one address may try: a burst, then this many per second.
TOKEN_GUESS_BURST = 5.0
TOKEN_GUESS_RATE = 0.2
COOKIE_MAX_AGE = 365 * 24 * 3600
SECRET_NAME = "secret.key"
LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
#: Content types each write takes (path prefix, method) -> media types; others are 415.
JSON_TYPES = ("application/json",)
_RUN_PATH = re.compile(r"^/api/runs/[^/]+$")
ZIP_TYPES = ("application/zip", "application/x-zip-compressed")

#: The lab's page is viser's client build: inline scripts, blob workers, WebAssembly, its
#: websocket to this origin. Nothing may frame it or load from another origin.
CSP_LAB = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval' blob:; "
    "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
    "connect-src 'self' ws: wss: blob: data:; worker-src 'self' blob:; media-src 'self' blob:; "
    "frame-ancestors 'none'; base-uri 'none'; form-action 'self'; object-src 'none'"
)
#: Every other page (landing, replay.html, /docs): its own inline code only.
CSP_PAGE = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; "
    "style-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; img-src 'self' data: "
    "https://fastapi.tiangolo.com; connect-src 'self'; frame-ancestors 'none'; "
    "base-uri 'none'; form-action 'self'; object-src 'none'"
)
#: A figure, trace or API answer: nothing in it runs (an SVG opened directly included).
CSP_DATA = "default-src 'none'; style-src 'unsafe-inline'; frame-ancestors 'none'; sandbox"


def _key_in(path: Path) -> bytes | None:
    """The key in `path`, or None if there is none or it is too short to be one (damaged)."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    return raw if len(raw) >= 32 else None


def load_secret(data_dir: Path) -> bytes:
    """The server's signing key: DATA_DIR/secret.key (made once, mode 0600), so identities
    survive a restart.

    Processes starting at once on one data directory must end with one key (a second key
    written over the first would void the cookies signed with it): the maker holds a lock
    (flock) on the data directory, and looks again once it has it, so the first one makes the
    key and the others read it. The key appears whole (a temporary file, then os.replace).
    """
    path = Path(data_dir) / SECRET_NAME
    raw = _key_in(path)
    if raw is not None:
        return raw
    path.parent.mkdir(parents=True, exist_ok=True)
    folder = os.open(path.parent, os.O_RDONLY)
    try:
        fcntl.flock(folder, fcntl.LOCK_EX)  # released when closed, or when this process ends
        raw = _key_in(path)  # made by another process while this one waited?
        if raw is None:
            raw = secrets.token_bytes(32)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{SECRET_NAME}.", suffix=".tmp")
            try:  # (mkstemp: mode 0600)
                with os.fdopen(fd, "wb") as fh:
                    fh.write(raw)
                    fh.flush()
                    os.fsync(fh.fileno())
                os.replace(tmp, path)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
    finally:
        os.close(folder)
    return raw


def sign(secret: bytes, identity: str) -> str:
    mac = hmac.new(secret, identity.encode(), hashlib.sha256).hexdigest()[:32]
    return f"{identity}.{mac}"


def verify(secret: bytes, cookie: str) -> str | None:
    """The identity of a signed cookie value, or None if it is not one of this server's."""
    identity, _, mac = cookie.partition(".")
    if not (len(identity) == 16 and all(c in "0123456789abcdef" for c in identity)):
        return None
    return identity if hmac.compare_digest(sign(secret, identity), cookie) else None


def new_identity() -> str:
    return secrets.token_hex(8)


def _headers(scope: Scope) -> dict[str, str]:
    out: dict[str, str] = {}
    for name, value in scope.get("headers", ()):
        out.setdefault(name.decode("latin-1").lower(), value.decode("latin-1"))
    return out


def cookies_of(header: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for part in header.split(";"):
        key, sep, value = part.strip().partition("=")
        if sep:
            out.setdefault(key, value)
    return out


def split_host(host: str) -> str:
    """'name:port' -> 'name', '[::1]:80' -> '::1' (lower case)."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1:].split("]", 1)[0]
    if host.count(":") == 1:
        return host.split(":", 1)[0]
    return host


def _is_address(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class GuardSettings:
    """What the guard lets in. `hosts`: names beyond the loopback ones; `any_address`: every
    address literal (the server listens on a wildcard)."""

    secret: bytes
    hosts: frozenset[str] = frozenset()
    any_address: bool = False
    teacher_token: str | None = None
    body_timeout: float = BODY_TIMEOUT
    origins: frozenset[str] = field(default_factory=frozenset)

    @staticmethod
    def for_server(
        secret: bytes,
        host: str = "127.0.0.1",
        public_url: str | None = None,
        teacher_token: str | None = None,
        extra_hosts: Iterable[str] = (),
        body_timeout: float = BODY_TIMEOUT,
    ) -> GuardSettings:
        names = {split_host(h) for h in extra_hosts}
        wildcard = host in ("0.0.0.0", "::", "")
        if not wildcard:
            names.add(split_host(host) if not _is_address(host) else host.lower())
        origins: set[str] = set()
        if public_url:
            parts = urlsplit(public_url)
            if not parts.hostname:
                raise ValueError(f"--public-url {public_url!r} names no host")
            names.add(parts.hostname.lower())
            origins.add(f"{parts.scheme}://{parts.netloc}".lower())
        return GuardSettings(
            secret=secret,
            hosts=frozenset(names),
            any_address=wildcard,
            teacher_token=teacher_token or None,
            body_timeout=body_timeout,
            origins=frozenset(origins),
        )

    def host_allowed(self, host_header: str) -> bool:
        name = split_host(host_header)
        if not name:
            return False
        if name in LOOPBACK_NAMES or name in self.hosts:
            return True
        if _is_address(name):
            return self.any_address or ipaddress.ip_address(name).is_loopback
        return False

    def origin_allowed(self, origin: str, host_header: str) -> bool:
        """Origin is this server: its host:port is the Host asked for (itself allowed), or a
        --public-url origin."""
        if origin.lower() in self.origins:
            return True
        parts = urlsplit(origin)
        if parts.scheme not in ("http", "https") or not parts.netloc:
            return False
        return parts.netloc.lower() == host_header.strip().lower() and self.host_allowed(
            host_header
        )

    def is_teacher(self, token: str) -> bool:
        if not self.teacher_token or not token:
            return False
        return hmac.compare_digest(token.encode(), self.teacher_token.encode())


def expected_types(method: str, path: str) -> tuple[str, ...] | None:
    """The content types a write takes, or None (no body is read)."""
    if path == "/api/imports" and method == "POST":
        return ZIP_TYPES
    if (method == "POST" and path in ("/api/runs", "/api/class/compare")) or (
        method == "PATCH" and _RUN_PATH.match(path)
    ):
        return JSON_TYPES
    return None  # a route without a body (or none at all: 404 / 405 as the router says)


async def _answer(
    send: Send, status: int, detail: str, headers: list[tuple[bytes, bytes]] | None = None
) -> None:
    body = json.dumps({"detail": detail}).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += security_headers("/api/")
    raw += headers or []
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


def security_headers(path: str, content_type: str = "") -> list[tuple[bytes, bytes]]:
    if path == "/lab" or path.startswith("/lab/"):
        csp = CSP_LAB
    elif content_type.startswith("text/html"):
        csp = CSP_PAGE
    else:
        csp = CSP_DATA
    return [
        (b"content-security-policy", csp.encode()),
        (b"x-frame-options", b"DENY"),
        (b"x-content-type-options", b"nosniff"),
        (b"referrer-policy", b"same-origin"),
        (b"cross-origin-opener-policy", b"same-origin"),
    ]


class GuardMiddleware:
    """The checks of this module around an ASGI app."""

    def __init__(self, app: ASGIApp, settings: GuardSettings) -> None:
        self.app = app
        self.settings = settings
        self.guesses = TokenBucket(TOKEN_GUESS_RATE, TOKEN_GUESS_BURST)

    def identity_of(self, headers: dict[str, str]) -> str | None:
        value = cookies_of(headers.get("cookie", "")).get(COOKIE)
        return verify(self.settings.secret, value) if value else None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        s = self.settings
        headers = _headers(scope)
        host = headers.get("host", "")
        origin = headers.get("origin", "")
        if not s.host_allowed(host):
            if kind == "websocket":
                await send({"type": "websocket.close", "code": 1008, "reason": "unknown host"})
                return
            await _answer(send, 421, f"this server does not answer for host {host[:100]!r}")
            return
        if kind == "websocket":
            if origin and not s.origin_allowed(origin, host):
                await send({"type": "websocket.close", "code": 1008, "reason": "foreign origin"})
                return
        method = scope.get("method", "GET")
        path = scope.get("path", "")
        if kind == "http" and method in UNSAFE_METHODS:
            cross = headers.get("sec-fetch-site", "") == "cross-site"
            if cross or (origin and not s.origin_allowed(origin, host)):
                where = origin[:100] or "cross-site"
                await _answer(send, 403, f"a write from another site ({where}) is refused")
                return
            wanted = expected_types(method, path)
            if wanted is not None:
                given = headers.get("content-type", "").split(";", 1)[0].strip().lower()
                if given not in wanted:
                    await _answer(
                        send,
                        415,
                        f"{method} {path} takes {' or '.join(wanted)}, not {given or 'no type'!r}",
                    )
                    return
        state = scope.setdefault("state", {})
        identity = self.identity_of(headers)
        fresh = identity is None
        if identity is None:
            identity = new_identity()
        state["identity"] = identity
        token = headers.get(TEACHER_HEADER, "")
        teacher = s.is_teacher(token)
        if token and not teacher:
            client = scope.get("client")
            key = str(client[0]) if client else "unknown"
            wait = self.guesses.take(key)
            if wait > 0.0 and kind == "websocket":
                await send({"type": "websocket.close", "code": 1008, "reason": "too many tokens"})
                return
            if wait > 0.0:
                await _answer(
                    send,
                    429,
                    "too many wrong teacher tokens from this address; "
                    f"try again in {math.ceil(wait)} s",
                    [(b"retry-after", str(max(1, math.ceil(wait))).encode())],
                )
                return
            if kind == "http":
                await _answer(send, 403, "that is not the teacher token")
                return
        state["teacher"] = teacher
        if kind == "websocket":
            await self.app(scope, receive, send)
            return
        cookie = (
            f"{COOKIE}={sign(s.secret, identity)}; Path=/; Max-Age={COOKIE_MAX_AGE}; "
            "HttpOnly; SameSite=Strict"
        ).encode()
        started = False

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                raw = list(message.get("headers", []))
                ctype = next((v.decode() for k, v in raw if k.lower() == b"content-type"), "")
                names = {k.lower() for k, _ in raw}
                raw += [h for h in security_headers(path, ctype) if h[0] not in names]
                if fresh:
                    raw.append((b"set-cookie", cookie))
                message = {**message, "headers": raw}
            await send(message)

        body_done = method not in UNSAFE_METHODS and not headers.get("content-length")
        timed_out = False

        async def timed_receive() -> Message:
            nonlocal body_done, timed_out
            if body_done:
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), s.body_timeout)
            except TimeoutError:
                timed_out = True
                body_done = True
                if not started:
                    await _answer(
                        send,
                        408,
                        f"the request body stalled for {s.body_timeout:g} s",
                        [(b"connection", b"close")],
                    )
                return {"type": "http.disconnect"}
            if message["type"] != "http.request" or not message.get("more_body", False):
                body_done = True
            return message

        async def after_timeout_send(message: Message) -> None:
            if not timed_out:
                await guarded_send(message)

        try:
            await self.app(scope, timed_receive, after_timeout_send)
        except Exception:
            if not timed_out:
                raise


def identity_of_scope(scope: Any) -> str:
    """The identity the guard gave this request ('' outside the guard, e.g. a unit test)."""
    state = scope.get("state") if isinstance(scope, dict) else None
    return str((state or {}).get("identity", ""))


__all__ = [
    "COOKIE",
    "TEACHER_HEADER",
    "GuardMiddleware",
    "GuardSettings",
    "load_secret",
    "sign",
    "verify",
]
