"""Send only what changed, cheaply: the per-frame property sets of the scene and the plots.

Every frame sets about twenty poses, a few arrays and up to seven charts' data. viser's own
setters check for a change too, but at a cost that added up to about half of a frame's CPU
(docs/performance.md, "A display frame's cost"): a pose setter runs np.allclose on two small
arrays, an array property compares typing hints (`hint == npt.NDArray[...]`) and copies the
value three times, a chart's data is cast (one copy per series) before it is queued.

These helpers make the same decision with plain floats or one np.array_equal, and queue the
same message viser's setter would (SetPositionMessage, SetOrientationMessage, the handle's
property update), keeping the handle's state as viser keeps it. They rely on viser 1.1's
handle internals (`_impl`, `_queue_update`, `_queue_scene_message`); tests/test_send.py checks
them against a real server's message buffer, so that a viser upgrade that moves them fails
there.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any, TypeVar, get_type_hints

import numpy as np
from viser import _messages

H = TypeVar("H")

#: np.allclose's default tolerances, as viser's pose setters use them.
RTOL = 1e-5
ATOL = 1e-8


def _moved(new: Sequence[float], current: Any) -> bool:
    """Not np.allclose(new, current): a NaN counts as moved, as there."""
    for a, b in zip(new, current.tolist(), strict=True):
        if not abs(a - b) <= ATOL + RTOL * abs(b):
            return True
    return False


def set_position(handle: Any, position: Sequence[float]) -> bool:
    """A scene node's position, sent if it moved (viser's test); True if sent."""
    impl = handle._impl
    p = (float(position[0]), float(position[1]), float(position[2]))
    if not _moved(p, impl.position):
        return False
    impl.position[:] = p
    impl.api._queue_scene_message(_messages.SetPositionMessage(impl.name, p))
    return True


def set_wxyz(handle: Any, wxyz: Sequence[float]) -> bool:
    """A scene node's orientation (a unit quaternion w, x, y, z), sent if it turned."""
    impl = handle._impl
    q = (float(wxyz[0]), float(wxyz[1]), float(wxyz[2]), float(wxyz[3]))
    if not _moved(q, impl.wxyz):
        return False
    impl.wxyz[:] = q
    impl.api._queue_scene_message(_messages.SetOrientationMessage(impl.name, q))
    return True


def set_array(handle: Any, name: str, value: Any) -> bool:
    """An array property (arrow or line points), sent if any element changed; True if sent.
    Stored at the property's dtype, as viser stores it."""
    impl = handle._impl
    current = getattr(impl.props, name)
    value = np.asarray(value, dtype=current.dtype)
    if value.shape == current.shape and np.array_equal(value, current):
        return False
    if impl.removed:
        raise RuntimeError(f"Cannot assign to {name!r} on a removed {type(handle).__name__}.")
    if value.shape == current.shape:
        current[:] = value
    else:
        setattr(impl.props, name, value.copy())
    handle._queue_update(name, value.copy())  # the wire's own copy, as viser queues it
    return True


def set_text(handle: Any, name: str, value: str) -> bool:
    """A text property (a label's text, a markdown's content), sent if it changed."""
    if getattr(handle, name) == value:
        return False
    setattr(handle, name, value)
    return True


def set_uplot_data(handle: Any, data: tuple[np.ndarray, ...]) -> None:
    """A chart's data (float64 series of one length), queued without viser's per-series cast
    and copy. The arrays must not be written to afterwards: the snapshot's are read-only and
    sim.study.style.with_marks makes new ones."""
    impl = handle._impl
    if impl.removed:
        raise RuntimeError("Cannot assign to 'data' on a removed GuiUplotHandle.")
    data = tuple(a if a.dtype == np.float64 else a.astype(np.float64) for a in data)
    impl.props.data = data
    handle._queue_update("data", data)


def translate_camera(camera: Any, position: Any, look_at: Any) -> bool:
    """Move a client's camera by a translation (look_at - position unchanged, the up direction
    too: the close-up that follows the tool). The same two messages as viser's setters
    (position, then look_at), without recomputing the camera's orientation, which a
    translation leaves as it is (viser's look_at setter rebuilds it from the three vectors, a
    millisecond a frame). False, and nothing sent, if a value is not finite."""
    state = camera._state
    p = (float(position[0]), float(position[1]), float(position[2]))
    at = (float(look_at[0]), float(look_at[1]), float(look_at[2]))
    if not all(math.isfinite(x) for x in (*p, *at)):
        return False
    state.position = np.array(p)
    state.look_at = np.array(at)
    state.update_timestamp = time.time()
    connection = state.client._websock_connection
    connection.queue_message(_messages.SetCameraPositionMessage(p))
    connection.queue_message(_messages.SetCameraLookAtMessage(at))
    return True


#: Type hints of viser's props classes, computed once per class (seed_hints).
_HINTS: dict[type, dict[str, Any]] = {}


def seed_hints(handle: H) -> H:
    """Give a new handle its props' type hints, computed once per class: viser computes them
    per handle (typing.get_type_hints, which compiles every annotation), 2 ms for each chart
    that a new y range re-creates."""
    props = type(handle._impl.props)  # type: ignore[attr-defined]
    if props not in _HINTS:
        _HINTS[props] = get_type_hints(props)
    vars(handle)["_prop_hints"] = _HINTS[props]
    return handle
