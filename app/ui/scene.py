"""The 3D scene of one client: the A465, its tool, the surface, paths, frames and forces.

Meshes are sent once (the robot's links when the client connects, a surface when it changes);
every frame only moves handles (`.position`, `.wxyz`, arrow and line points) inside
`client.atomic()`, as viser's performance notes ask. The links are the STL meshes of the URDF
(assets/a465), each under a frame placed at its DH frame from sim.model.robot.A465.link_poses (the
URDF's visual origins are the link frames). Colours come from the URDF's materials.

Drawn: the robot and the preset's tool (tool_ball or tool_finger), the true surface, the
controller's surface model when it differs (exp5: the flat plate, faint), the desired path
(task position over the run), the tool's trail (the plot window, bounded), the frames R_d and
R_n at the tool, and the contact force as arrows (measured, desired) pressing on the surface,
in the plots' colours, beside the tool on the side away from the arm's base (`outward`), with
one block of labels beyond them that states their scale (label_anchor, label_text).

On demand (the panel's Overlays, made on first use): the tangential part of the contact force
(the friction force f_f), the friction cone (half-angle atan mu around the normal, apex at the
contact, opening into the surface, which turns translucent) and the trail split into stick and
slip for Coulomb-like models; the orientation error of dR = R_d^T R_n as an axis-angle arrow on
a 1-2-5 scale. In a replay, run b's arm as a translucent ghost, a shell GHOST_GROWTH larger.

Cameras: the overview, and the close-up (close_up) that Play frames and that follows the tool.
Projector mode: arrows and trail PROJECTOR_FACTOR thicker, the labels' type PROJECTOR_FONT.
Where everything goes is a pure function of the contact (tests/test_scene.py).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
import viser
from numpy.typing import NDArray

from app.lab.live import World
from app.lab.snapshot import MAX_POINTS, Snapshot
from app.runs.replay import Frame, OrientationError, Pose, orientation_error
from app.ui.send import set_array, set_position, set_text, set_wxyz, translate_camera
from sim.control.quaternion import quaternion_from_rotation
from sim.model.robot import LINK_NAMES, URDF_PATH
from sim.model.surfaces import Surface
from sim.study.style import PROJECTOR_FONT, PROJECTOR_WIDTH, STYLES

Vector = NDArray[np.float64]

TOOLS = ("tool_ball", "tool_finger")
#: Trail segments drawn (fixed, so the line keeps one shape; unused ones collapse to a point).
TRAIL_SEGMENTS = MAX_POINTS + 1
FRAME_AXES = 0.07  # [m] length of the axes of R_n (R_d: 1.4 times longer and thinner)
MAX_ARROW = 0.45  # [m] longest force arrow drawn (3x the length at the largest desired force)
#: Where things sit beside the tool (its radius is 2.8 cm, the wrist's 3.2 cm), on the side of
#: the contact away from the arm's base ("outward", in the surface's tangent plane), so that
#: no arrow runs inside the tool and no label covers it:
TOOL_CLEAR = 0.035  # [m] from the tool's axis: nothing is drawn nearer than this
FORCE_SIDE = 0.06  # [m] the measured force's arrow, beside the tool, ending on the surface
DESIRED_SIDE = 0.08  # [m] ... and the desired force's, beside it
ORIENT_SIDE = 0.06  # [m] the orientation error's arrow starts here, ORIENT_HEIGHT up (above
ORIENT_HEIGHT = 0.2  # the force arrows, 15 cm at the largest desired force, and the labels)
LABEL_SIDE = 0.12  # [m] the labels' block: its bottom-left corner this far outward
LABEL_BASE = 0.015  # [m] ... and this far above the surface
#: The lines of the labels' block, bottom up. One label of several lines, not one label per
#: quantity: labels are drawn at a fixed size on the screen, so labels a few cm apart in the
#: scene ran into each other at the overview camera (5 cm were 11 px there) and spread far
#: apart in the close-up; the lines of one label never overlap at any distance.
LABEL_ROWS = ("frames", "scale", "force", "friction", "orientation_scale", "orientation")
#: The orientation error's arrow: at least this long when there is an error (its scale is chosen
#: from 1-2-5 steps, and kept while the arrow stays between ORIENT_MIN and ORIENT_MAX).
ORIENT_TARGET = 0.08  # [m]
ORIENT_MIN, ORIENT_MAX = 0.03, 0.25  # [m]

COLOR_SURFACE = (205, 170, 120)
COLOR_MODEL = (120, 160, 230)
COLOR_PATH = (40, 160, 90)
COLOR_TRAIL = (220, 60, 40)


def _rgb(hex_color: str) -> tuple[int, int, int]:
    h = hex_color.lstrip("#")
    return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16))


#: The force arrows in the colours of the plots (sim.study.style): λ, λ_d and |f_t| alike.
COLOR_FORCE = _rgb(STYLES["lambda"].color)
COLOR_FORCE_DESIRED = _rgb(STYLES["lambda_d"].color)
COLOR_FRICTION = _rgb(STYLES["f_t"].color)
COLOR_CONE = (250, 200, 60)
COLOR_STICK = (40, 110, 220)  # trail where the contact sticks (|f_t| < mu lambda)
COLOR_SLIP = (230, 40, 160)  # ... and where it slips (on the cone)
COLOR_ORIENT = (130, 60, 200)
COLOR_GHOST = (70, 130, 255)
GHOST_OPACITY = 0.3
#: Run b's arm is drawn as a shell a little larger than the arm (each link's mesh scaled about
#: its centre): where both arms are at the same place, their surfaces never coincide, so the
#: two depth values never fight (z-fighting striped the overlap with surfaces that were one).
GHOST_GROWTH = 1.04
CONE_SIDES = 32

#: Fast graphics' fill light (a hemisphere light in place of the environment map's light).
FILL_GROUND = (120, 115, 110)
FILL_INTENSITY = 1.5
#: Camera presets: (position, look_at) in frame 0 [m]; z is up.
OVERVIEW = ((-0.2, -1.1, 1.0), (0.45, 0.0, 0.42))
CLOSE_UP_DISTANCE = 0.55  # [m] from the point looked at, on the free side of the surface
CLOSE_UP_SHIFT = 0.1  # [m] the close-up looks at this far outward of the contact
CLOSE_UP_ELEVATION = np.radians(25.0)  # the close-up's view above the surface
#: The close-up that follows the tool moves the camera when the tool has moved this much.
FOLLOW_STEP = 0.002  # [m]
#: Projector mode: labels, arrows and lines as much larger as the plots' lines.
PROJECTOR_FACTOR = PROJECTOR_WIDTH
#: The true surface's opacity while the friction cone shows through it (None: opaque).
SURFACE_SEE_THROUGH = 0.55


@dataclass(frozen=True)
class LinkMesh:
    name: str
    vertices: NDArray[np.float32]
    faces: NDArray[np.uint32]
    color: tuple[int, int, int]


@cache
def link_meshes(urdf_path: Path = URDF_PATH) -> tuple[LinkMesh, ...]:
    """Every visual of the URDF: mesh file, link, colour (read once per process)."""
    root = ET.parse(urdf_path).getroot()
    out = []
    for link in root.iter("link"):
        visual = link.find("visual")
        if visual is None:
            continue
        mesh = visual.find("geometry/mesh")
        if mesh is None:
            continue
        rgba = visual.find("material/color")
        color = (180, 180, 185)
        if rgba is not None:
            r, g, b, _ = (float(x) for x in rgba.get("rgba", "0.7 0.7 0.7 1").split())
            color = (int(255 * r), int(255 * g), int(255 * b))
        tm: trimesh.Trimesh = trimesh.load(  # type: ignore[assignment]
            urdf_path.parent / mesh.get("filename", ""), force="mesh"
        )
        out.append(
            LinkMesh(
                name=link.get("name", ""),
                vertices=np.asarray(tm.vertices, dtype=np.float32),
                faces=np.asarray(tm.faces, dtype=np.uint32),
                color=color,
            )
        )
    return tuple(out)


def wxyz(R: Vector) -> NDArray[np.float64]:
    """Viser's (w, x, y, z) of a rotation matrix: the controller's compiled quaternion (eta >= 0),
    about 20 times cheaper than viser.transforms' per frame and link."""
    eta, eps = quaternion_from_rotation(R)
    return np.array((eta, eps[0], eps[1], eps[2]))


