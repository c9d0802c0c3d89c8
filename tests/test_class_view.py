"""The teacher's class view (app.web.classview), the recorded predictions and answers
(app.lessons.progress, app.ui.lesson_panel) and a lecture viewer's branch (app.lab.session).

The students are real viser clients (tests/browser/raw_client.py) that say what a page says:
they type a name, choose a lesson, go to the next step, choose a prediction, write an answer
and press Play, through the lab's own GUI messages."""

from __future__ import annotations

import json
import sqlite3
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.lab.presence import Presence
from app.lab.viser_lab import Lab
from app.lessons.progress import MAX_ANSWER, Progress, ProgressStore
from app.runs.jobs import RunExecutor
from app.runs.store import RunStore
from app.web import classview
from app.web.server import create_app
from tests.browser.raw_client import RawClient
from tests.waiting import wait_for

TOKEN = "class-view-token-7Hq"
TEACHER = {"X-Teacher-Token": TOKEN}
#: A student's change must show in the class view within this [s] (issue 18, item 5).
WITHIN = 1.0

LESSON = """\
+++
id = "cv"
number = 60
title = "Class view <b>test</b>"
section = "Section 4.1"
figures = []
objectives = ["o"]

[[steps]]
id = "first"
title = "First step"
text = "x"

[[steps]]
id = "second"
title = "Second step"
text = "y"
run = 0.3
[steps.setup]
preset = "exp1"
[steps.predict]
question = "What does lambda do?"
choices = ["It stays near 20 N", "It jumps"]
answer = 0
[[steps.checkpoints]]
label = "the tool stays on the surface"
metric = "max_abs_phi"
below = 0.01
+++
Body.
"""
LABEL = "60 · Class view <b>test</b>"


# --- the record: predictions and answers with the step's run -----------------------------------
def test_progress_keeps_predictions_answers_and_runs_and_an_older_table_still_opens(
    tmp_path: Path,
) -> None:
    with sqlite3.connect(tmp_path / "forcelab.sqlite") as db:  # the first table, no label
        db.execute(
            "CREATE TABLE lesson_progress (student TEXT NOT NULL, lesson TEXT NOT NULL, "
            "step INTEGER NOT NULL, met TEXT NOT NULL, updated REAL NOT NULL, "
            "PRIMARY KEY (student, lesson))"
        )
        db.execute(
            "INSERT INTO lesson_progress VALUES ('id:ab', 'tour', 1, ?, 5.0)",
            (json.dumps({"look": ["c"]}),),
        )
    store = ProgressStore(tmp_path)
    old = store.load("id:ab", "tour")
    assert (old.step, old.met, old.predicted, old.answers, old.runs) == (1, {"look": ["c"]}, {},
                                                                         {}, {})  # fmt: skip
    long = "λ rises\nthen settles\x07" + "x" * 2 * MAX_ANSWER
    store.save(
        "id:ab",
        Progress(
            "tour",
            2,
            {"look": ["c"]},
            predicted={"look": "It stays at 20 N"},
            answers={"look": long},
            runs={"look": "r1"},
        ),  # fmt: skip
        label="Ada",
    )
    again = ProgressStore(tmp_path).load("id:ab", "tour")
    assert again.predicted == {"look": "It stays at 20 N"} and again.runs == {"look": "r1"}
    answer = again.answers["look"]
    assert len(answer) == MAX_ANSWER and answer.startswith("λ rises\nthen settles ")  # bounded
    assert "\x07" not in answer
    assert store.load_by_label("Ada", "tour").answers == again.answers


# --- the class view over HTTP -----------------------------------------------------------------
@pytest.fixture
def classroom(tmp_path: Path) -> Iterator[tuple[TestClient, Lab, Path]]:
    lessons = tmp_path / "lessons"
    lessons.mkdir()
    (lessons / "60-cv.md").write_text(textwrap.dedent(LESSON))
    app = create_app(tmp_path / "data", teacher_token=TOKEN, lessons_dir=lessons)
    with TestClient(app, base_url="http://localhost") as client:
        yield client, app.state.lab, tmp_path / "data"


