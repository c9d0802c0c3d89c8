"""Replay and comparison of stored runs: the logic, free of the GUI (app.ui.panel draws it).

A stored run (RunStore: trace.npz + its row) is loaded once into a `StoredRun`. A `Comparison`
holds the run replayed (a) and optionally a second one (b): the plots show a over the whole run
with b interpolated onto a's time (NaN where b has no samples), or a - b on demand; the scene
shows a's arm at the sample nearest the replay time and b's arm as a ghost at that same time.

`ReplayClock` is the replay's own time (play, pause, speed, seek), advanced by a per-client
`ReplayPlayer` thread, never by the live loop's worker.

The overlays are computed here too: stick or slip of a Coulomb-like contact (|f_t| < mu lambda),
and the orientation error as the controller sees it (the unit quaternion of dR = R_d^T R_n).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from app.lab.live import World
from app.lab.sliding import SlidingWindow, sliding_window
from app.runs.store import ordinal, run_label
from sim.control.controller import quaternion_angle, quaternion_from_rotation
from sim.experiments import Preset, PresetError
from sim.model.friction import ContactFriction
from sim.model.robot import A465
from sim.model.surfaces import Surface
from sim.spec import SETTINGS, Timeline, friction_value
from sim.study.contact import friction_parts
from sim.study.style import (
    AXES_FIT_ALL,
    PLOTS,
    STYLES,
    axis_range,
    event_family,
    with_marks,
)

Vector = NDArray[np.float64]

#: Most points per plotted series in a replay (the whole run; display only).
REPLAY_POINTS = 400
#: Replay frames per second at most while playing.
REPLAY_HZ = 15.0
#: Replay speeds offered (label -> factor of simulated time per wall time).
REPLAY_SPEEDS: dict[str, float] = {"0.25x": 0.25, "0.5x": 0.5, "1x": 1.0, "2x": 2.0, "5x": 5.0}
#: A contact sticks while |f_t| < (1 - STICK_TOLERANCE) mu |lambda| (slip: on the cone).
STICK_TOLERANCE = 0.02
#: setting name -> its group (which kind of change an event is)
SETTING_GROUPS = {name: s.group for name, s in SETTINGS.items()}
#: What each plot shows, in the lab's order (sim.study.style.PLOTS: the live plots' too).
PLOT_LAYOUT = PLOTS


class ReplayError(RuntimeError):
    """A run cannot be replayed (unknown, still running, failed before any sample)."""


class RunSource(Protocol):
    """What the replay reads of app.runs.store.RunStore."""

    def get(self, run_id: str) -> Any: ...

    def list(self, limit: int = 50) -> list[Any]: ...

    def load_arrays(self, run_id: str) -> dict[str, np.ndarray]: ...

    def rename(self, run_id: str, name: str) -> Any: ...

    def delete(self, run_id: str) -> None: ...


def list_label(rec: Any) -> str:
    """How a stored run is listed: its name (or the summary of what defines it), the time it
    was made and its id: 'exp1 · printed gains · coulomb μ 0.2 at 2.91 s · 09:12 · 91960c20aad3'."""
    when = time.strftime("%H:%M", time.localtime(rec.created))
    status = "" if rec.status == "done" else f" ({rec.status})"
    dec = getattr(rec, "decimation", None)  # an imported decimated trace (app.runs.bundle)
    thinned = f" · decimated: every {ordinal(int(dec['every']))} sample" if dec else ""
    return f"{run_label(rec)} · {when} · {rec.id}{thinned}{status}"


def series_of(
    data: dict[str, np.ndarray],
    surfaces: Sequence[tuple[float, Surface]] = (),
    mu: Vector | None = None,
) -> dict[str, Vector]:
    """The plotted signals of a trace in display units (N, mm, mrad), every sample: those of
    sim.study.style.PLOTS; the friction's parts need the run's surfaces (and mu, per sample,
    its cone)."""
    lam = np.asarray(data["lambda"], dtype=float)
    lam_d = np.asarray(data["lambda_d"], dtype=float)
    dx = np.asarray(data["dx"], dtype=float)
    z = np.asarray(data["z"], dtype=float)
    out = {
        "lambda": lam,
        "lambda_d": lam_d,
        "delta_lambda": lam - lam_d,
        **{f"dx{i + 1}": dx[:, i] * 1e3 for i in range(6)},
        **{f"z{i + 1}": z[:, i] * 1e3 for i in range(6)},
    }
    if surfaces and "f_f" in data and "p" in data:
        out["f_n"], out["f_t"] = friction_parts(data["f_f"], data["p"], surfaces, data["t"])
    else:
        out["f_n"] = out["f_t"] = np.full(len(lam), np.nan)
    out["mu_lambda"] = np.abs(lam) * (np.full(len(lam), np.nan) if mu is None else mu)
    return out


def nearest_index(t: Vector, time_: float) -> int:
    """Index of the sample of the (sorted) times `t` nearest to `time_`."""
    n = len(t)
    if n == 0:
        raise ValueError("no samples")
    i = int(np.searchsorted(t, time_))
    if i <= 0:
        return 0
    if i >= n:
        return n - 1
    return i - 1 if time_ - t[i - 1] <= t[i] - time_ else i


def interp_onto(t_a: Vector, t_b: Vector, y_b: Vector) -> Vector:
    """y_b (samples at t_b) at the times t_a; NaN outside b's time span (no extrapolation)."""
    y_b = np.asarray(y_b, dtype=float)
    if len(t_b) == 0:
        return np.full((len(t_a), *y_b.shape[1:]), np.nan)
    if y_b.ndim == 1:
        return np.interp(t_a, t_b, y_b, left=np.nan, right=np.nan)
    cols = [np.interp(t_a, t_b, y_b[:, j], left=np.nan, right=np.nan) for j in range(y_b.shape[1])]
    return np.stack(cols, axis=1)


