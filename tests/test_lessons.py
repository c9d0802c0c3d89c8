"""The lessons: every lesson loads, its scripted steps meet every checkpoint (`forcelab lesson
check`), bad lessons are refused with the file, step and key, and an unreachable checkpoint is
reported as broken.

Every lesson runs in the default suite, each step with its negative control (lesson 7's
model-based baseline runs in the compiled engine now: its check takes about 2 s).
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.lab import messages as m
from app.lessons.lesson import (
    LESSONS_DIR,
    TEMPLATE,
    Checkpoint,
    LessonError,
    check_lesson,
    evaluate,
    find_lesson,
    load_lesson,
    load_lessons,
)
from sim.engine.runner import run
from sim.study.metrics import METRICS, check_metric, window_metrics
from tests.lesson_files import one_step_lesson, write_lesson

LESSONS = load_lessons()


def test_the_issue_lessons_exist_in_order() -> None:
    numbers = [lesson.number for lesson in LESSONS.values()]
    assert numbers == sorted(numbers) and set(range(14)) <= set(numbers)
    for lesson in LESSONS.values():
        assert lesson.section and lesson.objectives and lesson.body.strip()
        # lesson 7 reproduces a claim, not a figure; lesson 9 shows s and sigma (eqs. 16, 31),
        # which the paper never plots; lesson 13 starts off the path, which no figure does
        assert lesson.figures or lesson.number in (7, 9, 13)


@pytest.mark.parametrize("lesson_id", list(LESSONS))
def test_lesson_check_passes(lesson_id: str) -> None:
    report = check_lesson(LESSONS[lesson_id])
    assert report.passed, report.table()
    ran = [s for s in report.steps if s.status != "no run"]
    assert ran, "a lesson that runs nothing checks nothing"
    assert sum(len(s.results) for s in report.steps) >= 2


#: The steps whose checkpoints have no negative control yet (issue 20): their checkpoints pass
#: with the cause removed too (lesson 4's "controller knows" ratio that holds
#: whether or not it knows, lesson 6's eq. (45) check without an initial error) or compare
#: "about the same" (lesson 6's eq46).
#: A step leaves this list when it gets a negative control that fails; a new step never enters
#: it.
WITHOUT_NEGATIVE = {
    "surface": {"knows"},
    "quaternion": {"eq45", "eq46"},
}


def test_every_step_with_checkpoints_has_a_negative_control_or_is_listed() -> None:
    missing = {
        lesson.id: {s.id for s in lesson.steps if s.checkpoints and s.negative is None}
        for lesson in LESSONS.values()
    }
    assert {k: v for k, v in missing.items() if v} == WITHOUT_NEGATIVE


def test_template_loads_and_passes() -> None:
    lesson = load_lesson(TEMPLATE)
    report = check_lesson(lesson)
    assert report.passed, report.table()


def test_readme_names_every_metric() -> None:
    text = (LESSONS_DIR / "README.md").read_text()
    for name in METRICS:
        assert f"`{name}`" in text, name


def test_find_by_number_or_id() -> None:
    assert find_lesson("1", LESSONS).id == "friction"
    assert find_lesson("friction", LESSONS).number == 1
    with pytest.raises(LessonError, match="no lesson 'nine'"):
        find_lesson("nine", LESSONS)


# --- the headless check plays what the lab plays ---------------------------------------------
def test_check_measures_what_sim_runner_measures() -> None:
    """Lesson 0's first step through the lab's messages gives sim.engine.runner.run's numbers."""
    lesson = LESSONS["tour"]
    report = check_lesson(lesson)
    trace = run("exp1", duration=2.0)
    expected = window_metrics(trace.data, 1.0, 2.0)
    by_metric = {r.checkpoint.metric: r.value for r in report.steps[0].results}
    assert by_metric["mean_force"] == pytest.approx(expected["mean_force"], rel=1e-6)
    assert by_metric["p90_position_error"] == pytest.approx(
        expected["p90_position_error"], rel=1e-6
    )


