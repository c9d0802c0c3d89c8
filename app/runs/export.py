"""A run (or two, compared) as one self-contained HTML page that plays without the server.

    html = replay_html(store, rec)                 # one run
    html = replay_html(store, rec, other=rec_b)    # run b as a ghost arm and dashed series

Everything is inline (app/runs/replay_template.html: a small canvas renderer in plain JavaScript,
no library, no font, no network): the A465's link meshes (assets/a465 via
app.ui.scene.link_meshes), made coarser by vertex clustering; the true surface; the link poses
computed here with sim.model.robot.A465.link_poses from the trace's joint angles, about FPS frames
per second of simulated time; the desired path (pd) and the tool trail (p); the force, force
error, position error and orientation error as plots with a cursor; events on the time axis;
name, preset, settings and metrics.

Sizes are bounded: at most MAX_FRAMES poses and MAX_PLOT_POINTS samples per series (even
strides over the run; the cursor's value is read from these), whatever the run's length.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.runs.store import RunRecord, RunStore, count, decimation_text, json_safe, run_label
from sim.experiments import PRESETS, Preset, PresetError, with_overrides
from sim.model.robot import A465, LINK_NAMES
from sim.model.surfaces import Surface
from sim.spec import SETTINGS, Timeline, describe, diff
from sim.study.metrics import METRICS, RUN_METRICS
from sim.study.style import event_family, style_json

#: setting name -> its group (which kind of change an event is)
SETTING_GROUPS = {name: s.group for name, s in SETTINGS.items()}

TEMPLATE = Path(__file__).with_name("replay_template.html")
DATA_MARK = "/*__FORCELAB_DATA__*/null"
FPS = 30.0  # poses per second of simulated time
MAX_FRAMES = 3000
MAX_PLOT_POINTS = 1500
MESH_CELL = 0.004  # [m] vertex clustering of the link meshes
TOOLS = ("tool_ball", "tool_finger")
#: Metrics shown on the page: key -> label (units: sim.study.metrics.METRICS).
SHOWN_METRICS = {
    "max_position_error_settled": "max position error after settling",
    "rms_position_error_settled": "rms position error after settling",
    "max_orientation_error": "max orientation error",
    "final_force_error": "final |force error|",
    "rms_force_error_settled": "rms force error after settling",
    "duration": "simulated time",
}
#: Records made before the one metric vocabulary (no metrics_version) hold m and rad.
OLD_SCALE = {"m": (1e3, "mm"), "rad": (1e3, "mrad")}
OLD_UNITS = {"max_position_error_settled": "m", "rms_position_error_settled": "m",
             "max_orientation_error": "rad"}  # fmt: skip
#: Event kinds that were changes of settings before the run model (older records): the
#: timeline shows the changes now, these are not listed a second time.
SETTINGS_EVENTS = frozenset(
    {"load", "gains", "plant", "surface", "surface_model", "settings", "controller",
     "sampling_time", "gain_set", "reset"}
)  # fmt: skip


@dataclass(frozen=True)
class Mesh:
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]


def cluster(vertices: NDArray[Any], faces: NDArray[Any], cell: float) -> Mesh:
    """Vertex clustering: vertices in one cube of side `cell` merge into their mean; faces
    that lose a corner vanish, duplicates go. Keeps the outline of a mesh, drops detail."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    keys = np.floor(v / cell).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, inverse, v)
    merged /= counts[:, None]
    g = inverse[f]
    keep = (g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])
    g = g[keep]
    _, first = np.unique(np.sort(g, axis=1), axis=0, return_index=True)
    g = g[np.sort(first)]
    used, remap = np.unique(g, return_inverse=True)
    return Mesh(merged[used], remap.reshape(-1, 3))


