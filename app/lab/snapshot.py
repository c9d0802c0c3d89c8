"""Immutable snapshots of a live run: what the publisher may show, copied out of the loop.

The worker makes one at display rate (and after every change); the publisher shows the latest
and drops the rest. A snapshot holds copies (read-only arrays), never a reference into the
loop's recorder, so the loop can go on while the scene and the plots are drawn.

Plots show a moving window of WINDOW seconds, decimated to at most MAX_POINTS points for the
display only (the recorder keeps every sample). The decimation takes every s-th sample on a
grid fixed to the sample index (k divisible by s), so the points do not shimmer as the window
moves.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from app.lab.live import LiveRun, World
from app.lab.sliding import WINDOW, SlidingWindow, sliding_window
from app.runs.replay import classify_stick, friction_mu, recorded_value, surfaces_of
from sim.control.controller import Gains
from sim.engine.runner import Event
from sim.experiments import Preset
from sim.study.contact import friction_parts

Vector = NDArray[np.float64]
Status = Literal["paused", "playing", "finished", "failed"]

#: Most points per plotted series (display only).
MAX_POINTS = 500
#: Events listed in the panel.
RECENT_EVENTS = 6
#: Events marked on the live plots, at most (the newest of the window).
WINDOW_EVENTS = 40


class LazySeries(Mapping[str, Vector]):
    """A window's chart series, computed the first time they are read, once (any thread).

    The charts redraw at a third of the display frames or fewer (app.ui.panel plot_hz) and the
    scene needs only the trail, so most snapshots never need them: made eagerly, they were two
    thirds of a snapshot's cost (py-spy, 30 sandbox clients). What they are made of is final
    when the snapshot is taken: the recorder's rows up to its k are never written again (a new
    run has a new recorder), and the timeline is immutable."""

    def __init__(self, make: Callable[[], dict[str, Vector]]) -> None:
        self._make: Callable[[], dict[str, Vector]] | None = make
        self._data: dict[str, Vector] | None = None
        self._lock = threading.Lock()

    def _series(self) -> dict[str, Vector]:
        data = self._data
        if data is None:
            with self._lock:
                if self._data is None:
                    assert self._make is not None
                    self._data = self._make()
                    self._make = None  # the recorder's arrays are not held longer than needed
                data = self._data
        return data

    def __getitem__(self, key: str) -> Vector:
        return self._series()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._series())

    def __len__(self) -> int:
        return len(self._series())


@dataclass(frozen=True)
class PlotWindow:
    """Decimated series over the last WINDOW seconds (units: s, N, mm, mrad as named)."""

    t: Vector
    series: Mapping[str, Vector]
    trail: Vector  # (n, 3) tool positions [m]
    stick: NDArray[np.int8] | None = None  # per trail point: 1 stick, 0 slip (None: no cone)
    events: tuple[Event, ...] = ()  # the run's events inside the window (marked on the plots)


# --- lesson metrics (app/lessons/lesson.py): sim.study.metrics over the lesson's time windows
# ------------
@dataclass(frozen=True)
class LiveMetrics:
    """sim.study.metrics.window_metrics of the live run, per time window, at sample time t."""

    run: int  # which run of the session (a new number each time the run restarts at t = 0)
    t: float  # [s] the run's time when they were measured
    diverged: bool  # the run failed (sim's DivergenceError)
    by_window: Mapping[tuple[float, float], Mapping[str, float]]


# --- end of lesson metrics --------------------------------------------------------------------
@dataclass(frozen=True)
class Snapshot:
    """The state of a live run at one sample, for display."""

    seq: int
    status: Status
    preset: Preset  # the settings in force (frozen)
    base_preset: str
    controller: str
    gains: Gains
    settings_version: int
    world: World
    t: float  # [s]
    k: int  # samples done
    n_samples: int
    speed: float | None
    rate: float | None  # achieved real-time factor
    link_poses: dict[str, Vector]  # 4x4 per link, frame 0
    p: Vector  # tool position [m]
    R_n: Vector  # 0R_n
    p_d: Vector
    R_d: Vector
    normal: Vector  # unit gradient of phi at p: the direction in which lambda > 0 presses
    lam: float  # [N]
    lam_d: float  # [N]
    f_f: Vector  # contact friction force [N] (tangential), frame 0
    mu: float | None  # Coulomb coefficient of the contact friction (None: no friction cone)
    window: PlotWindow
    recent_events: tuple[Event, ...]
    message: str  # the last note or error for the student ('' if none)
    failure: str  # why the run failed ('' unless status is "failed")
    saved_run: str  # id of the last run saved from this session ('' if none)
    metrics: LiveMetrics | None = None  # lesson metrics (None: no lesson asks for any)
    saved_serial: int = -1  # which run of the session saved_run holds (LiveRun.run_serial)
    failure_detail: str = ""  # a controller of one's own that failed: its traceback
    sliding: SlidingWindow | None = None  # every sample of the last ones: the sliding views
    eta_used: float | None = None  # the controller's eta at the last sample (None: none yet)
    #: where the run's schedule comes from: '' (the lab has no teacher's schedule), "teacher",
    #: or why the teacher's is not in this run (app.lab.live.LiveRun.schedule_origin)
    schedule_origin: str = ""


def _ro(a: object) -> Vector:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


def decimation(k_end: int, T: float, window: float = WINDOW, max_points: int = MAX_POINTS) -> range:
    """Indices of the samples shown: the last `window` seconds, every s-th on a fixed grid."""
    k0 = max(0, k_end - int(round(window / T)))
    stride = max(1, math.ceil((k_end - k0) / max_points))
    start = -(-k0 // stride) * stride  # first multiple of stride >= k0
    return range(start, k_end, stride)


def plot_window(live: LiveRun) -> PlotWindow:
    k_end = live.recorder.k
    idx = list(decimation(k_end, live.T))
    if k_end and (not idx or idx[-1] != k_end - 1):
        idx.append(k_end - 1)  # always the newest sample
    d = live.recorder.data
    sel = np.asarray(idx, dtype=int)
    lam = d["lambda"][sel]
    t = d["t"][sel]
    mu = friction_mu(live.preset.friction)
    timeline = live.timeline

    def series() -> dict[str, Vector]:
        lam_d = d["lambda_d"][sel]
        dx = d["dx"][sel]
        z = d["z"][sel]
        f_n, f_t = friction_parts(d["f_f"][sel], d["p"][sel], surfaces_of(timeline), t)
        out = {
            "lambda": lam,
            "lambda_d": lam_d,
            "delta_lambda": lam - lam_d,
            **{f"dx{i + 1}": dx[:, i] * 1e3 for i in range(6)},  # [mm] / [mrad]
            **{f"z{i + 1}": z[:, i] * 1e3 for i in range(6)},
            "f_n": f_n,
            "f_t": f_t,
            # the Coulomb cone's radius mu |lambda| (the friction in force now; NaN: no cone)
            "mu_lambda": np.abs(lam) * (np.nan if mu is None else mu),
        }
        return {k: _ro(v) for k, v in out.items()}

    t0 = float(t[0]) if len(t) else 0.0
    events = tuple(e for e in live.events if e.t >= t0 and e.kind not in ("load", "reset"))
    stick = None
    if mu is not None:
        stick = classify_stick(d["f_f"][sel], lam, mu).astype(np.int8)
        stick.setflags(write=False)
    return PlotWindow(
        t=_ro(t),
        series=LazySeries(series),
        trail=_ro(d["p"][sel]),
        stick=stick,
        events=events[-WINDOW_EVENTS:],
    )


def make_snapshot(
    live: LiveRun,
    *,
    seq: int,
    status: Status,
    speed: float | None,
    rate: float | None,
    message: str = "",
    failure: str = "",
    saved_run: str = "",
    metrics: LiveMetrics | None = None,
    saved_serial: int = -1,
    failure_detail: str = "",
) -> Snapshot:
    """Copy what the display needs out of the live run (call from the worker thread only)."""
    state = live.engine.plant_state()
    t = live.t
    desired = live.preset.task(t)
    grad = np.asarray(live.preset.surface.gradient(state.p), dtype=float)
    poses = live.robot.link_poses(state.q)
    return Snapshot(
        seq=seq,
        status=status,
        preset=live.preset,
        base_preset=live.base.name,
        controller=live.controller,
        gains=live.gains,
        settings_version=live.settings_version,
        world=live.world,
        t=t,
        k=live.k,
        n_samples=live.preset.n_samples,
        speed=speed,
        rate=rate,
        link_poses={name: _ro(m) for name, m in poses.items()},
        p=_ro(state.p),
        R_n=_ro(state.R),
        p_d=_ro(desired.p),
        R_d=_ro(desired.R),
        normal=_ro(grad / max(float(np.linalg.norm(grad)), 1e-12)),
        lam=float(state.lam),
        lam_d=float(desired.lam),
        f_f=_ro(state.f_f),
        mu=friction_mu(live.preset.friction),
        window=plot_window(live),
        recent_events=tuple(live.events[-RECENT_EVENTS:]),
        message=message,
        failure=failure,
        saved_run=saved_run,
        metrics=metrics,
        saved_serial=saved_serial,
        failure_detail=failure_detail,
        schedule_origin=live.schedule_origin,
        # the eta the controller took at the last sample: its sign is the hemisphere in use
        eta_used=recorded_value(live.recorder.data, "eta", live.recorder.k - 1),
        sliding=sliding_window(
            live.recorder.data, live.recorder.k, live.T, live.gains.vec("lambda_x"), WINDOW
        ),
    )


class SnapshotSlot:
    """The latest snapshot (latest wins); the publisher waits for a newer one."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._snap: Snapshot | None = None

    def put(self, snap: Snapshot) -> None:
        with self._cond:
            self._snap = snap
            self._cond.notify_all()

    def latest(self) -> Snapshot | None:
        with self._cond:
            return self._snap

    def wait_newer(self, seq: int, timeout: float) -> Snapshot | None:
        """The latest snapshot if newer than `seq`, waiting up to `timeout` seconds for one.

        One there already is taken without the lock (reading the reference is atomic): a
        lecture's 100 viewers' publishers and lesson watchers, which come back for a frame
        less often than snapshots are made, never queue on the lock nor wait in the
        condition, so `put` wakes no crowd (measured: a quarter of the lab's samples were
        threads entering this lock, docs/performance.md)."""
        snap = self._snap
        if snap is not None and snap.seq > seq:
            return snap
        with self._cond:
            self._cond.wait_for(lambda: self._snap is not None and self._snap.seq > seq, timeout)
            snap = self._snap
        return snap if snap is not None and snap.seq > seq else None
