"""Every reader and writer of a run goes through the one run model (sim.spec).

A live run with contact friction changed at t = 2.9 s, driven through the worker's messages as
the panel drives it, is saved, replayed, exported and bundled: each view shows the preset's
friction before 2.9 s and the new one from 2.9 s on, from the run's timeline (never from event
text), and the export states the real-time factor at which the run was played. The CLI's --set
and the API's body name the same settings and refuse with the same rules.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from fastapi import HTTPException

from app.cli import build_parser, main, parse_setting
from app.lab import messages as m
from app.lab.live import LiveRun
from app.lab.snapshot import SnapshotSlot
from app.lab.worker import Worker
from app.runs.bundle import bundle_file, read_bundle
from app.runs.export import run_json
from app.runs.jobs import RunExecutor
from app.runs.replay import load_run
from app.runs.store import RunRecord, RunStore
from app.web.api import validate_settings
from sim.experiments import PRESETS
from sim.model.friction import CoulombFriction
from sim.spec import SETTINGS, Timeline
from tests.waiting import wait_for

T2 = PRESETS["exp2"].T  # 10 ms
K_CHANGE = 290  # the friction changes at sample 290: t = 2.9 s


class Clock:
    """A wall clock the test moves by hand (the played real-time factor is then exact, to the
    microsecond each reading adds)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        self.now += 1e-6
        return self.now


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunStore, RunRecord, Worker]:
    """exp2 (polished rolling contact, mu = 0.02) played 1 s at exactly 1x, then stepped to
    2.9 s, then Coulomb friction mu = 0.3 injected and 0.2 s more: saved by the lab."""
    store = RunStore(tmp_path_factory.mktemp("store"))
    clock = Clock()
    inbox = m.Inbox()
    worker = Worker(
        LiveRun("exp2"), inbox, SnapshotSlot(), speed=1.0, on_save=RunExecutor(store).save_live,
        clock=clock,
    )  # fmt: skip
    live = worker.live
    inbox.post(m.Play())
    worker._apply(inbox.take())
    live.advance(100)  # 1 s of simulated time ...
    clock.now += 1.0  # ... in 1 s of wall time while playing: 1x
    inbox.post(m.Pause())
    inbox.post(m.Step(K_CHANGE - 100))
    inbox.change({"friction": "coulomb", "mu": 0.3})
    inbox.post(m.Step(20))
    inbox.post(m.SaveRun())
    worker._apply(inbox.take())
    assert worker.saved_run, worker.message
    wait_for(lambda: store.get(worker.saved_run).status == "done")  # type: ignore[union-attr]
    rec = store.get(worker.saved_run)
    assert rec is not None
    return store, rec, worker


def test_the_worker_logs_the_change_in_the_timeline_at_its_sample(
    live_run: tuple[RunStore, RunRecord, Worker],
) -> None:
    _, _, worker = live_run
    timeline = worker.live.timeline
    assert len(timeline.changes) == 1
    change = timeline.changes[0]
    assert change.t == pytest.approx(K_CHANGE * T2, abs=1e-12)
    assert change.fields == {"friction": CoulombFriction(mu=0.3)}
    assert timeline.settings_at(2.89).friction.name == "polished_rolling"
    assert timeline.settings_at(2.9).friction == CoulombFriction(mu=0.3)
    assert [mark.kind for mark in timeline.marks] == ["play", "pause"]


def test_the_store_keeps_the_timeline(live_run: tuple[RunStore, RunRecord, Worker]) -> None:
    _, rec, worker = live_run
    assert rec.timeline() == worker.live.timeline
    assert rec.initial.friction.name == "polished_rolling"  # t = 0, not what it ended on


def test_replay_takes_the_friction_from_the_timeline(
    live_run: tuple[RunStore, RunRecord, Worker],
) -> None:
    store, rec, _ = live_run
    run = load_run(store, rec.id)
    assert run.mu_at(1.0) == pytest.approx(0.02)  # Fig. 3a: polished, rolling ball
    assert run.mu_at(2.9) == pytest.approx(0.3)
    mu = run.mu_series()
    assert np.all(mu[run.t < 2.9 - 1e-9] == 0.02) and np.all(mu[run.t >= 2.9 - 1e-9] == 0.3)


