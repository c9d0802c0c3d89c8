"""The 3D scene of one client: the A465, its tool, the surface, paths, frames and forces.

Meshes are sent once (the robot's links when the client connects, a surface when it changes);
every frame only moves handles (`.position`, `.wxyz`, arrow and line points) inside
`client.atomic()`, as viser's performance notes ask. The links are the STL meshes of the URDF
(assets/a465), each under a frame placed at its DH frame from sim.model.robot.A465.link_poses (the
URDF's visual origins are the link frames). Colours come from the URDF's materials.

Drawn: the robot and the preset's tool (tool_ball or tool_finger), the true surface, the
controller's surface model when it differs (exp5: the flat plate, faint), the desired path
(task position over the run), the tool's trail (the plot window, bounded), the frames R_d and
R_n at the tool, and the contact force as arrows (measured, desired) pressing on the surface.

On demand (the panel's Overlays, made on first use): the tangential part of the contact force
(the friction force f_f), the friction cone (half-angle atan mu around the normal, apex at the
contact) and the trail split into stick and slip for Coulomb-like models; the orientation error
of dR = R_d^T R_n as an axis-angle arrow. In a replay, run b's arm as a translucent ghost.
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

from app.lab.live import World
from app.lab.snapshot import MAX_POINTS, Snapshot
from app.runs.replay import Frame, OrientationError, Pose, orientation_error
from sim.model.robot import LINK_NAMES, URDF_PATH
from sim.model.surfaces import Surface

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
COLOR_FRICTION = (240, 150, 20)
COLOR_CONE = (250, 200, 60)
COLOR_STICK = (40, 110, 220)  # trail where the contact sticks (|f_t| < mu lambda)
COLOR_SLIP = (230, 40, 160)  # ... and where it slips (on the cone)
COLOR_ORIENT = (130, 60, 200)
COLOR_GHOST = (70, 130, 255)
GHOST_OPACITY = 0.3
ORIENT_ARROW_PER_RAD = 100.0  # [m/rad]: 1 mrad of orientation error draws 10 cm
CONE_SIDES = 32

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


def add_arrow(
    scene: viser.SceneApi,
    name: str,
    color: tuple[int, int, int],
    shaft_radius: float,
    head_radius: float,
    head_length: float,
) -> viser.ArrowsHandle:
    """One arrow of the scene (sizes in m); its points are set each frame."""
    return scene.add_arrows(
        name,
        np.zeros((1, 2, 3)),
        color,
        shaft_radius=shaft_radius,
        head_radius=head_radius,
        head_length=head_length,
    )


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
        self.force = add_arrow(scene, "/force/measured", COLOR_FORCE, 0.005, 0.012, 0.025)
        self.force_d = add_arrow(scene, "/force/desired", COLOR_FORCE_DESIRED, 0.003, 0.008, 0.018)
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
        # Overlays (off until the panel turns them on) and the ghost arm: made on first use.
        self.contact_overlay = False
        self.orientation_overlay = False
        self.tangential: viser.ArrowsHandle | None = None
        self.contact_label: viser.LabelHandle | None = None
        self.cone: viser.MeshHandle | None = None
        self._trail_coloured = False
        self.trail_stick: viser.LineSegmentsHandle | None = None
        self.trail_slip: viser.LineSegmentsHandle | None = None
        self.orient_arrow: viser.ArrowsHandle | None = None
        self.orient_label: viser.LabelHandle | None = None
        self.last_orientation: OrientationError | None = None
        self.ghost_root: viser.FrameHandle | None = None
        self.ghost_frames: dict[str, viser.FrameHandle] = {}
        self.ghost_tools: dict[str, viser.MeshHandle] = {}
        self.ghost_visible = False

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
        w = snap.window
        self.draw(
            snap.world,
            Pose(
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
            ),
        )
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
            if world.version != self.world_version:
                self._show_world(world)
            for name, m in pose.link_poses.items():
                frame = self.frames.get(name)
                if frame is not None:
                    frame.position = m[:3, 3]
                    frame.wxyz = wxyz(m[:3, :3])
            self.R_n.position = pose.p
            self.R_n.wxyz = wxyz(pose.R_n)
            self.R_d.position = pose.p
            self.R_d.wxyz = wxyz(pose.R_d)
            n = pose.normal
            side = pose.R_d[:, 0] * DESIRED_OFFSET
            scale = world.force_scale
            arrow = self._arrow_length(pose.lam, scale)
            arrow_d = self._arrow_length(pose.lam_d, scale)
            # The tool presses along +n with lambda > 0: the arrow ends at the contact point.
            self.force.points = np.array([[pose.p - n * arrow, pose.p]])
            self.force_d.points = np.array([[pose.p + side - n * arrow_d, pose.p + side]])
            self.force_label.position = pose.p - n * max(arrow, arrow_d, 0.0)
            self.force_label.text = f"λ = {pose.lam:.1f} N (λ_d = {pose.lam_d:.1f} N)"
            self.trail.points = _segments(pose.trail, TRAIL_SEGMENTS)
            self._show_contact(pose, arrow, scale)
            self._show_orientation(pose)
            self.show_ghost(ghost, ghost_tool)

    # --- overlays -----------------------------------------------------------------------------
    def set_overlays(self, contact: bool | None = None, orientation: bool | None = None) -> None:
        """Which overlays to draw from the next frame on (the panel's checkboxes)."""
        if contact is not None:
            self.contact_overlay = contact
        if orientation is not None:
            self.orientation_overlay = orientation

    def _show_contact(self, pose: Pose, arrow: float, scale: float) -> None:
        """Tangential (friction) arrow, friction cone, stick/slip trail; hidden when off."""
        if not self.contact_overlay:
            hide(self.tangential, self.cone, self.contact_label)
            self._show_stick_slip(None, None)
            return
        scene = self.client.scene
        if self.tangential is None:
            self.tangential = add_arrow(
                scene, "/force/tangential", COLOR_FRICTION, 0.004, 0.010, 0.02
            )
            self.contact_label = scene.add_label(
                "/force/tangential_label", "", font_screen_scale=0.8, anchor="top-left"
            )
            self.cone = scene.add_mesh_simple(
                "/force/cone", *unit_cone(), color=COLOR_CONE, opacity=0.25, side="double"
            )
        assert self.tangential is not None and self.cone is not None
        assert self.contact_label is not None
        f_t = np.asarray(pose.f_f, dtype=float)
        if not np.all(np.isfinite(f_t)):
            f_t = np.zeros(3)
        length = float(np.linalg.norm(f_t)) * scale
        direction = f_t / max(float(np.linalg.norm(f_t)), 1e-12)
        length = min(length, MAX_ARROW)
        # Like the normal arrow, it ends at the contact: normal + tangential = the contact force.
        self.tangential.points = np.array([[pose.p - direction * length, pose.p]])
        self.tangential.visible = True
        self.contact_label.position = pose.p - direction * length
        self.contact_label.text = f"|f_t| = {np.linalg.norm(f_t):.2f} N"
        self.contact_label.visible = True
        if pose.mu is not None and np.isfinite(pose.lam) and arrow > 0.0:
            r = pose.mu * arrow  # half-angle atan(mu) around the normal, height = |lambda n|
            self.cone.position = pose.p
            self.cone.wxyz = rotation_z_to(pose.normal)
            self.cone.scale = (r, r, arrow)
            self.cone.visible = True
        elif self.cone.visible:
            self.cone.visible = False
        self._show_stick_slip(pose.trail, pose.stick)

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
                "/trail_stick", stick_segs, COLOR_STICK, thickness=0.0045
            )
            self.trail_slip = scene.add_line_segments(
                "/trail_slip", slip_segs, COLOR_SLIP, thickness=0.0045
            )
        else:
            self.trail_stick.points = stick_segs
            self.trail_slip.points = slip_segs
        if not self._trail_coloured:
            self.trail_stick.visible = True
            self.trail_slip.visible = True
            self.trail.visible = False
            self._trail_coloured = True

    def _show_orientation(self, pose: Pose) -> None:
        """The orientation error as an axis-angle arrow at the tool (from dR = R_d^T R_n)."""
        if not self.orientation_overlay:
            hide(self.orient_arrow, self.orient_label)
            return
        if self.orient_arrow is None:
            self.orient_arrow = add_arrow(
                self.client.scene, "/tool/orientation_error", COLOR_ORIENT, 0.003, 0.008, 0.016
            )
            self.orient_label = self.client.scene.add_label(
                "/tool/orientation_label", "", font_screen_scale=0.8, anchor="bottom-left"
            )
        assert self.orient_arrow is not None and self.orient_label is not None
        err = orientation_error(pose.R_d.T @ pose.R_n)
        self.last_orientation = err
        vec = pose.R_d @ err.axis  # the axis in frame 0
        length = min(err.angle * ORIENT_ARROW_PER_RAD, MAX_ARROW)
        tip = pose.p + vec * length
        self.orient_arrow.points = np.array([[pose.p, tip]])
        self.orient_arrow.visible = True
        self.orient_label.position = tip
        self.orient_label.text = f"θ = {err.angle * 1e3:.2f} mrad"
        self.orient_label.visible = True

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
            for mesh in link_meshes():
                parent = "link6" if mesh.name in TOOLS else mesh.name
                if parent not in self.ghost_frames:
                    self.ghost_frames[parent] = scene.add_frame(f"/ghost/{parent}", show_axes=False)
                handle = scene.add_mesh_simple(
                    f"/ghost/{parent}/{mesh.name}_mesh",
                    mesh.vertices,
                    mesh.faces,
                    color=COLOR_GHOST,
                    opacity=GHOST_OPACITY,
                    visible=mesh.name not in TOOLS,
                )
                if mesh.name in TOOLS:
                    self.ghost_tools[mesh.name] = handle
        for name, m in poses.items():
            frame = self.ghost_frames.get(name)
            if frame is not None:
                frame.position = m[:3, 3]
                frame.wxyz = wxyz(m[:3, :3])
        for name, handle in self.ghost_tools.items():
            if handle.visible != (name == tool):
                handle.visible = name == tool
        if not self.ghost_visible:
            assert self.ghost_root is not None
            self.ghost_root.visible = True
            self.ghost_visible = True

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
