"""Seeded disturbance schedules (issue 18 item 4) and the computed-torque baseline's settings
(issue 20 item 4).

A schedule is part of the run model (RunSettings.schedule): changes at set times, each put in
force at the sample k = round(t / T) of every run, however the run is paced (a live run stepped
by the wall clock in chunks of any size, or headless), logged as a `schedule` event and in the
run's timeline. Two students' runs of the same schedule meet the same events at the same
samples with the same values.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from app.lab import messages as m
from app.lab.live import LiveRun
from app.lab.snapshot import SnapshotSlot
from app.lab.worker import Worker
from app.lessons.lesson import load_lesson
from sim.engine.loop import Engine, believed_chain
from sim.engine.runner import run
from sim.experiments import get_preset, with_overrides
from sim.model.robot import A465
from sim.spec import (
    PresetError,
    SettingError,
    Timeline,
    parse_schedule,
    schedule_text,
    scheduled_timeline,
)
from tests.lesson_files import one_step_lesson, write_lesson

#: exp2 at T = 10 ms for 0.8 s: 80 samples. 0.304 s lies nearest sample 30, 0.6 s is sample 60.
SCHEDULE = "0.304: mu=0.5; 0.6: perturbation_amplitude=2, perturbation_frequency=3"
SHORT = {"duration": 0.8, "schedule": SCHEDULE}


def scheduled(events: list) -> list[tuple[int, dict]]:  # type: ignore[type-arg]
    """The schedule events of a run as (sample, values): what two runs must share."""
    return [(round(e.t / 0.01), dict(e.detail)) for e in events if e.kind == "schedule"]


def changes(timeline: Timeline) -> list[tuple[int, dict]]:  # type: ignore[type-arg]
    return [(round(t / 0.01), {k: new for k, (_, new) in d.items()}) for t, d in timeline.shown()]


EXPECTED_EVENTS = [
    (30, {"at": 0.304, "mu": 0.5}),
    (60, {"at": 0.6, "perturbation_amplitude": 2.0, "perturbation_frequency": 3.0}),
]
EXPECTED_CHANGES = [
    (30, {"mu": 0.5}),
    (60, {"perturbation_amplitude": 2.0, "perturbation_frequency": 3.0}),
]


def stepped(sizes: list[int]) -> LiveRun:
    """A live run of SHORT advanced in chunks of the given sizes, in turn, to its end."""
    live = LiveRun("exp2")
    live.change(SHORT)
    i = 0
    while not live.finished:
        live.advance(sizes[i % len(sizes)])
        i += 1
    return live


def test_two_live_runs_stepped_differently_meet_the_same_events() -> None:
    a, b = stepped([7, 13, 101]), stepped([1000])
    for live in (a, b):
        assert scheduled(live.events) == EXPECTED_EVENTS
        assert changes(live.timeline) == EXPECTED_CHANGES
        assert live.settings.friction.mu == 0.5 and live.settings.perturbation.frequency == 3.0
    # the same run: the same samples recorded, the same contact force within rounding
    la, lb = a.trace().data["lambda"], b.trace().data["lambda"]
    assert len(la) == len(lb) == 80
    np.testing.assert_allclose(la, lb, rtol=0, atol=1e-9)


def test_a_headless_run_meets_them_at_the_same_samples() -> None:
    trace = run("exp2", **SHORT)
    assert trace.status == "finished"
    assert scheduled(trace.events) == EXPECTED_EVENTS
    live = stepped([17])
    np.testing.assert_allclose(trace.data["lambda"], live.trace().data["lambda"], atol=1e-9)
    # the timeline of the settings alone says the same (what a bundle and a replay read)
    assert changes(scheduled_timeline(with_overrides(get_preset("exp2"), SHORT))) == (
        EXPECTED_CHANGES
    )


def test_a_worker_paced_by_the_wall_clock_meets_them_at_the_same_samples() -> None:
    """A real Worker thread at real-time speed: the wall clock decides how many samples each
    step runs, and the events still fall on samples 30 and 60."""
    live = LiveRun("exp2")
    inbox, slot = m.Inbox(), SnapshotSlot()
    worker = Worker(live, inbox, slot, speed=1.0, name="test-schedule-worker")
    inbox.post(m.ChangeSettings(dict(SHORT)))
    worker.start()
    try:
        inbox.post(m.Play())
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            snap = slot.latest()
            if snap is not None and snap.status == "finished":
                break
            time.sleep(0.05)
        assert snap is not None and snap.status == "finished"
    finally:
        worker.stop()
    assert scheduled(worker.live.events) == EXPECTED_EVENTS
    assert changes(worker.live.timeline) == EXPECTED_CHANGES


def test_the_schedule_is_in_the_run_model_and_its_json() -> None:
    s = with_overrides(get_preset("exp2"), SHORT)
    tl = Timeline.from_json(json.loads(json.dumps(stepped([50]).timeline.to_json())))
    assert tl.initial.schedule == s.schedule
    assert schedule_text(s.schedule) == (
        "0.304: mu=0.5; 0.6: perturbation_amplitude=2, perturbation_frequency=3"
    )
    # the text, a lesson's tables and the events themselves give the same schedule
    tables = [{"at": 0.6, "perturbation_amplitude": 2, "perturbation_frequency": 3},
              {"at": 0.304, "mu": 0.5}]  # fmt: skip
    assert parse_schedule(tables) == s.schedule == parse_schedule(s.schedule)


@pytest.mark.parametrize(
    ("schedule", "message"),
    [
        ("1: T=0.001", "T restarts a run"),
        ("1: colour=3", "unknown setting"),
        ("-1: mu=0.5", "time is a number of seconds >= 0"),
        ("1: mu=-2", "mu = -2.0 is not allowed"),
        ("1 mu=0.5", "each event reads"),
    ],
)
def test_a_bad_schedule_is_refused(schedule: str, message: str) -> None:
    with pytest.raises(PresetError, match=message):
        with_overrides(get_preset("exp2"), {"schedule": schedule})


def test_a_change_that_does_not_apply_is_refused_at_once() -> None:
    """sec5's friction (the paper's eqs. 50-51) has no mu: refused when set, not at 3 s."""
    with pytest.raises(SettingError, match=r"at t = 3 s: mu = 0.5 is not allowed"):
        with_overrides(get_preset("sec5"), {"schedule": "3: mu=0.5"})


def test_an_event_at_t0_is_the_runs_start() -> None:
    live = LiveRun("exp2")
    live.change({"duration": 0.1, "schedule": "0: mu=0.4"})
    live.advance(5)
    assert live.timeline.initial.friction.mu == 0.4 and live.timeline.changes == ()
    trace = run("exp2", duration=0.1, schedule="0: mu=0.4")
    assert scheduled(trace.events) == [(0, {"at": 0.0, "mu": 0.4})]
    assert scheduled(live.events) == [(0, {"at": 0.0, "mu": 0.4})]


LESSON = one_step_lesson(
    run=0.8,
    setup='preset = "exp2"\nfriction = "none"',
    rest="""\