def test_setup_messages_are_the_labs() -> None:
    """A step's set-up is the lab's LoadPreset then one ChangeSettings in sim.spec's names, and
    the settings it gives are what the file says (read independently of the loader here)."""
    step = LESSONS["model-free"].steps[1]
    assert step.setup is not None
    events = step.setup.messages()
    assert [type(e) for e in events] == [m.LoadPreset, m.ChangeSettings]
    change = events[1].settings  # type: ignore[union-attr]
    # the step names no gain set: the lab's default, the printed one (its gains set by value)
    assert change["gains"] == "paper" and change["controller"] == "paper" and change["kd"] == 5000
    assert change["friction"] == "none"
    # its [[steps.schedule]] table: the friction nobody modelled, from t = 0.25 s
    assert change["schedule"] == ({"at": 0.25, "friction": "lugre", "joint_coulomb": 2.0},)
    s = step.setup.settings()
    assert s.friction.name == "none" and s.gains.kd == 5000.0 and s.T == change["T"]
    later = step.setup.settings_at(0.25)
    assert later.friction.name == "lugre" and later.joint_friction.coulomb == (2.0,) * 6


def test_a_setup_takes_any_setting_of_the_run_model(tmp_path: Path) -> None:
    """Every flat setting is a set-up key: the sensors too (one table for every reader)."""
    text = GOOD.replace('preset = "exp2"', 'preset = "exp2"\nforce_noise = 0.5', 1)
    assert text != GOOD
    lesson = load_lesson(write(tmp_path, text))
    setup = lesson.steps[0].setup
    assert setup is not None and setup.settings().sensors.force_noise == 0.5
    bad = GOOD.replace('preset = "exp2"', 'preset = "exp2"\nforce_noise = -1.0', 1)
    with pytest.raises(LessonError, match=r"key 'setup.force_noise': force_noise = -1.0"):
        load_lesson(write(tmp_path, bad))


# --- metrics -----------------------------------------------------------------------------------
def test_window_metrics_against_hand_computed_values() -> None:
    t = np.arange(0.0, 1.0, 0.1)
    n = len(t)
    dx = np.zeros((n, 6))
    dx[:, 0] = 0.003  # 3 mm
    dx[:, 1] = 0.004  # 4 mm: |dp| = 5 mm
    data = {
        "t": t,
        "lambda": 20.0 + np.arange(n, dtype=float),  # error 0 .. 9 N
        "lambda_d": np.full(n, 20.0),
        "dx": dx,
        "z": np.zeros((n, 6)),
        "orient_err": np.full(n, 0.002),
        "phi": np.zeros(n),
        "f_f": np.zeros((n, 3)),
    }
    w = window_metrics(data, 0.5, 1.0)  # samples 5 .. 9 (t = 0.5 .. 0.9)
    assert w["samples"] == 5
    assert window_metrics(data, 0.5, 0.9)["samples"] == 4  # [from, to): t = 0.9 is left out
    assert w["max_force_error"] == pytest.approx(9.0)
    assert w["rms_force_error"] == pytest.approx(math.sqrt(np.mean(np.arange(5, 10) ** 2)))
    assert w["p90_force_error"] == pytest.approx(np.percentile(np.arange(5, 10), 90))
    assert w["final_force_error"] == pytest.approx(9.0)
    assert w["rms_position_error"] == pytest.approx(5.0)
    assert w["max_orientation_error"] == pytest.approx(2.0)
    empty = window_metrics(data, 2.0, 3.0)
    assert empty["samples"] == 0 and math.isnan(empty["rms_force_error"])
    with pytest.raises(ValueError, match="unknown metric 'rms_force'"):
        check_metric("rms_force")


def test_a_nan_value_never_passes() -> None:
    cp = Checkpoint("x", "rms_force_error", 0.0, 1.0, below=5.0)
    assert not cp.passes(math.nan)
    assert cp.passes(4.9) and not cp.passes(5.0)


def test_relative_checkpoint_waits_for_the_earlier_step() -> None:
    step = LESSONS["friction"].steps[1]
    window = (1.0, 10.0)
    mine = {window: {k: 1.0 for k in METRICS}}
    results = evaluate(step, mine, {})
    relative = [i for i, c in enumerate(step.checkpoints) if c.relative_to]
    assert relative and all(results[i] is None for i in relative)
    theirs = {"exp1": {window: {k: 2.0 for k in METRICS}}}
    results = evaluate(step, mine, theirs)
    assert all(results[i] is not None and results[i].value == 0.5 for i in relative)  # type: ignore[union-attr]


