"""The controller against the paper's claims, in closed loop with the plant (Sections 3 and 5)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from sim.engine.runner import Trace, run
from sim.experiments import Q_GUESS_PLANE, get_preset
from sim.model.robot import A465
from sim.model.surfaces import slope_45
from sim.model.trajectory import ForceProfile, PlaneCircleTask
from sim.study.metrics import run_metrics as metrics


@pytest.fixture(scope="module")
def sec5() -> Trace:
    """Section 5 as in the paper: 8 s on the sphere at T = 0.1 ms with the Section 5 gains."""
    return run("sec5")


def test_sec5_force_error_tends_to_zero(sec5: Trace) -> None:
    """Section 5, Fig. 21: the force error tends to zero with a residual of about 0.1 N."""
    m = metrics(sec5)
    # Paper: "a small residual term of about 0.1 N". Measured here: 0.03-0.14 N rms per half
    # second after 1 s, with single-sample spikes up to 1 N where the paper's friction
    # B_C sign(xdot) flips (0.47 N per axis); 0.19 N at the very last sample.
    err = sec5.data["lambda"] - sec5.data["lambda_d"]
    last = sec5.t >= 6.0
    assert np.sqrt(np.mean(err[last] ** 2)) < 0.2, np.sqrt(np.mean(err[last] ** 2))
    assert abs(m["final_force_error"]) < 0.5, m["final_force_error"]
    assert m["rms_force_error_settled"] < 0.2, m
    # lambda_d really goes from 200 N to about 10 N (Section 5)
    lam_d = sec5.data["lambda_d"]
    assert lam_d[0] == pytest.approx(200.0) and lam_d[-1] == pytest.approx(10.0, abs=0.01)


def test_sec5_tracking_well_under_a_millimetre(sec5: Trace) -> None:
    """Section 5, Fig. 19: Delta x tends to zero: position errors well under 1 mm after 1 s."""
    m = metrics(sec5)
    assert m["max_position_error_settled"] < 0.5, m["max_position_error_settled"]  # [mm]


def test_sec5_orientation_is_the_desired_one(sec5: Trace) -> None:
    """Section 5, Fig. 24: dR_n = R_d^T R_n is the identity during the whole simulation."""
    dR = sec5.data["dR"].reshape(-1, 3, 3)
    assert np.abs(dR - np.eye(3)).max() < 0.01
    assert metrics(sec5)["max_orientation_error"] < 10.0  # [mrad]


def test_sec5_constraint_drift(sec5: Trace) -> None:
    """Baumgarte (eq. 54) with RK4 keeps |phi| below 1e-5 m over the whole Section 5 run."""
    assert np.abs(sec5.data["phi"]).max() < 1e-5


def test_ref10_observer_fails_on_the_sphere(sec5: Trace) -> None:
    """Section 1: ref. [10]'s observer "would simply not work" for the Section 5 sphere path.

    Its integral in eq. (23) is not multiplied by Q_x: the estimate leaves the sphere, the
    tracking error grows to millimetres within a second and the loop diverges (measured here:
    1.5 mm by 1 s, 15 mm by 2 s, divergence at about 2.0 s; the paper's observer stays below
    0.6 mm).
    """
    ref10 = run("sec5", controller="ref10", duration=3.0)
    n = len(ref10)
    err_ref10 = np.linalg.norm(ref10.data["dx"][:, :3], axis=1)
    err_paper = np.linalg.norm(sec5.data["dx"][:n, :3], axis=1)
    assert err_ref10.max() > 5.0 * err_paper.max(), (err_ref10.max(), err_paper.max())
    assert ref10.status == "diverged", "expected ref. [10]'s observer to diverge on the sphere"


def _sec5_on_the_plane() -> object:
    """Section 5's gains and T on the 45-degree plane of Section 4 (2 s of the A-B line)."""
    sec5 = get_preset("sec5")
    plane = slope_45()
    task = PlaneCircleTask(plane, force_profile=ForceProfile(20.0))
    return replace(
        sec5, task=task, surface=plane, surface_model=plane, q_guess=Q_GUESS_PLANE,
        duration_override=0.5,
    )  # fmt: skip


