"""A session: one browser client's view of a live run, with its own replays.

    GUI callbacks --post--> Inbox --take--> Worker (owns the LiveRun) --put--> SnapshotSlot
                                                                                  |
    client scene and plots <--show-- Publisher (at most 30 Hz, latest snapshot only) <---+
                                     (a turn of the process's display thread, app.lab.display)

A `Loop` is the live run with its inbox, snapshot slot and worker thread. In sandbox mode each
session owns one; in lecture mode (`forcelab serve --lecture`) every session shows the one shared
loop, and only the teacher's panel may post to it.

A lecture's viewer may *branch*: the shared run as it stands (settings, recording, plant,
controller and sensor state: app.lab.live.LiveState) becomes a loop of the viewer's own, a
sandbox whose next sample is the shared run's; "Back to the lecture" shows the shared loop again.

Per session: viser's callback pool (shared), the worker, the publisher (one of the display's
sources) and a replay thread once a stored run is opened (app.runs.replay.ReplayPlayer). The
publisher drops snapshots it has no time for; the worker never waits for it. While the client
replays a stored run the publisher leaves the scene and the live plots to the replay (one
display lock for both).
"""

from __future__ import annotations

import hmac
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import viser

from app.controllers.library import ControllerLibrary
from app.lab import messages as m
from app.lab.display import DISPLAY, Display
from app.lab.live import LiveRun, LiveState
from app.lab.messages import Inbox
from app.lab.pacing import DEFAULT_SPEED, SPEEDS
from app.lab.snapshot import Snapshot, SnapshotSlot
from app.lab.teacher_schedule import TeacherSchedule
from app.lab.worker import Worker
from app.lessons.library import LessonLibrary
from app.runs.jobs import RunExecutor
from app.ui import broadcast
from app.ui.lesson_panel import LessonPanel
from app.ui.look import DEFAULT_LOOK, PageLook
from app.ui.panel import PLOT_HZ, LabPanel, ReplayPanel
from app.ui.scene import LabScene
from app.ui.text import md_text
from sim.engine.runner import Trace
from sim.spec import PresetError

log = logging.getLogger(__name__)

#: Frames per second pushed to the browser at most.
DISPLAY_HZ = 30.0
#: Frames per second drawn for all clients together, in both modes (one frame cost about 4-5 ms
#: of Python on this machine when this was set, 3-4 ms of the process since the frame cuts of
#: benchmarks/frame.py, under the GIL the loops need: measured, a lecture's shared loop fell to
#: a real-time factor of 0.12 with 30 viewers at full rate), and the least a client gets.
FRAME_BUDGET = 120.0
#: Frames per second for all the sandbox's clients together when its sessions run in lab
#: processes (app.lab.pool): shared among the processes, not each process's own (two processes
#: of 15 sessions drew up to twice the frames of one of 30). 180: 6 frames a second for each of
#: 30 students (issue 19 asks at least 4), at about 5 ms of CPU a frame (the snapshot, the
#: frame, viser's encoding) 0.9 of the two cores' 2 s a second.
POOL_FRAME_BUDGET = 180.0
LECTURE_MIN_HZ = 1.0
SANDBOX_MIN_HZ = 2.0
#: Seconds without a new snapshot (a paused run) after which a publisher refreshes what changes
#: without one (the teacher's schedule file).
IDLE_REFRESH = 0.25


#: A lecture's viewers that watch the shared run as the server draws it (app.ui.scene.LabScene
#: `needs_own` False) build only their panel's frames (the status, the charts): a frame of
#: the panel alone costs a fraction of a scene's, and the viewers share these budgets of
#: them (measured: docs/performance.md, "One encoding for all lecture viewers").
PANEL_BUDGET = 400.0  # panel frames per second, all viewers together
PLOT_BUDGET = 100.0  # live charts' redraws per second, all viewers together
PLOT_MIN_HZ = 0.5


