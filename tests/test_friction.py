"""Friction and perturbations (sim/model/friction.py): Appendix B eqs. (50)-(51), Remark 2.1, eq.
(1).

Convention under test: f_f = a + |lambda| b is the resisting force with the sign of the tool's
velocity (the surface pushes the tool with -f_f), so a dissipative law has f_f . v > 0.
Expected values are the printed formulas (eqs. 50-51, Table IV), Coulomb's law, and the LuGre
model of the paper's ref. [8] integrated here by an independent explicit Euler loop.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.model.friction import (
    CONTACT_FRICTION_PRESETS,
    MU_STEEL_ALUMINIUM_KINETIC,
    MU_STEEL_ALUMINIUM_STATIC,
    ContactFriction,
    CoulombFriction,
    JointFriction,
    LuGreFriction,
    NoFriction,
    PaperFriction,
    Perturbation,
)

N_SAMPLES = 50
# Table IV: b_x = b_y = b_z = 0.61 N s, cb_x = cb_y = cb_z = 0.47 N
TABLE_IV_B = 0.61
TABLE_IV_CB = 0.47


def _random_normal(rng: np.random.Generator) -> np.ndarray:
    n = rng.normal(size=3)
    return n / np.linalg.norm(n)


def _random_tangential(rng: np.random.Generator, n: np.ndarray, scale: float = 0.3) -> np.ndarray:
    v = rng.normal(scale=scale, size=3)
    return v - (v @ n) * n


def _force(model: ContactFriction, v: np.ndarray, n: np.ndarray, w: np.ndarray, lam: float):
    a, b = model.coefficients(v, n, w)
    assert a.shape == (3,) and b.shape == (3,)
    return a + abs(lam) * b


def _lugre_steady_state(model: LuGreFriction, v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Integrate dw/dt = v - sigma0 |v| w / g(v) (ref. [8]) by explicit Euler until it settles."""
    speed = np.linalg.norm(v)
    g = model.mu_c + (model.mu_s - model.mu_c) * np.exp(-((speed / model.v_s) ** 2))
    tau = g / (model.sigma0 * speed)  # time constant of the bristle equation
    dt = tau / 200.0
    w = np.zeros(3)
    for _ in range(200 * 25):  # 25 time constants: e^-25 ~ 1e-11
        w = w + dt * (v - model.sigma0 * speed * w / g)
    return w


# --- every contact model resists sliding ------------------------------------------------------
CONTACT_MODELS: dict[str, ContactFriction] = {
    name: factory()  # type: ignore[operator]
    for name, factory in CONTACT_FRICTION_PRESETS.items()
    if name != "none"
}


@pytest.mark.parametrize("name", list(CONTACT_MODELS))
def test_contact_friction_opposes_sliding(name: str) -> None:
    """f_f . v_t > 0 for every tangential velocity: friction dissipates (surface pushes -f_f)."""
    model = CONTACT_MODELS[name]
    rng = np.random.default_rng(1)
    for _ in range(N_SAMPLES):
        n = _random_normal(rng)
        v = _random_tangential(rng, n)
        lam = rng.uniform(-30.0, 30.0)  # |lambda|: pulling (bilateral) resists too
        # a sliding contact: LuGre's bristles at their steady deflection for this velocity
        w = (
            _lugre_steady_state(model, v, n)
            if isinstance(model, LuGreFriction)
            else model.initial_state()
        )
        f = _force(model, v, n, w, lam)
        assert f @ v > 0.0, f"{name}: f_f . v = {f @ v:.3g} for v = {v}, lambda = {lam}"


def test_no_friction_is_zero() -> None:
    """NoFriction: f_f = 0 for any velocity and normal force."""
    a, b = NoFriction().coefficients(
        np.array([0.3, -0.1, 0.2]), np.array([0.0, 0.0, 1.0]), np.zeros(0)
    )
    np.testing.assert_array_equal(a, 0.0)
    np.testing.assert_array_equal(b, 0.0)


