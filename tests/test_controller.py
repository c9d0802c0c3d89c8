"""Unit tests of the control-observer's pieces against hand-computed values (Section 3)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from sim.control.controller import (
    ForceControlObserver,
    GainError,
    Gains,
    quaternion_from_rotation,
    rotation_angle,
)
from sim.engine.runner import initial_configuration
from sim.experiments import get_preset
from sim.model.robot import A465, RobotKinematics
from sim.model.surfaces import paper_sphere, slope_45
from sim.model.trajectory import Desired


@pytest.fixture(scope="module")
def robot() -> A465:
    return A465()


def test_projections_are_orthogonal() -> None:
    """Property 2.1: Q_x P_x = 0, Q_x J_phix^T = 0, J_phix Q_x = 0, P_x idempotent."""
    rng = np.random.default_rng(1)
    for surface in (slope_45(), paper_sphere()):
        for _ in range(10):
            p = surface.project(np.array([0.5, 0.0, 0.6]) + 0.1 * rng.normal(size=3))
            J = surface.J_phix(p)
            P = np.outer(J, J) / (J @ J)
            Q = np.eye(6) - P
            assert np.abs(Q @ P).max() < 1e-15
            assert np.abs(Q @ J).max() < 1e-15
            assert np.abs(P @ P - P).max() < 1e-15
            assert np.linalg.matrix_rank(Q) == 5  # rank(Q_x) = n - m


@pytest.mark.parametrize("angle", [0.0, 0.3, 1.2, math.pi - 1e-3])
def test_quaternion_of_a_known_rotation(angle: float) -> None:
    """A rotation by theta about u has the unit quaternion (cos theta/2, sin theta/2 u)."""
    u = np.array([1.0, -2.0, 0.5])
    u /= np.linalg.norm(u)
    R = pin.exp3(angle * u)
    eta, eps = quaternion_from_rotation(R)
    assert eta == pytest.approx(math.cos(angle / 2), abs=1e-14)
    assert np.allclose(eps, math.sin(angle / 2) * u, atol=1e-14)
    assert eta**2 + eps @ eps == pytest.approx(1.0, abs=1e-14)
    assert rotation_angle(R) == pytest.approx(angle, abs=1e-7)


def test_quaternion_sign_is_the_positive_scalar_one() -> None:
    """Double cover: (eta, eps) and (-eta, -eps) are the same rotation; eta >= 0 is kept."""
    R = pin.exp3(np.array([0.0, 0.0, 3.0]))  # 3 rad about z: close to the flip at pi
    eta, eps = quaternion_from_rotation(R)
    assert eta >= 0.0
    assert eps[2] == pytest.approx(math.sin(1.5), abs=1e-14)


@pytest.mark.parametrize("angle", [3.0, -3.0, 2.0, -2.0, 0.5, -0.5])
def test_shepperd_gives_either_cover_and_the_lab_keeps_eta_positive(angle: float) -> None:
    """quaternion_hemisphere = "free": Shepperd's sign, w > 0 where the trace is largest
    (angles below 2 pi / 3), else the largest diagonal entry's component > 0: turned by -3 rad
    about z, (eta, eps) = (-cos 1.5, sin 1.5 z), the same rotation as the lab's
    (cos 1.5, -sin 1.5 z) (Remark 3.2's dR_n has both)."""
    from sim.control.quaternion import shepperd

    R = pin.exp3(np.array([0.0, 0.0, angle]))
    free = np.empty(4)
    shepperd(R, free)
    eta, eps = quaternion_from_rotation(R)
    lab = np.array([*eps, eta])
    sign = -1.0 if angle < -2.0 * math.pi / 3.0 else 1.0  # trace < 0 and eps_z < 0
    np.testing.assert_allclose(free, sign * lab, rtol=0, atol=1e-14)
    assert eta == pytest.approx(math.cos(angle / 2), abs=1e-14)


def test_the_observer_refuses_an_unknown_velocity_or_hemisphere(robot: A465) -> None:
    preset = get_preset("exp1")
    args = (RobotKinematics(robot), preset.surface_model, Gains.section4(), 0.01, np.ones(6))
    with pytest.raises(ValueError, match="velocity must be one of observer, difference"):
        ForceControlObserver(*args, velocity="tachometer")
    with pytest.raises(ValueError, match="hemisphere must be one of positive, free"):
        ForceControlObserver(*args, hemisphere="north")


def test_gains_reject_what_the_paper_forbids() -> None:
    """Positive definite gains (eqs. 16-40) are required; the message names the equation."""
    with pytest.raises(GainError, match=r"eq. \(40\)"):
        Gains(Kp=-1.0)
    with pytest.raises(GainError, match=r"eq. \(24\)"):
        Gains(kd=0.0)
    with pytest.raises(GainError, match="finite"):
        Gains(xi2=float("nan"))
    with pytest.raises(GainError, match="numbers"):
        Gains(lambda_x=(1.0, 2.0))
    with pytest.raises(GainError, match="not a gain"):
        Gains().with_values(k_sigma=1.0)
    # Remark 5.1: the integral gains may be switched off.
    g = Gains(k_gamma=0.0, k_beta=0.0, Kp=2.0)
    assert g.Kp == (2.0,) * 6 and g.k_gamma == (0.0,) * 6


def test_section4_gains_as_printed() -> None:
    """Section 4.1's gains, entry by entry as printed."""
    g = Gains.section4()
    assert g.Kp == (2.625, 1.5, 2.625, 2.625, 2.0, 2.625)
    assert g.lambda_x == (46.5, 44.0, 47.0, 46.5, 44.0, 46.5)
    assert g.k_gamma == (0.07, 0.07, 0.07, 0.7, 0.7, 0.07)
    assert g.k_beta == (20.0, 19.0, 20.0, 19.0, 19.0, 19.0)
    assert (g.xi1, g.xi2, g.kd, g.k1, g.k_eps) == (10.7, 1e-5, 100.0, 0.001, 0.001)
    s5 = Gains.section5()
    assert s5.lambda_x == (11000.0,) * 6 and s5.lambda_z == (5000.0,) * 6
    assert (s5.xi1, s5.xi2, s5.kd, s5.k_eps) == (20.0, 20.0, 5000.0, 5.0)


def _hold(desired_p: np.ndarray, R: np.ndarray, lam_d: float) -> Desired:
    return Desired(desired_p, np.zeros(3), R, np.zeros(3), np.zeros(3), lam_d, 0.0)


def test_discrete_integrals_are_explicit_sums(robot: A465) -> None:
    """Delta F (eq. 17) and phi_o (Section 4) are forward-Euler sums of the samples before k."""
    preset = get_preset("exp2")
    q0 = initial_configuration(preset, robot)
    T = 0.01
    ctrl = ForceControlObserver(
        RobotKinematics(robot), preset.surface_model, Gains.section4(), T,
        robot.motors.volt_per_torque,
    )  # fmt: skip
    pose = robot.fk(q0)
    d = _hold(pose[:3, 3], pose[:3, :3], 20.0)
    rng = np.random.default_rng(3)
    lams = 20.0 + rng.normal(size=6)
    qs = [q0 + 1e-3 * rng.normal(size=6) for _ in range(6)]
    phi_o = np.zeros(3)
    for k, (q, lam) in enumerate(zip(qs, lams, strict=True)):
        out = ctrl.step(k * T, q, float(lam), d)
        assert out.delta_F == pytest.approx(T * float(np.sum(lams[:k] - 20.0)), abs=1e-14)
        if k > 0:
            phi_o = phi_o + robot.jacobian(q)[3:] @ (q - qs[k - 1])
        assert np.allclose(out.x[3:], phi_o, atol=1e-15)


def test_zero_error_start_and_sign_term(robot: A465) -> None:
    """At rest on the path start: Delta x = z = 0; sigma integrates K_beta s1 + sign(s1), eq. 31."""
    preset = get_preset("sec5")
    q0 = initial_configuration(preset, robot)
    T = 1e-4
    gains = Gains.section5()
    ctrl = ForceControlObserver(
        RobotKinematics(robot), preset.surface_model, gains, T, robot.motors.volt_per_torque
    )
    d0 = preset.task(0.0)
    hold = _hold(d0.p, d0.R, d0.lam)
    out0 = ctrl.step(0.0, q0, d0.lam, hold)
    assert np.abs(out0.dx).max() < 1e-12 and np.abs(out0.z).max() < 1e-15
    assert np.abs(out0.sigma).max() == 0.0
    out1 = ctrl.step(T, q0, d0.lam, hold)
    # s1(0) = s(0) - s_d(0) = 0, sign(0) = 0: sigma stays 0 after the first sample
    assert np.abs(out1.sigma).max() < 1e-12
    # A force error makes s (and s1) nonzero along J_phix^+ only, through xi2 Delta F
    out2 = ctrl.step(2 * T, q0, d0.lam + 10.0, hold)
    out3 = ctrl.step(3 * T, q0, d0.lam + 10.0, hold)
    J = preset.surface_model.J_phix(out3.x[:3])
    assert out3.delta_F == pytest.approx(T * 10.0, rel=1e-12)
    s_f = J / (J @ J) * gains.xi2 * out3.delta_F
    assert np.allclose(out3.s, s_f, atol=1e-9 * np.abs(s_f).max())
    del out2


def test_voltage_law_statics(robot: A465) -> None:
    """Eq. (40) at zero errors is the force feedforward D_K^-1 D_n J^T J_phix^T lambda_d."""
    preset = get_preset("exp2")
    q0 = initial_configuration(preset, robot)
    ctrl = ForceControlObserver(
        RobotKinematics(robot), preset.surface_model, Gains.section4(), 0.01,
        robot.motors.volt_per_torque,
    )  # fmt: skip
    pose = robot.fk(q0)
    out = ctrl.step(0.0, q0, 20.0, _hold(pose[:3, 3], pose[:3, :3], 20.0))
    J = robot.jacobian(q0)
    expected = (J.T @ preset.surface_model.J_phix(pose[:3, 3]) * 20.0) * robot.motors.D_n
    expected /= robot.motors.D_K
    assert np.allclose(out.V, expected, rtol=1e-12, atol=1e-12)


def test_controller_holds_kinematics_only(robot: A465) -> None:
    """The model-free controller is handed fk and J only; the dynamics are out of its reach."""
    kin = RobotKinematics(robot)
    assert not hasattr(kin, "model") and not hasattr(kin, "mass_matrix")
    with pytest.raises(AttributeError):
        kin.gravity  # type: ignore[attr-defined]  # noqa: B018
