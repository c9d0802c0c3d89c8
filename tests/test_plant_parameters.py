"""The plant's parameter sets (printed, plausible), their physical checks, and the start at rest.

docs/plant_parameters.md argues each rule; sim.model.plausibility computes them. The printed
set must fail exactly the rules the doc reports (wrist motors 4 and 5; 17 of the 18 link
moments exceed what a body of the link's mass and size can have) and the plausible set pass
them all. The controller must not see which set the plant runs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import spec
from sim.engine.loop import Engine
from sim.engine.runner import run
from sim.experiments import PresetError, get_preset, with_overrides
from sim.model.plausibility import MASSES, inertia_bounds, link_rules, motor_figures, motor_rules
from sim.model.robot import (
    A465,
    INERTIAS_PLAUSIBLE,
    INERTIAS_PRINTED,
    PLANT_SETS,
    PlantParametersError,
    plant_parameters,
)
from sim.study.metrics import run_metrics as metrics

SECTION4 = ("exp1", "exp2", "exp3", "exp4", "exp5")
Q_TEST = np.random.default_rng(7).uniform(-np.pi, np.pi, (10, 6))


# --- the two sets in the pinocchio model ---------------------------------------------------------
def test_printed_set_is_the_urdf() -> None:
    """A465() is Appendix B as printed: the URDF's inertias are Table IV's, to the last digit."""
    robot = A465()
    assert robot.parameters.name == "printed"
    np.testing.assert_allclose(robot.link_inertias(), INERTIAS_PRINTED, rtol=0, atol=1e-15)


def test_plausible_set_changes_only_inertias_and_wrist_friction() -> None:
    printed, plausible = A465(), A465(parameters="plausible")
    np.testing.assert_allclose(plausible.link_inertias(), INERTIAS_PLAUSIBLE, atol=1e-15)
    for i in range(1, 7):  # masses and centres of mass are Table IV's in both
        assert plausible.model.inertias[i].mass == printed.model.inertias[i].mass
        np.testing.assert_allclose(
            plausible.model.inertias[i].lever, printed.model.inertias[i].lever, atol=1e-15
        )
    for q in Q_TEST:  # so gravity (Appendix B's g(q)) is the same, H is not
        np.testing.assert_allclose(plausible.gravity(q), printed.gravity(q), atol=1e-12)
        np.testing.assert_allclose(plausible.fk(q), printed.fk(q), atol=1e-15)
    assert not np.allclose(plausible.mass_matrix(Q_TEST[0]), printed.mass_matrix(Q_TEST[0]))
    # wrist rotor friction: 0.02234 -> 2.234e-5 on motors 4 and 5 only
    d = printed.motors.f_m - plausible.motors.f_m
    np.testing.assert_allclose(d, [0, 0, 0, 0.02234 - 2.234e-5, 0.02234 - 2.234e-5, 0], atol=1e-15)
    # r^2 (f_m + K_a K_b / R_a) + d_ii at joint 4: 101^2 (2.234e-5 + 0.053 * 0.0534 / 2.7) + 1.8
    assert plausible.viscous[3] == pytest.approx(101**2 * (2.234e-5 + 0.053 * 0.0534 / 2.7) + 1.8)


def test_plausible_mass_matrix_is_a_mass_matrix() -> None:
    """H(q) of the plausible set is symmetric positive definite (a rigid body's kinetic energy)."""
    robot = A465(parameters="plausible")
    for q in Q_TEST:
        H = robot.mass_matrix(q)
        np.testing.assert_allclose(H, H.T, atol=1e-14)
        assert np.linalg.eigvalsh(H).min() > 0.0


def test_unknown_set_is_refused_by_name() -> None:
    with pytest.raises(PlantParametersError, match="unknown plant 'nominal'.*printed, plausible"):
        plant_parameters("nominal")
    with pytest.raises(
        PresetError, match="plant = 'nominal' is not allowed: one of printed, plausible"
    ):
        with_overrides(get_preset("exp1"), {"plant": "nominal"})
    assert with_overrides(get_preset("exp1"), {"plant": "printed"}).plant == "printed"


def test_plant_and_start_are_settings_of_the_run_model() -> None:
    """plant and start are entries of sim.spec.SETTINGS (so --set, the API, lessons and the
    worker's ChangeSettings take them): choices named, refused by name, and a change restarts."""
    exp1 = get_preset("exp1")
    assert spec.PLANT_SETS == tuple(PLANT_SETS) == ("printed", "plausible")
    for name, choices in (("plant", spec.PLANT_SETS), ("start", ("rest", "zero"))):
        setting = spec.SETTINGS[name]
        assert setting.kind == "choice" and setting.choices == choices and setting.restart
    with pytest.raises(PresetError, match="start = 'sitting' is not allowed: one of rest, zero"):
        with_overrides(exp1, {"start": "sitting"})
    changed = with_overrides(exp1, {"plant": "printed", "start": "zero"})
    assert (changed.plant, changed.start) == ("printed", "zero")
    assert spec.diff(exp1, changed) == {
        "plant": ("plausible", "printed"),
        "start": ("rest", "zero"),
    }
    assert sorted(spec.restarts(exp1, changed)) == ["plant", "start"]
    assert spec.from_json(spec.to_json(changed)) == changed


# --- the physical rules -------------------------------------------------------------------------
def test_motor_figures_by_hand() -> None:
    """Motor 4 as printed at 24 V, worked out by hand (docs/plant_parameters.md section 2)."""
    f = motor_figures(PLANT_SETS["printed"])[3]
    den = 0.053 * 0.0534 + 2.7 * 0.02234
    assert f.no_load_speed == pytest.approx(0.053 * 24 / den)  # 20.1 rad/s
    assert f.joint_speed == pytest.approx(0.053 * 24 / den / 101)  # 0.20 rad/s
    assert f.stall_torque == pytest.approx(0.053 * 24 / 2.7)
    assert f.current_ratio == pytest.approx(2.7 * 0.02234 / den)  # 0.955
    assert f.tau_m == pytest.approx(4.9e-6 * 2.7 / den)  # 0.21 ms


def test_motor_figures_obey_the_energy_balance() -> None:
    """At the no-load speed the electrical power is the copper loss plus the back-EMF power,
    V i_0 = R_a i_0^2 + K_b w_0 i_0, and the motor torque carries the friction, K_a i_0 =
    f_m w_0: so V i_0 = R_a i_0^2 + (K_b / K_a) f_m w_0^2 (an independent check)."""
    for params in PLANT_SETS.values():
        m = params.motors
        for i, f in enumerate(motor_figures(params, voltage=24.0)):
            i0 = f.current_ratio * f.stall_current
            lhs = 24.0 * i0
            rhs = m.R_a[i] * i0**2 + m.K_b[i] / m.K_a[i] * m.f_m[i] * f.no_load_speed**2
            assert lhs == pytest.approx(rhs, rel=1e-9)


def test_printed_wrist_motors_fail_and_plausible_pass() -> None:
    printed, plausible = motor_rules(PLANT_SETS["printed"]), motor_rules(PLANT_SETS["plausible"])
    for i in (0, 1, 2, 5):
        assert all(printed[i].values()), (i + 1, printed[i])
    for i in (3, 4):
        assert printed[i] == {"ka_kb": True, "efficiency": False, "tau_m": False, "speed": False}
    assert all(all(r.values()) for r in plausible)


def test_inertia_bound_is_popoviciu() -> None:
    """The bound holds for the extreme body (all mass at two opposite corners) and is reached."""
    env = ((-0.1, -0.2, -0.3), (0.1, 0.2, 0.3))
    pts = np.array([[-0.1, -0.2, -0.3], [0.1, 0.2, 0.3]])
    m = 2.0
    X = pts - pts.mean(0)
    Ixx = m * np.mean(X[:, 1] ** 2 + X[:, 2] ** 2)
    assert Ixx == pytest.approx(inertia_bounds(m, env)[0])
    rng = np.random.default_rng(3)  # any body inside the box stays below
    for _ in range(20):
        P = rng.uniform(env[0], env[1], (50, 3))
        X = P - P.mean(0)
        inertia = m * np.array([np.mean(X[:, 1] ** 2 + X[:, 2] ** 2),
                                np.mean(X[:, 0] ** 2 + X[:, 2] ** 2),
                                np.mean(X[:, 0] ** 2 + X[:, 1] ** 2)])  # fmt: skip
        assert np.all(inertia <= np.array(inertia_bounds(m, env)))


def test_printed_link_inertias_exceed_their_bodies_and_plausible_do_not() -> None:
    printed, plausible = link_rules(PLANT_SETS["printed"]), link_rules(PLANT_SETS["plausible"])
    assert all(r["triangle"] for r in printed) and all(r["triangle"] for r in plausible)
    beyond = [
        (i + 1, k + 1) for i, r in enumerate(printed) for k, w in enumerate(r["within"]) if not w
    ]  # type: ignore[arg-type]
    assert len(beyond) == 17 and (2, 3) not in beyond, beyond  # only I_233 = 0.75 fits
    assert all(all(r["within"]) for r in plausible)  # type: ignore[arg-type]
    assert len(MASSES) == 6


# --- the controller never sees the set ---------------------------------------------------------
def test_controller_knows_the_printed_robot_whatever_the_plant() -> None:
    engine = Engine(get_preset("exp2"))
    assert get_preset("exp2").plant == "plausible"
    assert engine.plant_robot.parameters.name == "plausible"
    assert engine.robot.parameters.name == "printed"
    # the one motor term of the control law, D_K^-1 D_n, is the same in every set
    for params in PLANT_SETS.values():
        np.testing.assert_array_equal(
            params.motors.volt_per_torque, PLANT_SETS["printed"].motors.volt_per_torque
        )
    np.testing.assert_array_equal(
        engine.chain.volt_per_torque, PLANT_SETS["printed"].motors.volt_per_torque
    )
    # the controller holds the kinematics only: no mass, inertia or armature of either set
    crob = engine._crob
    assert not crob.mass.any() and not crob.Ic.any() and not crob.armature.any()
    assert np.abs(engine.plant_chain.params().Ic).max() > 0.0


# --- the start of a run -------------------------------------------------------------------------
@pytest.mark.parametrize("name", SECTION4)
def test_section4_runs_start_at_rest_with_the_desired_force(name: str) -> None:
    """lambda(0) = lambda_d(0) to 1e-6 N, and the arm stays at rest over the first sample (the
    holding input is an equilibrium: |q(T) - q(0)| < 1e-6 rad)."""
    tr = run(name, duration=0.05)
    d = tr.data
    assert tr.status == "finished"
    assert abs(d["lambda"][0] - d["lambda_d"][0]) < 1e-6, d["lambda"][0]
    assert np.abs(d["q"][1] - d["q"][0]).max() < 1e-6
    # sigma(0) makes the first output V_hold; exp5 then reacts to its initial error, the tool on
    # the dish and 0p_d on the flat model (3.8 mm at A on the 10 mm dish): the first reaction
    # stays under 30 mV per mm of that mismatch (until issue 15: 0.05 V for the 3 mm dish's
    # 1.15 mm; measured 0.09 V for 3.8 mm)
    p5 = get_preset("exp5")
    mismatch = abs(p5.surface.phi(p5.task.position(0.0)[0]))  # [m]
    atol = 30.0 * mismatch if name == "exp5" else 1e-6
    np.testing.assert_allclose(d["V"][1], d["V"][0], atol=atol)


def test_holding_input_is_an_equilibrium_of_the_plant() -> None:
    """At t = 0 the plant's own joint accelerations vanish under the held V (eq. 52 in
    equilibrium), and the zero start drops the arm onto the surface (lambda(0) >> lambda_d)."""
    state = Engine(get_preset("exp1")).plant_state()
    assert np.abs(state.qdd).max() < 1e-9
    assert state.lam == pytest.approx(20.0, abs=1e-9)
    zero = Engine(with_overrides(get_preset("exp1"), {"start": "zero"}))
    assert zero.plant_state().lam > 100.0


# --- the printed gains on the plausible plant -------------------------------------------------
@pytest.mark.parametrize("name", SECTION4)
def test_printed_gains_track_on_the_plausible_plant_short(name: str) -> None:
    tr = run(name, duration=2.0)
    assert get_preset(name).gain_set == "paper" and tr.status == "finished"
    m = metrics(tr)
    # sim.study.metrics' units: mm and N
    assert m["max_position_error_settled"] < 10.0 and m["max_force_error"] < 10.0


@pytest.mark.slow
@pytest.mark.parametrize("name", SECTION4)
def test_printed_gains_finish_on_the_plausible_plant(name: str) -> None:
    tr = run(name)
    assert tr.status == "finished"
    m = metrics(tr)
    assert m["max_position_error_settled"] < 10.0 and m["max_force_error"] < 15.0  # mm, N


# --- the circle of Experiments 1 and 2 ----------------------------------------------------------
def test_circle_extremes_at_6_and_9_s() -> None:
    """The circle's horizontal extremes (along the plane's horizontal tangent t2) are passed at
    t = 6 s and 9 s, 2 s and 5 s after B (Section 4.1)."""
    task = get_preset("exp2").task
    t2 = task._frame[:, 1]
    ts = np.arange(4.0, 10.0 + 1e-9, 0.001)
    h = np.array([task.position(t)[0] @ t2 for t in ts])
    assert ts[np.argmax(h)] == pytest.approx(6.0, abs=1e-3) or ts[np.argmin(h)] == pytest.approx(
        6.0, abs=1e-3
    )
    assert {round(float(ts[np.argmax(h)]), 2), round(float(ts[np.argmin(h)]), 2)} == {6.0, 9.0}
    # the velocity at B (t = 4 s) is mostly horizontal: the paper's y error jumps there
    _, dp = task.position(4.0)
    assert abs(dp @ t2) / np.linalg.norm(dp) == pytest.approx(math.cos(math.pi / 6), abs=1e-9)


def test_exp5_dish_shows_in_print_and_its_circle_runs_at_one_depth() -> None:
    """Experiment 5's plate (sim.model.surfaces.EXP5_SAG): its bow is 2 % of the plate, and the
    circle, centred where the dish touches the flat model, runs at one offset from it: while it
    circles the tool is carried in no direction the flat model does not know (docs/
    plant_parameters.md, "What the claims do"), whereas from A to B the offset changes."""
    p5 = get_preset("exp5")
    plate, flat, task = p5.surface, p5.surface_model, p5.task
    assert plate.sag / (2 * plate.half_size) == pytest.approx(0.02, rel=1e-12)

    def offset(t: float) -> float:
        """phi of the true plate at the desired point, which lies on the flat model [m]."""
        p = task.position(t)[0]
        assert abs(flat.phi(p)) < 1e-12
        return plate.phi(p)

    circle = np.array([offset(t) for t in np.arange(4.0, 10.0, 0.05)])
    line = np.array([offset(t) for t in np.arange(0.0, 4.0, 0.05)])
    # phi of a sphere of radius R (scaled as eq. 47) at a point of its tangent plane at distance
    # r from the point of contact: ((R^2 + r^2) - R^2) / 2R = r^2 / 2R, the same all around
    r, R = task.radius, plate.radius
    np.testing.assert_allclose(circle, r**2 / (2 * R), rtol=1e-9)
    # from A to B (0.155 m to 0.06 m from the centre) the mismatch changes by millimetres
    assert line[0] - line[-1] > 2e-3