@pytest.mark.parametrize(
    "model",
    [CoulombFriction(), CoulombFriction(viscous=0.61, v_smooth=1e-3), LuGreFriction()],
    ids=["coulomb", "coulomb_smooth_viscous", "lugre"],
)
def test_normal_force_free_models_have_no_normal_component(model: ContactFriction) -> None:
    """Coulomb / LuGre friction lies in the tangent plane (f_f . n = 0) even if v, w are not."""
    rng = np.random.default_rng(2)
    for _ in range(N_SAMPLES):
        n = _random_normal(rng)
        v = rng.normal(scale=0.3, size=3)  # with a normal component
        w = rng.normal(scale=1e-4, size=model.state_size) if model.state_size else np.zeros(0)
        f = _force(model, v, n, w, rng.uniform(0.0, 50.0))
        assert abs(f @ n) < 1e-12 * max(1.0, float(np.linalg.norm(f)))
        if model.state_size:
            assert abs(model.state_derivative(v, n, w) @ n) < 1e-12  # the bristles stay tangential


# --- Coulomb ----------------------------------------------------------------------------------
def test_coulomb_magnitude_is_mu_lambda() -> None:
    """Coulomb's law, v_smooth = 0: |f_f| = mu |lambda| exactly, along v_t, for any speed."""
    model = CoulombFriction(mu=0.47)
    rng = np.random.default_rng(3)
    for _ in range(N_SAMPLES):
        n = _random_normal(rng)
        v = _random_tangential(rng, n, scale=10.0 ** rng.uniform(-6, 0))
        lam = rng.uniform(-40.0, 40.0)
        f = _force(model, v, n, np.zeros(0), lam)
        assert np.linalg.norm(f) == pytest.approx(0.47 * abs(lam), rel=1e-14)
        np.testing.assert_allclose(
            np.cross(f, v), 0.0, atol=1e-12 * float(np.linalg.norm(v)) * abs(lam)
        )
    assert np.linalg.norm(_force(model, np.zeros(3), n, np.zeros(0), 10.0)) == 0.0  # at rest


def test_coulomb_defaults_are_steel_on_aluminium() -> None:
    """Default mu = 0.47 (kinetic), LuGre mu_s = 0.61: the materials of Appendix B."""
    assert CoulombFriction().mu == MU_STEEL_ALUMINIUM_KINETIC == 0.47
    assert LuGreFriction().mu_c == 0.47 and LuGreFriction().mu_s == MU_STEEL_ALUMINIUM_STATIC


def test_smooth_coulomb_limits() -> None:
    """tanh-regularised Coulomb: -> mu |lambda| for |v| >> v_smooth, -> 0 as v -> 0."""
    mu, vs, lam = 0.47, 1e-3, 20.0
    model = CoulombFriction(mu=mu, v_smooth=vs)
    n = np.array([0.0, 0.0, 1.0])
    u = np.array([0.6, 0.8, 0.0])
    fast = np.linalg.norm(_force(model, 50 * vs * u, n, np.zeros(0), lam))
    assert fast == pytest.approx(mu * lam, rel=1e-12)  # tanh(50) = 1 - 7e-44
    mid = np.linalg.norm(_force(model, vs * u, n, np.zeros(0), lam))
    assert mid == pytest.approx(mu * lam * np.tanh(1.0), rel=1e-12)
    slow = [np.linalg.norm(_force(model, s * vs * u, n, np.zeros(0), lam)) for s in (1e-2, 1e-4)]
    assert slow[0] == pytest.approx(mu * lam * 1e-2, rel=1e-3)  # linear: a viscous zone
    assert slow[1] == pytest.approx(mu * lam * 1e-4, rel=1e-6)
    assert slow[1] < slow[0] < mid < fast


def test_coulomb_viscous_part_is_independent_of_lambda() -> None:
    """viscous term: a = c v_t (N s/m), added to the mu |lambda| term."""
    model = CoulombFriction(mu=0.3, viscous=0.61)
    n = np.array([0.0, 0.0, 1.0])
    v = np.array([0.1, -0.2, 0.05])
    a, b = model.coefficients(v, n, np.zeros(0))
    vt = np.array([0.1, -0.2, 0.0])
    np.testing.assert_allclose(a, 0.61 * vt, atol=1e-16)
    np.testing.assert_allclose(b, 0.3 * vt / np.linalg.norm(vt), atol=1e-16)


