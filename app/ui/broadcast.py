"""One encoding of a broadcast window for every connection that sends it (lecture mode).

viser sends the server-level scene (`server.scene`: the lecture's shared run, drawn once by
app.lab.session.LecturePublisher) through one persistent broadcast buffer, but each
connection's producer (viser/infra/_infra.py `_message_producer`) serializes its own window of
it: `as_serializable_dict` per message, msgpack, zstd, 1.2-2 ms a frame per connection
(docs/performance.md), so 100 viewers encoded the same frame 100 times.

`cached_message_producer` is viser 1.1's `_message_producer` with one change: the bytes of a
window taken from a *persistent* (broadcast) buffer are kept, keyed by the identities of the
window's message objects, and a connection whose window holds the same message objects sends
those bytes. Every producer runs on viser's one event-loop thread, so the cache needs no lock.
One atomic block per frame (viser's `server.atomic()`) makes the caught-up connections' windows
the same; a connection that lags (two frames in one window), or a window without a message of
its own client (`excluded_self_client`), has other message objects, hence another key, and
is encoded for itself, but each broadcast message in it is serialized once (message_dict).
The only difference on the wire: a reused frame carries the `timestampSec` of its first
encoding (the page uses it to pace frames that come closer than 100 ms apart; the
connections' encodings of one window are milliseconds apart).
Per-client buffers are encoded as viser encodes them.

`install()` puts it in place of viser's (viser's websocket handler looks the producer up in
its module at each connection). tests/test_broadcast.py checks its frames against viser's
own producer's, so that a viser upgrade that changes the producer fails there.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from typing import Any

import msgspec
import zstandard
from viser.infra import _infra
from viser.infra._messages import is_binary_placeholder

#: Windows kept per broadcast buffer (the newest): the connections of one frame send it
#: within a few milliseconds; a few frames of slack for the ones that lag.
KEPT_WINDOWS = 8

#: viser's own producer, as imported (kept for tests and `uninstall`).
VISER_PRODUCER = _infra._message_producer


class EncodeCounter:
    """How many windows were encoded and how many were sent from the cache (for tests and
    docs/performance.md's figures)."""

    def __init__(self) -> None:
        self.encoded = 0  # windows encoded, of every buffer
        self.broadcast = 0  # ... of which of a broadcast buffer
        self.reused = 0  # broadcast windows sent from the cache


COUNTS = EncodeCounter()
_local = threading.local()  # a compressor per thread (viser's: one per producer)


def _compressor() -> zstandard.ZstdCompressor:
    z = getattr(_local, "zstd", None)
    if z is None:
        z = _local.zstd = zstandard.ZstdCompressor(level=1)
    return z


def _shifted(obj: Any, offset: int) -> Any:
    """A copy of a serialized message whose binary placeholders point `offset` further (the
    message's buffers follow others in the window); the original stays as it is."""
    if isinstance(obj, dict):
        if is_binary_placeholder(obj):
            return {**obj, "__binary_index": obj["__binary_index"] + offset}
        return {k: _shifted(v, offset) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(_shifted(v, offset) for v in obj)
    return obj


def message_dict(message: Any, binary_buffers: list[memoryview]) -> Any:
    """message.as_serializable_dict(binary_buffers), the message's own serialization kept on
    it (as viser keeps its redundancy key, `_cached_redundancy_key`): a broadcast message
    that is in the windows of several connections (one that lags takes two frames at once)
    is serialized once. Queued messages are not changed afterwards (viser's buffers coalesce
    by replacing a message, never by changing one)."""
    kept = message.__dict__.get("_forcelab_wire")
    if kept is None:
        own: list[memoryview] = []
        kept = (message.as_serializable_dict(own), own)
        message.__dict__["_forcelab_wire"] = kept
    out, own = kept
    offset = len(binary_buffers)
    binary_buffers.extend(own)
    return _shifted(out, offset) if own and offset else out


def encode_window(outgoing: Any, keep: bool = False) -> bytes:
    """viser 1.1's wire frame of a window (viser/infra/_infra.py `_message_producer`): zstd
    msgpack of the messages with their binary buffers appended, 8-byte aligned. `keep`: each
    message's serialization kept on it (message_dict; broadcast messages)."""
    binary_buffers: list[memoryview] = []
    if keep:
        serialized_messages = tuple(message_dict(m, binary_buffers) for m in outgoing)
    else:
        serialized_messages = tuple(m.as_serializable_dict(binary_buffers) for m in outgoing)
    inner = msgspec.msgpack.encode(
        {
            "messages": serialized_messages,
            "timestampSec": time.perf_counter(),
            "binaryBufferLengths": tuple(b.nbytes for b in binary_buffers),
        }
    )
    compressed = _compressor().compress(inner)
    parts: list[bytes | memoryview] = [
        len(inner).to_bytes(8, "little"),
        len(compressed).to_bytes(8, "little"),
        compressed,
    ]
    _infra._append_aligned_buffers(parts, binary_buffers, 16 + len(compressed))
    COUNTS.encoded += 1
    return b"".join(parts)


def _cache_of(buffer: Any) -> OrderedDict[tuple[int, ...], tuple[list[Any], bytes]]:
    cache = getattr(buffer, "_forcelab_encoded", None)
    if cache is None:
        cache = OrderedDict()
        buffer._forcelab_encoded = cache
    return cache


def window_bytes(buffer: Any, outgoing: Any) -> bytes:
    """The frame of `outgoing`: from the buffer's cache if the same message objects were
    encoded for another connection (broadcast buffers only), else encoded now."""
    if not getattr(buffer, "persistent_messages", False):
        return encode_window(outgoing)
    window = list(outgoing)
    key = tuple(map(id, window))
    cache = _cache_of(buffer)
    hit = cache.get(key)
    # the messages are kept with the bytes: an id is never reused while its message lives
    if hit is not None and all(a is b for a, b in zip(hit[0], window, strict=True)):
        COUNTS.reused += 1
        return hit[1]
    data = encode_window(window, keep=True)
    COUNTS.broadcast += 1
    cache[key] = (window, data)
    while len(cache) > KEPT_WINDOWS:
        cache.popitem(last=False)
    return data


async def cached_message_producer(
    websocket: Any,
    buffer: Any,
    client_id: int,
    backlog_done_message: Any = None,
) -> None:
    """viser 1.1's `_message_producer` (same windows, same wire format, same clean-up), each
    window's bytes from `window_bytes`."""
    window_generator = buffer.window_generator(client_id, backlog_done_message=backlog_done_message)
    try:
        while not buffer.done:
            try:
                outgoing = await window_generator.__anext__()
            except StopAsyncIteration:
                break
            await websocket.send(window_bytes(buffer, outgoing))
    finally:
        # as viser's: close the generator now (its GC cursor, its flush waiter)
        await window_generator.aclose()


def install() -> None:
    """Use cached_message_producer for the connections opened from now on (idempotent)."""
    _infra._message_producer = cached_message_producer


def uninstall() -> None:
    _infra._message_producer = VISER_PRODUCER


def installed() -> bool:
    return _infra._message_producer is cached_message_producer
