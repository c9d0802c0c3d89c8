"""The model-free control-observer of Section 3 (eqs. 12-45), sampled at T: the kernel.

What the controller may use (Section 4 and the Conclusions): the joint angles q sampled at T,
the measured contact force lambda, the constraint model phi(x) it is given (J_phix) and the
manipulator's kinematics (direct kinematics and the geometric Jacobian J). It never reads
joint velocities, H, C, g or the friction.

Discretisation (explicit, documented once here): every integral of Section 3 is a forward-Euler
sum evaluated *before* its update, I(kT) = I((k-1)T) + T f((k-1)T), so the control at sample k
only uses samples up to k. That holds for the observer's integral of xhat dot (eq. 23), the
integral of z (eq. 24), Delta F (eq. 17), sigma (eq. 31) and the orientation part of x_a
(eq. 44). phi_o follows the Section 4 formula
phi_o(kT) = phi_o((k-1)T) + J_w(q) (q(kT) - q((k-1)T)).

Per sample, in the paper's notation (diagonal gains as 6-vectors):
    x = [p; phi_o]                                            eq. (4), Section 4
    xa_dot = [pd_dot; omega_d - k_eps 0R_d d_eps_n]           eq. (44), x_a = integral
    Q_x = I - J_phix^+ J_phix, P_x = J_phix^+ J_phix          Property 2.1
    xhat = Q_x integral(xhat_dot) + P_x x                     eq. (23)
    Delta x = x - x_a, z = x - xhat, x_bar = xhat - x_a       eqs. (12)-(14)
    xhat_dot = Q_x (xa_dot - Lx x_bar + kd Lz int z + Lz z + kd z)    eq. (24)
    s = Q_x (x_bar_dot + Lx x_bar) + J_phix^+ xi2 Delta F     eq. (16)
        with x_bar_dot = xhat_dot - xa_dot
    s_d = s(0) exp(-k1 t), s1 = s - s_d                       eqs. (30), (32)
    sigma = integral (K_beta s1 + sign(s1))                   eq. (31)
    xr_dot = Q_x (xa_dot - Lx x_bar) - J_phix^+ xi2 Delta F + s_d - K_gamma sigma     eq. (29)
    xo_dot = xhat_dot - Lz z,  s_o = xo_dot - xr_dot          eqs. (37), (39)
    V = -Kp J^-1 s_o + D_K^-1 D_n J^T J_phix^T (lambda_d - xi1 Delta F)   eq. (40), Section 4

Variants: observer "paper" (eq. 23) or "ref10" (the observer of ref. [10], xhat =
integral(xhat_dot) + P_x x, which works strictly on planes); orientation "first_order" (x_a by
eq. 44, closed loop eq. 45) or "second_order" (the quaternion loop of eq. 46 drives the
orientation part of x_a, with the observer's estimate of omega_n).

`observer_step` is the one implementation: sim.control.controller.ForceControlObserver calls
it one sample at a time, the compiled loop (sim.engine.loop) many samples per call.
tests/control_oracle.py is an independent numpy transcription of these equations.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim.control.quaternion import quaternion, shepperd
from sim.engine.dynamics import cond, kinematics, lu_solve, workspace
from sim.model.kernel import ALLOCATING, INLINED, KERNEL
from sim.model.surfaces import surface_gradient
from sim.model.trajectory import D_DOMEGA, D_DP, D_LAM, D_OMEGA, D_P, D_R

Vector = NDArray[np.float64]

#: Variants of observer_step (the controller names of sim.control.controller).
OBSERVERS = ("paper", "ref10")
ORIENTATIONS = ("first_order", "second_order")
#: Where the controller's velocity comes from (the run setting `velocity`): "observer", the
#: paper's x_hat dot of eqs. (23)-(24); "difference", no observer: the backward difference
#: J(q) (q(k) - q(k-1)) / T of the sampled angles, what one does without an observer.
VELOCITIES = ("observer", "difference")
#: Which of the two unit quaternions +-(eta, eps) of dR_n the controller uses (the run setting
#: `quaternion_hemisphere`): "positive", eta >= 0 (the lab's rule, the short way back);
#: "free", the sign the matrix-to-quaternion conversion happens to give (sim.control.quaternion
#: .shepperd): with eta < 0, eq. (44)'s -k_eps 0R_d eps turns the tool the long way round.
HEMISPHERES = ("positive", "free")


class ControllerState(NamedTuple):
    """Integral states and memories of a controller (cleared by a reset)."""

    flags: Vector  # [started (0/1), Delta F of eq. (17) (model-based: integral of d lambda)]
    q_prev: Vector  # (6,) q of the last sample
    phi_o: Vector  # (3,) Section 4
    phi_a: Vector  # (3,) orientation part of x_a
    omega_a: Vector  # (3,) eq. (46) baseline only
    int_xhat_dot: Vector  # (6,) eq. (23)
    int_z: Vector  # (6,) eq. (24)
    sigma: Vector  # (6,) eq. (31)
    s0: Vector  # (6,) s(0), eq. (30)
    Vs: Vector  # (6, 6) right singular vectors of J as rows (warm start of cond(J))


def controller_state(q0: Vector | None = None) -> ControllerState:
    """A controller's state at t = 0 (not started)."""
    st = ControllerState(
        np.zeros(2), np.zeros(6), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(6),
        np.zeros(6), np.zeros(6), np.zeros(6), np.eye(6),
    )  # fmt: skip
    if q0 is not None:
        st.q_prev[:] = q0
    return st