# --- the paper's model, eqs. (50)-(51) --------------------------------------------------------
def test_paper_friction_is_eq_50_51_with_table_iv() -> None:
    """f_f = B_v xdot + B_C sign(xdot) per axis, B_v = 0.61 I, B_C = 0.47 I (Table IV)."""
    model = PaperFriction()
    rng = np.random.default_rng(4)
    B_v = np.diag([TABLE_IV_B] * 3)  # eq. (50), linear part
    B_C = np.diag([TABLE_IV_CB] * 3)  # eq. (51), linear part
    velocities = list(rng.normal(scale=0.2, size=(N_SAMPLES, 3)))
    velocities += [np.zeros(3), np.array([0.0, 0.1, -0.1]), np.array([-1e-9, 0.0, 2.0])]
    for v in velocities:
        n = _random_normal(rng)
        expected = B_v @ v + B_C @ np.array([np.sign(c) for c in v])
        for lam in (0.0, 7.0, -12.0):  # independent of the normal force
            np.testing.assert_allclose(_force(model, v, n, np.zeros(0), lam), expected, atol=1e-15)


# --- LuGre (ref. [8]) -------------------------------------------------------------------------
@pytest.mark.parametrize("speed", [0.002, 0.01, 0.02, 0.2])
def test_lugre_steady_state_is_stribeck_curve(speed: float) -> None:
    """Steady sliding: friction coefficient is g(v) = mu_c + (mu_s - mu_c) exp(-(v/v_s)^2) [8]."""
    model = LuGreFriction()
    n = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)  # the 45-degree slope
    u = np.array([0.5, np.sqrt(0.5), 0.5])  # a unit tangent
    assert abs(u @ n) < 1e-15 and np.linalg.norm(u) == pytest.approx(1.0)
    v = speed * u
    w = _lugre_steady_state(model, v, n)
    np.testing.assert_allclose(model.state_derivative(v, n, w), 0.0, atol=1e-9)
    lam = 25.0
    f = _force(model, v, n, w, lam)
    g = 0.47 + (0.61 - 0.47) * np.exp(-((speed / 0.01) ** 2))
    assert np.linalg.norm(f) / lam == pytest.approx(g, rel=1e-8)
    np.testing.assert_allclose(f / np.linalg.norm(f), u, atol=1e-10)  # opposes sliding


def test_lugre_is_a_spring_before_sliding() -> None:
    """Pre-sliding: a small displacement x deflects the bristles, w ~ x, f = sigma0 |lambda| x."""
    model = LuGreFriction()
    n = np.array([0.0, 0.0, 1.0])
    u = np.array([1.0, 0.0, 0.0])
    x_total, v_slow = 2e-6, 1e-4  # 2 um, far below the break-away mu_s / sigma0 = 0.3 mm
    dt = 1e-4
    w = np.zeros(3)
    for _ in range(round(x_total / v_slow / dt)):  # move x_total at v_slow, explicit Euler
        w = w + dt * model.state_derivative(v_slow * u, n, w)
    lam = 30.0
    at_rest = _force(model, np.zeros(3), n, w, lam)  # stop: what force holds the tool?
    np.testing.assert_allclose(model.state_derivative(np.zeros(3), n, w), 0.0, atol=0)  # sticks
    spring = model.sigma0 * lam * x_total
    assert at_rest @ u == pytest.approx(spring, rel=1e-2)  # w = x (1 - O(sigma0 x / g))
    assert at_rest @ u < spring  # the bristles slip a little, never more than the displacement
    assert np.linalg.norm(at_rest - (at_rest @ u) * u) < 1e-15
    # the force at rest can hold the tool against tangential loads: stiction up to ~mu_s |lambda|
    assert 0.0 < at_rest @ u < model.mu_s * lam


def test_lugre_breakaway_bounded_by_static_coefficient() -> None:
    """However far the tool is pushed, sigma0 |w| <= mu_s: break-away at mu_s |lambda|."""
    model = LuGreFriction()
    n = np.array([0.0, 0.0, 1.0])
    rng = np.random.default_rng(5)
    w = np.zeros(3)
    dt = 1e-5
    for _ in range(5000):
        v = _random_tangential(rng, n, scale=0.05)
        w = w + dt * model.state_derivative(v, n, w)
        assert model.sigma0 * np.linalg.norm(w) <= model.mu_s * (1 + 1e-9)