def display_indices(n: int, max_points: int = REPLAY_POINTS) -> NDArray[np.int_]:
    """Every s-th sample so that at most max_points are drawn, and always the last one."""
    if n <= 0:
        return np.zeros(0, dtype=int)
    stride = max(1, math.ceil(n / max_points))
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def classify_stick(
    f_f: Vector, lam: Vector, mu: float | Vector, tol: float = STICK_TOLERANCE
) -> NDArray:
    """True where the contact sticks: the friction force is inside the cone, |f_t| < mu |lambda|.

    f_f (n, 3) is tangential (sim.model.friction); at the cone's rim (within `tol`) it slips.
    """
    f = np.atleast_2d(np.asarray(f_f, dtype=float))
    lam = np.atleast_1d(np.asarray(lam, dtype=float))
    bound = (1.0 - tol) * np.asarray(mu, dtype=float) * np.abs(lam)
    return np.asarray(np.linalg.norm(f, axis=1) < bound)


def friction_mu(f: ContactFriction) -> float | None:
    """The Coulomb coefficient of a model with a friction cone (coulomb, lugre), else None."""
    mu = friction_value(f, "mu")  # sim.spec's flat name: LuGre's mu_c, Coulomb's mu
    return None if mu is None else float(mu)


@dataclass(frozen=True)
class OrientationError:
    """The orientation error as the controller computes it (sim.control.controller, Remark 3.2)."""

    eta: float  # scalar part, as the controller took it (eta >= 0 unless `negative`)
    eps: Vector  # vector part, in the frame of R_d
    angle: float  # [rad] 2 atan2(|eps|, eta): above pi when eta < 0 (the long way round)
    axis: Vector  # unit axis in frame R_d (x if the angle is 0)
    flipped: bool  # the matrix's quaternion had eta < 0: -q is used (same rotation)
    norm_drift: float  # |q| - 1 of the quaternion read off the matrix, before normalising
    #: the controller took the quaternion with eta < 0 (quaternion_hemisphere = "free", read
    #: off the run's recorded eta): eq. (44) turns the tool the long way round
    negative: bool = False


