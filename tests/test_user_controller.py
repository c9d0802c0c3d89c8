"""A controller of one's own (sim.control.user, app.controllers): the worked answer against the
compiled controller, and the sandbox stopping a broken one's run only, with a clear message."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.controllers.library import ControllerLibrary
from app.controllers.sandbox import Limits, Sandbox
from app.lab.live import LiveRun, LoopFailed
from sim import run
from sim.control.user import ControllerFailed, LocalController, load_controller, source_of

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "lessons" / "controllers" / "paper.py"
BROKEN = Path(__file__).parent / "user_controllers" / "broken.py"
#: The worked answer and the kernel evaluate the same equations in another order (numpy's solve
#: against the kernel's LU, sums in another order): per sample they differ by rounding, ~1e-15
#: relative in V. The closed loop is stable, so the runs stay within rounding amplified by the
#: contact's stiffness: 3e-10 N of lambda was measured over 2 s of exp1. 1e-6 N is far above that
#: and far below any effect of an equation: one term of eq. (24) 0.1 % off (1.001 kd z) moves
#: lambda by 1.3e-4 N and q by 3e-7 rad within 1 s (measured); a force error the lessons check
#: is >= 1e-2 N.
LAMBDA_TOL = 1e-6  # [N]
Q_TOL = 1e-10  # [rad]


def local(path: Path, cls: str) -> LocalController:
    src = source_of(path, cls)
    return LocalController(load_controller(src), src.name)


def test_worked_answer_matches_the_compiled_controller() -> None:
    compiled = run("exp1", duration=1.0)
    mine = run("exp1", controller=local(PAPER, "Paper"), duration=1.0)
    assert mine.status == compiled.status == "finished"
    assert mine.controller.startswith("user:paper.py:Paper@")
    assert len(mine) == len(compiled) == 100
    assert np.max(np.abs(mine.data["lambda"] - compiled.data["lambda"])) < LAMBDA_TOL
    assert np.max(np.abs(mine.data["q"] - compiled.data["q"])) < Q_TOL
    # the gain-independent signals the loop records for it are the paper's own
    assert np.max(np.abs(mine.data["p"] - compiled.data["p"])) < Q_TOL


def test_a_request_for_H_is_refused_naming_what_may_be_read() -> None:
    with pytest.raises(ControllerFailed) as info:
        run("exp1", controller=local(BROKEN, "AsksH"), duration=0.1)
    text = str(info.value)
    assert "may not read 'H'" in text and "model-free" in text and "J_phix" in text


def test_the_sandboxed_answer_runs_as_in_process() -> None:
    box = Sandbox(source_of(PAPER, "Paper"))
    try:
        mine = run("exp1", controller=box, duration=0.2)
    finally:
        box.close()
    compiled = run("exp1", duration=0.2)
    assert box.network == "namespace" or box.network == "socket-disabled"
    assert np.max(np.abs(mine.data["lambda"] - compiled.data["lambda"])) < LAMBDA_TOL


@pytest.mark.parametrize(
    ("cls", "expected"),
    [
        ("Raises", "step() raised ValueError: a bug of mine"),
        ("Loops", "used more than its CPU time"),
        ("Hog", "MemoryError"),
        ("AsksH", "may not read 'H'"),
    ],
)
def test_a_broken_controller_stops_its_run_only(cls: str, expected: str) -> None:
    box = Sandbox(source_of(BROKEN, cls), Limits(cpu_per_sample=0.05, memory=256 << 20))
    with pytest.raises(ControllerFailed) as info:
        run("exp1", controller=box, duration=0.1)
    exc = info.value
    assert expected in str(exc) + exc.detail
    assert not box.alive  # its process was ended
    if cls in ("Raises", "Loops"):
        assert exc.t == pytest.approx(0.03)
        assert len(exc.trace) == 3  # type: ignore[attr-defined]  # the samples before it
        assert "broken.py" in exc.detail  # the student's own line in the traceback
    # the next run (another controller) is not affected
    assert run("exp1", duration=0.05).status == "finished"


def test_the_network_is_refused(tmp_path: Path) -> None:
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.setblocking(False)
    Path(str(BROKEN) + ".port").write_text(str(server.getsockname()[1]))
    box = Sandbox(source_of(BROKEN, "Net"))
    try:
        with pytest.raises(ControllerFailed) as info:
            run("exp1", controller=box, duration=0.05)
        assert "reset() raised" in str(info.value)
        assert "Network is unreachable" in str(info.value) or "disabled" in str(info.value)
        with pytest.raises(BlockingIOError):
            server.accept()  # nothing reached the listener
    finally:
        server.close()
        Path(str(BROKEN) + ".port").unlink()


def test_cli_runs_a_controller_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ok"
    args = ["run", "exp1", "--set", "duration=0.1", "--quiet", "--out"]
    assert main([*args, str(out), "--controller", f"{PAPER}:Paper"]) == 0
    assert (out / "trace.csv").read_text().count("\n") == 11  # header + 10 samples
    bad = tmp_path / "bad"
    assert main([*args, str(bad), "--controller", f"{BROKEN}:Raises"]) == 3
    err = capsys.readouterr().err
    assert "your controller failed at t = 0.0300 s" in err and 'broken.py", line' in err
    assert main([*args, str(bad), "--controller", "nofile.py"]) == 2


def test_the_lab_runs_a_choice_of_the_folder_and_reloads_a_changed_file(tmp_path: Path) -> None:
    (tmp_path / "paper.py").write_text(PAPER.read_text())
    (tmp_path / "broken.py").write_text(BROKEN.read_text())
    library = ControllerLibrary(tmp_path, Limits(cpu_per_sample=0.05), poll_s=0.0)
    names = library.current().names
    paper = next(n for n in names if ":Paper@" in n)
    live = LiveRun("exp1", controllers=library.resolver())
    live.change({"controller": paper, "duration": 0.1})
    assert live.advance(5) == 5 and live.controller == paper
    raises = next(n for n in names if ":Raises@" in n)
    live.change({"controller": raises})
    with pytest.raises(LoopFailed) as info:
        live.advance(10)
    assert "a bug of mine" in str(info.value) and "broken.py" in info.value.detail
    # a changed file is a new choice (its name carries the hash of its source)
    time.sleep(0.01)
    (tmp_path / "paper.py").write_text(PAPER.read_text() + "\n# edited\n")
    again = library.current().names
    assert paper not in again and any(":Paper@" in n for n in again)


LESSON = """+++
id = "mine"
number = 1
title = "The paper's controller, and yours"
section = "Section 3"
figures = []
objectives = ["Write eq. (40) and its observer."]