def shared_panel_hz(viewers: int) -> tuple[float, float]:
    """(panel frames, chart redraws) per second for each of `viewers` lecture viewers."""
    if viewers <= 0:
        return DISPLAY_HZ, PLOT_HZ
    panel = min(DISPLAY_HZ, max(LECTURE_MIN_HZ, PANEL_BUDGET / viewers))
    return panel, min(PLOT_HZ, panel, max(PLOT_MIN_HZ, PLOT_BUDGET / viewers))


def sandbox_plot_hz(display_hz: float) -> float:
    """A sandbox session's chart redraws per second: a third of its display frames, as at the
    full rate (PLOT_HZ = 10 of DISPLAY_HZ = 30); the scene keeps every frame. 30 students at 6
    frames a second: charts twice a second (their series are computed only then,
    app.lab.snapshot.LazySeries)."""
    return min(PLOT_HZ, max(PLOT_MIN_HZ, display_hz * PLOT_HZ / DISPLAY_HZ))


def shared_display_hz(
    clients: int, min_hz: float = LECTURE_MIN_HZ, budget: float = FRAME_BUDGET
) -> float:
    """Frames per second for each of `clients` clients sharing `budget` frames a second (at most
    DISPLAY_HZ: with FRAME_BUDGET up to four clients each see every frame)."""
    if clients <= 0:
        return DISPLAY_HZ
    return min(DISPLAY_HZ, max(min_hz, budget / clients))


DEFAULT_PRESET = "exp1"
#: Wrong teacher tokens allowed per connection and per address within ATTEMPT_WINDOW seconds.
ATTEMPTS_PER_CONNECTION = 5
ATTEMPTS_PER_ADDRESS = 20
ATTEMPT_WINDOW = 60.0
#: Most branches of one lecture at once (each is a loop, i.e. a worker thread, of its own: as
#: many as the sandbox's sessions, app.lab.viser_lab.MAX_SESSIONS).
MAX_BRANCHES = 40
#: Seconds a branch waits for the shared loop to hand over its state.
CAPTURE_TIMEOUT = 10.0