@cache
def _robot_meshes(tool: str) -> tuple[tuple[str, tuple[int, int, int], Mesh], ...]:
    from app.ui.scene import link_meshes  # viser and trimesh: only when a page is made

    out = []
    for m in link_meshes():
        if m.name in TOOLS and m.name != tool:
            continue
        link = "link6" if m.name in TOOLS else m.name
        out.append((link, m.color, cluster(m.vertices, m.faces, MESH_CELL)))
    return tuple(out)


def _mesh_json(mesh: Mesh, color: tuple[int, int, int], link: str | None) -> dict[str, Any]:
    return {
        "link": link,
        "color": list(color),
        "v": np.round(mesh.vertices * 1e4).astype(int).reshape(-1).tolist(),  # 0.1 mm
        "f": mesh.faces.reshape(-1).tolist(),
    }


def preset_of(rec: RunRecord) -> Preset:
    """The settings a run started with (t = 0), as its record's timeline says."""
    try:
        return rec.timeline().initial
    except (PresetError, ValueError):
        return PRESETS[rec.preset]


def _value_text(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, tuple):
        return "[" + ", ".join(_value_text(v) for v in value) + "]"
    return str(value)


def initial_settings(timeline: Timeline) -> dict[str, str]:
    """The settings at t = 0 that differ from the preset's (with the same gain set): what the
    student or the API changed before the run started, by sim.spec's names."""
    s0 = timeline.initial
    ref = PRESETS[s0.name]
    out: dict[str, str] = {}
    if s0.gain_set != ref.gain_set:
        out["gains"] = s0.gain_set
        ref = with_overrides(ref, {"gains": s0.gain_set})
    for name, (_, new) in diff(ref, s0).items():
        if name in SETTINGS and name not in ("gains", "controller"):
            out[name] = _value_text(new)
    return out


def change_texts(timeline: Timeline) -> list[dict[str, Any]]:
    """Each change of the timeline at its time, as a student reads it: 'mu = 0.3 (was 0.47)'."""
    out = []
    for t, changed in timeline.shown():
        parts = [
            f"{describe(k, new)} (was {_value_text(old)})"
            for k, (old, new) in changed.items()
            if k in SETTINGS
        ]
        if parts:
            fam = event_family("settings", changed, SETTING_GROUPS) or "surface"
            out.append({"t": float(t), "kind": "settings", "text": ", ".join(parts), "family": fam})
    return out


def played_text(rec: RunRecord) -> list[dict[str, str]]:
    """The pace of the run: as played in the lab (simulated s per wall s while playing) and
    the speed of its computation (simulated s per wall s computing)."""
    out = []
    played = rec.settings.get("played") if rec.source == "live" else None
    if isinstance(played, dict):
        sim, wall = played.get("simulated"), played.get("wall")
        if isinstance(sim, int | float) and isinstance(wall, int | float) and wall > 0:
            out.append({"label": "real-time factor as played", "value": f"{sim / wall:.3g}",
                        "unit": "x"})  # fmt: skip
    rtf = (rec.metrics or {}).get("real_time_factor")
    if isinstance(rtf, int | float) and math.isfinite(rtf):
        what = "computed at" if rec.source == "live" else "real-time factor of the computation"
        out.append({"label": what, "value": f"{rtf:.4g}", "unit": "x real time"})
    return out


def _surface_json(surface: Surface) -> dict[str, Any]:
    tm = surface.mesh()
    v = np.asarray(tm.vertices)
    size = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    mesh = Mesh(v, np.asarray(tm.faces))
    if len(tm.faces) > 6000:  # the sphere (5120) stays smooth; finer meshes are clustered
        mesh = cluster(v, tm.faces, size / 28.0)
    return _mesh_json(mesh, (205, 170, 120), None)


def _stride(n: int, most: int) -> NDArray[np.int64]:
    if n <= most:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, most).round().astype(np.int64))


def _rounded(x: NDArray[Any], digits: int) -> list[Any]:
    y = np.round(np.asarray(x, dtype=np.float64), digits)
    return [None if not math.isfinite(v) else v for v in y.reshape(-1).tolist()]