@pytest.mark.parametrize("speed", [2e-4, 5e-4, 1e-3])
def test_lugre_force_off_steady_state_has_the_bristle_damping(speed: float) -> None:
    """Away from steady state (dw/dt != 0) the force is, with every term of ref. [8] written out
    here, |lambda| (sigma0 w_t + sigma1 exp(-(|v_t|/v_d)^2) dw_t/dt) + sigma2 v_t, and
    dw/dt = v_t - sigma0 |v_t| w_t / g(|v_t|); the damping term is a sizeable part of it."""
    model = LuGreFriction(sigma2=0.3)
    n = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)
    rng = np.random.default_rng(int(speed * 1e6))
    for _ in range(10):
        v = _random_tangential(rng, n)
        v = speed * v / np.linalg.norm(v) + 0.02 * n  # a normal part too (projected away)
        w = rng.normal(scale=1e-4, size=3)  # some deflection, not the steady one
        vt = v - (v @ n) * n
        wt = w - (w @ n) * n
        sp = np.linalg.norm(vt)
        g = model.mu_c + (model.mu_s - model.mu_c) * np.exp(-((sp / model.v_s) ** 2))
        dw = vt - model.sigma0 * sp * wt / g
        s1 = model.sigma1 * np.exp(-((sp / model.v_d) ** 2))
        lam = 40.0
        expected = lam * (model.sigma0 * wt + s1 * (dw - (dw @ n) * n)) + model.sigma2 * vt
        np.testing.assert_allclose(model.state_derivative(v, n, w), dw, rtol=1e-12, atol=1e-15)
        assert np.linalg.norm(dw) > 0.1 * speed  # off the steady state
        damping = lam * s1 * np.linalg.norm(dw - (dw @ n) * n)
        assert damping > 1e-3 * np.linalg.norm(expected)
        np.testing.assert_allclose(_force(model, v, n, w, lam), expected, rtol=1e-12, atol=1e-14)


# --- joint friction and perturbation (eq. 1) --------------------------------------------------
def test_joint_friction_formula() -> None:
    """tau_f = viscous qdot + coulomb sign(qdot), or tanh(qdot / v_smooth) when smoothed."""
    visc = (0.5, 1.0, 1.5, 0.1, 0.2, 0.3)
    coul = (2.0, 1.0, 0.5, 0.3, 0.2, 0.1)
    hard = JointFriction(viscous=visc, coulomb=coul)
    smooth = JointFriction(viscous=visc, coulomb=coul, v_smooth=0.01)
    rng = np.random.default_rng(6)
    for _ in range(N_SAMPLES):
        dq = rng.normal(scale=0.5, size=6)
        dq[rng.integers(6)] = 0.0
        np.testing.assert_allclose(
            hard.torque(dq), np.array(visc) * dq + np.array(coul) * np.sign(dq), atol=1e-15
        )
        np.testing.assert_allclose(
            smooth.torque(dq), np.array(visc) * dq + np.array(coul) * np.tanh(dq / 0.01), atol=1e-15
        )
        assert np.all(hard.torque(dq) * dq >= 0.0)  # dissipative joint by joint
    assert JointFriction().is_zero and not hard.is_zero
    np.testing.assert_array_equal(JointFriction().torque(rng.normal(size=6)), 0.0)


def test_perturbation_formula_and_bounds() -> None:
    """tau_p = A sin(2 pi f t + phase): bounded by A, derivative bounded by 2 pi f A (Section 2)."""
    amp = (1.0, 2.0, 0.5, 0.0, 0.3, 0.1)
    phase = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5)
    f = 3.0
    pert = Perturbation(amplitude=amp, frequency=f, phase=phase)
    A = np.array(amp)
    t = np.linspace(0.0, 2.0, 20001)
    tau = np.array([pert.torque(ti) for ti in t])
    for i in (0, 1000, 12345):
        np.testing.assert_allclose(
            tau[i], A * np.sin(2 * np.pi * f * t[i] + np.array(phase)), atol=1e-15
        )
    assert np.all(np.abs(tau) <= A + 1e-15)
    assert np.abs(tau).max(axis=0) == pytest.approx(A, rel=1e-6)  # the bound is attained
    rate = np.diff(tau, axis=0) / np.diff(t)[:, None]
    bound = 2 * np.pi * f * A
    assert np.all(np.abs(rate) <= bound + 1e-9)
    assert np.abs(rate).max(axis=0) == pytest.approx(bound, rel=1e-4)
    assert Perturbation().is_zero and not pert.is_zero


