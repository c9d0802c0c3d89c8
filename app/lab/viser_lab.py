"""The live lab: a viser server on an internal loopback port, one Session per browser client.

Sandbox mode: every client has its own live loop. Lecture mode: one shared loop that every
client watches; the clients that give the teacher token control it (app.lab.session.Lecture).

The browser never talks to this port: FastAPI serves viser's client under /lab/ and relays its
websocket here (app.web.relay), so the lab has one public port.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

import viser

from app.controllers.library import ControllerLibrary
from app.lab.presence import Presence
from app.lab.session import (
    DISPLAY_HZ,
    FRAME_BUDGET,
    LECTURE_MIN_HZ,
    SANDBOX_MIN_HZ,
    Attempts,
    Lecture,
    Loop,
    Session,
    sandbox_plot_hz,
    shared_display_hz,
    shared_panel_hz,
)
from app.lab.snapshot import Snapshot
from app.lab.teacher_schedule import TeacherSchedule
from app.lessons.library import LessonLibrary
from app.runs.jobs import RunExecutor
from app.ui.look import DEFAULT_LOOK, PageLook
from app.ui.panel import PLOT_HZ

log = logging.getLogger(__name__)

LAB_TITLE = "ForceLab · CRS A465"
#: Most live sessions at once (sandbox mode: one loop, i.e. one worker thread, per client).
#: Beyond it a new client gets full_message and no loop (docs/reliability.md: the load held).
#: $FORCELAB_MAX_SESSIONS overrides it when the server starts.
MAX_SESSIONS = int(os.environ.get("FORCELAB_MAX_SESSIONS", "40"))
#: Most clients of a lecture (each a view of the one shared loop: scene, panel, publisher).
MAX_LECTURE_VIEWERS = 150
#: Most live sessions from one client address (sandbox mode): one address cannot take the lab.
#: $FORCELAB_MAX_SESSIONS_PER_ADDRESS overrides it when the server starts.
MAX_SESSIONS_PER_ADDRESS = int(os.environ.get("FORCELAB_MAX_SESSIONS_PER_ADDRESS", "6"))
#: Tickets of the relay kept at most (a connection that never reached viser is forgotten).
MAX_TICKETS = 1000
#: Most departures remembered (identity -> when its last tab closed; the class view's).
MAX_DEPARTURES = 1000


@dataclass(frozen=True)
class Visitor:
    """Who is behind a lab connection, as the relay saw its HTTP upgrade (app.web.relay)."""

    identity: str = ""
    address: str = "unknown"
    teacher: bool = False
    #: Markdown shown at the top of the new session's panel (app.lab.pool: "the lab's process
    #: for your session stopped at HH:MM"); '' for none.
    notice: str = ""
    #: Markdown shown instead of a session ('' admits): the limits a pool of lab processes
    #: checks for all of them at once (app.lab.pool.LabPool.admit), not one process alone.
    refusal: str = ""


@dataclass(frozen=True)
class SessionSummary:
    """What the class view reads of one live session (app.web.classview), picklable: a lab
    process sends these to the server's process (app.lab.pool)."""

    client: int  # the session's number (as snapshots() numbers it)
    identity: str
    teacher: bool
    mode: str  # "sandbox", "lecture" or "branch"
    #: The Lesson folder's state: (student, lesson or None, step index, met, predicted,
    #: written, runs, sweeps), as app.web.classview._where takes them.
    lesson: tuple[Any, ...]
    t: float | None  # [s] of the latest snapshot (None: none yet)
    status: str
    preset: str


def summarize(session: Session, number: int) -> SessionSummary:
    """The SessionSummary of `session`, numbered `number` (read under its lesson panel's lock)."""
    lp = session.lesson_panel
    with lp._lock:
        lesson = (lp.student, lp.lesson, lp.index, dict(lp.met), dict(lp.answers),
                  dict(lp.written), dict(lp.runs), dict(lp.sweeps))  # fmt: skip
    snap = session.latest()
    mode = "sandbox" if session.lecture is None else ("branch" if session.branched else "lecture")
    return SessionSummary(
        client=number,
        identity=session.identity,
        teacher=bool(session.teacher),
        mode=mode,
        lesson=lesson,
        t=None if snap is None else round(snap.t, 3),
        status="" if snap is None else snap.status,
        preset="" if snap is None else snap.base_preset,
    )


