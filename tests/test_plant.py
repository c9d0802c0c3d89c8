"""The constrained plant (sim/engine/plant.py): statics, energy, friction work, contact events, RK4.

Model under test (Appendix B with eqs. 52 and 54):
    (H + D_n^-1 D_j) qdd + C qd + (D + D_n^-1 D_f) qd + g = D_n^-1 D_K V - J^T (J_phix^T lam + f_f)
Every expected value is physics, not a number the plant computed: statics (lam = lam_des when
V = (J^T J_phix^T lam_des + g) / torque_per_volt), conservation of energy, the work of friction,
the geometry of the curved plate, Runge-Kutta's order. Horizons are short to keep the file fast.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.engine.plant import ContactState, Plant, PlantConfig, Sensors
from sim.model.friction import (
    ContactFriction,
    CoulombFriction,
    LuGreFriction,
    NoFriction,
    PaperFriction,
)
from sim.model.robot import A465, Motors
from sim.model.surfaces import (
    Surface,
    concave_slope,
    convex_slope,
    paper_sphere,
    slope_45,
    tangent_frame,
)

Q_INIT_SLOPE = np.array([0.0, 0.8, 0.8, 0.0, 0.6, 0.0])
Q_INIT_SPHERE = np.array([0.0, 1.4, 0.5, 0.0, -1.1, 0.0])
LAM_DES = 10.0  # [N]


# --- fixtures and helpers ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def robot() -> A465:
    """The A465 of Appendix B with Table III motors and Table IV joint friction."""
    return A465()


@pytest.fixture(scope="module")
def lossless_robot() -> A465:
    """The A465 without any joint damping: D = 0, f_m = 0 and K_b = 0 (no back-EMF)."""
    return A465(motors=Motors(f_m=np.zeros(6), K_b=np.zeros(6)), joint_damping=np.zeros(6))


@pytest.fixture(scope="module")
def q_slope(robot: A465) -> np.ndarray:
    """Tool on the slope's centre point, tool z along the normal (into the plate)."""
    s = slope_45()
    return robot.ik(np.array(s.point), tangent_frame(s.n), Q_INIT_SLOPE)


def sphere_point() -> np.ndarray:
    """A point on the near upper side of the paper's sphere: c + r (-cos 40, 0, sin 40)."""
    s = paper_sphere()
    a = math.radians(40.0)
    return np.asarray(s.center) + s.radius * np.array([-math.cos(a), 0.0, math.sin(a)])


@pytest.fixture(scope="module")
def q_sphere(robot: A465) -> np.ndarray:
    """Tool on the sphere, tool z pointing into the sphere (towards its centre)."""
    p = sphere_point()
    return robot.ik(p, tangent_frame(paper_sphere().gradient(p)), Q_INIT_SPHERE)


def pressing_voltage(
    robot: A465, surface: Surface, q: np.ndarray, lam: float, tangential: np.ndarray | None = None
) -> np.ndarray:
    """V = (J^T (J_phix^T lam + [f_t; 0]) + g(q)) / torque_per_volt: statics of eq. (7)."""
    J = robot.jacobian(q)
    p = robot.fk(q)[:3, 3]
    wrench = surface.J_phix(p) * lam
    if tangential is not None:
        wrench[:3] += tangential
    return (J.T @ wrench + robot.gravity(q)) / robot.motors.torque_per_volt


def instant(plant: Plant, V: np.ndarray) -> ContactState:
    """The plant's outputs at its current state under input V (a hold of zero length)."""
    t = plant.t
    s = plant.step(V, 0.0)
    assert plant.t == t
    return s


def full_mass_matrix(robot: A465, q: np.ndarray) -> np.ndarray:
    """H(q) + D_n^-1 D_j (Appendix B)."""
    return robot.mass_matrix(q) + np.diag(robot.motors.reflected_inertia)