def orientation_error(dR: Vector, eta_used: float | None = None) -> OrientationError:
    """(eta, eps) of dR = R_d^T R_n as the controller takes it: eta >= 0 (the lab's rule),
    unless the run records that its controller used eta < 0 (`eta_used`, the trace's eta at
    this sample: quaternion_hemisphere = "free"); then -q, the same rotation the long way.

    The quaternion is computed from a rotation matrix at every sample (not integrated), so its
    norm drift is only rounding and the non-orthogonality of dR: that is what is reported.
    """
    R = np.asarray(dR, dtype=float).reshape(3, 3)
    raw = pin.Quaternion(R)
    norm_drift = float(math.sqrt(raw.w**2 + raw.x**2 + raw.y**2 + raw.z**2) - 1.0)
    eta, eps = quaternion_from_rotation(R)
    negative = eta_used is not None and eta_used < 0.0 and eta > 0.0
    if negative:
        eta, eps = -eta, -eps
    angle = quaternion_angle(eta, eps)
    s = float(np.linalg.norm(eps))
    axis = eps / s if s > 1e-15 else np.array([1.0, 0.0, 0.0])
    return OrientationError(
        eta=eta, eps=eps, angle=angle, axis=axis, flipped=raw.w < 0.0, norm_drift=norm_drift,
        negative=negative,
    )  # fmt: skip


def recorded_value(data: dict[str, Vector], column: str, k: int) -> float | None:
    """A recorded value at sample k, or None where there is no such sample, column or value."""
    col = data.get(column)
    if col is None or not 0 <= k < len(col) or not math.isfinite(float(col[k])):
        return None
    return float(col[k])


# --- a stored run ------------------------------------------------------------------------------
@dataclass(frozen=True)
class StoredRun:
    run_id: str
    label: str
    preset: Preset
    controller: str
    source: str
    data: dict[str, Vector]
    series: dict[str, Vector]
    events: tuple[dict[str, Any], ...]
    timeline: Timeline  # the settings at t = 0 and each change (sim.spec)
    surfaces: tuple[tuple[float, Surface], ...]  # (from t, surface) in time order
    mus: tuple[tuple[float, float | None], ...]  # (from t, mu of the contact friction)
    #: None: every sample; else the record's decimation (an imported decimated bundle)
    decimation: dict[str, Any] | None = None

    @property
    def t(self) -> Vector:
        return self.data["t"]

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    def surface_at(self, t: float) -> Surface:
        return _at(self.surfaces, t)

    def mu_at(self, t: float) -> float | None:
        return _at(self.mus, t)

    def mu_series(self) -> Vector:
        """mu at every sample (NaN where the model has no cone)."""
        return _mu_series(self.t, self.mus)

    def sliding(self, t: float) -> SlidingWindow | None:
        """The sliding-mode views' samples of this run up to the sample nearest t (the same
        window as a live run's, app.lab.sliding, from the recorded s, s_d, s1 and sigma: NaN
        for the model-based baseline and for runs stored before those columns)."""
        k_end = nearest_index(self.t, t) + 1
        lambda_x = self.timeline.settings_at(float(self.t[k_end - 1])).gains.vec("lambda_x")
        return sliding_window(self.data, k_end, float(self.preset.T), lambda_x)

    def world(self, version: int) -> World:
        p = self.data.get("pd", self.data["p"])
        idx = display_indices(len(p), 400)
        lam_max = float(np.nanmax(np.abs(self.series["lambda_d"]))) if len(self.t) else 1.0
        surface = self.surface_at(self.duration)
        return World(
            version=version,
            surface=surface,
            surface_model=surface,
            tool=self.preset.tool,
            path=np.asarray(p[idx], dtype=float),
            force_scale=0.15 / max(lam_max, 1.0),
        )


def _mu_series(t: Vector, mus: Sequence[tuple[float, float | None]]) -> Vector:
    out = np.full(len(t), np.nan)
    for (t0, mu), nxt in zip(mus, (*mus[1:], (math.inf, None)), strict=True):
        if mu is not None:
            out[(t >= t0) & (t < nxt[0])] = mu
    return out


def _at(changes: Sequence[tuple[float, Any]], t: float) -> Any:
    value = changes[0][1]
    for t0, v in changes:
        if t0 <= t + 1e-12:
            value = v
    return value


def surfaces_of(timeline: Timeline) -> tuple[tuple[float, Surface], ...]:
    """(from t, surface) of a run, in time order: the timeline's changes of the surface."""
    out: list[tuple[float, Surface]] = [(0.0, timeline.initial.surface)]
    for change in timeline.changes:  # the run model's changes, never the events' text
        if "surface" in change.fields:
            out.append((change.t, change.fields["surface"]))
    return tuple(out)