def test_export_shows_the_change_at_its_time_and_the_pace_as_played(
    live_run: tuple[RunStore, RunRecord, Worker],
) -> None:
    store, rec, _ = live_run
    page = run_json(rec, store.load_arrays(rec.id), "a")
    # at t = 0: the preset as it is (the printed gains are the lab's default), nothing else
    assert page["settings"] == {}
    changes = [e for e in page["events"] if e["kind"] == "settings"]
    assert len(changes) == 1 and changes[0]["t"] == pytest.approx(2.9)
    assert "friction = coulomb (was polished_rolling)" in changes[0]["text"]
    assert "mu = 0.3 (was 0.02)" in changes[0]["text"]
    kinds = [e["kind"] for e in page["events"]]
    assert "plant" not in kinds and "gains" not in kinds  # not listed twice
    shown = {x["label"]: x["value"] for x in page["metrics"]}
    assert shown["real-time factor as played"] == "1"  # 1 s of run in 1 s of wall time
    computed = float(shown["computed at"])
    assert computed > 100.0  # the computation's speed (microseconds here), named as such


def test_a_bundle_carries_the_timeline_both_ways(
    live_run: tuple[RunStore, RunRecord, Worker],
) -> None:
    store, rec, _ = live_run
    back = read_bundle(bundle_file(store, rec)).record
    assert back.timeline() == rec.timeline()
    assert back.timeline().settings_at(2.95).friction == CoulombFriction(mu=0.3)


def test_an_older_bundle_without_a_timeline_is_still_read(tmp_path: Path) -> None:
    """Records made before the run model: a live one is its preset on its last surface."""
    rec = RunRecord(
        id="abc", source="live", preset="exp2", controller="paper",
        settings={"live": True, "duration": 10.0, "T": 0.01, "surface": "concave plate",
                  "friction": "coulomb"},
        status="done", progress=1.0, created=0.0, started=None, finished=None, metrics=None,
        events=[], error=None,
    )  # fmt: skip
    timeline = rec.timeline()
    assert timeline.changes == () and timeline.initial.name == "exp2"
    assert timeline.initial.surface.sag > 0  # type: ignore[attr-defined]
    api = RunRecord(**{**vars(rec), "source": "api", "settings": {"mu": 0.1, "duration": 0.5}})
    assert api.timeline().initial.friction.mu == 0.1  # type: ignore[attr-defined]