# --- statics ----------------------------------------------------------------------------------
@pytest.mark.parametrize("where", ["slope", "sphere"])
def test_static_pressing_holds_still_with_desired_force(
    robot: A465, q_slope: np.ndarray, q_sphere: np.ndarray, where: str
) -> None:
    """Statics of eq. (7): V = (J^T J_phix^T lam_d + g) / k holds the arm still with lam = lam_d."""
    surface, q0 = (slope_45(), q_slope) if where == "slope" else (paper_sphere(), q_sphere)
    assert abs(surface.phi(robot.fk(q0)[:3, 3])) < 1e-12
    V = pressing_voltage(robot, surface, q0, LAM_DES)
    plant = Plant(robot, PlantConfig(surface=surface), q0)
    for _ in range(50):  # 50 ms
        s = plant.step(V, 1e-3)
        assert s.lam == pytest.approx(LAM_DES, rel=1e-6)
    assert np.abs(plant.dq).max() < 1e-9
    assert np.abs(plant.q - q0).max() < 1e-9
    assert abs(s.phi) < 1e-12 and s.in_contact


def test_lambda_is_linear_in_pressing_voltage_and_positive_when_pressing(
    robot: A465, q_slope: np.ndarray
) -> None:
    """lam = lam_d for V = g/k + lam_d u_n (u_n = J^T J_phix^T / k): linear, > 0 when pressing."""
    surface = slope_45()
    V_g = pressing_voltage(robot, surface, q_slope, 0.0)
    u_n = pressing_voltage(robot, surface, q_slope, 1.0) - V_g  # volts per newton
    lams = []
    for lam_d in (-10.0, -2.0, 0.0, 3.0, 10.0, 25.0):
        plant = Plant(robot, PlantConfig(surface=surface), q_slope)
        s = plant.step(V_g + lam_d * u_n, 1e-3)
        lams.append(s.lam)
        assert s.lam == pytest.approx(lam_d, rel=1e-6, abs=1e-9)
        if lam_d > 0:
            assert s.lam > 0.0  # pressing pushes on the surface: lambda > 0
    slope, intercept = np.polyfit([-10, -2, 0, 3, 10, 25], lams, 1)
    assert slope == pytest.approx(1.0, rel=1e-9) and abs(intercept) < 1e-8
    # at any state lam is affine in V (eq. 52): superposition of two arbitrary inputs
    rng = np.random.default_rng(0)
    V1, V2 = rng.normal(scale=2.0, size=(2, 6))
    lam = [
        instant(Plant(robot, PlantConfig(surface=surface), q_slope), V).lam
        for V in (np.zeros(6), V1, V2, V1 + V2)
    ]
    assert lam[3] - lam[0] == pytest.approx((lam[1] - lam[0]) + (lam[2] - lam[0]), rel=1e-9)


# --- energy -----------------------------------------------------------------------------------
@pytest.mark.parametrize("where", ["slope", "sphere"])
def test_frictionless_slide_conserves_energy(
    lossless_robot: A465, q_slope: np.ndarray, q_sphere: np.ndarray, where: str
) -> None:
    """No friction, no damping, V = 0, gravity on: kinetic + potential energy is constant."""
    robot = lossless_robot
    surface, q0 = (slope_45(), q_slope) if where == "slope" else (paper_sphere(), q_sphere)
    p0 = robot.fk(q0)[:3, 3]
    v_t = 0.2 * surface.frame(p0)[:, 1]  # horizontal, along the surface [m/s]
    dq0 = np.linalg.solve(robot.jacobian(q0), np.r_[v_t, 0.0, 0.0, 0.0]).astype(float)  # (3)
    plant = Plant(robot, PlantConfig(surface=surface, friction=NoFriction()), q0, dq0)
    assert abs(plant.state.phi_dot) < 1e-14  # consistent with the constraint (Property 2.1)
    np.testing.assert_allclose(plant.state.pdot, v_t, atol=1e-14)
    E0 = plant.energy()
    drift, max_phi, max_kinetic = 0.0, 0.0, 0.0
    # 1 s on the plane, 0.5 s on the sphere, in 10 ms samples of 100 RK4 steps of 0.1 ms
    for _ in range(100 if where == "slope" else 50):
        s = plant.step(np.zeros(6), 1e-2)
        drift = max(drift, abs(plant.energy() - E0))
        max_phi = max(max_phi, abs(s.phi))
        M = full_mass_matrix(robot, s.q)
        max_kinetic = max(max_kinetic, 0.5 * s.dq @ M @ s.dq)
    assert max_kinetic > 5.0  # the arm really moved: joules exchanged with gravity
    assert drift < 1e-10 * max_kinetic, f"energy drift {drift:.3g} J"  # measured: ~1e-13 relative
    assert max_phi < 1e-6  # the tool stays on the surface (eq. 54 keeps phi at 0)
    # tighter: without the curvature term pdot^T phi'' pdot of eq. (52) the sphere drifts by
    # ~v^2 / (r beta) ~ 1e-6 m
    assert max_phi < 1e-10


