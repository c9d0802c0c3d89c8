"""Visual meshes of the CRS A465 six-axis arm, built from trimesh primitives.

Every mesh is expressed in the standard Denavit-Hartenberg frame of its link (Appendix B of
the paper), in metres.  Joint i turns about z_{i-1}, and the transform from frame i-1 to frame
i is ``A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` with

    ====  =======  =======  ========
    link  d [m]    a [m]    alpha
    ====  =======  =======  ========
    1     0.330    0        +90 deg
    2     0        0.305    0
    3     0        0        +90 deg
    4     0.330    0        -90 deg
    5     0        0        +90 deg
    6     0.148    0        0
    ====  =======  =======  ========

What each frame means for the geometry (coordinates are those of the link's own frame):

* ``base_link`` (frame 0): z0 up, origin on the floor at the base centre.  Fixed pedestal from
  z = 0 to the joint-1 bearing ring at z ~ 0.225; joint 1 turns about z0.
* ``link1`` (frame 1, origin on z0 at height d1): y1 = z0 (up), z1 = joint-2 axis (horizontal).
  Turret column along -y1 from y1 = -0.125 to the shoulder housing (a cylinder along z1 about
  the origin), with the joint-2 motor bulge on the -z1 side.
* ``link2`` (frame 2, origin on the elbow axis, z2 parallel to z1): the upper arm from the
  shoulder axis at (-a2, 0, 0) to the elbow axis at the origin.  As on the real A465 it sits
  beside the turret, offset to +z2 (``UPPER_ARM_Z``).
* ``link3`` (frame 3, origin at the elbow): y3 = z2 is the elbow axis, z3 points along the
  forearm toward the wrist.  Elbow housing (cylinder along y3) and the forearm root along +z3.
* ``link4`` (frame 4, origin at the wrist centre): z3 = -y4, so the elbow lies at (0, d4, 0).
  Forearm tube about the joint-4 axis (-y4) ending in a fork whose cheeks straddle the
  wrist-pitch axis z4.
* ``link5`` (frame 5, origin at the wrist centre): y5 = z4 is the joint-5 axis, z5 points to
  the tool flange.  Pitch body between the fork cheeks and a neck along +z5.
* ``link6`` (frame 6, origin at the tool point, d6 along z5 from the wrist centre): the tool
  flange, whose mounting face is the plane z6 = ``FLANGE_Z`` (0.088 from the wrist centre).
* Tools (frame 6, mounted on the flange face): ``tool_ball`` is the rolling-ball end-effector
  (ball radius 0.012 touching the frame-6 origin), ``tool_finger`` the finger with a
  hemispherical tip of radius 0.006 ending at the frame-6 origin.

Meshes are boolean-free unions (``trimesh.util.concatenate``) of primitives and convex hulls of
primitives; each piece is watertight with outward normals.  Each mesh carries per-face colours
(light castings, dark joint caps) for previews; ``LINK_COLORS`` gives the single main colour
per mesh for URDF materials.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

# --- DH parameters (metres) ---------------------------------------------------------------
D1 = 0.330
A2 = 0.305
D4 = 0.330
D6 = 0.148

# --- layout constants ------------------------------------------------------------------------
UPPER_ARM_Z = (0.088, 0.153)  # z2 span of the upper-arm beam (beside the turret)
FLANGE_Z = -0.060  # z6 of the tool-flange mounting face
SECTIONS = 40  # circle resolution of the larger cylinders

RGBA = tuple[float, float, float, float]
CAST: RGBA = (0.90, 0.90, 0.88, 1.0)  # light grey/white castings
BASE: RGBA = (0.82, 0.83, 0.84, 1.0)  # slightly darker pedestal
DARK: RGBA = (0.20, 0.21, 0.24, 1.0)  # joint caps, bearing rings
METAL: RGBA = (0.68, 0.70, 0.73, 1.0)  # machined aluminium
CHROME: RGBA = (0.85, 0.86, 0.90, 1.0)  # polished ball
FINGER: RGBA = (0.22, 0.36, 0.62, 1.0)  # anodised finger

LINK_COLORS: dict[str, RGBA] = {
    "base_link": BASE,
    "link1": CAST,
    "link2": CAST,
    "link3": CAST,
    "link4": CAST,
    "link5": CAST,
    "link6": METAL,
    "tool_ball": METAL,
    "tool_finger": FINGER,
}

Vec = Sequence[float]


# --- primitive helpers -----------------------------------------------------------------------
def _paint(mesh: trimesh.Trimesh, rgba: RGBA) -> trimesh.Trimesh:
    """Give every face of ``mesh`` the colour ``rgba`` (0..1) and return it."""
    mesh.visual.face_colors = np.round(np.asarray(rgba) * 255).astype(np.uint8)
    return mesh


def _cyl(
    radius: float, p0: Vec, p1: Vec, rgba: RGBA = CAST, sections: int = SECTIONS
) -> trimesh.Trimesh:
    """Solid cylinder of ``radius`` whose axis runs from ``p0`` to ``p1``."""
    mesh = trimesh.creation.cylinder(radius=radius, segment=[p0, p1], sections=sections)
    return _paint(mesh, rgba)


def _box(lo: Vec, hi: Vec, rgba: RGBA = CAST) -> trimesh.Trimesh:
    """Axis-aligned box between corners ``lo`` and ``hi``."""
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    tf = trimesh.transformations.translation_matrix((lo_a + hi_a) / 2)
    return _paint(trimesh.creation.box(extents=hi_a - lo_a, transform=tf), rgba)


def _sphere(radius: float, centre: Vec, rgba: RGBA, subdivisions: int = 2) -> trimesh.Trimesh:
    """Icosphere of ``radius`` about ``centre``."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    mesh.apply_translation(centre)
    return _paint(mesh, rgba)


