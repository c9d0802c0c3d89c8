"""The control-observer's kernel (sim/control/observer.py) step by step against the oracle.

tests/control_oracle.py transcribes eqs. (12)-(45) from the paper in plain numpy (pinocchio's
kinematics, numpy's solve and cond). Both are fed the same measured q and lambda, sample
after sample, on a plane and on the sphere, with q wandering off the path (so that Delta x,
z, the orientation error, Delta F and the sliding variables are all non-zero) and lambda off
its desired value; every signal must agree to 1e-9 relative at every sample (the two differ
only by rounding: kinematics, solves and cond(J) are computed differently).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim.control.controller import ForceControlObserver, Gains
from sim.engine.loop import initial_configuration
from sim.experiments import get_preset
from sim.model.robot import A465, RobotKinematics
from tests.control_oracle import OracleObserver

#: (observer, orientation, velocity): the run settings `controller` and `velocity`
VARIANTS = {
    "paper": ("paper", "first_order", "observer"),
    "ref10": ("ref10", "first_order", "observer"),
    "quat2": ("paper", "second_order", "observer"),
    "difference": ("paper", "first_order", "difference"),
    "quat2-difference": ("paper", "second_order", "difference"),
}
SIGNALS = ("V", "x", "x_a", "x_hat", "dx", "z", "x_hat_dot", "xa_dot", "s", "sigma", "s_o", "eps")


@pytest.fixture(scope="module")
def robot() -> A465:
    return A465()


def _gains(preset_name: str) -> Gains:
    # xi1 != xi2 and Lambda_x != Lambda_z, so that swapping them is seen; k_beta, k_gamma > 0
    g = get_preset(preset_name).gains
    return g.with_values(xi1=13.0, xi2=0.7, lambda_x=g.vec("lambda_x") * 1.7, k_eps=3.0)


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("preset_name", ["exp1", "sec5"])
def test_kernel_agrees_with_the_numpy_transcription_of_eqs_12_to_45(
    robot: A465, preset_name: str, variant: str
) -> None:
    preset = get_preset(preset_name)
    T = preset.T
    gains = _gains(preset_name)
    observer, orientation, velocity = VARIANTS[variant]
    kin = RobotKinematics(robot)
    vpt = robot.motors.volt_per_torque
    args = dict(observer=observer, orientation=orientation, velocity=velocity)
    kernel = ForceControlObserver(kin, preset.surface_model, gains, T, vpt, **args)
    oracle = OracleObserver(kin, preset.surface_model, gains, T, vpt, **args)
    rng = np.random.default_rng(7)
    q = initial_configuration(preset, robot)
    step = 2e-4 if preset_name == "sec5" else 2e-3  # [rad] per sample: a wandering arm
    for k in range(60):
        t = k * T * 50.0  # far along the path (the desired values change from sample to sample)
        d = preset.task(t)
        lam = d.lam + 3.0 * rng.normal()
        a, b = kernel.step(t, q, lam, d), oracle.step(t, q, lam, d)
        for name in SIGNALS:
            ref = np.asarray(b[name])
            scale = max(float(np.max(np.abs(ref))), 1e-6)
            np.testing.assert_allclose(
                getattr(a, name), ref, rtol=0, atol=1e-9 * scale, err_msg=f"{name} at k = {k}"
            )
        assert a.delta_F == pytest.approx(b["delta_F"], rel=1e-12, abs=1e-15)
        assert a.eta == pytest.approx(b["eta"], rel=1e-12)
        assert a.cond_J == pytest.approx(b["cond_J"], rel=1e-9)
        if velocity == "difference":  # no observer: x_hat = x, z = 0 (eq. 13) at every sample
            assert np.abs(a.z).max() == 0.0 and np.array_equal(a.x_hat, a.x)
        q = q + step * rng.normal(size=6)
    assert np.abs(a.sigma).max() > 0 and abs(a.delta_F) > 0
    assert (np.abs(a.z).max() > 0) == (velocity == "observer")
    assert np.linalg.norm(a.eps) > 1e-4  # the orientation error is seen


def test_difference_is_the_backward_difference_of_the_sampled_angles(robot: A465) -> None:
    """velocity = "difference": x_hat dot = Q_x J(q(k)) (q(k) - q(k-1)) / T, computed here
    with pinocchio's Jacobian and the surface model's J_phix (Property 2.1), not the oracle's."""
    preset = get_preset("exp1")
    kin = RobotKinematics(robot)
    kernel = ForceControlObserver(
        kin, preset.surface_model, preset.gains, preset.T, robot.motors.volt_per_torque,
        velocity="difference",
    )  # fmt: skip
    rng = np.random.default_rng(5)
    q_prev = initial_configuration(preset, robot)
    d = preset.task(0.0)
    out = kernel.step(0.0, q_prev, d.lam, d)
    assert np.abs(out.x_hat_dot).max() == 0.0  # nothing to difference at the first sample
    for k in range(1, 6):
        q = q_prev + 1e-3 * rng.normal(size=6)
        out = kernel.step(k * preset.T, q, d.lam, d)
        J_phix = preset.surface_model.J_phix(robot.fk(q)[:3, 3])
        Q = np.eye(6) - np.outer(J_phix, J_phix) / (J_phix @ J_phix)
        expected = Q @ robot.jacobian(q) @ (q - q_prev) / preset.T
        np.testing.assert_allclose(
            out.x_hat_dot, expected, rtol=0, atol=1e-9 * np.abs(expected).max()
        )
        q_prev = q


