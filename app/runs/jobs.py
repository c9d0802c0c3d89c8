"""Headless runs of the API in background threads, at most `max_concurrent` at a time.

A run is the same closed loop as the live lab's without a publisher (sim.engine.runner.run); its
trace,
events and metrics go to the RunStore. When the limit is reached, `submit` refuses at once
(Busy) instead of queueing without bound: the API answers 429 and the client tries again later.

A lesson's sweep (`submit_sweep`: one setting at a few values, sim.study.sweep.setting_sweep)
takes one of the same slots while it runs, its runs one after the other, at most
MAX_SWEEP_RUNS values and MAX_SWEEP_SECONDS of simulated time, within the same wall-clock
budget; its table is kept in the SweepJob (not in the run store), for the lesson panel to read.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from app.runs.store import RunStore, events_json
from sim.engine.runner import Trace, run
from sim.experiments import Preset
from sim.spec import Timeline
from sim.study.metrics import run_metrics
from sim.study.sweep import SweepPoint, setting_sweep

log = logging.getLogger(__name__)

#: Runs of the API computed at the same time (each takes a core while it runs).
MAX_CONCURRENT_RUNS = 2
#: Longest gap [s] between two progress updates written to the database.
PROGRESS_INTERVAL = 0.5
#: Wall-clock budget of one API run [s]: a run still computing after it is stopped (failed,
#: saying so), so that two long runs cannot hold both slots for hours.
RUN_BUDGET_S = 900.0
#: A sweep's bounds: values (runs) and simulated seconds in all (values x the run's length).
MAX_SWEEP_RUNS = 12
MAX_SWEEP_SECONDS = 30.0


_SWEEPS = itertools.count(1)


class Stopped(RuntimeError):
    """A run stopped before its end: cancelled by its owner (or the teacher) or over budget."""


class Busy(RuntimeError):
    """The limit of concurrent runs is reached."""

    def __init__(self, limit: int) -> None:
        super().__init__(
            f"{limit} runs are already running (the limit of this server); "
            "wait for one to finish (GET /api/runs/{id}) and try again"
        )
        self.limit = limit


@dataclass
class SweepJob:
    """A sweep running in the executor: `fraction` done (0..1), then `status` "done" with its
    `points`, or "failed" with `error` (a cancel, the budget, a value sim refused)."""

    id: str
    setting: str
    values: tuple[float, ...]
    owner: str = ""
    status: str = "running"
    fraction: float = 0.0
    points: list[SweepPoint] = field(default_factory=list)
    error: str = ""
    cancelled: threading.Event = field(default_factory=threading.Event)
    finished: threading.Event = field(default_factory=threading.Event)

    def cancel(self) -> None:
        self.cancelled.set()


class RunExecutor:
    """Starts runs in threads and records them in the store."""

    def __init__(
        self,
        store: RunStore,
        max_concurrent: int = MAX_CONCURRENT_RUNS,
        budget_s: float = RUN_BUDGET_S,
    ) -> None:
        self.store = store
        self.max_concurrent = max_concurrent
        self.budget_s = budget_s
        self._lock = threading.Lock()
        self._active: set[str] = set()
        self._cancel: dict[str, threading.Event] = {}
        self._delete_after: set[str] = set()

    def cancel(self, run_id: str, delete: bool = False) -> bool:
        """Ask a running API run to stop at its next progress report (delete=True: remove it
        once stopped); False if it is not running here."""
        with self._lock:
            event = self._cancel.get(run_id)
            if event is None:
                return False
            if delete:
                self._delete_after.add(run_id)
            event.set()
        return True

    @property
    def running(self) -> int:
        with self._lock:
            return len(self._active)

    def submit(
        self, preset: Preset, controller: str, settings: dict[str, Any], owner: str = ""
    ) -> str:
        """Start a run of a validated preset; its id. Raises Busy at the limit."""
        with self._lock:
            if len(self._active) >= self.max_concurrent:
                raise Busy(self.max_concurrent)
            # the flat settings as asked, and the run model's timeline (settings at t = 0)
            settings = {**settings, "timeline": Timeline(preset).to_json()}
            run_id = self.store.create(preset.name, controller, settings, owner=owner)
            self._active.add(run_id)
            self._cancel[run_id] = threading.Event()
        threading.Thread(
            target=self._run, args=(run_id, preset, controller), name=f"run-{run_id}", daemon=True
        ).start()
        return run_id

    def submit_sweep(
        self,
        settings: Preset,
        setting: str,
        values: tuple[float, ...],
        seconds: float,
        windows: tuple[tuple[float, float], ...],
        owner: str = "",
    ) -> SweepJob:
        """Start a sweep (sim.study.sweep.setting_sweep) in a thread, in one of the run slots;
        its job at once. Raises Busy at the limit, ValueError beyond the sweep's bounds."""
        if not 1 <= len(values) <= MAX_SWEEP_RUNS:
            raise ValueError(f"a sweep has 1 to {MAX_SWEEP_RUNS} values, not {len(values)}")
        if not 0.0 < seconds or len(values) * seconds > MAX_SWEEP_SECONDS + 1e-9:
            raise ValueError(
                f"{len(values)} runs of {seconds:g} s: a sweep takes at most "
                f"{MAX_SWEEP_SECONDS:g} s of simulated time"
            )
        with self._lock:
            if len(self._active) >= self.max_concurrent:
                raise Busy(self.max_concurrent)
            job = SweepJob(f"sweep-{next(_SWEEPS)}", setting, tuple(values), owner)
            self._active.add(job.id)
        threading.Thread(
            target=self._sweep, args=(job, settings, seconds, windows), name=job.id, daemon=True
        ).start()
        return job

    def _sweep(
        self,
        job: SweepJob,
        settings: Preset,
        seconds: float,
        windows: tuple[tuple[float, float], ...],
    ) -> None:
        deadline = time.monotonic() + self.budget_s

        def progress(fraction: float) -> None:
            if job.cancelled.is_set():
                raise Stopped(f"cancelled at {100 * fraction:.0f} %")
            if time.monotonic() > deadline:
                raise Stopped(f"over this server's budget of {self.budget_s:g} s")
            job.fraction = fraction

        try:
            job.points = setting_sweep(
                settings, job.setting, job.values, seconds, windows, progress
            )
            job.fraction, job.status = 1.0, "done"
        except Exception as exc:  # a failed sweep is a result: say why
            log.info("sweep %s failed: %s", job.id, exc)
            job.status, job.error = "failed", str(exc)
        finally:
            with self._lock:
                self._active.discard(job.id)
            job.finished.set()

    def _run(self, run_id: str, preset: Preset, controller: str) -> None:
        store = self.store
        last = [0.0]
        deadline = time.monotonic() + self.budget_s
        with self._lock:
            cancelled = self._cancel.get(run_id) or threading.Event()

        def progress(done: int, total: int) -> None:
            now = time.monotonic()
            if cancelled.is_set():
                raise Stopped(f"cancelled at sample {done} of {total}")
            if now > deadline:
                raise Stopped(
                    f"stopped at sample {done} of {total}: over this server's budget of "
                    f"{self.budget_s:g} s per run"
                )
            if now - last[0] >= PROGRESS_INTERVAL:
                last[0] = now
                store.update(run_id, progress=done / max(total, 1))

        try:
            store.update(run_id, status="running", started=time.time())
            trace = run(preset, controller=controller, progress=progress)
            self._finish(run_id, trace)
        except Exception as exc:  # a failed run is a result: say why
            log.info("run %s failed: %s", run_id, exc)
            store.update(run_id, status="failed", error=str(exc), finished=time.time())
        finally:
            with self._lock:
                self._active.discard(run_id)
                self._cancel.pop(run_id, None)
                delete = run_id in self._delete_after
                self._delete_after.discard(run_id)
            if delete:
                try:
                    store.delete(run_id)
                except (KeyError, ValueError):
                    pass

    def _finish(self, run_id: str, trace: Trace) -> None:
        self.store.save_trace(run_id, trace)
        self.store.update(
            run_id,
            status="done",
            progress=1.0,
            finished=time.time(),
            metrics=run_metrics(trace),
            events=events_json(trace),
        )

    def save_live(self, trace: Trace, name: str = "", owner: str = "") -> str:
        """Store a run of the live lab; returns its id at once, writes the files in a thread.

        Its events are the trace's, whatever they are (gain changes, friction and surface
        switches, the lab's pauses and plays): the bundle keeps them all.
        """
        settings = dict(trace.settings)
        run_id = self.store.create(
            trace.preset, trace.controller, settings, source="live", name=name, owner=owner
        )

        def write() -> None:
            try:
                self.store.update(run_id, status="running", started=time.time())
                self._finish(run_id, trace)
            except Exception as exc:
                log.exception("saving live run %s", run_id)
                self.store.update(run_id, status="failed", error=str(exc), finished=time.time())

        threading.Thread(target=write, name=f"save-{run_id}", daemon=True).start()
        return run_id
