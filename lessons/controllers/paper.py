"""The worked answer: the paper's control-observer (Section 3, eqs. 12-45) written out in numpy.

    ./forcelab run exp1 --controller lessons/controllers/paper.py:Paper --out /tmp/mine

It reads only what ControllerInputs gives (the sampled q, the measured lambda, phi and J_phix of
the surface model, the kinematics, T and the desired values) and returns the six voltages of
eq. (40). Its run agrees with the lab's compiled controller ("paper") to rounding: the same
equations, evaluated in another order.

Discretisation (as the compiled controller, sim/control/observer.py): every integral is a
forward-Euler sum evaluated before its update, I(kT) = I((k-1)T) + T f((k-1)T); phi_o, the
orientation part of x, follows Section 4: phi_o(kT) = phi_o((k-1)T) + J_w (q(kT) - q((k-1)T)).
"""

from __future__ import annotations

import math

import numpy as np

from sim.control.user import ControllerInputs, ControllerSetup, UserController


def quaternion(R: np.ndarray) -> tuple[float, np.ndarray]:
    """The unit quaternion (eta, eps) of a rotation matrix, eta >= 0 (Remark 3.2)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        eta = 0.25 * s
        eps = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / s
    else:
        i = int(np.argmax([R[0, 0], R[1, 1], R[2, 2]]))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        eps = np.zeros(3)
        eps[i] = 0.25 * s
        eps[j] = (R[j, i] + R[i, j]) / s
        eps[k] = (R[k, i] + R[i, k]) / s
        eta = (R[k, j] - R[j, k]) / s
    if eta < 0.0:
        eta, eps = -eta, -eps
    return float(eta), eps


class Paper(UserController):
    """The control-observer of Section 3 with eq. (40) in volts (Section 4)."""

    title = "the paper's controller, in numpy"

    def reset(self, setup: ControllerSetup, first: ControllerInputs, V_hold) -> None:
        self.g = setup.gains
        self.vpt = np.asarray(setup.volt_per_torque)  # D_K^-1 D_n, Section 4
        self.started = False
        self.q_prev = np.zeros(6)
        self.phi_o = np.zeros(3)  # orientation part of x, Section 4
        self.phi_a = np.zeros(3)  # orientation part of x_a, eq. (44)
        self.int_xhat_dot = np.zeros(6)  # eq. (23)
        self.int_z = np.zeros(6)  # eq. (24)
        self.delta_F = 0.0  # eq. (17)
        self.sigma = np.zeros(6)  # eq. (31)
        self.s0 = np.zeros(6)  # s(0), eq. (30)
        if V_hold is None:
            return
        # The arm starts held at rest pressing with lambda_d(0) (sim/engine/initial.py): start
        # sigma where the first output, eq. (40), is the holding input. At t = 0 every error is
        # zero, so V(0) = V_nom - Kp J^-1 K_gamma sigma(0): one dry step gives V_nom.
        V_nom = self.step(first)
        self.reset(setup, first, None)
        Kp, Kg = np.asarray(self.g.Kp), np.asarray(self.g.k_gamma)
        self.sigma = -(first.J @ ((np.asarray(V_hold) - V_nom) / Kp)) / Kg

    def update(self, setup: ControllerSetup) -> None:
        self.g = setup.gains  # a slider moved: the new gains from the next sample on

    def step(self, u: ControllerInputs) -> np.ndarray:
        g, T = self.g, u.T
        Kp, Lx, Lz = np.asarray(g.Kp), np.asarray(g.lambda_x), np.asarray(g.lambda_z)
        Kg, Kb = np.asarray(g.k_gamma), np.asarray(g.k_beta)
        J = u.J
        if self.started:  # Section 4
            self.phi_o = self.phi_o + J[3:] @ (u.q - self.q_prev)
        self.q_prev = np.array(u.q)
        x = np.concatenate((u.p, self.phi_o))  # eq. (4)

        eta, eps = quaternion(u.R_d.T @ u.R)  # dR_n = 0R_d^T 0R_n, Remark 3.2
        omega_a = u.omega_d - g.k_eps * (u.R_d @ eps)  # eq. (44)
        xa_dot = np.concatenate((u.dp_d, omega_a))
        if not self.started:
            self.phi_a = self.phi_o.copy()
        x_a = np.concatenate((u.p_d, self.phi_a))

        Jphix = u.J_phix
        pinv = Jphix / float(Jphix @ Jphix)  # J_phix^+
        P = np.outer(pinv, Jphix)
        Q = np.eye(6) - P  # Property 2.1

        x_hat = Q @ self.int_xhat_dot + P @ x  # eq. (23)
        if not self.started:  # the observer starts on x: z(0) = 0
            self.int_xhat_dot = Q @ x
            x_hat = x.copy()
        z = x - x_hat  # eq. (13)
        x_bar = x_hat - x_a  # eq. (14)
        x_hat_dot = Q @ (xa_dot - Lx * x_bar + g.kd * Lz * self.int_z + Lz * z + g.kd * z)  # (24)
        x_bar_dot = x_hat_dot - xa_dot
        s = Q @ (x_bar_dot + Lx * x_bar) + pinv * (g.xi2 * self.delta_F)  # eq. (16)
        if not self.started:
            self.s0 = s.copy()
        s_d = self.s0 * math.exp(-g.k1 * u.t)  # eq. (30)
        s1 = s - s_d  # eq. (32)
        xr_dot = Q @ (xa_dot - Lx * x_bar) - pinv * (g.xi2 * self.delta_F) + s_d - Kg * self.sigma
        xo_dot = x_hat_dot - Lz * z  # eq. (37)
        s_o = xo_dot - xr_dot  # eq. (39)
        V = -Kp * np.linalg.solve(J, s_o) + self.vpt * (
            J.T @ (Jphix * (u.lam_d - g.xi1 * self.delta_F))
        )  # eq. (40), in volts (Section 4)

        # the integrals for the next sample (forward Euler)
        self.int_xhat_dot = self.int_xhat_dot + T * x_hat_dot  # eq. (23)
        self.int_z = self.int_z + T * z  # eq. (24)
        self.delta_F = self.delta_F + T * (u.lam - u.lam_d)  # eq. (17)
        self.sigma = self.sigma + T * (Kb * s1 + np.sign(s1))  # eq. (31)
        self.phi_a = self.phi_a + T * omega_a  # eq. (44)
        self.started = True
        return V