def test_on_a_plane_both_observers_agree() -> None:
    """On a plane Q_x is constant, so Q_x integral(.) = integral(Q_x .): ref. [10] = eq. (24)."""
    preset = _sec5_on_the_plane()
    paper = run(preset)  # type: ignore[arg-type]
    ref10 = run(preset, controller="ref10")  # type: ignore[arg-type]
    assert np.allclose(paper.data["dx"], ref10.data["dx"], atol=1e-9)
    assert np.allclose(paper.data["lambda"], ref10.data["lambda"], atol=1e-6)
    assert metrics(paper)["max_position_error"] < 1.0  # [mm]


def _heavier(factor: float) -> A465:
    robot = A465()
    for i in range(1, robot.model.njoints):
        old = robot.model.inertias[i]
        robot.model.inertias[i] = pin.Inertia(
            old.mass * factor, np.array(old.lever), np.array(old.inertia) * factor
        )
    return robot


def test_model_free_tracks_a_robot_30_percent_heavier() -> None:
    """The controller never uses H, C, g: masses and inertias +30% in the plant, still tracks."""
    heavy = _heavier(1.3)
    nominal = run("sec5", duration=1.5)
    changed = run("sec5", duration=1.5, plant_robot=heavy)
    m = metrics(changed, settle_time=0.5)
    assert m["max_position_error_settled"] < 1.0, m  # [mm]
    assert m["rms_force_error_settled"] < 1.0, m
    # and the plant really is different: the joint torques needed differ
    assert np.abs(changed.data["V"] - nominal.data["V"]).max() > 0.5


def test_gains_change_between_samples_keeping_integrals() -> None:
    """A gain change lands at a known sample and keeps the integral states (Engine.apply)."""
    from dataclasses import replace

    from sim.control.controller import GainError
    from sim.engine.loop import Engine
    from sim.engine.trace import Recorder

    settings = get_preset("sec5")
    engine = Engine(settings)
    rec = Recorder(60)
    engine.advance(51, rec)
    before = engine.output()
    assert before is not None
    with pytest.raises(GainError, match=r"eq. \(24\)"):
        settings.gains.with_values(kd=-1.0)
    new = replace(settings, gains=settings.gains.with_values(xi2=10.0, Kp=0.5))
    assert engine.apply(new) == ("gains",)
    engine.advance(1, rec)
    after = engine.output()
    assert after is not None and engine.gains.xi2 == 10.0 and engine.gains.Kp == (0.5,) * 6
    # Delta F (eq. 17) continues from its value: one more sample of T * Delta lambda
    assert after.delta_F == pytest.approx(before.delta_F + 1e-4 * (before.lam - before.lam_d))
    assert rec.data["t"][51] == pytest.approx(51 * 1e-4)
    engine.reset()
    engine.advance(1, rec)
    first = engine.output()
    assert first is not None and first.delta_F == 0.0 and np.abs(first.dx).max() < 1e-12


def test_printed_section4_gains_diverge_on_the_printed_plant() -> None:
    """Section 4.1's printed gains are unstable on the Appendix B plant as printed
    (docs/section4_gains.md, docs/plant_parameters.md), even started at rest in contact.

    A finding, not a tolerance: the wrist motors (Table III as printed) make joints 4-5 twenty
    times slower than the others and the printed integral gains then drive an oscillation.
    Measured: at rest for the first 0.5 s (0.3 mm), then the wrist's input V4 passes the lab's
    saturation bound (V_LIMIT = 100 V) at 0.90 s, where the run stops as diverged.
    """
    tr = run("exp2", duration=4.0, plant="printed")
    assert tr.status == "diverged"
    assert "V4" in tr.events[-1].detail["reason"] and "saturation" in tr.events[-1].detail["reason"]
    pos = np.linalg.norm(tr.data["dx"][:, :3], axis=1)
    # at rest at first, then the oscillation grows
    assert pos.max() > 10.0 * pos[tr.t < 0.5].max(), (pos.max(), pos[tr.t < 0.5].max())
    late = np.abs(tr.data["V"][tr.t >= 0.5, 3]).max()
    assert late > 10.0 * np.abs(tr.data["V"][tr.t < 0.5, 3]).max()  # the input runs away
    # on the plausible plant (the preset's) the same gains finish
    assert run("exp2", duration=4.0).status == "finished"