def set_pose(handle: viser.SceneNodeHandle, m: Vector) -> None:
    """A frame at the homogeneous transform m (4x4), sent only where it moved (app.ui.send)."""
    set_position(handle, m[:3, 3].tolist())
    eta, eps = quaternion_from_rotation(m[:3, :3])
    set_wxyz(handle, (eta, *eps.tolist()))


def set_frame(handle: viser.SceneNodeHandle, p: Vector, R: Vector) -> None:
    """A frame at position p with rotation R, sent only where it moved."""
    set_position(handle, np.asarray(p, dtype=float).tolist())
    eta, eps = quaternion_from_rotation(R)
    set_wxyz(handle, (eta, *eps.tolist()))


def _segments(points: Vector, count: int) -> NDArray[np.float32]:
    """A polyline as `count` segments (N, 2, 3); missing ones collapse onto the last point."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    out = np.zeros((count, 2, 3), dtype=np.float32)
    if len(pts) == 0:
        return out
    if len(pts) == 1:
        out[:] = pts[0]
        return out
    segs = np.stack((pts[:-1], pts[1:]), axis=1)[-count:]
    out[: len(segs)] = segs
    out[len(segs) :] = pts[-1]
    return out


#: Each arrow's (shaft radius, head radius, head length) [m] at the normal size; projector mode
#: multiplies them by its factor.
ARROW_SIZES: dict[str, tuple[float, float, float]] = {
    "force": (0.005, 0.012, 0.025),
    "desired": (0.0035, 0.009, 0.02),
    "friction": (0.0045, 0.011, 0.022),
    "orientation": (0.0045, 0.011, 0.022),
}
TRAIL_THICKNESS = 0.0045  # [m]
LABEL_FONT = 0.9  # viser's font_screen_scale of the labels (12 px at 1)


def add_arrow(
    scene: viser.SceneApi,
    name: str,
    color: tuple[int, int, int],
    size: tuple[float, float, float],
    factor: float = 1.0,
) -> viser.ArrowsHandle:
    """One arrow of the scene (sizes in m, times `factor`); its points are set each frame."""
    shaft, head_r, head_l = (factor * x for x in size)
    return scene.add_arrows(
        name,
        np.zeros((1, 2, 3)),
        color,
        shaft_radius=shaft,
        head_radius=head_r,
        head_length=head_l,
    )


def resize_arrow(
    handle: viser.ArrowsHandle, size: tuple[float, float, float], factor: float
) -> None:
    handle.shaft_radius, handle.head_radius, handle.head_length = (factor * x for x in size)


def hide(*handles: viser.SceneNodeHandle | None) -> None:
    """Hide the handles made so far (an overlay turned off), sending only what changes."""
    for h in handles:
        if h is not None and h.visible:
            h.visible = False


def unit_cone(sides: int = CONE_SIDES) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """A cone with its apex at the origin and its base (radius 1) at z = -1 (open base)."""
    a = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    rim = np.stack((np.cos(a), np.sin(a), -np.ones(sides)), axis=1)
    vertices = np.vstack(([0.0, 0.0, 0.0], rim)).astype(np.float32)
    faces = np.array([(0, 1 + i, 1 + (i + 1) % sides) for i in range(sides)], dtype=np.uint32)
    return vertices, faces


def rotation_z_to(n: Vector) -> NDArray[np.float64]:
    """wxyz of a rotation taking +z onto the unit vector n."""
    z = np.array([0.0, 0.0, 1.0])
    n = np.asarray(n, dtype=float) / max(float(np.linalg.norm(n)), 1e-12)
    c = float(z @ n)
    if c < -1.0 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, n)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def outward(p: Vector, normal: Vector) -> NDArray[np.float64]:
    """The unit direction in the surface's tangent plane at p away from the arm's base (the
    base stands at the origin, z up): the side of the contact the arm never covers."""
    # plain floats: three-vectors cost numpy more in calls than in arithmetic (every frame)
    nx, ny, nz = (float(v) for v in normal)
    size = max(math.sqrt(nx * nx + ny * ny + nz * nz), 1e-12)
    nx, ny, nz = nx / size, ny / size, nz / size
    ax, ay = float(p[0]), float(p[1])
    along = ax * nx + ay * ny
    tx, ty, tz = ax - along * nx, ay - along * ny, -along * nz
    size = math.sqrt(tx * tx + ty * ty + tz * tz)
    if size >= 1e-6:
        return np.array((tx / size, ty / size, tz / size))
    n = np.array((nx, ny, nz))  # straight above the base: any tangent direction
    t = np.cross(n, (0.0, 1.0, 0.0))
    if np.linalg.norm(t) < 1e-6:
        t = np.cross(n, (1.0, 0.0, 0.0))
    return t / np.linalg.norm(t)


def label_anchor(p: Vector, normal: Vector, side: Vector | None = None) -> NDArray[np.float64]:
    """The bottom-left corner of the labels' block: LABEL_SIDE outward of the contact (beyond
    the force arrows), LABEL_BASE off the surface; the block reads rightwards and upwards from
    it, away from the tool, in the close-up (close_up puts `outward` on the screen's right).
    `side`: outward(p, normal) if the caller has it already."""
    p = np.asarray(p, dtype=float)
    free = -np.asarray(normal, dtype=float) / max(float(np.linalg.norm(normal)), 1e-12)
    side = outward(p, normal) if side is None else side
    return p + side * LABEL_SIDE + free * LABEL_BASE


def label_text(rows: dict[str, str]) -> str:
    """The labels' block: one line per row of LABEL_ROWS that has a text, the first at the
    bottom."""
    return "\n".join(rows[r] for r in reversed(LABEL_ROWS) if rows.get(r))


def one_arrow(segment: NDArray[np.float64]) -> NDArray[np.float32]:
    """A (tail, head) pair as viser's arrow points (1, 2, 3)."""
    return np.asarray(segment, dtype=np.float32).reshape(1, 2, 3)


def arrow_length(lam: float, scale: float) -> float:
    """A force's arrow length [m] at `scale` m/N, at most MAX_ARROW (0 for a NaN)."""
    lam = float(lam)
    if not math.isfinite(lam):
        return 0.0
    return min(max(lam * scale, -MAX_ARROW), MAX_ARROW)


def force_arrows(
    p: Vector,
    normal: Vector,
    lam: float,
    lam_d: float,
    scale: float,
    side: Vector | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(tail, head) of the measured and the desired force's arrows. The tool presses along +n
    with lambda > 0: each arrow ends on the surface, beside the tool, FORCE_SIDE and
    DESIRED_SIDE outward of the contact (drawn along the tool's axis, it ran inside the tool
    and the wrist). `side`: outward(p, normal) if the caller has it already."""
    p = np.asarray(p, dtype=float)
    n = np.asarray(normal, dtype=float)
    side = outward(p, n) if side is None else side
    out = []
    for lam_i, offset in ((lam, FORCE_SIDE), (lam_d, DESIRED_SIDE)):
        foot = p + side * offset
        out.append(np.array([foot - n * arrow_length(lam_i, scale), foot]))
    return out[0], out[1]


def friction_arrow(p: Vector, f_t: Vector, scale: float) -> NDArray[np.float64]:
    """(tail, head) of the tangential force's arrow, at the force arrows' scale: on the surface,
    in the direction of f_t, its head at the tool's rim (TOOL_CLEAR from the contact), where
    the tool does not hide it."""
    f = np.asarray(f_t, dtype=float)
    size = float(np.linalg.norm(f))
    direction = f / max(size, 1e-12)
    length = min(size * scale, MAX_ARROW)
    head = np.asarray(p, dtype=float) - direction * TOOL_CLEAR
    return np.array([head - direction * length, head])


def orientation_arrow(
    p: Vector, normal: Vector, axis: Vector, angle: float, scale: float
) -> NDArray[np.float64]:
    """(tail, head) of the orientation error's axis-angle arrow (axis in frame 0, `scale` m per
    rad): its tail ORIENT_SIDE outward of the tool and ORIENT_HEIGHT above the surface."""
    n = np.asarray(normal, dtype=float)
    tail = np.asarray(p, dtype=float) + outward(p, n) * ORIENT_SIDE - n * ORIENT_HEIGHT
    length = min(abs(angle) * scale, MAX_ARROW)
    return np.array([tail, tail + np.asarray(axis, dtype=float) * length])


def cone_pose(
    p: Vector, normal: Vector, mu: float, height: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[float, float, float]]:
    """(position, wxyz, scale) of the unit cone as the friction cone at the contact p: apex at
    p, half-angle atan(mu) about the normal, `height` long, opening into the surface (+n, away
    from the tool and the wrist)."""
    r = mu * height
    return np.asarray(p, dtype=float), rotation_z_to(-np.asarray(normal)), (r, r, height)


def nice_scale(value: float, current: float | None = None) -> float:
    """Metres of arrow per unit of `value` from 1-2-5 steps: the arrow ORIENT_TARGET long or a
    little longer; `current` is kept while the arrow stays within [ORIENT_MIN, ORIENT_MAX]."""
    value = abs(float(value))
    if not np.isfinite(value) or value <= 0.0:
        return current if current is not None else 1.0
    if current is not None and ORIENT_MIN <= value * current <= ORIENT_MAX:
        return current
    raw = ORIENT_TARGET / value  # [m per unit]; round up to 1, 2 or 5 times a power of ten
    exp = np.floor(np.log10(raw))
    mant = raw / 10.0**exp
    step = next((s for s in (1.0, 2.0, 5.0) if mant <= s * (1 + 1e-9)), 10.0)
    return float(step * 10.0**exp)


def per_cm(scale: float) -> str:
    """What 1 cm of an arrow stands for, at `scale` metres per unit: '1 cm = 1.33'."""
    return f"1 cm = {0.01 / scale:.3g}"


def grown(vertices: NDArray[np.float32], factor: float = GHOST_GROWTH) -> NDArray[np.float32]:
    """A mesh's vertices scaled by `factor` about the centre of its bounding box."""
    v = np.asarray(vertices, dtype=np.float64)
    c = 0.5 * (v.min(axis=0) + v.max(axis=0))
    return np.asarray(c + factor * (v - c), dtype=np.float32)


def split_trail(
    points: Vector, stick: NDArray, count: int
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The trail as two sets of `count` segments (as _segments lays them out): where the
    contact sticks and where it slips; a segment of the other kind (or without a cone)
    collapses onto its first point. (Two single-colour lines: viser 1.1.1 drew per-segment
    uint8 colours of an updated line white in Chromium.)"""
    segs = _segments(points, count)
    st = np.asarray(stick).reshape(-1)
    kind = np.full(count, -1)
    flags = st[1:][-count:] if len(st) >= 2 else st[:0]
    kind[: len(flags)] = flags
    out = []
    for wanted in (1, 0):
        part = segs.copy()
        other = kind != wanted
        part[other, 1] = part[other, 0]
        out.append(part)
    return out[0], out[1]


def add_arm(
    scene: Any,
    root: str,
    frames: dict[str, viser.FrameHandle],
    tools: dict[str, viser.MeshHandle],
    *,
    vertices: Callable[[Any], Any] | None = None,
    color: tuple[int, int, int] | None = None,
    opacity: float | None = None,
) -> None:
    """The arm's meshes under `root` (the robot's /robot, run b's /ghost): a frame per link with
    its mesh (the tools in link6's, hidden), into `frames` and `tools`. `vertices` reshapes a
    mesh's, `color` and `opacity` replace its look."""
    for mesh in link_meshes():
        parent = "link6" if mesh.name in TOOLS else mesh.name
        if parent not in frames:
            frames[parent] = scene.add_frame(f"{root}/{parent}", show_axes=False)
        look: dict[str, Any] = {"color": mesh.color if color is None else color}
        if opacity is not None:
            look["opacity"] = opacity
        handle = scene.add_mesh_simple(
            f"{root}/{parent}/{mesh.name}_mesh",
            mesh.vertices if vertices is None else vertices(mesh.vertices),
            mesh.faces,
            visible=mesh.name not in TOOLS,
            **look,
        )
        if mesh.name in TOOLS:
            tools[mesh.name] = handle


class LabScene:
    """The scene of one client, updated from snapshots by the session's publisher; or, made on
    a viser server (`LabScene(server)`), the scene every client of the server shows (a
    lecture's shared run: app.lab.session.LecturePublisher draws it once for all).

    A lecture's client watching the shared run as the lecture draws it (`shared` True, no
    overlay, no projector sizes, no replay) has no nodes of its own: viser shows it the
    server's. Otherwise (an overlay, projector mode, a replay, a branch) it has its own nodes
    of the same names, which viser shows that client in place of the server's ("real client >
    real broadcast", viser/_scene_api.py), and draws them itself; back to watching, it removes
    them. The camera (the close-up, its following the tool) is always the client's own."""

    # The nodes every drawn scene has (made by _build: `own` tells whether they exist).
    grid: viser.GridHandle
    R_n: viser.FrameHandle
    R_d: viser.FrameHandle
    label: viser.LabelHandle
    force: viser.ArrowsHandle
    force_d: viser.ArrowsHandle
    trail: viser.LineSegmentsHandle

    def __init__(
        self, client: viser.ClientHandle | viser.ViserServer, shared: bool = False
    ) -> None:
        self.client = client
        #: The loop shown is the lecture's, whose scene the server draws for every client.
        self.shared = shared
        #: A lecture's client: its own nodes must hide every node of the server's.
        self.lecture_client = shared
        #: The server's scene's projector factor (`forcelab serve --projector` draws it large).
        self.shared_factor = 1.0
        #: This scene's nodes exist (a sandbox's always; a lecture's client's when needed).
        self.own = False
        self.frames: dict[str, viser.FrameHandle] = {}
        self.tools: dict[str, viser.MeshHandle] = {}
        #: Projector mode's factor (1: normal): labels, arrows and the trail are this much larger.
        self.factor = 1.0
        #: The labels: one block of lines beside the contact (label_anchor, label_text).
        self.rows: dict[str, str] = {"frames": "R_n thick axes, R_d thin"}
        #: The close-up follows the tool (the panel's checkbox): where it was last framed.
        self.follow = False
        self._followed: NDArray[np.float64] | None = None
        self._follow_at = np.zeros(3)  # the point looked at, relative to the tool
        self.last_pose: Pose | None = None
        #: metres of the orientation error's arrow per radian (chosen by nice_scale)
        self.orient_scale: float | None = None
        self.world_version = -1
        self.world: World | None = None
        self.last: Snapshot | None = None
        # Overlays (off until the panel turns them on): made on first use.
        self.contact_overlay = False
        self.orientation_overlay = False
        self.last_orientation: OrientationError | None = None
        self.fill_light: viser.HemisphereLightHandle | None = None  # fast graphics only
        #: Frames drawn into this scene's own nodes (tests: a lecture's viewers draw none).
        self.drawn = 0
        self._no_nodes()
        if not shared:
            self._build()

    def _no_nodes(self) -> None:
        """The handles of a scene without nodes (before _build, after _drop)."""
        self.frames, self.tools = {}, {}
        self.path: viser.LineSegmentsHandle | None = None
        self.surface: viser.MeshHandle | None = None
        self.surface_model: viser.MeshHandle | None = None
        self.world_version = -1
        self.tangential: viser.ArrowsHandle | None = None
        self.cone: viser.MeshHandle | None = None
        self._trail_coloured = False
        self.trail_stick: viser.LineSegmentsHandle | None = None
        self.trail_slip: viser.LineSegmentsHandle | None = None
        self.orient_arrow: viser.ArrowsHandle | None = None
        self.ghost_root: viser.FrameHandle | None = None
        self.ghost_frames: dict[str, viser.FrameHandle] = {}
        self.ghost_tools: dict[str, viser.MeshHandle] = {}
        self.ghost_visible = False
        self.own = False

    def _build(self) -> None:
        """This scene's nodes: the grid, the robot, the tool's frames, the labels, the force
        arrows and the trail (the world's once drawn, the overlays on first use)."""
        scene = self.client.scene
        with self.client.atomic():
            scene.set_up_direction("+z")
            self.grid = scene.add_grid(
                "/grid", width=2.0, height=2.0, cell_size=0.1, section_size=0.5
            )
            add_arm(scene, "/robot", self.frames, self.tools)
            missing = set(LINK_NAMES) - set(self.frames)
            for name in sorted(missing):  # a link without a visual still gets its frame
                self.frames[name] = scene.add_frame(f"/robot/{name}", show_axes=False)

            self.R_n = scene.add_frame("/tool/R_n", axes_length=FRAME_AXES, axes_radius=0.004)
            self.R_d = scene.add_frame(
                "/tool/R_d", axes_length=1.4 * FRAME_AXES, axes_radius=0.0018,
                origin_radius=0.004,
            )  # fmt: skip
            on = self.factor != 1.0
            self.label = scene.add_label(
                "/labels/block",
                label_text(self.rows),
                font_screen_scale=LABEL_FONT * (PROJECTOR_FONT if on else 1.0),
                anchor="bottom-left",
            )
            self.force = add_arrow(
                scene, "/force/measured", COLOR_FORCE, ARROW_SIZES["force"], self.factor
            )
            self.force_d = add_arrow(
                scene, "/force/desired", COLOR_FORCE_DESIRED, ARROW_SIZES["desired"], self.factor
            )
            self.trail = scene.add_line_segments(
                "/trail", np.zeros((TRAIL_SEGMENTS, 2, 3)), COLOR_TRAIL,
                thickness=TRAIL_THICKNESS * self.factor,
            )  # fmt: skip
        self.own = True

    def _drop(self) -> None:
        """Remove this scene's nodes (a lecture's client back to watching the shared run: the
        server's nodes show again)."""
        if not self.own:
            return
        handles: list[viser.SceneNodeHandle | None] = [
            *self.frames.values(), self.R_n, self.R_d, self.label, self.force, self.force_d,
            self.trail, self.grid, self.path, self.surface, self.surface_model,
            self.tangential, self.cone, self.trail_stick, self.trail_slip, self.orient_arrow,
            self.ghost_root,
        ]  # fmt: skip
        with self.client.atomic():
            for h in handles:
                if h is not None and not h._impl.removed:  # children go with their parents
                    h.remove()
        self._no_nodes()

    @property
    def needs_own(self) -> bool:
        """The client must see nodes of its own: not the lecture's shared run as the server
        draws it (a branch or a sandbox), or with an overlay or other sizes (projector mode)."""
        return (
            not self.shared
            or self.contact_overlay
            or self.orientation_overlay
            or self.factor != self.shared_factor
        )

    def set_fast_graphics(self, on: bool) -> None:
        """Fast graphics (no shadows, no environment light: a hemisphere light fills in for the
        latter, a constant per pixel) or viser's full lighting (its default lights casting
        shadows and its built-in environment map, the "city" preset)."""
        scene = self.client.scene
        with self.client.atomic():
            scene.configure_default_lights(enabled=True, cast_shadow=not on)
            scene.configure_environment_map(None if on else "city")
            if self.fill_light is None and on:
                self.fill_light = scene.add_light_hemisphere(
                    "/fast_graphics_fill", sky_color=(255, 255, 255), ground_color=FILL_GROUND,
                    intensity=FILL_INTENSITY,
                )  # fmt: skip
            if self.fill_light is not None:
                self.fill_light.visible = on

    def set_projector(self, on: bool) -> None:
        """Projector mode: arrows and the trail PROJECTOR_FACTOR times thicker, the labels'
        type PROJECTOR_FONT times larger, as the page's (or back)."""
        self.factor = PROJECTOR_FACTOR if on else 1.0
        if not self.own:  # _build makes them at this size
            return
        with self.client.atomic():
            self.label.font_screen_scale = LABEL_FONT * (PROJECTOR_FONT if on else 1.0)
            for key, handle in (
                ("force", self.force),
                ("desired", self.force_d),
                ("friction", self.tangential),
                ("orientation", self.orient_arrow),
            ):
                if handle is not None:
                    resize_arrow(handle, ARROW_SIZES[key], self.factor)
            for line in (self.trail, self.trail_stick, self.trail_slip):
                if line is not None:
                    line.thickness = TRAIL_THICKNESS * self.factor

    # --- the world (sent once per change) -----------------------------------------------------
    def _show_world(self, world: World) -> None:
        scene = self.client.scene
        for handle in (self.path, self.surface, self.surface_model):
            if handle is not None:
                handle.remove()
        self.surface = self._add_surface("/surface/true", world.surface, COLOR_SURFACE, None)
        self.surface_model = None
        if world.model_differs:
            self.surface_model = self._add_surface(
                "/surface/model", world.surface_model, COLOR_MODEL, 0.25
            )
        elif self.lecture_client:  # hides the server's model surface (a lecture on exp5)
            self.surface_model = self._add_surface(
                "/surface/model", world.surface_model, COLOR_MODEL, 0.25
            )
            self.surface_model.visible = False
        self.path = scene.add_line_segments(
            "/path", _segments(world.path, len(world.path) - 1), COLOR_PATH, thickness=0.002
        )
        for name, handle in self.tools.items():
            handle.visible = name == world.tool
        self.world_version = world.version
        self.world = world

    def _add_surface(
        self, name: str, surface: Surface, color: tuple[int, int, int], opacity: float | None
    ) -> viser.MeshHandle:
        mesh = surface.mesh()
        return self.client.scene.add_mesh_simple(
            name,
            np.asarray(mesh.vertices, dtype=np.float32),
            np.asarray(mesh.faces, dtype=np.uint32),
            color=color,
            opacity=opacity,
            side="double",
            flat_shading=False,
        )

    # --- every frame --------------------------------------------------------------------------
    def show(self, snap: Snapshot) -> None:
        """Move everything to the snapshot's state (call from the publisher thread). A lecture's
        client watching the shared run as the server draws it only moves its camera."""
        w = snap.window
        pose = Pose(
            link_poses=snap.link_poses,
            p=snap.p,
            R_n=snap.R_n,
            R_d=snap.R_d,
            normal=snap.normal,
            lam=snap.lam,
            lam_d=snap.lam_d,
            f_f=snap.f_f,
            mu=snap.mu,
            trail=w.trail,
            stick=w.stick,
            eta_used=snap.eta_used,
        )
        if self.needs_own:
            self.draw(snap.world, pose)
        else:
            if self.own:
                self._drop()  # the server's nodes show again
            self.last_pose = pose
            self.last_orientation = None
            if self.follow:
                self._follow(pose.p)
        self.last = snap

    def show_frame(self, world: World, frame: Frame) -> None:
        """A replay frame: run a's arm at the replay time, run b's as a ghost (replay thread)."""
        self.draw(
            world,
            frame.pose,
            ghost=frame.ghost_poses,
            ghost_tool=frame.ghost_tool,
        )

    def draw(
        self,
        world: World,
        pose: Pose,
        ghost: dict[str, Vector] | None = None,
        ghost_tool: str | None = None,
    ) -> None:
        with self.client.atomic():
            if not self.own:
                self._build()
            self.drawn += 1
            if world.version != self.world_version:
                self._show_world(world)
            for name, m in pose.link_poses.items():
                frame = self.frames.get(name)
                if frame is not None:
                    set_pose(frame, m)
            set_frame(self.R_n, pose.p, pose.R_n)
            set_frame(self.R_d, pose.p, pose.R_d)
            scale = world.force_scale
            arrow = arrow_length(pose.lam, scale)
            side = outward(pose.p, pose.normal)  # once a frame: the arrows and the labels
            measured, desired = force_arrows(pose.p, pose.normal, pose.lam, pose.lam_d, scale, side)
            set_array(self.force, "points", one_arrow(measured))
            set_array(self.force_d, "points", one_arrow(desired))
            self.rows["scale"] = f"forces: {per_cm(scale)} N"
            self.rows["force"] = f"λ {pose.lam:.1f} N, λ_d {pose.lam_d:.1f} N"
            set_array(self.trail, "points", _segments(pose.trail, TRAIL_SEGMENTS))
            self._show_contact(pose, arrow, scale)
            self._show_orientation(pose)
            set_position(self.label, label_anchor(pose.p, pose.normal, side).tolist())
            set_text(self.label, "text", label_text(self.rows))
            self.show_ghost(ghost, ghost_tool)
            self.last_pose = pose
            if self.follow:
                self._follow(pose.p)

    # --- overlays -----------------------------------------------------------------------------
    def set_overlays(self, contact: bool | None = None, orientation: bool | None = None) -> None:
        """Which overlays to draw from the next frame on (the panel's checkboxes)."""
        if contact is not None:
            self.contact_overlay = contact
        if orientation is not None:
            self.orientation_overlay = orientation

    def _show_contact(self, pose: Pose, arrow: float, scale: float) -> None:
        """Tangential (friction) arrow, friction cone, stick/slip trail; hidden when off.

        The cone's apex is at the contact and it opens into the surface (+n), away from the
        tool: the cone of the force the tool presses with (λn + f_f lies in it while the contact
        sticks). Drawn on the tool's side it filled the wrist. The surface turns translucent
        while the cone shows, so that it is seen through it."""
        if not self.contact_overlay:
            hide(self.tangential, self.cone)
            self.rows.pop("friction", None)
            self._show_stick_slip(None, None)
            self._surface_translucent(False)
            return
        scene = self.client.scene
        if self.tangential is None:
            self.tangential = add_arrow(
                scene, "/force/tangential", COLOR_FRICTION, ARROW_SIZES["friction"], self.factor
            )
            self.cone = scene.add_mesh_simple(
                "/force/cone", *unit_cone(), color=COLOR_CONE, opacity=0.35, side="double"
            )
        assert self.tangential is not None and self.cone is not None
        f_t = np.asarray(pose.f_f, dtype=float)
        if not np.all(np.isfinite(f_t)):
            f_t = np.zeros(3)
        set_array(self.tangential, "points", one_arrow(friction_arrow(pose.p, f_t, scale)))
        if not self.tangential.visible:
            self.tangential.visible = True
        self.rows["friction"] = f"|f_t| {np.linalg.norm(f_t):.2f} N"
        if pose.mu is not None and np.isfinite(pose.lam) and arrow > 0.0:
            # half-angle atan(mu) around the normal, height = |lambda n|
            position, q, size = cone_pose(pose.p, pose.normal, pose.mu, arrow)
            set_position(self.cone, position.tolist())
            set_wxyz(self.cone, q.tolist())
            self.cone.scale = size
            self.cone.visible = True
            self._surface_translucent(True)
        else:
            if self.cone.visible:
                self.cone.visible = False
            self._surface_translucent(False)
        self._show_stick_slip(pose.trail, pose.stick)

    def _surface_translucent(self, on: bool) -> None:
        if self.surface is not None:
            wanted = SURFACE_SEE_THROUGH if on else None
            if self.surface.opacity != wanted:
                self.surface.opacity = wanted

    def _show_stick_slip(self, trail: Vector | None, stick: NDArray | None) -> None:
        """The trail in two colours, stick and slip, instead of one (None: the plain trail)."""
        if trail is None or stick is None or len(trail) < 2:
            if self._trail_coloured:
                for h in (self.trail_stick, self.trail_slip):
                    if h is not None:
                        h.visible = False
                self.trail.visible = True
                self._trail_coloured = False
            return
        stick_segs, slip_segs = split_trail(trail, stick, TRAIL_SEGMENTS)
        if self.trail_stick is None or self.trail_slip is None:
            scene = self.client.scene
            self.trail_stick = scene.add_line_segments(
                "/trail_stick", stick_segs, COLOR_STICK, thickness=TRAIL_THICKNESS * self.factor
            )
            self.trail_slip = scene.add_line_segments(
                "/trail_slip", slip_segs, COLOR_SLIP, thickness=TRAIL_THICKNESS * self.factor
            )
        else:
            set_array(self.trail_stick, "points", stick_segs)
            set_array(self.trail_slip, "points", slip_segs)
        if not self._trail_coloured:
            self.trail_stick.visible = True
            self.trail_slip.visible = True
            self.trail.visible = False
            self._trail_coloured = True

    def _show_orientation(self, pose: Pose) -> None:
        """The orientation error as an axis-angle arrow beside the tool (dR = R_d^T R_n), its
        length the angle times a scale of 1-2-5 steps (nice_scale) that its label states."""
        if not self.orientation_overlay:
            hide(self.orient_arrow)
            self.rows.pop("orientation", None)
            self.rows.pop("orientation_scale", None)
            return
        if self.orient_arrow is None:
            self.orient_arrow = add_arrow(
                self.client.scene,
                "/tool/orientation_error",
                COLOR_ORIENT,
                ARROW_SIZES["orientation"],
                self.factor,
            )
        assert self.orient_arrow is not None
        err = orientation_error(pose.R_d.T @ pose.R_n, pose.eta_used)
        self.last_orientation = err
        vec = pose.R_d @ err.axis  # the axis in frame 0
        self.orient_scale = nice_scale(err.angle, self.orient_scale)
        set_array(
            self.orient_arrow,
            "points",
            one_arrow(orientation_arrow(pose.p, pose.normal, vec, err.angle, self.orient_scale)),
        )
        if not self.orient_arrow.visible:
            self.orient_arrow.visible = True
        per = per_cm(self.orient_scale * 1e-3)  # per mrad
        self.rows["orientation"] = f"θ {err.angle * 1e3:.2f} mrad"
        self.rows["orientation_scale"] = f"{per} mrad"  # its own line: short lines fit a projector

    def show_ghost(self, poses: dict[str, Vector] | None, tool: str | None) -> None:
        """Run b's arm, translucent, in another colour (created on first use)."""
        if poses is None:
            if self.ghost_visible and self.ghost_root is not None:
                self.ghost_root.visible = False
                self.ghost_visible = False
            return
        scene = self.client.scene
        if self.ghost_root is None:
            self.ghost_root = scene.add_frame("/ghost", show_axes=False)
            add_arm(  # a shell about the arm (grown): no coincident surfaces
                scene, "/ghost", self.ghost_frames, self.ghost_tools,
                vertices=grown, color=COLOR_GHOST, opacity=GHOST_OPACITY,
            )  # fmt: skip
        for name, m in poses.items():
            frame = self.ghost_frames.get(name)
            if frame is not None:
                set_pose(frame, m)
        for name, handle in self.ghost_tools.items():
            if handle.visible != (name == tool):
                handle.visible = name == tool
        if not self.ghost_visible:
            assert self.ghost_root is not None
            self.ghost_root.visible = True
            self.ghost_visible = True

    # --- camera presets -----------------------------------------------------------------------
    def camera_overview(self) -> None:
        position, look_at = OVERVIEW
        self._followed = None  # the overview stays where it is (until the next close-up)
        cam = self.client.camera
        cam.up_direction = (0.0, 0.0, 1.0)
        cam.position = position  # viser moves look_at with the position: set look_at after
        cam.look_at = look_at

    def camera_close_up(self) -> None:
        """The camera CLOSE_UP_DISTANCE from the contact, looking at it (the pose last drawn,
        live or replayed)."""
        pose = self.last_pose
        if pose is None:
            return
        eye, at, up = close_up(
            np.asarray(pose.p, dtype=float), np.asarray(pose.normal, dtype=float)
        )
        cam = self.client.camera
        cam.up_direction = tuple(up)
        cam.position = tuple(eye)
        cam.look_at = tuple(at)
        self._followed = np.array(pose.p, dtype=float)
        self._follow_at = at - np.asarray(pose.p, dtype=float)

    def set_follow(self, on: bool) -> None:
        """The close-up follows the tool from the next frame on (or stays where it is)."""
        self.follow = on
        self._followed = None

    def frame_contact(self) -> None:
        """Play's framing: the close-up, unless the camera follows the tool there already."""
        if self.follow:
            self.camera_close_up()

    def _follow(self, p: Vector) -> None:
        """Move the camera with the tool, once it has moved FOLLOW_STEP: the point looked at
        stays where the close-up put it relative to the tool, and the camera keeps its offset
        from that point as the client last reported it (a turn or a zoom of the user's is
        kept). Adding the tool's displacement to the camera's position instead let the frame
        drift off the tool: the client's reports lag the positions sent."""
        if self._followed is None:
            return
        p = np.asarray(p, dtype=float)
        if float(np.linalg.norm(p - self._followed)) < FOLLOW_STEP:
            return
        cam = self.client.camera
        rel = np.asarray(cam.position, dtype=float) - np.asarray(cam.look_at, dtype=float)
        at = p + self._follow_at
        # a translation: the camera's orientation stays (app.ui.send.translate_camera)
        if translate_camera(cam, at + rel, at):
            self._followed = p


def close_up(
    p: Vector, normal: Vector
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(eye, look_at, up) of the close-up of a contact at p. Its up is the free side of the
    surface (-n), so the tool stands upright on a level surface; the camera looks across the
    arm (along the tangent perpendicular to `outward`), from CLOSE_UP_ELEVATION above the
    surface, from the side that puts the outward side, where the arrows and the labels are,
    on the screen's right (the labels read rightwards, away from the tool); it looks at a point
    CLOSE_UP_SHIFT outward of the contact, so that the tool, the arrows and the labels are all
    in the frame."""
    p = np.asarray(p, dtype=float)
    free = -np.asarray(normal, dtype=float) / max(float(np.linalg.norm(normal)), 1e-12)
    side = outward(p, normal)
    across = np.cross(free, side)  # the screen's right = view x up = across x free = side
    e = np.sin(CLOSE_UP_ELEVATION) * free - np.cos(CLOSE_UP_ELEVATION) * across
    at = p + side * CLOSE_UP_SHIFT + free * 0.05
    return at + CLOSE_UP_DISTANCE * e, at, free
