"""The live loop of a session without a browser: messages, pacing, the worker, snapshots, store.

* Inbox: events keep their order and are never dropped; a settings change supersedes the
  queued changes of the same names (latest wins, at its own place), the speed is latest-wins;
  loading a preset drops the changes posted before it.
* LiveRun: every change lands between two samples and is an Event at that sample time;
  a refused gain changes nothing; plate switches keep the run, the sphere restarts it.
* Pacer: the samples due follow the wall clock; it re-anchors instead of bursting.
* Worker: a real thread driven only through its Inbox, as the GUI drives it.
* Display decimation is a fixed grid; the store writes atomically.
"""

from __future__ import annotations

import logging
import sqlite3
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from app.lab import messages as m
from app.lab.display import DISPLAY
from app.lab.live import LiveRun
from app.lab.pacing import CHUNK_WALL_BUDGET, MAX_LAG_WALL, MIN_BATCH_WALL, Pacer, RateMeter
from app.lab.pool import LabSettings
from app.lab.session import (
    DISPLAY_HZ,
    FRAME_BUDGET,
    POOL_FRAME_BUDGET,
    SANDBOX_MIN_HZ,
    sandbox_plot_hz,
    shared_display_hz,
)
from app.lab.snapshot import MAX_POINTS, LazySeries, SnapshotSlot, decimation, make_snapshot
from app.lab.viser_lab import Lab
from app.lab.worker import Worker
from app.runs import replay as rp
from app.runs.jobs import RunExecutor
from app.runs.store import RunStore, events_json, write_atomic
from app.ui.panel import PLOT_HZ
from sim.control.controller import CONTROLLER_NAMES, GainError
from sim.engine.runner import run as run_headless
from sim.experiments import PRESETS, PresetError, with_overrides
from sim.model.friction import CoulombFriction, NoFriction
from sim.model.robot import A465
from sim.model.surfaces import CurvedPlate, Plane, Sphere
from sim.spec import make_surface, surface_choice
from tests.browser.raw_client import RawClient
from tests.serving import ROOT
from tests.waiting import wait_for

T4 = PRESETS["exp2"].T  # 10 ms


@pytest.fixture
def live() -> LiveRun:
    return LiveRun("exp2")


# --- inbox ------------------------------------------------------------------------------------
def test_inbox_keeps_events_in_order_and_values_latest_wins() -> None:
    inbox = m.Inbox()
    inbox.post(m.Play())
    inbox.set_gain("xi1", 1.0)
    inbox.set_gain("xi1", 2.0)
    inbox.set_gain("kd", 50.0)
    inbox.post(m.Step(3))
    inbox.set_speed(0.5)
    inbox.set_speed(None)
    pending = inbox.take()
    assert pending.events == (
        m.Play(),
        m.ChangeSettings({"xi1": 2.0}),
        m.ChangeSettings({"kd": 50.0}),
        m.Step(3),
    )
    assert pending.changes() == {"xi1": 2.0, "kd": 50.0}
    assert pending.speed is None and pending.speed_changed
    empty = inbox.take()
    assert empty.events == () and empty.changes() == {} and not empty.speed_changed


def test_values_keep_their_place_among_the_events() -> None:
    inbox = m.Inbox()
    inbox.set_gain("xi1", 1.0)
    inbox.post(m.Step(4))
    inbox.set_gain("kd", 7.0)
    inbox.set_gain("xi1", 2.0)  # the latest post wins, at its own place
    inbox.post(m.Step(2))
    pending = inbox.take()
    assert pending.events == (
        m.Step(4),
        m.ChangeSettings({"kd": 7.0}),
        m.ChangeSettings({"xi1": 2.0}),
        m.Step(2),
    )


def test_a_change_supersedes_only_changes_it_wholly_sets_again() -> None:
    inbox = m.Inbox()
    inbox.change({"friction": "coulomb", "mu": 0.3})
    inbox.change({"mu": 0.2})  # sets mu only: the model switch before it must stay
    assert inbox.take().events == (
        m.ChangeSettings({"friction": "coulomb", "mu": 0.3}),
        m.ChangeSettings({"mu": 0.2}),
    )
    inbox.change({"friction": "coulomb", "mu": 0.3})
    inbox.change({"mu": 0.2})
    inbox.change({"friction": "lugre", "mu": 0.1, "kd": 5.0})  # sets all of both again
    assert inbox.take().events == (m.ChangeSettings({"friction": "lugre", "mu": 0.1, "kd": 5.0}),)


def test_a_change_names_only_settings_of_the_run_model() -> None:
    with pytest.raises(PresetError, match="unknown setting.*colour"):
        m.ChangeSettings({"colour": 1.0})


def test_loading_a_preset_drops_gains_posted_before_it() -> None:
    inbox = m.Inbox()
    inbox.set_gain("xi1", 1.0)
    inbox.post(m.LoadPreset("sec5"))
    inbox.set_gain("kd", 7.0)
    pending = inbox.take()
    assert pending.events == (m.LoadPreset("sec5"), m.ChangeSettings({"kd": 7.0}))


def test_posting_wakes_the_worker() -> None:
    inbox = m.Inbox()
    assert not inbox.wait(0.01)
    inbox.post(m.Pause())
    assert inbox.wait(0.01)


# --- the live run -------------------------------------------------------------------------------
def test_changes_are_events_at_the_sample_where_they_take_effect(live: LiveRun) -> None:
    live.advance(5)
    live.change({"xi2": 0.001})
    live.apply(replace(live.preset, friction=CoulombFriction(mu=0.1, v_smooth=1e-3)))
    live.advance(2)
    kinds = [(e.kind, e.t) for e in live.events]
    assert kinds[0] == ("load", 0.0)
    assert ("gains", pytest.approx(5 * T4)) in kinds
    assert any(k == "plant" and t == pytest.approx(5 * T4) for k, t in kinds)
    friction_event = next(e for e in live.events if e.kind == "plant")
    assert friction_event.detail["friction"] == "coulomb"
    assert friction_event.detail["mu"] == 0.1
    assert live.engine.settings.friction == CoulombFriction(mu=0.1, v_smooth=1e-3)
    assert live.gains.xi2 == 0.001
    assert live.preset.gains.xi2 == 0.001  # a reset keeps what the student set
    live.reset()
    assert live.t == 0.0 and live.gains.xi2 == 0.001
    assert live.preset.friction == CoulombFriction(mu=0.1, v_smooth=1e-3)