def load_run(store: RunSource, run_id: str) -> StoredRun:
    rec = store.get(run_id)
    if rec is None:
        raise ReplayError(f"no run {run_id}")
    if rec.status != "done":
        raise ReplayError(f"run {run_id} is {rec.status}: it can be replayed once it is done")
    try:
        arrays = store.load_arrays(run_id)
    except OSError as exc:
        raise ReplayError(f"run {run_id}: its trace cannot be read ({exc})") from None
    data = {k: np.asarray(v, dtype=float) for k, v in arrays.items() if k != "T"}
    if len(data.get("t", ())) == 0:
        raise ReplayError(f"run {run_id} has no samples")
    try:
        timeline = rec.timeline()
    except (PresetError, ValueError) as exc:
        raise ReplayError(f"run {run_id}: its settings cannot be read ({exc})") from None
    preset = timeline.initial
    surfaces = surfaces_of(timeline)
    mus: list[tuple[float, float | None]] = [(0.0, friction_mu(preset.friction))]
    for change in timeline.changes:  # the run model's changes, never the events' text
        if "friction" in change.fields:
            mus.append((change.t, friction_mu(change.fields["friction"])))
    mu_of_t = _mu_series(np.asarray(data["t"], dtype=float), mus)
    return StoredRun(
        run_id=run_id,
        label=run_label(rec),
        preset=preset,
        controller=rec.controller,
        source=rec.source,
        data=data,
        series=series_of(data, surfaces, mu_of_t),
        events=tuple(rec.events or ()),
        timeline=timeline,
        surfaces=tuple(surfaces),
        mus=tuple(mus),
        decimation=getattr(rec, "decimation", None),
    )


# --- what is drawn -----------------------------------------------------------------------------
@dataclass(frozen=True)
class PlotData:
    """One replay plot: x, then the series (a's, b's or a - b), then the change marks (one
    series per kind, vertical lines) and the cursor point."""

    key: str
    title: str
    labels: tuple[str, ...]  # of the data series, in order (marks and cursor not included)
    kinds: tuple[str, ...]  # "a", "b" or "diff" per series
    x: Vector
    series: tuple[Vector, ...]
    marks: tuple[tuple[float, str], ...]  # (t, kind of sim.study.style.EVENT_KINDS_SHOWN)
    cursor_index: int  # into x
    names: tuple[str, ...] = ()  # the quantity (key of sim.study.style.STYLES) of each series

    def cursor(self) -> Vector:
        """The cursor series: NaN except at the cursor, on the first series."""
        out = np.full(len(self.x), np.nan)
        first = self.series[0] if self.series else np.zeros(len(self.x))
        v = first[self.cursor_index]
        out[self.cursor_index] = v if np.isfinite(v) else 0.0
        return out

    def arrays(self, lo: float = -1.0, hi: float = 1.0) -> tuple[Vector, ...]:
        """x, the series, a vertical line from lo to hi per mark (one series per kind), the
        cursor."""
        x, ys, marks = with_marks(self.x, self.series, self.marks, lo, hi, (self.cursor(),))
        return (x, *ys[:-1], *marks.values(), ys[-1])

    def y_range(self, mode: str = AXES_FIT_ALL) -> tuple[float, float]:
        """The y range of the finite values: all, or the steady state (sim.study.style)."""
        return axis_range(self.x, self.series, mode)


@dataclass(frozen=True)
class Pose:
    """What the scene draws of a run at one sample, live (app.ui.scene from a Snapshot) or
    replayed (Frame.pose)."""

    link_poses: dict[str, Vector]  # 4x4 pose of each link in frame 0
    p: Vector  # tool position [m]
    R_n: Vector  # tool orientation (frame n in frame 0)
    R_d: Vector  # desired orientation
    normal: Vector  # unit surface normal at p
    lam: float  # lambda, eq. (52) [N]
    lam_d: float  # lambda_d [N]
    f_f: Vector  # contact friction force [N]
    mu: float | None  # friction coefficient (None: no cone)
    trail: Vector  # (n, 3) tool positions up to this sample (decimated)
    stick: NDArray | None  # per trail point: 1 stick, 0 slip, -1 no cone (None: no cone at all)
    eta_used: float | None = None  # the controller's eta at this sample (None: not recorded)