@pytest.mark.parametrize("preset_name", ["exp1", "sec5"])
def test_the_free_hemisphere_agrees_with_the_transcription_where_eta_is_negative(
    robot: A465, preset_name: str
) -> None:
    """quaternion_hemisphere = "free": kernel (Shepperd's sign) and oracle (Eigen's conversion,
    through pinocchio) agree sample by sample at an orientation error of about 2.9 rad about an
    axis whose largest component is negative: there the conversion gives eta < 0, and the
    lab's positive hemisphere gives the same rotation with the opposite sign (Remark 3.2)."""
    import pinocchio as pin

    preset = get_preset(preset_name)
    T, gains = preset.T, _gains(preset_name)
    kin = RobotKinematics(robot)
    vpt = robot.motors.volt_per_torque
    kernel = ForceControlObserver(kin, preset.surface_model, gains, T, vpt, hemisphere="free")
    oracle = OracleObserver(kin, preset.surface_model, gains, T, vpt, hemisphere="free")
    lab = ForceControlObserver(kin, preset.surface_model, gains, T, vpt)  # positive
    u = np.array([0.3, 0.5, -0.81])
    u /= np.linalg.norm(u)
    rng = np.random.default_rng(11)
    q = initial_configuration(preset, robot)
    R_n0 = robot.fk(q)[:3, :3]
    step = 2e-4 if preset_name == "sec5" else 2e-3
    negative = 0
    for k in range(40):
        t = k * T * 50.0
        d = replace(preset.task(t), R=R_n0 @ pin.exp3(-2.9 * u))  # dR_n(0) = exp(2.9 u)
        lam = d.lam + 3.0 * rng.normal()
        a, b, c = kernel.step(t, q, lam, d), oracle.step(t, q, lam, d), lab.step(t, q, lam, d)
        for name in SIGNALS:
            ref = np.asarray(b[name])
            scale = max(float(np.max(np.abs(ref))), 1e-6)
            np.testing.assert_allclose(
                getattr(a, name), ref, rtol=0, atol=1e-9 * scale, err_msg=f"{name} at k = {k}"
            )
        assert a.eta == pytest.approx(b["eta"], rel=1e-12)
        assert c.eta >= 0.0  # the lab's rule
        assert a.eta == pytest.approx(-c.eta, rel=1e-12)  # the other cover of the same dR_n
        np.testing.assert_allclose(a.eps, -c.eps, rtol=0, atol=1e-12)
        negative += a.eta < 0.0
        q = q + step * rng.normal(size=6)
    assert negative == 40


def test_the_orientation_law_of_eq_44_at_one_sample(robot: A465) -> None:
    """xa_dot's angular part is omega_d - k_eps 0R_d eps (eq. 44), eps from dR = R_d^T R_n."""
    import pinocchio as pin

    preset = get_preset("sec5")
    gains = Gains.section5().with_values(k_eps=4.0)
    ctrl = ForceControlObserver(
        RobotKinematics(robot), preset.surface_model, gains, preset.T,
        robot.motors.volt_per_torque,
    )  # fmt: skip
    q = initial_configuration(preset, robot) + np.array([0, 0, 0, 0.02, -0.01, 0.03])
    d = preset.task(1.0)
    out = ctrl.step(0.0, q, d.lam, d)
    R_n = robot.fk(q)[:3, :3]
    axis_angle = pin.log3(d.R.T @ R_n)  # theta u
    theta = np.linalg.norm(axis_angle)
    eps = np.sin(theta / 2) * axis_angle / theta  # vector part of the unit quaternion
    np.testing.assert_allclose(out.eps, eps, atol=1e-12)
    np.testing.assert_allclose(out.xa_dot[3:], d.omega - 4.0 * d.R @ eps, atol=1e-12)
