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

Encoding (viser's event-loop thread, once per message and client): viser's
`Message.as_serializable_dict` walks every field by its type hint
(viser/infra/_messages.py `_prepare_for_serialization`: a dozen isinstance and typing checks
a value, 3-70 us a message). The messages these helpers queue are viser's own classes with
that one method written out for their fields (`_SetPositionMessage`,
`_SetOrientationMessage`, `_SceneNodeUpdateMessage`, `_GuiUpdateMessage`,
`_SetCameraPositionMessage`, `_SetCameraLookAtMessage`): the same dict, key for key and in
viser's order, so the same msgpack bytes; numpy arrays go into the frame's binary buffers
with viser's placeholder dicts (`_binary`). Their values are already what viser's walk makes
of them (tuples of Python floats, str, C-contiguous arrays), which the helpers ensure. The
classes' names begin with "_": viser's `Message.get_subclasses` skips such names, so a
message from the client still decodes as viser's own class (viser dispatches incoming
messages by their exact type, `_infra.py` `_incoming_handlers`); their redundancy key, which
viser derives from the class's name for pose and camera messages, is written out as viser's
(`redundancy_key`), so that a helper's message and viser's own setter's for the same node
still replace each other in the buffer. tests/test_send.py checks each against viser's own
serialization (dict and msgpack bytes) and through a real client. (viser's warning about a
message queued on a closed connection names these classes, e.g. `_GuiUpdateMessage`.)
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any, TypeVar, get_type_hints

import numpy as np
from viser import _messages
from viser._gui_handles import _parse_markdown
from viser.infra._messages import _prepare_for_serialization

H = TypeVar("H")

#: np.allclose's default tolerances, as viser's pose setters use them.
RTOL = 1e-5
ATOL = 1e-8


# --- messages encoded for their own fields (viser's event loop) ------------------------------


def _binary(value: np.ndarray, binary_buffers: list[memoryview] | None) -> Any:
    """An array as viser's _prepare_for_serialization makes it: appended to the frame's binary
    buffers and replaced by its placeholder, or inline (a memoryview) without buffers."""
    data = value.data if value.flags.c_contiguous else value.copy().data
    if binary_buffers is None:
        return data
    binary_buffers.append(data)
    return {"__binary_index": len(binary_buffers) - 1, "dtype": value.dtype.str}


def _value(value: Any, binary_buffers: list[memoryview] | None) -> Any:
    """A property's value as viser's walk makes it (annotation Any): arrays extracted, a tuple
    element by element, Python str / bool / float / int as they are, anything else by viser."""
    kind = type(value)
    if kind is np.ndarray:
        return _binary(value, binary_buffers)
    if kind is tuple:
        return tuple(_value(v, binary_buffers) for v in value)
    if kind is str or kind is bool or kind is float or kind is int or value is None:
        return value
    return _prepare_for_serialization(value, Any, binary_buffers)


class _SetPositionMessage(_messages.SetPositionMessage):
    """viser's SetPositionMessage; `position` a tuple of three Python floats."""

    def as_serializable_dict(self, binary_buffers: list[memoryview] | None = None) -> Any:
        return {
            "name": self.name,
            "position": self.position,
            "owner": self.owner,
            "type": "SetPositionMessage",
        }

    def redundancy_key(self) -> str:
        return f"scene:{self.name}:update:SetPositionMessage"


class _SetOrientationMessage(_messages.SetOrientationMessage):
    """viser's SetOrientationMessage; `wxyz` a tuple of four Python floats."""

    def as_serializable_dict(self, binary_buffers: list[memoryview] | None = None) -> Any:
        return {
            "name": self.name,
            "wxyz": self.wxyz,
            "owner": self.owner,
            "type": "SetOrientationMessage",
        }

    def redundancy_key(self) -> str:
        return f"scene:{self.name}:update:SetOrientationMessage"


class _SceneNodeUpdateMessage(_messages.SceneNodeUpdateMessage):
    """viser's SceneNodeUpdateMessage (a scene node's property update)."""

    def as_serializable_dict(self, binary_buffers: list[memoryview] | None = None) -> Any:
        return {
            "name": self.name,
            "updates": {k: _value(v, binary_buffers) for k, v in self.updates.items()},
            "owner": self.owner,
            "type": "SceneNodeUpdateMessage",
        }

    def redundancy_key(self) -> str:
        return f"scene:{self.name}:update:{','.join(sorted(self.updates))}"


