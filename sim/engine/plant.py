"""The constrained plant: the A465 with motors on a surface, Appendix B, integrated between samples.

    (H + D_n^-1 D_j) qdd + C qd + (D + D_n^-1 D_f) qd + g
        = D_n^-1 D_K V - tau_f(qd) - tau_p(t) - J^T (J_phix^T lambda + f_f)        (Appendix B)

The contact force lambda follows from eq. (52) with the second derivative of the constraint
replaced by the stable Baumgarte form of eq. (54), phi_dd + alpha phi_d + beta phi = 0:

    lambda = (A M^-1 A^T)^-1 [alpha phi_d + beta phi + Adot qd + A M^-1 (tau - J^T f_f)]

with A = J_phix J (1x6) and Adot qd = J_phix Jdot qd + Jdot_phix J qd (the surface's curvature).
Contact friction f_f = a + |lambda| b is affine in lambda (sim.model.friction), so lambda and f_f
are solved together. The input V is held constant over a sampling period T (zero-order hold)
and the state (q, qd, friction state w) is integrated in `substeps` = ceil(T / max_step) equal
steps h by one of two integrators (PlantConfig.integrator, the setting `integrator`):

  rk4  classical Runge-Kutta 4, four evaluations of the dynamics per step (fourth order:
       tests/test_plant.py); the Section 4 presets (T = 10 ms, h = 1 ms).
  ab2  Adams-Bashforth 2, x_{n+1} = x_n + h (3/2 f(x_n) - 1/2 f(x_{n-1})): one evaluation per
       step. The slope at x_{n-1} is taken with this sample's V and contact mode: the V-free
       part of its evaluation (M and its Cholesky factor, C qd + g, J, the friction's a, b) is
       kept and only eq. (52) is solved again, so V's jump at a sample does not enter the
       extrapolation. The first step of a run is forward Euler. Second order
       (tests/test_plant.py). sec5 (T = h = 0.1 ms) uses it: against RK4 at h / 16, lambda
       in 10 ms means within 0.01 N (a tenth of the 0.1 N residual of Fig. 21b; measured
       9e-4 N over 0.5 s) and p within 1 um (measured 6e-8 m); RK4 at h is no closer in
       lambda (the controller's sign(s1) makes V and so lambda chatter sample to sample). At
       h = 1 ms it is off by 0.4 N (sec5 at T = 10 ms): not used there (AB2_MAX_STEP).
       It makes a sec5 sample's plant about 2.2x cheaper (docs/performance.md).

The arithmetic is written once, as numba kernels (`evaluate_state`, `evaluate_input`,
`plant_step`); `Plant` below calls them one sample at a time and the compiled loop of
sim.engine.loop calls the same kernels many samples per call. This module is the only one that
knows the dynamics; the controller sees what sim.engine.sensors reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin
from numba import njit
from numpy.typing import NDArray

from sim.engine.dynamics import (
    Chain,
    ChainParams,
    cholesky,
    cholesky_solve,
    dynamics,
    kinematics,
    workspace,
)
from sim.engine.sensors import Sensors
from sim.model.friction import (
    ContactFriction,
    FrictionParams,
    JointFriction,
    JointFrictionParams,
    NoFriction,
    Perturbation,
    PerturbationParams,
    contact_friction,
    joint_friction,
    perturbation,
)
from sim.model.kernel import ALLOCATING, INLINED, KERNEL
from sim.model.robot import A465
from sim.model.surfaces import (
    Surface,
    SurfaceParams,
    surface_curvature,
    surface_gradient,
    surface_phi,
)

Vector = NDArray[np.float64]

ALPHA_PAPER = 300.0  # eq. (54) [1/s]
BETA_PAPER = 22500.0  # eq. (54) [1/s^2]
#: Most contact events (lift-off, touch-down) one plant_step call records.
MAX_EVENTS = 16
#: The plant's integrators (PlantConfig.integrator, RunSettings.integrator).
INTEGRATORS = ("rk4", "ab2")
#: [s] The longest step at which Adams-Bashforth 2 is used by choice: at 0.1 ms sec5 is within
#: the paper's resolution of a 16 times finer RK4 solution, at 1 ms it is not (tests/test_plant.py).
AB2_MAX_STEP = 1e-4
#: The plant's status ps, kept between calls: t, lambda, phi, in contact, events of the call,
#: and the Adams-Bashforth history (PS_HIST 0: none; 1: the state of the step before is kept at
#: PS_TPREV.. ; 2: and its evaluation is held in the caller's history scratch H).
PS_T, PS_LAM, PS_PHI, PS_CONTACT, PS_EVENTS, PS_HIST = 0, 1, 2, 3, 4, 5
PS_TPREV, PS_QPREV, PS_DQPREV, PS_WPREV = 6, 7, 13, 19
PS_WIDTH = 22

__all__ = [
    "ALPHA_PAPER",
    "BETA_PAPER",
    "ContactError",
    "ContactState",
    "Plant",
    "PlantConfig",
    "PlantEvent",
    "PlantParams",
    "Sensors",
    "plant_params",
]


@dataclass(frozen=True)
class PlantConfig:
    """Everything about the world the controller does not know."""

    surface: Surface
    friction: ContactFriction = field(default_factory=NoFriction)
    joint_friction: JointFriction = field(default_factory=JointFriction)
    perturbation: Perturbation = field(default_factory=Perturbation)
    alpha: float = ALPHA_PAPER  # eq. (54)
    beta: float = BETA_PAPER  # eq. (54)
    contact: Literal["bilateral", "unilateral"] = "bilateral"
    max_step: float = 1e-4  # [s] longest integration step; substeps = ceil(T / max_step)
    sensors: Sensors = field(default_factory=Sensors)
    integrator: Literal["rk4", "ab2"] = "rk4"  # see the module's doc

    def __post_init__(self) -> None:
        if not (self.alpha > 0 and self.beta > 0):
            raise ValueError(
                f"eq. (54) needs alpha > 0 and beta > 0, got {self.alpha}, {self.beta}"
            )
        if not self.max_step > 0:
            raise ValueError(f"max_step must be positive, got {self.max_step}")
        if self.contact not in ("bilateral", "unilateral"):
            raise ValueError(f"contact must be 'bilateral' or 'unilateral', got {self.contact!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")


class PlantParams(NamedTuple):
    """The plant as its kernels read it (by name)."""

    chain: ChainParams
    k_volt: Vector  # D_n^-1 D_K [N m/V]
    viscous: Vector  # D + D_n^-1 D_f [N m s/rad]
    surface: SurfaceParams
    friction: FrictionParams
    joint: JointFrictionParams
    perturbation: PerturbationParams
    alpha: float  # eq. (54) [1/s]
    beta: float  # eq. (54) [1/s^2]
    unilateral: bool
    ab2: bool  # Adams-Bashforth 2 (else Runge-Kutta 4)


def plant_params(chain: Chain, config: PlantConfig) -> PlantParams:
    """Pack a chain and a PlantConfig for the kernels."""
    return PlantParams(
        chain=chain.params(),
        k_volt=chain.k_volt,
        viscous=chain.viscous,
        surface=config.surface.params(),
        friction=config.friction.params(),
        joint=config.joint_friction.params(),
        perturbation=config.perturbation.params(),
        alpha=float(config.alpha),
        beta=float(config.beta),
        unilateral=config.contact == "unilateral",
        ab2=config.integrator == "ab2",
    )


class PlantWork(NamedTuple):
    """Scratch of one plant evaluation (allocated once per compiled call)."""

    wk: tuple  # sim.engine.dynamics.workspace
    M: Vector  # (n, n) H + D_n^-1 D_j
    L: Vector  # (n, n) its Cholesky factor
    Ld: Vector  # (n,) 1 / diag L
    J: Vector  # (6, n) tool Jacobian
    R: Vector  # (3, 3) tool orientation 0R_n
    acc: Vector  # (6,) Jdot qd
    nle: Vector  # C qd + g
    vdq: Vector  # viscous torque
    jft: Vector  # joint friction torque
    ptq: Vector  # perturbation torque
    A: Vector  # J_phix J
    rb: Vector  # J^T b
    r0: Vector  # tau - J^T a
    x0: Vector  # M^-1 r0
    xA: Vector  # M^-1 A^T
    xb: Vector  # M^-1 J^T b
    qdd: Vector
    qt: Vector  # q of the Runge-Kutta stage
    dqt: Vector
    wt: Vector  # (3,) w of the stage
    p: Vector  # (3,) tool position
    grad: Vector  # (3,) grad phi
    v: Vector  # (3,) tool velocity
    omega: Vector  # (3,) tool angular velocity
    nh: Vector  # (3,) unit normal
    a: Vector  # (3,) f_f = a + |lambda| b
    b: Vector
    f_f: Vector
    dw: Vector  # (3,) dw/dt of the friction state
    KQ: Vector  # (4, n) Runge-Kutta slopes of q
    KV: Vector  # (4, n) of qd
    KW: Vector  # (4, 3) of w
    sv: Vector  # scalars: phi, phi_dot, Adot qd, A M^-1 A^T, A M^-1 J^T b
    ev: Vector  # lambda, phi, phi_dot, status, lambda pressing, lambda pulling


@njit(**ALLOCATING)
def plant_work(n):
    """Scratch arrays of one plant (see PlantWork)."""
    return PlantWork(
        workspace(n), np.zeros((n, n)), np.zeros((n, n)), np.zeros(n), np.zeros((6, n)),
        np.zeros((3, 3)), np.zeros(6), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),
        np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),
        np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(3), np.zeros(3), np.zeros(3),
        np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
        np.zeros(3), np.zeros((4, n)), np.zeros((4, n)), np.zeros((4, 3)), np.zeros(5),
        np.zeros(6),
    )  # fmt: skip


@njit(**INLINED)
def evaluate_state(t, q, dq, w, P, B):
    """The part of one evaluation that does not depend on V: M, C qd + g, J, Jdot qd, the
    friction coefficients (a, b) and dw/dt, and the V-free parts of eq. (52)."""
    n = q.shape[0]
    J, acc, grad, v, nh, p = B.J, B.acc, B.grad, B.v, B.nh, B.p
    kinematics(P.chain, B.wk, q, B.R, p, J)
    dynamics(P.chain, B.wk, dq, B.R, B.M, B.nle, acc)
    for a in range(3):
        sv = 0.0
        so = 0.0
        for j in range(n):
            sv += J[a, j] * dq[j]
            so += J[3 + a, j] * dq[j]
        v[a] = sv
        B.omega[a] = so
    for i in range(n):
        B.vdq[i] = P.viscous[i] * dq[i]
    joint_friction(P.joint, dq, B.jft)
    perturbation(P.perturbation, t, B.ptq)
    surface_gradient(P.surface, p, grad)
    phi = surface_phi(P.surface, p)
    phi_dot = grad[0] * v[0] + grad[1] * v[1] + grad[2] * v[2]
    gn = math.sqrt(grad[0] * grad[0] + grad[1] * grad[1] + grad[2] * grad[2])
    nh[0], nh[1], nh[2] = grad[0] / gn, grad[1] / gn, grad[2] / gn
    contact_friction(P.friction, v, nh, w, B.a, B.b, B.dw)
    b = B.b
    for j in range(n):
        B.A[j] = grad[0] * J[0, j] + grad[1] * J[1, j] + grad[2] * J[2, j]  # J_phi, eq. (6)
        B.rb[j] = J[0, j] * b[0] + J[1, j] * b[1] + J[2, j] * b[2]
    Adot = grad[0] * acc[0] + grad[1] * acc[1] + grad[2] * acc[2]
    Adot = Adot + surface_curvature(P.surface, v)
    cholesky(B.M, B.L, B.Ld)
    cholesky_solve(B.L, B.Ld, B.A, B.xA)
    AxA = 0.0
    for j in range(n):
        AxA += B.A[j] * B.xA[j]
    Axb = 0.0
    if b[0] != 0.0 or b[1] != 0.0 or b[2] != 0.0:
        cholesky_solve(B.L, B.Ld, B.rb, B.xb)
        for j in range(n):
            Axb += B.A[j] * B.xb[j]
    else:  # f_f does not grow with |lambda|: M^-1 0 = 0
        for j in range(n):
            B.xb[j] = 0.0
    B.sv[0], B.sv[1], B.sv[2], B.sv[3], B.sv[4] = phi, phi_dot, Adot, AxA, Axb


@njit(**KERNEL)
def evaluate_input(V, P, B, active):
    """The rest of one evaluation for this V: tau, lambda (eqs. 52 and 54), qdd and f_f.

    active: the contact holds (bilateral, or unilateral and in contact); else lambda = 0.
    Writes B.ev = [lambda, phi, phi_dot, status, lambda pressing, lambda pulling]; status 1:
    no consistent lambda (Painleve's paradox, ContactError).
    """
    n = V.shape[0]
    J, a, b = B.J, B.a, B.b
    phi, phi_dot, Adot, AxA, Axb = B.sv[0], B.sv[1], B.sv[2], B.sv[3], B.sv[4]
    for i in range(n):
        ti = P.k_volt[i] * V[i] - B.vdq[i] - B.nle[i] - B.jft[i] - B.ptq[i]
        B.r0[i] = ti - (J[0, i] * a[0] + J[1, i] * a[1] + J[2, i] * a[2])
    cholesky_solve(B.L, B.Ld, B.r0, B.x0)
    Ax0 = 0.0
    for j in range(n):
        Ax0 += B.A[j] * B.x0[j]
    free = Ax0 + Adot + P.alpha * phi_dot + P.beta * phi
    status = 0.0
    lam = 0.0
    lam_press = 0.0
    lam_pull = 0.0
    if active:
        lam = free / (AxA + Axb)  # assuming lambda >= 0: |lambda| = lambda
        lam_press = lam
        if lam < 0.0 or AxA + Axb <= 0.0:
            lam_pull = free / (AxA - Axb)  # |lambda| = -lambda (bilateral pulling)
            if lam_pull > 0.0 or AxA - Axb <= 0.0:
                status = 1.0
            lam = lam_pull
    abs_lam = abs(lam)
    for j in range(n):
        B.qdd[j] = B.x0[j] - B.xA[j] * lam - B.xb[j] * abs_lam
    for k in range(3):
        B.f_f[k] = a[k] + abs_lam * b[k]
    B.ev[0] = lam
    B.ev[1] = phi
    B.ev[2] = phi_dot
    B.ev[3] = status
    B.ev[4] = lam_press
    B.ev[5] = lam_pull


@njit(**INLINED)
def plant_step(P, B, H, q, dq, w, ps, V, nsub, h, info, events, fresh):
    """Hold V for nsub steps of h (T = nsub h) and evaluate the state at t + T.

    Runge-Kutta 4, or Adams-Bashforth 2 if P.ab2 (see the module's doc). ps (layout PS_*) is
    updated; q, dq, w in place; B holds the final state's evaluation (p, v, omega, f_f, ...),
    what the next sample measures; H is the scratch of Adams-Bashforth's history (the caller's,
    set ps[PS_HIST] = 1 when H is new). nsub = 0: only that evaluation (the plant's initial
    state). fresh: B already holds the V-free evaluation of this very state (the last call's
    final state). Unilateral contact: lift-off when lambda would pull, touch-down when phi
    reaches 0 and the contact would press (at phi >= 0 a pulling lambda means the tool leaves by
    itself), checked at every step, each logged as a row [t, kind (1 lift-off, 2 touch-down),
    lambda, phi] of events. Returns False on a ContactError, with info = [t, lambda pressing,
    lambda pulling].
    """
    if P.ab2:
        return _ab2_step(P, B, H, q, dq, w, ps, V, nsub, h, info, events, fresh)
    return _rk4_step(P, B, q, dq, w, ps, V, nsub, h, info, events, fresh)


@njit(**KERNEL)
def _contact_switch(V, P, B, ps, events, te, active):
    """After a step of a unilateral contact: lift off / touch down (see plant_step)."""
    kind = 0.0
    if active and B.ev[0] < 0.0:
        kind = 1.0
        ps[PS_CONTACT] = 0.0
    elif not active and B.ev[1] >= 0.0:
        evaluate_input(V, P, B, True)  # would the contact press (eq. 52)?
        if B.ev[0] >= 0.0 and B.ev[3] == 0.0:
            kind = 2.0
            ps[PS_CONTACT] = 1.0
        else:  # it would pull: the tool leaves the material by itself, stays free
            evaluate_input(V, P, B, False)
    if kind != 0.0:
        m = int(ps[PS_EVENTS])
        if m < events.shape[0]:
            events[m, 0], events[m, 1] = te, kind
            events[m, 2], events[m, 3] = B.ev[0], B.ev[1]
        ps[PS_EVENTS] = m + 1
        evaluate_input(V, P, B, ps[PS_CONTACT] != 0.0)


@njit(**KERNEL)
def _rk4_step(P, B, q, dq, w, ps, V, nsub, h, info, events, fresh):
    """plant_step by classical Runge-Kutta 4: four evaluations per step."""
    n = q.shape[0]
    KQ, KV, KW, qt, dqt, wt = B.KQ, B.KV, B.KW, B.qt, B.dqt, B.wt
    t = ps[0]
    h2 = h / 2
    h6 = h / 6
    last = 4 * nsub
    ps[PS_HIST] = 0.0  # no Adams-Bashforth history across a Runge-Kutta sample
    for e in range(last + 1):
        stage = e % 4
        if stage == 0:  # k1 of a step, and the final state: at (t, q, dq, w)
            te = t
            for i in range(n):
                qt[i] = q[i]
                dqt[i] = dq[i]
            for i in range(3):
                wt[i] = w[i]
        else:  # k2, k3 at t + h/2 from k1, k2; k4 at t + h from k3
            hs = h if stage == 3 else h2
            te = t + hs
            for i in range(n):
                qt[i] = q[i] + hs * KQ[stage - 1, i]
                dqt[i] = dq[i] + hs * KV[stage - 1, i]
            for i in range(3):
                wt[i] = w[i] + hs * KW[stage - 1, i]
        if not (e == 0 and fresh):
            evaluate_state(te, qt, dqt, wt, P, B)
        active = (not P.unilateral) or ps[3] != 0.0
        evaluate_input(V, P, B, active)
        if stage == 0 and P.unilateral and e > 0:  # after a step: lift off / touch down
            _contact_switch(V, P, B, ps, events, te, active)
        if B.ev[3] != 0.0:
            info[0], info[1], info[2] = te, B.ev[4], B.ev[5]
            return False
        if e == last:
            break
        for i in range(n):
            KQ[stage, i] = dqt[i]
            KV[stage, i] = B.qdd[i]
        for i in range(3):
            KW[stage, i] = B.dw[i]
        if stage == 3:
            for i in range(n):
                q[i] = q[i] + h6 * (KQ[0, i] + 2 * KQ[1, i] + 2 * KQ[2, i] + KQ[3, i])
                dq[i] = dq[i] + h6 * (KV[0, i] + 2 * KV[1, i] + 2 * KV[2, i] + KV[3, i])
            for i in range(3):
                w[i] = w[i] + h6 * (KW[0, i] + 2 * KW[1, i] + 2 * KW[2, i] + KW[3, i])
            t = t + h
    ps[0] = t
    ps[1] = B.ev[0]
    ps[2] = B.ev[1]
    return True


@njit(**KERNEL)
def _keep_evaluation(B, H):
    """Copy the V-free evaluation held in B (what evaluate_input reads) to H."""
    n = B.vdq.shape[0]
    for i in range(n):
        H.vdq[i], H.nle[i], H.jft[i], H.ptq[i] = B.vdq[i], B.nle[i], B.jft[i], B.ptq[i]
        H.A[i], H.xA[i], H.xb[i], H.Ld[i] = B.A[i], B.xA[i], B.xb[i], B.Ld[i]
        for j in range(i + 1):
            H.L[i, j] = B.L[i, j]
        for a in range(3):
            H.J[a, i] = B.J[a, i]
    for a in range(3):
        H.a[a], H.b[a], H.dw[a] = B.a[a], B.b[a], B.dw[a]
    for a in range(5):
        H.sv[a] = B.sv[a]


@njit(**INLINED)
def _ab2_step(P, B, H, q, dq, w, ps, V, nsub, h, info, events, fresh):
    """plant_step by Adams-Bashforth 2: one evaluation of the state per step.

    x_{n+1} = x_n + h (3/2 f(x_n) - 1/2 f(x_{n-1})), both slopes with this sample's V and
    contact mode: the V-free part of the evaluation at x_{n-1} is kept (H) and only its input
    part (evaluate_input, eq. 52) is computed again, so the held V's jump at a sample does not
    enter the extrapolation. The first step of a run (no history) is forward Euler.
    """
    n = q.shape[0]
    qt, dqt, wt = B.qt, B.dqt, B.wt
    t = ps[0]
    for e in range(nsub + 1):
        if not (e == 0 and fresh):
            evaluate_state(t, q, dq, w, P, B)
        active = (not P.unilateral) or ps[PS_CONTACT] != 0.0
        evaluate_input(V, P, B, active)
        if P.unilateral and e > 0:  # after a step: lift off / touch down
            _contact_switch(V, P, B, ps, events, t, active)
            active = (not P.unilateral) or ps[PS_CONTACT] != 0.0
        if B.ev[3] != 0.0:
            info[0], info[1], info[2] = t, B.ev[4], B.ev[5]
            return False
        if e == nsub:
            break
        if ps[PS_HIST] == 1.0:  # the step before's state is kept, H is not evaluated yet
            for i in range(n):
                H.qt[i], H.dqt[i] = ps[PS_QPREV + i], ps[PS_DQPREV + i]
            for i in range(3):
                H.wt[i] = ps[PS_WPREV + i]
            evaluate_state(ps[PS_TPREV], H.qt, H.dqt, H.wt, P, H)
            ps[PS_HIST] = 2.0
        if ps[PS_HIST] == 2.0:
            evaluate_input(V, P, H, active)
            for i in range(n):
                qt[i] = q[i] + h * (1.5 * dq[i] - 0.5 * H.dqt[i])
                dqt[i] = dq[i] + h * (1.5 * B.qdd[i] - 0.5 * H.qdd[i])
            for i in range(3):
                wt[i] = w[i] + h * (1.5 * B.dw[i] - 0.5 * H.dw[i])
        else:  # the first step: forward Euler
            for i in range(n):
                qt[i] = q[i] + h * dq[i]
                dqt[i] = dq[i] + h * B.qdd[i]
            for i in range(3):
                wt[i] = w[i] + h * B.dw[i]
        # x_n and its evaluation become the history; x_{n+1} the state
        _keep_evaluation(B, H)
        ps[PS_TPREV] = t
        for i in range(n):
            ps[PS_QPREV + i], ps[PS_DQPREV + i] = q[i], dq[i]
            H.qt[i], H.dqt[i] = q[i], dq[i]
            q[i], dq[i] = qt[i], dqt[i]
        for i in range(3):
            ps[PS_WPREV + i] = w[i]
            H.wt[i] = w[i]
            w[i] = wt[i]
        ps[PS_HIST] = 2.0
        t = t + h
    ps[0] = t
    ps[1] = B.ev[0]
    ps[2] = B.ev[1]
    return True


def plant_status() -> Vector:
    """A plant's status ps at the start (layout PS_*): t = 0, in contact, no history."""
    ps = np.zeros(PS_WIDTH)
    ps[PS_CONTACT] = 1.0
    return ps


#: The plant's outputs at the current state kept between calls in one flat array.
PO_P, PO_R, PO_V, PO_OMEGA, PO_FF, PO_QDD = 0, 3, 12, 15, 18, 21
PO_LAM, PO_PHI, PO_PHIDOT = 27, 28, 29
PO_WIDTH = 30


@njit(**KERNEL)
def save_outputs(B, po):
    """Copy the evaluation held in B (p, R, v, omega, f_f, qdd, lambda, phi, phi_dot) to po."""
    for a in range(3):
        po[PO_P + a] = B.p[a]
        po[PO_V + a] = B.v[a]
        po[PO_OMEGA + a] = B.omega[a]
        po[PO_FF + a] = B.f_f[a]
        for b in range(3):
            po[PO_R + 3 * a + b] = B.R[a, b]
    for i in range(6):
        po[PO_QDD + i] = B.qdd[i]
    po[PO_LAM] = B.ev[0]
    po[PO_PHI] = B.ev[1]
    po[PO_PHIDOT] = B.ev[2]


@dataclass(frozen=True)
class ContactState:
    """The plant's outputs at one instant (for the trace; the controller gets `measure()`)."""

    t: float
    q: Vector
    dq: Vector
    qdd: Vector
    p: Vector  # tool position [m]
    pdot: Vector  # tool velocity [m/s]
    R: Vector  # 0R_n
    omega: Vector  # tool angular velocity [rad/s]
    lam: float  # contact force lambda [N], > 0 pressing
    f_f: Vector  # contact friction [N]
    phi: float  # constraint value [m]
    phi_dot: float
    in_contact: bool


def state_from(t: float, q: Vector, dq: Vector, po: Vector, in_contact: bool) -> ContactState:
    """A ContactState from the outputs saved by save_outputs (copies)."""
    return ContactState(
        t=float(t),
        q=np.array(q),
        dq=np.array(dq),
        qdd=np.array(po[PO_QDD : PO_QDD + 6]),
        p=np.array(po[PO_P : PO_P + 3]),
        pdot=np.array(po[PO_V : PO_V + 3]),
        R=np.array(po[PO_R : PO_R + 9]).reshape(3, 3),
        omega=np.array(po[PO_OMEGA : PO_OMEGA + 3]),
        lam=float(po[PO_LAM]),
        f_f=np.array(po[PO_FF : PO_FF + 3]),
        phi=float(po[PO_PHI]),
        phi_dot=float(po[PO_PHIDOT]),
        in_contact=bool(in_contact),
    )


def contact_state(t: float, q: Vector, dq: Vector, B: PlantWork, in_contact: bool) -> ContactState:
    """Copies of an evaluation held in B (after plant_step) as a ContactState."""
    return ContactState(
        t=float(t),
        q=np.array(q),
        dq=np.array(dq),
        qdd=B.qdd.copy(),
        p=B.p.copy(),
        pdot=B.v.copy(),
        R=B.R.copy(),
        omega=B.omega.copy(),
        lam=float(B.ev[0]),
        f_f=B.f_f.copy(),
        phi=float(B.ev[1]),
        phi_dot=float(B.ev[2]),
        in_contact=bool(in_contact),
    )


class ContactError(RuntimeError):
    """The contact problem has no consistent solution (friction too large: Painleve's paradox)."""

    def __init__(self, t: float, lam_press: float, lam_pull: float) -> None:
        super().__init__(
            f"at t = {t:.6f} s the contact force has no consistent value (pressing gives "
            f"{lam_press:.3g} N, pulling {lam_pull:.3g} N): the friction coefficient is too "
            "large for this configuration (Painleve's paradox)"
        )
        self.t = t


@dataclass(frozen=True)
class PlantEvent:
    t: float
    kind: Literal["lift_off", "touch_down"]
    lam: float
    phi: float


def substeps(T: float, max_step: float) -> int:
    """Runge-Kutta steps per sample: ceil(T / max_step), at least 1."""
    return max(1, math.ceil(T / max_step - 1e-9))


class Plant:
    """The A465 on a surface, stepped one sampling period at a time with V held constant.

    Calls the kernels of this module (the compiled loop's, one sample per call). `measure`
    applies the sensors of sim.engine.sensors.
    """

    def __init__(
        self,
        robot: A465,
        config: PlantConfig,
        q0: Vector,
        dq0: Vector | None = None,
        V0: Vector | None = None,
    ) -> None:
        """V0: the input held before the first sample (sim.engine.initial; default 0 V)."""
        self.robot = robot
        self.config = config
        self.chain = Chain(robot)
        self.q = np.array(q0, dtype=float)
        self.dq = np.zeros(6) if dq0 is None else np.array(dq0, dtype=float)
        self._w3 = np.zeros(3)
        self._w3[: config.friction.state_size] = config.friction.initial_state()
        self.V = np.zeros(6) if V0 is None else np.array(V0, dtype=float)
        self.events: list[PlantEvent] = []
        self._ps = plant_status()
        self._work = plant_work(6)
        self._hist = plant_work(6)  # Adams-Bashforth's history (PlantConfig.integrator)
        self._events = np.zeros((MAX_EVENTS, 4))
        self._info = np.zeros(3)
        self._params = plant_params(self.chain, config)
        self._sensors = config.sensors.start()
        self._step(0, 0.0)

    @property
    def t(self) -> float:
        return float(self._ps[0])

    @property
    def w(self) -> Vector:
        """The contact friction model's state (LuGre: the bristle deflection [m])."""
        return self._w3[: self.config.friction.state_size].copy()

    @property
    def in_contact(self) -> bool:
        return bool(self._ps[3] != 0.0)

    # --- changing the world between two samples ------------------------------------------------
    def reconfigure(self, **changes: object) -> None:
        """Replace fields of the config (surface, friction, ...) from the next sample on."""
        new = replace(self.config, **changes)  # type: ignore[arg-type]
        if type(new.friction) is not type(self.config.friction):
            self._w3[:] = 0.0
            self._w3[: new.friction.state_size] = new.friction.initial_state()
        if new.sensors != self.config.sensors:
            self._sensors = new.sensors.start()
        self.config = new
        self._params = plant_params(self.chain, new)
        self._ps[PS_HIST] = min(self._ps[PS_HIST], 1.0)  # history: evaluate it anew

    def _step(self, nsub: int, h: float) -> ContactState:
        self._ps[4] = 0.0
        ok = plant_step(
            self._params, self._work, self._hist, self.q, self.dq, self._w3, self._ps, self.V,
            nsub, h, self._info, self._events, False,
        )  # fmt: skip
        for m in range(min(int(self._ps[4]), MAX_EVENTS)):
            t, kind, lam, phi = self._events[m]
            name: Literal["lift_off", "touch_down"] = "lift_off" if kind == 1.0 else "touch_down"
            self.events.append(PlantEvent(float(t), name, float(lam), float(phi)))
        if not ok:
            raise ContactError(*self._info)
        self.state = contact_state(self.t, self.q, self.dq, self._work, self.in_contact)
        return self.state

    def step(self, V: Vector, T: float) -> ContactState:
        """Hold V for T seconds (zero-order hold) and integrate; return the state at t + T."""
        self.V = np.array(V, dtype=float)
        n = substeps(T, self.config.max_step)
        return self._step(n, T / n)

    # --- sensors -------------------------------------------------------------------------------
    def measure(self, T: float) -> tuple[Vector, float]:
        """(q, lambda) as the encoders and the force sensor report them at this sample."""
        return self.config.sensors.measure(self._sensors, self.q, self.state.lam, T)

    def energy(self) -> float:
        """Kinetic (pinocchio includes the rotor inertia, `armature`) plus potential energy [J].

        A diagnostic by pinocchio, independent of the kernels (tests/test_plant.py).
        """
        model = self.robot.model
        data = model.createData()
        kin = pin.computeKineticEnergy(model, data, self.q, self.dq)
        pot = pin.computePotentialEnergy(model, data, self.q)
        return float(kin + pot)