def test_a_refused_gain_changes_nothing(live: LiveRun) -> None:
    before = live.gains
    n_events = len(live.events)
    with pytest.raises(GainError, match="xi_2 > 0"):
        live.change({"xi2": -1.0})
    assert live.gains == before
    assert len(live.events) == n_events


def test_plate_switches_keep_the_run_and_the_sphere_restarts_it(live: LiveRun) -> None:
    live.advance(3)
    world = live.world.version
    assert not live.change({"surface": "concave plate", "surface_model": "flat"})
    assert live.t == pytest.approx(3 * T4)
    assert isinstance(live.engine.settings.surface, CurvedPlate)
    assert isinstance(live.engine.settings.surface_model, Plane)  # told it is flat (exp5)
    assert live.world.version > world and live.world.model_differs
    assert not live.change({"surface": "convex plate", "surface_model": "true"})
    assert isinstance(live.engine.settings.surface_model, CurvedPlate)
    assert live.change({"surface": "sphere"})
    assert live.t == 0.0
    assert isinstance(live.preset.surface, Sphere)
    assert live.preset.task is PRESETS["exp4"].task  # a path on the sphere
    assert live.preset.T == T4 and live.base.name == "exp2"  # the rest is kept
    live.advance(2)
    assert live.change({"surface": "plane"})
    assert live.preset.task is PRESETS["exp2"].task  # back on the preset's own path


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
def test_every_controller_runs_live_and_takes_gains(controller: str) -> None:
    live = LiveRun("exp2", controller)
    assert live.advance(3) == 3
    live.change({"xi1": 5.0})
    assert live.gains.xi1 == 5.0 and live.advance(2) == 2
    other = "ref10" if controller == "paper" else "paper"
    assert live.change({"controller": other})  # a new controller: a new run at t = 0
    assert live.t == 0.0 and live.controller == other and live.gains.xi1 == 5.0


def test_exp5_shows_the_controllers_flat_model() -> None:
    assert LiveRun("exp5").world.model_differs
    assert not LiveRun("exp2").world.model_differs


def test_surface_names_round_trip() -> None:
    for choice in m.SURFACE_CHOICES:
        assert surface_choice(make_surface(choice)) == choice


def test_a_new_sampling_time_restarts_the_run(live: LiveRun) -> None:
    live.advance(4)
    live.change({"T": 2e-3})
    assert live.t == 0.0 and live.T == 2e-3
    assert live.remaining == round(live.duration / 2e-3)
    assert live.events[0].kind == "settings" and live.events[0].detail["T"] == 2e-3


@pytest.mark.parametrize(("name", "value"), [("velocity", "difference"),
                                             ("quaternion_hemisphere", "free")])  # fmt: skip
def test_the_plant_folders_observer_choices_restart_the_run(
    live: LiveRun, name: str, value: str
) -> None:
    """The Plant folder's choices velocity and quaternion_hemisphere (app.ui.panel's
    PLANT_CHOICES) are fixed for a run: choosing one starts the run again at t = 0."""
    from app.ui.panel import PLANT_CHOICES

    assert name in PLANT_CHOICES
    live.advance(4)
    assert live.change({name: value})
    assert live.t == 0.0 and getattr(live.settings, name) == value
    live.advance(3)
    z = live.recorder.trimmed()["z"]
    assert (np.abs(z).max() == 0.0) == (value == "difference")


def test_the_plant_folders_start_form_starts_the_run_off_its_path(tmp_path: Path) -> None:
    """The Plant folder's Start off the path form (app.ui.panel's START_SETTINGS): 0.02 m and
    Apply restart the live run with the tool 20 mm off its desired start point (lesson 13); a
    value beyond the table's bound is refused, and the start in force is kept and shown."""
    from app.ui.panel import START_SETTINGS
    from tests.browser.raw_client import RawClient
    from tests.waiting import wait_for

    assert START_SETTINGS == ("position_error0", "orientation_error0")
    lab = Lab(RunExecutor(RunStore(tmp_path)))
    client = None
    try:
        client = RawClient(f"ws://127.0.0.1:{lab.port}")
        wait_for(lambda: lab.session_count == 1)
        session = next(iter(lab.sessions.values()))
        panel = session.panel
        wait_for(lambda: panel.snap is not None)
        box = panel.start_box["position_error0"]
        assert box.label.startswith("initial position error") and "Remark 3.1" in box.hint
        client.update(box, value=0.02)
        wait_for(lambda: panel.start_box["position_error0"].value == 0.02)
        client.click(panel.start_apply)
        wait_for(lambda: session.live.timeline.initial.position_error0 == 0.02)
        session.live.advance(1)
        dx = session.live.recorder.trimmed()["dx"][0, :3]
        assert np.linalg.norm(dx) == pytest.approx(0.02, rel=1e-3)
        # the panel has shown the restarted run's settings (it sets snap after showing them)
        wait_for(lambda: panel.snap is not None and panel.snap.preset.position_error0 == 0.02)
        client.update(box, value=0.5)
        wait_for(lambda: panel.start_box["position_error0"].value == 0.5)
        client.click(panel.start_apply)  # refused: the box shows the start in force again
        wait_for(lambda: panel.start_box["position_error0"].value == 0.02)
        assert session.live.timeline.initial.position_error0 == 0.02
    finally:
        if client is not None:
            client.close()
        lab.stop()


def test_the_run_stops_at_its_end_and_the_recorder_keeps_every_sample() -> None:
    live = LiveRun("exp2")
    live.preset = replace(live.preset, duration_override=0.05)
    live.reset()
    assert live.advance(100) == 5
    assert live.finished and live.advance(1) == 0
    trace = live.trace()
    assert len(trace) == 5
    assert np.allclose(trace.t, np.arange(5) * T4)


# --- pacing ---------------------------------------------------------------------------------
def test_pacer_computes_the_samples_due_and_sleeps_when_ahead() -> None:
    pacer = Pacer(1.0)
    pacer.anchor(wall=100.0, sim_t=0.0)
    n, sleep = pacer.plan(wall=100.0, sim_t=0.0, T=0.01, cost=1e-4)
    assert n == 0 and sleep == pytest.approx(max(0.01, MIN_BATCH_WALL))  # a batch is due then
    n, _ = pacer.plan(wall=100.05, sim_t=0.0, T=0.01, cost=1e-4)
    assert n == 5
    pacer.set_speed(0.5, wall=200.0, sim_t=1.0)
    n, _ = pacer.plan(wall=200.05, sim_t=1.0, T=0.01, cost=1e-4)
    assert n == 2  # half speed: 25 ms of simulated time in 50 ms