FRICTIONS: dict[str, ContactFriction] = {
    "paper": PaperFriction(),
    "coulomb": CoulombFriction(),
    "coulomb_smooth": CoulombFriction(v_smooth=1e-3, name="coulomb_smooth"),
    "lugre": LuGreFriction(),
}


@pytest.mark.parametrize("name", ["none", *FRICTIONS])
def test_friction_dissipates_its_power(
    lossless_robot: A465, q_slope: np.ndarray, name: str
) -> None:
    """Energy balance: E(0) - E(t) = int f_f . v dt > 0 (the surface pushes with -f_f)."""
    robot, surface = lossless_robot, slope_45()
    friction = FRICTIONS.get(name, NoFriction())
    F = tangent_frame(surface.n)
    push = 30.0 * (F[:, 0] + F[:, 1]) / math.sqrt(2.0)  # [N] up and across the slope
    V = pressing_voltage(robot, surface, q_slope, 20.0, tangential=push)
    k = robot.motors.torque_per_volt
    plant = Plant(robot, PlantConfig(surface=surface, friction=friction), q_slope)

    def total_energy() -> float:
        # a constant V is a constant joint torque k V: its potential is -k V . q
        return plant.energy() - float((k * V) @ plant.q)

    T = 1e-3
    s = instant(plant, V)
    energies, powers = [total_energy()], [float(s.f_f @ s.pdot + s.lam * s.phi_dot)]
    for _ in range(200):  # 0.2 s
        s = plant.step(V, T)
        energies.append(total_energy())
        # friction power, plus the (tiny) work of the constraint force on phi_dot (eq. 54)
        powers.append(float(s.f_f @ s.pdot + s.lam * s.phi_dot))
    assert np.linalg.norm(s.pdot) > 0.1  # it slid
    dissipated = energies[0] - energies[-1]
    work = float(np.trapezoid(powers, dx=T))
    if name == "none":
        assert abs(dissipated) < 1e-9 and abs(work) < 1e-9
        return
    assert work > 0.01  # [J] friction took energy out ...
    assert np.all(np.diff(energies) < 1e-12)  # ... all the time
    assert dissipated == pytest.approx(work, rel=1e-3)  # a sign error would give -work


# --- Experiment 5: curved plate against its flat model ----------------------------------------
@pytest.mark.parametrize("plate", [concave_slope(), convex_slope()], ids=["concave", "convex"])
def test_curved_plate_differs_from_flat_model(robot: A465, plate: Surface) -> None:
    """Same configuration and voltage: phi and lambda differ off-centre (Experiment 5)."""
    flat = plate.flat_model  # type: ignore[attr-defined]
    n = np.asarray(flat.n)
    t2 = tangent_frame(n)[:, 1]  # horizontal, along the plate
    R, d = plate.radius, 0.2  # type: ignore[attr-defined]
    centre = np.asarray(flat.point)

    # at the centre the two are indistinguishable (tangent plane, and curvature needs motion)
    q_c = robot.ik(centre, tangent_frame(n), Q_INIT_SLOPE)
    V_c = pressing_voltage(robot, flat, q_c, LAM_DES)
    s_flat = Plant(robot, PlantConfig(surface=flat), q_c).step(V_c, 1e-3)
    s_curved = Plant(robot, PlantConfig(surface=plate), q_c).step(V_c, 1e-3)
    assert s_curved.lam == pytest.approx(s_flat.lam, rel=1e-9)
    assert s_curved.phi == pytest.approx(s_flat.phi, abs=1e-12)

    # 0.2 m across the slope: on the flat model, but off the true plate by d^2 / (2R)
    q = robot.ik(centre + d * t2, tangent_frame(n), Q_INIT_SLOPE)
    V = pressing_voltage(robot, flat, q, LAM_DES)
    flat_plant = Plant(robot, PlantConfig(surface=flat), q)
    for _ in range(10):
        s_flat = flat_plant.step(V, 1e-3)
    assert s_flat.lam == pytest.approx(LAM_DES, rel=1e-6) and abs(s_flat.phi) < 1e-12

    s = instant(Plant(robot, PlantConfig(surface=plate), q), V)
    concave = plate.sag > 0  # type: ignore[attr-defined]
    assert s.phi == pytest.approx((1 if concave else -1) * d**2 / (2 * R), rel=1e-8)
    # eq. (52) with (54) at rest: lam = (A M^-1 A^T)^-1 (beta phi + A M^-1 J^T J_phix_flat^T lam_d)
    Jv = robot.jacobian(q)[:3]
    Minv = np.linalg.inv(full_mass_matrix(robot, q))
    A = plate.gradient(s.p) @ Jv
    expected = (22500.0 * s.phi + A @ Minv @ Jv.T @ n * LAM_DES) / (A @ Minv @ A)
    assert s.lam == pytest.approx(expected, rel=1e-6)
    # concave: the tool sits 1.9 mm inside the plate, which pushes back far harder than 10 N;
    # convex: the tool hangs above the plate and the bilateral constraint pulls it down
    assert (s.lam > LAM_DES + 100.0) if concave else (s.lam < LAM_DES - 100.0)