[[steps.schedule]]
at = 0.3
friction = "coulomb"
mu = 0.5
[[steps.checkpoints]]
label = "friction from 0.3 s on"
metric = "mean_friction_force"
from = 0.4
above = 1.0
[steps.negative]
removed = "the schedule"
schedule = []
""",
)


def test_a_lesson_step_schedules_its_events(tmp_path: Path) -> None:
    path = write_lesson(tmp_path, LESSON)
    step = load_lesson(path).steps[0]
    assert step.setup is not None and step.negative is not None
    s = step.setup.settings()
    assert s.friction.name == "none" and schedule_text(s.schedule) == (
        "0.3: friction=coulomb, mu=0.5"
    )
    assert step.negative.setup.settings().schedule == ()
    # a run with the event in force is this step's run after 0.3 s, not before
    later = with_overrides(s, {"friction": "coulomb", "mu": 0.5})
    assert step.setup.differences(later, "exp2", t=0.5) == []
    assert step.setup.differences(later, "exp2", t=0.1) != []


# --- the computed-torque baseline's settings ------------------------------------------------
def test_the_baselines_gains_and_model_are_settings() -> None:
    s = with_overrides(
        get_preset("exp2"),
        {"controller": "model_based", "mb_kx": 1e4, "mb_kv": 200, "mb_kxi": 5e5,
         "mb_model": "printed", "mb_mass_scale": 1.5},
    )  # fmt: skip
    mb = s.model_based
    assert (mb.kx, mb.kv, mb.k_xi, mb.model, mb.mass_scale) == (1e4, 200.0, 5e5, "printed", 1.5)
    assert mb.params().kx == 1e4
    with pytest.raises(SettingError, match="mb_mass_scale"):
        with_overrides(s, {"mb_mass_scale": 0.0})


def test_the_baseline_computes_with_the_model_it_believes() -> None:
    """By default the plant's own parameters; with a model error, the set it believes with
    every link's mass and inertia scaled; the model-free controller gets no masses at all."""
    s = with_overrides(get_preset("exp2"), {"controller": "model_based", "duration": 0.05})
    exact = Engine(s, "model_based")
    plant = exact.plant_chain
    np.testing.assert_array_equal(exact._crob.mass, plant.mass)
    np.testing.assert_array_equal(exact._crob.Ic, plant.Ic)
    wrong = Engine(with_overrides(s, {"mb_mass_scale": 1.5, "mb_model": "printed"}), "model_based")
    printed = believed_chain(s.model_based, A465(parameters="printed"))
    np.testing.assert_allclose(wrong._crob.mass, 1.5 * printed.mass)
    np.testing.assert_allclose(wrong._crob.Ic, 1.5 * printed.Ic)
    assert not np.allclose(wrong._crob.Ic, 1.5 * plant.Ic)  # plausible != printed inertias
    assert not Engine(s, "paper")._crob.mass.any()


