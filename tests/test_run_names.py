"""Runs named for people: a default name from what defines the run (its timeline), used by the
Replay list, the legends and the API, and a list filtered by preset and name."""

from __future__ import annotations

from pathlib import Path

from app.lab.live import LiveRun
from app.runs.jobs import RunExecutor
from app.runs.replay import list_label
from app.runs.store import RunStore, changed_text, run_label, run_summary
from sim.experiments import PRESETS, with_overrides
from sim.spec import Timeline, diff
from tests.waiting import wait_for


class _Record:
    """What run_summary reads of a stored run: its preset, controller and timeline."""

    def __init__(self, timeline: Timeline) -> None:
        self._timeline = timeline
        self.preset = timeline.initial.name
        self.controller = timeline.initial.controller
        self.name = ""
        self.status = "queued"  # not done: run_summary decodes it each time
        self.id, self.created, self.finished = "0123456789ab", 0.0, None

    def timeline(self) -> Timeline:
        return self._timeline


def test_a_run_is_named_by_its_preset_gains_and_changes_in_time() -> None:
    exp1 = PRESETS["exp1"]
    coulomb = with_overrides(exp1, {"friction": "coulomb", "mu": 0.2})
    timeline = Timeline(exp1).then(2.91, coulomb)
    assert run_summary(_Record(timeline)) == "exp1 · printed gains · coulomb μ 0.2 at 2.91 s"  # type: ignore[arg-type]
    # what differs at t = 0 from the preset, in the paper's notation, and the lab's gain set
    tuned = with_overrides(PRESETS["exp2"], {"gains": "lab", "k_beta": 0.02, "T": 0.001})
    later = with_overrides(tuned, {"friction": "none"})
    name = run_summary(_Record(Timeline(tuned).then(1.5, later)))  # type: ignore[arg-type]
    assert name == "exp2 · lab gains · K_β 0.02, T 0.001 s · no friction at 1.5 s"
    # a baseline controller is named; the duration that follows the surface's path is not
    other = with_overrides(PRESETS["sec5"], {"controller": "ref10", "surface": "plane"})
    assert run_summary(_Record(Timeline(other))) == "sec5 · printed gains · ref10 · surface plane"  # type: ignore[arg-type]


def test_a_done_runs_summary_is_decoded_once() -> None:
    """A run list names 50 runs a refresh: a done run's timeline (which never changes) is decoded
    the first time only; one not done yet each time (its events may still come)."""
    calls = []

    class Counted(_Record):
        def timeline(self) -> Timeline:
            calls.append(self.status)
            return super().timeline()

    rec = Counted(Timeline(PRESETS["exp3"]))
    assert run_summary(rec) == run_summary(rec) == "exp3 · printed gains"  # type: ignore[arg-type]
    assert calls == ["queued", "queued"]
    rec.status, rec.id, rec.finished = "done", "ba9876543210", 1.0e9
    assert run_summary(rec) == run_summary(rec) == "exp3 · printed gains"  # type: ignore[arg-type]
    assert calls == ["queued", "queued", "done"]


def test_a_change_reads_in_the_papers_notation() -> None:
    exp1 = PRESETS["exp1"]
    gains = with_overrides(exp1, {"xi1": 5.0, "k_gamma": 0.1, "lambda_z": 30.0})
    assert changed_text(diff(exp1, gains)) == "Λ_z 30, K_γ 0.1, ξ₁ 5"


def test_stored_runs_are_listed_and_labelled_by_their_names(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    executor = RunExecutor(store)
    live = LiveRun("exp1")
    live.advance(2)
    live.apply(with_overrides(live.settings, {"friction": "coulomb", "mu": 0.2}))
    live.advance(2)
    run_id = executor.save_live(live.trace())
    wait_for(lambda: store.get(run_id).status == "done")  # type: ignore[union-attr]
    rec = store.get(run_id)
    assert rec is not None
    t = 2 * PRESETS["exp1"].T
    assert run_label(rec) == f"exp1 · printed gains · coulomb μ 0.2 at {t:.3g} s"
    listed = list_label(rec)
    assert listed.startswith(run_label(rec) + " · ") and listed.endswith(f" · {run_id}")
    store.rename(run_id, "my first run")
    renamed = store.get(run_id)
    assert renamed is not None and run_label(renamed) == "my first run"
    assert list_label(renamed).startswith("my first run · ")


def test_the_replay_list_is_filtered_by_preset_and_name(tmp_path: Path) -> None:
    from app.lab.viser_lab import Lab
    from tests.browser.raw_client import RawClient

    store = RunStore(tmp_path)
    executor = RunExecutor(store)
    ids = {}
    for preset in ("exp1", "exp2", "exp1"):
        live = LiveRun(preset)
        live.advance(2)
        ids[executor.save_live(live.trace())] = preset
    for run_id in ids:
        wait_for(lambda run_id=run_id: store.get(run_id).status == "done")  # type: ignore[union-attr,misc]
    named = next(iter(ids))
    store.rename(named, "Sliding on the 45° plane")
    lab = Lab(executor)
    client = None
    try:
        client = RawClient(f"ws://127.0.0.1:{lab.port}")
        wait_for(lambda: lab.session_count == 1)
        replay = next(iter(lab.sessions.values())).replay
        wait_for(lambda: len(replay.runs) == 3)
        client.update(replay.filter, value="EXP2")  # by preset, case ignored
        wait_for(lambda: list(replay.runs.values()) == [i for i, p in ids.items() if p == "exp2"])
        client.update(replay.filter, value="45° plane")  # by a word of a name
        wait_for(lambda: list(replay.runs.values()) == [named])
        client.update(replay.filter, value="nothing like it")
        wait_for(lambda: replay.runs == {})
        assert replay.run.options == ("(no stored run matches the filter)",)
        client.update(replay.filter, value="")
        wait_for(lambda: len(replay.runs) == 3)
    finally:
        if client is not None:
            client.close()
        lab.stop()


def test_the_api_gives_each_run_its_label(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from app.web.server import create_app

    app = create_app(tmp_path, lab=False, rate_per_s=1e6)
    with TestClient(app, base_url="http://localhost") as c:
        made = c.post("/api/runs", json={"preset": "exp2", "set": {"duration": 0.05, "mu": 0.3}})
        assert made.status_code == 202, made.text
        url = made.json()["url"]
        wait_for(lambda: c.get(url).json()["status"] == "done")
        assert c.get(url).json()["label"] == "exp2 · printed gains · duration 0.05 s, μ 0.3"
        run_id = made.json()["id"]
        assert c.patch(url, json={"name": "short exp2"}).status_code == 200
        listed = {r["id"]: r["label"] for r in c.get("/api/runs").json()}
        assert listed[run_id] == "short exp2"