# --- a model added by the recipe of docs/architecture.md: Stribeck -----------------------------
def test_stribeck_follows_its_curve_written_out() -> None:
    """f_f = |lambda| g(|v_t|) tanh(|v_t| / v_smooth) v_t/|v_t| + viscous v_t with
    g = mu_c + (mu_s - mu_c) exp(-(|v_t|/v_s)^2), the normal velocity left out."""
    import math

    from sim.model.friction import StribeckFriction

    f = StribeckFriction(mu_c=0.3, mu_s=0.5, v_s=0.01, v_smooth=1e-3, viscous=2.0)
    n = np.array([0.0, 0.0, 1.0])
    for speed in (1e-4, 1e-3, 0.005, 0.01, 0.05, 0.3):
        v = np.array([0.6 * speed, 0.8 * speed, 0.7])  # +0.7 m/s along the normal: ignored
        a, b = f.coefficients(v, n, np.zeros(0))
        vt = np.array([0.6 * speed, 0.8 * speed, 0.0])
        g = 0.3 + 0.2 * math.exp(-((speed / 0.01) ** 2))
        np.testing.assert_allclose(b, g * math.tanh(speed / 1e-3) * vt / speed, rtol=1e-12)
        np.testing.assert_allclose(a, 2.0 * vt, rtol=1e-12)
    assert f.coefficients(np.zeros(3), n, np.zeros(0))[1].tolist() == [0.0, 0.0, 0.0]


def test_stribeck_is_lugres_steady_state() -> None:
    """LuGre sliding steadily (dw/dt = 0: w = g(v) v_t / (sigma0 |v_t|)) gives the Stribeck
    coefficient g(v): the two models agree where LuGre's bristles have settled."""
    from sim.model.friction import StribeckFriction

    lugre = LuGreFriction(mu_c=0.3, mu_s=0.5, v_s=0.01, sigma0=2000.0, sigma1=0.0)
    stribeck = StribeckFriction(mu_c=0.3, mu_s=0.5, v_s=0.01, v_smooth=1e-9)
    n = np.array([0.0, 0.0, 1.0])
    for speed in (0.002, 0.01, 0.05):
        v = np.array([speed, 0.0, 0.0])
        g = 0.3 + 0.2 * np.exp(-((speed / 0.01) ** 2))
        w = np.array([g / 2000.0, 0.0, 0.0])  # the fixed point of dw = v - sigma0 |v| w / g
        np.testing.assert_allclose(lugre.state_derivative(v, n, w), 0.0, atol=1e-12)
        np.testing.assert_allclose(
            lugre.coefficients(v, n, w)[1], stribeck.coefficients(v, n, np.zeros(0))[1],
            rtol=1e-6, atol=1e-12,
        )  # fmt: skip


def test_stribeck_reaches_every_reader_through_the_run_model() -> None:
    """By the recipe (friction.py and one entry of sim.spec.FRICTION_FIELDS): a --set name, a
    JSON round trip, the live lab's friction form, and a closed-loop run."""
    from app.ui.panel import friction_overrides
    from sim.engine.runner import run
    from sim.experiments import get_preset, with_overrides
    from sim.model.friction import StribeckFriction
    from sim.spec import from_json, to_json, values

    s = with_overrides(get_preset("exp2"), {"friction": "stribeck", "mu": 0.2, "v_s": 0.02})
    assert s.friction == StribeckFriction(mu_c=0.2, v_s=0.02)
    assert values(s)["mu"] == 0.2 and from_json(to_json(s)) == s
    form = friction_overrides("stribeck", 0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    assert with_overrides(s, form).friction.mu_c == 0.25  # type: ignore[attr-defined]
    trace = run(s, duration=2.0)
    assert trace.status == "finished"
    ff = np.linalg.norm(trace.data["f_f"][50:], axis=1)
    lam = trace.data["lambda"][50:]
    assert np.all(ff <= 0.61 * lam + 1e-9) and ff.mean() > 0.1 * 0.2 * lam.mean()