[[steps]]
id = "paper"
title = "The paper's"
text = "Set up, then Play."
run = 0.5
[steps.setup]
preset = "exp1"
[[steps.checkpoints]]
label = "force error below 3 N"
metric = "rms_force_error"
from = 0.0
below = 3.0

[[steps]]
id = "yours"
title = "Yours, with the same checkpoint"
text = "Choose your controller in the Controller list, set up, then Play."
run = 0.5
[steps.setup]
preset = "exp1"
controller = "student"
[[steps.checkpoints]]
label = "force error below 3 N"
metric = "rms_force_error"
from = 0.0
below = 3.0
+++
A lesson with a step for the student's controller.
"""


def test_a_lesson_step_checks_the_students_controller(tmp_path: Path) -> None:
    from app.lessons.lesson import check_lesson, load_lesson

    path = tmp_path / "01-mine.md"
    path.write_text(LESSON)
    lesson = load_lesson(path)
    assert lesson.steps[1].setup is not None and lesson.steps[1].setup.student
    answer = check_lesson(lesson, student=local(PAPER, "Paper"))
    assert [s.status for s in answer.steps] == ["finished", "finished"]
    assert answer.passed
    paper, yours = (s.results[0].value for s in answer.steps)
    assert yours == pytest.approx(paper, abs=LAMBDA_TOL)  # the same run, the same measure
    zeros = check_lesson(lesson, student=local(BROKEN, "Zero"))
    assert zeros.steps[0].results[0].passed and not zeros.steps[1].results[0].passed
    raises = check_lesson(lesson, student=local(BROKEN, "Raises"))
    assert raises.steps[1].status.startswith("failed: ")
    assert "a bug of mine" in raises.steps[1].detail
    none = check_lesson(lesson)
    assert none.steps[1].status == "needs your controller"


def test_a_live_trace_names_the_file_and_its_hash(tmp_path: Path) -> None:
    (tmp_path / "broken.py").write_text(BROKEN.read_text())
    library = ControllerLibrary(tmp_path, poll_s=0.0)
    zero = next(n for n in library.current().names if ":Zero@" in n)
    live = LiveRun("exp1", controllers=library.resolver())
    live.change({"controller": zero, "duration": 0.05})
    live.advance(2)
    source = live.trace().settings["controller_source"]
    assert source["class"] == "Zero" and source["file"].endswith("broken.py")
    assert zero.endswith("@" + source["sha256"][:12])
    assert live.trace().controller == zero
    live.engine.external.close()  # type: ignore[union-attr]