def test_pacer_batches_small_sampling_times() -> None:
    """At T = 0.1 ms the worker waits until MIN_BATCH_WALL of samples is due, not one sample."""
    pacer = Pacer(1.0)
    pacer.anchor(wall=0.0, sim_t=0.0)
    n, sleep = pacer.plan(wall=1e-3, sim_t=0.0, T=1e-4, cost=1e-5)
    assert n == 0 and sleep == pytest.approx(MIN_BATCH_WALL - 1e-3)
    n, _ = pacer.plan(wall=MIN_BATCH_WALL, sim_t=0.0, T=1e-4, cost=1e-5)
    assert n == round(MIN_BATCH_WALL / 1e-4)
    pacer.set_speed(0.1, wall=1.0, sim_t=0.0)  # slower: the batch is the same wall time
    n, _ = pacer.plan(wall=1.0 + MIN_BATCH_WALL, sim_t=0.0, T=1e-4, cost=1e-5)
    assert n == round(0.1 * MIN_BATCH_WALL / 1e-4)


def test_pacer_chunks_are_bounded_by_the_wall_budget() -> None:
    pacer = Pacer(None)  # as fast as possible
    n, sleep = pacer.plan(wall=0.0, sim_t=0.0, T=1e-4, cost=1e-3)
    assert n == int(CHUNK_WALL_BUDGET / 1e-3) and sleep == 0.0


def test_pacer_re_anchors_instead_of_bursting_when_it_falls_behind() -> None:
    pacer = Pacer(1.0)
    pacer.anchor(wall=0.0, sim_t=0.0)
    n, _ = pacer.plan(wall=10 * MAX_LAG_WALL, sim_t=0.0, T=1e-4, cost=1e-3)
    assert pacer.resyncs == 1
    assert n == int(CHUNK_WALL_BUDGET / 1e-3)  # one chunk, not the whole backlog
    n, sleep = pacer.plan(wall=10 * MAX_LAG_WALL, sim_t=0.0, T=1e-4, cost=1e-3)
    assert n == 0 and sleep > 0.0  # on time again from the new anchor


def test_pacer_catches_up_a_stall_of_half_a_second() -> None:
    """A worker that got no core nor the interpreter's lock for 0.5 s (a shared machine, a
    process of 15 sessions) is behind, not too slow: the backlog is computed, chunk by chunk,
    and the run keeps real time (re-anchoring at 0.1 s lost it: docs/deployment.md)."""
    pacer = Pacer(1.0)
    pacer.anchor(wall=0.0, sim_t=0.0)
    T, cost, sim_t, calls = 1e-3, 1e-4, 0.0, 0
    while True:
        n, sleep = pacer.plan(wall=0.5, sim_t=sim_t, T=T, cost=cost)
        if n == 0:
            break
        assert n <= int(CHUNK_WALL_BUDGET / cost)  # never the whole backlog in one call
        sim_t += n * T
        calls += 1
    assert pacer.resyncs == 0
    assert sim_t == pytest.approx(0.5, abs=MIN_BATCH_WALL + T)
    assert calls > 1 and sleep > 0.0


def test_rate_meter() -> None:
    meter = RateMeter(window=1.0)
    assert meter.rate() is None
    for i in range(30):
        meter.add(wall=i * 0.1, sim_t=i * 0.05)
    assert meter.rate() == pytest.approx(0.5)


# --- the worker -------------------------------------------------------------------------------


def test_the_worker_is_driven_only_through_its_inbox() -> None:
    inbox, slot = m.Inbox(), SnapshotSlot()
    worker = Worker(LiveRun("exp2"), inbox, slot, speed=None)
    worker.start()
    try:
        wait_for(lambda: slot.latest() is not None)
        inbox.post(m.Step(3))
        wait_for(lambda: slot.latest().k == 3)  # type: ignore[union-attr]
        inbox.change({"xi1": 5.0, "kd": -1.0})  # refused by sim: nothing changes, says why
        wait_for(lambda: "k_d > 0" in slot.latest().message)  # type: ignore[union-attr]
        inbox.post(m.Step(1))
        wait_for(lambda: slot.latest().k == 4)  # type: ignore[union-attr]
        snap = slot.latest()
        assert snap is not None and snap.status == "paused"
        # the printed Section 4.1 gains are the lab's default: the refused change is not applied
        assert snap.gains.xi1 == PRESETS["exp2"].gains.xi1
        inbox.set_gain("xi1", 5.0)
        inbox.change({"friction": "none"})
        inbox.post(m.Play())
        wait_for(lambda: slot.latest().k > 10)  # type: ignore[union-attr]
        inbox.post(m.Pause())
        wait_for(lambda: slot.latest().status == "paused")  # type: ignore[union-attr]
        snap = slot.latest()
        assert snap is not None and snap.gains.xi1 == 5.0
        kinds = [e.kind for e in worker.live.events]
        assert kinds.count("gains") == 1 and "plant" in kinds
    finally:
        worker.stop()
    assert not worker.is_alive()


def test_real_time_pacing_holds_the_asked_speed() -> None:
    inbox, slot = m.Inbox(), SnapshotSlot()
    worker = Worker(LiveRun("exp2"), inbox, slot, speed=0.5)
    worker.start()
    try:
        inbox.post(m.Play())
        time.sleep(1.5)
        snap = slot.latest()
        assert snap is not None and snap.status in ("playing", "failed")
        if snap.status == "playing":
            assert snap.t == pytest.approx(0.75, abs=0.2)  # 1.5 s of wall time at 0.5x
    finally:
        worker.stop()