def _event_text(e: dict[str, Any]) -> str:
    detail = e.get("detail") or {}
    parts = []
    for k, v in list(detail.items())[:4]:
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, dict | list):
            v = json.dumps(v)[:40]
        parts.append(f"{k}={v}")
    return str(e.get("kind", "")) + (": " + ", ".join(parts) if parts else "")


def trace_json(
    rec: RunRecord, n: int, T: float, drawn_from_full: bool = False, budget: float = 10e6
) -> dict[str, Any]:
    """What the page says of the trace's samples: all n, or (a record's decimation) which.
    `drawn_from_full`: a bundle's page, drawn from the n samples of which its trace.npz keeps
    some to fit `budget` bytes (app.runs.bundle); else the page shows the samples the run has."""
    dec = rec.decimation
    if not dec:
        return {"decimated": False, "text": f"every sample ({count(n)} at T = {T * 1e3:g} ms)"}
    kept = "with the first, the last and the samples around each change"
    if drawn_from_full:
        text = (
            f"this bundle's trace.npz holds {decimation_text(dec)}, {kept} ({count(dec['kept'])} "
            f"rows, to fit {budget / 1e6:g} MB); this page and the figures are drawn from all "
            f"{count(n)} samples"
        )
    else:
        text = (
            f"{decimation_text(dec)}, {kept} ({count(dec['kept'])} rows): imported from a bundle "
            "decimated to fit its size limit; the full-rate trace is on the server that made it"
        )
    return {"decimated": True, "text": text}


