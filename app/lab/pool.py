"""Lab worker processes behind the one public port (`forcelab serve --lab-processes N`).

One Python process runs its sessions' loops under one interpreter lock: 30 sandbox sessions on
two cores held 0.2 to 0.6 of real time (docs/reliability.md, section 5). A LabPool runs N
child processes instead, each building the same `app.lab.viser_lab.Lab` as the one-process
server (its own viser server on a loopback port, its own RunExecutor on the shared run store,
the same lessons, controllers, look and limits), and stays in the server's process:

* **Pinned sessions.** The relay (app.web.relay) asks `admit` before it opens the upstream
  websocket. The pool picks the process for the visitor's identity (the signed cookie of
  app.web.guard; an anonymous visitor by its address): the process it was given before, while
  that process lives, else the process with the fewest open connections. It tells that process
  who is coming (Lab.expect, over a pipe) and answers its viser port.
* **Global limits.** The most sessions and the most sessions per address are counted here, over
  every process: a refused visitor is sent to a process with the refusal as its message.
* **Views.** The class view, GET /api/live and /api/health read `session_summaries`,
  `snapshots`, `sessions_of`, `teacher_identities`, `departures` as of a Lab: each gathers small
  picklable answers from every process (no live Session crosses a process). Session numbers
  are `serial * SESSION_STRIDE + client id`, serial counting the processes started.
* **A crash** (a process killed, or dying) loses that process's sessions only: the kernel
  closes its sockets, so the relay closes its browsers' websockets; the pool starts a new
  process in its slot (a new port), and an identity that was on the dead process gets, on its
  next connection (viser's client reconnects by itself), a session whose panel says that the
  process stopped and when. The other processes' sessions go on.
* **Stop.** `stop` asks every process to stop and waits; a process that does not end is killed.
  A child also ends when its pipe to the server closes, so no child outlives a server that was
  killed (SIGKILL) either; children ignore Ctrl-C (SIGINT reaches the whole process group) and
  stop when the server tells them.

The children are started with multiprocessing's "spawn" context (a fresh interpreter: no
threads of the server copied by fork).
"""

from __future__ import annotations

import atexit
import dataclasses
import itertools
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

import numpy as np

from app.lab.session import FRAME_BUDGET, POOL_FRAME_BUDGET
from app.lab.snapshot import PlotWindow, Snapshot
from app.lab.teacher_schedule import TeacherSchedule
from app.lab.viser_lab import (
    MAX_DEPARTURES,
    MAX_SESSIONS,
    MAX_SESSIONS_PER_ADDRESS,
    Lab,
    SessionSummary,
    full_message,
    per_address_message,
)
from app.lessons.library import LessonLibrary
from app.runs.jobs import RunExecutor
from app.ui.look import DEFAULT_LOOK, PageLook
from app.ui.text import md_text

log = logging.getLogger(__name__)

#: Session numbers of process number `serial`: serial * SESSION_STRIDE + viser's client id.
SESSION_STRIDE = 1_000_000
#: How long a child may take to start (import pinocchio and numba, start viser) [s].
START_TIMEOUT = 120.0
#: How long one question to a child may take [s] (it answers from a thread of its own).
CALL_TIMEOUT = 10.0
#: How long a child may take to stop before it is killed [s].
STOP_TIMEOUT = 10.0
#: Identities remembered with their process (the oldest forgotten first).
MAX_PINS = 10_000
#: Identities remembered as lost in a crash until they connect again.
MAX_LOST = 10_000


def crash_notice(when: float) -> str:
    """What a session tells a browser whose previous process stopped at `when` (time.time())."""
    at = datetime.fromtimestamp(when).astimezone().strftime("%H:%M")
    return (
        f"**The lab's process for your session stopped at {md_text(at, 8)}; your live run was "
        "lost.** Saved runs are kept (Replay & compare, or GET /api/runs)."
    )


