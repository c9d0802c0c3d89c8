"""Contact surfaces phi(p) = 0: plane, sphere (eq. 47) and slightly curved plates (Experiment 5).

Sign convention (one for the whole lab):
    phi(p) < 0 on the free side (where the tool is), phi(p) > 0 inside the material,
    so the gradient J_phix points from the tool INTO the surface. With the plant of eq. (1),
    H qdd + ... = tau - J^T J_phix^T lambda, a positive lambda is then the force [N] with which
    the tool presses on the surface (the surface pushes the tool back along -J_phix^T).
Scaling (footnote 3): every phi is scaled so that |grad phi| = 1 on the surface:
J_phix J_phix^T = 1.

The paper writes the sphere as eq. (47), phi = |p - c|^2 / (2r) - r/2, which is positive outside.
For a tool touching the sphere from outside (the convex cap of Experiment 4 and Section 5) this
lab uses phi = -(47), so that lambda > 0 means pressing; `Sphere(side="inside")` is eq. (47) as
printed (a tool pressing outwards on a spherical bowl).
J_phix is the 1x6 row [grad phi, 0, 0, 0] (orientation does not enter the constraint, eq. 5).

Each surface owns its kernel (numba, below its class) and its parameter packing
(`Surface.params()`, a `SurfaceParams` read by name); the Python methods phi, gradient and
phi_ddot_bias call the same kernels as the compiled loop. A curved plate packs as its sphere.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
import trimesh
from numba import njit
from numpy.typing import NDArray

from sim.model.kernel import ALLOCATING, KERNEL

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]


def _unit(v: Vector) -> Vector:
    n = float(np.linalg.norm(v))
    if n == 0.0:
        raise ValueError("a surface normal must not be the zero vector")
    return np.asarray(v, dtype=float) / n


def tangent_frame(normal: Vector, up: Vector | None = None) -> Matrix:
    """3x3 rotation [t1 t2 n] with n the given unit normal and t1 as close to `up` as possible.

    `up` defaults to the base z axis, so that t1 points up the slope (Section 4.1: the tool's
    x axis points upwards, parallel to the surface). Falls back to base x on a horizontal surface.
    """
    n = _unit(normal)
    for candidate in (np.array([0.0, 0.0, 1.0]) if up is None else _unit(up), np.eye(3)[0]):
        t1 = candidate - (candidate @ n) * n
        if np.linalg.norm(t1) > 1e-6:
            t1 = _unit(t1)
            return np.column_stack((t1, np.cross(n, t1), n))
    raise ValueError("no tangent direction found")  # pragma: no cover - unreachable


#: Surface kinds of SurfaceParams.kind (one kernel branch each).
PLANE, SPHERE = 0, 1


class SurfaceParams(NamedTuple):
    """A surface as the kernels read it: plane n.p - offset, sphere s (|p - c|^2 / 2r - r/2)."""

    kind: int  # PLANE or SPHERE
    n: Vector  # plane: unit normal into the material (3,)
    offset: float  # plane: n . point [m]
    c: Vector  # sphere: centre (3,) [m]
    r: float  # sphere: radius [m]
    s: float  # sphere: -1 tool outside (convex cap, -(47)), +1 inside (eq. 47 as printed)


@njit(**KERNEL)
def surface_phi(sp, p):
    """phi(p) [m], eq. (5) (plane) or +-(47) (sphere)."""
    if sp.kind == PLANE:
        return (sp.n[0] * p[0] + sp.n[1] * p[1] + sp.n[2] * p[2]) - sp.offset
    d0, d1, d2 = p[0] - sp.c[0], p[1] - sp.c[1], p[2] - sp.c[2]
    return sp.s * ((d0 * d0 + d1 * d1 + d2 * d2) / (2.0 * sp.r) - 0.5 * sp.r)


@njit(**KERNEL)
def surface_gradient(sp, p, g):
    """g = grad phi(p) (the first 3 entries of J_phix, eq. 6); plane: n, sphere: (s/r)(p - c)."""
    if sp.kind == PLANE:
        g[0], g[1], g[2] = sp.n[0], sp.n[1], sp.n[2]
    else:
        k = sp.s / sp.r
        g[0] = k * (p[0] - sp.c[0])
        g[1] = k * (p[1] - sp.c[1])
        g[2] = k * (p[2] - sp.c[2])


@njit(**KERNEL)
def surface_curvature(sp, v):
    """v^T (d^2 phi / dp^2) v: the part of phi_ddot that J_phix pddot leaves out (eq. 52)."""
    if sp.kind == PLANE:
        return 0.0
    return (sp.s / sp.r) * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@njit(**ALLOCATING)
def _gradient(sp, p):
    g = np.empty(3)
    surface_gradient(sp, p, g)
    return g


def _p3(p: Vector) -> Vector:
    return np.ascontiguousarray(p, dtype=float)


class Surface(ABC):
    """A smooth contact surface phi(p) = 0 with the sign convention of this module."""

    name: str

    @abstractmethod
    def hessian(self, p: Vector) -> Matrix:
        """d^2 phi / dp^2 (3x3): the curvature term, d/dt J_phix = (hessian @ pdot)^T."""

    @abstractmethod
    def project(self, p: Vector) -> Vector:
        """The point of the surface closest to p."""

    @abstractmethod
    def mesh(self) -> trimesh.Trimesh:
        """A mesh of the part of the surface a student sees in the scene (base frame, metres)."""

    @abstractmethod
    def params(self) -> SurfaceParams:
        """This surface as its kernel reads it."""

    def J_phix(self, p: Vector) -> Vector:
        """J_phix = d phi / dx, eq. (6): the 6-vector [grad phi, 0, 0, 0] (a 1x6 row)."""
        out = np.zeros(6)
        out[:3] = self.gradient(p)
        return out

    def normal(self, p: Vector) -> Vector:
        """Unit normal at (the projection of) p, pointing into the material."""
        return _unit(self.gradient(self.project(p)))

    def frame(self, p: Vector, up: Vector | None = None) -> Matrix:
        """Tangent frame [t1 t2 n] at the projection of p (n into the material, t1 up-slope)."""
        return tangent_frame(self.normal(p), up)

    def phi(self, p: Vector) -> float:
        """Constraint value phi(p) [m] (eq. 5): 0 on the surface, < 0 on the free side."""
        return float(surface_phi(self.params(), _p3(p)))

    def gradient(self, p: Vector) -> Vector:
        """grad phi(p), 3-vector; unit length on the surface (footnote 3)."""
        return _gradient(self.params(), _p3(p))

    def phi_ddot_bias(self, p: Vector, pdot: Vector) -> float:
        """pdot^T (d^2 phi/dp^2) pdot: the part of phi_ddot that J_phix pddot leaves out."""
        return float(surface_curvature(self.params(), _p3(pdot)))


@dataclass(frozen=True)
class Plane(Surface):
    """Plane through `point` with unit `normal` pointing into the material: phi = n.(p - point)."""

    point: tuple[float, float, float]
    normal_vector: tuple[float, float, float]
    half_size: float = 0.25  # [m], only for the mesh
    name: str = "plane"
    _n: Vector = field(init=False, repr=False, compare=False)
    _offset: float = field(init=False, repr=False, compare=False)
    _params: SurfaceParams = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = _unit(np.asarray(self.normal_vector, dtype=float))
        n.setflags(write=False)
        object.__setattr__(self, "_n", n)
        object.__setattr__(self, "_offset", float(n @ np.asarray(self.point, dtype=float)))
        params = SurfaceParams(PLANE, n.copy(), self._offset, np.zeros(3), 1.0, 1.0)
        object.__setattr__(self, "_params", params)

    @property
    def n(self) -> Vector:
        return self._n

    def params(self) -> SurfaceParams:
        return self._params

    def hessian(self, p: Vector) -> Matrix:
        return np.zeros((3, 3))

    def project(self, p: Vector) -> Vector:
        p = np.asarray(p, dtype=float)
        return p - self.phi(p) * self.n

    def mesh(self) -> trimesh.Trimesh:
        thickness = 0.02
        box = trimesh.creation.box(extents=(2 * self.half_size, 2 * self.half_size, thickness))
        pose = np.eye(4)
        pose[:3, :3] = tangent_frame(self.n)
        pose[:3, 3] = np.asarray(self.point) + 0.5 * thickness * self.n  # top face on phi = 0
        box.apply_transform(pose)
        return box


@dataclass(frozen=True)
class Sphere(Surface):
    """Sphere of eq. (47): centre (h, k, l), radius r [m].

    side="outside": the tool is outside (a convex cap), phi = r/2 - |p - c|^2 / (2r) = -(47).
    side="inside": the tool is inside (a bowl), phi = |p - c|^2 / (2r) - r/2, eq. (47) as printed.
    On the surface |grad phi| = |p - c| / r = 1 (footnote 3); eq. (53) is grad phi for "inside".
    """

    center: tuple[float, float, float]
    radius: float
    side: Literal["outside", "inside"] = "outside"
    name: str = "sphere"
    _c: Vector = field(init=False, repr=False, compare=False)
    _s: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.radius > 0.0:
            raise ValueError(f"sphere radius must be positive, got {self.radius}")
        if self.side not in ("outside", "inside"):
            raise ValueError(f"sphere side must be 'outside' or 'inside', got {self.side!r}")
        object.__setattr__(self, "_c", np.asarray(self.center, dtype=float))
        object.__setattr__(self, "_s", -1.0 if self.side == "outside" else 1.0)
        params = SurfaceParams(
            SPHERE, np.zeros(3), 0.0, self._c.copy(), float(self.radius), self._s
        )
        object.__setattr__(self, "_params", params)

    _params: SurfaceParams = field(init=False, repr=False, compare=False)

    def params(self) -> SurfaceParams:
        return self._params

    def hessian(self, p: Vector) -> Matrix:
        return (self._s / self.radius) * np.eye(3)

    def project(self, p: Vector) -> Vector:
        c = np.asarray(self.center, dtype=float)
        return c + self.radius * _unit(np.asarray(p, dtype=float) - c)

    def mesh(self) -> trimesh.Trimesh:
        m = trimesh.creation.icosphere(subdivisions=4, radius=self.radius)
        m.apply_translation(self.center)
        return m


@dataclass(frozen=True)
class CurvedPlate(Surface):
    """A plate that bulges slightly: a spherical cap of large radius (Experiment 5, Fig. 14).

    The cap touches the plane (point, normal) at `point`; `sag` > 0 makes it concave (the middle
    lies deeper, away from the tool), `sag` < 0 convex. radius R = half_size^2 / (2 |sag|):
    the edge of the plate (at half_size from the point) lies |sag| off the flat plane.
    phi is scaled like eq. (47) so that |grad phi| = 1 on the surface.
    """

    point: tuple[float, float, float]
    normal_vector: tuple[float, float, float]
    sag: float = 0.01  # [m] depth of the dish at its rim relative to the flat plane (EXP5_SAG)
    half_size: float = 0.25  # [m]
    name: str = "curved_plate"
    _sphere: Sphere = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.sag == 0.0:
            raise ValueError("a curved plate needs sag != 0; use Plane for a flat one")
        if not 0.0 < abs(self.sag) < self.half_size:
            raise ValueError(f"sag must be smaller than half_size, got {self.sag}")
        n = _unit(np.asarray(self.normal_vector, dtype=float))
        # concave (sag > 0): the tool is inside a huge bowl whose centre lies on the free side.
        concave = self.sag > 0
        c = np.asarray(self.point) - self.radius * n * (1.0 if concave else -1.0)
        sphere = Sphere(
            center=(float(c[0]), float(c[1]), float(c[2])),
            radius=self.radius,
            side="inside" if concave else "outside",
        )
        object.__setattr__(self, "_sphere", sphere)

    @property
    def n(self) -> Vector:
        return _unit(np.asarray(self.normal_vector, dtype=float))

    @property
    def radius(self) -> float:
        """Radius of curvature R = half_size^2 / (2 |sag|) [m]."""
        return self.half_size**2 / (2.0 * abs(self.sag))

    @property
    def flat_model(self) -> Plane:
        """The plane a controller that believes the plate is flat is given (Experiment 5)."""
        return Plane(self.point, self.normal_vector, self.half_size, name="flat_model")

    def params(self) -> SurfaceParams:
        return self._sphere.params()  # a spherical cap: its sphere's kernel

    def hessian(self, p: Vector) -> Matrix:
        return self._sphere.hessian(p)

    def project(self, p: Vector) -> Vector:
        return self._sphere.project(p)

    def mesh(self) -> trimesh.Trimesh:
        n_side = 40
        u = np.linspace(-self.half_size, self.half_size, n_side)
        R = tangent_frame(self.n)
        verts = []
        for a in u:
            for b in u:
                flat = np.asarray(self.point) + a * R[:, 0] + b * R[:, 1]
                verts.append(self.project(flat))
        faces = []
        for i in range(n_side - 1):
            for j in range(n_side - 1):
                k = i * n_side + j
                faces.append((k, k + n_side, k + 1))
                faces.append((k + 1, k + n_side, k + n_side + 1))
        return trimesh.Trimesh(vertices=np.array(verts), faces=np.array(faces), process=False)


# --- presets --------------------------------------------------------------------------------
#: The 45-degree slope of Experiments 1-3 (Fig. 2). The paper gives no position; this lab puts
#: the plate 0.5 m in front of the robot and 0.5 m up, where the A465 is well conditioned along
#: the whole path, facing the robot and tilted 45 degrees: outward normal (-1, 0, 1)/sqrt 2, so
#: J_phix points into the plate along (1, 0, -1)/sqrt 2.
SLOPE_POINT = (0.50, 0.0, 0.50)
SLOPE_NORMAL = (math.sqrt(0.5), 0.0, -math.sqrt(0.5))


def slope_45() -> Plane:
    """The 45-degree plane of Experiments 1-3 (Section 4.1, Fig. 2)."""
    return Plane(SLOPE_POINT, SLOPE_NORMAL, half_size=0.25, name="slope_45")


def paper_sphere() -> Sphere:
    """The sphere of Experiment 4 and Section 5: h = 0.6, k = 0, l = 0.55, r = 0.2 m (eq. 47)."""
    return Sphere(center=(0.6, 0.0, 0.55), radius=0.2, side="outside", name="sphere")


#: [m] Experiment 5's dish: how deep the middle of the 0.5 m plate lies below its rim (lab's
#: choice; Section 4.4 gives no number). The paper calls the plate "slightly concave" and shows
#: the concavity in a photograph (Fig. 14, whose subject it is), so the bow must show in print:
#: with the plate about 3 cm wide in a half-column photograph, 3 mm of bow (the lab's value until
#: issue 15) is 0.2 mm on paper, one halftone dot at 150 lines per inch, which no photograph shows;
#: 10 mm (2 % of the plate) is 0.6 mm, several dots. Still slight: radius of curvature 3.1 m, six
#: plate widths; the rim tilted 4.6 degrees. docs/simulation.md, "Experiment 5's plate".
EXP5_SAG = 0.01


def concave_slope(sag: float = EXP5_SAG) -> CurvedPlate:
    """Experiment 5: the 45-degree plate made slightly concave (Fig. 14), EXP5_SAG deep."""
    return CurvedPlate(SLOPE_POINT, SLOPE_NORMAL, sag=sag, half_size=0.25, name="concave_slope")


def convex_slope(sag: float = EXP5_SAG) -> CurvedPlate:
    """The convex counterpart the paper mentions (Section 4.4) and omits for lack of room."""
    return CurvedPlate(SLOPE_POINT, SLOPE_NORMAL, sag=-sag, half_size=0.25, name="convex_slope")
