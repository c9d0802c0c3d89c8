"""One live run: a preset as changed so far, sim's one engine and the full recording of the run.

Only the session's worker thread calls a LiveRun (one owner of the simulation state). Every
change is applied between two samples and logged as an Event at the sample time where it takes
effect, so a saved live trace says exactly what the student did and when.

`advance(n)` is the one place that steps the loop: n samples per compiled call of the engine
(sim.engine.loop.Engine). Every change builds the new settings and hands them to
Engine.apply, which applies what changed from the next sample on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import NDArray

from sim.control.controller import CONTROLLER_NAMES, Gains
from sim.control.user import ControllerFailed, SampledController, is_user_name
from sim.engine.limits import DivergenceError
from sim.engine.loop import LIVE_FIELDS, Engine, EngineState, events_of
from sim.engine.runner import change_events, schedule_events
from sim.engine.trace import Event, Recorder, Trace
from sim.experiments import Preset, PresetError, get_preset, with_overrides
from sim.model.robot import A465
from sim.model.surfaces import Surface
from sim.model.trajectory import D_LAM, D_P
from sim.spec import (
    TIMELINE_MARKS,
    RunSettings,
    Scheduled,
    Timeline,
    diff,
    field_diff,
    restarts,
    schedule_text,
)

Vector = NDArray[np.float64]
#: The teacher's schedule as a run's start takes it (app.lab.teacher_schedule: its events)
LabSchedule = Callable[[], tuple[Scheduled, ...]]

GAIN_FIELDS = tuple(f.name for f in fields(Gains))
#: A controller of one's own by its run name (user:<file>:<Class>@<hash>): its sandbox, or
#: PresetError if the lab does not offer it (app.controllers.library.ControllerLibrary.get).
ControllerResolver = Callable[[str], SampledController]
#: Where a run's schedule comes from when it set its own, not the teacher's (the panel says).
OWN_SCHEDULE = "its own (a lesson step's set-up); the teacher's is back when a preset is loaded"
#: Longest live run [samples]: its recording is about 0.7 kB per sample, so at most ~70 MB a
#: session. sec5 as printed (8 s at T = 0.1 ms) is 80 000; longer runs stop here as finished.
MAX_LIVE_SAMPLES = 100_000
#: Samples of the desired path drawn in the scene.
PATH_POINTS = 400
#: Length [m] of the force arrow at the largest desired force of the run.
ARROW_LENGTH_AT_MAX_FORCE = 0.15


class LoopFailed(RuntimeError):
    """The closed loop produced a non-finite value or raised: the run cannot go on.

    `preceded` says what the student changed last before the failure (see last_change).
    """

    def __init__(self, t: float, reason: str, preceded: str = "", detail: str = "") -> None:
        text = f"the loop failed at t = {t:.4f} s: {reason}"
        super().__init__(f"{text}; the last change before it: {preceded}" if preceded else text)
        self.t = t
        self.reason = reason
        self.preceded = preceded
        #: a controller of one's own: the traceback of its failure (sim.control.user)
        self.detail = detail


#: Events that record what the student did with time, not a change of the loop's settings.
TIMELINE_EVENTS = TIMELINE_MARKS


def last_change(events: list[Event], t: float) -> str:
    """The last change at or before t, as a student reads it: 't = 1.2300 s: gains kd=5e+04'
    (play and pause are not changes: they are skipped)."""
    before = [e for e in events if e.t <= t + 1e-12 and e.kind not in TIMELINE_EVENTS]
    if not before:
        return ""
    e = before[-1]
    detail = ", ".join(f"{k}={_brief(v)}" for k, v in e.detail.items())
    return f"t = {e.t:.4f} s: {e.kind}" + (f" {detail}" if detail else "")


def _brief(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, tuple) and v and all(x == v[0] for x in v):
        return _brief(v[0])
    return str(v)


class GrowingRecorder(Recorder):
    """sim's Recorder (it grows its arrays when full: a live run may outgrow its preset)."""


