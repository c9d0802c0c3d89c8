"""The Lesson folder of one client: choose a lesson, walk its steps, watch checkpoints live.

    Set up this step --post--> Inbox (the lab's own messages, app.lessons.lesson.Setup.messages)
    Worker --LiveMetrics (sim.study.metrics per lesson window, ~2 Hz)--> Snapshot --> show()

The panel watches the session's snapshots from its own small thread (at most WATCH_HZ), so the
session only creates it. A step's checkpoints count only while the lab's settings are the
step's set-up (app.lessons.lesson.Setup.differences): changing a gain or the friction by hand makes
the run an experiment of the student's own, and the panel says so. A checkpoint is decided
once the run has reached the end of its window (or failed, or finished); its value and verdict
are those the headless `forcelab lesson check` computes for the same run.

A step with a sweep ([steps.sweep]) has a **Run the sweep** button: the step's set-up at each
of the sweep's values, headless, in the session's run executor (app.runs.jobs.submit_sweep, one
of its bounded slots); the panel shows its progress, then the table value -> metric and the
sweep's checkpoints (app.lessons.lesson.evaluate_sweep, as `forcelab lesson check` does).

Progress (current step, checkpoints met, the prediction chosen and the short written answer
of each step, the run saved for it, the table of the sweep run for it) is saved under the
client's identity in the SQLite store (app.lessons.progress), which the teacher's class view
reads (app.web.classview).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from typing import Any

import viser

from app.lab import messages as m
from app.lab.snapshot import Snapshot, SnapshotSlot
from app.lab.worker import Worker
from app.lessons.lesson import CheckpointResult, Lesson, Step, evaluate, evaluate_sweep
from app.lessons.library import Catalogue, LessonLibrary, default_library
from app.lessons.progress import (
    MAX_ANSWER,
    Progress,
    ProgressStore,
    SweepTable,
    clean_answer,
    clean_name,
)
from app.runs.jobs import Busy, SweepJob
from app.ui.formulas import lesson_markdown
from app.ui.panel import bind, set_value
from app.ui.text import md_body, md_text
from sim.spec import SETTINGS
from sim.study.metrics import METRICS

log = logging.getLogger(__name__)

NONE = "(choose a lesson)"
#: Checkpoint marks: the Markdown renders raw HTML, so "met" is literally green. (Headless
#: Chromium here has no emoji font: ✅ would be a box; ✓ and ✗ are in DejaVu Sans.)
MET = '<span style="color:#2b8a3e">✓</span>'
NOT_MET = '<span style="color:#c92a2a">✗</span>'
WAITING = '<span style="color:#868e96">…</span>'

NO_ANSWER = "(your answer)"
#: Snapshots looked at per second, at most.
WATCH_HZ = 5.0
EPS = 1e-9

Windows = dict[tuple[float, float], dict[str, float]]
CompareHook = Callable[[str, str], None]


def lesson_label(lesson: Lesson) -> str:
    return f"{lesson.number} · {lesson.title}"


def _fmt(value: float, unit: str) -> str:
    if not math.isfinite(value):
        return "no value"
    return f"{value:.3g}{(' ' + unit) if unit else ''}"


def _setting_label(name: str) -> str:
    """A swept setting as its box in the lab's forms names it: 'μ', 'sag [m]', 'k_d' (the
    paper's notation, sim.spec.Setting.form_label); an unknown name as it is."""
    return SETTINGS[name].form_label if name in SETTINGS else name


def _metric_cell(metric: str, value: float, unit: str) -> str:
    """One value of a sweep's metric; `diverged` (1 or 0) says, too, what it means."""
    if metric == "diverged" and value in (0.0, 1.0):
        return f"{value:g} (the run stopped)" if value else f"{value:g} (ran to its end)"
    return _fmt(value, unit)