def per_address_message(limit: int) -> str:
    return (
        f"**This address has {limit} lab sessions open already** (the most one address may "
        "have): close another tab of the lab and reload this one."
    )


def full_message(limit: int) -> str:
    return (
        f"**The lab is full ({limit} sessions): try again later.** "
        "Closing this tab and reopening it in a few minutes is enough."
    )


def _notify(session: Session, text: str) -> Callable[[], None]:
    """Tell a teacher's lab page that the comparison is open (ids only: no user text)."""

    def done() -> None:
        session.client.add_notification("Class view", text, auto_close_seconds=8.0)

    return done


#: The session number /api/live shows for the shared loop of a lecture.
LECTURE_SESSION = 0


class Lab:
    """Viser server plus the sessions of its clients (sandbox: one loop per client; lecture:
    one shared loop, controlled by the clients holding `teacher_token`)."""

    def __init__(
        self,
        executor: RunExecutor | None = None,
        host: str = "127.0.0.1",
        max_sessions: int = MAX_SESSIONS,
        *,
        lecture: bool = False,
        teacher_token: str | None = None,
        max_per_address: int = MAX_SESSIONS_PER_ADDRESS,
        lessons: LessonLibrary | None = None,
        controllers: ControllerLibrary | None = None,
        look: PageLook = DEFAULT_LOOK,
        schedule: TeacherSchedule | None = None,
        frame_budget: float = FRAME_BUDGET,
    ) -> None:
        self.executor = executor
        #: Frames per second this lab's clients share (a lab process: its part of the pool's).
        self.frame_budget = frame_budget
        #: The teacher's schedule every run of every session takes (`serve --schedule FILE`).
        self.schedule = schedule
        #: How every page opens (`forcelab serve --projector --graphics fast`).
        self.look = look
        #: The lessons every session shows (None: the built-in lessons/).
        self.lessons = lessons
        #: The controllers of one's own every session may choose (None: none).
        self.controllers = controllers
        self.max_per_address = max_per_address
        self.teacher_token = teacher_token
        #: Wrong teacher tokens, throttled per connection and per address (session.Attempts).
        self.attempts = Attempts()
        self._tickets: dict[str, Visitor] = {}
        self.visitors: dict[int, Visitor] = {}
        # A lecture's viewers have no loop of their own: they may be more than the sandbox's.
        self.max_sessions = max(max_sessions, MAX_LECTURE_VIEWERS) if lecture else max_sessions
        self.refused = 0  # clients turned away because the lab was full
        self._starting_ids: set[int] = set()  # clients whose session is being built
        self._gone: set[int] = set()  # of those, the ones that disconnected meanwhile
        self._starting = 0  # sessions being set up (counted against max_sessions)
        self.lecture: Lecture | None = None
        if lecture:
            if not teacher_token:
                raise ValueError("lecture mode needs a teacher token")
            shared = Loop(executor, name="forcelab-worker-lecture", schedule=schedule)
            self.lecture = Lecture(shared, teacher_token)
            shared.start()
        with contextlib.redirect_stdout(io.StringIO()):  # viser prints its internal URL: hide it
            self.server = viser.ViserServer(host=host, port=0, label=LAB_TITLE, verbose=False)
        self.server.gui.configure_theme(
            show_share_button=False,  # share links contact an outside service
            control_width="large",
            brand_color=(40, 90, 160),
        )
        if self.lecture is not None:  # the shared run's scene: drawn once, for every client
            self.lecture.start_broadcast(self.server, look)
        self.sessions: dict[int, Session] = {}
        #: identity -> (time.time() its tab closed, it was the teacher's): since this server
        #: started, at most MAX_DEPARTURES (the class view's "left at", app.web.classview).
        self._departures: dict[str, tuple[float, bool]] = {}
        #: Who opened the lab and when their last page closed, in the store's SQLite (every
        #: process of the lab writes its own pages; app.web.classview reads them all).
        self.presence = Presence(executor.store.data_dir) if executor is not None else None
        self._lock = threading.Lock()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def session_count(self) -> int:
        with self._lock:
            return len(self.sessions)

    # --- who is behind a connection (the relay tells, app.web.relay.Doorman) -------------------
    def expect(
        self,
        ticket: str,
        identity: str,
        address: str,
        teacher: bool,
        *,
        notice: str = "",
        refusal: str = "",
    ) -> None:
        with self._lock:
            self._tickets[ticket] = Visitor(identity, address, teacher, notice, refusal)
            while len(self._tickets) > MAX_TICKETS:
                del self._tickets[next(iter(self._tickets))]

    def forget_ticket(self, ticket: str) -> None:
        with self._lock:
            self._tickets.pop(ticket, None)

    def admit(self, ticket: str, identity: str, address: str, teacher: bool) -> int:
        """The relay's doorman (app.web.relay.Doorman): expect the visitor; the viser port."""
        self.expect(ticket, identity, address, teacher)
        return self.port

    def visitor(self, client: viser.ClientHandle) -> Visitor:
        """The relay's word on this client (its upstream path holds the ticket); a client that
        came in without the relay (viser's port is loopback-only) is anonymous."""
        try:
            conn = self.server._websock_server._live_connections[client.client_id]
            query = parse_qs(urlsplit(conn.request.path).query)  # type: ignore[union-attr]
            ticket = query.get("ticket", [""])[0]
        except (AttributeError, KeyError, TypeError):
            ticket = ""
        with self._lock:
            return self._tickets.get(ticket, Visitor())

    def _connect(self, client: viser.ClientHandle) -> None:
        visitor = self.visitor(client)
        with self._lock:  # a place is reserved before the session starts (no race past the limit)
            full = len(self.sessions) + self._starting >= self.max_sessions
            same = sum(v.address == visitor.address for v in self.visitors.values())
            crowded = (
                self.lecture is None
                and visitor.address != "unknown"
                and same >= self.max_per_address
            )
            if full or crowded or visitor.refusal:
                self.refused += 1
            else:
                self._starting += 1
                self.visitors[client.client_id] = visitor
                self._starting_ids.add(client.client_id)
        if full:  # no loop for this client: a message in its panel, nothing else
            log.warning("lab full (%d sessions): client %s refused", self.max_sessions,
                        client.client_id)  # fmt: skip
            client.gui.add_markdown(full_message(self.max_sessions))
            return
        if crowded:
            log.warning("address %s has %d sessions: client %s refused", visitor.address,
                        same, client.client_id)  # fmt: skip
            client.gui.add_markdown(per_address_message(self.max_per_address))
            return
        if visitor.refusal:  # the pool's limits, over all its processes (app.lab.pool)
            log.warning("client %s refused by the pool", client.client_id)
            client.gui.add_markdown(visitor.refusal)
            return
        if visitor.notice:  # above the session's folders: built first
            client.gui.add_markdown(visitor.notice, order=-10.0)
        try:
            session = Session(
                client,
                self.executor,
                lecture=self.lecture,
                identity=visitor.identity,
                address=visitor.address,
                teacher_token=self.teacher_token,
                attempts=self.attempts,
                teacher=visitor.teacher,
                lesson_library=self.lessons,
                controllers=self.controllers,
                look=self.look,
                schedule=self.schedule,
            )
        except Exception:
            log.exception("could not start a session for client %s", client.client_id)
            with self._lock:
                self._starting -= 1
                self.visitors.pop(client.client_id, None)
                self._starting_ids.discard(client.client_id)
                self._gone.discard(client.client_id)
            raise
        if self.lecture is not None:
            session.panel.on_teacher = self._teacher_hook(session)
        with self._lock:
            self._starting -= 1
            self._starting_ids.discard(client.client_id)
            # The tab may have closed while its session was being built (under load that takes
            # seconds): _disconnect found nothing to close then, so close it here.
            gone = client.client_id in self._gone
            self._gone.discard(client.client_id)
            if not gone:
                self.sessions[client.client_id] = session
        if gone:
            session.close()
            return
        self._note_presence(session, closed=False)
        self._share_display()
        session.start()

    def _teacher_hook(self, session: Session) -> Callable[[], None]:
        def became_teacher() -> None:
            assert self.lecture is not None
            self.lecture.make_teacher(session.client.client_id)
            self._share_display()

        return became_teacher

    def _share_display(self) -> None:
        """The clients share a budget of frames per second (self.frame_budget). Lecture: the
        teacher sees every frame, the viewers share the budget. Sandbox: every session shares
        it, and its worker publishes snapshots only as often as they are shown."""
        with self._lock:
            sessions = list(self.sessions.values())
        if self.lecture is None:
            hz = shared_display_hz(len(sessions), SANDBOX_MIN_HZ, self.frame_budget)
            for s in sessions:
                s.publisher.hz = hz
                s.worker.publish_hz = hz
                s.panel.plot_hz = sandbox_plot_hz(hz)
            return
        viewers = sum(not s.is_teacher for s in sessions)
        # a whole frame (a scene of its own)
        hz = shared_display_hz(viewers, LECTURE_MIN_HZ, self.frame_budget)
        panel_hz, plot_hz = shared_panel_hz(viewers)  # the panel alone (the server's scene)
        for s in sessions:
            if s.is_teacher:
                s.publisher.hz, s.publisher.own_hz, s.panel.plot_hz = DISPLAY_HZ, None, PLOT_HZ
            else:
                s.publisher.hz, s.publisher.own_hz, s.panel.plot_hz = panel_hz, hz, plot_hz

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
            self.visitors.pop(client.client_id, None)
            if session is None and client.client_id in self._starting_ids:
                self._gone.add(client.client_id)  # _connect closes it once it is built
            if session is not None and session.identity:
                self._departures.pop(session.identity, None)  # the newest last
                self._departures[session.identity] = (time.time(), bool(session.teacher))
                while len(self._departures) > MAX_DEPARTURES:
                    del self._departures[next(iter(self._departures))]
        if session is not None:
            self._note_presence(session, closed=True)
            session.close()
            self._share_display()

    def _note_presence(self, session: Session, closed: bool) -> None:
        """Write the page's opening or closing to the presence table (app.lab.presence)."""
        if self.presence is None or not session.identity:
            return
        try:
            if closed:
                name = getattr(session.lesson_panel, "student", "") or ""
                self.presence.left(session.identity, name, bool(session.teacher))
            else:
                self.presence.connected(session.identity, bool(session.teacher))
        except Exception:  # the lab goes on without it (a full disk, a locked file)
            log.exception("presence of %s", session.identity)

    def snapshots(self) -> dict[int, Snapshot | None]:
        """The latest snapshot of each live loop (a lecture's shared loop once)."""
        if self.lecture is not None:
            return {LECTURE_SESSION: self.lecture.loop.latest()}
        with self._lock:
            sessions = dict(self.sessions)
        return {cid: s.latest() for cid, s in sessions.items()}

    def session_list(self) -> list[Session]:
        """The sessions now, in the order they connected (app.web.classview)."""
        with self._lock:
            return [self.sessions[cid] for cid in sorted(self.sessions)]

    def session_summaries(self) -> list[SessionSummary]:
        """What the class view shows of each session now, in the order they connected."""
        return [summarize(s, s.client.client_id) for s in self.session_list()]

    def teacher_identities(self) -> set[str]:
        """The identities of the pages open now that gave the teacher token."""
        return {s.identity for s in self.session_list() if s.identity and s.teacher}

    def compare_for(self, identity: str, run: str, against: str | None, text: str) -> int:
        """Open stored `run` (`against` overlaid) in Replay & compare of every page of
        `identity` open as the teacher, each told `text` once it shows (the class view's
        compare); how many pages."""
        mine = [s for s in self.session_list() if identity and s.identity == identity and s.teacher]
        for s in mine:
            s.compare(run, against, then=_notify(s, text))
        return len(mine)

    def departures(self) -> dict[str, tuple[float, bool]]:
        """identity -> (when its last lab page closed, it was the teacher's), since this server
        started (app.web.classview: "left at HH:MM")."""
        with self._lock:
            return dict(self._departures)

    def sessions_of(self, identity: str) -> set[int]:
        """The session numbers (as snapshots() gives them) that `identity` may see in detail:
        its own sandbox sessions; in a lecture, the shared loop (everyone watches it)."""
        if self.lecture is not None:
            return {LECTURE_SESSION}
        if not identity:
            return set()
        with self._lock:
            return {cid for cid, v in self.visitors.items() if v.identity == identity}

    def stop(self) -> None:
        with self._lock:
            sessions = list(self.sessions.values())
            self.sessions.clear()
        for s in sessions:
            s.close()
        if self.lecture is not None:
            self.lecture.stop_broadcast()
            self.lecture.loop.stop()
        self.server.stop()
