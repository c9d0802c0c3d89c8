"""The oracle of tests/test_observer.py: the control-observer of Section 3, eqs. (12)-(45),
transcribed from the paper in plain numpy, one statement per equation.

Independent of sim.control.observer's kernel: it uses pinocchio's kinematics (via
RobotKinematics), numpy's linear algebra (solve, cond) and pinocchio's quaternion. The
discretisation is the one sim.control.observer documents (forward Euler, each integral
evaluated before its update; phi_o by Section 4's formula). Nothing here is imported by sim.

    x = [p; phi_o]                                            eq. (4), Section 4
    xa_dot = [pd_dot; omega_d - k_eps 0R_d eps]               eq. (44)
    Q_x = I - J_phix^+ J_phix, P_x = J_phix^+ J_phix          Property 2.1
    xhat = Q_x integral(xhat_dot) + P_x x                     eq. (23)
    Delta x = x - x_a, z = x - xhat, x_bar = xhat - x_a       eqs. (12)-(14)
    xhat_dot = Q_x (xa_dot - Lx x_bar + kd Lz int z + Lz z + kd z)    eq. (24)
    s = Q_x (x_bar_dot + Lx x_bar) + J_phix^+ xi2 Delta F     eq. (16)
    s_d = s(0) exp(-k1 t), s1 = s - s_d                       eqs. (30), (32)
    sigma = integral (K_beta s1 + sign(s1))                   eq. (31)
    xr_dot = Q_x (xa_dot - Lx x_bar) - J_phix^+ xi2 Delta F + s_d - K_gamma sigma     eq. (29)
    s_o = (xhat_dot - Lz z) - xr_dot                          eqs. (37), (39)
    V = -Kp J^-1 s_o + D_K^-1 D_n J^T J_phix^T (lambda_d - xi1 Delta F)   eq. (40)
    eq. (46) (second order): d/dt omega_a = domega_d - K_D0 (omega_hat - omega_d) - K_P0 0R_d eps
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from sim.model.trajectory import Desired


def _quat(R: np.ndarray, hemisphere: str = "positive") -> tuple[float, np.ndarray]:
    """(eta, eps) of R: eta >= 0 ("positive"), or the sign pinocchio's (Eigen's) conversion
    gives ("free")."""
    q = pin.Quaternion(np.asarray(R, dtype=float))
    q.normalize()
    eta, eps = float(q.w), np.array([q.x, q.y, q.z])
    return (-eta, -eps) if eta < 0 and hemisphere == "positive" else (eta, eps)


@dataclass
class OracleState:
    started: bool = False
    q_prev: np.ndarray = field(default_factory=lambda: np.zeros(6))
    phi_o: np.ndarray = field(default_factory=lambda: np.zeros(3))
    phi_a: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega_a: np.ndarray = field(default_factory=lambda: np.zeros(3))
    int_xhat_dot: np.ndarray = field(default_factory=lambda: np.zeros(6))
    int_z: np.ndarray = field(default_factory=lambda: np.zeros(6))
    delta_F: float = 0.0
    sigma: np.ndarray = field(default_factory=lambda: np.zeros(6))
    s0: np.ndarray = field(default_factory=lambda: np.zeros(6))


class OracleObserver:
    """Eqs. (12)-(45) in numpy; step() returns a dict of the signals by the paper's names."""

    def __init__(
        self,
        kinematics: Any,
        surface_model: Any,
        gains: Any,
        T: float,
        volt_per_torque: np.ndarray,
        observer: str = "paper",
        orientation: str = "first_order",
        velocity: str = "observer",
        hemisphere: str = "positive",
    ) -> None:
        self.kin, self.surface, self.g, self.T = kinematics, surface_model, gains, T
        self.vpt = np.asarray(volt_per_torque, dtype=float)
        self.observer, self.orientation = observer, orientation
        self.velocity, self.hemisphere = velocity, hemisphere
        self.st = OracleState()

    def step(self, t: float, q: np.ndarray, lam: float, d: Desired) -> dict[str, Any]:
        g, st, T = self.g, self.st, self.T
        Kp, Lx, Lz = np.asarray(g.Kp), np.asarray(g.lambda_x), np.asarray(g.lambda_z)
        Kg, Kb = np.asarray(g.k_gamma), np.asarray(g.k_beta)
        pose, J = self.kin.fk(q), self.kin.jacobian(q)
        p, R_n = pose[:3, 3], pose[:3, :3]
        # velocity = "difference": the backward difference of the sampled angles, no observer
        dq = (q - st.q_prev) / T if st.started else np.zeros(6)
        if st.started:
            st.phi_o = st.phi_o + J[3:] @ (q - st.q_prev)  # Section 4
        st.q_prev = np.array(q, dtype=float)
        x = np.concatenate((p, st.phi_o))  # eq. (4)

        eta, eps = _quat(d.R.T @ R_n, self.hemisphere)  # Remark 3.2
        if self.orientation == "first_order":
            omega_a = d.omega - g.k_eps * (d.R @ eps)  # eq. (44)
        else:
            omega_a = st.omega_a if st.started else d.omega.copy()
        xa_dot = np.concatenate((d.dp, omega_a))
        if not st.started:
            st.phi_a = st.phi_o.copy()
        x_a = np.concatenate((d.p, st.phi_a))

        Jphix = self.surface.J_phix(p)
        pinv = Jphix / float(Jphix @ Jphix)
        P = np.outer(pinv, Jphix)
        Q = np.eye(6) - P  # Property 2.1

        if self.observer == "paper":
            x_hat = Q @ st.int_xhat_dot + P @ x  # eq. (23)
        else:
            x_hat = st.int_xhat_dot + P @ x  # ref. [10]
        if not st.started or self.velocity == "difference":
            st.int_xhat_dot = Q @ x
            x_hat = x.copy()
        dx = x - x_a  # eq. (12)
        z = x - x_hat  # eq. (13)
        x_bar = x_hat - x_a  # eq. (14)
        if self.velocity == "difference":  # J(q) (q(k) - q(k-1)) / T on the tangent space
            x_hat_dot = Q @ (J @ dq)
        else:
            x_hat_dot = Q @ (xa_dot - Lx * x_bar + g.kd * Lz * st.int_z + Lz * z + g.kd * z)  # (24)
        x_bar_dot = x_hat_dot - xa_dot
        s = Q @ (x_bar_dot + Lx * x_bar) + pinv * (g.xi2 * st.delta_F)  # eq. (16)
        if not st.started:
            st.s0 = s.copy()
        s_d = st.s0 * math.exp(-g.k1 * t)  # eq. (30)
        s1 = s - s_d  # eq. (32)
        xr_dot = Q @ (xa_dot - Lx * x_bar) - pinv * (g.xi2 * st.delta_F) + s_d - Kg * st.sigma
        xo_dot = x_hat_dot - Lz * z  # eq. (37)
        s_o = xo_dot - xr_dot  # eq. (39)
        V = -Kp * np.linalg.solve(J, s_o) + self.vpt * (
            J.T @ (Jphix * (d.lam - g.xi1 * st.delta_F))
        )  # eq. (40)
        out = {
            "V": V, "x": x, "x_a": x_a, "x_hat": x_hat, "dx": dx, "z": z,
            "x_hat_dot": x_hat_dot, "xa_dot": xa_dot, "s": s, "sigma": st.sigma.copy(),
            "s_o": s_o, "delta_F": st.delta_F, "eta": eta, "eps": eps,
            "cond_J": float(np.linalg.cond(J)), "s_d": s_d, "s1": s1, "x_bar": x_bar,
            "x_bar_dot": x_bar_dot,
        }  # fmt: skip
        st.int_xhat_dot = st.int_xhat_dot + T * x_hat_dot  # eq. (23)
        st.int_z = st.int_z + T * z  # eq. (24)
        st.delta_F = st.delta_F + T * (lam - d.lam)  # eq. (17)
        st.sigma = st.sigma + T * (Kb * s1 + np.sign(s1))  # eq. (31)
        st.phi_a = st.phi_a + T * omega_a  # eq. (44)
        if self.orientation == "second_order":  # eq. (46)
            domega_a = (
                d.domega
                - np.asarray(g.K_D0) * (x_hat_dot[3:] - d.omega)
                - np.asarray(g.K_P0) * (d.R @ eps)
            )
            st.omega_a = omega_a + T * domega_a
        st.started = True
        return out
