"""Contact surfaces (sim/model/surfaces.py) against geometry and the paper's eqs. (5), (6), (47),
(53).

Every expected value here is computed independently of the module: finite differences of phi,
the sphere of eq. (47) written symbol for symbol, and the sagitta of a spherical cap of radius
R = half^2 / (2 sag). Sign convention under test: phi < 0 on the free side (where the tool is),
phi > 0 in the material, grad phi (= J_phix, eq. 6) points into the material.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.model.surfaces import (
    EXP5_SAG,
    CurvedPlate,
    Plane,
    Sphere,
    Surface,
    concave_slope,
    convex_slope,
    paper_sphere,
    slope_45,
    tangent_frame,
)

# The sphere of eq. (47), Section 5: h = 0.6, k = 0, l = 0.55, r = 0.2 [m].
H_, K_, L_, R_ = 0.6, 0.0, 0.55, 0.2
FD_STEP = 1e-7  # [m] central finite differences
TOL_FD = 1e-6  # rounding of phi ~ 10 (large plate radius) over 2e-7 is ~1e-8
N_POINTS = 40


def _near_point(surface: Surface) -> np.ndarray:
    """A point of the surface around which the random test points are drawn."""
    if isinstance(surface, Sphere):
        c = np.asarray(surface.center)
        a = np.radians(40.0)
        return c + surface.radius * np.array([-np.cos(a), 0.0, np.sin(a)])
    return np.asarray(surface.point, dtype=float)  # type: ignore[attr-defined]


SURFACES: dict[str, Surface] = {
    "plane_arbitrary": Plane((0.31, -0.17, 0.52), (0.2, 0.5, -0.7)),
    "slope_45": slope_45(),
    "sphere_outside": paper_sphere(),
    "sphere_inside": Sphere(center=(H_, K_, L_), radius=R_, side="inside"),
    "concave_slope": concave_slope(),
    "convex_slope": convex_slope(),
}


@pytest.fixture(params=list(SURFACES), ids=list(SURFACES))
def surface(request: pytest.FixtureRequest) -> Surface:
    return SURFACES[request.param]


def _random_points(surface: Surface, seed: int = 0, spread: float = 0.12) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return _near_point(surface) + rng.uniform(-spread, spread, (N_POINTS, 3))


def _projected_points(surface: Surface, seed: int = 1) -> np.ndarray:
    return np.array([surface.project(p) for p in _random_points(surface, seed)])


def _fd_gradient(surface: Surface, p: np.ndarray) -> np.ndarray:
    e = np.eye(3) * FD_STEP
    return np.array(
        [(surface.phi(p + e[i]) - surface.phi(p - e[i])) / (2 * FD_STEP) for i in range(3)]
    )


# --- derivatives ------------------------------------------------------------------------------
def test_gradient_matches_finite_differences(surface: Surface) -> None:
    """J_phix = d phi / dx (eq. 6) equals central differences of phi."""
    for p in _random_points(surface):
        err = np.abs(surface.gradient(p) - _fd_gradient(surface, p)).max()
        assert err < TOL_FD, f"{surface.name}: gradient off by {err:.3g} at {p}"


def test_hessian_matches_finite_differences_of_gradient(surface: Surface) -> None:
    """d^2 phi / dx^2 (the curvature in d/dt J_phix of eq. 52) equals differences of grad phi."""
    e = np.eye(3) * FD_STEP
    for p in _random_points(surface):
        fd = np.column_stack(
            [
                (surface.gradient(p + e[i]) - surface.gradient(p - e[i])) / (2 * FD_STEP)
                for i in range(3)
            ]
        )
        err = np.abs(surface.hessian(p) - fd).max()
        assert err < TOL_FD, f"{surface.name}: hessian off by {err:.3g}"
        np.testing.assert_allclose(surface.hessian(p), surface.hessian(p).T, atol=1e-15)


def test_phi_ddot_bias_is_second_time_derivative(surface: Surface) -> None:
    """pdot^T Hess pdot = d^2/dt^2 phi(p + pdot t) at t = 0 (the Jdot_phix J qdot of eq. 52)."""
    rng = np.random.default_rng(2)
    dt = 1e-3
    for p in _random_points(surface):
        v = rng.normal(size=3)
        fd = (surface.phi(p + v * dt) - 2 * surface.phi(p) + surface.phi(p - v * dt)) / dt**2
        assert surface.phi_ddot_bias(p, v) == pytest.approx(fd, rel=1e-5, abs=1e-5)


def test_J_phix_is_gradient_padded_with_zeros(surface: Surface) -> None:
    """J_phix = [grad phi, 0, 0, 0]: the orientation does not enter phi (eq. 5)."""
    p = _near_point(surface)
    J = surface.J_phix(p)
    assert J.shape == (6,)
    np.testing.assert_array_equal(J[3:], 0.0)
    np.testing.assert_allclose(J[:3], surface.gradient(p), atol=0)


# --- the surface itself -----------------------------------------------------------------------
def test_project_lands_on_the_surface(surface: Surface) -> None:
    """project(p) lies on phi = 0 (eq. 5), is idempotent and p - project(p) is along the normal."""
    for p in _random_points(surface, seed=3):
        s = surface.project(p)
        assert abs(surface.phi(s)) < 1e-12
        np.testing.assert_allclose(surface.project(s), s, atol=1e-12)
        d = p - s
        n = surface.gradient(s)
        # closest point: the residual has no tangential part
        assert np.linalg.norm(np.cross(d, n)) < 1e-12 * max(1.0, float(np.linalg.norm(d))) + 1e-13


def test_unit_gradient_on_the_surface(surface: Surface) -> None:
    """|grad phi| = 1 on phi = 0, i.e. J_phix J_phix^T = 1 (footnote 3 of Section 5)."""
    for s in _projected_points(surface):
        J = surface.J_phix(s)
        assert float(J @ J) == pytest.approx(1.0, abs=1e-12)


def test_normal_points_into_the_material(surface: Surface) -> None:
    """phi grows along the normal: phi(s + eps n) > 0 > phi(s - eps n) (J_phix into the wall)."""
    eps = 1e-3
    for s in _projected_points(surface, seed=4):
        n = surface.normal(s)
        assert float(n @ n) == pytest.approx(1.0, abs=1e-14)
        assert surface.phi(s + eps * n) > 0.0
        assert surface.phi(s - eps * n) < 0.0
        np.testing.assert_allclose(n, surface.gradient(s), atol=1e-12)  # |grad| = 1 there


def test_tangent_frame_is_right_handed_orthonormal(surface: Surface) -> None:
    """frame() = [t1 t2 n]: a rotation matrix (R^T R = I, det R = +1) whose z axis is the normal."""
    for s in _projected_points(surface, seed=5):
        F = surface.frame(s)
        np.testing.assert_allclose(F.T @ F, np.eye(3), atol=1e-14)
        assert np.linalg.det(F) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(F[:, 2], surface.normal(s), atol=1e-14)
        np.testing.assert_allclose(np.cross(F[:, 0], F[:, 1]), F[:, 2], atol=1e-14)


def test_slope_45_frame_points_up_the_slope() -> None:
    """On the 45-degree plane t1 is the steepest ascent: t1_z = sin 45 > 0 (Section 4.1, Fig. 2)."""
    plane = slope_45()
    n = np.asarray(plane.n)
    assert abs(n[2]) == pytest.approx(np.sqrt(0.5), abs=1e-15)  # 45 degrees
    F = tangent_frame(n)
    t1 = F[:, 0]
    assert t1[2] > 0.0
    assert t1[2] == pytest.approx(np.sqrt(0.5), abs=1e-14)  # steepest: t1.z = sqrt(1 - n_z^2)
    # any other unit tangent climbs less
    rng = np.random.default_rng(6)
    for _ in range(20):
        a = rng.uniform(0, 2 * np.pi)
        t = np.cos(a) * F[:, 0] + np.sin(a) * F[:, 1]
        assert t[2] <= t1[2] + 1e-15


def test_tangent_frame_on_a_horizontal_plane_falls_back_to_base_x() -> None:
    """A horizontal plane has no up-slope; t1 is base x and the frame is still a rotation."""
    F = tangent_frame(np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(F[:, 0], [1.0, 0.0, 0.0], atol=1e-15)
    assert np.linalg.det(F) == pytest.approx(1.0)


# --- sign convention --------------------------------------------------------------------------
def test_free_side_is_negative(surface: Surface) -> None:
    """phi < 0 on the free side (the tool's side), > 0 in the material: lambda > 0 = pressing."""
    s = _near_point(surface)
    n = surface.normal(s)
    assert surface.phi(s - 0.01 * n) < 0.0 < surface.phi(s + 0.01 * n)


def test_paper_sphere_free_side_is_outside() -> None:
    """Experiment 4 / Section 5: the tool touches the sphere from outside: |p - c| > r is free."""
    sphere = paper_sphere()
    c = np.array([H_, K_, L_])
    assert sphere.center == (H_, K_, L_) and sphere.radius == R_
    rng = np.random.default_rng(7)
    for _ in range(20):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        assert sphere.phi(c + 1.5 * R_ * u) < 0.0  # farther from the centre than r: free
        assert sphere.phi(c + 0.5 * R_ * u) > 0.0  # inside the ball: material
        assert float(sphere.gradient(c + R_ * u) @ u) == pytest.approx(-1.0)  # towards the centre


def test_inside_sphere_free_side_is_inside() -> None:
    """Sphere(side='inside') is a bowl: the tool is inside, |p - c| < r is free."""
    bowl = SURFACES["sphere_inside"]
    c = np.array([H_, K_, L_])
    assert bowl.phi(c + np.array([0.5 * R_, 0.0, 0.0])) < 0.0
    assert bowl.phi(c + np.array([0.0, 1.5 * R_, 0.0])) > 0.0


# --- the paper's sphere, eqs. (47) and (53) ---------------------------------------------------
def _phi_47(p: np.ndarray, h: float, k: float, l: float, r: float) -> float:
    """Eq. (47) as printed."""
    x, y, z = p
    return (
        1.0 / (2 * r) * (x - h) ** 2
        + 1.0 / (2 * r) * (y - k) ** 2
        + 1.0 / (2 * r) * (z - l) ** 2
        - r / 2
    )


def _J_phix_53(p: np.ndarray, h: float, k: float, l: float, r: float) -> np.ndarray:
    """Eq. (53) as printed: J_phix = (1/r) [x - h, y - k, z - l, 0, 0, 0]."""
    x, y, z = p
    return 1.0 / r * np.array([x - h, y - k, z - l, 0.0, 0.0, 0.0])


def test_inside_sphere_is_eq_47_symbol_for_symbol() -> None:
    """Sphere(side='inside').phi == eq. (47) and its J_phix == eq. (53) at random points."""
    bowl = SURFACES["sphere_inside"]
    rng = np.random.default_rng(8)
    for p in rng.uniform(-1.0, 1.0, (N_POINTS, 3)):
        assert bowl.phi(p) == pytest.approx(_phi_47(p, H_, K_, L_, R_), rel=1e-13, abs=1e-15)
        np.testing.assert_allclose(bowl.J_phix(p), _J_phix_53(p, H_, K_, L_, R_), atol=1e-14)


def test_outside_sphere_is_minus_eq_47() -> None:
    """paper_sphere() = -(47), so that lambda > 0 means pressing from outside (module docstring)."""
    sphere = paper_sphere()
    rng = np.random.default_rng(9)
    for p in rng.uniform(-1.0, 1.0, (N_POINTS, 3)):
        assert sphere.phi(p) == pytest.approx(-_phi_47(p, H_, K_, L_, R_), rel=1e-13, abs=1e-15)
        np.testing.assert_allclose(sphere.J_phix(p), -_J_phix_53(p, H_, K_, L_, R_), atol=1e-14)


def test_sphere_rejects_bad_parameters() -> None:
    """A sphere needs r > 0 and a side in {'outside', 'inside'}."""
    with pytest.raises(ValueError):
        Sphere(center=(0, 0, 0), radius=0.0)
    with pytest.raises(ValueError):
        Sphere(center=(0, 0, 0), radius=1.0, side="above")  # type: ignore[arg-type]


# --- Experiment 5: the slightly curved plate against its flat model ---------------------------
D_OFF_CENTRE = 0.2  # [m] along the plate from its centre


def _sagitta(R: float, d: float) -> float:
    """Height of a spherical cap of radius R at distance d from its apex: R - sqrt(R^2 - d^2)."""
    return R - np.sqrt(R**2 - d**2)


@pytest.mark.parametrize("plate", [concave_slope(), convex_slope()], ids=["concave", "convex"])
def test_curved_plate_differs_from_flat_model_by_the_sag(plate: CurvedPlate) -> None:
    """Off-centre the true plate leaves the flat model by d^2 / (2R), R = half^2 / (2 sag)."""
    sag, half = EXP5_SAG, 0.25  # the presets' values
    R = half**2 / (2 * sag)  # geometry of a cap whose rim is `sag` off the plane
    assert plate.radius == pytest.approx(R, rel=1e-15)
    flat = plate.flat_model
    n = np.asarray(flat.n)  # into the material
    t1 = tangent_frame(n)[:, 0]
    centre = np.asarray(plate.point)
    concave = plate.sag > 0

    # at the centre both models agree (the plate is tangent to the plane there)
    assert plate.phi(centre) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(plate.gradient(centre), flat.gradient(centre), atol=1e-14)

    # the point of the flat model 0.2 m up the slope
    f = centre + D_OFF_CENTRE * t1
    assert flat.phi(f) == pytest.approx(0.0, abs=1e-15)
    expected = D_OFF_CENTRE**2 / (2 * R)  # |f - c|^2 = R^2 + d^2 exactly
    assert expected == pytest.approx(0.64 * sag, rel=1e-12)  # (0.2 / 0.25)^2 of the rim's sag
    phi_true = plate.phi(f)
    assert abs(phi_true) == pytest.approx(expected, rel=1e-9)
    # concave: the rim rises towards the tool, the centre is the deepest point, so the flat
    # model's point lies inside the material (phi > 0); convex: the centre is the highest point,
    # the flat model's point hangs in the air above the plate (phi < 0).
    assert (phi_true > 0.0) if concave else (phi_true < 0.0)

    # the point of the true plate above/below f lies the sagitta off the flat model
    s = _sagitta(R, D_OFF_CENTRE)
    on_plate = centre + D_OFF_CENTRE * t1 + (-s if concave else s) * n
    assert plate.phi(on_plate) == pytest.approx(0.0, abs=1e-12)
    assert flat.phi(on_plate) == pytest.approx(-s if concave else s, abs=1e-12)
    # sagitta R - sqrt(R^2 - d^2) = d^2 / 2R (1 + d^2 / 4R^2 + O(d^4 / R^4))
    assert s == pytest.approx(expected * (1 + D_OFF_CENTRE**2 / (4 * R**2)), rel=1e-5)

    # at the rim the plate is (to first order) exactly `sag` off the plane
    assert _sagitta(R, half) == pytest.approx(sag * (1 + half**2 / (4 * R**2)), rel=1e-5)
    assert abs(plate.phi(centre + half * t1)) == pytest.approx(sag, rel=1e-12)

    # and the normals differ there by the angle d / R
    angle = np.arccos(np.clip(plate.normal(on_plate) @ n, -1.0, 1.0))
    assert angle == pytest.approx(np.arcsin(D_OFF_CENTRE / R), rel=1e-6)


def test_curved_plate_rejects_bad_sag() -> None:
    """A plate needs 0 < |sag| < half_size (sag = 0 is a Plane)."""
    for sag in (0.0, 0.3, -0.3):
        with pytest.raises(ValueError):
            CurvedPlate((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), sag=sag, half_size=0.25)


# --- meshes -----------------------------------------------------------------------------------
def test_plane_mesh_is_a_slab_with_its_top_face_on_the_surface() -> None:
    """The plate is a watertight box in the material, one face on phi = 0 (eq. 5)."""
    for plane in (slope_45(), Plane((0.31, -0.17, 0.52), (0.2, 0.5, -0.7))):
        m = plane.mesh()
        assert len(m.faces) > 0 and m.is_watertight and m.volume > 0
        phis = np.array([plane.phi(v) for v in m.vertices])
        assert phis.min() == pytest.approx(0.0, abs=1e-12)  # nothing sticks out on the free side
        assert int(np.sum(np.abs(phis) < 1e-12)) == 4  # the top face
        # the face spans +-half_size in the plane
        top = m.vertices[np.abs(phis) < 1e-12] - np.asarray(plane.point)
        assert np.abs(top @ tangent_frame(plane.n)[:, :2]).max() == pytest.approx(plane.half_size)


def test_sphere_mesh_is_watertight_on_the_sphere() -> None:
    """The sphere's mesh is closed and its vertices lie on |p - c| = r."""
    for sphere in (paper_sphere(), SURFACES["sphere_inside"]):
        m = sphere.mesh()
        assert len(m.vertices) > 100 and m.is_watertight
        d = np.linalg.norm(m.vertices - np.array([H_, K_, L_]), axis=1)
        np.testing.assert_allclose(d, R_, atol=1e-12)


@pytest.mark.parametrize("plate", [concave_slope(), convex_slope()], ids=["concave", "convex"])
def test_curved_plate_mesh_lies_on_the_plate(plate: CurvedPlate) -> None:
    """Every vertex of the curved plate's sheet satisfies phi = 0; faces are not degenerate."""
    m = plate.mesh()
    assert len(m.vertices) > 0 and len(m.faces) > 0
    phis = np.array([plate.phi(v) for v in m.vertices])
    assert np.abs(phis).max() < 1e-12
    assert m.area_faces.min() > 0.0
    assert m.is_winding_consistent
    # The sheet deviates from the flat plane at most at its corners, rho = sqrt(2) half:
    # a flat point projected radially sits R (1 - R / sqrt(R^2 + rho^2)) off the plane.
    R, rho = plate.radius, np.sqrt(2.0) * plate.half_size
    flat = plate.flat_model
    heights = np.array([flat.phi(v) for v in m.vertices])
    expected = R * (1.0 - R / np.sqrt(R**2 + rho**2))
    assert np.abs(heights).max() == pytest.approx(expected, rel=1e-9)
    # concave: the sheet rises towards the tool (phi_flat < 0); convex: it falls away
    assert (heights.max() <= 1e-12) if plate.sag > 0 else (heights.min() >= -1e-12)


# --- phi against geometry computed here (not the module's own formulas) ----------------------
def _signed_distance(surface: Surface, p: np.ndarray) -> float:
    """Distance from p to the surface, > 0 inside the material, from the surface's definition."""
    if isinstance(surface, Plane):
        n = np.asarray(surface.normal_vector, dtype=float)
        n = n / np.sqrt(n @ n)
        return float(n @ (p - np.asarray(surface.point)))
    if isinstance(surface, CurvedPlate):  # a sphere through `point`, tangent to the flat plate
        n = np.asarray(surface.normal_vector, dtype=float)
        n = n / np.sqrt(n @ n)
        R = surface.half_size**2 / (2.0 * abs(surface.sag))
        concave = surface.sag > 0  # centre on the free side, tool inside the bowl
        c = np.asarray(surface.point) - (R if concave else -R) * n
        d = float(np.sqrt((p - c) @ (p - c))) - R
        return d if concave else -d
    assert isinstance(surface, Sphere)
    d = float(np.sqrt((p - np.asarray(surface.center)) @ (p - np.asarray(surface.center))))
    return d - surface.radius if surface.side == "inside" else surface.radius - d


def test_phi_is_the_signed_distance_to_first_order(surface: Surface) -> None:
    """phi = delta (1 + s delta / 2R) with delta the signed distance computed here: exactly the
    distance for a plane, eq. (47)'s (|d|^2 - r^2) / 2r = delta + delta^2 / 2r for a sphere
    (s = -1 with the material inside it, as for a convex cap)."""
    for p in _random_points(surface, seed=9, spread=0.05):
        delta = _signed_distance(surface, p)
        if isinstance(surface, Plane):
            expected = delta
        else:
            R = surface.radius
            tool_outside = (isinstance(surface, Sphere) and surface.side == "outside") or (
                isinstance(surface, CurvedPlate) and surface.sag < 0
            )
            expected = delta - delta**2 / (2 * R) if tool_outside else delta + delta**2 / (2 * R)
        assert surface.phi(p) == pytest.approx(expected, rel=1e-9, abs=1e-13), surface.name