# --- unilateral contact -----------------------------------------------------------------------
def test_unilateral_contact_lifts_off_and_touches_down(robot: A465, q_slope: np.ndarray) -> None:
    """Unilateral contact: lam >= 0; a pulling voltage lifts off (phi < 0), pressing lands again."""
    surface = slope_45()
    cfg = PlantConfig(surface=surface, contact="unilateral")
    plant = Plant(robot, cfg, q_slope)
    press = pressing_voltage(robot, surface, q_slope, LAM_DES)
    for _ in range(10):
        s = plant.step(press, 1e-3)
    assert plant.events == [] and s.in_contact and s.lam == pytest.approx(LAM_DES, rel=1e-6)

    # the same pull held bilaterally just pulls on the surface: lam = -lam_d
    bilateral = Plant(robot, PlantConfig(surface=surface), q_slope)
    pull = pressing_voltage(robot, surface, q_slope, -LAM_DES)
    assert bilateral.step(pull, 1e-3).lam == pytest.approx(-LAM_DES, rel=1e-6)

    t_pull = plant.t
    phis = []
    for _ in range(30):
        s = plant.step(pull, 1e-3)
        assert s.lam == 0.0 and not s.in_contact
        phis.append(s.phi)
    assert [e.kind for e in plant.events] == ["lift_off"]
    assert t_pull < plant.events[0].t <= t_pull + cfg.max_step + 1e-12
    assert plant.events[0].lam < 0.0  # it lifted off because the contact would have pulled
    assert phis[0] < 0.0 and np.all(np.diff(phis) < 0.0)  # moving away, free side

    for _ in range(200):  # press again with a pressing voltage computed at the current q
        s = plant.step(pressing_voltage(robot, surface, plant.q, LAM_DES), 1e-3)
    assert [e.kind for e in plant.events] == ["lift_off", "touch_down"]
    assert s.in_contact and s.lam == pytest.approx(LAM_DES, rel=1e-3) and abs(s.phi) < 1e-8


def test_unilateral_contact_never_pulls_at_a_sample() -> None:
    """exp4 with ref. [10]'s observer makes the tool chatter on the sphere (lift-offs and
    touch-downs every few ms): on a one-sided contact no sample records a pulling lambda.
    A tool that reaches phi = 0 while eq. (52) would pull (lambda < 0) leaves by itself and
    stays free; touching down there, as the plant did before, recorded -84 N at t = 1.67 s."""
    from sim.engine.runner import run

    trace = run("exp4", controller="ref10", contact="unilateral")
    kinds = [e.kind for e in trace.events]
    assert kinds.count("lift_off") >= 3 and "touch_down" in kinds  # it really chatters
    assert trace.data["lambda"].min() >= 0.0