def test_the_class_view_is_the_teachers_only(classroom: tuple[TestClient, Lab, Path]) -> None:
    client, _, _ = classroom
    for path in ("/class", "/api/class"):
        assert client.get(path).status_code == 403
        assert client.get(path, headers={"X-Teacher-Token": "not-it"}).status_code == 403
    assert client.post("/api/class/compare", json={"run": "x"}).status_code == 403
    page = client.get("/class", headers=TEACHER)
    assert page.status_code == 200 and "Class view" in page.text
    assert "innerHTML" not in page.text  # rows are built with textContent only
    assert client.get("/api/class", headers=TEACHER).json()["sessions"] == []


def test_three_students_step_checkpoints_and_answers_show_within_a_second(
    classroom: tuple[TestClient, Lab, Path],
) -> None:
    client, lab, data = classroom
    ids = [f"{i:016x}" for i in (0xA1, 0xB2, 0xC3)]
    names = ["Ada", "Grace <script>alert(1)</script>", "Emmy"]
    students = []
    try:
        for n, identity in enumerate(ids):
            lab.expect(f"t{n}", identity, "127.0.0.1", False)
            students.append(RawClient(f"ws://127.0.0.1:{lab.port}/?ticket=t{n}"))
        wait_for(lambda: lab.session_count == 3)
        session = {s.identity: s for s in lab.session_list()}

        def row(identity: str) -> dict[str, Any]:
            got = client.get("/api/class", headers=TEACHER).json()["sessions"]
            return next(r for r in got if r["identity"] == identity)

        def shows(cond: Callable[[dict[str, Any]], bool], identity: str, what: str) -> float:
            start = time.monotonic()
            wait_for(lambda: cond(row(identity)), timeout=10.0)
            took = time.monotonic() - start
            assert took < WITHIN, f"{what} took {took:.2f} s to show"
            return took

        delays = []
        for raw, identity, name in zip(students, ids, names, strict=True):
            lp = session[identity].lesson_panel
            raw.update(lp.name, value=name)
            delays.append(shows(lambda r, n=name: bool(r["name"] == n), identity, "a name"))
            raw.update(lp.choose, value=LABEL)
            delays.append(
                shows(lambda r: r["step"] is not None and r["step"]["index"] == 0, identity, "0")
            )
        a, b, c = (session[i].lesson_panel for i in ids)
        students[1].click(b.next)  # Grace goes on to the second step, predicts and writes
        delays.append(shows(lambda r: r["step"]["index"] == 1, ids[1], "a step"))
        # a page chooses what its dropdown offers, once the step has shown it
        wait_for(lambda: "It jumps" in b.predict.options and b.predict.visible)
        students[1].update(b.predict, value="It jumps")
        delays.append(shows(lambda r: r["step"]["prediction"] == "It jumps", ids[1], "a choice"))
        students[1].update(b.answer, value="It jumps, <i>then</i> settles")
        delays.append(
            shows(lambda r: r["step"]["answer"] == "It jumps, <i>then</i> settles", ids[1], "text")
        )
        assert row(ids[0])["step"]["index"] == 0 and row(ids[2])["step"]["index"] == 0
        # Emmy runs the second step: its checkpoint is met in her panel, then in the view
        students[2].click(c.next)
        wait_for(lambda: c.index == 1)
        serial = session[ids[2]].live.run_serial
        students[2].click(c.setup_button)  # the set-up is a new run: wait for it, then Play
        setup = c.step.setup  # type: ignore[union-attr]
        assert setup is not None
        wait_for(
            lambda: (
                session[ids[2]].live.run_serial > serial
                and (s := session[ids[2]].latest()) is not None
                and not setup.differences(s.preset, s.base_preset)
            )
        )
        students[2].click(session[ids[2]].panel.play)
        try:
            wait_for(lambda: c.met.get("second"), timeout=20.0)
        except AssertionError:
            snap = session[ids[2]].latest()
            raise AssertionError(
                f"{c.state_md.content!r} {c.checks_md.content!r} "
                f"{snap and (snap.status, snap.t, snap.message, snap.metrics)}"
            ) from None
        delays.append(
            shows(lambda r: r["step"]["met"] == ["the tool stays on the surface"], ids[2], "met")
        )
        # her step's run is stored under her identity: the view offers it, the record keeps it
        run = wait_for(lambda: row(ids[2])["run"], timeout=30.0)
        wait_for(lambda: c.runs.get("second") == run["id"], timeout=30.0)
        assert run["name"].startswith(f"{run['preset']} · ")  # named by what defines it
        assert row(ids[0])["run"] is None
        print(f"class view delays [s]: {', '.join(f'{d:.3f}' for d in delays)}")
        # everything shown is escaped by the page (textContent); the JSON carries it as typed
        assert row(ids[1])["name"] == names[1]
        # what they predicted and wrote is in the store under their identities
        b.flush()
        saved = ProgressStore(data).load(f"id:{ids[1]}", "cv")
        assert saved.predicted == {"second": "It jumps"}
        assert saved.answers == {"second": "It jumps, <i>then</i> settles"}
        wait_for(lambda: ProgressStore(data).load(f"id:{ids[2]}", "cv").runs.get("second"))
        # Grace reloads her page: the same identity finds her step, choice and answer again
        students[1].close()
        wait_for(lambda: lab.session_count == 2)
        lab.expect("again", ids[1], "127.0.0.1", False)
        students[1] = RawClient(f"ws://127.0.0.1:{lab.port}/?ticket=again")
        wait_for(lambda: lab.session_count == 3)
        back = next(s for s in lab.session_list() if s.identity == ids[1]).lesson_panel
        students[1].update(back.choose, value=LABEL)
        wait_for(lambda: back.index == 1 and back.answer.value == "It jumps, <i>then</i> settles")
        assert back.predict.value == "It jumps"
    finally:
        for raw in students:
            raw.close()


