"""Baseline: hybrid force/position control by computed torque with the robot's model (a kernel).

It computes with a rigid-body model of the A465 and its motors (Appendix B): by default the
plant's own (exact), or the one `ModelBased.model` and `mass_scale` say it believes (a model
error in the masses and inertias). It never knows the contact or joint friction nor any
perturbation: the comparison that shows what "without dynamic model" buys and costs.
Velocities come from a backward difference of the sampled q (nothing else is measured).

    e = [p_d - p; -0R_d eps]                                              (pose error)
    a_ref = Q_x (pdd_d + K_v (pd_dot - p_dot) + K_x e + K_xi integral(e)) + P_x a_n
    alpha_ref = domega_d + K_v (omega_d - omega) + K_x e + K_xi integral(e)  (orientation)
    lambda_cmd = lambda_d - k_f (lambda - lambda_d) - k_i integral(lambda - lambda_d)
    tau = H_tot J^-1 ([a_ref; alpha_ref] - Jdot qd) + C qd + g + D_tot qd
          + J^T J_phix^T lambda_cmd
    V = D_K^-1 D_n tau
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from numba import njit

from sim.control.observer import (
    S_COND,
    S_DELTA_F,
    S_LAM,
    S_LAM_D,
    backward_difference,
    measure_pose,
    mul_Q,
    projections,
)
from sim.engine.dynamics import cond, dynamics, lu_solve
from sim.model.kernel import KERNEL
from sim.model.surfaces import surface_curvature
from sim.model.trajectory import D_DOMEGA, D_DP, D_LAM, D_OMEGA, D_P


class ModelBasedParams(NamedTuple):
    kx: float  # [1/s^2]
    kv: float  # [1/s]
    k_f: float
    k_i: float  # [1/s]
    k_xi: float = 0.0  # [1/s^3] integral action on the pose error


#: The baseline's beliefs about the arm: "plant" (exactly the plant's parameter set) or a named
#: set of sim.model.robot.PLANT_SETS ("printed": Appendix B as printed, "plausible").
BASELINE_MODELS = ("plant", "printed", "plausible")


@dataclass(frozen=True)
class ModelBased:
    """The computed-torque baseline's gains and the model it believes (the run model holds it).

    kx, kv: the pose PD [1/s^2, 1/s] (a double pole at sqrt(kx) when kv = 2 sqrt(kx));
    k_xi: its integral action [1/s^3] (0: none; stable while k_xi < kv kx);
    k_f, k_i: the force feedback and its integral [-, 1/s];
    model: the parameter set its H, C, D, g come from; mass_scale: a factor on every link's
    mass and inertia it believes (1: as in that set).
    """

    kx: float = 400.0
    kv: float = 40.0
    k_f: float = 0.5
    k_i: float = 20.0
    k_xi: float = 0.0
    model: str = "plant"
    mass_scale: float = 1.0

    def params(self) -> ModelBasedParams:
        return ModelBasedParams(self.kx, self.kv, self.k_f, self.k_i, self.k_xi)


@njit(**KERNEL)
def model_based_step(mp, chain, viscous, smodel, vpt, T, q, lam, D, r, st, out, W):  # noqa: E501
    """One sample of the computed-torque baseline (see the module docstring)."""
    n = 6
    backward_difference(q, st, T, W.dq)
    measure_pose(chain, q, st, out, W, D, r, True)
    dynamics(chain, W.wk, W.dq, out.R_n, W.M, W.nle, W.acc)
    projections(smodel, W)
    for a in range(6):
        acc = 0.0
        for i in range(n):
            acc += W.J[a, i] * W.dq[i]
        out.x_hat_dot[a] = acc  # v = J qd
    for a in range(3):
        e_p = D[r, D_P + a] - W.p[a]
        e_o = -W.Reps[a]
        W.t1[a] = mp.kv * (D[r, D_DP + a] - out.x_hat_dot[a]) + mp.kx * e_p + mp.k_xi * st.sigma[a]
        W.t1[3 + a] = (
            D[r, D_DOMEGA + a]
            + mp.kv * (D[r, D_OMEGA + a] - out.x_hat_dot[3 + a])
            + mp.kx * e_o
            + mp.k_xi * st.sigma[3 + a]
        )
        st.sigma[a] += T * e_p  # the integral of the pose error (st.sigma: this baseline's)
        st.sigma[3 + a] += T * e_o
    mul_Q(W, W.t1, W.t2)
    bias = surface_curvature(smodel, out.x_hat_dot[:3])  # stay on the surface: phi_dd = 0
    for a in range(3):
        W.t2[a] -= W.pinv[a] * bias
    for i in range(6):
        W.t2[i] -= W.acc[i]
    lam_d = D[r, D_LAM]
    d_lam = lam - lam_d
    lam_cmd = lam_d - mp.k_f * d_lam - mp.k_i * st.flags[1]
    st.flags[1] += T * d_lam
    out.scalars[S_DELTA_F] = st.flags[1]  # the integral of lambda - lambda_d, updated
    if not lu_solve(W.J, W.t2, W.LU, W.piv, W.sol):
        return False
    for i in range(n):
        tau = W.nle[i] + viscous[i] * W.dq[i]
        for j in range(n):
            tau += W.M[i, j] * W.sol[j]
        tau += (W.J[0, i] * W.Jphix[0] + W.J[1, i] * W.Jphix[1] + W.J[2, i] * W.Jphix[2]) * lam_cmd
        out.V[i] = vpt[i] * tau
    for a in range(3):
        out.x_a[a] = D[r, D_P + a]
        out.x_a[3 + a] = st.phi_o[a]
        out.xa_dot[a] = D[r, D_DP + a]
        out.xa_dot[3 + a] = D[r, D_OMEGA + a]
    for i in range(6):
        out.x_hat[i] = out.x[i]
        out.dx[i] = out.x[i] - out.x_a[i]
        out.z[i] = 0.0
        out.s[i] = 0.0
        out.sigma[i] = st.sigma[i]  # the integral of the pose error
        out.s_o[i] = 0.0
    out.scalars[S_LAM] = lam
    out.scalars[S_LAM_D] = lam_d
    out.scalars[S_COND] = cond(W.J, st.Vs, W.Aw, W.d2)
    st.flags[0] = 1.0
    return True