class ControllerOut(NamedTuple):
    """What one sample computed: the input and the signals the paper plots (arrays, reused)."""

    V: Vector  # (6,) input voltages [V]
    x: Vector  # (6,) [p; phi_o]
    x_a: Vector  # (6,) auxiliary trajectory, eq. (44)
    x_hat: Vector  # (6,) observer estimate, eq. (23)
    dx: Vector  # (6,) Delta x = x - x_a, eq. (12)
    z: Vector  # (6,) observation error, eq. (13)
    x_hat_dot: Vector  # (6,) eq. (24)
    xa_dot: Vector  # (6,)
    s: Vector  # (6,) sliding variable, eq. (16)
    sigma: Vector  # (6,) eq. (31), before this sample's update
    s_o: Vector  # (6,) eq. (39)
    R_n: Vector  # (3, 3)
    R_d: Vector  # (3, 3)
    eps: Vector  # (3,) vector part of the quaternion of dR_n, eq. (44)
    dR: Vector  # (3, 3) dR_n = R_d^T R_n
    scalars: Vector  # [Delta F, lambda, lambda_d, eta, cond(J)]


#: Entries of ControllerOut.scalars.
S_DELTA_F, S_LAM, S_LAM_D, S_ETA, S_COND = 0, 1, 2, 3, 4


@njit(**ALLOCATING)
def controller_out():
    return ControllerOut(
        np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6),
        np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros((3, 3)),
        np.zeros((3, 3)), np.zeros(3), np.zeros((3, 3)), np.zeros(5),
    )  # fmt: skip


#: A ControllerOut kept between calls in one flat array (ControllerOut's fields in order).
CO_V, CO_X, CO_XA, CO_XHAT, CO_DX, CO_Z, CO_XHD, CO_XAD = 0, 6, 12, 18, 24, 30, 36, 42
CO_S, CO_SIGMA, CO_SO, CO_RN, CO_RD, CO_EPS, CO_DR, CO_SC = 48, 54, 60, 66, 75, 84, 87, 96
CO_WIDTH = 101


@njit(**KERNEL)
def save_out(out, co):
    """Copy a ControllerOut into the flat array co (layout CO_*)."""
    for i in range(6):
        co[CO_V + i] = out.V[i]
        co[CO_X + i] = out.x[i]
        co[CO_XA + i] = out.x_a[i]
        co[CO_XHAT + i] = out.x_hat[i]
        co[CO_DX + i] = out.dx[i]
        co[CO_Z + i] = out.z[i]
        co[CO_XHD + i] = out.x_hat_dot[i]
        co[CO_XAD + i] = out.xa_dot[i]
        co[CO_S + i] = out.s[i]
        co[CO_SIGMA + i] = out.sigma[i]
        co[CO_SO + i] = out.s_o[i]
    for a in range(3):
        co[CO_EPS + a] = out.eps[a]
        for b in range(3):
            co[CO_RN + 3 * a + b] = out.R_n[a, b]
            co[CO_RD + 3 * a + b] = out.R_d[a, b]
            co[CO_DR + 3 * a + b] = out.dR[a, b]
    for i in range(5):
        co[CO_SC + i] = out.scalars[i]