@dataclass(frozen=True)
class Frame:
    """The replay at one time: what the scene draws."""

    t: float
    index: int  # sample of a
    pose: Pose  # run a at that sample
    orientation: OrientationError
    ghost_poses: dict[str, Vector] | None  # b's arm at t (None without b or outside b's span)
    ghost_tool: str | None


@dataclass
class Comparison:
    """The run replayed (a), optionally a second one (b), and whether to show a - b."""

    a: StoredRun
    b: StoredRun | None = None
    difference: bool = False
    robot: A465 = field(default_factory=A465)
    max_points: int = REPLAY_POINTS

    def __post_init__(self) -> None:
        self._idx = display_indices(len(self.a.t), self.max_points)
        self._b_on_a: dict[str, Vector] = {}
        if self.b is not None:
            self._b_on_a = {k: interp_onto(self.a.t, self.b.t, v) for k, v in self.b.series.items()}
        mu = self.a.mu_series()
        self._stick: NDArray | None = None  # 1 stick, 0 slip, -1 no friction cone, per sample
        if np.isfinite(mu).any():
            stick = classify_stick(self.a.data["f_f"], self.a.data["lambda"], np.nan_to_num(mu))
            self._stick = np.where(np.isfinite(mu), stick.astype(np.int8), np.int8(-1))

    @property
    def duration(self) -> float:
        return self.a.duration

    def b_on_a(self, name: str) -> Vector:
        """b's series `name` at a's sample times (NaN outside b's span)."""
        return self._b_on_a[name]

    def difference_of(self, name: str) -> Vector:
        """a - b at a's sample times (NaN outside b's span)."""
        return self.a.series[name] - self._b_on_a[name]

    def plots(self, t: float) -> list[PlotData]:
        idx = self._idx
        x = self.a.t[idx]
        cursor = nearest_index(x, t)
        marks = self.marks()
        out = []
        for spec in PLOT_LAYOUT:
            key, title = spec.key, spec.title
            names = [(q, STYLES[q].legend) for q in spec.quantities]
            labels: list[str] = []
            kinds: list[str] = []
            quantities: list[str] = []
            series: list[Vector] = []
            for name, label in names:
                quantities.append(name)
                if self.b is not None and self.difference:
                    labels.append(f"{label} a−b")
                    kinds.append("diff")
                    series.append(self.difference_of(name)[idx])
                else:
                    labels.append(label)
                    kinds.append("a")
                    series.append(self.a.series[name][idx])
            if self.b is not None and not self.difference:
                for name, label in names:
                    quantities.append(name)
                    labels.append(f"{label} ({self.b.label})")
                    kinds.append("b")
                    series.append(self._b_on_a[name][idx])
            out.append(
                PlotData(
                    key,
                    title,
                    tuple(labels),
                    tuple(kinds),
                    x,
                    tuple(series),
                    marks,
                    cursor,
                    tuple(quantities),
                )  # fmt: skip
            )
        return out

    def marks(self) -> tuple[tuple[float, str], ...]:
        """(t, kind) of run a's changes, as the plots mark them (sim.study.style)."""
        out = []
        for e in self.a.events:
            detail = e.get("detail") or {}
            fam = event_family(str(e.get("kind", "")), detail, SETTING_GROUPS)
            if fam is not None and isinstance(e.get("t"), int | float):
                out.append((float(e["t"]), fam))
        return tuple(out)

    def cursor_index(self, t: float) -> int:
        """Index of the displayed point nearest t (what the plots' cursor shows)."""
        return nearest_index(self.a.t[self._idx], t)

    def frame(self, t: float) -> Frame:
        a = self.a
        k = nearest_index(a.t, t)
        d = a.data
        q = d["q"][k]
        p = d["p"][k]
        R_n = d["Rn"][k].reshape(3, 3)
        R_d = d["Rd"][k].reshape(3, 3) if "Rd" in d else R_n
        grad = np.asarray(a.surface_at(float(a.t[k])).gradient(p), dtype=float)
        trail_idx = self._idx[self._idx <= k]
        if len(trail_idx) == 0 or trail_idx[-1] != k:
            trail_idx = np.append(trail_idx, k)
        ghost = None
        ghost_tool = None
        if self.b is not None and len(self.b.t) and self.b.t[0] <= t <= self.b.t[-1] + 1e-9:
            kb = nearest_index(self.b.t, t)
            ghost = self.robot.link_poses(self.b.data["q"][kb])
            ghost_tool = self.b.preset.tool
        return Frame(
            t=float(a.t[k]),
            index=k,
            pose=Pose(
                link_poses=self.robot.link_poses(q),
                p=p,
                R_n=R_n,
                R_d=R_d,
                normal=grad / max(float(np.linalg.norm(grad)), 1e-12),
                lam=float(d["lambda"][k]),
                lam_d=float(d["lambda_d"][k]),
                f_f=d["f_f"][k],
                mu=a.mu_at(float(a.t[k])),
                trail=d["p"][trail_idx],
                stick=None if self._stick is None else self._stick[trail_idx],
            ),
            orientation=orientation_error(d["dR"][k], recorded_value(d, "eta", k)),
            ghost_poses=ghost,
            ghost_tool=ghost_tool,
        )


