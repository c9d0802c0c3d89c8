"""Sweep steps of a lesson ([steps.sweep]): loading, the headless check and its negative
control, the bounded executor that runs one in the lab, the progress that keeps its table, and
the Lesson folder's Run the sweep button (a real viser lab)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from app.cli import main
from app.lessons.lesson import (
    LessonError,
    check_lesson,
    evaluate_sweep,
    load_lesson,
    load_lessons,
    run_sweep,
)
from app.lessons.progress import Progress, ProgressStore, SweepTable
from app.runs.jobs import MAX_SWEEP_RUNS, Busy, RunExecutor
from app.runs.store import RunStore
from sim.experiments import get_preset, with_overrides
from sim.study.sweep import SweepPoint, setting_sweep
from tests.lesson_files import one_step_lesson, write_lesson

#: exp2 at T = 10 ms (the printed gains) with its start point moved along the plane: 10 mm
#: is taken, 50 mm lifts the tool off (lesson 13). 0.3 s per value.
SETUP = 'preset = "exp2"\ngain_set = "paper"'
SWEEP = """\
[steps.sweep]
setting = "position_error0"
values = [0.0, 0.01, 0.05]
metric = "diverged"
[[steps.checkpoints]]
label = "the first start that stops lies beyond 10 mm"
metric = "diverged"
first_above = 0.5
above = 0.01
[[steps.checkpoints]]
label = "from 10 mm the initial error is there"
metric = "max_position_error"
at = 0.01
to = 0.05
above = 8.0
"""
NEGATIVE_FAILS = '[steps.negative]\nremoved = "the large start"\nvalues = [0.0, 0.01]\n'
NEGATIVE_PASSES = '[steps.negative]\nremoved = "nothing that matters"\nvalues = [0.01, 0.05]\n'


def sweep_lesson(rest: str = SWEEP + NEGATIVE_FAILS) -> str:
    return one_step_lesson(setup=SETUP, run=0.3, rest=rest)


def test_a_sweep_step_loads_with_its_table_checkpoints(tmp_path: Path) -> None:
    lesson = load_lesson(write_lesson(tmp_path, sweep_lesson()))
    (step,) = lesson.steps
    assert step.sweep is not None and step.sweep.setting == "position_error0"
    assert step.sweep.values == (0.0, 0.01, 0.05) and step.sweep.negative_values == (0.0, 0.01)
    assert step.live_checkpoints == () and len(step.sweep_checkpoints) == 2
    assert step.sweep_windows() == ((0.0, 0.05), (0.0, 0.3))


def test_the_check_runs_the_sweep_and_its_negative_control(tmp_path: Path) -> None:
    """The sweep's table is the runs' (50 mm stops, 10 mm does not); the negative control's
    sweep, without 50 mm, has no value that stops, so its first checkpoint fails."""
    report = check_lesson(load_lesson(write_lesson(tmp_path, sweep_lesson())))
    (s,) = report.steps
    assert s.sweep == [(0.0, 0.0), (0.01, 0.0), (0.05, 1.0)]
    first, at = s.results
    assert first.value == 0.05 and first.passed and at.passed and at.value > 9.0
    assert s.negative is not None and s.negative.sweep == [(0.0, 0.0), (0.01, 0.0)]
    assert math.isnan(s.negative.results[0].value) and s.negative.failed
    assert report.passed
    assert "sweep position_error0 -> diverged" in report.table()
    assert "0.05: 1" in report.table()


def test_a_sweep_whose_negative_control_passes_is_reported_broken(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    write_lesson(tmp_path, sweep_lesson(SWEEP + NEGATIVE_PASSES))
    assert main(["lesson", "check", "all", "--dir", str(tmp_path)]) == 1
    assert "PASSES: BROKEN" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('setting = "position_error0"', 'setting = "depth"', r"key 'sweep.setting'"),
        ('setting = "position_error0"', 'setting = "friction"', r"needs a number setting"),
        ("values = [0.0, 0.01, 0.05]", "values = [0.01]", r"key 'sweep.values': needs a list"),
        ("values = [0.0, 0.01, 0.05]", "values = [0.0, 0.0]", r"lists a value twice"),
        ("values = [0.0, 0.01, 0.05]", "values = [0.0, 0.5]", r"position_error0 = 0.5"),
        ("at = 0.01", "at = 0.02", r"key 'checkpoints\[1\].at': 0.02 is not a value"),
        ("values = [0.0, 0.01]", "values = [0.0, 0.02]", r"not a value of the negative's"),
        ('metric = "diverged"\n[[', 'metric = "speed"\n[[', r"key 'sweep.metric'"),
    ],
)
def test_bad_sweeps_are_refused_with_the_key(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    text = sweep_lesson()
    assert old in text
    with pytest.raises(LessonError, match=message):
        load_lesson(write_lesson(tmp_path, text.replace(old, new, 1)))


def test_a_sweep_beyond_its_bounds_or_without_one_is_refused(tmp_path: Path) -> None:
    many = ", ".join(f"0.00{i}" for i in range(MAX_SWEEP_RUNS + 1))
    with pytest.raises(LessonError, match="needs a list of 2 to 12"):
        load_lesson(write_lesson(tmp_path, sweep_lesson().replace("0.0, 0.01, 0.05", many)))
    four = SWEEP.replace("[0.0, 0.01, 0.05]", "[0.0, 0.01, 0.02, 0.05]")
    long = one_step_lesson(setup=SETUP, run=8.0, rest=four)  # 4 x 8 s > 30 s
    with pytest.raises(LessonError, match="more than the 30 s"):
        load_lesson(write_lesson(tmp_path, long))
    checkpoints = SWEEP[SWEEP.index("[[steps.checkpoints]]") :]
    alone = one_step_lesson(setup=SETUP, run=0.3, rest=checkpoints)
    with pytest.raises(LessonError, match=r"first_above': only in a step with a \[steps.sweep\]"):
        load_lesson(write_lesson(tmp_path, alone))


def test_first_above_reads_the_sweeps_order_and_is_nan_without_a_cliff(tmp_path: Path) -> None:
    step = load_lesson(write_lesson(tmp_path, sweep_lesson())).steps[0]

    def point(value: float, diverged: float) -> SweepPoint:
        both = {"diverged": diverged, "max_position_error": 10.0 * (value > 0)}
        return SweepPoint(value, "", "", {w: dict(both) for w in step.sweep_windows()})

    first, at = evaluate_sweep(step, [point(0.0, 0), point(0.01, 1), point(0.05, 1)])
    assert first.value == 0.01 and not first.passed  # the cliff must lie beyond 10 mm
    assert at.value == 10.0 and at.passed
    first, _ = evaluate_sweep(step, [point(0.0, 0), point(0.01, 0), point(0.05, 0)])
    assert math.isnan(first.value) and not first.passed


def test_the_sweep_runs_the_one_engine_like_a_run_of_that_value(tmp_path: Path) -> None:
    """A sweep point's metrics are those of sim.engine.runner.run with that value set."""
    from sim.engine.runner import run
    from sim.study.metrics import window_metrics

    step = load_lesson(write_lesson(tmp_path, sweep_lesson())).steps[0]
    points = run_sweep(step)
    direct = run("exp2", gains="paper", duration=0.3, position_error0=0.01)
    assert points[1].metrics[(0.0, 0.3)] == pytest.approx(
        window_metrics(direct.data, 0.0, 0.3, False), nan_ok=True
    )
    assert points[2].status == "diverged" and "phi" in points[2].reason