class ControllerWork(NamedTuple):
    """Scratch of one controller sample."""

    wk: tuple
    J: Vector  # (6, 6)
    p: Vector  # (3,)
    quat: Vector  # (4,)
    Reps: Vector  # (3,) 0R_d eps
    omega_a: Vector  # (3,)
    Jphix: Vector  # (6,)
    pinv: Vector  # (6,) J_phix^+
    t1: Vector  # (6,)
    t2: Vector  # (6,)
    dq: Vector  # (6,)
    x_bar: Vector  # (6,)
    s_f: Vector  # (6,)
    s1: Vector  # (6,)
    xr_dot: Vector  # (6,)
    sol: Vector  # (6,)
    LU: Vector  # (6, 6)
    piv: Vector  # (6,) int
    force: Vector  # (6,)
    Aw: Vector  # (6, 6)
    d2: Vector  # (6,)
    M: Vector  # (6, 6) model-based baseline: H
    nle: Vector  # (6,)
    acc: Vector  # (6,)


@njit(**ALLOCATING)
def controller_work():
    return ControllerWork(
        workspace(6), np.zeros((6, 6)), np.zeros(3), np.zeros(4), np.zeros(3), np.zeros(3),
        np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6),
        np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros((6, 6)),
        np.zeros(6, dtype=np.int64), np.zeros(6), np.zeros((6, 6)), np.zeros(6),
        np.zeros((6, 6)), np.zeros(6), np.zeros(6),
    )  # fmt: skip


@njit(**INLINED)
def backward_difference(q, st, T, out):
    """out = (q(k) - q(k-1)) / T, the sampled angles' rate without an observer (0 at the first
    sample); call before measure_pose, which moves st.q_prev on to q(k)."""
    started = st.flags[0] != 0.0
    for i in range(q.shape[0]):
        out[i] = (q[i] - st.q_prev[i]) / T if started else 0.0


@njit(**KERNEL)
def measure_pose(chain, q, st, out, W, D, r, positive_eta):
    """Kinematics, x = [p; phi_o] (eq. 4 with Section 4's phi_o), R_d and the quaternion
    (eta, eps) of dR_n = 0R_d^T 0R_n (Remark 3.2): what every controller starts a sample with.
    positive_eta: the quaternion with eta >= 0 (else Shepperd's sign, HEMISPHERES' "free")."""
    n = 6
    started = st.flags[0] != 0.0
    kinematics(chain, W.wk, q, out.R_n, W.p, W.J)
    if started:  # phi_o(kT) = phi_o((k-1)T) + J_w(q) (q(kT) - q((k-1)T)), Section 4
        for a in range(3):
            acc = 0.0
            for i in range(n):
                acc += W.J[3 + a, i] * (q[i] - st.q_prev[i])
            st.phi_o[a] += acc
    for i in range(n):
        st.q_prev[i] = q[i]
    for a in range(3):
        out.x[a] = W.p[a]
        out.x[3 + a] = st.phi_o[a]
        for b in range(3):
            out.R_d[a, b] = D[r, D_R + 3 * a + b]
    for a in range(3):
        for b in range(3):
            acc = 0.0
            for c in range(3):
                acc += out.R_d[c, a] * out.R_n[c, b]
            out.dR[a, b] = acc
    if positive_eta:
        quaternion(out.dR, W.quat)
    else:
        shepperd(out.dR, W.quat)
    out.scalars[S_ETA] = W.quat[3]
    for a in range(3):
        out.eps[a] = W.quat[a]
    for a in range(3):
        W.Reps[a] = (
            out.R_d[a, 0] * out.eps[0] + out.R_d[a, 1] * out.eps[1] + out.R_d[a, 2] * out.eps[2]
        )


