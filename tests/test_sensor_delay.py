"""The sensor delay (sim/engine/sensors.py): q and lambda reach the controller d samples late.

The delay is a copy: what the controller receives at sample k is the measured value of sample
k - d, the same float, so the comparisons of received against measured values are exact (the
same arithmetic on the same values, no summation order involved). Kinematics computed here from
a received q use pinocchio, another code path: those comparisons have a tolerance.

The setting `sensor_delay` (sim.spec.SETTINGS) reaches the run from every reader: the CLI's
--set, the API's body, a lesson's set-up, the lab's Sensors form and a live change (from the
next sample, no restart); the timeline, the store, the bundle and the replay record it.

The physics: a transport delay adds phase lag; enough of it destabilises the closed loop.
Measured on this plant (`run(preset, sensor_delay=d)`, whole runs):
  exp1 (T = 10 ms, 10 s): d <= 2 (20 ms) finishes with max |Delta lambda| 4.3 N (d = 0), 4.8 N
    (d = 1), 6.4 N (d = 2); d = 3 (30 ms) rings up to 31 N and still finishes; d = 4 (40 ms)
    grows to 522 N and diverges at 5.73 s, d = 5 at 1.69 s, d = 8 at 0.99 s.
  sec5 (T = 0.1 ms, 8 s, gains of Section 5): d <= 2 (0.2 ms) finishes; d = 3 (0.3 ms)
    diverges at 4.86 s (|Delta lambda| growing 1.2 -> 4 N from 1 s to 4.8 s, then V6
    saturates), d = 4 at 1.25 s.
The threshold: exp1 between 2 and 4 samples (20-40 ms), sec5 between 2 and 3 samples (0.2-0.3
ms); the high gains of Section 5 leave far less room for delay.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from app.cli import main
from app.lab import messages as m
from app.lab.live import LiveRun
from app.lab.snapshot import SnapshotSlot
from app.lab.worker import Worker
from app.lessons.lesson import LessonError, load_lesson
from app.runs.bundle import bundle_file, read_bundle
from app.runs.jobs import RunExecutor
from app.runs.replay import load_run
from app.runs.store import RunStore
from app.ui.panel import SENSOR_SETTINGS
from sim.engine.loop import Engine
from sim.engine.runner import run
from sim.engine.sensors import DELAY_MAX, SensorError, Sensors
from sim.engine.trace import Recorder
from sim.experiments import PRESETS, get_preset, with_overrides
from sim.model.robot import A465
from sim.spec import SETTINGS, SettingError, Timeline, diff, from_json, to_json
from tests.serving import running_server
from tests.test_lessons import GOOD, write


@pytest.fixture(scope="module")
def exp2() -> Any:
    return with_overrides(get_preset("exp2"), {"duration": 0.6})


def stepped(settings: Any, n: int, changes: dict[int, Any] | None = None) -> Any:
    """The engine stepped one sample at a time: its trace, and the plant's true (q, lambda) at
    each sample (what the sensors read there). `changes`: sample -> settings applied before it."""
    e = Engine(settings)
    rec = Recorder(n)
    q, lam = [], []
    for k in range(n):
        if changes and k in changes:
            e.apply(changes[k])
        state = e.plant_state()
        q.append(state.q)
        lam.append(state.lam)
        e.advance(1, rec)
    return rec.trimmed(), np.array(q), np.array(lam)


# --- the sensors alone: a copy of the measurement d samples earlier ---------------------------
def test_the_delayed_measurement_is_the_undelayed_one_d_samples_earlier() -> None:
    """Quantisation, noise and filter act first, the delay last (on the wire): the delayed
    sensors report exactly what the undelayed ones reported d samples earlier; before that, the
    first measurement (the ring is filled with it at t = 0)."""
    rng = np.random.default_rng(3)
    n, d, T = 40, 3, 0.01
    q = 0.3 + np.cumsum(rng.normal(0.0, 1e-3, (n, 6)), axis=0)
    lam = 20.0 + np.cumsum(rng.normal(0.0, 0.5, n))
    base = Sensors(encoder_resolution=1e-4, force_noise=0.2, force_filter=0.02, seed=5)
    late = replace(base, delay=d)
    mem_a, mem_b = base.start(), late.start()
    now = [base.measure(mem_a, q[k], lam[k], T) for k in range(n)]
    got = [late.measure(mem_b, q[k], lam[k], T) for k in range(n)]
    for k in range(n):
        qm, lm = now[max(k - d, 0)]
        np.testing.assert_array_equal(got[k][0], qm, err_msg=f"q at sample {k}")
        assert got[k][1] == lm, k
    # the models really acted (quantised q, a noisy filtered force), and d = 0 is no delay
    assert np.abs(now[5][0] - q[5]).max() > 0.0 and now[5][1] != lam[5]
    assert Sensors().is_ideal and not Sensors(delay=1).is_ideal


def test_a_delay_out_of_its_range_is_refused_naming_the_field() -> None:
    for bad in (-1, DELAY_MAX + 1, 1.5, True):
        with pytest.raises(SensorError, match="delay"):
            Sensors(delay=bad)  # type: ignore[arg-type]
        with pytest.raises(SettingError, match="sensor_delay"):
            with_overrides(PRESETS["exp1"], {"sensor_delay": bad})
    assert "[samples]" in SETTINGS["sensor_delay"].rule
    assert with_overrides(PRESETS["exp1"], {"sensor_delay": 4.0}).sensors.delay == 4


# --- in the engine ----------------------------------------------------------------------------
def test_the_controller_receives_the_plants_state_of_d_samples_earlier(exp2: Any) -> None:
    """With ideal sensors and d = 4, the controller's lambda at sample k is the plant's lambda
    at sample k - d (exactly), and its x the kinematics of q(k - d) (pinocchio, 1e-12 m)."""
    d, n = 4, 40
    data, q, lam = stepped(with_overrides(exp2, {"sensor_delay": d}), n)
    received = data["lambda"]
    for k in range(n):
        assert received[k] == lam[max(k - d, 0)], k
    robot = A465(parameters="printed")  # the kinematics the controller knows (same in any set)
    for k in (0, d, d + 1, n - 1):
        p = robot.fk(q[max(k - d, 0)])[:3, 3]
        np.testing.assert_allclose(data["p"][k], p, rtol=0, atol=1e-12, err_msg=str(k))
    assert np.ptp(lam[:10]) > 0.0  # the plant moved: the delay is visible


def test_no_delay_is_the_run_as_before(exp2: Any) -> None:
    """d = 0: the controller receives its own sample's q and lambda (exactly; x within 1e-12 m),
    which is what it received before the delay existed; the default is d = 0."""
    assert get_preset("exp2").sensors.delay == 0
    assert diff(exp2, with_overrides(exp2, {"sensor_delay": 0})) == {}
    n = 30
    data, q, lam = stepped(exp2, n)
    np.testing.assert_array_equal(data["lambda"], lam)
    robot = A465(parameters="printed")
    for k in (0, 1, n - 1):
        np.testing.assert_allclose(data["p"][k], robot.fk(q[k])[:3, 3], rtol=0, atol=1e-12)
    # the whole run with the delay set to 0 through the table is the default run, to 1e-12
    a, b = run(exp2), run(with_overrides(exp2, {"sensor_delay": 0}))
    for key in ("lambda", "V", "q"):
        np.testing.assert_allclose(a.data[key], b.data[key], rtol=0, atol=1e-12, err_msg=key)


def test_a_mid_run_change_of_the_delay_keeps_the_ring(exp2: Any) -> None:
    """0 -> 3 at sample 10: samples 10..12 hold the last sample delivered (lambda of 9), then
    sample 13 receives lambda(10); 3 -> 1 at sample 25: sample 25 receives lambda(24)."""
    three = with_overrides(exp2, {"sensor_delay": 3})
    one = with_overrides(exp2, {"sensor_delay": 1})
    data, _, lam = stepped(exp2, 40, {10: three, 25: one})
    received = data["lambda"]
    expected = [lam[k] for k in range(10)] + [lam[9]] * 3
    expected += [lam[k - 3] for k in range(13, 25)] + [lam[k - 1] for k in range(25, 40)]
    np.testing.assert_array_equal(received, expected)


# --- the physics: enough delay destabilises a stable loop --------------------------------------
def test_enough_delay_destabilises_exp1_and_sec5() -> None:
    """The thresholds of the module docstring: exp1 finishes its 10 s with d = 2 within twice
    d = 0's force error and diverges with d = 5, its force error growing first; sec5 finishes its
    8 s with d = 2 and diverges with d = 4."""
    ok0, ok2 = run("exp1"), run("exp1", sensor_delay=2)
    bad = run("exp1", sensor_delay=5)
    err = {name: np.abs(t.data["lambda"] - t.data["lambda_d"]) for name, t in
           (("0", ok0), ("2", ok2), ("5", bad))}  # fmt: skip
    assert ok0.status == ok2.status == "finished"
    assert err["2"].max() < 2.0 * err["0"].max() < 10.0
    assert bad.status == "diverged" and bad.data["t"][-1] < 3.0
    t = bad.data["t"]
    assert err["5"][t >= 1.0].max() > 5.0 * err["5"][t < 1.0].max()  # it grew
    assert run("sec5", sensor_delay=2).status == "finished"
    assert run("sec5", sensor_delay=4).status == "diverged"


# --- every reader of the setting --------------------------------------------------------------
def test_the_cli_sets_the_delay(tmp_path: Path) -> None:
    """`forcelab run exp1 --set sensor_delay=3 --set duration=0.5`: the trace is the delayed
    run's (not the undelayed one's); an out-of-range delay is refused (exit code 2)."""
    out = tmp_path / "run"
    args = ["run", "exp1", "--set", "sensor_delay=3", "--set", "duration=0.5"]
    assert main([*args, "--out", str(out), "--quiet"]) == 0
    rows = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    delayed = run("exp1", duration=0.5, sensor_delay=3).data["lambda"]
    plain = run("exp1", duration=0.5).data["lambda"]
    np.testing.assert_allclose(rows["lambda"], delayed, rtol=1e-9)  # 10 digits in the CSV
    assert np.abs(rows["lambda"] - plain).max() > 1e-3
    assert np.all(rows["lambda"][:4] == rows["lambda"][0])  # samples 0..3 receive sample 0
    assert main(["run", "exp1", "--set", "sensor_delay=51", "--out", str(tmp_path / "x")]) == 2


@pytest.fixture(scope="module")
def http(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    data = tmp_path_factory.mktemp("forcelab-delay")
    with (
        running_server(data, ("--max-runs", "1")) as url,
        httpx.Client(base_url=url, timeout=30.0) as client,
    ):
        yield client


def test_the_api_takes_the_delay(http: httpx.Client) -> None:
    """POST /api/runs with set.sensor_delay: the stored run's timeline holds it and its trace is
    the delayed run's; a delay out of range is 422 naming the field."""
    body = {"preset": "exp1", "set": {"sensor_delay": 3, "duration": 0.2}}
    r = http.post("/api/runs", json=body)
    assert r.status_code == 202, r.text
    rid = r.json()["id"]
    deadline = time.monotonic() + 120.0
    while (info := http.get(f"/api/runs/{rid}").json())["status"] in ("queued", "running"):
        assert time.monotonic() < deadline, info
        time.sleep(0.2)
    assert info["status"] == "done", info
    csv = http.get(f"/api/runs/{rid}/trace.csv").text.strip().splitlines()
    col = csv[0].split(",").index("lambda")
    got = np.array([float(row.split(",")[col]) for row in csv[1:]])
    np.testing.assert_allclose(got, run("exp1", duration=0.2, sensor_delay=3).data["lambda"],
                               rtol=1e-9)  # fmt: skip
    bad = http.post("/api/runs", json={"preset": "exp1", "set": {"sensor_delay": -1}})
    assert bad.status_code == 422
    hit = [d for d in bad.json()["detail"] if d["loc"][-1] == "sensor_delay"]
    assert hit and "sensor_delay >= 0" in hit[0]["msg"], bad.json()


