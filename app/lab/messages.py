"""What the GUI may say to a live run: ordered events, one of which changes settings.

GUI callbacks run on viser's thread pool, concurrently with the loop. They never touch the
loop: they post one of the frozen messages below to the session's `Inbox`, and the worker takes
them up between two samples (so every change lands at a known sample instant and is logged in
the run's timeline). As in MuJoCo studio's messages:

* events, kept in order and never dropped: play, pause, step, reset, load a preset, save;
* `ChangeSettings`: a partial change of the run's settings in the flat vocabulary of
  sim.spec.SETTINGS (gains, T, surface, friction, sensors, ...): one message for every setting.
  A change supersedes the changes still queued whose names it all sets again (a slider's drag
  posts many; only the latest runs), at the place of its own post;
* the speed, a latest-wins value (the pace of the run, not one of its settings).

The worker validates a change against the run model (sim.spec.apply) and reports a refusal in
its snapshot; a refused change changes nothing.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from sim.spec import SURFACE_CHOICES as SURFACE_CHOICES  # the surface switch's choices
from sim.spec import check_names


@dataclass(frozen=True)
class Play:
    """Run in real time at the chosen speed (from t = 0 again if the run has finished)."""


@dataclass(frozen=True)
class Pause:
    """Stop advancing; the state is kept."""


@dataclass(frozen=True)
class Step:
    """Advance exactly `n` samples, then stay paused."""

    n: int = 1


@dataclass(frozen=True)
class Reset:
    """Start the run again at t = 0 with the current settings (gains, surface, friction)."""


@dataclass(frozen=True)
class LoadPreset:
    """Load a preset of the paper as it is (every change made so far is dropped)."""

    preset: str


@dataclass(frozen=True)
class ChangeSettings:
    """Change these settings (sim.spec.SETTINGS names -> values) from the next sample on; a
    setting that needs a new run (T, the controller, the gain set, ...) restarts at t = 0."""

    settings: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_names(self.settings)  # PresetError naming the unknown setting
        object.__setattr__(self, "settings", dict(self.settings))


@dataclass(frozen=True)
class SaveRun:
    """Store the run so far (trace, events, metrics) like an API run."""


@dataclass(frozen=True)
class Capture:
    """Hand a copy of the run as it stands between two samples to `reply` (called in the
    worker: app.lab.live.LiveState). Changes nothing: a lecture's viewer may post it to the
    shared run, to branch from it (app.lab.session.Session.branch)."""

    reply: Callable[[Any], None] = field(compare=False)


Event = Play | Pause | Step | Reset | LoadPreset | ChangeSettings | SaveRun | Capture


@dataclass(frozen=True)
class Pending:
    """What the worker takes from the inbox at once: the events in order and the speed."""

    events: tuple[Event, ...]
    speed: float | None
    speed_changed: bool

    def changes(self) -> dict[str, Any]:
        """Every setting the pending ChangeSettings set, the latest value of each."""
        out: dict[str, Any] = {}
        for e in self.events:
            if isinstance(e, ChangeSettings):
                out.update(e.settings)
        return out


class Inbox:
    """Events in a FIFO (never dropped but superseded changes) and a latest-wins speed.

    Posting wakes the worker. Loading a preset discards the changes posted before it: they
    belonged to the settings the preset replaces (changes posted after it are kept).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._events: deque[Event] = deque()
        self._speed: float | None = None
        self._speed_changed = False
        self._listener: Callable[[], None] | None = None

    def listen(self, listener: Callable[[], None]) -> None:
        """Call `listener` after each post (a worker driven by the display: app.lab.display)."""
        self._listener = listener

    def _woken(self) -> None:
        self._wake.set()
        listener = self._listener
        if listener is not None:
            listener()

    def pending(self) -> bool:
        """Something was posted since the last take()."""
        return self._wake.is_set()

    def post(self, event: Event) -> None:
        with self._lock:
            if isinstance(event, LoadPreset):
                self._events = deque(e for e in self._events if not isinstance(e, ChangeSettings))
            elif isinstance(event, ChangeSettings):
                names = set(event.settings)
                self._events = deque(
                    e
                    for e in self._events
                    if not (isinstance(e, ChangeSettings) and set(e.settings) <= names)
                )
            self._events.append(event)
        self._woken()

    def change(self, settings: Mapping[str, Any]) -> None:
        """Post a ChangeSettings (PresetError at once for a name sim.spec does not know)."""
        self.post(ChangeSettings(settings))

    def set_gain(self, name: str, value: object) -> None:
        """A gain by the paper's name (a number: all entries, or a tuple): a one-gain change."""
        self.change({name: value})

    def set_speed(self, speed: float | None) -> None:
        """Real-time factor to hold (0.1 .. 1), or None for as fast as possible."""
        with self._lock:
            self._speed = speed
            self._speed_changed = True
        self._woken()

    def take(self) -> Pending:
        with self._lock:
            pending = Pending(
                events=tuple(self._events),
                speed=self._speed,
                speed_changed=self._speed_changed,
            )
            self._events.clear()
            self._speed_changed = False
            self._wake.clear()
        return pending

    def wait(self, timeout: float) -> bool:
        """Block until something is posted (True) or `timeout` seconds pass (False)."""
        return self._wake.wait(timeout)

    def wake(self) -> None:
        self._woken()