def test_a_student_who_closed_the_tab_today_is_still_listed_as_left(
    classroom: tuple[TestClient, Lab, Path],
) -> None:
    """Every identity seen today stays in the class view: Emmy meets the second step's
    checkpoint, predicts and closes her tab: her row says "left at HH:MM" with her step,
    checkpoint, prediction and run (from the saved record); Ada, still connected, is listed once,
    as connected; progress saved today without a tab seen closing (a restarted server) says
    "last saved"; a student of yesterday (the record's times set before midnight) is not listed."""
    client, lab, data = classroom
    ada, emmy, kept, old = (f"{i:016x}" for i in (0xA1, 0xC3, 0xD4, 0xE5))
    since = classview.midnight()
    # yesterday's student: progress and a run, both saved before midnight
    progress = ProgressStore(data)
    progress.save(f"id:{old}", Progress("cv", 1, {"second": ["x"]}), label="Yesterday")
    store = RunStore(data)
    from app.lab.live import LiveRun

    live = LiveRun("exp1")
    live.advance(5)
    old_run = RunExecutor(store).save_live(live.trace(), owner=old)
    wait_for(lambda: store.get(old_run).status == "done")  # type: ignore[union-attr]
    # a student whose progress was saved today, by a server that has restarted since
    progress.save(f"id:{kept}", Progress("cv", 0, predicted={"second": "It jumps"}), label="Kim")
    with sqlite3.connect(data / "forcelab.sqlite") as db:
        db.execute(
            "UPDATE lesson_progress SET updated = ? WHERE student = ?", (since - 3600, f"id:{old}")
        )
        db.execute("UPDATE runs SET created = ? WHERE id = ?", (since - 7200, old_run))
    students = []
    try:
        for n, identity in enumerate((ada, emmy)):
            lab.expect(f"l{n}", identity, "127.0.0.1", False)
            students.append(RawClient(f"ws://127.0.0.1:{lab.port}/?ticket=l{n}"))
        wait_for(lambda: lab.session_count == 2)
        session = {s.identity: s for s in lab.session_list()}
        a, c = session[ada].lesson_panel, session[emmy].lesson_panel
        students[0].update(a.name, value="Ada")
        students[0].update(a.choose, value=LABEL)
        wait_for(lambda: a.lesson is not None)
        students[1].update(c.name, value="Emmy <b>E</b>")
        students[1].update(c.choose, value=LABEL)
        wait_for(lambda: c.lesson is not None)
        students[1].click(c.next)
        wait_for(lambda: c.index == 1)
        # a page chooses what its dropdown offers: the step's answers come with its set-up
        wait_for(lambda: "It stays near 20 N" in c.predict.options and c.predict.visible)
        students[1].update(c.predict, value="It stays near 20 N")
        # viser runs callbacks in a pool: the prediction is taken before the set-up's run
        wait_for(lambda: c.answers.get("second") == "It stays near 20 N")
        serial = session[emmy].live.run_serial
        students[1].click(c.setup_button)
        setup = c.step.setup  # type: ignore[union-attr]
        assert setup is not None
        wait_for(
            lambda: (
                session[emmy].live.run_serial > serial
                and (s := session[emmy].latest()) is not None
                and not setup.differences(s.preset, s.base_preset)
            )
        )
        students[1].click(session[emmy].panel.play)
        wait_for(lambda: c.met.get("second"), timeout=30.0)
        # the step's run saved and kept with her progress: then she closes the tab
        saved = wait_for(lambda: progress.load(f"id:{emmy}", "cv").runs.get("second"), timeout=30.0)
        students[1].close()
        wait_for(lambda: lab.session_count == 1)
        closed = time.time()
        got = client.get("/api/class", headers=TEACHER).json()["sessions"]
        by_id = {r["identity"]: r for r in got}
        assert emmy in by_id, "a student who closed her tab is not listed"
        assert [r["identity"] for r in got].count(ada) == 1  # connected: once, as connected
        assert by_id[ada]["left"] is None and by_id[ada]["mode"] == "sandbox"
        assert by_id[ada]["client"] is not None and by_id[ada]["name"] == "Ada"
        assert by_id[ada]["step"]["index"] == 0
        row = by_id[emmy]
        assert row["mode"] == "left" and row["client"] is None
        assert row["left"]["exact"] and abs(row["left"]["at"] - closed) < 5.0
        hhmm = time.strftime("%H:%M", time.localtime(row["left"]["at"]))
        assert row["left"]["time"] == hhmm
        assert row["name"] == "Emmy <b>E</b>"  # as typed: the page shows it as text
        assert row["lesson"]["id"] == "cv" and row["step"]["index"] == 1
        assert row["step"]["met"] == ["the tool stays on the surface"]
        assert row["step"]["prediction"] == "It stays near 20 N"
        assert row["step"]["run"] == saved and row["run"]["id"] == saved
        assert row["met_in_lesson"] == 1 and row["t"] is None
        later = by_id[kept]  # no tab seen closing: the time its record was saved
        assert later["left"] == {
            "at": later["left"]["at"],
            "time": time.strftime("%H:%M", time.localtime(later["left"]["at"])),
            "exact": False,
        }
        assert later["name"] == "Kim" and later["step"]["prediction"] == ""
        assert later["answers"] == [{"step": 2, "title": "Second step",
                                     "prediction": "It jumps", "answer": ""}]  # fmt: skip
        assert old not in by_id  # yesterday's student is not today's
        assert [r["identity"] for r in got] == [ada, emmy, kept]  # connected, then newest left
        page = client.get("/class", headers=TEACHER).text
        assert "left today" in page and "innerHTML" not in page
    finally:
        for raw in students:
            raw.close()