# --- the CLI and the API read the same table ---------------------------------------------------
def test_cli_set_names_the_settings_of_the_model(tmp_path: Path) -> None:
    assert parse_setting("mu=0.3") == ("mu", 0.3)
    assert parse_setting("friction=lugre") == ("friction", "lugre")
    assert parse_setting("Kp=1,2,3,4,5,6") == ("Kp", (1.0, 2.0, 3.0, 4.0, 5.0, 6.0))
    with pytest.raises(Exception, match="unknown setting 'colour'"):
        parse_setting("colour=red")
    assert build_parser().parse_args(["serve", "--lecture", "--teacher-token", "x"]).lecture
    out = tmp_path / "run"
    code = main(["run", "exp2", "--set", "duration=0.05", "--set", "force_noise=0",
                 "--controller", "ref10", "--out", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["metrics_version"] == 2.0 and metrics["samples"] == 5.0
    # mm, computed here from trace.csv: |dx_1..3| of eq. (12)
    rows = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    pos = np.sqrt(rows["dx1"] ** 2 + rows["dx2"] ** 2 + rows["dx3"] ** 2) * 1e3
    assert metrics["max_position_error"] == pytest.approx(float(np.max(pos)), rel=1e-9)
    assert main(["run", "exp2", "--set", "alpha=-1", "--out", str(out)]) == 2


def test_cli_settings_lists_the_whole_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["settings"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(SETTINGS)
    assert any(re.search(r"^alpha .*eq\. \(54\)", line) for line in lines)


def test_the_api_body_is_checked_by_the_same_rules() -> None:
    s = validate_settings(PRESETS["exp1"], {"controller": "ref10", "mu": 0.2})
    assert s.controller == "ref10" and s.friction.mu_c == 0.2  # type: ignore[attr-defined]
    with pytest.raises(HTTPException) as info:
        validate_settings(PRESETS["exp1"], {"force_noise": -1.0, "beta": 0.0})
    detail = info.value.detail
    fields = {d["loc"][-1]: d["msg"] for d in detail}  # type: ignore[union-attr]
    assert "force_noise >= 0" in fields["force_noise"] and "eq. (54)" in fields["beta"]
    assert Timeline(s).to_json()["initial"]["controller"] == "ref10"


# --- the panel: its forms come from the table and post one ChangeSettings ----------------------
def test_the_panels_forms_come_from_the_table_and_reach_the_run(tmp_path: Path) -> None:
    from app.lab.viser_lab import Lab
    from tests.browser.raw_client import RawClient

    lab = Lab(RunExecutor(RunStore(tmp_path)))
    client = None
    try:
        client = RawClient(f"ws://127.0.0.1:{lab.port}")
        wait_for(lambda: lab.session_count == 1)
        session = next(iter(lab.sessions.values()))
        panel = session.panel
        wait_for(lambda: panel.snap is not None)  # the first settings shown (they set the boxes)
        box = panel.sensor_box["force_noise"]
        assert box.label == "force noise [N]" and "eq." not in box.label
        assert "force_noise >= 0" in box.hint and "[N]" in box.hint  # the table's rule
        assert panel.f_b.label == "B_v [N s/m]" and "eq. (50)" in panel.f_b.hint
        client.update(box, value=0.25)
        wait_for(lambda: panel.sensor_box["force_noise"].value == 0.25)
        client.click(panel.sensor_apply)
        wait_for(lambda: session.live.timeline.initial.sensors.force_noise == 0.25)
        assert session.live.t == 0.0  # the run has not been played
        # the sensors' change leaves the Friction form as it is: an edit in progress there is
        # not overwritten by the next snapshot (it was, and this test then timed out under load)
        assert panel._shown_world.get("friction") is not None
        client.update(panel.f_mu, value=0.05)  # exp1's LuGre: mu is its mu_c
        wait_for(lambda: panel.f_mu.value == 0.05)
        client.click(panel.f_apply)
        wait_for(lambda: session.live.timeline.initial.friction.mu_c == 0.05)  # type: ignore[attr-defined]
        # before the first sample a change is the run's start (no change in its timeline)
        assert session.live.timeline.changes == ()
        assert session.live.timeline.initial.sensors.force_noise == 0.25
    finally:
        if client is not None:
            client.close()
        lab.stop()


def test_a_change_that_needs_a_new_run_restarts_it_and_a_refused_one_changes_nothing() -> None:
    inbox = m.Inbox()
    worker = Worker(LiveRun("exp2"), inbox, SnapshotSlot(), speed=None)
    inbox.post(m.Step(5))
    inbox.change({"kd": 50.0})
    inbox.change({"T": 0.005})  # one run, one T (Section 3): a new run at t = 0
    worker._apply(inbox.take())
    live = worker.live
    assert live.t == 0.0 and live.T == 0.005 and live.gains.kd == 50.0
    assert live.timeline.initial.T == 0.005 and live.timeline.changes == ()
    assert "T = 0.005 s" in worker.message and "restarts at t = 0" in worker.message
    before = live.settings
    inbox.change({"mu": 0.1, "alpha": -1.0})  # alpha breaks eq. (54): none of it is applied
    worker._apply(inbox.take())
    assert live.settings == before
    assert "alpha = -1.0 is not allowed" in worker.message and "kept" in worker.message