def test_a_lesson_setup_takes_the_delay(tmp_path: Path) -> None:
    text = GOOD.replace('preset = "exp2"', 'preset = "exp2"\nsensor_delay = 2', 1)
    assert text != GOOD
    setup = load_lesson(write(tmp_path, text)).steps[0].setup
    assert setup is not None and setup.settings().sensors.delay == 2
    change = setup.messages()[1].settings  # type: ignore[union-attr]
    assert change["sensor_delay"] == 2  # the lab's own ChangeSettings
    bad = GOOD.replace('preset = "exp2"', 'preset = "exp2"\nsensor_delay = 99', 1)
    with pytest.raises(LessonError, match=r"setup.sensor_delay"):
        load_lesson(write(tmp_path, bad))


def test_a_live_change_of_the_delay_takes_effect_without_restart_and_is_recorded(
    tmp_path: Path,
) -> None:
    """LiveRun.apply with sensor_delay = 3 at sample 10: no restart, the next samples hold the
    last lambda delivered; the worker's ChangeSettings does the same; the timeline, the store,
    the bundle and the replay say which delay was in force when."""
    live = LiveRun("exp2")
    live.advance(10)
    assert live.apply(with_overrides(live.preset, {"sensor_delay": 3})) is False
    assert live.t == pytest.approx(10 * live.preset.T) and live.engine.settings.sensors.delay == 3
    live.advance(5)
    lam = live.recorder.trimmed()["lambda"]
    assert np.all(lam[9:13] == lam[9]) and lam[13] != lam[12]

    store = RunStore(tmp_path)
    inbox = m.Inbox()
    worker = Worker(LiveRun("exp2"), inbox, SnapshotSlot(), on_save=RunExecutor(store).save_live)
    inbox.post(m.Step(20))
    inbox.change({"sensor_delay": 4})
    inbox.post(m.Step(10))
    inbox.post(m.SaveRun())
    worker._apply(inbox.take())
    timeline = worker.live.timeline
    t_change = 20 * PRESETS["exp2"].T
    assert [c.t for c in timeline.changes] == [pytest.approx(t_change, abs=1e-12)]
    assert timeline.settings_at(t_change - 1e-3).sensors.delay == 0
    assert timeline.settings_at(t_change).sensors.delay == 4
    assert Timeline.from_json(json.loads(json.dumps(timeline.to_json()))) == timeline
    assert worker.live.t == pytest.approx(30 * PRESETS["exp2"].T)  # not restarted
    assert worker.saved_run, worker.message
    deadline = time.monotonic() + 60.0
    while (rec := store.get(worker.saved_run)) is not None and rec.status != "done":
        assert time.monotonic() < deadline and rec.status != "failed", rec
        time.sleep(0.05)
    assert rec is not None and rec.timeline() == timeline
    back = read_bundle(bundle_file(store, rec)).record
    assert back.timeline().settings_at(t_change + 0.05).sensors.delay == 4
    assert load_run(store, rec.id).timeline.settings_at(t_change).sensors.delay == 4