def test_a_teacher_page_opens_a_students_run_as_a_comparison(
    classroom: tuple[TestClient, Lab, Path],
) -> None:
    """The teacher's lab page (the token on its upgrade, as the relay passes it) makes its
    identity the teacher's: /class answers its cookie, and Compare opens the run there."""
    client, lab, data = classroom
    store = RunStore(data)
    executor = RunExecutor(store)
    from app.lab.live import LiveRun

    live = LiveRun("exp1")
    live.advance(5)
    student_run = executor.save_live(live.trace(), owner="00000000000000a1")
    wait_for(lambda: store.get(student_run).status == "done")  # type: ignore[union-attr]
    teacher_id = client.get("/api/health").cookies.get("forcelab_id") or ""
    identity = teacher_id.split(".")[0]
    client.cookies.set("forcelab_id", teacher_id)
    assert client.get("/class").status_code == 403  # the cookie alone: not yet the teacher
    lab.expect("tt", identity, "127.0.0.1", True)
    raw = RawClient(f"ws://127.0.0.1:{lab.port}/?ticket=tt")
    try:
        wait_for(lambda: lab.session_count == 1)
        assert client.get("/class").status_code == 200  # its lab page gave the token
        answer = client.post("/api/class/compare", json={"run": student_run})
        assert answer.status_code == 200 and answer.json()["opened"] == 1
        replay = lab.session_list()[0].replay
        wait_for(
            lambda: replay.comparison is not None and replay.comparison.a.run_id == student_run
        )
        assert client.post("/api/class/compare", json={"run": "nope"}).status_code == 404
    finally:
        raw.close()
    wait_for(lambda: lab.session_count == 0)
    assert client.get("/class").status_code == 403  # the page closed: no teacher any more