def test_lab_section4_gains_track_on_the_printed_plant() -> None:
    """With Gains.section4_lab at T = 10 ms on the printed plant, exp2 meets Section 4.1's
    bounds (2 mm, +-10 N)."""
    tr = run("exp2", gains="lab", plant="printed", start="zero")
    m = metrics(tr)
    assert tr.status == "finished"
    pos = np.linalg.norm(tr.data["dx"][:, :3], axis=1)[tr.t >= 1.0]
    assert np.percentile(pos, 90) < 2e-3, np.percentile(pos, 90)  # "under 2 mm most of the time"
    assert m["max_force_error_settled"] < 10.0, m["max_force_error_settled"]  # "+-10 N"
    assert m["max_orientation_error"] < 100.0  # [mrad]: "about 0.1 rad" at most


def _orientation_decay(k_eps: float, theta0: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """sec5 for 1 s from a tool turned by theta0 about a fixed axis (same point on the sphere)."""
    import pinocchio as pin

    from sim.engine.loop import Engine
    from sim.engine.trace import Recorder
    from sim.experiments import with_overrides

    p = with_overrides(get_preset("sec5"), {"duration": 1.0, "k_eps": k_eps})
    engine = Engine(p)
    d0 = p.task(0.0)
    u = np.array([1.0, -0.5, 0.3]) / np.linalg.norm([1.0, -0.5, 0.3])
    engine.q0 = engine.robot.ik(
        p.surface.project(d0.p), d0.R @ pin.exp3(theta0 * u), np.asarray(p.q_guess)
    )
    engine.reset()
    rec = Recorder(p.n_samples)
    engine.advance(p.n_samples, rec)
    return rec.data["t"], rec.data["orient_err"]


@pytest.mark.parametrize("theta0", [0.1, 0.3])
def test_an_initial_orientation_error_decays_as_eq_45_predicts(theta0: float) -> None:
    """The closed loop of eq. (45), Delta omega_n = -k_eps 0R_d eps, solved by hand.

    With dR = 0R_d^T 0R_n and its unit quaternion (eta, eps) (Remark 3.2), the relative angular
    velocity in the desired frame is 0R_d^T Delta omega_n = -k_eps eps, and the quaternion
    propagation gives eps_dot = 1/2 (eta I + S(eps)) (-k_eps eps) = -1/2 k_eps eta eps (S(eps)
    eps = 0): eps keeps its axis u. With eps = sin(theta/2) u, eta = cos(theta/2), that is
    theta_dot = -k_eps sin(theta/2), whose solution is
        tan(theta / 4) = tan(theta0 / 4) exp(-k_eps t / 2),
    a rate of k_eps / 2 for tan(theta/4) (for small theta, |eps| ~ theta/2 decays alike).

    Measured on sec5 over 1 s: rates 1.05 (theta0 = 0.1) and 1.04 (0.3) times k_eps / 2 at
    k_eps = 2.5, 1.08 and 1.06 at k_eps = 5 (the inner loop tracks omega_a of eq. 44 with a
    lag: up to 3 mrad of phi_o); theta(t) stays within 14 % of the law. A doubled k_eps gives
    2.1 times the rate: it fails by 100 %, not by a few percent.
    """
    rates = {}
    for k_eps in (2.5, 5.0):
        t, theta = _orientation_decay(k_eps, theta0)
        assert theta[0] == pytest.approx(theta0, abs=1e-9)
        law = 4.0 * np.arctan(np.tan(theta0 / 4) * np.exp(-k_eps * t / 2))
        assert np.all(np.abs(theta / law - 1.0) < 0.2), np.max(np.abs(theta / law - 1.0))
        fit = t > 0.1
        rates[k_eps] = -np.polyfit(t[fit], np.log(np.tan(theta[fit] / 4)), 1)[0]
        assert rates[k_eps] == pytest.approx(k_eps / 2, rel=0.12), (k_eps, rates[k_eps])
    assert rates[5.0] / rates[2.5] == pytest.approx(2.0, rel=0.05)


def test_the_initial_orientation_error_setting_turns_the_tool_about_the_normal() -> None:
    """orientation_error0 = 0.3: the run starts with an error angle of 0.3 rad, the tool tip on
    the path start; the metric orientation_decay_rate then reads eq. (45)'s k_eps / 2 (2.5 /s
    with Section 5's k_eps = 5, measured 2.51) and a hundredfold smaller k_eps gives a
    hundredfold smaller rate."""
    from sim.engine.runner import run
    from sim.study.metrics import window_metrics

    plain = run("sec5", duration=0.01)
    turned = run("sec5", duration=1.0, orientation_error0=0.3)
    assert turned.data["orient_err"][0] == pytest.approx(0.3, abs=1e-9)
    assert plain.data["orient_err"][0] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(turned.data["p"][0], plain.data["p"][0], atol=1e-9)
    rate = window_metrics(turned.data, 0.0, 1.0, False)["orientation_decay_rate"]
    assert rate == pytest.approx(2.5, rel=0.1)
    slow = run("sec5", duration=1.0, orientation_error0=0.3, k_eps=0.05)
    slow_rate = window_metrics(slow.data, 0.0, 1.0, False)["orientation_decay_rate"]
    assert slow_rate == pytest.approx(0.025, rel=0.2)


@pytest.mark.parametrize(("preset", "e0"), [("exp2", 0.01), ("exp4", 0.01), ("exp4", -0.03)])
def test_the_initial_position_error_setting_moves_the_tool_along_the_surface(
    preset: str, e0: float
) -> None:
    """position_error0 = e0: the tool tip starts |e0| from the desired start point (on the sphere
    of radius 0.2 m a little less: the chord projected back), on the true surface (phi = 0, so
    in contact, pressing with lambda_d at the rest start), along the surface's tangent (no part
    along the normal), with R_d(0) kept (no orientation error); e0 = 0 starts on the path."""
    from sim.engine.runner import run

    plain = run(preset, duration=0.02)
    moved = run(preset, duration=0.02, position_error0=e0)
    d = moved.data["p"][0] - moved.data["pd"][0]
    assert np.linalg.norm(plain.data["dx"][0, :3]) < 1e-6
    assert np.linalg.norm(d) == pytest.approx(abs(e0), rel=0.01)
    assert np.linalg.norm(moved.data["dx"][0, :3]) == pytest.approx(abs(e0), rel=0.01)
    assert abs(moved.data["phi"][0]) < 1e-9
    assert moved.data["orient_err"][0] == pytest.approx(0.0, abs=1e-6)
    assert moved.data["lambda"][0] == pytest.approx(20.0, abs=1.0)
    surface = get_preset(preset).surface
    normal = surface.normal(moved.data["pd"][0])
    # along the tangent: nothing along the normal on the plane; on the sphere (r = 0.2 m) the
    # sagitta of the chord, e0^2 / (2 r)
    assert abs(d @ normal) < (1e-9 if preset == "exp2" else 1.05 * e0**2 / (2 * 0.2))
    np.testing.assert_allclose(moved.data["pd"][0], plain.data["pd"][0], atol=1e-12)
