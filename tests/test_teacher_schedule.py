"""The teacher's schedule, `forcelab serve --schedule FILE` (app.lab.teacher_schedule): every
session's runs meet the same events at the same samples with the same values, recorded as a
`--set schedule` run's (run model, bundle, replay marks); an edit of the file is taken by the
next run, a broken edit keeps the previous events and says so; a broken file is refused at
start with its line; a lesson step's set-up runs its own schedule."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.lab import messages as m
from app.lab.live import OWN_SCHEDULE, LiveRun
from app.lab.snapshot import SnapshotSlot
from app.lab.teacher_schedule import ScheduleFileError, TeacherSchedule, read_schedule
from app.lab.viser_lab import Lab
from app.lab.worker import Worker
from app.lessons.lesson import apply_setup, load_lesson
from app.runs.replay import Comparison, load_run
from app.ui.panel import schedule_markdown
from app.web.server import create_app
from sim.spec import Timeline, schedule_text
from tests.browser.raw_client import RawClient
from tests.lesson_files import one_step_lesson, write_lesson
from tests.serving import ROOT
from tests.waiting import wait_for

TOKEN = "teacher-schedule-token-5Rk"
#: exp1 at T = 10 ms: 0.1 s is sample 10, 0.304 s lies nearest sample 30, 0.6 s is sample 60.
SCHEDULE = """\
# the teacher's: rougher contact, then a perturbation <b>not bold</b>
0.1: friction=coulomb, mu=0.2
0.304: mu=0.5   # mu 0.2 -> 0.5
0.6: perturbation_amplitude=2, perturbation_frequency=3
"""
TEXT = "0.1: friction=coulomb, mu=0.2; 0.304: mu=0.5; 0.6: perturbation_amplitude=2, " + (
    "perturbation_frequency=3"
)
EXPECTED = [
    (10, {"at": 0.1, "friction": "coulomb", "mu": 0.2}),
    (30, {"at": 0.304, "mu": 0.5}),
    (60, {"at": 0.6, "perturbation_amplitude": 2.0, "perturbation_frequency": 3.0}),
]


def scheduled(events: list[Any]) -> list[tuple[int, dict[str, Any]]]:
    """(sample, detail) of a run's schedule events, from Event objects or run.json's dicts."""
    out = []
    for e in events:
        kind, t, detail = (
            (e["kind"], e["t"], e["detail"]) if isinstance(e, dict) else (e.kind, e.t, e.detail)
        )
        if kind == "schedule":
            out.append((round(t / 0.01), dict(detail)))
    return out


@pytest.fixture
def schedule_file(tmp_path: Path) -> Path:
    path = tmp_path / "class-schedule.txt"
    path.write_text(SCHEDULE)
    return path


# --- the file -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("# ok\n0.1: mu=0.5\n\n2 mu=3\n", "line 4: .*each event reads"),
        ("1: mu=-2\n", "line 1: mu = -2.0 is not allowed"),
        ("1: mu=0.3\n2: colour=3\n", "line 2: unknown setting"),
        ("1: T=0.001\n", "line 1: .*T restarts a run"),
        ("1: mu=0.5; 2: mu=0.3\n", "line 1: one event a line"),
        ("1: mu=0.5\n2: friction=lugre, mu=-1\n", "line 2: mu = -1.0"),
        ("3: kd=nan\n", "line 1: .*finite"),
    ],
)
def test_a_broken_file_is_refused_naming_its_line(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(ScheduleFileError, match=f"bad.txt {message}"):
        read_schedule(path)
    with pytest.raises(ScheduleFileError, match=message):
        create_app(tmp_path / "data", lab=False, schedule_file=path)


def test_serve_refuses_a_broken_file_before_it_starts(tmp_path: Path) -> None:
    bad = tmp_path / "bad.txt"
    bad.write_text("1: mu=0.5\n4: perturbation_amplitude=two\n")
    cmd = [sys.executable, "-m", "app.cli", "serve", "--port", "0", "--schedule", str(bad),
           "--data-dir", str(tmp_path / "data")]  # fmt: skip
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "--schedule bad.txt line 2:" in done.stderr and "perturbation_amplitude" in done.stderr
    assert "ForceLab is running" not in done.stdout
    gone = tmp_path / "gone.txt"
    done = subprocess.run(cmd[:-3] + [str(gone), *cmd[-2:]], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert done.returncode == 2 and "gone.txt" in done.stderr


def test_the_example_file_reads() -> None:
    events = read_schedule(ROOT / "examples" / "schedule.txt")
    assert schedule_text(events) == (
        "1: friction=coulomb, mu=0.2; 3: mu=0.5; 6: perturbation_amplitude=2, "
        "perturbation_frequency=1.5"
    )


def test_an_edit_is_taken_by_the_next_run_and_a_broken_one_keeps_the_previous(
    schedule_file: Path,
) -> None:
    clock = [0.0]
    teacher = TeacherSchedule(schedule_file, poll_s=1.0, clock=lambda: clock[0])
    first = teacher.current()
    assert schedule_text(first.schedule) == TEXT and not first.problem
    live = LiveRun("exp1", lab_schedule=teacher.events)
    assert live.settings.schedule == first.schedule and live.schedule_origin == "teacher"
    assert live.events[0].detail["schedule"] == TEXT  # the run's first event says so
    live.advance(35)
    assert live.settings.friction.mu == 0.5
    schedule_file.write_text("0.2: mu=0.3\n")
    assert teacher.current() is first  # looked at most once a second
    clock[0] = 1.5
    second = teacher.current()
    assert schedule_text(second.schedule) == "0.2: mu=0.3" and second.version > first.version
    # the run under way keeps the events it started with; the panel says the file changed
    assert live.settings.schedule == first.schedule
    assert "The file has changed" in schedule_markdown(second, live.settings.schedule, "teacher")
    live.reset()  # the next run takes the new events
    assert schedule_text(live.settings.schedule) == "0.2: mu=0.3"
    assert schedule_text(live.timeline.initial.schedule) == "0.2: mu=0.3"
    # a broken edit: the previous events stay, and every panel says why
    schedule_file.write_text("0.2: mu=0.3\n0.5: mu=lots\n")
    clock[0] = 3.0
    broken = teacher.current()
    assert broken.schedule == second.schedule and "line 2" in broken.problem
    live.load("exp2")
    assert schedule_text(live.settings.schedule) == "0.2: mu=0.3"
    shown = schedule_markdown(broken, live.settings.schedule, live.schedule_origin)
    assert "last edit is not used" in shown and "line 2" in shown and r"mu = 0\.3" in shown
    schedule_file.unlink()  # a file gone: the same
    clock[0] = 4.5
    assert "gone" in teacher.current().problem and teacher.events() == second.schedule
    schedule_file.write_text("1: mu=0.4\n")
    clock[0] = 6.0
    assert schedule_text(teacher.events()) == "1: mu=0.4" and not teacher.current().problem


def test_the_panel_escapes_what_the_file_says(schedule_file: Path, tmp_path: Path) -> None:
    teacher = TeacherSchedule(schedule_file)
    shown = schedule_markdown(teacher.current(), teacher.events(), "teacher")
    assert r"class\-schedule\.txt" in shown and r"t = 0.304 s: mu = 0\.5" in shown
    assert "<b>" not in shown  # the comment is not shown; a value never is raw either
    weird = tmp_path / "<i>x<i>.txt"
    weird.write_text("1: friction=coulomb\n")
    shown = schedule_markdown(TeacherSchedule(weird).current(), (), "none <script>")
    assert "<i>" not in shown and "<script>" not in shown


def test_a_lesson_step_runs_its_own_schedule_and_loading_a_preset_brings_the_teachers_back(
    schedule_file: Path, tmp_path: Path
) -> None:
    teacher = TeacherSchedule(schedule_file)
    own = one_step_lesson(
        run=0.8,
        setup='preset = "exp2"\nfriction = "none"',
        rest='[[steps.schedule]]\nat = 0.3\nfriction = "coulomb"\nmu = 0.5\n',
    )
    none = one_step_lesson(run=0.8, setup='preset = "exp2"')
    live = LiveRun("exp1", lab_schedule=teacher.events)
    inbox = m.Inbox()
    worker = Worker(live, inbox, SnapshotSlot())
    for text, want in ((own, "0.3: friction=coulomb, mu=0.5"), (none, "")):
        step = load_lesson(write_lesson(tmp_path, text)).steps[0]
        assert step.setup is not None
        apply_setup(worker, inbox, step.setup)  # LessonError if the run is not the step's
        assert schedule_text(live.settings.schedule) == want
        assert live.schedule_origin == OWN_SCHEDULE
        live.reset()  # the step's run again, not the teacher's
        assert schedule_text(live.settings.schedule) == want
    inbox.post(m.LoadPreset("exp1"))
    worker._apply(inbox.take())
    assert schedule_text(live.settings.schedule) == TEXT and live.schedule_origin == "teacher"


def test_an_event_a_student_made_inapplicable_is_skipped_and_said(schedule_file: Path) -> None:
    """The student switches the contact friction off after 0.1 s: the teacher's mu at 0.304 s
    cannot apply; the run goes on, its record says the event was skipped and why."""
    live = LiveRun("exp1", lab_schedule=TeacherSchedule(schedule_file).events)
    live.advance(15)
    live.change({"friction": "none"})
    live.advance(20)
    assert live.k == 35
    skipped = [d for k, d in scheduled(live.events) if k == 30]
    assert skipped and skipped[0]["at"] == 0.304 and "skipped: mu = 0.5" in skipped[0]["skipped"]
    live.advance(30)  # the perturbation at 0.6 s still applies
    assert live.settings.perturbation.amplitude == (2.0,) * 6


def test_a_preset_the_schedule_cannot_apply_to_runs_without_it(tmp_path: Path) -> None:
    path = tmp_path / "mu.txt"
    path.write_text("0.5: mu=0.5\n")  # sec5's friction (eqs. 50-51) has no mu
    live = LiveRun("exp2", lab_schedule=TeacherSchedule(path).events)
    assert schedule_text(live.settings.schedule) == "0.5: mu=0.5"
    live.load("sec5")
    assert live.settings.schedule == () and "does not apply to sec5" in live.schedule_origin


# --- two students of one lab, over the lab's real path --------------------------------------
@pytest.fixture
def lab_with_schedule(
    tmp_path: Path, schedule_file: Path
) -> Iterator[tuple[TestClient, Lab, Path]]:
    app = create_app(tmp_path / "data", teacher_token=TOKEN, schedule_file=schedule_file)
    with TestClient(app, base_url="http://localhost") as client:
        yield client, app.state.lab, schedule_file


def test_two_students_runs_meet_the_same_events_recorded_as_a_set_schedule_run(
    lab_with_schedule: tuple[TestClient, Lab, Path],
) -> None:
    client, lab, path = lab_with_schedule
    ids = ["00000000000000a1", "00000000000000b2"]
    students = []
    try:
        for n, identity in enumerate(ids):
            lab.expect(f"s{n}", identity, "127.0.0.1", False)
            students.append(RawClient(f"ws://127.0.0.1:{lab.port}/?ticket=s{n}", read_gui=True))
        wait_for(lambda: lab.session_count == 2)
        sessions = {s.identity: s for s in lab.session_list()}
        # each panel shows the teacher's schedule, escaped, before anything is played
        for raw, identity in zip(students, ids, strict=True):
            md = sessions[identity].panel.schedule_md
            wait_for(lambda md=md: r"t = 0.304 s: mu = 0\.5" in md.content)
            assert r"class\-schedule\.txt" in md.content and "This run" not in md.content
            wait_for(lambda raw=raw: any(r"t = 0.304 s: mu = 0\.5" in t for t in raw.texts))
        # the second student plays at another pace (as fast as possible), the first at 1x
        session_b = sessions[ids[1]]
        students[1].update(session_b.panel.speed, value="as fast as possible")
        for raw, identity in zip(students, ids, strict=True):
            raw.click(sessions[identity].panel.play)
        for identity in ids:
            wait_for(lambda i=identity: sessions[i].live.t > 0.65, timeout=60.0)
        runs = []
        for raw, identity in zip(students, ids, strict=True):
            s = sessions[identity]
            raw.click(s.panel.pause)
            wait_for(lambda s=s: s.worker.status in ("paused", "finished"))
            raw.click(s.panel.save)
            runs.append(wait_for(lambda s=s: (snap := s.latest()) and snap.saved_run, timeout=30))
        for rid in runs:
            wait_for(lambda rid=rid: client.get(f"/api/runs/{rid}").json()["status"] == "done",
                     timeout=60)  # fmt: skip
        docs = []
        for rid in runs:  # the bundle over HTTP, as a student downloads it
            got = client.get(f"/api/runs/{rid}/bundle.zip")
            assert got.status_code == 200
            with zipfile.ZipFile(io.BytesIO(got.content)) as z:
                docs.append(json.loads(z.read("run.json")))
        for doc in docs:
            assert scheduled(doc["events"]) == EXPECTED
            timeline = Timeline.from_json(doc["settings"]["timeline"])
            assert schedule_text(timeline.initial.schedule) == TEXT  # the run model at t = 0
            first = doc["events"][0]
            assert first["kind"] == "load" and first["detail"]["schedule"] == TEXT
        # a replay marks them at the same times in both runs
        store = lab.executor.store  # type: ignore[union-attr]
        marks = [  # the changes' marks (play, pause and the end are each student's own)
            [(round(t / 0.01), fam) for t, fam in Comparison(load_run(store, rid)).marks()
             if fam != "run"]
            for rid in runs
        ]  # fmt: skip
        assert marks[0] == marks[1]
        assert sorted(set(marks[0])) == [(10, "friction"), (30, "friction"), (60, "friction")]
        # exactly as a --set schedule run: the same events, samples and values
        same = LiveRun("exp1")
        same.change({"schedule": TEXT})
        same.advance(70)
        assert scheduled(same.events) == EXPECTED
        # the teacher edits the file: the next run (Reset) takes it; a broken edit is refused
        # (each paused page says so within a second of the edit, its run unchanged)
        path.write_text("0.2: mu=0.3\n")
        a, b = (sessions[i] for i in ids)
        for s in (a, b):
            wait_for(lambda s=s: "The file has changed" in s.panel.schedule_md.content)
            assert r"t = 0.2 s: mu = 0\.3" in s.panel.schedule_md.content
            assert schedule_text(s.live.settings.schedule) == TEXT
        students[0].click(a.panel.reset)
        wait_for(lambda: schedule_text(a.live.settings.schedule) == "0.2: mu=0.3")
        wait_for(lambda: "The file has changed" not in a.panel.schedule_md.content)
        path.write_text("0.2: mu=0.3\n0.4: mu=\n")
        wait_for(lambda: "last edit is not used" in b.panel.schedule_md.content)
        assert "line 2" in b.panel.schedule_md.content
        students[1].click(b.panel.reset)
        wait_for(lambda: schedule_text(b.live.settings.schedule) == "0.2: mu=0.3")
        wait_for(lambda: any("last edit is not used" in t for t in students[1].texts))
    finally:
        for raw in students:
            raw.close()


def test_a_lecture_and_its_branch_keep_the_teachers_schedule(schedule_file: Path) -> None:
    teacher = TeacherSchedule(schedule_file)
    lab = Lab(None, lecture=True, teacher_token=TOKEN, schedule=teacher)
    try:
        assert lab.lecture is not None
        assert schedule_text(lab.lecture.loop.live.settings.schedule) == TEXT
    finally:
        lab.stop()