def _capsule(radius: float, p0: Vec, p1: Vec, rgba: RGBA) -> trimesh.Trimesh:
    """Capsule along z whose hemisphere centres are ``p0`` and ``p1`` (same x, y)."""
    z0, z1 = sorted((p0[2], p1[2]))
    mesh = trimesh.creation.capsule(height=z1 - z0, radius=radius, count=[24, 24])
    mesh.apply_translation((p0[0], p0[1], (z0 + z1) / 2))
    return _paint(mesh, rgba)


def _hull(parts: Sequence[trimesh.Trimesh], rgba: RGBA = CAST) -> trimesh.Trimesh:
    """Convex hull of several primitives: tapered beams, frusta, cast transitions."""
    points = np.vstack([p.vertices for p in parts])
    return _paint(trimesh.convex.convex_hull(points), rgba)


def _disc(radius: float, centre: Vec, axis: Vec, thickness: float = 1e-3) -> trimesh.Trimesh:
    """Thin cylinder, used as a hull support (a circle of ``radius`` normal to ``axis``)."""
    c, n = np.asarray(centre, float), np.asarray(axis, float)
    n = n / np.linalg.norm(n) * thickness / 2
    return _cyl(radius, c - n, c + n)


def _frustum(r0: float, p0: Vec, r1: float, p1: Vec, rgba: RGBA = CAST) -> trimesh.Trimesh:
    """Truncated cone from radius ``r0`` at ``p0`` to ``r1`` at ``p1``."""
    axis = np.subtract(p1, p0)
    return _hull([_disc(r0, p0, axis), _disc(r1, p1, axis)], rgba)