def test_save_run_stores_the_live_trace_like_an_api_run(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    inbox, slot = m.Inbox(), SnapshotSlot()
    worker = Worker(LiveRun("exp2"), inbox, slot, speed=None, on_save=RunExecutor(store).save_live)
    worker.start()
    try:
        wait_for(lambda: slot.latest() is not None)
        inbox.post(m.Step(4))
        inbox.set_gain("xi1", 3.0)
        inbox.post(m.Step(2))
        inbox.post(m.SaveRun())
        wait_for(lambda: bool(slot.latest().saved_run))  # type: ignore[union-attr]
        run_id = slot.latest().saved_run  # type: ignore[union-attr]
        wait_for(lambda: store.get(run_id).status == "done")  # type: ignore[union-attr]
    finally:
        worker.stop()
    rec = store.get(run_id)
    assert rec is not None and rec.source == "live" and rec.preset == "exp2"
    assert rec.metrics is not None and rec.metrics["samples"] == 6
    assert rec.events is not None
    assert any(e["kind"] == "gains" and e["t"] == pytest.approx(4 * T4) for e in rec.events)
    assert store.trace_npz(run_id).exists()
    assert not store.trace_csv(run_id).exists(), "the CSV is made when it is asked for"
    rows = store.ensure_csv(run_id).read_text().splitlines()
    assert rows[0].startswith("t,") and len(rows) == 1 + 6


# --- snapshots --------------------------------------------------------------------------------
def test_a_snapshots_chart_series_are_made_when_read_and_are_those_of_its_sample() -> None:
    """The series are computed on first reading (LazySeries), after the run went on and its
    recorder grew into new arrays: still the values at the snapshot's sample, made once."""
    live = LiveRun("exp1")
    live.advance(40)
    snap = make_snapshot(live, seq=1, status="paused", speed=1.0, rate=None)
    series = snap.window.series
    assert isinstance(series, LazySeries) and series._data is None  # not made yet
    k = live.k
    expected = live.recorder.data["lambda"][:k].copy()
    live.advance(live.recorder.n + 10)  # beyond the table: it grows into new arrays
    lam = series["lambda"]
    assert series._data is not None and series["lambda"] is lam  # made once
    assert lam[-1] == expected[-1] and np.all(np.isin(lam, expected))
    assert set(series) >= {"lambda", "lambda_d", "dx1", "z6", "f_n", "f_t", "mu_lambda"}
    assert sandbox_plot_hz(DISPLAY_HZ) == PLOT_HZ  # full rate: charts at a third of the frames
    assert sandbox_plot_hz(6.0) == pytest.approx(2.0)


def test_decimation_is_a_fixed_grid_over_the_window() -> None:
    a = decimation(100_000, 1e-4)
    b = decimation(100_007, 1e-4)
    assert len(a) <= MAX_POINTS and len(b) <= MAX_POINTS
    assert a.step == b.step and a.start % a.step == 0 and b.start % b.step == 0
    assert set(b) & set(a)  # the same samples stay on screen as the window moves
    assert list(decimation(10, 0.01)) == list(range(10))


def test_snapshots_are_read_only_copies(live: LiveRun) -> None:
    live.advance(3)
    snap = make_snapshot(live, seq=1, status="paused", speed=1.0, rate=None)
    assert snap.k == 3 and len(snap.window.t) == 3
    with pytest.raises(ValueError):
        snap.window.series["lambda"][0] = 0.0
    live.advance(2)
    assert len(snap.window.t) == 3  # the loop went on; the snapshot did not
    assert set(snap.link_poses) >= {"base_link", "link6"}


# --- store ------------------------------------------------------------------------------------
def test_atomic_writes_leave_no_partial_file(tmp_path: Path) -> None:
    target = tmp_path / "x" / "trace.csv"

    def fail(tmp: Path) -> None:
        tmp.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        write_atomic(target, fail)
    assert not target.exists() and list(target.parent.iterdir()) == []
    write_atomic(target, lambda tmp: tmp.write_text("whole") and None)
    assert target.read_text() == "whole"


def test_runs_left_running_are_interrupted_on_restart(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    run_id = store.create("exp1", "paper", {"duration": 1.0})
    store.update(run_id, status="running")
    # the server that computed it: a process that opened the store and ended
    script = (
        "import sys; from app.runs.store import RunStore, process_token\n"
        "RunStore(sys.argv[1]); print(process_token())"
    )
    ended = subprocess.run([sys.executable, "-c", script, str(tmp_path)], cwd=ROOT,
                           capture_output=True, text=True, check=True)  # fmt: skip
    gone = ended.stdout.strip()
    with sqlite3.connect(store.db_path) as db:
        db.execute("UPDATE runs SET process = ? WHERE id = ?", (gone, run_id))
    again = RunStore(tmp_path)
    rec = again.get(run_id)
    assert rec is not None and rec.status == "interrupted"
    assert rec.settings == {"duration": 1.0}


def test_section4_presets_open_with_the_printed_gains_and_the_lab_ones_are_a_choice() -> None:
    """The live lab loads exp1..exp5 with Section 4.1's printed gains on the plausible plant
    (docs/plant_parameters.md); 'lab' gives Gains.section4_lab (tuned for the printed plant)."""
    from app.lab.live import LiveRun
    from sim.control.controller import Gains

    live = LiveRun("exp1")
    assert live.gains == Gains.section4()
    assert live.engine.plant_robot.parameters.name == "plausible"
    assert abs(live.engine.plant_state().lam - 20.0) < 1e-6  # the start at rest
    live.change({"gains": "lab"})
    assert live.gains == Gains.section4_lab()
    assert live.events[-1].kind == "settings"
    live.load("sec5")  # Section 5's printed gains work: no lab set
    assert live.gains == Gains.section5()


# --- the one engine ---------------------------------------------------------------------------
@pytest.mark.parametrize("preset", ["exp2", "exp5"])
def test_live_changes_land_at_their_sample_whatever_the_chunks(preset: str) -> None:
    """A live run advanced in pieces, with changes between them, records what one engine
    given the same changes at the same samples records in other pieces (one sample per call):
    the changes act from the next sample on and the engine's caches (the plant's evaluation,
    the desired values' block) never carry a stale setting across a change."""
    from dataclasses import replace

    from sim.engine.loop import Engine
    from sim.engine.trace import Recorder

    live = LiveRun(preset)
    live.advance(7)
    live.change({"xi2": 0.002})
    live.advance(30)
    live.apply(replace(live.preset, friction=CoulombFriction(mu=0.1, v_smooth=1e-3)))
    # A switch of the true surface must leave the tool close enough to the new one for the
    # plant to settle on it within the limits' 1 mm of |phi|: exp2's is to a 3 mm convex plate
    # (near A, 0.155 m from the centre, 1.2 mm off the plane; a plate of Experiment 5's depth,
    # 10 mm, lies 3.8 mm off, and the run stops); exp5's (on the 10 mm dish believed flat) tells
    # the controller the true surface instead, which moves no surface.
    change = (
        {"surface": "convex plate", "sag": -0.003}
        if preset == "exp2"
        else {"surface_model": "true"}
    )
    live.change(change)
    live.advance(40)
    assert live.k == 77 and live.t == pytest.approx(77 * live.T)

    settings = live.base
    engine = Engine(settings, "paper", robot=live.robot)
    rec = Recorder(1)
    for _ in range(7):
        engine.advance(1, rec)
    settings = replace(settings, gains=settings.gains.with_values(xi2=0.002))
    assert engine.apply(settings) == ("gains",)
    for _ in range(30):
        engine.advance(1, rec)
    settings = replace(settings, friction=CoulombFriction(mu=0.1, v_smooth=1e-3))
    settings = replace(
        settings, surface=live.preset.surface, surface_model=live.preset.surface_model
    )
    engine.apply(settings)
    for _ in range(40):
        engine.advance(1, rec)
    a, b = live.recorder.trimmed(), rec.trimmed()
    for key in b:
        scale = max(float(np.max(np.abs(b[key]))), 1.0)
        np.testing.assert_allclose(a[key], b[key], rtol=1e-12, atol=1e-12 * scale, err_msg=key)
    sf, ss = live.engine.plant_state(), engine.plant_state()
    np.testing.assert_allclose(sf.q, ss.q, rtol=0, atol=1e-12)
    assert sf.lam == pytest.approx(ss.lam, rel=1e-12)
    make_snapshot(live, seq=1, status="playing", speed=1.0, rate=None)


def test_a_change_that_needs_a_restart_is_refused_by_the_engine() -> None:
    from dataclasses import replace

    from sim.engine.loop import RestartNeeded

    live = LiveRun("exp1")
    live.advance(3)
    with pytest.raises(RestartNeeded, match="T"):
        live.engine.apply(replace(live.preset, T=0.005))
    assert live.engine.settings is live.preset  # nothing changed


def test_live_divergence_is_reported_as_loop_failed() -> None:
    from app.lab.live import LoopFailed

    live = LiveRun("sec5")
    live.change({"kd": 50000.0})
    with pytest.raises(LoopFailed) as exc:
        live.advance(live.remaining)
    assert exc.value.t == pytest.approx(live.t) and live.recorder.k in (live.k, live.k + 1)


# --- live runs as bundles: play/pause on the timeline, stored when they end -------------------
def test_a_live_run_logs_play_and_pause_and_is_stored_when_it_finishes(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    inbox, slot = m.Inbox(), SnapshotSlot()
    live = LiveRun("exp2")
    worker = Worker(live, inbox, slot, speed=None, on_save=RunExecutor(store).save_live)
    worker.start()
    try:
        wait_for(lambda: slot.latest() is not None)
        inbox.post(m.Play())
        wait_for(lambda: slot.latest().k > 5)  # type: ignore[union-attr]
        inbox.post(m.Pause())
        wait_for(lambda: slot.latest().status == "paused")  # type: ignore[union-attr]
        assert store.list() == []  # paused is not finished: nothing stored yet
        inbox.post(m.Play())
        wait_for(lambda: slot.latest().status == "finished", 120.0)  # type: ignore[union-attr]
        wait_for(lambda: len(store.list()) == 1 and store.list()[0].status == "done")
        run_id = store.list()[0].id
        assert slot.latest().saved_run == run_id  # type: ignore[union-attr]
        assert "finished: saved as run" in slot.latest().message  # type: ignore[union-attr]
        inbox.post(m.SaveRun())  # the same samples again: not stored twice
        wait_for(lambda: "already saved" in slot.latest().message)  # type: ignore[union-attr]
    finally:
        worker.stop()
    assert len(store.list()) == 1
    rec = store.get(run_id)
    assert rec is not None and rec.events is not None
    kinds = [e["kind"] for e in rec.events]
    assert kinds.count("play") == 2 and kinds.count("pause") == 1 and kinds[-1] == "finished"
    t_pause = next(e["t"] for e in rec.events if e["kind"] == "pause")
    assert 0.0 < t_pause < PRESETS["exp2"].duration
    assert rec.metrics is not None and rec.metrics["samples"] == PRESETS["exp2"].n_samples


def test_a_failed_live_run_is_stored_too(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    inbox, slot = m.Inbox(), SnapshotSlot()
    worker = Worker(LiveRun("exp1"), inbox, slot, speed=None, on_save=RunExecutor(store).save_live)
    worker.start()
    try:
        wait_for(lambda: slot.latest() is not None)
        # the lab's set, tuned for the printed plant, diverges on the plausible one (0.1 s)
        inbox.change({"gains": "lab"})
        inbox.post(m.Play())
        wait_for(lambda: slot.latest().status == "failed", 120.0)  # type: ignore[union-attr]
        wait_for(lambda: len(store.list()) == 1 and store.list()[0].status == "done")
    finally:
        worker.stop()
    rec = store.list()[0]
    assert rec.events is not None and rec.events[-1]["kind"] == "failed"
    assert "failed: saved as run" in slot.latest().message  # type: ignore[union-attr]


# --- replay and comparison --------------------------------------------------------------------
def test_nearest_index_and_interpolation_onto_another_time_base() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.3])
    assert [rp.nearest_index(t, x) for x in (-1.0, 0.04, 0.06, 0.25001, 9.0)] == [0, 0, 1, 3, 3]
    t_b = np.array([0.05, 0.15, 0.25])
    y = rp.interp_onto(t, t_b, np.array([1.0, 2.0, 3.0]))
    assert np.isnan(y[0]) and np.isnan(y[3])  # outside b's span: a gap, not extrapolated
    assert y[1:3] == pytest.approx([1.5, 2.5])
    y2 = rp.interp_onto(t, t_b, np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0]]))
    assert y2.shape == (4, 2) and y2[2] == pytest.approx([2.5, 25.0])
    idx = rp.display_indices(1001, 400)
    assert len(idx) <= 401 and idx[0] == 0 and idx[-1] == 1000