class Attempts:
    """Wrong teacher tokens, counted per key (a connection, an address) over a sliding window:
    `allowed(*keys)` is False while any key has used its attempts; `failed(*keys)` counts one.

    At 5 per minute per connection and 20 per address a guesser tries 28 800 tokens a day from
    one address: a token of token_urlsafe(12) (96 bits) does not fall, a short one chosen by a
    teacher takes days rather than the seconds it took at 2 000 guesses per second."""

    def __init__(
        self,
        per_connection: int = ATTEMPTS_PER_CONNECTION,
        per_address: int = ATTEMPTS_PER_ADDRESS,
        window: float = ATTEMPT_WINDOW,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.limits = {"connection": per_connection, "address": per_address}
        self.window = window
        self.clock = clock
        self._seen: dict[tuple[str, str], list[float]] = {}
        self._lock = threading.Lock()

    def _recent(self, key: tuple[str, str], now: float) -> list[float]:
        times = [t for t in self._seen.get(key, []) if now - t < self.window]
        if times:
            self._seen[key] = times
        else:
            self._seen.pop(key, None)
        return times

    def wait(self, connection: str, address: str) -> float:
        """0.0 if a try is allowed now, else the seconds until one is."""
        now = self.clock()
        with self._lock:
            waits = []
            for kind, value in (("connection", connection), ("address", address)):
                times = self._recent((kind, value), now)
                if len(times) >= self.limits[kind]:
                    waits.append(self.window - (now - times[-self.limits[kind]]))
            return max(waits, default=0.0)

    def failed(self, connection: str, address: str) -> None:
        now = self.clock()
        with self._lock:
            for key in (("connection", connection), ("address", address)):
                self._seen.setdefault(key, []).append(now)
            while len(self._seen) > 10_000:
                del self._seen[next(iter(self._seen))]


class TokenThrottled(RuntimeError):
    """Too many wrong teacher tokens from this connection or address."""

    def __init__(self, wait: float) -> None:
        super().__init__(f"too many wrong teacher tokens: try again in {wait:.0f} s")
        self.wait = wait


class Publisher:
    """Shows the latest snapshot in the client's scene and panel, at most `hz` times a second:
    one source of the process's display thread (app.lab.display), which gives it its turns."""

    def __init__(
        self,
        slot: SnapshotSlot,
        scene: LabScene,
        panel: LabPanel,
        name: str,
        lock: threading.Lock | None = None,
        hz: float = DISPLAY_HZ,
        display: Display = DISPLAY,
    ) -> None:
        self.name = name
        self.slot = slot
        self.scene = scene
        self.panel = panel
        self.lock = lock if lock is not None else threading.Lock()
        self.hz = hz  # may change (a lecture shares a budget among its viewers)
        #: Frames per second at most while the scene draws nodes of its own (a lecture's
        #: viewer with an overlay, a branch: a whole frame); None: `hz` always.
        self.own_hz: float | None = None
        self.display = display
        self.frames = 0
        self.show_time = 0.0  # [s] spent showing, in all
        self._seq = 0  # the snapshot shown last
        self._next = 0.0  # [perf_counter s] the next frame's earliest time
        self._quiet_since = time.perf_counter()  # the last frame or refresh
        self._running = False

    def start(self) -> None:
        self._running = True
        self.display.add(self)

    def is_alive(self) -> bool:
        return self._running

    def stop(self, timeout: float = 2.0) -> None:
        """No more frames; returns once a frame under way has been shown."""
        self._running = False
        self.display.remove(self, timeout)

    def period(self) -> float:
        hz = self.hz
        if self.own_hz is not None and self.scene.needs_own:
            hz = min(hz, self.own_hz)
        return 1.0 / hz

    def show(self, snap: Snapshot) -> None:
        """One frame: the scene unless a replay has it, then the panel. One atomic block: viser
        wakes its sending loop once per frame, not once per message (each wake is a write to
        its event loop's socket)."""
        with self.lock, self.scene.client.atomic():
            if not self.panel.replaying:
                self.scene.show(snap)
            self.panel.show(snap)

    def turn(self, now: float) -> float:
        """The display's turn: a frame of the latest snapshot if it is newer than the one shown
        and the frame is due; while none comes (a paused run), what changes without one (the
        teacher's schedule file) every IDLE_REFRESH seconds."""
        if now < self._next:
            return self._next
        snap = self.slot.latest()
        if snap is None or snap.seq <= self._seq:
            if now - self._quiet_since >= IDLE_REFRESH:
                self._quiet_since = now
                with self.lock:
                    self.panel.refresh_schedule()
            return self._quiet_since + IDLE_REFRESH
        start = time.perf_counter()
        try:
            self.show(snap)
        except Exception:  # a closing client may refuse messages: stop quietly
            if self._running:
                log.exception("publisher %s", self.name)
        self._seq = snap.seq
        self.frames += 1
        self.show_time += time.perf_counter() - start
        self._quiet_since = now
        self._next = start + self.period()
        return self._next


#: Frames per second of a lecture's shared scene, drawn once for all its clients (viser's
#: server-level scene: one build and, app.ui.broadcast, one encoding a frame).
LECTURE_SCENE_HZ = 20.0


class LecturePublisher(threading.Thread):
    """Draws the lecture's shared run into the server-level scene (`LabScene(server)`), which
    every client of the lecture shows unless it draws its own (app.ui.scene.LabScene): one
    build a frame for all viewers, and with app.ui.broadcast one encoding."""

    def __init__(self, slot: SnapshotSlot, scene: LabScene, hz: float = LECTURE_SCENE_HZ) -> None:
        super().__init__(name="forcelab-publish-lecture", daemon=True)
        self.slot = slot
        self.scene = scene
        self.hz = hz
        self.frames = 0
        self.show_time = 0.0  # [s] spent drawing, in all
        self._stop_event = threading.Event()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop_event.set()
        if self.is_alive():
            self.join(timeout)

    def run(self) -> None:
        seq = 0
        while not self._stop_event.is_set():
            snap = self.slot.wait_newer(seq, timeout=0.25)
            if snap is None:
                continue
            start = time.perf_counter()
            try:
                self.scene.show(snap)  # in one atomic block: one window for every connection
            except Exception:
                if self._stop_event.is_set():
                    return
                log.exception("lecture publisher")
            seq = snap.seq
            self.frames += 1
            spent = time.perf_counter() - start
            self.show_time += spent
            self._stop_event.wait(max(0.0, 1.0 / self.hz - spent))


class Loop:
    """A live run and the worker that owns it: one per session, or one shared (lecture)."""

    def __init__(
        self,
        executor: RunExecutor | None = None,
        preset: str = DEFAULT_PRESET,
        name: str = "forcelab-worker",
        owner: str = "",
        live: LiveRun | None = None,
        controllers: ControllerLibrary | None = None,
        schedule: TeacherSchedule | None = None,
    ) -> None:
        self.inbox = Inbox()
        self.slot = SnapshotSlot()
        self.live = (
            live
            if live is not None
            else LiveRun(
                preset,
                controllers=controllers.resolver() if controllers is not None else None,
                lab_schedule=schedule.events if schedule is not None else None,
            )
        )

        def save(trace: Trace) -> str:
            assert executor is not None
            return executor.save_live(trace, owner=owner)  # the run belongs to the session's client

        self.worker = Worker(
            self.live,
            self.inbox,
            self.slot,
            speed=SPEEDS[DEFAULT_SPEED],
            on_save=save if executor is not None else None,
            name=name,
            display=DISPLAY,  # the process's one thread runs every session's turns
        )

    def start(self) -> None:
        if not self.worker.is_alive():
            self.worker.start()

    def stop(self) -> None:
        self.worker.stop()

    def latest(self) -> Snapshot | None:
        return self.slot.latest()


class SwitchedInbox(Inbox):
    """An inbox that forwards to another one, which may change: a lecture viewer's panel posts
    to the shared loop (refused by its gate) or, once branched, to the viewer's own loop."""

    def __init__(self, target: Inbox) -> None:  # no queue of its own
        self.target = target

    def post(self, event: m.Event) -> None:
        self.target.post(event)

    def set_speed(self, speed: float | None) -> None:
        self.target.set_speed(speed)

    def take(self) -> m.Pending:
        return self.target.take()

    def wait(self, timeout: float) -> bool:
        return self.target.wait(timeout)

    def wake(self) -> None:
        self.target.wake()

    def pending(self) -> bool:
        return self.target.pending()

    def listen(self, listener: Callable[[], None]) -> None:
        self.target.listen(listener)


class Lecture:
    """Lecture mode: one shared loop; the clients that gave the teacher token control it."""

    def __init__(self, loop: Loop, token: str) -> None:
        if not token:
            raise ValueError("the teacher token must not be empty")
        self.loop = loop
        self._token = token.encode()
        self._teachers: set[int] = set()
        self._lock = threading.Lock()
        #: Places for the viewers' branches (each a loop of its own).
        self.branches = threading.BoundedSemaphore(MAX_BRANCHES)
        #: The shared run's scene on the server, drawn once for all (start_broadcast).
        self.scene: LabScene | None = None
        self.publisher: LecturePublisher | None = None

    def start_broadcast(self, server: viser.ViserServer, look: PageLook = DEFAULT_LOOK) -> None:
        """Draw the shared run into `server`'s scene from now on, for every client at once, in
        the sizes of the server's `look` (projector mode)."""
        broadcast.install()  # one encoding of a frame for all the connections that send it
        self.scene = LabScene(server)
        self.scene.set_projector(look.projector)
        self.publisher = LecturePublisher(self.loop.slot, self.scene)
        self.publisher.start()

    def stop_broadcast(self) -> None:
        if self.publisher is not None:
            self.publisher.stop()

    def check(self, typed: str) -> bool:
        return check_token(typed, self._token)

    def make_teacher(self, client_id: int) -> None:
        with self._lock:
            self._teachers.add(client_id)
        log.info("client %s is a teacher of the lecture", client_id)

    def forget(self, client_id: int) -> None:
        with self._lock:
            self._teachers.discard(client_id)

    def is_teacher(self, client_id: int) -> bool:
        with self._lock:
            return client_id in self._teachers


def check_token(typed: str, token: bytes) -> bool:
    """The typed token is the teacher's (constant time)."""
    return hmac.compare_digest(typed.encode("utf-8", "replace"), token)


class Session:
    """The view of one client: its scene, panel, publisher and replays, on a live loop.

    `identity` is the client's (app.web.guard's cookie, handed over by the relay): the runs it
    saves are its own, it may rename and delete those; the teacher (the token typed in the
    panel, or sent as a header on the lab's upgrade) may rename and delete every run.
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        executor: RunExecutor | None = None,
        preset: str = DEFAULT_PRESET,
        lecture: Lecture | None = None,
        *,
        identity: str = "",
        address: str = "unknown",
        teacher_token: str | None = None,
        attempts: Attempts | None = None,
        teacher: bool = False,
        lesson_library: LessonLibrary | None = None,
        controllers: ControllerLibrary | None = None,
        look: PageLook = DEFAULT_LOOK,
        schedule: TeacherSchedule | None = None,
    ) -> None:
        self.client = client
        self.executor = executor
        #: The lessons this server shows (None: the built-in lessons/; app.lessons.library).
        self.lesson_library = lesson_library
        cid = client.client_id
        self.identity = identity
        self.address = address
        self.attempts = attempts or Attempts()
        self._token = teacher_token.encode() if teacher_token else None
        self._teacher = teacher and self._token is not None
        self.lecture = lecture
        self.owns_loop = lecture is None
        self.loop = (
            Loop(
                executor,
                preset,
                f"forcelab-worker-{cid}",
                owner=identity,
                controllers=controllers,
                schedule=schedule,
            )  # fmt: skip
            if lecture is None
            else (lecture.loop)
        )
        self.inbox = self.loop.inbox
        self.slot = self.loop.slot
        self.live = self.loop.live
        self.worker = self.loop.worker
        self.display_lock = threading.Lock()
        # A lecture's client shows the server's scene of the shared run (Lecture.scene) until
        # it needs nodes of its own (an overlay, a replay, a branch: app.ui.scene.LabScene).
        self.scene = LabScene(client, shared=lecture is not None and lecture.scene is not None)
        if lecture is not None and lecture.scene is not None:
            self.scene.shared_factor = lecture.scene.factor
        gate: Callable[[], str | None] | None = None
        if lecture is not None:
            gate = self._lecture_gate
        #: What the panel posts to: the loop shown (a lecture viewer may switch to a branch).
        self.panel_inbox = SwitchedInbox(self.inbox)
        self.panel = LabPanel(
            client,
            self.panel_inbox,
            self.scene,
            gate=gate,
            check_token=self.check_token if lecture is not None else None,
            on_teacher=self._became_teacher if lecture is not None else None,
            controllers=controllers if lecture is None else None,
            schedule=schedule,
        )
        if look != DEFAULT_LOOK:
            self.panel.set_look(look)
        if self._teacher and lecture is not None:
            lecture.make_teacher(cid)
        self.replay = ReplayPanel(
            client,
            executor.store if executor is not None else None,
            self.scene,
            self.panel,
            self.display_lock,
            self.redraw,
            may_change=self.may_change,
            # Sandbox with a teacher token: the token is typed under Replay & compare (it may
            # rename and delete every run); a lecture has it at the top of the panel.
            check_token=self.check_token if lecture is None and self._token else None,
            on_teacher=self._became_teacher,
        )
        self.publisher = Publisher(
            self.slot, self.scene, self.panel, f"forcelab-publish-{cid}", self.display_lock
        )
        self.panel.on_redraw = self._redraw_view
        self.panel.on_saved = self.replay.refresh_list
        self.lesson_panel = LessonPanel.for_session(self, executor)  # the Lesson folder
        self.lesson_panel.on_compare = self._lesson_compare
        #: A lecture viewer's own loop, branched from the shared one (None: watching it).
        self.branch_loop: Loop | None = None
        self._branch_lock = threading.Lock()  # one branch or return at a time (a double click)
        if lecture is not None:
            self._add_branch_controls()

    def _lesson_compare(self, run_a: str, run_b: str) -> None:
        """A lesson step compares its run with an earlier step's: show them side by side in
        Replay & compare (the earlier run replayed, this one overlaid)."""

        def shown() -> None:
            self.lesson_panel.state_md.content += (
                "  \nThe two runs are side by side in *Replay & compare* "
                "(**Back to live** there returns)."
            )

        self.compare(run_a, run_b, then=shown)

    def compare(
        self, run_a: str, run_b: str | None = None, then: Callable[[], None] | None = None
    ) -> None:
        """Show stored run_a in Replay & compare, run_b overlaid (the lesson's comparison, the
        class view's). In a thread: the runs may still be being written, and the caller (the
        lesson's watcher, an HTTP request) must not wait for them."""

        def show() -> None:
            opened = (
                self.replay.open_pair(run_a, run_b, wait=10.0) if run_b else self.replay.open(run_a)
            )
            if opened and then is not None:
                then()

        threading.Thread(target=show, name=f"forcelab-compare-{self.client.client_id}",
                         daemon=True).start()  # fmt: skip

    # --- a lecture viewer's branch ----------------------------------------------------------------
    def _add_branch_controls(self) -> None:
        gui = self.client.gui
        with gui.add_folder("Branch", order=-0.5, expand_by_default=False):
            self.branch_md = gui.add_markdown(
                "Try the shared run yourself: **Branch** copies it as it is now (settings and "
                "state) into a sandbox of your own; **Back to the lecture** returns."
            )
            self.branch_button = gui.add_button(
                "Branch", icon=viser.Icon.GIT_BRANCH, visible=not self.is_teacher
            )
            self.back_button = gui.add_button(
                "Back to the lecture", icon=viser.Icon.ARROW_BACK, visible=False
            )

        def clicked(action: Callable[[], str | None]) -> Callable[[viser.GuiEvent], None]:
            def callback(event: viser.GuiEvent) -> None:
                if event.client is None:
                    return
                refusal = action()
                if refusal is not None:
                    self.branch_md.content = f"⚠ {md_text(refusal)}"

            return callback

        self.branch_button.on_click(clicked(self.branch))
        self.back_button.on_click(clicked(self.back_to_lecture))

    @property
    def branched(self) -> bool:
        return self.branch_loop is not None

    def branch(self, timeout: float = CAPTURE_TIMEOUT) -> str | None:
        """Copy the shared run as it stands into a loop of this viewer's own (paused; its next
        sample is the shared run's next sample); None if done, else why not."""
        with self._branch_lock:
            return self._branch(timeout)

    def _branch(self, timeout: float) -> str | None:
        lecture = self.lecture
        if lecture is None:
            return "only a lecture's run can be branched"
        if self.branch_loop is not None:
            return "this page has branched already: Back to the lecture first"
        if self.is_teacher:
            return "the teacher drives the shared run itself"
        if not lecture.branches.acquire(blocking=False):
            return f"the lecture has {MAX_BRANCHES} branches already: try again later"
        box: list[LiveState] = []
        done = threading.Event()

        def reply(state: LiveState) -> None:
            box.append(state)
            done.set()

        lecture.loop.inbox.post(m.Capture(reply))  # changes nothing: no gate
        if not done.wait(timeout):
            lecture.branches.release()
            return "the shared run did not hand over its state: try again"
        try:
            live = LiveRun.branched(box[0])
            loop = Loop(self.executor, name=f"forcelab-branch-{self.client.client_id}",
                        owner=self.identity, live=live)  # fmt: skip
        except PresetError as exc:  # what cannot be copied (a controller of one's own)
            lecture.branches.release()
            return str(exc)
        except Exception:
            lecture.branches.release()
            raise
        loop.worker.metric_windows = lecture.loop.worker.metric_windows
        loop.start()  # before it is shown: the lesson's watcher ends with a stopped worker
        self._show_loop(loop, gate=None)
        self.branch_loop = loop
        self.branch_md.content = (
            f"**Your branch** of the lecture's run at t = {live.t:.3f} s: a sandbox of your own "
            "(press Play). **Back to the lecture** returns to the shared run."
        )
        self.branch_button.visible = False
        self.back_button.visible = True
        return None

    def back_to_lecture(self) -> str | None:
        """Show the shared run again; the branch's loop stops."""
        with self._branch_lock:
            return self._back()

    def _back(self) -> str | None:
        loop = self.branch_loop
        if self.lecture is None or loop is None:
            return "this page is watching the lecture already"
        self._show_loop(self.lecture.loop, gate=self._lecture_gate)
        self.branch_loop = None
        loop.stop()
        self.lecture.branches.release()
        self.branch_md.content = "Back on the lecture's shared run."
        self.branch_button.visible = True
        self.back_button.visible = False
        return None

    def _show_loop(self, loop: Loop, gate: Callable[[], str | None] | None) -> None:
        """This page shows and controls `loop` from now on (a branch, or the lecture's again)."""
        old = self.publisher
        old.stop()
        self.loop = loop
        self.owns_loop = loop is not (self.lecture.loop if self.lecture else None)
        self.inbox, self.slot = loop.inbox, loop.slot
        self.live, self.worker = loop.live, loop.worker
        self.panel_inbox.target = loop.inbox
        self.panel.gate = gate
        self.panel.refresh_gate()
        self.panel._settings_version = -1  # show the settings of the loop shown now
        self.panel._shown_gain.clear()
        self.panel._shown_world.clear()
        self.scene.world_version = -(10**9)  # draw the world of the loop shown now
        lecture = self.lecture
        self.scene.shared = (
            lecture is not None and loop is lecture.loop and lecture.scene is not None
        )  # fmt: skip
        lp = self.lesson_panel
        with lp._lock:
            lp.inbox, lp.slot, lp.worker = loop.inbox, loop.slot, loop.worker
        self.publisher = Publisher(
            loop.slot, self.scene, self.panel, old.name, self.display_lock, old.hz
        )
        self.publisher.own_hz = old.own_hz
        self.publisher.start()

    def check_token(self, typed: str) -> bool:
        """The teacher token typed in the panel: throttled per connection and per address."""
        assert self._token is not None
        connection = f"{self.address}#{self.client.client_id}"
        wait = self.attempts.wait(connection, self.address)
        if wait > 0.0:
            log.warning("teacher token: %s throttled for %.0f s", connection, wait)
            raise TokenThrottled(wait)
        if check_token(typed, self._token):
            return True
        self.attempts.failed(connection, self.address)
        return False

    def _became_teacher(self) -> None:
        self._teacher = True
        if self.lecture is not None:
            self.lecture.make_teacher(self.client.client_id)

    @property
    def teacher(self) -> bool:
        """This client gave the teacher token (lecture or sandbox)."""
        return self._teacher or self.is_teacher

    def may_change(self, rec: Any) -> str | None:
        """None if this client may rename or delete the stored run `rec`, else why not."""
        if self.teacher:
            return None
        if self.identity and getattr(rec, "owner", "") == self.identity:
            return None
        return "this run is not yours: only the client that made it (or the teacher) may change it"

    @property
    def is_teacher(self) -> bool:
        return self.lecture is not None and self.lecture.is_teacher(self.client.client_id)

    def _lecture_gate(self) -> str | None:
        assert self.lecture is not None
        if self.lecture.is_teacher(self.client.client_id):
            return None
        return "this page has not given the teacher token"

    def _redraw_view(self) -> None:
        """The current frame again: the replay's if one is open, else the live run's."""
        if not self.replay.redraw():
            self.redraw()

    def redraw(self) -> None:
        """Show the latest live snapshot again (after a replay gave the view back)."""
        snap = self.slot.latest()
        if snap is not None:
            self.publisher.show(snap)

    def start(self) -> None:
        self.loop.start()
        self.publisher.start()
        self.scene.camera_overview()

    def close(self) -> None:
        """The tab was closed: stop showing, then (sandbox) stop computing."""
        self.publisher.stop()
        self.replay.close()
        self.lesson_panel.close()
        if self.lecture is not None:
            self.lecture.forget(self.client.client_id)
        if self.owns_loop:
            self.loop.stop()
        if self.branch_loop is not None and self.lecture is not None:
            self.branch_loop = None
            self.lecture.branches.release()

    def latest(self) -> Snapshot | None:
        return self.slot.latest()
