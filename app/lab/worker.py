"""The worker of a live session: the only thread that touches the loop.

    while the session lives:
        take the inbox (events in order, settings changes among them, then the speed); apply it
        if playing: compute the samples that are due (app.lab.pacing), in one advance(n) call
        publish a snapshot at display rate (and right after every change)
        sleep while ahead of the wall clock or paused (any message wakes it)

A failure of the loop (a diverging run) pauses the session with a message; changes that
sim refuses (GainError, PresetError) are reported the same way and change nothing.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from app.lab import messages as m
from app.lab.display import Display
from app.lab.live import LiveRun, LoopFailed
from app.lab.pacing import Pacer, RateMeter
from app.lab.snapshot import LiveMetrics, Snapshot, SnapshotSlot, Status, make_snapshot
from sim.control.controller import GainError
from sim.engine.runner import Trace
from sim.experiments import PresetError, with_overrides
from sim.spec import SETTINGS, describe, diff
from sim.study.metrics import window_metrics

log = logging.getLogger(__name__)

#: Snapshots per second published while playing.
PUBLISH_HZ = 30.0
#: Longest wait [s] while paused, finished or failed (a posted message ends it at once).
IDLE_WAIT = 0.25
#: Smoothing of the measured cost of one sample (exponential moving average weight).
COST_SMOOTHING = 0.2
#: Lesson metrics are measured at most this often while playing [s of wall time].
METRICS_PERIOD = 0.5

SaveHook = Callable[[Trace], str]


class Worker(threading.Thread):
    """Runs one LiveRun against the wall clock; GUI threads only talk to its Inbox."""

    def __init__(
        self,
        live: LiveRun,
        inbox: m.Inbox,
        slot: SnapshotSlot,
        *,
        speed: float | None = 1.0,
        on_save: SaveHook | None = None,
        clock: Callable[[], float] = time.perf_counter,
        name: str = "forcelab-worker",
        display: Display | None = None,
    ) -> None:
        super().__init__(name=name, daemon=True)
        #: None: a thread of its own (run); else one of the display's sources (turn), so that a
        #: lab process's sessions take one thread, not one each (app.lab.display)
        self.display = display
        self._attached = False
        self._next = 0.0  # [perf_counter s] the next turn (display mode)
        self.live = live
        self.inbox = inbox
        self.slot = slot
        self.on_save = on_save
        self.clock = clock
        self.pacer = Pacer(speed)
        self.meter = RateMeter()
        self.status: Status = "paused"
        self.message = ""
        self.failure = ""  # why the run failed ('' unless status is "failed")
        self.failure_detail = ""  # the traceback of a controller of one's own that failed
        self.saved_run = ""
        self._saved_key: tuple[int, int, int] | None = None
        self.cost = 0.0  # [s] wall time per sample, smoothed
        self.samples_done = 0
        self.publish_hz = PUBLISH_HZ  # snapshots per second while playing (the lab may lower it)
        self._stop_event = threading.Event()
        self._seq = 0
        self._last_publish = -1.0
        self._wall_run = 0.0  # wall time spent computing this run
        # the run as played: wall and simulated time while playing (the real-time factor the
        # student saw, not the speed of the computation)
        self._played_wall = 0.0
        self._played_sim = 0.0
        self._play_mark: tuple[float, float] | None = None  # (wall, t) when Play was pressed
        # lesson metrics: the lesson panel sets the windows (a tuple: one atomic assignment)
        self.metric_windows: tuple[tuple[float, float], ...] = ()
        self._metrics: LiveMetrics | None = None
        self._metrics_at = -math.inf
        self._metrics_recorder: object = None

    # --- lifecycle ----------------------------------------------------------------------------
    def start(self) -> None:
        """A thread of its own, or (given a display) the display's turns from now on."""
        if self.display is None:
            super().start()
            return
        self._attached = True
        self.inbox.listen(self.display.wake)  # a message: a turn at once
        self.publish()
        self.display.add(self)

    def is_alive(self) -> bool:
        return self._attached if self.display is not None else super().is_alive()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop_event.set()
        if self.display is not None:
            if self._attached:
                self._attached = False
                self.display.remove(self, timeout)  # a turn under way ends first
            return
        self.inbox.wake()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(timeout)

    def run(self) -> None:
        self.publish()
        while not self._stop_event.is_set():
            sleep = self.step()
            if sleep > 0.0:
                self.inbox.wait(sleep)

    def turn(self, now: float) -> float:
        """The display's turn (app.lab.display): a step if one is due or a message waits;
        returns the time [perf_counter s] of the next."""
        if now < self._next and not self.inbox.pending():
            return self._next
        if self._stop_event.is_set():
            return now + IDLE_WAIT
        self._next = time.perf_counter() + self.step()
        return self._next

    def step(self) -> float:
        """One turn of the loop: the inbox, what is due, a snapshot if due; returns how long to
        sleep (0: go on at once; a posted message ends the sleep)."""
        try:
            changed = self._apply(self.inbox.take())
            sleep = self._tick()
        except LoopFailed as exc:
            self._fail(exc)
            changed, sleep = True, 0.0
        except Exception as exc:  # the worker must survive and say what happened
            log.exception("live worker")
            self.status, self.failure = "failed", f"internal error: {exc!r}"
            changed, sleep = True, 0.0
        now = self.clock()
        due = now - self._last_publish >= 1 / self.publish_hz
        if changed or (self.status == "playing" and due):
            self.publish()
        return sleep

    # --- one turn -----------------------------------------------------------------------------
    def _tick(self) -> float:
        """Advance what is due; return how long to sleep (0 = go on at once)."""
        live = self.live
        if self.status != "playing":
            return IDLE_WAIT  # any message wakes the worker at once
        if live.finished:
            self._stop_clock()
            self.status, self.message = "finished", "the run has finished: Play starts it again"
            if live.capped:  # app.lab.live.MAX_LIVE_SAMPLES
                self.message += f" (a live run stops after {live.n_samples} samples)"
            self.meter.clear()
            live.note("finished")
            self._save(auto=True)
            self.publish()
            return 0.25
        now = self.clock()
        n, sleep = self.pacer.plan(now, live.t, live.T, self.cost)
        if n == 0:
            return sleep
        start = self.clock()
        done = live.advance(n)
        end = self.clock()
        if done:
            per = (end - start) / done
            self.cost = per if self.cost == 0.0 else self.cost + COST_SMOOTHING * (per - self.cost)
            self.samples_done += done
            self._wall_run += end - start
        self.meter.add(end, live.t)
        # how long until the next batch, asked now: the worker sleeps at once instead of
        # waking a second time to learn it (one turn at the interpreter's lock a batch, not two)
        more, sleep = self.pacer.plan(end, live.t, live.T, self.cost)
        return 0.0 if more else sleep

    def _apply(self, pending: m.Pending) -> bool:
        """Apply the messages between two samples, each value at its place among the events;
        True if anything changed."""
        changed = False
        for event in pending.events:
            changed = True
            try:
                self._apply_event(event)
            except LoopFailed as exc:  # a Step ran into a failure: the other events stand
                self._fail(exc)
            except (GainError, PresetError, ValueError) as exc:
                kept = (
                    " (the previous settings are kept)"
                    if isinstance(event, m.ChangeSettings)
                    else ""
                )
                self.message = f"{exc}{kept}"
        if pending.speed_changed:
            changed = True
            self.pacer.set_speed(pending.speed, self.clock(), self.live.t)
            self.meter.clear()
        return changed

    def _apply_event(self, event: m.Event) -> None:
        log.debug("event %r at t = %.4f s", event, self.live.t)
        live = self.live
        match event:
            case m.Play():
                if live.finished or self.status == "failed":
                    live.reset()
                    self._wall_run = self._played_wall = self._played_sim = 0.0
                    self._play_mark = None
                self._play()
            case m.Pause():
                self._pause()
            case m.Step(n=n):
                self._pause()
                if self.status == "failed":
                    self.message = "the run has failed: Reset (or Play) first"
                elif live.finished:
                    self.status = "finished"
                else:
                    start = self.clock()
                    try:
                        live.advance(max(1, n))
                    finally:  # the computation's wall time counts stepped samples too
                        self._wall_run += self.clock() - start
                    self.message = (
                        f"stepped {n} sample{'s' if n != 1 else ''} to t = {live.t:.4f} s"
                    )
            case m.Reset():
                live.reset()
                self._after_restart("reset: t = 0, settings kept")
            case m.LoadPreset(preset=name):
                live.load(name)
                self._after_restart(f"loaded {name}: {live.base.title}. Press Play.")
            case m.ChangeSettings(settings=change):
                self._change(change)
            case m.SaveRun():
                self._save()
            case m.Capture(reply=reply):
                reply(live.capture())

    def _change(self, change: Mapping[str, Any]) -> None:
        """A partial settings change (sim.spec's flat names): validated against the run model,
        in force at the next sample, or a new run at t = 0 for what needs one (T, controller)."""
        live = self.live
        before = live.settings
        new = with_overrides(before, dict(change))  # PresetError / GainError: nothing changes
        shown = ", ".join(
            describe(k, v) for k, (_, v) in diff(before, new).items() if k in SETTINGS
        )
        started = live.k > 0
        if live.apply(new, own_schedule="schedule" in change):
            when = "the run restarts at t = 0" if started else "in force from t = 0"
            self._after_restart(f"{shown or 'settings'}: {when}")
        else:
            self.message = f"{shown} from t = {live.t:.3f} s" if shown else ""

    def _fail(self, exc: LoopFailed) -> None:
        self._stop_clock()
        self.status = "failed"
        self.failure = (
            f"{exc}. The trace up to it is kept: Save run stores it; Reset (or Play) starts "
            "the run again."
        )
        self.failure_detail = exc.detail  # a controller of one's own: its traceback
        self.meter.clear()
        self.live.note("failed", reason=exc.reason)
        self._save(auto=True)

    def _play(self) -> None:
        if self.status != "playing":
            self.live.note("play")
        self.status = "playing"
        self.message = ""
        self.failure = self.failure_detail = ""
        if self._play_mark is None:
            self._play_mark = (self.clock(), self.live.t)
        self.pacer.anchor(self.clock(), self.live.t)
        self.meter.clear()

    def _pause(self) -> None:
        if self.status == "playing":
            self._stop_clock()
            self.status = "paused"
            self.live.note("pause")
        self.meter.clear()

    def _stop_clock(self) -> None:
        """Add the time since Play to the run's played wall and simulated time."""
        if self._play_mark is not None:
            wall, t = self._play_mark
            self._played_wall += self.clock() - wall
            self._played_sim += self.live.t - t
            self._play_mark = None

    def played(self) -> tuple[float, float]:
        """(simulated s, wall s) of this run while playing, up to now."""
        wall, sim = self._played_wall, self._played_sim
        if self._play_mark is not None:
            wall += self.clock() - self._play_mark[0]
            sim += self.live.t - self._play_mark[1]
        return sim, wall

    def _after_restart(self, note: str) -> None:
        was_playing = self.status == "playing"
        self.status = "paused"
        self.failure = self.failure_detail = ""
        self._wall_run = 0.0
        self._played_wall = self._played_sim = 0.0
        self._play_mark = None
        self.message = note
        if was_playing and not note.startswith("loaded"):
            self._play()
            self.message = note

    def _save(self, auto: bool = False) -> None:
        """Store the run so far; `auto`: because it finished or failed (never the same samples
        twice: a run saved at its end by the student is not stored again)."""
        if self.on_save is None:
            if not auto:
                self.message = "saving is not available here"
            return
        live = self.live
        if live.recorder.k == 0:
            if not auto:
                self.message = "nothing to save yet: press Play or Step first"
            return
        key = (live.run_serial, live.k, len(live.events))
        if key == self._saved_key:
            self.message = f"already saved as run {self.saved_run}"
            return
        trace = live.trace(wall_time=self._wall_run)
        sim, wall = self.played()
        trace.settings["played"] = {"simulated": sim, "wall": wall}  # the pace the student saw
        try:
            self.saved_run = self.on_save(trace)
        except Exception as exc:  # the store refused: the run stays here, say so
            log.exception("saving the live run")
            self.message = f"could not save the run: {exc}"
            return
        self._saved_key = key
        why = "the run has " + ("finished" if self.status == "finished" else "failed")
        self.message = (
            f"{why}: saved as run {self.saved_run}" if auto else f"saved as run {self.saved_run}"
        )
        if auto and self.status == "finished":
            self.message += "; Play starts it again"

    # --- publishing ---------------------------------------------------------------------------
    def publish(self) -> Snapshot:
        self._seq += 1
        snap = make_snapshot(
            self.live,
            seq=self._seq,
            status=self.status,
            speed=self.pacer.speed,
            rate=self.meter.rate() if self.status == "playing" else None,
            message=self.message,
            failure=self.failure,
            failure_detail=self.failure_detail,
            saved_run=self.saved_run,
            metrics=self._live_metrics(),
            saved_serial=-1 if self._saved_key is None else self._saved_key[0],
        )
        self.slot.put(snap)
        self._last_publish = self.clock()
        return snap

    # --- lesson metrics (app/lessons/lesson.py)
    # ------------------------------------------------------
    def _live_metrics(self) -> LiveMetrics | None:
        """sim.study.metrics over each window the lesson asks for: at most every METRICS_PERIOD
        while
        playing, at once after a change; a window that has ended is measured once per run."""
        windows = self.metric_windows
        if not windows:
            return None
        live = self.live
        if live.recorder is not self._metrics_recorder:  # a new run (t = 0 again)
            self._metrics_recorder = live.recorder
            self._metrics = None
        last = self._metrics
        diverged = self.status == "failed"
        now = self.clock()
        if last is not None and set(last.by_window) == set(windows):
            if last.t == live.t and last.diverged == diverged:
                return last
            if self.status == "playing" and now - self._metrics_at < METRICS_PERIOD:
                return last
        data = live.recorder.trimmed()
        by_window = {}
        for w in windows:
            done = last is not None and w in last.by_window and last.t >= w[1] and not diverged
            by_window[w] = last.by_window[w] if done else window_metrics(data, *w, diverged)  # type: ignore[union-attr]
        self._metrics = LiveMetrics(live.run_serial, live.t, diverged, by_window)
        self._metrics_at = now
        return self._metrics