class LessonPanel:
    """The Lesson folder; `show(snapshot)` is called by its watcher thread."""

    def __init__(
        self,
        client: viser.ClientHandle,
        inbox: m.Inbox,
        slot: SnapshotSlot,
        worker: Worker,
        store: ProgressStore | None = None,
        lessons: dict[str, Lesson] | None = None,
        camera: Callable[[], None] | None = None,
        may_control: Callable[[], bool] | None = None,
        identity: str = "",
        library: LessonLibrary | None = None,
        executor: Any = None,
    ) -> None:
        self.client = client
        #: The run executor (app.runs.jobs.RunExecutor) that runs a step's sweep (None: none).
        self.executor = executor
        #: The client's identity (app.web.guard's cookie): progress is kept under it, so a
        #: reload brings it back without a typed name (the name is kept with it, as a label).
        self.identity = identity
        # Lecture mode: only the teacher's page sets up steps and saves the shared run.
        self.may_control = may_control or (lambda: True)
        self.inbox = inbox
        self.slot = slot
        self.worker = worker
        self.store = store
        # The lessons: given (tests), or a folder's (app.lessons.library), read again when its
        # files change; a broken file is an error line of the list, never a broken lab.
        self.library = None if lessons is not None else (library or default_library())
        self._catalogue: Catalogue | None = None
        if self.library is not None:
            self._catalogue = self.library.current()
            lessons = self._catalogue.lessons
        assert lessons is not None
        self.lessons = lessons
        self.camera = camera
        #: Filled by the comparison view (after the merge): called with the ids of two saved
        #: runs (app.runs.store) that a relative checkpoint has just compared: (earlier, this
        # step's).
        self.on_compare: CompareHook | None = None
        self.runs: dict[str, str] = {}  # step id -> the run saved when the step was measured
        self._saving: tuple[str, int] | None = None  # (step id, the run asked to be saved)
        self._saved_for: set[tuple[str, int]] = set()  # (step id, run number) saved already
        self._lock = threading.RLock()
        self.lesson: Lesson | None = None
        self.index = 0
        self.results: dict[str, Windows] = {}  # step id -> its run's metrics, per window
        self.met: dict[str, list[str]] = {}  # step id -> labels of the checkpoints met
        self.answers: dict[str, str] = {}  # step id -> the prediction chosen
        self.written: dict[str, str] = {}  # step id -> the short written answer
        self._dirty = False  # an answer typed and not yet saved (the watcher saves it)
        self.shown: list[CheckpointResult | None] = []
        self.sweeps: dict[str, SweepTable] = {}  # step id -> the table of its sweep
        self.sweep_results: dict[str, list[CheckpointResult]] = {}  # step id -> its verdicts
        self._job: tuple[str, str, SweepJob] | None = None  # (lesson, step id, the sweep running)
        self.student = ""
        self._labels = {lesson_label(x): x.id for x in self.lessons.values()}
        folder = f"the {self.library.directory.name}/ folder" if self.library else "the lessons"
        self._compared: set[tuple[str, str]] = set()

        gui = client.gui
        # First in the panel, closed: "open lesson 3" is one click at the top.
        with gui.add_folder("Lesson", order=-1.0, expand_by_default=False):
            self.name = gui.add_text(
                "Your name",
                "",
                hint="your progress is saved under this name: type the same after a reload",
            )
            self.choose = gui.add_dropdown(
                "Lesson", self._options(), initial_value=NONE, hint=f"the lessons of {folder}"
            )
            self.problems_md = gui.add_markdown(self._problems_text())
            self.head_md = gui.add_markdown("Choose a lesson above.")
            self.step_md = gui.add_markdown("")
            self.predict = gui.add_dropdown(
                "Your prediction", (NO_ANSWER,), initial_value=NO_ANSWER, visible=False
            )
            self.predict_md = gui.add_markdown("")
            self.answer = gui.add_text(
                "Your answer",
                "",
                multiline=True,
                visible=False,
                hint=f"a short answer in your words (at most {MAX_ANSWER} characters): saved "
                "with this step's run, for the teacher",
            )
            self.setup_button = gui.add_button(
                "Set up this step",
                icon=viser.Icon.SETTINGS,
                hint="load the step's preset, gains, controller, surface and friction",
                visible=False,
            )
            self.sweep_button = gui.add_button(
                "Run the sweep",
                icon=viser.Icon.PLAYER_PLAY,
                hint="run this step headless at each value of its sweep, then show the table",
                visible=False,
            )
            self.sweep_md = gui.add_markdown("")
            self.back = gui.add_button("Back", icon=viser.Icon.ARROW_LEFT, visible=False)
            self.next = gui.add_button("Next", icon=viser.Icon.ARROW_RIGHT, visible=False)
            self.state_md = gui.add_markdown("")
            self.checks_md = gui.add_markdown("")
            with gui.add_folder("Theory recap", expand_by_default=False):
                self.theory_md = gui.add_markdown("")
        self._connect()
        self._closed = threading.Event()
        self._watcher = threading.Thread(
            target=self._watch, name=f"forcelab-lesson-{client.client_id}", daemon=True
        )
        self._watcher.start()

    @classmethod
    def for_session(cls, session: Any, executor: Any) -> LessonPanel:
        """The panel of an app.lab.session.Session (its client, inbox, snapshots, worker, scene),
        saving progress next to the run store of `executor` (None: not saved)."""
        store = None
        if executor is not None:
            store = ProgressStore(executor.store.data_dir)
        return cls(
            session.client,
            session.inbox,
            session.slot,
            session.worker,
            store=store,
            camera=session.scene.camera_overview,
            may_control=session.panel.may_control,
            identity=getattr(session, "identity", ""),
            library=getattr(session, "lesson_library", None),
            executor=executor,
        )

    # --- the list of lessons: the folder's, as it is now ----------------------------------------
    def _options(self) -> tuple[str, ...]:
        """The dropdown: the lessons, then an error line per broken file (choosing it opens
        nothing; the message is under the list)."""
        # a file's name as one line of plain text (the dropdown shows text, never markup)
        names = (
            "".join(c if c.isprintable() else "\ufffd" for c in p.file)[:80]
            for p in self._problems()
        )
        broken = [f"⚠ {name}: not loaded" for name in names]
        return (NONE, *self._labels, *broken)

    def _problems(self) -> tuple[Any, ...]:
        return () if self._catalogue is None else self._catalogue.problems

    def _problems_text(self) -> str:
        lines = [
            f"⚠ **{md_text(p.file, 80)}**: {md_text(p.message, 400)}" for p in self._problems()
        ]
        return "  \n".join(lines)

    def refresh_lessons(self) -> bool:
        """Take the folder's lessons as they are now (app.lessons.library polls its files);
        True if they changed. An open lesson stays open, as its file now says."""
        if self.library is None:
            return False
        catalogue = self.library.current()
        with self._lock:
            if catalogue is self._catalogue:
                return False
            self._catalogue = catalogue
            self.lessons = catalogue.lessons
            self._labels = {lesson_label(x): x.id for x in self.lessons.values()}
            self.choose.options = self._options()
            self.problems_md.content = self._problems_text()
            if self.lesson is not None and self.lesson.id in self.lessons:
                self.lesson = self.lessons[self.lesson.id]
                self.index = min(self.index, len(self.lesson.steps) - 1)
                set_value(self.choose, lesson_label(self.lesson))
                self._render()
            return True

    # --- GUI callbacks (viser's pool): only requests from the browser -------------------------
    def _on(self, handle: Any, action: Callable[[], None]) -> None:
        def callback(event: viser.GuiEvent) -> None:
            if event.client is None:  # set by the server itself: not a request
                return
            with self._lock:
                action()

        bind(handle, callback)

    def _connect(self) -> None:
        self._on(self.choose, self._chosen)
        self._on(self.name, self._named)
        self._on(self.back, lambda: self.go(self.index - 1))
        self._on(self.next, lambda: self.go(self.index + 1))
        self._on(self.setup_button, self.set_up)
        self._on(self.sweep_button, self.run_sweep)
        self._on(self.predict, self._predicted)
        self._on(self.answer, self._wrote)

    def _chosen(self) -> None:
        label = self.choose.value
        self.select(self._labels.get(label))

    def _named(self) -> None:
        self.student = clean_name(self.name.value)
        if self.lesson is not None:
            self._restore()  # saved on the next change (not per keystroke of the name)
            self._render()

    def _predicted(self) -> None:
        step = self.step
        if step is not None and self.predict.value != NO_ANSWER:
            self.answers[step.id] = self.predict.value
            self._save()
            self._render_predict()

    def _wrote(self) -> None:
        """The answer box changed (a keystroke): kept now, saved by the watcher (not per key)."""
        step = self.step
        if step is None:
            return
        text = clean_answer(self.answer.value)
        if text != self.answer.value.strip():  # too long, or a control character: shown as kept
            set_value(self.answer, text)
        self.written[step.id] = text
        self._dirty = True

    def flush(self) -> None:
        """Save an answer typed since the last save."""
        with self._lock:
            if self._dirty:
                self._dirty = False
                self._save()

    # --- what the panel does (also called by tests) ---------------------------------------------
    @property
    def step(self) -> Step | None:
        return None if self.lesson is None else self.lesson.steps[self.index]

    def select(self, lesson_id: str | None) -> None:
        """Open a lesson (None: close it) at its saved step."""
        with self._lock:
            self.lesson = None if lesson_id is None else self.lessons[lesson_id]
            self.index = 0
            self.results, self.met, self.answers, self.written = {}, {}, {}, {}
            self.sweeps, self.sweep_results = {}, {}
            self._dirty = False
            self.shown = []
            self._compared.clear()
            self.runs, self._saving = {}, None
            self._saved_for.clear()
            # The worker's metric windows are the loop's: in a lecture only the teacher's lesson
            # sets them (a viewer choosing a lesson must not change what the teacher measures).
            if self.may_control():
                self.worker.metric_windows = () if self.lesson is None else self.lesson.windows()
            self._restore()
            self._render()

    def go(self, index: int) -> None:
        with self._lock:
            if self.lesson is None:
                return
            self.index = max(0, min(len(self.lesson.steps) - 1, index))
            self.shown = []
            self._save()
            self._render()

    def set_up(self) -> None:
        """Post the step's set-up to the session, as the lab's own controls would."""
        with self._lock:
            step = self.step
            if step is None or step.setup is None:
                return
            if not self.may_control():
                self.state_md.content = (
                    "Lecture mode: the teacher sets up each step on the shared run; follow along."
                )
                return
            mine = ""
            if step.setup.student:  # the step runs the controller the student chose
                mine = self.worker.live.student_controller
                if not mine:
                    self.state_md.content = (
                        "This step runs **your own controller**: choose it in the *Run* "
                        "folder's Controller list first, then press Set up this step."
                    )
                    return
            for event in step.setup.messages(mine):
                self.inbox.post(event)
            self.state_md.content = "Set up: press **Play** in the *Run* folder."
            if self.camera is not None:
                self.camera()

    def run_sweep(self) -> None:
        """Start the step's sweep in the run executor (its progress and table: poll_sweep)."""
        with self._lock:
            step, lesson = self.step, self.lesson
            if lesson is None or step is None or step.sweep is None or step.setup is None:
                return
            if self._job is not None and self._job[2].status == "running":
                self._set(self.sweep_md, "A sweep is running: wait for its table.")
                return
            if self.executor is None:
                self._set(self.sweep_md, "This lab has no run executor: sweeps cannot run here.")
                return
            try:
                job = self.executor.submit_sweep(
                    step.setup.settings(), step.sweep.setting, step.sweep.values, step.run,
                    step.sweep_windows(), owner=self.progress_key,
                )  # fmt: skip
            except (Busy, ValueError) as exc:
                self._set(self.sweep_md, f"The sweep did not start: {md_text(exc, 300)}")
                return
            self._job = (lesson.id, step.id, job)
            self.poll_sweep()

    def poll_sweep(self) -> None:
        """Show the running sweep's progress; once done, its table and checkpoints (watcher)."""
        with self._lock:
            if self._job is None:
                return
            lesson_id, step_id, job = self._job
            lesson = self.lessons.get(lesson_id)
            step = None
            if lesson is not None and step_id in [x.id for x in lesson.steps]:
                step = lesson.steps[lesson.step_index(step_id)]
            now, open_lesson = self.step, self.lesson
            here = (
                open_lesson is not None
                and now is not None
                and (open_lesson.id, now.id) == (lesson_id, step_id)
            )
            if job.status == "running":
                if here:
                    self._set(
                        self.sweep_md,
                        f"Sweeping {md_text(_setting_label(job.setting), 40)}: "
                        f"{100 * job.fraction:.0f} % of "
                        f"{len(job.values)} runs.",
                    )
                return
            self._job = None
            if job.status != "done" or step is None or step.sweep is None:
                if here:
                    self._set(self.sweep_md, f"The sweep failed: {md_text(job.error, 300)}")
                return
            rows = tuple(
                (p.value, p.metrics[(0.0, step.run)][step.sweep.metric]) for p in job.points
            )
            table = SweepTable(step.sweep.setting, step.sweep.metric, rows)
            results = evaluate_sweep(step, job.points)
            newly = {r.checkpoint.label for r in results if r.passed}
            if open_lesson is None or open_lesson.id != lesson_id:
                # the student has opened another lesson meanwhile: into that lesson's record
                self._save_elsewhere(lesson_id, step.id, table, newly)
                return
            self.sweeps[step.id] = table
            self.sweep_results[step.id] = results
            self.met[step.id] = sorted(set(self.met.get(step.id, [])) | newly)
            self._save()
            if here:
                self._render_sweep()
                self._render_checks(None)

    def _save_elsewhere(
        self, lesson_id: str, step_id: str, table: SweepTable, met: set[str]
    ) -> None:
        """A sweep's table and checkpoints met, into the saved progress of a lesson not open."""
        if self.store is None or not self.progress_key:
            return
        try:
            saved = self.store.load(self.progress_key, lesson_id)
            saved.sweeps[step_id] = table
            saved.met[step_id] = sorted(set(saved.met.get(step_id, [])) | met)
            self.store.save(self.progress_key, saved, label=self.student)
        except Exception:  # the lesson goes on without saving; the log says why
            log.exception("saving a sweep's table")

    def _render_sweep(self) -> None:
        step = self.step
        table = None if step is None else self.sweeps.get(step.id)
        if step is None or step.sweep is None or table is None:
            self._set(self.sweep_md, "")
            return
        unit = METRICS[table.metric][0] if table.metric in METRICS else ""
        # both columns left-aligned (a centred head stood apart from its left-aligned cells)
        head = (
            f"| {md_text(_setting_label(table.setting), 40)} | {md_text(table.metric, 40)} |\n"
            "|:--|:--|\n"
        )
        lines = [
            f"| {v:g} | {md_text(_metric_cell(table.metric, x, unit), 40)} |" for v, x in table.rows
        ]
        self._set(self.sweep_md, "**The sweep**\n\n" + head + "\n".join(lines))

    # --- progress --------------------------------------------------------------------------------
    @property
    def progress_key(self) -> str:
        """Under what progress is kept: the identity if the client has one, else the name."""
        return f"id:{self.identity}" if self.identity else self.student

    def _restore(self) -> None:
        if self.store is None or self.lesson is None or not self.progress_key:
            return
        saved = self.store.load(self.progress_key, self.lesson.id)
        if saved.updated == 0.0 and self.identity and self.student:  # another machine, a name
            saved = self.store.load_by_label(self.student, self.lesson.id)
        if saved.updated == 0.0:  # nothing saved yet under this name: keep where the student is
            return
        self.index = max(0, min(len(self.lesson.steps) - 1, saved.step))
        for step_id, labels in saved.met.items():
            self.met[step_id] = sorted(set(self.met.get(step_id, [])) | set(labels))
        self.answers = {**saved.predicted, **self.answers}
        self.written = {**saved.answers, **self.written}
        self.runs = {**saved.runs, **self.runs}
        self.sweeps = {**saved.sweeps, **self.sweeps}

    def _save(self) -> None:
        if self.store is None or self.lesson is None or not self.progress_key:
            return
        try:
            self.store.save(
                self.progress_key,
                Progress(
                    self.lesson.id,
                    self.index,
                    {k: list(v) for k, v in self.met.items()},
                    predicted=dict(self.answers),
                    answers=dict(self.written),
                    runs=dict(self.runs),
                    sweeps=dict(self.sweeps),
                ),  # fmt: skip
                label=self.student,
            )
        except Exception:  # the lesson goes on without saving; the log says why
            log.exception("saving lesson progress")

    # --- showing -------------------------------------------------------------------------------
    def _render(self) -> None:
        lesson, step = self.lesson, self.step
        visible = lesson is not None
        for handle in (self.back, self.next):
            handle.visible = visible
        if lesson is None or step is None:
            self.head_md.content = "Choose a lesson above."
            for md in (
                self.step_md,
                self.predict_md,
                self.state_md,
                self.checks_md,
                self.theory_md,
            ):
                md.content = ""
            self.predict.visible = False
            self.answer.visible = False
            self.setup_button.visible = False
            self.sweep_button.visible = False
            self.sweep_md.content = ""
            return
        figures = f"; {', '.join(lesson.figures)}" if lesson.figures else ""
        objectives = "\n".join(f"- {o}" for o in lesson.objectives)
        self.head_md.content = md_body(
            f"**Lesson {lesson.number}: {lesson.title}**  \n*{lesson.section}{figures}*\n\n"
            f"{objectives}"
        )
        n = len(lesson.steps)
        run = (
            f"\n\n*Run at least {step.run:g} s (Play), then read the checkpoints.*"
            if step.run
            else ""
        )
        if step.sweep is not None and not step.live_checkpoints:
            run = (
                f"\n\n*Press Run the sweep ({len(step.sweep.values)} runs of {step.run:g} s), "
                "then read the checkpoints; Play shows one value live.*"
            )
        self.step_md.content = lesson_markdown(
            f"#### Step {self.index + 1} of {n}: {step.title}\n\n{step.text.strip()}{run}"
        )
        self.back.disabled = self.index == 0
        self.next.disabled = self.index == n - 1
        self.setup_button.visible = step.setup is not None
        self.sweep_button.visible = step.sweep is not None
        self._render_sweep()
        self.state_md.content = ""
        self.theory_md.content = lesson_markdown(lesson.body)
        self._render_predict()
        written = self.written.get(step.id, "")
        if self.answer.value != written:
            set_value(self.answer, written)
        self.answer.visible = True
        self._render_checks(None)

    def _render_predict(self) -> None:
        step = self.step
        if step is None or step.predict is None:
            self.predict.visible = False
            self.predict_md.content = ""
            return
        p = step.predict
        options = (NO_ANSWER, *p.choices)
        if tuple(self.predict.options) != options:
            self.predict.options = options
        answer = self.answers.get(step.id, NO_ANSWER)
        if self.predict.value != answer:
            set_value(self.predict, answer)
        self.predict.visible = True
        text = f"**Predict:** {p.question}"
        if answer != NO_ANSWER:
            if p.answer is not None:
                expected = p.choices[p.answer]
                verdict = (
                    "as the lesson expects"
                    if answer == expected
                    else f"the lesson expects: *{expected}*"
                )
                text += f"  \nYou chose *{answer}*: {verdict}."
            if p.explain:
                text += f"  \n{p.explain}"
        self.predict_md.content = lesson_markdown(text)

    def _render_checks(self, note: str | None) -> None:
        step = self.step
        if step is None:
            return
        if note is not None:
            self._set(self.state_md, note)
        lines = []
        met = set(self.met.get(step.id, []))
        swept = self.sweep_results.get(step.id, [])
        for i, cp in enumerate(step.live_checkpoints + step.sweep_checkpoints):
            live = i < len(step.live_checkpoints)
            j = i - len(step.live_checkpoints)
            result = (
                (self.shown[i] if i < len(self.shown) else None)
                if live
                else (swept[j] if j < len(swept) else None)
            )
            unit = "" if cp.relative_to or cp.first_above is not None else METRICS[cp.metric][0]
            if result is not None:
                mark = MET if result.passed else NOT_MET
                detail = f"{_fmt(result.value, unit)} (needs {cp.threshold_text()})"
            elif cp.label in met:
                mark, detail = MET, "met in an earlier run"
            elif cp.on_sweep:
                mark = WAITING
                detail = f"needs {cp.threshold_text()}: press Run the sweep"
            else:
                mark = WAITING
                detail = f"needs {cp.threshold_text()}, measured {cp.t_from:g}-{cp.t_to:g} s"
            lines.append(f"{mark} {md_body(f'{cp.label}: {detail}')}")  # the mark is ours
        if lines:
            self._set(self.checks_md, "**Checkpoints**  \n" + "  \n".join(lines))
        else:
            self._set(self.checks_md, "")

    @staticmethod
    def _set(handle: viser.GuiMarkdownHandle, content: str) -> None:
        if handle.content != content:
            handle.content = content

    def show(self, snap: Snapshot) -> None:
        """Evaluate the current step's checkpoints on the latest snapshot (watcher thread)."""
        with self._lock:
            lesson, step = self.lesson, self.step
            if (
                self._saving is not None and snap.saved_run and snap.saved_serial == self._saving[1]
            ):  # the run is stored (by SaveRun, or by the lab itself when it finished)
                self.runs[self._saving[0]] = snap.saved_run
                self._saving = None
                self._save()  # the step's run, with what was predicted and written
            if lesson is None or step is None or step.setup is None or step.run <= 0.0:
                return
            differs = step.setup.differences(snap.preset, snap.base_preset, snap.t)
            if differs:
                self.shown = []
                self._render_checks(
                    "The lab is not set up for this step ("
                    + "; ".join(md_text(d, 300) for d in differs)  # names and values, as text
                    + "): press **Set up this step**."
                )
                return
            lm = snap.metrics
            if lm is None or not set(lesson.windows()) <= set(lm.by_window):
                return
            ended = lm.diverged or snap.status == "finished"
            if lm.t >= step.run - EPS or ended:
                self.results[step.id] = {w: dict(v) for w, v in lm.by_window.items()}
                if (
                    self.store is not None
                    and (step.id, lm.run) not in self._saved_for
                    and self.may_control()
                ):
                    # keep the step's run (trace, figures) for the comparison view
                    self._saved_for.add((step.id, lm.run))
                    self._saving = (step.id, lm.run)
                    self.inbox.post(m.SaveRun())
            decided = {w: dict(v) for w, v in lm.by_window.items() if ended or lm.t >= w[1] - EPS}
            results = evaluate(step, decided, self.results)
            self.shown = results
            newly = [r.checkpoint.label for r in results if r is not None and r.passed]
            before = set(self.met.get(step.id, []))
            if set(newly) - before:
                self.met[step.id] = sorted(before | set(newly))
                self._save()
            for r in results:
                ref = None if r is None else r.checkpoint.relative_to
                pair = (self.runs.get(ref or ""), self.runs.get(step.id))
                if ref is None or self.on_compare is None or None in pair:
                    continue
                if (ref, step.id) not in self._compared:
                    self._compared.add((ref, step.id))
                    self.on_compare(*pair)  # type: ignore[arg-type]
            if lm.diverged:
                state = f"The run failed at t = {lm.t:.2f} s."
            elif lm.t >= step.run - EPS or snap.status == "finished":
                state = f"Measured: the run reached {lm.t:.2f} s."
                if step.id in self.runs:
                    state += (
                        f" Saved as run [{self.runs[step.id]}](/api/runs/{self.runs[step.id]})."
                    )
            else:
                state = f"Running: t = {lm.t:.1f} s of {step.run:g} s."
            self._render_checks(state)

    def close(self) -> None:
        """The tab was closed: the watcher ends (a lecture's shared worker lives on)."""
        self._closed.set()  # it notices within half a second (its wait); no join here

    def _watch(self) -> None:
        seq = 0
        seen_alive = False
        period = 1.0 / WATCH_HZ
        stop = self._closed
        watched = self.slot
        while not stop.is_set():
            alive = self.worker.is_alive()
            seen_alive = seen_alive or alive
            if seen_alive and not alive:  # the session has closed
                return
            try:
                self.refresh_lessons()
                self.flush()
                self.poll_sweep()
            except Exception:  # a closing client may refuse messages
                log.exception("lesson list")
            slot = self.slot  # the session may show another loop (a lecture's branch)
            if slot is not watched:
                watched, seq = slot, 0
            snap = slot.wait_newer(seq, timeout=0.5)
            if snap is None:
                continue
            seq = snap.seq
            try:
                self.show(snap)
            except Exception:  # a closing client may refuse messages
                if seen_alive and not self.worker.is_alive():
                    return
                log.exception("lesson panel")
            stop.wait(period)


__all__ = ["LessonPanel", "lesson_label"]