@dataclass(frozen=True)
class LabSettings:
    """What a child needs to build the same Lab as the one-process server (picklable)."""

    data_dir: str
    max_concurrent_runs: int
    run_budget_s: float
    teacher_token: str | None
    max_sessions: int = MAX_SESSIONS
    max_per_address: int = MAX_SESSIONS_PER_ADDRESS
    lessons_dir: str | None = None
    controllers_dir: str | None = None
    look: PageLook = DEFAULT_LOOK
    log_level: str = "WARNING"
    #: The teacher's schedule file (`serve --schedule`), read by each process's Lab.
    schedule_file: str | None = None
    #: Display frames per second the Lab's clients share (a pool gives each process its part).
    frame_budget: float = FRAME_BUDGET

    def build(
        self,
        executor: RunExecutor,
        *,
        lecture: bool = False,
        lessons: LessonLibrary | None = None,
        schedule: TeacherSchedule | None = None,
    ) -> Lab:
        """The Lab these settings describe, in a lab process or in the server's own: one
        recipe. `lessons` and `schedule`, if given, are the caller's (the server's own process
        has them already); else they are read from lessons_dir and schedule_file."""
        from app.controllers.library import ControllerLibrary

        if lessons is None and self.lessons_dir:
            lessons = LessonLibrary(Path(self.lessons_dir))
        if schedule is None and self.schedule_file:
            schedule = TeacherSchedule(Path(self.schedule_file))
        controllers = (
            ControllerLibrary(Path(self.controllers_dir)) if self.controllers_dir else None
        )
        return Lab(
            executor,
            max_sessions=self.max_sessions,
            lecture=lecture,
            teacher_token=self.teacher_token,
            max_per_address=self.max_per_address,
            lessons=lessons,
            controllers=controllers,
            look=self.look,
            schedule=schedule,
            frame_budget=self.frame_budget,
        )


class LabProcessError(RuntimeError):
    """A lab process did not answer (it died, or took longer than CALL_TIMEOUT)."""


# --- the child --------------------------------------------------------------------------------
def _light(snap: Snapshot | None) -> Snapshot | None:
    """A snapshot without its plot window and sliding samples (what GET /api/live reads)."""
    if snap is None:
        return None
    empty = PlotWindow(t=np.zeros(0), series={}, trail=np.zeros((0, 3)))
    return dataclasses.replace(snap, window=empty, sliding=None, link_poses={})


def _answer(lab: Lab, op: str, args: tuple[Any, ...]) -> Any:
    if op == "expect":
        ticket, identity, address, teacher, notice, refusal = args
        lab.expect(ticket, identity, address, teacher, notice=notice, refusal=refusal)
        return None
    if op == "forget":
        lab.forget_ticket(args[0])
        return None
    if op == "summaries":
        return lab.session_summaries()
    if op == "snapshots":
        return {cid: _light(snap) for cid, snap in lab.snapshots().items()}
    if op == "sessions_of":
        return lab.sessions_of(args[0])
    if op == "departures":
        return lab.departures()
    if op == "teachers":
        return lab.teacher_identities()
    if op == "compare":
        return lab.compare_for(*args)
    if op == "count":
        return lab.session_count
    raise ValueError(f"unknown question {op!r}")


