"""Render the CRS A465 visual meshes posed by the DH chain to a PNG (two viewpoints).

Usage::

    python assets/a465/preview.py out.png [q1 .. q6] [--tool ball|finger|none] [--frames]
        [--centre X Y Z] [--half H]

Joint angles are in radians (missing ones are 0).  The DH chain (Appendix B of the paper,
``A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``) is computed here in numpy, independently of any
URDF, so the picture checks the meshes against the frames they are meant for.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from build_meshes import build_link_meshes, build_tool_meshes  # noqa: E402

# (d, a, alpha) per joint, metres / radians
DH = [
    (0.330, 0.0, np.pi / 2),
    (0.0, 0.305, 0.0),
    (0.0, 0.0, np.pi / 2),
    (0.330, 0.0, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.148, 0.0, 0.0),
]
LINKS = ["base_link", "link1", "link2", "link3", "link4", "link5", "link6"]
VIEWS = [(22.0, -55.0), (4.0, -90.0)]  # (elevation, azimuth) in degrees


def dh_matrix(q: float, d: float, a: float, alpha: float) -> np.ndarray:
    """A = Rz(q) Tz(d) Tx(a) Rx(alpha)."""
    cq, sq, ca, sa = np.cos(q), np.sin(q), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [cq, -sq * ca, sq * sa, a * cq],
            [sq, cq * ca, -cq * sa, a * sq],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def frame_poses(q: np.ndarray) -> list[np.ndarray]:
    """World poses of frames 0..6 for joint vector ``q``."""
    poses = [np.eye(4)]
    for qi, (d, a, alpha) in zip(q, DH, strict=True):
        poses.append(poses[-1] @ dh_matrix(qi, d, a, alpha))
    return poses


def posed_meshes(q: np.ndarray, tool: str) -> list[trimesh.Trimesh]:
    """All link meshes (and the chosen tool) transformed to the base frame."""
    poses = frame_poses(q)
    meshes = build_link_meshes()
    out = [
        meshes[name].copy().apply_transform(pose) for name, pose in zip(LINKS, poses, strict=True)
    ]
    if tool != "none":
        out.append(build_tool_meshes()[f"tool_{tool}"].copy().apply_transform(poses[6]))
    return [split_large_faces(m) for m in out]


def split_large_faces(mesh: trimesh.Trimesh, max_edge: float = 0.012) -> trimesh.Trimesh:
    """Subdivide long triangles so matplotlib's per-face depth sort behaves (preview only)."""
    verts, faces, index = trimesh.remesh.subdivide_to_size(
        mesh.vertices, mesh.faces, max_edge=max_edge, return_index=True
    )
    out = trimesh.Trimesh(verts, faces, process=False)
    out.visual.face_colors = mesh.visual.face_colors[index]
    return out


def shaded_colors(mesh: trimesh.Trimesh, light: np.ndarray) -> np.ndarray:
    """Per-face RGBA with simple two-sided Lambert shading plus ambient."""
    base = mesh.visual.face_colors[:, :3] / 255.0
    lambert = np.clip(mesh.face_normals @ light, 0.0, 1.0)
    shade = 0.38 + 0.62 * lambert
    rgb = np.clip(base * shade[:, None], 0.0, 1.0)
    return np.column_stack([rgb, np.ones(len(rgb))])


def camera_light(elev: float, azim: float) -> np.ndarray:
    """Light direction near the camera, raised and swung slightly to the left."""
    e, a = np.radians(elev + 25.0), np.radians(azim - 30.0)
    v = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    return v / np.linalg.norm(v)


def draw_frames(ax: plt.Axes, poses: list[np.ndarray], length: float = 0.06) -> None:
    """Draw x (red), y (green), z (blue) axes of every DH frame."""
    segs, cols = [], []
    for pose in poses:
        o = pose[:3, 3]
        for k, col in enumerate(("r", "g", "b")):
            segs.append([o, o + length * pose[:3, k]])
            cols.append(col)
    ax.add_collection3d(Line3DCollection(segs, colors=cols, linewidths=1.5))


def draw_view(
    ax: plt.Axes,
    meshes: list[trimesh.Trimesh],
    poses: list[np.ndarray],
    view: tuple[float, float],
    frames: bool,
    box: tuple[np.ndarray, float],
) -> None:
    """One viewpoint: all faces in a single depth-sorted collection, floor, tool point."""
    elev, azim = view
    light = camera_light(elev, azim)
    tris = np.vstack([m.triangles for m in meshes])
    cols = np.vstack([shaded_colors(m, light) for m in meshes])
    ax.add_collection3d(Poly3DCollection(tris, facecolors=cols, edgecolors=cols, linewidths=0.2))
    floor = [[(-0.3, -0.4, 0), (0.8, -0.4, 0), (0.8, 0.4, 0), (-0.3, 0.4, 0)]]
    ax.add_collection3d(Poly3DCollection(floor, facecolors=(0.6, 0.6, 0.6, 0.25)))
    tip = poses[6][:3, 3]
    ax.scatter(*tip, color="red", s=12, depthshade=False, zorder=10)
    if frames:
        draw_frames(ax, poses)
    centre, half = box
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x0")
    ax.set_ylabel("y0")
    ax.set_zlabel("z0")
    ax.set_title(f"elev {elev:.0f}, azim {azim:.0f}", fontsize=9)


def render(
    out: Path,
    q: np.ndarray,
    tool: str = "ball",
    frames: bool = False,
    box: tuple[np.ndarray, float] = (np.array([0.22, 0.0, 0.33]), 0.40),
) -> None:
    """Render both viewpoints of the arm at ``q`` into ``out``; ``box`` = (centre, half-size)."""
    meshes = posed_meshes(q, tool)
    poses = frame_poses(q)
    fig = plt.figure(figsize=(14, 7.5))
    for k, view in enumerate(VIEWS):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        draw_view(ax, meshes, poses, view, frames, box)
    qs = ", ".join(f"{v:.2f}" for v in q)
    fig.suptitle(f"CRS A465 visual meshes, q = ({qs}), tool: {tool}")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="output PNG path")
    parser.add_argument("q", type=float, nargs="*", help="joint angles q1..q6 [rad]")
    parser.add_argument("--tool", choices=("ball", "finger", "none"), default="ball")
    parser.add_argument("--frames", action="store_true", help="draw the DH frames")
    parser.add_argument(
        "--centre",
        type=float,
        nargs=3,
        default=(0.22, 0.0, 0.33),
        metavar=("X", "Y", "Z"),
        help="centre of the plotted cube [m]",
    )
    parser.add_argument("--half", type=float, default=0.40, help="half-size of the cube [m]")
    args = parser.parse_args(argv)
    if len(args.q) > 6:
        parser.error("at most six joint angles")
    q = np.zeros(6)
    q[: len(args.q)] = args.q
    render(args.out, q, args.tool, args.frames, (np.asarray(args.centre), args.half))


if __name__ == "__main__":
    main()