def test_a_model_error_changes_the_baselines_run() -> None:
    """The same 0.05 s of the baseline, exact model against masses 25 % too large: the force
    the wrong gravity model presses with differs by far more than rounding."""
    base = {"duration": 0.05, "T": 0.001, "friction": "none"}
    exact = run("exp2", controller="model_based", **base)
    heavy = run("exp2", controller="model_based", mb_mass_scale=1.25, **base)
    assert exact.status == heavy.status == "finished"
    gap = np.max(np.abs(exact.data["lambda"] - heavy.data["lambda"]))
    assert gap > 0.1, gap


def test_a_scheduled_live_run_reaches_its_bundle_and_comes_back(tmp_path: Path) -> None:
    """The schedule's events and the timeline (its schedule and changes) are stored, bundled
    and imported again: a replay or a comparison reads the same events at the same samples."""
    import io
    import zipfile

    from app.runs.bundle import bundle_file, import_bundle
    from app.runs.jobs import RunExecutor
    from app.runs.store import RunStore

    store = RunStore(tmp_path)
    rid = RunExecutor(store).save_live(stepped([25]).trace(), name="scheduled")
    deadline = time.monotonic() + 60
    while (rec := store.get(rid)) is not None and rec.status != "done":
        assert time.monotonic() < deadline and rec.status != "failed", rec
        time.sleep(0.05)
    assert rec is not None
    with zipfile.ZipFile(io.BytesIO(bundle_file(store, rec).read_bytes())) as z:
        doc = json.loads(z.read("run.json"))
    again = import_bundle(store, io.BytesIO(bundle_file(store, rec).read_bytes()))
    for events, settings in ((doc["events"], doc["settings"]), (again.events, again.settings)):
        got = [(round(e["t"] / 0.01), e["detail"]) for e in events if e["kind"] == "schedule"]
        assert got == EXPECTED_EVENTS
        timeline = Timeline.from_json(settings["timeline"])
        assert schedule_text(timeline.initial.schedule) == SCHEDULE
        assert changes(timeline) == EXPECTED_CHANGES