def test_the_executor_runs_a_sweep_in_a_bounded_slot(tmp_path: Path) -> None:
    executor = RunExecutor(RunStore(tmp_path), max_concurrent=1)
    settings = with_overrides(get_preset("exp2"), {"gains": "paper"})
    windows = ((0.0, 0.3),)
    with pytest.raises(ValueError, match="at most 30 s"):
        executor.submit_sweep(settings, "position_error0", (0.0, 0.01), 20.0, windows)
    with pytest.raises(ValueError, match="1 to 12 values"):
        executor.submit_sweep(settings, "position_error0", (), 0.3, windows)
    job = executor.submit_sweep(settings, "position_error0", (0.0, 0.05), 0.3, windows, "id:x")
    with pytest.raises(Busy):  # the one slot is the sweep's
        executor.submit_sweep(settings, "position_error0", (0.0,), 0.3, windows)
    assert job.finished.wait(120) and job.status == "done", job.error
    assert [p.metrics[(0.0, 0.3)]["diverged"] for p in job.points] == [0.0, 1.0]
    assert job.fraction == 1.0 and executor.running == 0
    direct = setting_sweep(settings, "position_error0", (0.0, 0.05), 0.3, windows)
    assert [p.metrics for p in job.points] == [p.metrics for p in direct]


def test_a_sweep_can_be_cancelled_and_over_budget(tmp_path: Path) -> None:
    executor = RunExecutor(RunStore(tmp_path), budget_s=0.0)
    settings = with_overrides(get_preset("exp2"), {"gains": "paper"})
    job = executor.submit_sweep(settings, "position_error0", (0.0, 0.01), 1.0, ((0.0, 1.0),))
    assert job.finished.wait(60) and job.status == "failed" and "budget" in job.error
    executor = RunExecutor(RunStore(tmp_path))
    job = executor.submit_sweep(settings, "position_error0", (0.0, 0.01), 3.0, ((0.0, 3.0),))
    job.cancel()
    assert job.finished.wait(60) and job.status == "failed" and "cancelled" in job.error