@dataclass(frozen=True)
class World:
    """What the scene draws once per run set-up: surfaces, tool, desired path, force scale."""

    version: int
    surface: Surface  # the true surface (the plant's)
    surface_model: Surface  # what the controller is told
    tool: str  # tool_ball or tool_finger
    path: Vector  # (PATH_POINTS, 3) desired positions over the run [m]
    force_scale: float  # [m/N] arrow length per newton

    @property
    def model_differs(self) -> bool:
        return self.surface_model != self.surface


def _readonly(a: Vector) -> Vector:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class LiveState:
    """A live run as it stands between two samples (copies): its settings and how they came
    about (base preset, timeline, events), the rows recorded so far and the engine's state.
    LiveRun.capture() takes it (in the worker that owns the run); LiveRun.branched() goes on
    from it as a run of its own (a lecture's branch: app.lab.session)."""

    robot: A465
    base: Preset
    preset: RunSettings
    gain_set: str
    timeline: Timeline
    events: tuple[Event, ...]
    rows: Vector  # the recorded rows (OUT layout, sim.engine.trace)
    engine: EngineState
    schedule: tuple[Scheduled, ...] = ()  # the run's schedule (sim.spec.Scheduled)
    next_event: int = 0  # the schedule's next event to apply (the earlier ones are in force)

    @property
    def t(self) -> float:
        """The time of the next sample [s]."""
        return self.engine.k * self.preset.T