def test_the_settings_json_round_trips_the_delay() -> None:
    s = with_overrides(PRESETS["sec5"], {"sensor_delay": 7})
    assert from_json(json.loads(json.dumps(to_json(s)))) == s
    old = to_json(PRESETS["sec5"])
    del old["sensors"]["delay"]  # a record written before the delay existed: no delay
    assert from_json(old).sensors.delay == 0


def test_the_labs_sensors_form_has_a_box_for_the_delay(tmp_path: Path) -> None:
    """The Sensors form is generated from the table: a box labelled 'delay [samples]', and
    setting it to 2 and pressing Apply changes the live run's sensors."""
    from app.lab.viser_lab import Lab
    from tests.browser.raw_client import RawClient
    from tests.waiting import wait_for

    assert "sensor_delay" in SENSOR_SETTINGS
    lab = Lab(RunExecutor(RunStore(tmp_path)))
    client = None
    try:
        client = RawClient(f"ws://127.0.0.1:{lab.port}")
        wait_for(lambda: lab.session_count == 1)
        session = next(iter(lab.sessions.values()))
        panel = session.panel
        wait_for(lambda: panel.snap is not None)
        box = panel.sensor_box["sensor_delay"]
        assert box.label == "delay [samples]" and "sensor_delay >= 0" in box.hint
        client.update(box, value=2)
        wait_for(lambda: panel.sensor_box["sensor_delay"].value == 2)
        client.click(panel.sensor_apply)
        # before the first sample the change is the run's start (sim.spec.Timeline.initial);
        # wait on the timeline itself: the worker builds the new run after its settings
        wait_for(lambda: session.live.timeline.initial.sensors.delay == 2)
        assert session.live.settings.sensors.delay == 2 and session.live.timeline.changes == ()
    finally:
        if client is not None:
            client.close()
        lab.stop()