def test_progress_keeps_a_sweeps_table(tmp_path: Path) -> None:
    store = ProgressStore(tmp_path)
    table = SweepTable("mu", "diverged", ((0.3, 0.0), (1.1, 1.0), (1.4, math.nan)))
    store.save("id:abc", Progress("tuning", 6, {}, sweeps={"mu_cliff": table}), label="Ada")
    again = ProgressStore(tmp_path).load("id:abc", "tuning").sweeps["mu_cliff"]
    assert (again.setting, again.metric, again.rows[:2]) == ("mu", "diverged", table.rows[:2])
    assert math.isnan(again.rows[2][1])
    (_, label, saved), *_ = store.identities_since(0.0, 10)
    assert label == "Ada" and "mu_cliff" in saved.sweeps
    assert SweepTable.from_json({"rows": [["x", 1]]}) is None  # a damaged entry is left out


def test_an_older_progress_table_gets_the_sweeps_column(tmp_path: Path) -> None:
    import sqlite3

    db = sqlite3.connect(tmp_path / "forcelab.sqlite")
    db.execute(
        "CREATE TABLE lesson_progress (student TEXT NOT NULL, lesson TEXT NOT NULL, step INTEGER "
        "NOT NULL, met TEXT NOT NULL, updated REAL NOT NULL, PRIMARY KEY (student, lesson))"
    )
    db.execute("INSERT INTO lesson_progress VALUES ('Bob', 'tuning', 2, '{}', 1.0)")
    db.commit()
    db.close()
    saved = ProgressStore(tmp_path).load("Bob", "tuning")
    assert saved.step == 2 and saved.sweeps == {}


def test_the_lesson_folder_runs_the_sweep_and_keeps_its_table(tmp_path: Path) -> None:
    """A real Lab with a run executor and one websocket client: lesson 10's μ step shows Run
    the sweep; pressed, the panel shows progress, then the table μ -> diverged and the sweep's
    checkpoints met, and the table is saved with the step's progress under the identity."""
    import msgspec
    import viser
    from websockets.sync.client import connect

    from app.lab.viser_lab import Lab
    from app.web.classview import _saved_row

    lessons = load_lessons()
    executor = RunExecutor(RunStore(tmp_path))
    lab = Lab(executor=executor)
    camera = {
        "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
        "position": [1.0, -1.0, 1.0], "fov": 1.0, "near": 0.01, "far": 100.0,
        "image_height": 480, "image_width": 640, "look_at": [0.4, 0.0, 0.4],
        "up_direction": [0.0, 0.0, 1.0],
    }  # fmt: skip
    try:
        url = f"ws://127.0.0.1:{lab.port}"
        with connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:  # type: ignore[list-item]
            ws.recv(timeout=20)
            ws.send(msgspec.msgpack.encode(camera))
            deadline = time.monotonic() + 30.0
            while not lab.sessions and time.monotonic() < deadline:
                time.sleep(0.1)
            (session,) = lab.sessions.values()
            panel = session.lesson_panel
            panel.identity = "student-1"
            panel.select("tuning")
            panel.go(lessons["tuning"].step_index("mu_cliff"))
            assert panel.sweep_button.visible and "press Run the sweep" in panel.checks_md.content
            assert "Press Run the sweep (6 runs of 1 s)" in panel.step_md.content
            panel.go(0)
            assert not panel.sweep_button.visible
            panel.go(lessons["tuning"].step_index("mu_cliff"))
            panel.run_sweep()
            seen: set[str] = set()
            deadline = time.monotonic() + 180.0
            while "mu_cliff" not in panel.sweeps and time.monotonic() < deadline:
                seen.add(panel.sweep_md.content)
                time.sleep(0.05)
            assert any(c.startswith("Sweeping μ:") for c in seen), seen
            with panel._lock:  # the watcher shows the table under the lock it set it under
                table, checks = panel.sweep_md.content, panel.checks_md.content
            assert "| μ | diverged |\n|:--|:--|" in table, table
            assert r"| 1.1 | 1 \(the run stopped\) |" in table, table
            assert r"| 1 | 0 \(ran to its end\) |" in table, table
            assert checks.count("✓") == 3, checks
            saved = ProgressStore(tmp_path).load("id:student-1", "tuning")
            assert saved.sweeps["mu_cliff"].rows[3] == (1.1, 1.0)
            assert len(saved.met["mu_cliff"]) == 3
            row = _saved_row("Ada", saved, lessons)
            assert row["step"]["sweep"].startswith("mu -> diverged: 0.3: 0, 0.6: 0, 1: 0, 1.1: 1")
            # the dish's sweep, and the student opens lesson 13 before it ends: its table goes
            # to lesson 10's record, not into the open lesson's
            panel.go(lessons["tuning"].step_index("dish"))
            panel.run_sweep()
            assert panel._job is not None
            job = panel._job[2]
            panel.select("locality")
            assert job.finished.wait(180) and job.status == "done", job.error
            deadline = time.monotonic() + 10.0
            while panel._job is not None and time.monotonic() < deadline:
                time.sleep(0.05)
            with panel._lock:  # poll_sweep saves the table under the lock it cleared _job under
                assert panel.sweeps == {}
            saved = ProgressStore(tmp_path).load("id:student-1", "tuning")
            assert saved.sweeps["dish"].rows[4] == (0.02, 1.0) and "mu_cliff" in saved.sweeps
    finally:
        lab.stop()