def _join(parts: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Boolean-free union: concatenate the pieces into one mesh."""
    return trimesh.util.concatenate(list(parts))


# --- links -----------------------------------------------------------------------------------
def _base_link() -> trimesh.Trimesh:
    """Pedestal: rounded square foot plate, tapered body, connector box, joint-1 bearing."""
    corners = [(sx * 0.115, sy * 0.115) for sx in (-1, 1) for sy in (-1, 1)]
    foot = _hull([_cyl(0.035, (x, y, 0.0), (x, y, 0.02)) for x, y in corners], BASE)
    bolts = [_cyl(0.011, (x, y, 0.02), (x, y, 0.028), DARK, 16) for x, y in corners]
    body = _frustum(0.128, (0, 0, 0.02), 0.112, (0, 0, 0.195), BASE)
    plinth = _cyl(0.132, (0, 0, 0.018), (0, 0, 0.04), BASE)
    connector = _box((-0.155, -0.055, 0.045), (-0.095, 0.055, 0.135), BASE)
    plugs = [_cyl(0.014, (-0.155, y, 0.09), (-0.168, y, 0.09), DARK, 20) for y in (-0.027, 0.027)]
    bearing = _cyl(0.108, (0, 0, 0.195), (0, 0, 0.225), DARK)
    return _join([foot, *bolts, plinth, body, connector, *plugs, bearing])


def _link1() -> trimesh.Trimesh:
    """Turret: column about z0 (= y1) blending into the shoulder housing along z1."""
    column_foot = _disc(0.086, (0, -0.125, 0), (0, 1, 0), 0.01)
    housing = _cyl(0.082, (0, 0, -0.086), (0, 0, 0.080))
    turret = _hull([column_foot, housing], CAST)
    z_in = UPPER_ARM_Z[0]
    shoulder_ring = _cyl(0.062, (0, 0, 0.075), (0, 0, z_in - 0.002), DARK)
    motor = _cyl(0.056, (0, 0, -0.080), (0, 0, -0.140))
    motor_cap = _cyl(0.048, (0, 0, -0.140), (0, 0, -0.152), DARK)
    rear_box = _hull(
        [
            _box((-0.13, -0.095, -0.05), (-0.09, -0.04, 0.05)),
            _box((-0.10, -0.100, -0.06), (-0.06, -0.02, 0.06)),
        ],
        CAST,
    )
    return _join([turret, shoulder_ring, motor, motor_cap, rear_box])


def _link2() -> trimesh.Trimesh:
    """Upper arm: tapered beam with rounded ends beside the turret, motor cover, end caps."""
    z_in, z_out = UPPER_ARM_Z
    beam = _hull(
        [_cyl(0.070, (-A2, 0, z_in), (-A2, 0, z_out)), _cyl(0.054, (0, 0, z_in), (0, 0, z_out))]
    )
    cover = _hull(
        [
            _cyl(0.046, (-0.215, 0, z_out), (-0.215, 0, z_out + 0.010)),
            _cyl(0.037, (-0.090, 0, z_out), (-0.090, 0, z_out + 0.010)),
        ]
    )
    shoulder_cap = _cyl(0.040, (-A2, 0, z_out), (-A2, 0, z_out + 0.012), DARK)
    elbow_cap = _cyl(0.032, (0, 0, z_out), (0, 0, z_out + 0.010), DARK)
    return _join([beam, cover, shoulder_cap, elbow_cap])


def _link3() -> trimesh.Trimesh:
    """Elbow housing about y3 (= elbow axis) and the forearm root along +z3."""
    z_in = UPPER_ARM_Z[0]
    housing = _cyl(0.052, (0, -0.052, 0), (0, 0.052, 0))
    root = _hull([housing, _disc(0.047, (0, 0, 0.100), (0, 0, 1))])
    shaft = _cyl(0.046, (0, 0.050, 0), (0, z_in - 0.002, 0), DARK)
    cap = _cyl(0.040, (0, -0.052, 0), (0, -0.060, 0), DARK)
    return _join([root, shaft, cap])


def _link4() -> trimesh.Trimesh:
    """Forearm tube about -y4 from the joint-4 bearing down to a fork around z4."""
    y_top = D4 - 0.100  # where link3's forearm root ends
    ring = _cyl(0.048, (0, y_top - 0.001, 0), (0, y_top - 0.010, 0), DARK)
    tube = _frustum(0.046, (0, y_top - 0.010, 0), 0.041, (0, 0.085, 0))
    yoke = _hull(
        [
            _disc(0.041, (0, 0.085, 0), (0, 1, 0)),
            _box((-0.030, 0.050, -0.042), (0.030, 0.056, 0.042)),
        ]
    )
    cheeks = [
        _hull([_box((-0.030, 0.050, lo), (0.030, 0.056, hi)), _cyl(0.034, (0, 0, lo), (0, 0, hi))])
        for lo, hi in ((0.027, 0.042), (-0.042, -0.027))
    ]
    caps = [_cyl(0.021, (0, 0, s * 0.042), (0, 0, s * 0.048), DARK, 24) for s in (-1, 1)]
    return _join([ring, tube, yoke, *cheeks, *caps])


def _link5() -> trimesh.Trimesh:
    """Wrist-pitch body about y5 (= joint-5 axis) and the neck toward the flange (+z5)."""
    body = _cyl(0.032, (0, -0.025, 0), (0, 0.025, 0))
    neck = _hull(
        [_cyl(0.028, (0, -0.024, 0), (0, 0.024, 0)), _disc(0.027, (0, 0, 0.070), (0, 0, 1))]
    )
    ring = _cyl(0.028, (0, 0, 0.070), (0, 0, 0.076), DARK)
    return _join([body, neck, ring])


def _link6() -> trimesh.Trimesh:
    """Tool flange: short adaptor and a disc whose face is z6 = FLANGE_Z, with bolts and pin."""
    z_root = 0.076 - D6  # end of link5's neck, in frame 6
    adaptor = _cyl(0.024, (0, 0, z_root), (0, 0, FLANGE_Z - 0.008), METAL)
    disc = _cyl(0.031, (0, 0, FLANGE_Z - 0.008), (0, 0, FLANGE_Z), METAL)
    bolts = [
        _cyl(
            0.0028,
            (0.022 * np.cos(a), 0.022 * np.sin(a), FLANGE_Z - 0.0005),
            (0.022 * np.cos(a), 0.022 * np.sin(a), FLANGE_Z + 0.001),
            DARK,
            10,
        )
        for a in np.radians([45, 135, 225, 315])
    ]
    pin = _cyl(0.003, (0.022, 0, FLANGE_Z - 0.001), (0.022, 0, FLANGE_Z + 0.003), DARK, 12)
    return _join([adaptor, disc, *bolts, pin])


# --- tools -----------------------------------------------------------------------------------
def _mount_plate() -> trimesh.Trimesh:
    """Tool-side plate bolted to the flange face."""
    return _cyl(0.028, (0, 0, FLANGE_Z), (0, 0, FLANGE_Z + 0.006), METAL)


def _tool_ball() -> trimesh.Trimesh:
    """Rolling-ball end-effector (Fig. 3a): holder and a 12 mm ball touching the origin."""
    r_ball = 0.012
    z_plate = FLANGE_Z + 0.006
    body = _frustum(0.022, (0, 0, z_plate), 0.016, (0, 0, -0.030), METAL)
    cup = _cyl(0.0165, (0, 0, -0.030), (0, 0, -0.0145), METAL)
    lip = _cyl(0.0145, (0, 0, -0.0150), (0, 0, -0.0130), DARK, 32)
    ball = _sphere(r_ball, (0, 0, -r_ball), CHROME, 3)
    return _join([_mount_plate(), body, cup, lip, ball])


def _tool_finger() -> trimesh.Trimesh:
    """Finger (Fig. 3b): collet and slender rod ending in a 6 mm hemispherical tip at 0."""
    r_tip = 0.006
    z_plate = FLANGE_Z + 0.006
    collet = _frustum(0.014, (0, 0, z_plate), 0.009, (0, 0, -0.036), METAL)
    rod = _capsule(r_tip, (0, 0, -r_tip), (0, 0, -0.040), FINGER)
    return _join([_mount_plate(), collet, rod])


def build_link_meshes() -> dict[str, trimesh.Trimesh]:
    """Visual meshes of the seven bodies, each in its own DH frame (metres)."""
    return {
        "base_link": _base_link(),
        "link1": _link1(),
        "link2": _link2(),
        "link3": _link3(),
        "link4": _link4(),
        "link5": _link5(),
        "link6": _link6(),
    }


def build_tool_meshes() -> dict[str, trimesh.Trimesh]:
    """Visual meshes of the two end-effectors, in frame 6 (tool point at the origin)."""
    return {"tool_ball": _tool_ball(), "tool_finger": _tool_finger()}
