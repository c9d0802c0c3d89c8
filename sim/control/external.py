"""A controller of one's own (sim.control.user), seen from the compiled loop: the kernel that
fills the recorded signals of a sample whose voltages V came from outside.

The loop (sim.engine.loop, kind 2) records the same row for every controller. A student's
controller returns V only, so the signals the paper defines independently of a controller's
gains are computed here from the same sampled q and measured lambda the student's controller
was given, with the same kernels as the paper's controller:

    x = [p; phi_o]                      eq. (4), phi_o integrated as in Section 4
    x_a = [p_d; integral omega_d]       the desired pose (eq. 44 without its k_eps feedback,
                                        which is the paper's controller's own)
    Delta x = x - x_a                   eq. (12)
    Delta F = integral (lambda - lambda_d)   eq. (17)
    eta, eps of dR_n = R_d^T R_n        Remark 3.2; cond(J), Assumption 2.1

A controller of one's own has no observer the loop can see: z = 0 and x_hat_dot = xa_dot (the
z dot column then equals Delta x dot), s, sigma and s_o are 0.
"""

from __future__ import annotations

from numba import njit

from sim.control.observer import S_COND, S_DELTA_F, S_LAM, S_LAM_D, measure_pose
from sim.engine.dynamics import cond
from sim.model.kernel import KERNEL
from sim.model.trajectory import D_DP, D_LAM, D_OMEGA, D_P


@njit(**KERNEL)
def external_step(chain, T, q, lam, D, r, V, st, out, W):
    """The recorded signals of one sample (module docstring), with out.V = V (the student's).

    chain: the kinematics (ChainParams); q, lam: what the student's controller was given;
    D[r]: this sample's desired values. Updates phi_o, the integral of omega_d and Delta F of
    st for the next sample. Returns True (V was computed elsewhere; J's condition is checked by
    the loop's limits)."""
    started = st.flags[0] != 0.0
    measure_pose(chain, q, st, out, W, D, r, True)
    if not started:
        for a in range(3):
            st.phi_a[a] = st.phi_o[a]  # zero initial error, as the paper's controller
    for a in range(3):
        out.xa_dot[a] = D[r, D_DP + a]
        out.xa_dot[3 + a] = D[r, D_OMEGA + a]
        out.x_a[a] = D[r, D_P + a]
        out.x_a[3 + a] = st.phi_a[a]
    for i in range(6):
        out.dx[i] = out.x[i] - out.x_a[i]  # eq. (12)
        out.x_hat[i] = out.x[i]
        out.z[i] = 0.0
        out.x_hat_dot[i] = out.xa_dot[i]
        out.s[i] = 0.0
        out.sigma[i] = 0.0
        out.s_o[i] = 0.0
        out.V[i] = V[i]
    lam_d = D[r, D_LAM]
    dF = st.flags[1]
    out.scalars[S_COND] = cond(W.J, st.Vs, W.Aw, W.d2)
    out.scalars[S_DELTA_F] = dF
    out.scalars[S_LAM] = lam
    out.scalars[S_LAM_D] = lam_d
    st.flags[1] = dF + T * (lam - lam_d)  # eq. (17), forward Euler as the paper's controller
    for a in range(3):
        st.phi_a[a] += T * D[r, D_OMEGA + a]
    st.flags[0] = 1.0
    return True