# --- numerical convergence of the RK4 integration ---------------------------------------------
def _press_and_slide(
    robot: A465, q0: np.ndarray, T: float, max_step: float, integrator: str = "rk4"
) -> np.ndarray:
    """0.2 s of pressing (10 N) while pushing a 2 Hz, 150 N tangential force; V from samples."""
    surface = slope_45()
    F = tangent_frame(surface.n)
    u = (F[:, 0] + F[:, 1]) / math.sqrt(2.0)
    config = PlantConfig(surface=surface, max_step=max_step, integrator=integrator)  # type: ignore[arg-type]
    plant = Plant(robot, config, q0)
    for _ in range(round(0.2 / T)):
        s = plant.state  # the sample: V is computed from it and held for T (zero-order hold)
        f_t = 150.0 * math.cos(2 * math.pi * 2.0 * s.t) * u
        plant.step(pressing_voltage(robot, surface, s.q, LAM_DES, tangential=f_t), T)
    return plant.q.copy()


@pytest.mark.parametrize("T", [1e-2, 1e-4], ids=["T=10ms", "T=0.1ms"])
def test_rk4_converges_when_halving_max_step(robot: A465, q_slope: np.ndarray, T: float) -> None:
    """Halving the RK4 step shrinks the change of q(0.2 s) ~16x per halving (4th order).

    Measured (max |q(h) - q(h/2)| [rad] after 0.2 s of pressing + sliding on slope_45):
      T = 10 ms:  h = 5 ms: nan (RK4 unstable: the motors' damping is stiff), 2.5 ms: 4.8e-8,
                  1.25 ms: 4.3e-10, 0.625 ms: 2.3e-11, 0.3125 ms: 1.3e-12, 0.156 ms: 7.8e-14,
                  0.078 ms: 4.7e-15 (round-off). Largest max_step with change < 1e-9 rad: 1.25 ms
                  (8 RK4 steps per sample); the default 0.1 ms is ~1e-13 rad from converged.
      T = 0.1 ms: h = 0.2 ms and 0.1 ms: identical (one step per sample either way), 0.1 ms:
                  2.0e-13, 0.05 ms: 1.2e-14. Largest max_step with change < 1e-9 rad: 0.1 ms = T
                  (one RK4 step per sample; any max_step >= T is the same).
    """
    steps = [T / 2**i for i in range(1, 9)] if T > 1e-3 else [2 * T, T, T / 2, T / 4]
    q_end = [_press_and_slide(robot, q_slope, T, h) for h in steps]
    changes = [float(np.abs(a - b).max()) for a, b in zip(q_end[:-1], q_end[1:], strict=True)]
    print(f"\nT = {T * 1e3:g} ms: max_step [ms] -> max |q(h) - q(h/2)| [rad] after 0.2 s")
    for h, c in zip(steps, changes, strict=False):
        print(f"  {h * 1e3:9.5f}  {c:9.2e}")
    converged = [h for h, c in zip(steps, changes, strict=False) if c < 1e-9]
    largest = max(converged)
    effective = min(largest, T)  # max_step >= T all mean one RK4 step per sample
    print(f"  largest max_step with change < 1e-9 rad: {effective * 1e3:g} ms")
    # once converged, it stays converged for every smaller step
    assert all(c < 1e-9 for h, c in zip(steps, changes, strict=False) if h <= largest)
    if T > 1e-3:
        assert largest >= 6.25e-4  # measured: 1.25 ms
        assert not changes[0] < 1e-3  # h = T/2 = 5 ms: RK4 unstable (nan) with this damping
        # 4th order: each halving divides the change by ~16 while above round-off
        for c, c_next in zip(changes[:-1], changes[1:], strict=True):
            if 1e-13 < c_next and c < 1e-6:
                assert c / c_next > 10.0, f"ratio {c / c_next:.3g} at change {c:.3g}"
    else:
        assert changes[0] == 0.0  # max_step = 2T and T: both one step per sample
        assert largest == 2 * T and changes[1] < 1e-12
    assert changes[-1] < 1e-12  # the default max_step = 0.1 ms is converged in both cases