def run_json(rec: RunRecord, arrays: dict[str, NDArray[Any]], label: str) -> dict[str, Any]:
    """What the page needs of one run: frames of link poses, path, trail, series, events."""
    robot = A465()
    t = np.asarray(arrays["t"], dtype=np.float64)
    q = np.asarray(arrays["q"], dtype=np.float64)
    ok = np.all(np.isfinite(q), axis=1) & np.isfinite(t)
    t_ok, q_ok = t[ok], q[ok]
    if len(t_ok) == 0:
        raise ValueError(f"run {rec.id} has no finite joint angles to draw")
    t0, t1 = float(t_ok[0]), float(t_ok[-1])
    n_frames = int(min(MAX_FRAMES, max(2, math.ceil((t1 - t0) * FPS) + 1)))
    ft = np.linspace(t0, t1, n_frames)
    idx = np.clip(np.searchsorted(t_ok, ft, side="right") - 1, 0, len(t_ok) - 1)
    poses = []
    for k in idx:
        P = robot.link_poses(q_ok[k])
        row: list[float] = []
        for name in LINK_NAMES:
            M = P[name]
            row.extend(M[:3, :3].reshape(-1).tolist())
            row.extend(M[:3, 3].tolist())
        poses.append(row)
    s = _stride(len(t), MAX_PLOT_POINTS)
    dx = np.asarray(arrays["dx"])
    lam, lam_d = np.asarray(arrays["lambda"]), np.asarray(arrays["lambda_d"])
    series = {
        "t": _rounded(t[s], 5),
        "lambda": _rounded(lam[s], 4),
        "lambda_d": _rounded(lam_d[s], 4),
        "dlambda": _rounded((lam - lam_d)[s], 4),
        "dx1": _rounded(dx[s, 0] * 1e3, 4),
        "dx2": _rounded(dx[s, 1] * 1e3, 4),
        "dx3": _rounded(dx[s, 2] * 1e3, 4),
        "dx4": _rounded(dx[s, 3] * 1e3, 4),
        "dx5": _rounded(dx[s, 4] * 1e3, 4),
        "dx6": _rounded(dx[s, 5] * 1e3, 4),
        "orient_err": _rounded(np.asarray(arrays["orient_err"])[s], 6),
    }
    try:
        timeline = rec.timeline()
    except (PresetError, ValueError):
        timeline = Timeline(PRESETS[rec.preset])
    preset = timeline.initial
    metrics = []
    old = "metrics_version" not in (rec.metrics or {})
    for key, text in SHOWN_METRICS.items():
        value = (rec.metrics or {}).get(key)
        if isinstance(value, int | float) and math.isfinite(value):
            base = key.removesuffix("_settled")
            unit = METRICS.get(base, RUN_METRICS.get(base, ("", "")))[0]
            if old and key in OLD_UNITS:
                scale, unit = OLD_SCALE[OLD_UNITS[key]]
                value *= scale
            if old and key == "final_force_error":
                value = abs(value)  # signed before
            metrics.append({"label": text, "value": f"{value:.4g}", "unit": unit})
    metrics.extend(played_text(rec))
    modelled = "timeline" in rec.settings  # else an older record: its events say it all
    events: list[dict[str, Any]] = [
        {
            "t": float(e["t"]),
            "kind": str(e.get("kind", "")),
            "text": _event_text(e),
            "family": event_family(str(e.get("kind", "")), e.get("detail") or {}, SETTING_GROUPS)
            or "run",
        }
        for e in (rec.events or [])
        if isinstance(e.get("t"), int | float)
        and e.get("kind") != "load"
        and not (modelled and e.get("kind") in SETTINGS_EVENTS)
    ]
    events = sorted(change_texts(timeline) + events, key=lambda e: float(e["t"]))
    return {
        "label": label,
        "id": rec.id,
        "name": rec.name,
        "preset": rec.preset,
        "title": preset.title,
        "section": preset.section,
        "controller": rec.controller,
        "source": rec.source,
        "settings": json_safe(initial_settings(timeline)),
        "metrics": metrics,
        "seed": rec.seed,
        "code_version": rec.code_version,
        "created": rec.created,
        "T": float(arrays["T"]) if "T" in arrays else preset.T,
        "trace": trace_json(rec, len(t), float(arrays["T"]) if "T" in arrays else preset.T),
        "t0": t0,
        "t1": t1,
        "frames": {"t": _rounded(ft, 5), "poses": _rounded(np.asarray(poses), 5)},
        "path": _rounded(np.asarray(arrays["pd"])[s], 5),
        "trail": _rounded(np.asarray(arrays["p"])[s], 5),
        "series": series,
        "events": events,
        "surface": _surface_json(preset.surface),
        "tool": preset.tool,
    }


def page_json(
    runs: list[tuple[RunRecord, dict[str, NDArray[Any]], str]],
) -> dict[str, Any]:
    """The data of a page: the robot's meshes (run a's tool) and each run."""
    first = runs[0][0]
    tool = preset_of(first).tool
    meshes = [_mesh_json(mesh, color, link) for link, color, mesh in _robot_meshes(tool)]
    return {
        "format": 1,
        "style": json.loads(style_json()),  # sim.study.style: the lab's colours and labels
        "links": list(LINK_NAMES),
        "meshes": meshes,
        "runs": [run_json(rec, arrays, label) for rec, arrays, label in runs],
    }


def render_page(data: dict[str, Any]) -> str:
    """The template with the data inline (as JSON that cannot end the <script> element)."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    text = text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    template = TEMPLATE.read_text(encoding="utf-8")
    if DATA_MARK not in template:  # pragma: no cover - the template is part of the package
        raise RuntimeError(f"{TEMPLATE} lacks the data mark {DATA_MARK}")
    return template.replace(DATA_MARK, text, 1)


def replay_html(store: RunStore, rec: RunRecord, other: RunRecord | None = None) -> str:
    """The self-contained page of a done run (and of a second one, compared)."""

    runs = [(rec, store.load_arrays(rec.id), run_label(rec))]
    if other is not None:
        runs.append((other, store.load_arrays(other.id), run_label(other)))
    return render_page(page_json(runs))