@njit(**KERNEL)
def projections(smodel, W):
    """J_phix at the measured position and J_phix^+ = J_phix^T (J_phix J_phix^T)^-1
    (Property 2.1; Q_x = I - J_phix^+ J_phix is applied by mul_Q)."""
    surface_gradient(smodel, W.p, W.t1)
    for i in range(6):
        W.Jphix[i] = W.t1[i] if i < 3 else 0.0
    jj = W.Jphix[0] ** 2 + W.Jphix[1] ** 2 + W.Jphix[2] ** 2
    for i in range(6):
        W.pinv[i] = W.Jphix[i] / jj


@njit(**KERNEL)
def mul_Q(W, x, y):
    """y = Q_x x = x - J_phix^+ (J_phix x) (Property 2.1; J_phix = [grad phi, 0, 0, 0])."""
    c = W.Jphix[0] * x[0] + W.Jphix[1] * x[1] + W.Jphix[2] * x[2]
    for i in range(6):
        y[i] = x[i] - W.pinv[i] * c


@njit(**INLINED)
def observer_step(
    g, paper_observer, second_order, difference, positive_eta, chain, smodel, vpt, T, t, q, lam,
    D, r, st, out, W,
):  # fmt: skip
    """One sample of the control-observer, eqs. (12)-(45): out.V and the plotted signals.

    difference (VELOCITIES' "difference"): no observer; x_hat = x (z = 0) and x_hat dot =
    Q_x J(q) (q(k) - q(k-1)) / T, the backward difference of the sampled angles, in its place
    in eqs. (16), (29), (37)-(39). positive_eta: HEMISPHERES' "positive" (else "free").

    g: GainParams; chain: the kinematics (ChainParams); smodel: the surface model the
    controller is told (SurfaceParams); vpt: D_K^-1 D_n [V/(N m)]; q, lam: the measured joint
    angles and contact force; D[r]: this sample's desired values (sim.model.trajectory's
    layout). Updates the integrals of st for the next sample. Returns False if J is singular.
    """
    n = 6
    started = st.flags[0] != 0.0
    if difference:
        backward_difference(q, st, T, W.dq)
    measure_pose(chain, q, st, out, W, D, r, positive_eta)
    # x_a and its derivative, eq. (44) (or the eq. 46 loop's omega_a)
    for a in range(3):
        if not second_order:
            W.omega_a[a] = D[r, D_OMEGA + a] - g.k_eps * W.Reps[a]
        elif started:
            W.omega_a[a] = st.omega_a[a]
        else:
            W.omega_a[a] = D[r, D_OMEGA + a]
        out.xa_dot[a] = D[r, D_DP + a]
        out.xa_dot[3 + a] = W.omega_a[a]
    if not started:
        for a in range(3):
            st.phi_a[a] = st.phi_o[a]  # zero initial error, Section 5
    for a in range(3):
        out.x_a[a] = D[r, D_P + a]  # position part: integral of pd_dot = p_d
        out.x_a[3 + a] = st.phi_a[a]
    projections(smodel, W)
    pinv = W.pinv
    x, x_hat, z, x_bar = out.x, out.x_hat, out.z, W.x_bar
    # the observer, eq. (23) (ref. [10]: the integral not projected)
    for i in range(6):
        px = pinv[i] * (W.Jphix[0] * x[0] + W.Jphix[1] * x[1] + W.Jphix[2] * x[2])  # P_x x
        W.t2[i] = px
    if paper_observer:
        mul_Q(W, st.int_xhat_dot, W.t1)
        for i in range(6):
            x_hat[i] = W.t1[i] + W.t2[i]
    else:
        for i in range(6):
            x_hat[i] = st.int_xhat_dot[i] + W.t2[i]
    if not started or difference:  # start the observer on x (z(0) = 0): the integral holds Q_x x
        mul_Q(W, x, W.t1)
        for i in range(6):
            st.int_xhat_dot[i] = W.t1[i]
            x_hat[i] = x[i]
    Lx, Lz, kd = g.lambda_x, g.lambda_z, g.kd
    for i in range(6):
        out.dx[i] = x[i] - out.x_a[i]  # eq. (12)
        z[i] = x[i] - x_hat[i]  # eq. (13)
        x_bar[i] = x_hat[i] - out.x_a[i]  # eq. (14)
    if difference:  # the measured velocity J(q) dq, projected on the tangent space
        for i in range(6):
            acc = 0.0
            for j in range(n):
                acc += W.J[i, j] * W.dq[j]
            W.t1[i] = acc
    else:
        for i in range(6):  # eq. (24)
            W.t1[i] = (
                out.xa_dot[i] - Lx[i] * x_bar[i] + kd * Lz[i] * st.int_z[i] + Lz[i] * z[i]
                + kd * z[i]
            )  # fmt: skip
    mul_Q(W, W.t1, out.x_hat_dot)
    lam_d = D[r, D_LAM]
    dF = st.flags[1]
    for i in range(6):
        W.s_f[i] = pinv[i] * (g.xi2 * dF)  # J_phix^+ xi2 Delta F
        W.t1[i] = out.x_hat_dot[i] - out.xa_dot[i] + Lx[i] * x_bar[i]
    mul_Q(W, W.t1, out.s)
    for i in range(6):
        out.s[i] += W.s_f[i]  # eq. (16)
    if not started:
        for i in range(6):
            st.s0[i] = out.s[i]
    ex = math.exp(-g.k1 * t)  # s_d = s(0) exp(-k1 t), eq. (30)
    for i in range(6):
        W.s1[i] = out.s[i] - st.s0[i] * ex  # eq. (32)
        W.t1[i] = out.xa_dot[i] - Lx[i] * x_bar[i]
    mul_Q(W, W.t1, W.t2)
    for i in range(6):
        W.xr_dot[i] = W.t2[i] - W.s_f[i] + st.s0[i] * ex - g.k_gamma[i] * st.sigma[i]  # eq. (29)
        out.s_o[i] = (out.x_hat_dot[i] - Lz[i] * z[i]) - W.xr_dot[i]  # eqs. (37), (39)
        out.sigma[i] = st.sigma[i]
    # the control law in voltages, eq. (40) with D_K^-1 D_n (Section 4)
    fscale = lam_d - g.xi1 * dF
    for j in range(n):
        W.force[j] = (
            W.J[0, j] * W.Jphix[0] + W.J[1, j] * W.Jphix[1] + W.J[2, j] * W.Jphix[2]
        ) * fscale
    if not lu_solve(W.J, out.s_o, W.LU, W.piv, W.sol):
        return False
    for i in range(n):
        out.V[i] = -g.Kp[i] * W.sol[i] + vpt[i] * W.force[i]
    out.scalars[S_COND] = cond(W.J, st.Vs, W.Aw, W.d2)
    out.scalars[S_DELTA_F] = dF
    out.scalars[S_LAM] = lam
    out.scalars[S_LAM_D] = lam_d
    # the integrals for the next sample (forward Euler)
    for i in range(6):
        st.int_xhat_dot[i] += T * out.x_hat_dot[i]  # eq. (23)
        st.int_z[i] += T * z[i]  # eq. (24)
        st.sigma[i] += T * (g.k_beta[i] * W.s1[i] + np.sign(W.s1[i]))  # eq. (31)
    st.flags[1] = dF + T * (lam - lam_d)  # eq. (17)
    for a in range(3):
        st.phi_a[a] += T * W.omega_a[a]  # x_a = integral of xa_dot, eq. (44)
    if second_order:
        # eq. (46): d/dt omega_a = domega_d - K_D0 (omega_hat - omega_d) - K_P0 0R_d eps, with
        # the observer's estimate of omega_n (no velocity is measured)
        for a in range(3):
            dom = (
                D[r, D_DOMEGA + a]
                - g.K_D0[a] * (out.x_hat_dot[3 + a] - D[r, D_OMEGA + a])
                - g.K_P0[a] * W.Reps[a]
            )
            st.omega_a[a] = W.omega_a[a] + T * dom
    st.flags[0] = 1.0
    return True