def child_main(conn: Connection, settings: LabSettings) -> None:
    """A lab process: build the Lab, say its port, answer the server's questions until it says
    stop or its pipe closes (the server ended), then stop the Lab and exit."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the server's: it stops us
    logging.basicConfig(
        level=settings.log_level,
        format=f"%(asctime)s lab-process-{os.getpid()} %(threadName)s %(name)s: %(message)s",
    )
    from app.runs.store import RunStore

    store = RunStore(settings.data_dir)
    executor = RunExecutor(
        store, max_concurrent=settings.max_concurrent_runs, budget_s=settings.run_budget_s
    )
    lab = settings.build(executor)
    try:
        conn.send(("ready", lab.port))
        while True:
            try:
                rid, op, args = conn.recv()
            except (EOFError, OSError):
                break  # the server is gone
            if op == "stop":
                break
            try:
                reply = (rid, True, _answer(lab, op, args))
            except Exception as exc:
                log.exception("lab process: %s", op)
                reply = (rid, False, repr(exc))
            try:
                conn.send(reply)
            except (BrokenPipeError, OSError):
                break
    except (BrokenPipeError, OSError):
        pass  # the server ended while this process started
    finally:
        stopper = threading.Thread(target=lab.stop, daemon=True)
        stopper.start()
        stopper.join(STOP_TIMEOUT / 2)
        try:
            conn.send(("stopped", None, None))
        except (BrokenPipeError, OSError):
            pass
        os._exit(0)  # the sessions' threads are daemons or stopped; do not wait on stragglers


# --- the server's side ------------------------------------------------------------------------
class _Child:
    """One lab process as the server sees it: its process, pipe and viser port."""

    def __init__(self, slot: int, serial: int, process: Any, conn: Connection, port: int) -> None:
        self.slot = slot
        self.serial = serial
        self.process = process
        self.conn = conn
        self.port = port
        self.pid: int = process.pid
        self.started = time.time()
        self._lock = threading.Lock()  # one question at a time on the pipe
        self._ids = itertools.count(1)
        self.dead = False

    def call(self, op: str, *args: Any, timeout: float = CALL_TIMEOUT) -> Any:
        with self._lock:
            if self.dead:
                raise LabProcessError(f"lab process {self.pid} has stopped")
            rid = next(self._ids)
            try:
                self.conn.send((rid, op, args))
                deadline = time.monotonic() + timeout
                while True:
                    left = deadline - time.monotonic()
                    if left <= 0 or not self.conn.poll(left):
                        raise LabProcessError(f"lab process {self.pid}: no answer to {op}")
                    got, ok, value = self.conn.recv()
                    if got == rid:  # an answer to an earlier question that timed out is dropped
                        break
            except (EOFError, OSError) as exc:
                raise LabProcessError(f"lab process {self.pid} has stopped: {exc!r}") from exc
        if not ok:
            raise LabProcessError(f"lab process {self.pid}: {op} failed: {value}")
        return value


@dataclass
class _Ticket:
    child: _Child
    address: str
    admitted: bool


class LabPool:
    """N lab processes with the interface of one Lab for the server (see the module's doc)."""

    lecture = None  # a lecture's one shared loop lives in one process: never a pool

    def __init__(
        self,
        settings: LabSettings,
        processes: int,
        *,
        lessons: LessonLibrary | None = None,
        on_crash: Callable[[int], None] | None = None,
    ) -> None:
        if processes < 1:
            raise ValueError("a pool needs at least one lab process")
        # the sessions are spread evenly (a new identity goes to the least loaded process), so
        # each process's part of the frames is the pool's over the processes
        self.settings = dataclasses.replace(settings, frame_budget=POOL_FRAME_BUDGET / processes)
        self.processes = processes
        #: The lessons the class view names (the children read the same folder).
        self.lessons = lessons
        self.max_sessions = settings.max_sessions
        self.max_per_address = settings.max_per_address
        self.on_crash = on_crash
        self._ctx = multiprocessing.get_context("spawn")
        self._lock = threading.Lock()
        self._serials = itertools.count(1)
        self._children: list[_Child | None] = [None] * processes
        self._tickets: dict[str, _Ticket] = {}
        self._pins: OrderedDict[str, int] = OrderedDict()  # key -> serial of its process
        self._lost: OrderedDict[str, float] = OrderedDict()  # key -> when its process died
        self._departures: dict[str, tuple[float, bool]] = {}
        self.refused = 0
        self.crashes = 0
        #: [s] how long the child of each slot took to start (the latest start).
        self.start_times: list[float] = [0.0] * processes
        self._stopping = threading.Event()
        # An interpreter that ends without the server's lifespan end (multiprocessing's own
        # exit handler then terminates daemonic children) must not start new ones meanwhile.
        atexit.register(self.stop)
        starters = [
            threading.Thread(target=self._start_slot, args=(slot,), daemon=True)
            for slot in range(processes)
        ]
        for t in starters:
            t.start()
        for t in starters:
            t.join()
        if any(c is None for c in self._children):
            self.stop()
            raise RuntimeError("a lab process did not start (its log is above)")
        self._watcher = threading.Thread(target=self._watch, name="forcelab-pool", daemon=True)
        self._watcher.start()

    # --- processes ------------------------------------------------------------------------------
    def _spawn(self, slot: int) -> _Child | None:
        parent, child = self._ctx.Pipe()
        serial = next(self._serials)
        proc = self._ctx.Process(
            target=child_main,
            args=(child, self.settings),
            name=f"forcelab-lab-{slot}",
            daemon=True,
        )
        began = time.monotonic()
        proc.start()
        child.close()
        deadline = began + START_TIMEOUT
        while time.monotonic() < deadline and not self._stopping.is_set():
            try:
                if parent.poll(0.2):
                    what, port = parent.recv()
                    if what == "ready":
                        self.start_times[slot] = time.monotonic() - began
                        log.info("lab process %d (slot %d) ready on port %d in %.1f s",
                                 proc.pid, slot, port, time.monotonic() - began)  # fmt: skip
                        return _Child(slot, serial, proc, parent, int(port))
            except (EOFError, OSError):
                break
            if not proc.is_alive():
                break
        log.error("lab process of slot %d did not start (exit code %s)", slot, proc.exitcode)
        proc.kill()
        proc.join(5)
        parent.close()
        return None

    def _start_slot(self, slot: int) -> None:
        child = self._spawn(slot)
        with self._lock:
            if self._stopping.is_set():
                pass
            else:
                self._children[slot] = child
                return
        if child is not None:  # stopped meanwhile
            self._end(child)

    def _watch(self) -> None:
        """Notice a child's death at once (its process sentinel) and start another in its slot."""
        while not self._stopping.is_set():
            with self._lock:
                live = [c for c in self._children if c is not None]
                empty = [i for i, c in enumerate(self._children) if c is None]
            for slot in empty:  # a start that failed after a crash: try again
                if self._stopping.is_set():
                    return
                self._start_slot(slot)
            sentinels = {c.process.sentinel: c for c in live}
            ready = wait(list(sentinels), timeout=0.5) if sentinels else []
            for s in ready:
                dead = sentinels[s]
                if self._stopping.is_set():
                    return
                self._died(dead)
                if self.on_crash is not None:
                    self.on_crash(dead.pid)
                self._start_slot(dead.slot)

    def _died(self, child: _Child) -> None:
        """A child has stopped by itself: its identities are told so when they come back."""
        with self._lock:
            if child.dead:
                return
            child.dead = True
            if self._children[child.slot] is child:
                self._children[child.slot] = None
            when = time.time()
            self.crashes += 1
            lost = [k for k, serial in self._pins.items() if serial == child.serial]
            for key in lost:
                del self._pins[key]
                self._lost.pop(key, None)
                self._lost[key] = when
                if not key.startswith("address:"):
                    self._departures.pop(key, None)  # the newest last
                    self._departures[key] = (when, False)
            self._trim_departures()
            while len(self._lost) > MAX_LOST:
                self._lost.popitem(last=False)
        child.process.join(1)  # reap it: its exit code
        log.error("lab process %d stopped (exit code %s): %d identities lost their session",
                  child.pid, child.process.exitcode, len(lost))  # fmt: skip
        child.conn.close()

    def _live(self) -> list[_Child]:
        with self._lock:
            return [c for c in self._children if c is not None and not c.dead]

    @property
    def pids(self) -> list[int]:
        """The lab processes' ids, by slot (a slot whose process is starting again: left out)."""
        return [c.pid for c in self._live()]

    @property
    def ports(self) -> list[int]:
        return [c.port for c in self._live()]

    # --- the relay's doorman --------------------------------------------------------------------
    def admit(self, ticket: str, identity: str, address: str, teacher: bool) -> int:
        """Pick the process for this visitor, tell it who comes under `ticket`; its viser port."""
        key = identity or f"address:{address}"
        for c in self._live():  # a death the watcher has not seen yet (it may be starting one)
            if not c.process.is_alive():
                self._died(c)
        with self._lock:
            live = [c for c in self._children if c is not None and not c.dead]
            if not live:
                raise LabProcessError("no lab process is running (one is starting)")
            by_serial = {c.serial: c for c in live}
            child = by_serial.get(self._pins.get(key, -1))
            if child is None:
                load = {c.serial: 0 for c in live}
                for t in self._tickets.values():
                    if t.child.serial in load:
                        load[t.child.serial] += 1
                child = min(live, key=lambda c: (load[c.serial], c.slot))
            self._pins.pop(key, None)
            self._pins[key] = child.serial
            while len(self._pins) > MAX_PINS:
                self._pins.popitem(last=False)
            lost_at = self._lost.pop(key, None)
            admitted = [t for t in self._tickets.values() if t.admitted]
            refusal = ""
            if len(admitted) >= self.max_sessions:
                refusal = full_message(self.max_sessions)
            elif address != "unknown" and (
                sum(t.address == address for t in admitted) >= self.max_per_address
            ):
                refusal = per_address_message(self.max_per_address)
            if refusal:
                self.refused += 1
            self._tickets[ticket] = _Ticket(child, address, not refusal)
        notice = crash_notice(lost_at) if lost_at is not None and not refusal else ""
        try:
            child.call("expect", ticket, identity, address, teacher, notice, refusal)
        except LabProcessError:
            with self._lock:
                self._tickets.pop(ticket, None)
                if lost_at is not None:
                    self._lost[key] = lost_at
            raise
        return child.port

    def forget_ticket(self, ticket: str) -> None:
        with self._lock:
            t = self._tickets.pop(ticket, None)
        if t is not None and not t.child.dead:
            try:
                t.child.call("forget", ticket)
            except LabProcessError:
                pass  # it died: its tickets went with it

    # --- the views (app.web.classview, app.web.api) ---------------------------------------------
    def _gather(self, op: str, *args: Any) -> list[tuple[_Child, Any]]:
        out = []
        for child in self._live():
            try:
                out.append((child, child.call(op, *args)))
            except LabProcessError as exc:
                log.warning("%s", exc)  # a dying child: its sessions are gone from the views
        return out

    @property
    def session_count(self) -> int:
        return sum(n for _, n in self._gather("count"))

    @property
    def admitted(self) -> int:
        """Connections the pool let in (the global limit counts them)."""
        with self._lock:
            return sum(t.admitted for t in self._tickets.values())

    def snapshots(self) -> dict[int, Snapshot | None]:
        return {
            c.serial * SESSION_STRIDE + cid: snap
            for c, snaps in self._gather("snapshots")
            for cid, snap in snaps.items()
        }

    def sessions_of(self, identity: str) -> set[int]:
        if not identity:
            return set()
        return {
            c.serial * SESSION_STRIDE + cid for c, ids in self._gather("sessions_of", identity)
            for cid in ids
        }  # fmt: skip

    def session_summaries(self) -> list[SessionSummary]:
        """Every process's sessions (SessionSummary, numbered as snapshots() numbers them), by
        process then in the order they connected."""
        return [
            dataclasses.replace(s, client=c.serial * SESSION_STRIDE + s.client)
            for c, summaries in self._gather("summaries")
            for s in summaries
        ]

    def teacher_identities(self) -> set[str]:
        return {i for _, ids in self._gather("teachers") for i in ids}

    def departures(self) -> dict[str, tuple[float, bool]]:
        """identity -> (when its last lab page closed, teacher's), over every process; a crash
        counts as the departure of its identities."""
        gathered = self._gather("departures")
        with self._lock:
            for _, deps in gathered:
                for identity, (at, teacher) in deps.items():
                    if at >= self._departures.get(identity, (0.0, False))[0]:
                        self._departures.pop(identity, None)
                        self._departures[identity] = (at, teacher)
            self._trim_departures()
            return dict(self._departures)

    def _trim_departures(self) -> None:
        """At most MAX_DEPARTURES, the oldest told first (under the pool's lock)."""
        while len(self._departures) > MAX_DEPARTURES:
            del self._departures[next(iter(self._departures))]

    def compare_for(self, identity: str, run: str, against: str | None, text: str) -> int:
        return sum(n for _, n in self._gather("compare", identity, run, against, text))

    # --- the end --------------------------------------------------------------------------------
    def _end(self, child: _Child) -> None:
        child.dead = True
        try:
            child.conn.send((0, "stop", ()))
        except (BrokenPipeError, OSError):
            pass

    def stop(self) -> None:
        """Stop every child (asked, then killed after STOP_TIMEOUT); wait for them."""
        self._stopping.set()
        atexit.unregister(self.stop)
        with self._lock:
            children = [c for c in self._children if c is not None]
            self._children = [None] * self.processes
        for c in children:
            with c._lock:  # no question is half-asked
                self._end(c)
        deadline = time.monotonic() + STOP_TIMEOUT
        for c in children:
            c.process.join(max(0.1, deadline - time.monotonic()))
            if c.process.is_alive():
                log.warning("lab process %d did not stop: killed", c.pid)
                c.process.kill()
                c.process.join(5)
            c.conn.close()