# --- bad lessons are refused ---------------------------------------------------------------
GOOD = one_step_lesson()


def write(tmp_path: Path, text: str) -> Path:
    return write_lesson(tmp_path, textwrap.dedent(text))


def test_the_good_one_loads(tmp_path: Path) -> None:
    lesson = load_lesson(write(tmp_path, GOOD))
    assert lesson.steps[0].checkpoints[0].window == (0.5, 1.0)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            'preset = "exp2"',
            'preset = "exp9"',
            r"50-t.md, step 'a', key 'setup.preset': unknown preset 'exp9'",
        ),
        (
            'metric = "rms_force_error"',
            'metric = "rms_force"',
            r"step 'a', key 'checkpoints\[0\].metric': unknown metric",
        ),
        ('title = "A"', 'title = "A"\ncolour = "red"', r"step 'a', key 'colour': unknown key"),
        (
            'preset = "exp2"',
            'preset = "exp2"\nfriction = "sand"',
            r"step 'a', key 'setup.friction': friction = 'sand' is not allowed: one of none, paper",
        ),
        (
            'preset = "exp2"',
            'preset = "exp2"\nmu = -1',
            r"key 'setup.mu': mu = -1 is not allowed: mu >= 0",
        ),
        (
            'preset = "exp2"',
            'preset = "exp2"\n[steps.setup.gains]\nkd = -5',
            r"key 'setup.gains.kd': gain kd = -5.0 is not allowed: k_d > 0, eq. \(24\)",
        ),
        (
            'preset = "exp2"',
            'preset = "exp2"\n[steps.setup.gains]\nkp = 1',
            r"key 'setup.gains.kp': unknown gain",
        ),
        (
            'preset = "exp2"',
            'preset = "exp2"\ncontroller = "pid"',
            r"key 'setup.controller': controller = 'pid' is not allowed: one of paper, ref10",
        ),
        (
            'preset = "exp2"',
            'preset = "exp2"\nsurface = "torus"',
            r"key 'setup.surface': surface = 'torus' is not allowed: one of plane, sphere",
        ),
        (
            "from = 0.5",
            "from = 0.5\nto = 2.0",
            r"key 'checkpoints\[0\].to': needs 0 <= from < to <= run",
        ),
        ("below = 100.0", "", r"key 'checkpoints\[0\]': needs below, above or both"),
        (
            "below = 100.0",
            'below = 100.0\nrelative_to = "zz"',
            r"key 'checkpoints\[0\].relative_to': 'zz' is not an earlier step",
        ),
        ("run = 1.0", "run = 20.0", r"key 'run': 20 s is longer than the run"),
        ("number = 50", 'number = "fifty"', r"50-t.md, key 'number': needs an integer"),
        ("+++\nBody.", "Body.", r"no closing \+\+\+ line"),
    ],
)
def test_bad_lessons_are_refused_with_file_step_and_key(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    assert old in GOOD
    with pytest.raises(LessonError, match=message):
        load_lesson(write(tmp_path, GOOD.replace(old, new, 1)))


def test_duplicate_step_ids_are_refused(tmp_path: Path) -> None:
    text = GOOD.replace("+++\nBody.", '[[steps]]\nid = "a"\ntitle = "B"\ntext = "y"\n+++\nBody.')
    with pytest.raises(LessonError, match=r"step 'a', key 'id': two steps have this id"):
        load_lesson(write(tmp_path, text))


def test_an_unreachable_checkpoint_is_reported_broken(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """A force error below 1e-6 N after 0.5 s: no run of exp2 meets it; the check says so."""
    lesson = load_lesson(write(tmp_path, GOOD.replace("below = 100.0", "below = 1e-6")))
    report = check_lesson(lesson)
    assert not report.passed
    (result,) = report.steps[0].results
    assert not result.passed and result.value > 1e-6
    assert "FAIL" in report.table()


def test_cli_lesson_list_and_check(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["lesson", "list"]) == 0
    out = capsys.readouterr().out
    assert "friction" in out and "model-free" in out
    assert main(["lesson", "check", "0"]) == 0
    out = capsys.readouterr().out
    assert "PASS" in out and "-> passes" in out
    assert main(["lesson", "check", "nine"]) == 2


def test_cli_exits_non_zero_on_a_broken_lesson(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    write(tmp_path, GOOD.replace("below = 100.0", "below = 1e-6"))
    assert main(["lesson", "check", "all", "--dir", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert "FAIL" in captured.out and "broken lessons: t" in captured.err


# --- negative controls: a checkpoint must fail without the lesson's cause ---------------------
#: exp2 at the printed gains: the force error after 0.5 s is well below 100 N (GOOD's check),
#: and with K_p a million times larger the loop leaves its region within the second.
NEGATIVE_FAILS = """
[steps.negative]
removed = "a sane K_p: a million times the printed one"
[steps.negative.gains]
Kp = 2e6
"""
#: k_eps acts on the orientation only: the force check passes without it as well.
NEGATIVE_PASSES = """
[steps.negative]
removed = "the orientation gain (k_eps tiny), which this force check does not depend on"
[steps.negative.gains]
k_eps = 1e-6
"""


def _with_negative(block: str) -> str:
    return GOOD.replace("+++\nBody.", block.lstrip("\n") + "+++\nBody.")


def test_a_negative_control_merges_over_the_steps_setup(tmp_path: Path) -> None:
    lesson = load_lesson(write(tmp_path, _with_negative(NEGATIVE_FAILS)))
    neg = lesson.steps[0].negative
    assert neg is not None and neg.removed.startswith("a sane K_p")
    assert neg.setup.preset == "exp2" and neg.setup.settings().gains.Kp[0] == 2e6


def test_a_negative_control_that_changes_nothing_is_refused(tmp_path: Path) -> None:
    same = '[steps.negative]\nremoved = "nothing"\npreset = "exp2"\n'
    with pytest.raises(LessonError, match=r"step 'a', key 'negative': changes nothing"):
        load_lesson(write(tmp_path, _with_negative(same)))


def test_a_lesson_whose_negative_control_fails_passes(tmp_path: Path) -> None:
    report = check_lesson(load_lesson(write(tmp_path, _with_negative(NEGATIVE_FAILS))))
    neg = report.steps[0].negative
    assert neg is not None and neg.failed and report.passed and not report.broken_negatives
    assert "fails, as it must" in report.table()


def test_a_lesson_whose_negative_control_passes_is_reported_broken(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """The step's own checkpoints pass, but they pass without the cause too: broken, exit 1."""
    write(tmp_path, _with_negative(NEGATIVE_PASSES))
    report = check_lesson(load_lesson(tmp_path / "50-t.md"))
    assert all(r.passed for r in report.steps[0].results)  # the step itself passes
    assert report.broken_negatives == ["a"] and not report.passed
    assert main(["lesson", "check", "all", "--dir", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert "PASSES: BROKEN" in captured.out and "negative control passes" in captured.out
    assert "broken lessons: t" in captured.err


# --- the live lab measures the same ---------------------------------------------------------
def test_the_live_worker_measures_what_the_check_measures() -> None:
    """A real Worker thread plays lesson 0's step as fast as it can; its snapshots' metrics
    over the step's windows are the headless check's values."""
    import time as _time

    from app.lab.live import LiveRun
    from app.lab.snapshot import SnapshotSlot
    from app.lab.worker import Worker

    lesson = LESSONS["tour"]
    step = lesson.steps[0]
    assert step.setup is not None
    inbox, slot = m.Inbox(), SnapshotSlot()
    worker = Worker(LiveRun("exp2"), inbox, slot, speed=None, name="test-lesson-worker")
    worker.metric_windows = lesson.windows()
    for event in step.setup.messages():
        inbox.post(event)
    worker.start()
    try:
        inbox.post(m.Play())
        deadline = _time.monotonic() + 120.0
        snap = slot.latest()
        while _time.monotonic() < deadline:
            snap = slot.latest()
            if snap is not None and snap.status == "finished" and snap.metrics is not None:
                if snap.metrics.t >= snap.preset.duration - 1e-9:
                    break
            _time.sleep(0.1)
        assert snap is not None and snap.status == "finished", snap and snap.status
        assert snap.metrics is not None and not snap.metrics.diverged
        assert step.setup.differences(snap.preset, snap.base_preset) == []
        live = evaluate(step, {w: dict(v) for w, v in snap.metrics.by_window.items()}, {})
    finally:
        worker.stop()
    headless = check_lesson(replace(lesson, steps=(step,))).steps[0].results
    assert [r.value for r in live if r is not None] == pytest.approx(
        [r.value for r in headless], rel=1e-9
    )
    assert all(r is not None and r.passed for r in live)


def test_progress_is_kept_per_student_and_lesson(tmp_path: Path) -> None:
    from app.lessons.progress import Progress, ProgressStore

    store = ProgressStore(tmp_path)
    assert store.load("ada", "friction").step == 0
    store.save("  Ada   L ", Progress("friction", 2, {"exp1": ["a", "b"]}))
    store.save("Bob", Progress("friction", 1, {}))
    again = ProgressStore(tmp_path).load("Ada L", "friction")  # a new server, the same file
    assert (again.step, again.met) == (2, {"exp1": ["a", "b"]}) and again.updated > 0
    assert ProgressStore(tmp_path).load("Bob", "friction").step == 1
    assert set(store.lessons_of("Ada L")) == {"friction"}
    with pytest.raises(ValueError, match="student name"):
        store.save("   ", Progress("friction"))


# --- every lesson in a real lab session --------------------------------------------------------
def test_every_lesson_and_step_sets_up_in_a_lab_session() -> None:
    """A real Lab (viser server) and one websocket client: the Lesson folder opens every
    lesson, shows every step, and "Set up this step" makes the session run that step's
    settings (the same rule the panel counts checkpoints by)."""
    import time as _time

    import msgspec
    import viser
    from websockets.sync.client import connect

    from app.lab.viser_lab import Lab

    camera = {
        "type": "ViewerCameraMessage",
        "wxyz": [1.0, 0.0, 0.0, 0.0],
        "position": [1.0, -1.0, 1.0],
        "fov": 1.0,
        "near": 0.01,
        "far": 100.0,
        "image_height": 480,
        "image_width": 640,
        "look_at": [0.4, 0.0, 0.4],
        "up_direction": [0.0, 0.0, 1.0],
    }
    lab = Lab()
    try:
        url = f"ws://127.0.0.1:{lab.port}"
        protocol = f"viser-v{viser.__version__}"
        with connect(url, subprotocols=[protocol], max_size=None) as ws:  # type: ignore[list-item]
            ws.recv(timeout=20)
            ws.send(msgspec.msgpack.encode(camera))
            deadline = _time.monotonic() + 30.0
            while not lab.sessions and _time.monotonic() < deadline:
                _time.sleep(0.1)
            (session,) = lab.sessions.values()
            panel = session.lesson_panel
            assert set(panel.lessons) == set(LESSONS)
            for lesson in LESSONS.values():
                panel.select(lesson.id)
                assert f"Lesson {lesson.number}: {lesson.title}" in panel.head_md.content
                assert session.worker.metric_windows == lesson.windows()
                for i, step in enumerate(lesson.steps):
                    panel.go(i)
                    assert f"Step {i + 1} of {len(lesson.steps)}: {step.title}" in (
                        panel.step_md.content
                    )
                    assert panel.predict.visible == (step.predict is not None)
                    if step.setup is None:
                        continue
                    panel.set_up()
                    setup = step.setup
                    deadline = _time.monotonic() + 30.0
                    problems: list[str] = ["no snapshot"]
                    while problems and _time.monotonic() < deadline:
                        snap = session.latest()
                        if snap is not None and snap.k == 0:
                            problems = setup.differences(snap.preset, snap.base_preset)
                        _time.sleep(0.05)
                    assert problems == [], f"{lesson.id}/{step.id}: {problems}"
            panel.select(None)
            assert session.worker.metric_windows == ()
    finally:
        lab.stop()