def test_stick_and_slip_of_a_coulomb_contact() -> None:
    lam = np.array([10.0, 10.0, 10.0, -10.0])
    f = np.array([[1.0, 0.0, 0.0], [0.0, 4.9, 0.0], [3.0, 4.0, 0.0], [0.0, 0.0, 4.0]])
    stick = rp.classify_stick(f, lam, mu=0.5)  # bound 5 N, slip within 2 % of it
    assert stick.tolist() == [True, False, False, True]


def test_the_orientation_quaternion_as_the_controller_takes_it() -> None:
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    for angle in (1e-3, 0.5, 3.0):
        R = pin.AngleAxis(angle, axis).toRotationMatrix()
        err = rp.orientation_error(R)
        assert err.eta >= 0.0  # sim.control.controller's side of the double cover
        assert err.angle == pytest.approx(angle, rel=1e-9)
        assert err.axis == pytest.approx(axis, abs=1e-9)
        assert abs(err.norm_drift) < 1e-14  # from a rotation matrix: rounding only
    # A matrix off SO(3) shows as norm drift (it is measured, not assumed).
    assert rp.orientation_error(1.01 * np.eye(3)).norm_drift > 1e-3


def test_a_free_hemisphere_run_shows_the_sign_its_controller_took() -> None:
    """quaternion_hemisphere = "free" from -3 rad: the controller takes eta < 0 (recorded), and
    the overlay says so: -q, the same rotation, the long way round (2 pi - 3 rad about -axis)."""
    axis = np.array([0.0, 0.0, 1.0])
    R = pin.AngleAxis(3.0, axis).toRotationMatrix()
    lab = rp.orientation_error(R, eta_used=0.07)
    assert not lab.negative and lab.eta == rp.orientation_error(R).eta > 0
    free = rp.orientation_error(R, eta_used=-0.07)
    assert free.negative and free.eta == pytest.approx(-lab.eta)
    assert free.angle == pytest.approx(2 * np.pi - 3.0, rel=1e-9)
    assert free.axis == pytest.approx(-axis, abs=1e-9)
    # ... read off the live run's recorded eta (the snapshot), as the replay reads its column
    live = LiveRun("sec5")
    free_run = with_overrides(live.preset, {"k_eps": 1.0})
    live.apply(replace(free_run, orientation_error0=-3.0, quaternion_hemisphere="free"))
    live.advance(10)
    snap = make_snapshot(live, seq=1, status="paused", speed=1.0, rate=None)
    assert snap.eta_used is not None and snap.eta_used < 0
    assert rp.orientation_error(snap.R_d.T @ snap.R_n, snap.eta_used).negative
    live.apply(replace(free_run, orientation_error0=-3.0))  # the lab's rule: eta >= 0
    live.advance(10)
    snap = make_snapshot(live, seq=2, status="paused", speed=1.0, rate=None)
    assert snap.eta_used is not None and snap.eta_used > 0
    assert not rp.orientation_error(snap.R_d.T @ snap.R_n, snap.eta_used).negative


