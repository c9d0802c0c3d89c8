"""The 3D scene of one client: the A465, its tool, the surface, paths, frames and forces.

Meshes are sent once (the robot's links when the client connects, a surface when it changes);
every frame only moves handles (`.position`, `.wxyz`, arrow and line points) inside
`client.atomic()`, as viser's performance notes ask. The links are the STL meshes of the URDF
(assets/a465), each under a frame placed at its DH frame from sim.robot.A465.link_poses (the
URDF's visual origins are the link frames). Colours come from the URDF's materials.

Drawn: the robot and the preset's tool (tool_ball or tool_finger), the true surface, the
controller's surface model when it differs (exp5: the flat plate, faint), the desired path
(task position over the run), the tool's trail (the plot window, bounded), the frames R_d and
R_n at the tool, and the contact force as arrows (measured, desired) pressing on the surface.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import trimesh
import viser
import viser.transforms as vtf
from numpy.typing import NDArray

from app.live import World
from app.snapshot import MAX_POINTS, Snapshot
from sim.robot import LINK_NAMES, URDF_PATH
from sim.surfaces import Surface

Vector = NDArray[np.float64]

TOOLS = ("tool_ball", "tool_finger")
#: Trail segments drawn (fixed, so the line keeps one shape; unused ones collapse to a point).
TRAIL_SEGMENTS = MAX_POINTS + 1
FRAME_AXES = 0.07  # [m] length of the axes of R_n (R_d: 1.4 times longer and thinner)
DESIRED_OFFSET = 0.012  # [m] the desired-force arrow sits beside the measured one
MAX_ARROW = 0.45  # [m] longest force arrow drawn (3x the length at the largest desired force)

COLOR_SURFACE = (205, 170, 120)
COLOR_MODEL = (120, 160, 230)
COLOR_PATH = (40, 160, 90)
COLOR_TRAIL = (220, 60, 40)
COLOR_FORCE = (215, 40, 40)
COLOR_FORCE_DESIRED = (40, 150, 70)

#: Camera presets: (position, look_at) in frame 0 [m]; z is up.
OVERVIEW = ((-0.2, -1.1, 1.0), (0.45, 0.0, 0.42))
CLOSE_UP_DISTANCE = 0.45  # [m] from the contact point, on the free side of the surface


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
    return np.asarray(vtf.SO3.from_matrix(np.asarray(R)).wxyz)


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


class LabScene:
    """The scene of one client, updated from snapshots by the session's publisher."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.client = client
        scene = client.scene
        scene.set_up_direction("+z")
        scene.add_grid("/grid", width=2.0, height=2.0, cell_size=0.1, section_size=0.5)
        self.frames: dict[str, viser.FrameHandle] = {}
        self.tools: dict[str, viser.MeshHandle] = {}
        for mesh in link_meshes():
            parent = "link6" if mesh.name in TOOLS else mesh.name
            if parent not in self.frames:
                self.frames[parent] = scene.add_frame(f"/robot/{parent}", show_axes=False)
            handle = scene.add_mesh_simple(
                f"/robot/{parent}/{mesh.name}_mesh",
                mesh.vertices,
                mesh.faces,
                color=mesh.color,
                visible=mesh.name not in TOOLS,
            )
            if mesh.name in TOOLS:
                self.tools[mesh.name] = handle
        missing = set(LINK_NAMES) - set(self.frames)
        for name in sorted(missing):  # a link without a visual still gets its frame
            self.frames[name] = scene.add_frame(f"/robot/{name}", show_axes=False)

        self.R_n = scene.add_frame("/tool/R_n", axes_length=FRAME_AXES, axes_radius=0.004)
        self.R_d = scene.add_frame(
            "/tool/R_d", axes_length=1.4 * FRAME_AXES, axes_radius=0.0018, origin_radius=0.004
        )
        self.R_n_label = scene.add_label("/tool/R_n/label", "R_n", position=(0.0, 0.0, FRAME_AXES))
        self.force = scene.add_arrows(
            "/force/measured",
            np.zeros((1, 2, 3)),
            COLOR_FORCE,
            shaft_radius=0.005,
            head_radius=0.012,
            head_length=0.025,
        )
        self.force_d = scene.add_arrows(
            "/force/desired",
            np.zeros((1, 2, 3)),
            COLOR_FORCE_DESIRED,
            shaft_radius=0.003,
            head_radius=0.008,
            head_length=0.018,
        )
        self.force_label = scene.add_label(
            "/force/label", "", font_screen_scale=0.9, anchor="bottom-left"
        )
        self.trail = scene.add_line_segments(
            "/trail", np.zeros((TRAIL_SEGMENTS, 2, 3)), COLOR_TRAIL, thickness=0.0045
        )
        self.path: viser.LineSegmentsHandle | None = None
        self.surface: viser.MeshHandle | None = None
        self.surface_model: viser.MeshHandle | None = None
        self.world_version = -1
        self.world: World | None = None
        self.last: Snapshot | None = None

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
        """Move everything to the snapshot's state (call from the publisher thread)."""
        with self.client.atomic():
            if snap.world.version != self.world_version:
                self._show_world(snap.world)
            for name, pose in snap.link_poses.items():
                frame = self.frames.get(name)
                if frame is not None:
                    frame.position = pose[:3, 3]
                    frame.wxyz = wxyz(pose[:3, :3])
            q_n = wxyz(snap.R_n)
            self.R_n.position = snap.p
            self.R_n.wxyz = q_n
            self.R_d.position = snap.p
            self.R_d.wxyz = wxyz(snap.R_d)
            n = snap.normal
            side = snap.R_d[:, 0] * DESIRED_OFFSET
            arrow = self._arrow_length(snap.lam, snap.world.force_scale)
            arrow_d = self._arrow_length(snap.lam_d, snap.world.force_scale)
            # The tool presses along +n with lambda > 0: the arrow ends at the contact point.
            self.force.points = np.array([[snap.p - n * arrow, snap.p]])
            self.force_d.points = np.array([[snap.p + side - n * arrow_d, snap.p + side]])
            self.force_label.position = snap.p - n * max(arrow, arrow_d, 0.0)
            self.force_label.text = f"λ = {snap.lam:.1f} N (λ_d = {snap.lam_d:.1f} N)"
            self.trail.points = _segments(snap.window.trail, TRAIL_SEGMENTS)
        self.last = snap

    @staticmethod
    def _arrow_length(lam: float, scale: float) -> float:
        if not np.isfinite(lam):
            return 0.0
        return float(np.clip(lam * scale, -MAX_ARROW, MAX_ARROW))

    # --- camera presets -----------------------------------------------------------------------
    def camera_overview(self) -> None:
        position, look_at = OVERVIEW
        cam = self.client.camera
        cam.up_direction = (0.0, 0.0, 1.0)
        cam.position = position  # viser moves look_at with the position: set look_at after
        cam.look_at = look_at

    def camera_close_up(self) -> None:
        snap = self.last
        if snap is None:
            return
        outward = -snap.normal  # the free side of the surface
        sideways = np.cross(outward, (0.0, 0.0, 1.0))
        if np.linalg.norm(sideways) < 1e-6:
            sideways = np.array([0.0, -1.0, 0.0])
        sideways = sideways / np.linalg.norm(sideways)
        if sideways[1] > 0.0:  # from the side of the overview camera (-y), clear of the arm
            sideways = -sideways
        direction = 0.55 * outward + 0.8 * sideways + 0.2 * np.array([0.0, 0.0, 1.0])
        eye = snap.p + CLOSE_UP_DISTANCE * direction / np.linalg.norm(direction)
        cam = self.client.camera
        cam.up_direction = (0.0, 0.0, 1.0)
        cam.position = tuple(eye)
        cam.look_at = tuple(snap.p)