# --- a lecture's branch -----------------------------------------------------------------------
def test_a_viewer_branches_from_the_lecture_and_goes_back(tmp_path: Path) -> None:
    """A viewer's Branch copies the shared run as it stands into a loop of its own: its next
    sample is the shared run's next sample (same kernels from the same copied state: equal to
    round-off, tests/test_branch.py says why 1e-12); Back to the lecture shows the shared run."""
    token = "branch-token-x1"
    lab = Lab(RunExecutor(RunStore(tmp_path)), lecture=True, teacher_token=token)
    clients = []
    try:
        lab.expect("teacher", "00000000000000ee", "127.0.0.1", True)
        lab.expect("viewer", "00000000000000ff", "127.0.0.1", False)
        url = f"ws://127.0.0.1:{lab.port}/?ticket="
        clients = [RawClient(url + t) for t in ("teacher", "viewer")]
        wait_for(lambda: lab.session_count == 2)
        by_id = {s.identity: s for s in lab.session_list()}
        teacher, viewer = by_id["00000000000000ee"], by_id["00000000000000ff"]
        assert teacher.teacher and not viewer.teacher
        shared = lab.lecture.loop  # type: ignore[union-attr]
        clients[0].update(teacher.panel.T, value="1 ms")  # change a setting, then run a while
        wait_for(lambda: (s := shared.latest()) is not None and s.preset.T == 1e-3)
        for _ in range(3):
            clients[0].click(teacher.panel.step)
        wait_for(lambda: (s := shared.latest()) is not None and s.t >= 3e-3 - 1e-12)
        k = shared.live.k
        clients[1].click(viewer.branch_button)
        wait_for(lambda: viewer.branched)
        own = viewer.live
        assert "already" in (viewer.branch() or "")  # a second click: one branch a page
        assert "teacher" in (teacher.branch() or "")  # the teacher drives the shared run
        assert own is not shared.live and own.k == k and own.settings == shared.live.settings
        a, b = shared.live.engine.plant_state(), own.engine.plant_state()
        np.testing.assert_allclose(b.q, a.q, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b.dq, a.dq, rtol=1e-12, atol=1e-12)
        assert not viewer.panel.play.disabled  # the branch is the viewer's to drive
        clients[1].click(viewer.panel.step)  # the branch's first sample ...
        clients[0].click(teacher.panel.step)  # ... and the shared run's next one
        wait_for(lambda: own.k == k + 1 and shared.live.k == k + 1)
        np.testing.assert_allclose(
            own.recorder.table[k], shared.live.recorder.table[k], rtol=1e-12, atol=1e-12
        )
        loop = viewer.branch_loop
        assert loop is not None
        clients[1].click(viewer.back_button)
        wait_for(lambda: not viewer.branched)
        assert viewer.live is shared.live and viewer.panel.play.disabled
        wait_for(lambda: not loop.worker.is_alive())  # the branch's loop has stopped
    finally:
        for c in clients:
            c.close()
        lab.stop()


