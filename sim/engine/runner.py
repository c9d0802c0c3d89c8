"""A run headless: the one engine (sim.engine.loop) from t = 0 to the end, recorded.

    trace = run("sec5")                          # the preset as in the paper
    trace = run("exp1", controller="ref10", xi2=0.001, duration=2.0)
    trace.to_csv("trace.csv"); sim.study.metrics.run_metrics(trace)

Progress is reported through an optional callback; nothing here prints, sleeps or threads.
The names that used to live here (Trace, Recorder, Event, the limits) are re-exported from
sim.engine.trace and sim.engine.limits.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.control.user import ControllerFailed, SampledController
from sim.engine.limits import (
    COND_LIMIT,
    PHI_LIMIT,
    V_LIMIT,
    DivergenceError,
    check_saturation,
    first_saturated,
    saturation_reason,
)
from sim.engine.loop import (
    CHUNK,
    LIVE_FIELDS,
    Engine,
    events_of,
    initial_configuration,
    plant_robot_for,
)
from sim.engine.trace import SCALAR_COLUMNS, VECTOR_COLUMNS, Event, Recorder, Trace
from sim.experiments import PRESETS, Preset, get_preset, with_overrides
from sim.model.robot import A465
from sim.spec import RunSettings, Scheduled, Timeline, diff, scheduled_timeline

Vector = NDArray[np.float64]

__all__ = [
    "COND_LIMIT",
    "PHI_LIMIT",
    "SCALAR_COLUMNS",
    "VECTOR_COLUMNS",
    "V_LIMIT",
    "DivergenceError",
    "Event",
    "Recorder",
    "Trace",
    "check_saturation",
    "first_saturated",
    "initial_configuration",
    "plant_robot_for",
    "change_events",
    "schedule_events",
    "run",
    "run_timeline",
    "saturation_reason",
]


def run(
    preset: Preset | str,
    controller: str | SampledController = "paper",
    progress: Callable[[int, int], None] | None = None,
    robot: A465 | None = None,
    plant_robot: A465 | None = None,
    **overrides: Any,
) -> Trace:
    """Run a preset headless (with `overrides` by the CLI's --set names); return its Trace.

    A run that leaves the region where the paper's analysis holds (sim.engine.limits) ends
    with status "diverged" and a "diverged" event naming the reason; the samples before it
    are kept. `controller` may be a controller of one's own (sim.control.user: a
    LocalController, or app.controllers' sandbox); its name is the run's controller, and a
    ControllerFailed it raises propagates (the samples before it are in exc.trace).
    """
    p = get_preset(preset) if isinstance(preset, str) else preset
    if overrides:
        p = with_overrides(p, overrides)
    name = controller if isinstance(controller, str) else controller.name
    if p.controller != name and not isinstance(controller, str):
        p = replace(p, controller=name)
    # the settings' schedule (if any) in force at its samples, as in the live lab
    timeline = scheduled_timeline(p, PRESETS)
    engine = Engine(timeline.initial, controller, robot=robot, plant_robot=plant_robot)
    settings = {"overrides": overrides, "duration": p.duration, "T": p.T}
    return _record(engine, timeline, name, settings, progress)


def run_timeline(timeline: Timeline, progress: Callable[[int, int], None] | None = None) -> Trace:
    """A run as the run model describes it, headless: the settings at t = 0, then each change
    of the timeline in force from its sample on (Engine.apply, as in the live lab).

        later = with_overrides(s, {"friction": "coulomb", "mu": 0.3})
        trace = run_timeline(Timeline(s).then(5.0, later))

    The timeline is run as it stands: a recorded run's timeline already holds its schedule's
    changes (sim.spec.scheduled_timeline gives the timeline of settings with a schedule).
    Raises RestartNeeded for a change that needs a new run (T, the path, the plant's set).
    """
    s = timeline.initial
    engine = Engine(s, s.controller)
    settings = {"timeline": timeline.to_json(), "duration": s.duration, "T": s.T}
    return _record(engine, timeline, s.controller, settings, progress)


def schedule_events(t: float, k: int, schedule: tuple[Scheduled, ...], T: float) -> list[Event]:
    """The events that log a schedule's events due at sample k (t = k T): one each, with the
    time the schedule asked for and its flat change (the same in live and headless runs)."""
    return [
        Event(t, "schedule", {"at": e.t, **dict(e.change)}) for e in schedule if e.sample(T) == k
    ]


def change_events(t: float, old: RunSettings, new: RunSettings) -> list[Event]:
    """The events that log a change at t of the fields the engine changes live: one per field,
    its kind from LIVE_FIELDS and its flat settings (sim.spec.diff) as detail."""
    out = []
    for name, kind in LIVE_FIELDS.items():
        value = getattr(new, name)
        if getattr(old, name) == value:
            continue
        shown = diff(old, replace(old, **{name: value}))
        detail = {k: v for k, (_, v) in shown.items()} or {
            name: getattr(value, "name", type(value).__name__)
        }
        out.append(Event(t, kind, detail))
    return out


def _record(
    engine: Engine,
    timeline: Timeline,
    controller: str,
    settings: dict[str, Any],
    progress: Callable[[int, int], None] | None,
) -> Trace:
    """Run the engine to the end of the run, each change of the timeline at its sample."""
    p = timeline.initial
    n = p.n_samples
    rec = Recorder(n)
    # the samples where something changes: the timeline's changes and the schedule's events
    # (a recorded timeline holds the schedule's changes too; an event that changes nothing is
    # still logged at its sample, as the live lab logs it)
    stop_at = {min(n, int(round(c.t / p.T))): c.t for c in timeline.changes}
    for e in p.schedule:
        stop_at.setdefault(min(n, e.sample(p.T)), e.sample(p.T) * p.T)
    stops = sorted(stop_at.items())
    start = time.perf_counter()
    status = "finished"
    logged: list[Event] = []
    failure: ControllerFailed | None = None
    try:
        for k_stop, t in [*stops, (n, None)]:
            while engine.k < k_stop:
                engine.advance(min(CHUNK, k_stop - engine.k), rec)
                if progress is not None:
                    progress(engine.k, n)
            if t is not None and engine.k < n:
                new = timeline.settings_at(t)
                logged += change_events(engine.t, engine.settings, new)
                logged += schedule_events(engine.t, engine.k, p.schedule, p.T)
                engine.apply(new)
    except DivergenceError as exc:
        status = "diverged"
        logged.append(Event(exc.t, "diverged", {"reason": exc.reason}))
    except ControllerFailed as exc:
        status = "failed"
        logged.append(Event(exc.t, "failed", {"reason": exc.reason}))
        failure = exc
    wall = time.perf_counter() - start
    trace = Trace(
        preset=p.name,
        controller=controller,
        T=p.T,
        data=rec.trimmed(),
        events=sorted(events_of(engine) + logged, key=lambda e: e.t),
        settings=settings,
        wall_time=wall,
        status=status,
    )
    if failure is not None:  # the caller shows the traceback next to the run
        failure.trace = trace  # type: ignore[attr-defined]
        raise failure
    return trace


# The metrics of a run: sim.study.metrics.run_metrics (one vocabulary, one unit per name).