class _GuiUpdateMessage(_messages.GuiUpdateMessage):
    """viser's GuiUpdateMessage (a GUI element's property update)."""

    def as_serializable_dict(self, binary_buffers: list[memoryview] | None = None) -> Any:
        return {
            "uuid": self.uuid,
            "updates": {k: _value(v, binary_buffers) for k, v in self.updates.items()},
            "type": "GuiUpdateMessage",
        }

    def redundancy_key(self) -> str:
        return f"gui:{self.uuid}:update:{','.join(sorted(self.updates))}"


class _SetCameraPositionMessage(_messages.SetCameraPositionMessage):
    """viser's SetCameraPositionMessage; `position` a tuple of three Python floats."""

    def as_serializable_dict(self, binary_buffers: list[memoryview] | None = None) -> Any:
        return {
            "position": self.position,
            "initial": self.initial,
            "type": "SetCameraPositionMessage",
        }

    def redundancy_key(self) -> str:
        return "SetCameraPositionMessage"


class _SetCameraLookAtMessage(_messages.SetCameraLookAtMessage):
    """viser's SetCameraLookAtMessage; `look_at` a tuple of three Python floats."""

    def as_serializable_dict(self, binary_buffers: list[memoryview] | None = None) -> Any:
        return {"look_at": self.look_at, "initial": self.initial, "type": "SetCameraLookAtMessage"}

    def redundancy_key(self) -> str:
        return "SetCameraLookAtMessage"


def position_message(name: str, position: tuple[float, float, float]) -> Any:
    """viser's SetPositionMessage for node `name` (Python floats), quick to encode."""
    return _SetPositionMessage(name, position)


def orientation_message(name: str, wxyz: tuple[float, float, float, float]) -> Any:
    """viser's SetOrientationMessage for node `name` (Python floats), quick to encode."""
    return _SetOrientationMessage(name, wxyz)


def scene_update_message(name: str, prop: str, value: Any) -> Any:
    """viser's SceneNodeUpdateMessage of one property of node `name`, quick to encode."""
    return _SceneNodeUpdateMessage(name, {prop: value})


def gui_update_message(uuid: str, prop: str, value: Any) -> Any:
    """viser's GuiUpdateMessage of one property of GUI element `uuid`, quick to encode."""
    return _GuiUpdateMessage(uuid, {prop: value})


def _queue_prop(handle: Any, name: str, value: Any) -> None:
    """What the handle's _queue_update queues (viser/_scene_handles.py SceneNodeHandle,
    viser/_gui_handles.py _GuiHandle), as the quick classes above."""
    impl = handle._impl
    if hasattr(impl, "api"):  # a scene node: stamped with its scope's owner
        impl.api._queue_scene_message(scene_update_message(impl.name, name, value))
    else:
        impl.gui_api._websock_interface.queue_message(gui_update_message(impl.uuid, name, value))


# --- property sets -------------------------------------------------------------------------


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
    impl.api._queue_scene_message(position_message(impl.name, p))
    return True


def set_wxyz(handle: Any, wxyz: Sequence[float]) -> bool:
    """A scene node's orientation (a unit quaternion w, x, y, z), sent if it turned."""
    impl = handle._impl
    q = (float(wxyz[0]), float(wxyz[1]), float(wxyz[2]), float(wxyz[3]))
    if not _moved(q, impl.wxyz):
        return False
    impl.wxyz[:] = q
    impl.api._queue_scene_message(orientation_message(impl.name, q))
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
    _queue_prop(handle, name, value.copy())  # the wire's own copy, as viser queues it
    return True


def set_text(handle: Any, name: str, value: str) -> bool:
    """A text property (a label's text), sent if it changed: viser's setter for a str (its
    props_setattr, which compares the property's hint with four numpy array types first). A
    name that is not a props field (a markdown's `content`) goes through the handle's own
    setter, as before (set_markdown is the quick one for it)."""
    impl = handle._impl
    if not hasattr(impl.props, name):
        if getattr(handle, name) == value:
            return False
        setattr(handle, name, value)
        return True
    if getattr(impl.props, name) == value:
        return False
    if impl.removed:
        raise RuntimeError(f"Cannot assign to {name!r} on a removed {type(handle).__name__}.")
    setattr(impl.props, name, value)
    _queue_prop(handle, name, value)
    handle._on_prop_assigned(name)
    return True


def set_markdown(handle: Any, content: str) -> bool:
    """A markdown element's content, sent if it changed: what viser's `content` setter does
    (viser/_gui_handles.py GuiMarkdownHandle: its images' paths made data URLs, into the
    `_markdown` property)."""
    if handle._content == content:
        return False
    handle._content = content
    set_text(handle, "_markdown", _parse_markdown(content, handle._image_root))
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
    _queue_prop(handle, "data", data)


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
    connection.queue_message(_SetCameraPositionMessage(p))
    connection.queue_message(_SetCameraLookAtMessage(at))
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