# --- the replay's clock and its thread ---------------------------------------------------------
class ReplayClock:
    """Replay time: seek, play, pause, speed; advanced by wall time (thread-safe)."""

    def __init__(self, duration: float, clock: Callable[[], float] = time.perf_counter) -> None:
        self.duration = duration
        self._clock = clock
        self._lock = threading.Lock()
        self._t = 0.0
        self._speed = 1.0
        self._playing = False
        self._anchor_wall = clock()
        self._anchor_t = 0.0

    def _now(self) -> float:
        if not self._playing:
            return self._t
        t = self._anchor_t + (self._clock() - self._anchor_wall) * self._speed
        if t >= self.duration:
            self._playing = False
            self._t = self.duration
            return self.duration
        return t

    @property
    def t(self) -> float:
        with self._lock:
            self._t = self._now()
            return self._t

    @property
    def playing(self) -> bool:
        with self._lock:
            self._t = self._now()
            return self._playing

    def seek(self, t: float) -> None:
        with self._lock:
            self._t = min(max(0.0, float(t)), self.duration)
            self._anchor_t, self._anchor_wall = self._t, self._clock()

    def play(self) -> None:
        with self._lock:
            self._t = self._now()
            if self._t >= self.duration:
                self._t = 0.0  # from the start again, as the live Play does
            self._anchor_t, self._anchor_wall = self._t, self._clock()
            self._playing = True

    def pause(self) -> None:
        with self._lock:
            self._t = self._now()
            self._playing = False

    def set_speed(self, speed: float) -> None:
        with self._lock:
            self._t = self._now()
            self._anchor_t, self._anchor_wall = self._t, self._clock()
            self._speed = float(speed)


class ReplayPlayer(threading.Thread):
    """Shows the replay at its clock's time: at REPLAY_HZ while playing, at once after a seek."""

    def __init__(self, clock: ReplayClock, show: Callable[[float], None], name: str) -> None:
        super().__init__(name=name, daemon=True)
        self.clock = clock
        self.show = show
        self._wake = threading.Event()
        self._stop_event = threading.Event()
        self.frames = 0
        self.show_time = 0.0
        self._dirty = True

    def wake(self) -> None:
        self._wake.set()

    def redraw(self) -> None:
        """Show the clock's time again even if it has not changed (a new run or comparison)."""
        self._dirty = True
        self._wake.set()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop_event.set()
        self._wake.set()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(timeout)

    def run(self) -> None:
        period = 1.0 / REPLAY_HZ
        shown: float | None = None
        while not self._stop_event.is_set():
            t = self.clock.t
            if t != shown or self._dirty:
                self._dirty = False
                start = time.perf_counter()
                try:
                    self.show(t)
                except Exception:  # a closing client: stop quietly
                    if self._stop_event.is_set():
                        return
                    raise
                shown = t
                self.frames += 1
                self.show_time += time.perf_counter() - start
            playing = self.clock.playing
            self._wake.wait(period if playing else 1.0)
            self._wake.clear()