# --- presence: who opened the lab, saved or not -------------------------------------------------
def test_a_student_who_saved_nothing_is_listed_as_left_and_yesterdays_is_not(
    classroom: tuple[TestClient, Lab, Path],
) -> None:
    """A raw client connects, types nothing, saves nothing and closes: the presence table
    (app.lab.presence, written by the lab at connect and at disconnect) lists it as left at
    HH:MM; a presence of yesterday is not listed; a student typing a name and closing is listed
    under it."""
    client, lab, data = classroom
    quiet, named, old = (f"{i:016x}" for i in (0x51, 0x52, 0x53))
    since = classview.midnight()
    presence = Presence(data)
    presence.connected(old, now=since - 7200)  # yesterday's student, who left before midnight
    presence.left(old, "Yesterday", now=since - 3600)
    raws = []
    try:
        for n, identity in enumerate((quiet, named)):
            lab.expect(f"p{n}", identity, "127.0.0.1", False)
            raws.append(RawClient(f"ws://127.0.0.1:{lab.port}/?ticket=p{n}"))
        wait_for(lambda: lab.session_count == 2)
        opened = {s.identity: s for s in lab.session_list()}
        # the lab writes the presence once the session is registered: wait for the write
        wait_for(lambda: {quiet, named} <= {r.identity for r in presence.since(since, 10)})
        row = {r.identity: r for r in presence.since(since, 10)}
        assert row[quiet].left is None and row[quiet].last_seen >= since  # written at connect
        lp = opened[named].lesson_panel
        raws[1].update(lp.name, value="Noor <i>N</i>")
        wait_for(lambda: lp.student == "Noor <i>N</i>")
        for raw in raws:
            raw.close()
        wait_for(lambda: lab.session_count == 0)
        closed = time.time()
        assert ProgressStore(data).identities_since(since, 10) == []  # nothing was saved
        assert RunStore(data).owners_since(since, 10) == {}
        got = client.get("/api/class", headers=TEACHER).json()["sessions"]
        by_id = {r["identity"]: r for r in got}
        assert set(by_id) == {quiet, named}, got  # yesterday's is not today's
        for identity in (quiet, named):
            r = by_id[identity]
            assert r["mode"] == "left" and r["client"] is None and r["left"]["exact"]
            assert abs(r["left"]["at"] - closed) < 5.0
            assert r["left"]["time"] == time.strftime("%H:%M", time.localtime(r["left"]["at"]))
            assert r["run"] is None and r["lesson"] is None
        assert by_id[named]["name"] == "Noor <i>N</i>" and by_id[quiet]["name"] == ""
        # another process of the lab (one without these departures in memory) lists them too
        other = classview.class_state(_NoPages(), RunStore(data))
        assert {r["identity"] for r in other["sessions"]} == {quiet, named}
        assert all(r["left"]["exact"] for r in other["sessions"])
    finally:
        for raw in raws:
            raw.close()


class _NoPages:
    """A lab process with no page open (what the class view asks of a Lab)."""

    lecture = None
    lessons = None

    def session_summaries(self) -> list[Any]:
        return []


def test_the_class_views_queries_use_the_time_indexes(tmp_path: Path) -> None:
    """EXPLAIN QUERY PLAN of the three queries each poll of /api/class makes: each searches
    its table's index on the time column, none scans a table."""
    from app.lab import presence as presence_module
    from app.lessons import progress as progress_module
    from app.runs import store as store_module

    for make in (RunStore, ProgressStore, Presence):  # each makes its tables and indexes
        make(tmp_path)
    plans = {}
    with sqlite3.connect(tmp_path / "forcelab.sqlite") as db:
        for name, sql in (
            ("runs", store_module.OWNERS_SINCE),
            ("lesson_progress", progress_module.IDENTITIES_SINCE),
            ("presence", presence_module.SINCE),
        ):
            plans[name] = [row[3] for row in db.execute(f"EXPLAIN QUERY PLAN {sql}", (0.0, 10))]
    assert any("USING COVERING INDEX runs_created (created>?)" in p for p in plans["runs"])
    assert any("USING INDEX lesson_progress_updated (updated>?)" in p
               for p in plans["lesson_progress"])  # fmt: skip
    assert any("USING INDEX presence_last_seen (last_seen>?)" in p for p in plans["presence"])
    for name, plan in plans.items():
        assert not any(p.startswith("SCAN") for p in plan), (name, plan)


def test_presence_is_bounded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from app.lab import presence as presence_module

    monkeypatch.setattr(presence_module, "MAX_ROWS", 5)
    presence = Presence(tmp_path)
    now = time.time()
    presence.connected("ancient", now=now - presence_module.KEEP_S - 10)
    for i in range(8):
        presence.connected(f"{i:016x}", now=now + i)
    kept = [s.identity for s in presence.since(0.0, 100)]
    assert kept == [f"{i:016x}" for i in range(7, 2, -1)]  # the newest five; the old gone