def _stored(store: RunStore, **overrides: object) -> str:
    preset = with_overrides(PRESETS["exp2"], {"duration": 0.5, **overrides})
    trace = run_headless(preset)
    run_id = store.create(preset.name, "paper", {"duration": 0.5, **overrides})
    store.save_trace(run_id, trace)
    store.update(run_id, status="done", events=events_json(trace))
    return run_id


def test_a_comparison_overlays_b_on_a_s_time_and_takes_the_difference(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    a_id = _stored(store)
    b_id = _stored(store, friction="none", T=0.005)  # another time base
    a, b = rp.load_run(store, a_id), rp.load_run(store, b_id)
    assert a.mu_at(0.1) == pytest.approx(0.02) and b.mu_at(0.1) is None
    cmp = rp.Comparison(a, b)
    lam_b = cmp.b_on_a("lambda")
    assert lam_b.shape == a.t.shape
    k = 20
    assert lam_b[k] == pytest.approx(np.interp(a.t[k], b.t, b.series["lambda"]))
    assert cmp.difference_of("lambda")[k] == pytest.approx(a.series["lambda"][k] - lam_b[k])
    plots = cmp.plots(0.3)
    force = plots[0]
    # t, a's and b's series, one series of marks per kind of change, the cursor
    assert force.kinds == ("a", "a", "b", "b") and len(force.arrays()) == 1 + 4 + 4 + 1
    assert force.x[force.cursor_index] == pytest.approx(0.3, abs=0.011)
    cursor = force.cursor()
    assert np.isfinite(cursor).sum() == 1 and np.isfinite(cursor[force.cursor_index])
    diff = rp.Comparison(a, b, difference=True).plots(0.3)[0]
    assert diff.kinds == ("diff", "diff")
    # The frame: a's arm at the nearest sample, b's as the ghost at the same time.
    frame = cmp.frame(0.3)
    assert frame.t == pytest.approx(a.t[rp.nearest_index(a.t, 0.3)])
    expected = A465().link_poses(a.data["q"][frame.index])
    assert frame.pose.link_poses["link6"] == pytest.approx(expected["link6"])
    assert frame.ghost_poses is not None
    kb = rp.nearest_index(b.t, 0.3)
    assert frame.ghost_poses["link6"] == pytest.approx(A465().link_poses(b.data["q"][kb])["link6"])
    assert frame.pose.stick is not None and set(np.unique(frame.pose.stick)) <= {0, 1}
    assert rp.Comparison(a).frame(0.3).ghost_poses is None


def test_a_run_still_saving_cannot_be_replayed(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    run_id = store.create("exp2", "paper", {})
    with pytest.raises(rp.ReplayError, match="queued|running"):
        rp.load_run(store, run_id)
    with pytest.raises(rp.ReplayError, match="no run"):
        rp.load_run(store, "nope")


def test_the_replay_clock_plays_pauses_seeks_and_stops_at_the_end() -> None:
    now = [100.0]
    clock = rp.ReplayClock(2.0, clock=lambda: now[0])
    clock.seek(0.5)
    assert clock.t == 0.5 and not clock.playing
    clock.set_speed(2.0)
    clock.play()
    now[0] += 0.25
    assert clock.t == pytest.approx(1.0)
    clock.pause()
    now[0] += 5.0
    assert clock.t == pytest.approx(1.0)
    clock.play()
    now[0] += 5.0
    assert clock.t == 2.0 and not clock.playing  # stopped at the end
    clock.play()  # from the start again
    assert clock.t == 0.0 and clock.playing


# --- lecture mode -----------------------------------------------------------------------------
def test_lecture_mode_refuses_a_viewers_controls_and_takes_the_teachers(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Two real viser clients on one lecture: what a page sends is refused unless the page gave
    the teacher token (a viewer's page could send a click on a disabled button anyway)."""
    caplog.set_level(logging.DEBUG)
    token = "a-teacher-token-42"
    lab = Lab(RunExecutor(RunStore(tmp_path)), lecture=True, teacher_token=token)
    clients = []
    try:
        clients = [RawClient(f"ws://127.0.0.1:{lab.port}") for _ in range(2)]
        wait_for(lambda: lab.session_count == 2)
        viewer, teacher = (lab.sessions[cid] for cid in sorted(lab.sessions))
        assert viewer.live is teacher.live  # one shared loop
        assert list(lab.snapshots()) == [0]  # shown once
        assert viewer.panel.play.disabled and teacher.panel.play.disabled
        assert viewer.panel.gain_slider["xi1"].disabled

        clients[0].click(viewer.panel.play)
        clients[0].update(viewer.panel.gain_slider["xi1"], value=1.5)
        wait_for(lambda: "only the teacher" in viewer.panel.lecture_md.content)
        time.sleep(0.5)  # the worker would have taken a posted message by now
        snap = lab.snapshots()[0]
        assert snap is not None and snap.status == "paused" and snap.t == 0.0
        assert [e.kind for e in viewer.live.events] == ["load"]  # nothing reached the loop

        clients[0].update(viewer.panel.token, value="not-it")
        clients[0].click(viewer.panel.token_submit)
        wait_for(lambda: "not the teacher token" in viewer.panel.lecture_md.content)
        assert viewer.panel.play.disabled

        clients[1].update(teacher.panel.token, value=token)
        wait_for(lambda: teacher.panel.token is not None and teacher.panel.token.value == token)
        assert teacher.panel.play.disabled  # typing alone does nothing
        clients[1].click(teacher.panel.token_submit)
        wait_for(lambda: not teacher.panel.play.disabled)
        assert teacher.panel.token.value == ""  # the token does not stay in the page
        assert not teacher.panel.teacher_folder.visible and viewer.panel.teacher_folder.visible
        assert viewer.panel.play.disabled  # the other page is still a viewer
        clients[1].click(teacher.panel.play)
        wait_for(lambda: (s := lab.snapshots()[0]) is not None and s.t > 0.05)
        clients[0].click(viewer.panel.pause)  # still refused
        time.sleep(0.5)
        snap = lab.snapshots()[0]
        assert snap is not None and snap.status == "playing"
        # Both pages show the shared run; a viewer can still open replays of its own.
        assert viewer.panel.snap is not None and teacher.panel.snap is not None
        assert viewer.replay.active is False and not viewer.replay.load.disabled
    finally:
        for c in clients:
            c.close()
        lab.stop()
    assert token not in caplog.text


def test_the_clients_share_a_budget_of_display_frames(tmp_path: Path) -> None:
    """Sandbox: up to four sessions see every frame; beyond, they share FRAME_BUDGET (a frame
    costs milliseconds of Python under the GIL the loops need), down to SANDBOX_MIN_HZ; the
    workers publish only as often as their frames are shown. A closed tab gives its share back."""
    assert shared_display_hz(1) == DISPLAY_HZ and shared_display_hz(4) == DISPLAY_HZ
    assert shared_display_hz(30, SANDBOX_MIN_HZ) == pytest.approx(FRAME_BUDGET / 30)
    assert shared_display_hz(1000, SANDBOX_MIN_HZ) == SANDBOX_MIN_HZ
    lab = Lab(RunExecutor(RunStore(tmp_path)))
    clients = []
    try:
        clients = [RawClient(f"ws://127.0.0.1:{lab.port}") for _ in range(6)]
        wait_for(lambda: lab.session_count == 6, timeout=60.0)
        wait_for(lambda: all(s.publisher.hz == FRAME_BUDGET / 6 for s in lab.sessions.values()))
        assert all(s.worker.publish_hz == FRAME_BUDGET / 6 for s in lab.sessions.values())
        for c in clients[:3]:
            c.close()
        wait_for(lambda: lab.session_count == 3)
        wait_for(lambda: all(s.publisher.hz == DISPLAY_HZ for s in lab.sessions.values()))
        assert all(s.worker.publish_hz == DISPLAY_HZ for s in lab.sessions.values())
    finally:
        for c in clients[3:]:
            c.close()
        lab.stop()


def test_a_lab_process_shares_its_part_of_the_pools_frames(tmp_path: Path) -> None:
    """A pool's processes share POOL_FRAME_BUDGET (each its part), not FRAME_BUDGET each."""
    settings = LabSettings(str(tmp_path), 1, 10.0, None)
    assert settings.frame_budget == FRAME_BUDGET  # one process: its own budget
    part = replace(settings, frame_budget=POOL_FRAME_BUDGET / 4)
    lab = part.build(RunExecutor(RunStore(tmp_path)))
    clients = []
    try:
        clients = [RawClient(f"ws://127.0.0.1:{lab.port}") for _ in range(6)]
        wait_for(lambda: lab.session_count == 6, timeout=60.0)
        # no thread per session: each loop and each frame is a turn of the display's one thread
        workers = [s.worker for s in lab.sessions.values()]
        assert all(w.display is DISPLAY and w.is_alive() for w in workers)
        assert not any(threading.Thread.is_alive(w) for w in workers)
        wait_for(lambda: all(w.samples_done >= 0 and w.slot.latest() is not None for w in workers))
        hz = shared_display_hz(6, SANDBOX_MIN_HZ, POOL_FRAME_BUDGET / 4)
        assert hz < shared_display_hz(6, SANDBOX_MIN_HZ)
        wait_for(lambda: all(s.publisher.hz == hz for s in lab.sessions.values()))
    finally:
        for c in clients:
            c.close()
        lab.stop()


def test_a_stored_run_is_named_and_deleted_from_the_lab(tmp_path: Path) -> None:
    """The Replay & compare folder renames the chosen run (the store's rules: a refused name
    keeps the old one) and deletes it on a second press of Delete, through a real client whose
    run it is (another's is refused: tests/test_hostile.py)."""
    store = RunStore(tmp_path)
    executor = RunExecutor(store)
    live = LiveRun("exp1")
    live.advance(3)
    owner = "0123456789abcdef"  # the identity the relay hands over (app.web.guard's cookie)
    run_id = executor.save_live(live.trace(), owner=owner)
    wait_for(lambda: store.get(run_id).status == "done")  # type: ignore[union-attr]
    lab = Lab(executor)
    client = None
    try:
        lab.expect("the-ticket", owner, "127.0.0.1", False)  # as app.web.relay does
        client = RawClient(f"ws://127.0.0.1:{lab.port}/?ticket=the-ticket")
        wait_for(lambda: lab.session_count == 1)
        replay = next(iter(lab.sessions.values())).replay
        replay.refresh_list()
        assert list(replay.runs.values()) == [run_id]
        client.update(replay.name, value="x" * 81)  # too long: refused, named as before
        wait_for(lambda: replay.name.value == "x" * 81)
        client.click(replay.rename)
        wait_for(lambda: "⚠" in replay.runs_msg.content)
        assert store.get(run_id).name == ""  # type: ignore[union-attr]
        client.update(replay.name, value="with friction")
        wait_for(lambda: replay.name.value == "with friction")
        client.click(replay.rename)
        wait_for(lambda: store.get(run_id).name == "with friction")  # type: ignore[union-attr]
        wait_for(lambda: "with friction" in replay.run.value)
        client.click(replay.delete)  # the first press only asks
        wait_for(lambda: "again" in replay.runs_msg.content)
        assert store.get(run_id) is not None
        client.click(replay.delete)
        wait_for(lambda: store.get(run_id) is None)  # the row first, then the directory
        wait_for(lambda: not store.run_dir(run_id).exists())
        wait_for(lambda: replay.runs == {})
    finally:
        if client is not None:
            client.close()
        lab.stop()


def test_a_lessons_comparison_opens_both_runs_in_the_replay(tmp_path: Path) -> None:
    """Lesson 1 compares exp2's run with exp1's: the lesson panel's on_compare hook opens the
    earlier run replayed with the later one overlaid, once both are written."""
    store = RunStore(tmp_path)
    executor = RunExecutor(store)
    ids = []
    for name in ("exp1", "exp2"):
        live = LiveRun(name)
        live.advance(3)
        ids.append(executor.save_live(live.trace()))
    lab = Lab(executor)
    client = None
    try:
        client = RawClient(f"ws://127.0.0.1:{lab.port}")
        wait_for(lambda: lab.session_count == 1)
        session = next(iter(lab.sessions.values()))
        assert session.lesson_panel.on_compare is not None
        session.lesson_panel.on_compare(ids[0], ids[1])
        wait_for(lambda: session.replay.comparison is not None)
        comparison = session.replay.comparison
        assert comparison is not None and comparison.b is not None
        assert (comparison.a.run_id, comparison.b.run_id) == (ids[0], ids[1])
        assert session.replay.runs[session.replay.compare.value] == ids[1]
    finally:
        if client is not None:
            client.close()
        lab.stop()


def test_lecture_mode_needs_a_token() -> None:
    with pytest.raises(ValueError, match="token"):
        Lab(lecture=True, teacher_token="")


# --- overlays ---------------------------------------------------------------------------------
def test_snapshots_carry_the_contact_friction_and_its_stick_slip() -> None:
    live = LiveRun("exp2")  # Coulomb, mu = 0.02 (Fig. 3a)
    live.advance(50)
    snap = make_snapshot(live, seq=1, status="paused", speed=1.0, rate=None)
    assert snap.mu == pytest.approx(0.02)
    assert snap.f_f.shape == (3,) and np.all(np.isfinite(snap.f_f))
    stick = snap.window.stick
    assert stick is not None and len(stick) == len(snap.window.t)
    d, k = live.recorder.data, live.recorder.k
    expected = rp.classify_stick(d["f_f"][:k], d["lambda"][:k], 0.02)
    shown = np.searchsorted(d["t"][:k], snap.window.t)  # the samples the window shows
    assert d["t"][shown] == pytest.approx(snap.window.t)
    assert stick.tolist() == expected[shown].astype(int).tolist()
    live.apply(replace(live.preset, friction=NoFriction()))
    snap = make_snapshot(live, seq=2, status="paused", speed=1.0, rate=None)
    assert snap.mu is None and snap.window.stick is None  # no cone without Coulomb friction


def test_the_cone_and_the_stick_slip_trail() -> None:
    from app.ui.scene import rotation_z_to, split_trail, unit_cone

    for n in ([0.0, 0.0, 1.0], [1.0, 2.0, -2.0], [0.0, 0.0, -1.0]):
        q = rotation_z_to(np.array(n))
        R = pin.Quaternion(q[0], q[1], q[2], q[3]).toRotationMatrix()
        assert R[:, 2] == pytest.approx(np.array(n) / np.linalg.norm(n), abs=1e-12)
    vertices, faces = unit_cone(16)
    assert vertices[0] == pytest.approx([0.0, 0.0, 0.0])  # the apex at the contact
    rim = vertices[1:]
    assert np.hypot(rim[:, 0], rim[:, 1]) == pytest.approx(np.ones(16))  # radius 1 at height 1:
    assert rim[:, 2] == pytest.approx(-np.ones(16))  # scaled (mu h, mu h, h): half-angle atan mu
    assert faces.shape == (16, 3)
    points = np.arange(12.0).reshape(4, 3)
    stick, slip = split_trail(points, np.array([1, 1, 0, -1]), 5)  # 3 segments, 2 collapsed

    def drawn(segs: np.ndarray) -> list[bool]:
        return [bool(np.any(seg[0] != seg[1])) for seg in segs]

    assert drawn(stick) == [True, False, False, False, False]  # segment 0: points 0-1 stick
    assert drawn(slip) == [False, True, False, False, False]  # 1-2 slip; 2-3: no cone


def test_a_tab_closed_while_its_session_starts_leaves_no_session(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Under load a session takes seconds to build; a tab closed meanwhile must not leave it
    behind (it held a place of the lab for ever: the lab-full test saw 1 session after all
    closed). The disconnect is made to arrive while the real Session is being built."""
    from app.lab import viser_lab

    built = threading.Event()
    real_session = viser_lab.Session

    def session_then_tab_closes(client: Any, *args: Any, **kwargs: Any) -> Any:
        session = real_session(client, *args, **kwargs)
        lab._disconnect(client)  # viser's disconnect callback, before _connect registers it
        built.set()
        return session

    monkeypatch.setattr(viser_lab, "Session", session_then_tab_closes)
    lab = Lab(RunExecutor(RunStore(tmp_path)))
    client = None
    try:
        client = RawClient(f"ws://127.0.0.1:{lab.port}")
        wait_for(built.is_set, timeout=60.0)
        wait_for(lambda: not lab._starting_ids and lab._starting == 0)
        assert lab.session_count == 0 and not lab._gone
    finally:
        if client is not None:
            client.close()
        lab.stop()


def test_a_change_before_the_first_sample_starts_the_run_from_the_new_settings() -> None:
    """exp5's start is on its dish, 3.8 mm off the flat plane at A: switched to the plane at
    t = 0 the run must start on the plane (a new run), not on the dish with the plane in force
    (that left the surface by more than 1 mm at t = 0.01 s)."""
    live = LiveRun("exp5")
    assert live.change({"surface": "plane", "surface_model": "flat"})  # a new run at t = 0
    assert live.timeline.initial.surface == live.settings.surface
    assert live.advance(100) == 100 and abs(live.engine.plant_state().phi) < 1e-9
    live.change({"k_beta": 10.0})  # after the first sample: from the next sample on
    assert live.t == pytest.approx(1.0) and live.timeline.changes[-1].t == pytest.approx(1.0)