class LiveRun:
    """The live closed loop of one session, with the settings a student has changed."""

    def __init__(
        self,
        preset: str = "exp1",
        controller: str = "paper",
        robot: A465 | None = None,
        controllers: ControllerResolver | None = None,
        lab_schedule: LabSchedule | None = None,
    ):
        self.robot = robot if robot is not None else A465()
        #: the teacher's schedule (app.lab.teacher_schedule), taken by every run this run's
        #: lab starts unless a change set the schedule itself (a lesson step's set-up)
        self.lab_schedule = lab_schedule
        self._follow_lab = True
        #: where this run's schedule comes from: '' (no teacher's schedule), "teacher", or
        #: why the teacher's is not in this run (the panel says it)
        self.schedule_origin = ""
        #: controllers of one's own by name (app.controllers.library), None: none offered
        self.controllers = controllers
        #: the last controller of one's own this run used: a lesson step's "student"
        self.student_controller = ""
        #: the traceback of the last failure of a controller of one's own (lesson checks)
        self.failure_detail = ""
        # The printed Section 4.1 gains run the Section 4 presets on the plausible plant
        # (docs/plant_parameters.md): the lab opens with them; its own set (for the printed
        # plant) is a click away.
        self.gain_set = "paper"
        self._controller = self._check_controller(controller)
        self.base = self._base(preset)
        self.preset = self.base
        self.world_version = 0
        self.settings_version = 0
        self.run_serial = 0  # one number per run started (t = 0): what was saved of which run
        self._start(Event(0.0, "load", {"preset": preset, "controller": self.controller}))

    # --- the run ---------------------------------------------------------------------------
    def _start(self, first: Event) -> None:
        """A new run at t = 0 with the current settings."""
        self._take_lab_schedule(first)
        self.engine = Engine(self.preset, self._controller_of(self.controller), robot=self.robot)
        self.recorder = GrowingRecorder(min(self.preset.n_samples + 1, 200_000))
        self._events: list[Event] = [first]
        self.timeline = Timeline(self.preset)  # the run: its settings at t = 0, then changes
        #: the run's schedule (sim.spec.Scheduled), from its settings at t = 0, and the next
        #: event of it to apply (each at its sample k = round(t / T), however the run is paced)
        self.schedule = self.preset.schedule
        self._next_event = 0
        self.run_serial += 1
        self.world_version += 1
        self.settings_version += 1
        self.world = self._make_world()

    def _take_lab_schedule(self, first: Event) -> None:
        """A run that follows the teacher's schedule takes the events in force now into its
        settings at t = 0 (logged with the run's first event), as a --set schedule run."""
        if self.lab_schedule is None:
            return
        if not self._follow_lab:
            self.schedule_origin = OWN_SCHEDULE
            return
        events = self.lab_schedule()
        if not events:
            self.schedule_origin = "teacher"
            self.preset = replace(self.preset, schedule=())
            return
        try:
            self.preset = with_overrides(self.preset, {"schedule": events})
        except PresetError as exc:  # it cannot apply to this preset (sec5 has no mu, ...)
            self.preset = replace(self.preset, schedule=())
            self.schedule_origin = f"none, the teacher's does not apply to {self.base.name}: {exc}"
            return
        self.schedule_origin = "teacher"
        first.detail["schedule"] = _schedule_detail(events)

    def _make_world(self) -> World:
        p = self.preset
        ts = np.linspace(0.0, p.duration, PATH_POINTS)
        # the task's desired values at all PATH_POINTS times in one call of its kernel: a
        # call per point was 90 % of a run's reset (30 ms; a classroom restarts runs often)
        desired = p.task.desired(ts)
        path = desired[:, D_P : D_P + 3]
        lam_max = float(np.max(np.abs(desired[:: max(1, PATH_POINTS // 50), D_LAM])))
        return World(
            version=self.world_version,
            surface=p.surface,
            surface_model=p.surface_model,
            tool=p.tool,
            path=_readonly(path),
            force_scale=ARROW_LENGTH_AT_MAX_FORCE / max(lam_max, 1.0),
        )

    def _check_controller(self, name: str) -> str:
        if is_user_name(name):
            self._controller_of(name)  # PresetError if it is not (or no longer) offered
            self.student_controller = name
            return name
        return _check_controller(name)

    def _controller_of(self, name: str) -> str | SampledController:
        """A built-in controller's name, or the sandbox of a controller of one's own."""
        if not is_user_name(name):
            return name
        if self.controllers is None:
            raise PresetError("this lab offers no controllers of one's own (serve --controllers)")
        return self.controllers(name)

    @property
    def t(self) -> float:
        return self.engine.t

    @property
    def k(self) -> int:
        """Samples run so far (the next sample's index)."""
        return self.engine.k

    @property
    def controller(self) -> str:
        return self.preset.controller

    @property
    def settings(self) -> RunSettings:
        """The settings in force now (sim.spec's run model)."""
        return self.preset

    @property
    def T(self) -> float:
        return self.preset.T

    @property
    def duration(self) -> float:
        return self.preset.duration

    @property
    def n_samples(self) -> int:
        """Samples of this live run: the preset's, at most MAX_LIVE_SAMPLES."""
        return min(self.preset.n_samples, MAX_LIVE_SAMPLES)

    @property
    def capped(self) -> bool:
        return self.preset.n_samples > MAX_LIVE_SAMPLES

    @property
    def remaining(self) -> int:
        return max(0, self.n_samples - self.engine.k)

    @property
    def finished(self) -> bool:
        return self.remaining == 0

    @property
    def gains(self) -> Gains:
        return self.preset.gains

    @property
    def events(self) -> list[Event]:
        return self._events

    def advance(self, n: int) -> int:
        """Run up to n samples (never past the end of the run); return how many ran.

        Raises LoopFailed when the loop leaves the region where it makes sense (sim's
        DivergenceError: non-finite values, the tool off the surface, a singular J, the input
        beyond saturation, ...), with the recording kept up to the failing sample and the last
        change before it named.
        """
        n = min(n, self.remaining)
        done = 0
        while True:
            due = self._scheduled_sample()
            if due is not None and due <= self.k:
                self._apply_scheduled()
                continue
            step = n - done if due is None else min(n - done, due - self.k)
            if step <= 0:
                return done
            try:
                with np.errstate(all="ignore"):  # divergence is reported by sim, not warnings
                    done += self.engine.advance(step, self.recorder)
            except DivergenceError as exc:
                raise self._failed(exc.t, exc.reason) from exc
            except ControllerFailed as exc:  # a controller of one's own: this run stops, why
                failed = self._failed(exc.t, exc.reason)
                failed.detail = exc.detail
                raise failed from exc

    def _scheduled_sample(self) -> int | None:
        """The sample of the schedule's next event (None: none left within this run)."""
        if self._next_event >= len(self.schedule):
            return None
        k = self.schedule[self._next_event].sample(self.T)
        return k if k < self.n_samples else None

    def _apply_scheduled(self) -> bool:
        """Put the schedule's next event in force at this sample, logged as a schedule event
        and in the timeline; True if it restarted the run (an event at t = 0)."""
        index = self._next_event
        e = self.schedule[index]
        self._next_event = index + 1
        k, t = self.k, self.t
        try:
            restarted = self.apply(with_overrides(self.preset, dict(e.change)))
        except (PresetError, ValueError) as exc:  # a change since made it not apply (mu on a
            # contact whose friction the student switched off): skipped, and the run says so
            why = f"skipped: {exc}"
            self._events.append(Event(t, "schedule", {"at": e.t, "skipped": why[:DETAIL_TEXT]}))
            return False
        if restarted:  # at t = 0: the event is part of the new run's settings at t = 0
            self._next_event = index + 1
        self._events += schedule_events(t, k, (e,), self.T)
        return restarted

    def _failed(self, t: float, reason: str) -> LoopFailed:
        """LoopFailed at sample time t; the loop's clock is set to that sample."""
        self.engine.k = min(self.engine.k, int(round(t / self.preset.T)))
        return LoopFailed(t, reason, last_change(self._events, t))

    def note(self, kind: str, **detail: object) -> None:
        """Log an event of the session that is not a change of the loop (play, pause, ...)."""
        self._events.append(Event(self.t, kind, dict(detail)))
        if kind in TIMELINE_MARKS:
            self.timeline = self.timeline.mark(self.t, kind, **detail)

    def _changed(self) -> None:
        """The settings changed at this sample: the timeline records the part that changed."""
        self.settings_version += 1
        self.timeline = self.timeline.then(self.t, self.preset)

    # --- a copy of the run as it stands (a lecture's branch) ----------------------------------
    def capture(self) -> LiveState:
        """The run now, to go on elsewhere (copies; only the run's owner thread may call it)."""
        rec = self.recorder
        return LiveState(
            robot=self.robot, base=self.base, preset=self.preset, gain_set=self.gain_set,
            timeline=self.timeline, events=tuple(self._events),
            rows=rec.table[: rec.k].copy(), engine=self.engine.capture(),
            schedule=self.schedule, next_event=self._next_event,
        )  # fmt: skip

    @classmethod
    def branched(cls, state: LiveState, note: str = "lecture") -> LiveRun:
        """A live run that goes on from `state`: the same settings, timeline and recording so
        far, and an engine whose next sample is the one the captured run would compute next
        (plant, held input, the controller's integrals and observer, the sensors' memory)."""
        if is_user_name(state.preset.controller):  # its memory is in its own process
            raise PresetError("a run of a controller of one's own cannot be branched")
        live = cls.__new__(cls)
        live.controllers = None
        live.lab_schedule = None  # the shared run's schedule, as it stands: not taken again
        live._follow_lab = False
        live.schedule_origin = "the lecture's run's, as it stood at the branch"
        live.student_controller = ""
        live.failure_detail = ""
        live.robot = state.robot
        live.gain_set = state.gain_set
        live._controller = state.preset.controller
        live.base = state.base
        live.preset = state.preset
        live.world_version = 0
        live.settings_version = 0
        live.run_serial = 0
        live._start(Event(0.0, "load", {"preset": state.base.name}))  # engine, recorder, world
        live.engine.restore(state.engine)
        rows = state.rows
        live.recorder.reserve(len(rows))[:] = rows
        live.recorder.k = len(rows)
        live.timeline = state.timeline
        live.schedule, live._next_event = state.schedule, state.next_event  # not again
        live._events = [*state.events, Event(state.t, "branch", {"from": note})]
        return live

    # --- changes that restart the run -------------------------------------------------------
    def reset(self) -> None:
        self._start(Event(0.0, "reset", {"preset": self.base.name}))

    def _base(self, preset: str) -> Preset:
        """The preset as loaded: with the chosen gain set where the preset has lab gains."""
        base = replace(get_preset(preset), controller=self._controller)
        if base.lab_gains is not None:
            base = with_overrides(base, {"gains": self.gain_set})
        return base

    def load(self, preset: str) -> None:
        self._follow_lab = True  # a preset loaded: the teacher's schedule (if any) again
        self.base = self._base(preset)
        self.preset = self.base
        self._start(Event(0.0, "load", {"preset": preset, "controller": self.controller}))

    # --- the one entry of the run model (sim.spec): a whole new settings object -------------
    def apply(self, new: RunSettings, own_schedule: bool = False) -> bool:
        """Put `new` in force: at the next sample when only the engine's LIVE_FIELDS changed
        (each logged at this sample), else, or before the first sample, as a new run at t = 0;
        True if the run restarted.

        own_schedule: the change sets the schedule itself (a lesson step's set-up): the run
        keeps it rather than the teacher's, until a preset is loaded.

        Raises PresetError / GainError / ValueError (nothing changes) for settings the engine
        refuses."""
        if own_schedule and self.lab_schedule is not None:
            self._follow_lab = False
            self.schedule_origin = OWN_SCHEDULE
        changed = field_diff(self.preset, new)
        if not changed:
            return False
        # Before the first sample a change is a new run: the start (q(0) on the true surface,
        # the input that holds lambda_d) depends on the settings, e.g. exp5 switched to the plane.
        if self.k == 0 or restarts(self.preset, new) or not set(changed) <= set(LIVE_FIELDS):
            detail = {
                k: _schedule_detail(v) if k == "schedule" else v  # an event holds plain values
                for k, (_, v) in diff(self.preset, new).items()
                if k != "task"
            }
            self.gain_set = new.gain_set if new.lab_gains is not None else self.gain_set
            self._controller = self._check_controller(new.controller)
            self.preset = new
            self._start(Event(0.0, "settings", detail))
            return True
        old = self.preset
        self.engine.apply(new)  # from the next sample on (the engine checks and packs)
        self.preset = new
        self._events += change_events(self.t, old, new)  # one per field, flat detail
        self._changed()
        if "surface" in changed or "surface_model" in changed:
            self.world_version += 1
            self.world = replace(
                self.world, version=self.world_version, surface=new.surface,
                surface_model=new.surface_model,
            )  # fmt: skip
        return False

    def change(self, settings: dict[str, object]) -> bool:
        """A flat change (sim.spec.SETTINGS names) applied as `apply` does; True if restarted.

        Raises PresetError / GainError (nothing changes) for a value its rule refuses."""
        return self.apply(with_overrides(self.preset, settings), "schedule" in settings)

    def _controller_source(self) -> dict[str, object]:
        return controller_source(self.engine.external)

    # --- the record -------------------------------------------------------------------------
    def trace(self, wall_time: float = 0.0) -> Trace:
        """The run so far as a sim Trace (copies: the loop may go on)."""
        data = {key: np.array(arr) for key, arr in self.recorder.trimmed().items()}
        events = list(self._events) + events_of(self.engine)
        return Trace(
            preset=self.base.name,
            controller=self.controller,
            T=self.preset.T,
            data=data,
            events=sorted(events, key=lambda e: e.t),
            settings={
                "live": True,
                "duration": self.preset.duration,
                "T": self.preset.T,
                "timeline": self.timeline.to_json(),
                **self._controller_source(),
            },
            wall_time=wall_time,
        )


def controller_source(controller: object) -> dict[str, object]:
    """What a trace says of a controller of one's own: its file, class and the sha256 of the
    file's text (app.controllers.sandbox.Sandbox.source); {} for a built-in controller."""
    source = getattr(controller, "source", None)
    if source is None:
        return {}
    return {
        "controller_source": {
            "file": str(source.path), "class": source.cls, "sha256": source.sha256,
            "network": getattr(controller, "network", ""),
        }
    }  # fmt: skip


#: The longest text an event's detail holds (a bundle's run.json refuses longer ones).
DETAIL_TEXT = 200


def _schedule_detail(schedule: tuple[Scheduled, ...]) -> str:
    """A schedule as an event's detail shows it: its text, or its size where that is long
    (the run's timeline holds it whole)."""
    text = schedule_text(schedule) or "none"
    return text if len(text) <= DETAIL_TEXT else f"{len(schedule)} events (see the timeline)"


def _check_controller(name: str) -> str:
    if name not in CONTROLLER_NAMES:
        raise PresetError(
            f"unknown controller {name!r}; choose one of {', '.join(CONTROLLER_NAMES)}"
        )
    return name


__all__ = ["LiveRun", "LiveState", "LoopFailed", "World", "last_change"]