# --- sensors ----------------------------------------------------------------------------------
def test_encoder_quantisation(robot: A465, q_slope: np.ndarray) -> None:
    """Encoders report q rounded to a multiple of the resolution, within half a count."""
    res = 2 * math.pi / 4096
    surface = slope_45()
    plant = Plant(
        robot, PlantConfig(surface=surface, sensors=Sensors(encoder_resolution=res)), q_slope
    )
    q_meas, lam = plant.measure(1e-3)
    counts = q_meas / res
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert np.all(np.abs(q_meas - q_slope) <= res / 2 + 1e-15)
    assert np.abs(q_meas - q_slope).max() > 0.0  # the quantisation is visible
    ideal = Plant(robot, PlantConfig(surface=surface), q_slope)
    np.testing.assert_array_equal(ideal.measure(1e-3)[0], q_slope)  # ideal: exact


def test_force_noise_is_seeded_and_has_its_standard_deviation(
    robot: A465, q_slope: np.ndarray
) -> None:
    """White noise on lambda: same seed, same sequence; std = force_noise; mean = true lambda."""
    surface = slope_45()
    V = pressing_voltage(robot, surface, q_slope, LAM_DES)

    def readings(seed: int, n: int = 4000) -> np.ndarray:
        cfg = PlantConfig(surface=surface, sensors=Sensors(force_noise=0.5, seed=seed))
        plant = Plant(robot, cfg, q_slope)
        plant.step(V, 1e-3)
        return np.array([plant.measure(1e-3)[1] for _ in range(n)])

    a, b, c = readings(7), readings(7), readings(8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    err = a - LAM_DES
    assert np.std(err) == pytest.approx(0.5, rel=0.05)  # 4000 samples: ~1% sampling error
    assert abs(np.mean(err)) < 4 * 0.5 / math.sqrt(len(a))


def test_force_filter_step_response(robot: A465, q_slope: np.ndarray) -> None:
    """First-order low-pass step response: y(nT) = lam_b + (lam_a - lam_b) exp(-nT / tau)."""
    surface = slope_45()
    tau, T = 0.02, 1e-3
    cfg = PlantConfig(surface=surface, sensors=Sensors(force_filter=tau))
    plant = Plant(robot, cfg, q_slope)
    lam_a, lam_b = 5.0, 15.0
    plant.step(pressing_voltage(robot, surface, q_slope, lam_a), T)
    assert plant.measure(T)[1] == pytest.approx(lam_a, rel=1e-6)  # starts at the first reading
    V_b = pressing_voltage(robot, surface, q_slope, lam_b)
    for n in range(1, 101):
        s = plant.step(V_b, T)  # statics: lambda jumps to lam_b and stays there
        assert s.lam == pytest.approx(lam_b, rel=1e-6)
        y = plant.measure(T)[1]
        expected = lam_b + (lam_a - lam_b) * math.exp(-n * T / tau)
        assert y == pytest.approx(expected, rel=1e-6)
    assert y == pytest.approx(lam_b + (lam_a - lam_b) * math.exp(-5.0), rel=1e-6)  # 5 tau


def test_lugre_sliding_start_keeps_the_constraint() -> None:
    """Eq. (54) holds while LuGre friction breaks away: no inconsistent lambda (Painleve)."""
    robot, s = A465(), slope_45()
    F = tangent_frame(s.n)
    q0 = robot.ik(np.array(s.point), F, np.array([0, 0.8, 0.8, 0, 0.6, 0]))
    J = robot.jacobian(q0)
    V = (J.T @ np.r_[20.0 * s.n, 0, 0, 0] + robot.gravity(q0)) / robot.motors.torque_per_volt
    dq0 = np.linalg.solve(J, np.r_[0.2 * (F[:, 0] + F[:, 1]) / np.sqrt(2), 0, 0, 0])
    plant = Plant(robot, PlantConfig(surface=s, friction=LuGreFriction()), q0, dq0)
    worst = 0.0
    for _ in range(100):
        st = plant.step(V, 1e-5)
        acc = robot.jacobian(st.q)[:3] @ st.qdd + robot.tool_acceleration_bias(st.q, st.dq)[:3]
        worst = max(worst, abs(s.n @ acc + 300.0 * st.phi_dot + 22500.0 * st.phi))
        assert np.linalg.norm(st.f_f) <= 0.61 * abs(st.lam) * 1.05  # never above mu_s |lambda|
    assert worst < 1e-9


def test_lugre_bristle_state_follows_its_ode_in_the_plant(robot: A465) -> None:
    """A slow slide from rest of the bristles (w = 0, dw/dt != 0 throughout): at every sample
    the plant's friction force and its bristle state w obey ref. [8] written out here,

        dw/dt = v_t - sigma0 |v_t| w_t / g(|v_t|),  g = mu_c + (mu_s - mu_c) exp(-(|v_t|/v_s)^2)
        f_f   = |lambda| (sigma0 w_t + sigma1 exp(-(|v_t|/v_d)^2) dw_t/dt) + sigma2 v_t,

    and w(t_k+1) - w(t_k) is the trapezoid of that dw/dt over the sample, from the plant's v_t
    at the two ends (measured: within 1.1e-4 of the increment; the trapezoid misses the
    curvature of v_t(t) in the first samples, where the motors' fast modes settle). Sliding at
    0.5 mm/s and slowing (below v_d = 1 mm/s), the damping term is a sizeable part of the force:
    dropping it, or a slip in the integration of w, fails here."""
    model = LuGreFriction(sigma2=0.3)
    s = slope_45()
    F = tangent_frame(s.n)
    q0 = robot.ik(np.array(s.point), F, Q_INIT_SLOPE)
    J = robot.jacobian(q0)
    V = (J.T @ np.r_[20.0 * s.n, 0, 0, 0] + robot.gravity(q0)) / robot.motors.torque_per_volt
    dq0 = np.linalg.solve(J, np.r_[5e-4 * (F[:, 0] + F[:, 1]) / np.sqrt(2), 0, 0, 0])
    plant = Plant(robot, PlantConfig(surface=s, friction=model), q0, dq0)
    n = s.n / np.linalg.norm(s.n)

    def ode(v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float]:
        vt, wt = v - (v @ n) * n, w - (w @ n) * n
        sp = float(np.linalg.norm(vt))
        g = model.mu_c + (model.mu_s - model.mu_c) * math.exp(-((sp / model.v_s) ** 2))
        return vt - model.sigma0 * sp * wt / g, model.sigma1 * math.exp(-((sp / model.v_d) ** 2))

    T = 1e-4
    st = instant(plant, V)
    w, (dw, _) = plant.w, ode(st.pdot, plant.w)
    np.testing.assert_array_equal(w, 0.0)
    damping_share = []
    for _ in range(100):  # 10 ms
        st = plant.step(V, T)
        w_next = plant.w
        dw_next, s1 = ode(st.pdot, w_next)
        vt = st.pdot - (st.pdot @ n) * n
        expected = abs(st.lam) * (model.sigma0 * w_next + s1 * dw_next) + model.sigma2 * vt
        np.testing.assert_allclose(st.f_f, expected, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(w_next - w, T / 2 * (dw + dw_next), rtol=1e-3, atol=1e-14)
        damping_share.append(abs(st.lam) * s1 * np.linalg.norm(dw_next) / np.linalg.norm(expected))
        w, dw = w_next, dw_next
    assert 1e-4 < np.linalg.norm(st.pdot) < 5e-4  # still sliding, slowly (measured 0.27 mm/s)
    assert min(damping_share) > 0.3, min(damping_share)  # measured: 0.99 falling to 0.42


def test_rk4_at_the_presets_step_is_within_its_stated_accuracy(
    robot: A465, q_slope: np.ndarray
) -> None:
    """The Section 4 presets' max_step = 1 ms (10 RK4 steps per 10 ms sample) leaves q(0.2 s)
    within 1e-8 rad of a 16 times finer solution, and the error falls ~16x per halving
    (fourth order): error(h) / error(h / 2) between 12 and 20."""
    T = 1e-2
    fine = _press_and_slide(robot, q_slope, T, 1e-3 / 16)
    err = [float(np.abs(_press_and_slide(robot, q_slope, T, h) - fine).max()) for h in (1e-3, 5e-4)]
    assert err[0] < 1e-8, err
    assert 12.0 < err[0] / err[1] < 20.0, err


# --- the cheaper integrator: Adams-Bashforth 2 (sec5) -----------------------------------------
def test_ab2_is_second_order(robot: A465, q_slope: np.ndarray) -> None:
    """Adams-Bashforth 2 with the history's slope recomputed for the held V converges at second
    order: against a fine RK4 solution, halving the step divides the error of q(0.2 s) by ~4
    (between 3 and 5), at T = 1 ms and steps of 0.5, 0.25 and 0.125 ms."""
    T = 1e-3
    fine = _press_and_slide(robot, q_slope, T, T / 16)
    err = [
        float(np.abs(_press_and_slide(robot, q_slope, T, h, "ab2") - fine).max())
        for h in (T / 2, T / 4, T / 8)
    ]
    assert err[0] < 1e-5, err
    for a, b in zip(err[:-1], err[1:], strict=True):
        assert 3.0 < a / b < 5.0, err


def _window_means(x: np.ndarray, m: int) -> np.ndarray:
    n = len(x) // m * m
    return x[:n].reshape(-1, m).mean(axis=1)


def test_sec5s_integrator_is_within_the_papers_resolution() -> None:
    """sec5 closed loop, 0.5 s: the preset's integrator (Adams-Bashforth 2, one step of 0.1 ms
    per sample) against Runge-Kutta 4 at max_step / 16.

    Tolerances from the paper's resolution: its finest force figure is the residual of about
    0.1 N of Fig. 21(b), so lambda, as a figure shows it (means over 10 ms, 100 samples), must
    agree within a tenth of that, 0.01 N; Fig. 19's position errors are read in tenths of a
    millimetre, so p within 1 um. Sample by sample lambda differs more, for any integrator:
    sign(s1) of eq. (31) makes V chatter from one sample to the next and lambda follows V at
    once (eq. 52), so a round-off moves single samples by up to about 0.6 N (measured the same
    for RK4 at 0.1 ms against the finer RK4). Measured: 10 ms means 9.0e-4 N over 0.5 s, 4.4e-3
    N over 1 s (RK4 at 0.1 ms: 3.6e-3 N), p 6.0e-8 m (RK4: 1.1e-8 m), q 5.8e-7 rad (RK4:
    2.8e-8 rad).
    """
    from sim.engine.runner import run
    from sim.experiments import get_preset

    preset = get_preset("sec5")
    assert preset.integrator == "ab2" and preset.max_step == preset.T
    fine = run("sec5", duration=0.5, integrator="rk4", max_step=preset.max_step / 16)
    chosen = run("sec5", duration=0.5)
    assert fine.status == chosen.status == "finished"
    d_lam = _window_means(chosen.data["lambda"] - fine.data["lambda"], 100)
    d_p = np.linalg.norm(chosen.data["p"] - fine.data["p"], axis=1)
    print(f"\nmax |10 ms mean of d lambda| {np.abs(d_lam).max():.2e} N, max |dp| {d_p.max():.2e} m")
    assert np.abs(d_lam).max() < 0.01
    assert d_p.max() < 1e-6


def test_ab2_at_1ms_is_not_chosen() -> None:
    """At the sweep's 1 ms step Adams-Bashforth 2 is off by far more than the paper's resolution
    (sec5 at T = 10 ms, 0.3 s: measured 0.37 N and 5 um), so the sweep uses it only at steps up
    to AB2_MAX_STEP = 0.1 ms and Runge-Kutta 4 above."""
    from sim.engine.plant import AB2_MAX_STEP
    from sim.engine.runner import run
    from sim.study.sweep import gain_overrides, rule_gains

    g = gain_overrides(rule_gains(1e-2))
    fine = run("sec5", T=1e-2, max_step=1e-3 / 16, integrator="rk4", duration=0.3, **g)
    ab2 = run("sec5", T=1e-2, max_step=1e-3, integrator="ab2", duration=0.3, **g)
    rk4 = run("sec5", T=1e-2, max_step=1e-3, integrator="rk4", duration=0.3, **g)
    assert AB2_MAX_STEP < 1e-3
    err_ab2 = np.abs(ab2.data["lambda"] - fine.data["lambda"]).max()
    err_rk4 = np.abs(rk4.data["lambda"] - fine.data["lambda"]).max()
    assert err_ab2 > 0.01 > err_rk4, (err_ab2, err_rk4)
