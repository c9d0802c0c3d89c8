"""The rigid-body dynamics of a serial chain of revolute joints, compiled (numba kernels).

    M(q) qdd + C(q, qd) qd + g(q): M with the motors' reflected rotor inertia (pinocchio's
    `armature`, D_n^-1 D_j of Appendix B), C qd + g by recursive Newton-Euler at qdd = 0, M by
    the composite-rigid-body algorithm, the tool's geometric Jacobian J (rows [v; omega] in the
    base frame 0, LOCAL_WORLD_ALIGNED) and Jdot qd (the tool's classical acceleration at qdd = 0).

Every parameter of the chain (joint placements and axes, body inertias, armature, damping,
gravity, the tool frame) is read from the pinocchio model of the A465 (`Chain`): pinocchio stays
the source of truth and the independent check (tests/test_dynamics.py compares M, C qd + g, J
and Jdot qd with pinocchio's at random states to 1e-12). Units: rad, rad/s, m, kg, N m.
Also here: the small dense kernels of the loop (Cholesky, LU with partial pivoting, cond(J)).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from sim.model.kernel import KERNEL
from sim.model.robot import A465

Vector = np.ndarray

_KERNEL = KERNEL
_JOINT_KINDS = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


class ChainError(ValueError):
    """A pinocchio model the kernels cannot run (not a serial chain of 1-dof revolute joints)."""


class ChainParams(NamedTuple):
    """A chain's parameters by name, per joint i (0-based, pinocchio joint i + 1)."""

    Xr: Vector  # (n, 3, 3) rotation of the joint placement in its parent
    Xp: Vector  # (n, 3) translation of the joint placement [m]
    kind: Vector  # (n,) int: 0/1/2 rotation about x/y/z, 3 an unaligned axis
    axis: Vector  # (n, 3) joint axis in the joint frame
    mass: Vector  # (n,) [kg]
    com: Vector  # (n, 3) centre of mass in the joint frame [m]
    Ic: Vector  # (n, 3, 3) rotational inertia about the centre of mass [kg m^2]
    armature: Vector  # (n,) reflected rotor inertia D_n^-1 D_j [kg m^2]
    gravity: Vector  # (3,) [m/s^2]
    tool_joint: int  # the joint the tool frame hangs on
    tool_R: Vector  # (3, 3) tool frame in that joint's frame
    tool_p: Vector  # (3,) [m]


class Chain:
    """A serial chain of revolute joints with the parameters of a pinocchio model.

    Per joint i (0-based, pinocchio joint i+1): placement in its parent (Xr, Xp), joint kind
    (0/1/2 = rotation about x/y/z, 3 = unaligned axis) and axis, body mass, centre of mass and
    rotational inertia about the centre of mass (in the joint frame), armature and damping.
    Plus gravity, the tool frame (parent joint, placement) and the motors' torque per volt.
    """

    def __init__(self, robot: A465) -> None:
        model = robot.model
        n = model.njoints - 1
        if model.nq != n or model.nv != n:
            raise ChainError("the fast loop needs one 1-dof joint per body")
        kinds, axes = [], []
        for i in range(1, n + 1):
            if model.parents[i] != i - 1:
                raise ChainError("the fast loop needs a serial chain (parent = i - 1)")
            if model.idx_qs[i] != i - 1 or model.idx_vs[i] != i - 1:
                raise ChainError("joint i must own coordinate i")
            short = model.joints[i].shortname()
            if short in _JOINT_KINDS:
                k = _JOINT_KINDS[short]
                kinds.append(k)
                axes.append(np.eye(3)[k])
            elif short == "JointModelRevoluteUnaligned":
                kinds.append(3)
                axes.append(np.array(model.joints[i].axis, dtype=float))
            else:
                raise ChainError(f"joint type {short} is not a revolute joint")
        self.n = n
        self.kind = np.array(kinds, dtype=np.int64)
        self.axis = np.array(axes, dtype=float)
        self.Xr = np.array([model.jointPlacements[i].rotation for i in range(1, n + 1)])
        self.Xp = np.array([model.jointPlacements[i].translation for i in range(1, n + 1)])
        self.mass = np.array([model.inertias[i].mass for i in range(1, n + 1)])
        self.com = np.array([model.inertias[i].lever for i in range(1, n + 1)])
        self.Ic = np.array([model.inertias[i].inertia for i in range(1, n + 1)])
        self.armature = np.array(model.armature, dtype=float)
        self.damping = np.array(model.damping, dtype=float)
        self.gravity = np.array(model.gravity.linear, dtype=float)
        if np.any(np.asarray(model.gravity.angular) != 0.0):
            raise ChainError("gravity with an angular part")
        frame = model.frames[robot.tool_frame_id]
        self.tool_joint = int(frame.parentJoint) - 1
        if self.tool_joint < 0:
            raise ChainError("the tool frame must hang on a joint")
        self.tool_R = np.array(frame.placement.rotation)
        self.tool_p = np.array(frame.placement.translation)
        self.k_volt = np.asarray(robot.motors.torque_per_volt, dtype=float).copy()  # D_n^-1 D_K
        self.volt_per_torque = np.asarray(robot.motors.volt_per_torque, dtype=float).copy()
        self.viscous = np.asarray(robot.viscous, dtype=float).copy()  # = damping
        self.lower = np.asarray(robot.lower_limits, dtype=float).copy()
        self.upper = np.asarray(robot.upper_limits, dtype=float).copy()

    def kinematics(self) -> ChainParams:
        """The chain's geometry only (masses, inertias and armature zeroed): what the model-free
        controller is given, so that it cannot read the dynamics even by mistake."""
        full = self.params()
        return full._replace(
            mass=np.zeros_like(self.mass), com=np.zeros_like(self.com),
            Ic=np.zeros_like(self.Ic), armature=np.zeros_like(self.armature),
            gravity=np.zeros(3),
        )  # fmt: skip

    def params(self) -> ChainParams:
        """The chain's parameters as the kernels read them (by name)."""
        return ChainParams(
            Xr=self.Xr, Xp=self.Xp, kind=self.kind, axis=self.axis, mass=self.mass,
            com=self.com, Ic=self.Ic, armature=self.armature, gravity=self.gravity,
            tool_joint=self.tool_joint, tool_R=self.tool_R, tool_p=self.tool_p,
        )  # fmt: skip


# =============================================================================================
# Compiled kinematics and dynamics
# =============================================================================================
@njit(cache=True, error_model="numpy")
def workspace(n):
    """Scratch arrays of one chain (allocated once per compiled call), few and grouped.

    W33[0..2]: lR (rotation of joint frame i in its parent), oR, cI (composite inertia);
    W3[0..8]: op, w, v, aw, av (qdd = 0, no gravity), gl (-gravity in frame i), fl, fa (body
    forces), cc (composite centre of mass); W2[0..1]: joint rotation, 3x3 scratch; cm.
    """
    return np.empty((3, n, 3, 3)), np.empty((9, n, 3)), np.empty((2, 3, 3)), np.empty(n)


@njit(**_KERNEL)
def _joint_rotation(kind, ax, qi, out):
    c = math.cos(qi)
    s = math.sin(qi)
    if kind == 2:
        out[0, 0] = c
        out[0, 1] = -s
        out[0, 2] = 0.0
        out[1, 0] = s
        out[1, 1] = c
        out[1, 2] = 0.0
        out[2, 0] = 0.0
        out[2, 1] = 0.0
        out[2, 2] = 1.0
    elif kind == 0:
        out[0, 0] = 1.0
        out[0, 1] = 0.0
        out[0, 2] = 0.0
        out[1, 0] = 0.0
        out[1, 1] = c
        out[1, 2] = -s
        out[2, 0] = 0.0
        out[2, 1] = s
        out[2, 2] = c
    elif kind == 1:
        out[0, 0] = c
        out[0, 1] = 0.0
        out[0, 2] = s
        out[1, 0] = 0.0
        out[1, 1] = 1.0
        out[1, 2] = 0.0
        out[2, 0] = -s
        out[2, 1] = 0.0
        out[2, 2] = c
    else:  # Rodrigues about a unit axis
        x, y, z = ax[0], ax[1], ax[2]
        C = 1.0 - c
        out[0, 0] = c + C * x * x
        out[0, 1] = C * x * y - s * z
        out[0, 2] = C * x * z + s * y
        out[1, 0] = C * x * y + s * z
        out[1, 1] = c + C * y * y
        out[1, 2] = C * y * z - s * x
        out[2, 0] = C * x * z - s * y
        out[2, 1] = C * y * z + s * x
        out[2, 2] = c + C * z * z


def axis_rotation(axis: Vector, angle: float) -> Vector:
    """The rotation by angle [rad] about axis (normalised here): the joint kernel's Rodrigues."""
    u = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    out = np.empty((3, 3))
    _joint_rotation(3, u, float(angle), out)
    return out


@njit(**_KERNEL)
def _e3(a0, a1, a2, b0, b1, b2, row):
    """a . b of two 3-vectors (row: unused, the row of the 3x3 product it belongs to)."""
    return a0 * b0 + a1 * b1 + a2 * b2


@njit(**_KERNEL)
def kinematics(rob, wk, q, Rf, pf, J):
    """Joint placements, tool pose (Rf, pf) and the tool Jacobian J in LOCAL_WORLD_ALIGNED.

    Forward kinematics along the chain (each revolute joint turns its placement's columns);
    the Jacobian column of joint c is [a_c x (p_f - p_c); a_c] with a_c the joint's axis in
    frame 0 (geometric Jacobian, Section 2).
    """
    Xr, Xp, kind, axis = rob.Xr, rob.Xp, rob.kind, rob.axis
    tj, tR, tp = rob.tool_joint, rob.tool_R, rob.tool_p
    W33, W3, W2, cm = wk
    Rj, lR, oR, op = W2[0], W33[0], W33[1], W3[0]
    n = q.shape[0]
    for i in range(n):
        k = kind[i]
        if k == 3:  # unaligned axis: placement times the axis-angle rotation
            _joint_rotation(k, axis[i], q[i], Rj)
            for a in range(3):
                for b in range(3):
                    lR[i, a, b] = _e3(
                        Xr[i, a, 0], Xr[i, a, 1], Xr[i, a, 2], Rj[0, b], Rj[1, b], Rj[2, b], a
                    )
        else:  # pinocchio's TransformRevolute::se3Action on the placement's columns
            c = math.cos(q[i])
            s = math.sin(q[i])
            u = (k + 1) % 3  # the column turned into the next one
            for a in range(3):
                lR[i, a, k] = Xr[i, a, k]
                lR[i, a, u] = c * Xr[i, a, u] + s * Xr[i, a, (k + 2) % 3]
            # the remaining column: cross product of the other two, in cyclic order
            m = (k + 2) % 3
            x0, x1, x2 = lR[i, 0, k], lR[i, 1, k], lR[i, 2, k]
            y0, y1, y2 = lR[i, 0, u], lR[i, 1, u], lR[i, 2, u]
            lR[i, 0, m] = x1 * y2 - x2 * y1
            lR[i, 1, m] = x2 * y0 - x0 * y2
            lR[i, 2, m] = x0 * y1 - x1 * y0
        if i == 0:
            for a in range(3):
                op[0, a] = Xp[0, a]
                for b in range(3):
                    oR[0, a, b] = lR[0, a, b]
        else:
            for a in range(3):
                op[i, a] = op[i - 1, a] + _e3(
                    oR[i - 1, a, 0], oR[i - 1, a, 1], oR[i - 1, a, 2],
                    Xp[i, 0], Xp[i, 1], Xp[i, 2], a,
                )  # fmt: skip
                for b in range(3):
                    oR[i, a, b] = _e3(
                        oR[i - 1, a, 0], oR[i - 1, a, 1], oR[i - 1, a, 2],
                        lR[i, 0, b], lR[i, 1, b], lR[i, 2, b], a,
                    )  # fmt: skip
    for a in range(3):
        pf[a] = op[tj, a] + _e3(oR[tj, a, 0], oR[tj, a, 1], oR[tj, a, 2], tp[0], tp[1], tp[2], a)
        for b in range(3):
            Rf[a, b] = _e3(
                oR[tj, a, 0], oR[tj, a, 1], oR[tj, a, 2], tR[0, b], tR[1, b], tR[2, b], a
            )
    for c in range(n):
        if c <= tj:
            k = kind[c]
            if k == 3:
                ax0 = _e3(
                    oR[c, 0, 0], oR[c, 0, 1], oR[c, 0, 2], axis[c, 0], axis[c, 1], axis[c, 2], 0
                )
                ax1 = _e3(
                    oR[c, 1, 0], oR[c, 1, 1], oR[c, 1, 2], axis[c, 0], axis[c, 1], axis[c, 2], 1
                )
                ax2 = _e3(
                    oR[c, 2, 0], oR[c, 2, 1], oR[c, 2, 2], axis[c, 0], axis[c, 1], axis[c, 2], 2
                )
            else:  # the world axis is a column of oR
                ax0, ax1, ax2 = oR[c, 0, k], oR[c, 1, k], oR[c, 2, k]
            x0, x1, x2 = _cross(ax0, ax1, ax2, pf[0] - op[c, 0], pf[1] - op[c, 1], pf[2] - op[c, 2])
            J[0, c], J[1, c], J[2, c] = x0, x1, x2
            J[3, c] = ax0
            J[4, c] = ax1
            J[5, c] = ax2
        else:
            for a in range(6):
                J[a, c] = 0.0


@njit(**_KERNEL)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(**_KERNEL)
def dynamics(rob, wk, dq, Rf, M, nle, acc):
    """M (with armature), C qd + g and the tool's classical acceleration at qdd = 0.

    Needs _kinematics at the same q first. Velocities and accelerations are propagated in the
    joint frames (recursive Newton-Euler, qdd = 0); acc = [linear; angular] of the tool frame in
    LOCAL_WORLD_ALIGNED (Jdot qd). M by the composite-rigid-body algorithm.
    """
    Xp, axis, mass, com, Ic = rob.Xp, rob.axis, rob.mass, rob.com, rob.Ic
    arm, grav, tj, tR, tp = rob.armature, rob.gravity, rob.tool_joint, rob.tool_R, rob.tool_p
    W33, W3, W2, cm = wk
    lR, cI, S3 = W33[0], W33[2], W2[1]
    w, v, aw, av, gl, fl, fa, cc = W3[1], W3[2], W3[3], W3[4], W3[5], W3[6], W3[7], W3[8]
    n = dq.shape[0]
    # --- forward: velocities and accelerations in the joint frames
    for i in range(n):
        if i == 0:
            pw0 = pw1 = pw2 = 0.0
            pv0 = pv1 = pv2 = 0.0
            pa0 = pa1 = pa2 = 0.0
            pb0 = pb1 = pb2 = 0.0
            pg0, pg1, pg2 = -grav[0], -grav[1], -grav[2]
        else:
            pw0, pw1, pw2 = w[i - 1, 0], w[i - 1, 1], w[i - 1, 2]
            pv0, pv1, pv2 = v[i - 1, 0], v[i - 1, 1], v[i - 1, 2]
            pa0, pa1, pa2 = aw[i - 1, 0], aw[i - 1, 1], aw[i - 1, 2]
            pb0, pb1, pb2 = av[i - 1, 0], av[i - 1, 1], av[i - 1, 2]
            pg0, pg1, pg2 = gl[i - 1, 0], gl[i - 1, 1], gl[i - 1, 2]
        p0, p1, p2 = Xp[i, 0], Xp[i, 1], Xp[i, 2]
        # motion seen in frame i: R^T w, R^T (v - p x w)
        c0, c1, c2 = _cross(p0, p1, p2, pw0, pw1, pw2)
        u0, u1, u2 = pv0 - c0, pv1 - c1, pv2 - c2
        d0, d1, d2 = _cross(p0, p1, p2, pa0, pa1, pa2)
        e0, e1, e2 = pb0 - d0, pb1 - d1, pb2 - d2
        sw0, sw1, sw2 = axis[i, 0] * dq[i], axis[i, 1] * dq[i], axis[i, 2] * dq[i]
        for a in range(3):
            w[i, a] = lR[i, 0, a] * pw0 + lR[i, 1, a] * pw1 + lR[i, 2, a] * pw2
            v[i, a] = lR[i, 0, a] * u0 + lR[i, 1, a] * u1 + lR[i, 2, a] * u2
            aw[i, a] = lR[i, 0, a] * pa0 + lR[i, 1, a] * pa1 + lR[i, 2, a] * pa2
            av[i, a] = lR[i, 0, a] * e0 + lR[i, 1, a] * e1 + lR[i, 2, a] * e2
            gl[i, a] = lR[i, 0, a] * pg0 + lR[i, 1, a] * pg1 + lR[i, 2, a] * pg2
        w[i, 0] += sw0
        w[i, 1] += sw1
        w[i, 2] += sw2
        # a += v x (S qd)   (motion cross product)
        x0, x1, x2 = _cross(w[i, 0], w[i, 1], w[i, 2], sw0, sw1, sw2)
        y0, y1, y2 = _cross(v[i, 0], v[i, 1], v[i, 2], sw0, sw1, sw2)
        aw[i, 0] += x0
        aw[i, 1] += x1
        aw[i, 2] += x2
        av[i, 0] += y0
        av[i, 1] += y1
        av[i, 2] += y2
    # --- the tool frame's classical acceleration (LOCAL_WORLD_ALIGNED)
    c0, c1, c2 = _cross(tp[0], tp[1], tp[2], w[tj, 0], w[tj, 1], w[tj, 2])
    d0, d1, d2 = _cross(tp[0], tp[1], tp[2], aw[tj, 0], aw[tj, 1], aw[tj, 2])
    u0, u1, u2 = v[tj, 0] - c0, v[tj, 1] - c1, v[tj, 2] - c2
    e0, e1, e2 = av[tj, 0] - d0, av[tj, 1] - d1, av[tj, 2] - d2
    wf0 = tR[0, 0] * w[tj, 0] + tR[1, 0] * w[tj, 1] + tR[2, 0] * w[tj, 2]
    wf1 = tR[0, 1] * w[tj, 0] + tR[1, 1] * w[tj, 1] + tR[2, 1] * w[tj, 2]
    wf2 = tR[0, 2] * w[tj, 0] + tR[1, 2] * w[tj, 1] + tR[2, 2] * w[tj, 2]
    vf0 = tR[0, 0] * u0 + tR[1, 0] * u1 + tR[2, 0] * u2
    vf1 = tR[0, 1] * u0 + tR[1, 1] * u1 + tR[2, 1] * u2
    vf2 = tR[0, 2] * u0 + tR[1, 2] * u1 + tR[2, 2] * u2
    af0 = tR[0, 0] * aw[tj, 0] + tR[1, 0] * aw[tj, 1] + tR[2, 0] * aw[tj, 2]
    af1 = tR[0, 1] * aw[tj, 0] + tR[1, 1] * aw[tj, 1] + tR[2, 1] * aw[tj, 2]
    af2 = tR[0, 2] * aw[tj, 0] + tR[1, 2] * aw[tj, 1] + tR[2, 2] * aw[tj, 2]
    x0, x1, x2 = _cross(wf0, wf1, wf2, vf0, vf1, vf2)
    bf0 = tR[0, 0] * e0 + tR[1, 0] * e1 + tR[2, 0] * e2 + x0
    bf1 = tR[0, 1] * e0 + tR[1, 1] * e1 + tR[2, 1] * e2 + x1
    bf2 = tR[0, 2] * e0 + tR[1, 2] * e1 + tR[2, 2] * e2 + x2
    for a in range(3):
        acc[a] = Rf[a, 0] * bf0 + Rf[a, 1] * bf1 + Rf[a, 2] * bf2
        acc[3 + a] = Rf[a, 0] * af0 + Rf[a, 1] * af1 + Rf[a, 2] * af2
    # --- recursive Newton-Euler: f_i = I a_i(with gravity) + v_i x* (I v_i)
    for i in range(n):
        m = mass[i]
        k0, k1, k2 = com[i, 0], com[i, 1], com[i, 2]
        w0, w1, w2 = w[i, 0], w[i, 1], w[i, 2]
        v0, v1, v2 = v[i, 0], v[i, 1], v[i, 2]
        g0, g1, g2 = aw[i, 0], aw[i, 1], aw[i, 2]
        h0, h1, h2 = av[i, 0] + gl[i, 0], av[i, 1] + gl[i, 1], av[i, 2] + gl[i, 2]
        # momentum I v: linear m (v - c x w), angular Ic w + c x linear
        c0, c1, c2 = _cross(k0, k1, k2, w0, w1, w2)
        ml0, ml1, ml2 = m * (v0 - c0), m * (v1 - c1), m * (v2 - c2)
        e0, e1, e2 = _cross(k0, k1, k2, ml0, ml1, ml2)
        ma0 = Ic[i, 0, 0] * w0 + Ic[i, 0, 1] * w1 + Ic[i, 0, 2] * w2 + e0
        ma1 = Ic[i, 1, 0] * w0 + Ic[i, 1, 1] * w1 + Ic[i, 1, 2] * w2 + e1
        ma2 = Ic[i, 2, 0] * w0 + Ic[i, 2, 1] * w1 + Ic[i, 2, 2] * w2 + e2
        # I a
        c0, c1, c2 = _cross(k0, k1, k2, g0, g1, g2)
        il0, il1, il2 = m * (h0 - c0), m * (h1 - c1), m * (h2 - c2)
        e0, e1, e2 = _cross(k0, k1, k2, il0, il1, il2)
        ia0 = Ic[i, 0, 0] * g0 + Ic[i, 0, 1] * g1 + Ic[i, 0, 2] * g2 + e0
        ia1 = Ic[i, 1, 0] * g0 + Ic[i, 1, 1] * g1 + Ic[i, 1, 2] * g2 + e1
        ia2 = Ic[i, 2, 0] * g0 + Ic[i, 2, 1] * g1 + Ic[i, 2, 2] * g2 + e2
        # v x* h: linear w x hl, angular w x ha + v x hl
        x0, x1, x2 = _cross(w0, w1, w2, ml0, ml1, ml2)
        y0, y1, y2 = _cross(w0, w1, w2, ma0, ma1, ma2)
        z0, z1, z2 = _cross(v0, v1, v2, ml0, ml1, ml2)
        fl[i, 0], fl[i, 1], fl[i, 2] = il0 + x0, il1 + x1, il2 + x2
        fa[i, 0], fa[i, 1], fa[i, 2] = ia0 + (y0 + z0), ia1 + (y1 + z1), ia2 + (y2 + z2)
    for i in range(n - 1, -1, -1):
        nle[i] = axis[i, 0] * fa[i, 0] + axis[i, 1] * fa[i, 1] + axis[i, 2] * fa[i, 2]
        if i > 0:
            # f_parent += X_i f_i: linear R fl, angular R fa + p x (R fl)
            r0 = lR[i, 0, 0] * fl[i, 0] + lR[i, 0, 1] * fl[i, 1] + lR[i, 0, 2] * fl[i, 2]
            r1 = lR[i, 1, 0] * fl[i, 0] + lR[i, 1, 1] * fl[i, 1] + lR[i, 1, 2] * fl[i, 2]
            r2 = lR[i, 2, 0] * fl[i, 0] + lR[i, 2, 1] * fl[i, 1] + lR[i, 2, 2] * fl[i, 2]
            t0 = lR[i, 0, 0] * fa[i, 0] + lR[i, 0, 1] * fa[i, 1] + lR[i, 0, 2] * fa[i, 2]
            t1 = lR[i, 1, 0] * fa[i, 0] + lR[i, 1, 1] * fa[i, 1] + lR[i, 1, 2] * fa[i, 2]
            t2 = lR[i, 2, 0] * fa[i, 0] + lR[i, 2, 1] * fa[i, 1] + lR[i, 2, 2] * fa[i, 2]
            x0, x1, x2 = _cross(Xp[i, 0], Xp[i, 1], Xp[i, 2], r0, r1, r2)
            fl[i - 1, 0] += r0
            fl[i - 1, 1] += r1
            fl[i - 1, 2] += r2
            fa[i - 1, 0] += t0 + x0
            fa[i - 1, 1] += t1 + x1
            fa[i - 1, 2] += t2 + x2
    # --- composite-rigid-body algorithm
    for i in range(n):
        cm[i] = mass[i]
        for a in range(3):
            cc[i, a] = com[i, a]
            for b in range(3):
                cI[i, a, b] = Ic[i, a, b]
    for i in range(n - 1, -1, -1):
        m = cm[i]
        s0, s1, s2 = axis[i, 0], axis[i, 1], axis[i, 2]
        c0, c1, c2 = _cross(cc[i, 0], cc[i, 1], cc[i, 2], s0, s1, s2)
        F0, F1, F2 = -m * c0, -m * c1, -m * c2  # linear: m (0 - c x S)
        e0, e1, e2 = _cross(cc[i, 0], cc[i, 1], cc[i, 2], F0, F1, F2)
        G0 = cI[i, 0, 0] * s0 + cI[i, 0, 1] * s1 + cI[i, 0, 2] * s2 + e0
        G1 = cI[i, 1, 0] * s0 + cI[i, 1, 1] * s1 + cI[i, 1, 2] * s2 + e1
        G2 = cI[i, 2, 0] * s0 + cI[i, 2, 1] * s1 + cI[i, 2, 2] * s2 + e2
        M[i, i] = s0 * G0 + s1 * G1 + s2 * G2 + arm[i]
        for j in range(i, 0, -1):  # carry the force to the ancestors, frame j -> j - 1
            r0 = lR[j, 0, 0] * F0 + lR[j, 0, 1] * F1 + lR[j, 0, 2] * F2
            r1 = lR[j, 1, 0] * F0 + lR[j, 1, 1] * F1 + lR[j, 1, 2] * F2
            r2 = lR[j, 2, 0] * F0 + lR[j, 2, 1] * F1 + lR[j, 2, 2] * F2
            t0 = lR[j, 0, 0] * G0 + lR[j, 0, 1] * G1 + lR[j, 0, 2] * G2
            t1 = lR[j, 1, 0] * G0 + lR[j, 1, 1] * G1 + lR[j, 1, 2] * G2
            t2 = lR[j, 2, 0] * G0 + lR[j, 2, 1] * G1 + lR[j, 2, 2] * G2
            x0, x1, x2 = _cross(Xp[j, 0], Xp[j, 1], Xp[j, 2], r0, r1, r2)
            F0, F1, F2 = r0, r1, r2
            G0, G1, G2 = t0 + x0, t1 + x1, t2 + x2
            mij = axis[j - 1, 0] * G0 + axis[j - 1, 1] * G1 + axis[j - 1, 2] * G2
            M[i, j - 1] = mij
            M[j - 1, i] = mij
        if i > 0:
            # composite of i, expressed in frame i - 1, added to the composite of i - 1
            for a in range(3):
                for b in range(3):
                    S3[a, b] = (
                        lR[i, a, 0] * cI[i, 0, b]
                        + lR[i, a, 1] * cI[i, 1, b]
                        + lR[i, a, 2] * cI[i, 2, b]
                    )
            q0 = lR[i, 0, 0] * cc[i, 0] + lR[i, 0, 1] * cc[i, 1] + lR[i, 0, 2] * cc[i, 2] + Xp[i, 0]
            q1 = lR[i, 1, 0] * cc[i, 0] + lR[i, 1, 1] * cc[i, 1] + lR[i, 1, 2] * cc[i, 2] + Xp[i, 1]
            q2 = lR[i, 2, 0] * cc[i, 0] + lR[i, 2, 1] * cc[i, 1] + lR[i, 2, 2] * cc[i, 2] + Xp[i, 2]
            ma = cm[i - 1]
            mb = m
            mab = ma + mb
            inv = 1.0 / mab
            d0, d1, d2 = cc[i - 1, 0] - q0, cc[i - 1, 1] - q1, cc[i - 1, 2] - q2
            kab = ma * mb * inv
            dd = d0 * d0 + d1 * d1 + d2 * d2
            for a in range(3):
                for b in range(3):
                    Ib = S3[a, 0] * lR[i, b, 0] + S3[a, 1] * lR[i, b, 1] + S3[a, 2] * lR[i, b, 2]
                    dab = (d0 if a == 0 else (d1 if a == 1 else d2)) * (
                        d0 if b == 0 else (d1 if b == 1 else d2)
                    )
                    # parallel axes: - m_a m_b / m_ab [d]x^2 = m_a m_b / m_ab (|d|^2 I - d d^T)
                    cI[i - 1, a, b] += Ib + kab * ((dd if a == b else 0.0) - dab)
            cc[i - 1, 0] = cc[i - 1, 0] * (ma * inv) + (mb * inv) * q0
            cc[i - 1, 1] = cc[i - 1, 1] * (ma * inv) + (mb * inv) * q1
            cc[i - 1, 2] = cc[i - 1, 2] * (ma * inv) + (mb * inv) * q2
            cm[i - 1] = mab


@njit(**_KERNEL)
def cholesky(M, L, Linv):
    """M = L L^T (M symmetric positive definite); Linv holds 1 / diag(L)."""
    n = M.shape[0]
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(s)
        Linv[j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * Linv[j]


@njit(**_KERNEL)
def cholesky_solve(L, Linv, b, x):
    n = b.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s * Linv[i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s * Linv[i]


@njit(**_KERNEL)
def lu_solve(A, b, LU, piv, x):
    """x = A^-1 b by Gaussian elimination with partial pivoting (LAPACK gesv); False if singular."""
    n = b.shape[0]
    for i in range(n):
        x[i] = b[i]
        for j in range(n):
            LU[i, j] = A[i, j]
    for k in range(n):
        p = k
        big = abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                big = abs(LU[i, k])
                p = i
        piv[k] = p
        if LU[p, k] == 0.0:
            return False
        if p != k:
            for j in range(n):
                tmp = LU[k, j]
                LU[k, j] = LU[p, j]
                LU[p, j] = tmp
            tmp = x[k]
            x[k] = x[p]
            x[p] = tmp
        r = 1.0 / LU[k, k]
        for i in range(k + 1, n):
            LU[i, k] *= r
            f = LU[i, k]
            for j in range(k + 1, n):
                LU[i, j] -= f * LU[k, j]
            x[i] -= f * x[k]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * x[j]
        x[i] = s / LU[i, i]
    return True


# =============================================================================================
# Compiled plant: one evaluation of sim.engine.plant.Plant._evaluate (+ the LuGre state derivative)


@njit(**_KERNEL)
def cond(J, Vs, Aw, d2):
    """cond(J) = sigma_max / sigma_min by one-sided Jacobi (Hestenes), warm-started.

    Vs: the right singular vectors of the previous sample as its rows, Vs[j] = v_j
    (re-orthonormalised here), updated in place; Aw: 6x6 scratch, Aw[j] = J v_j; d2: n scratch
    (squared norms). Vectors as rows, so that a rotation runs along contiguous memory (10 %
    faster than columns, the same operations in the same order: docs/performance.md). High
    relative accuracy for every singular value, as LAPACK's. The vectors J v_j are rotated
    pairwise until they are orthogonal; their norms are then the singular values. Warm-started,
    the first sweep's rotations are about as large as J's change in one sample (1e-4 at
    T = 0.1 ms). A sweep
    whose largest cosine was c leaves cosines of about c^2 (each later rotation of the sweep
    changes the zeroed pairs by the product of two such angles), and a column norm is off its
    singular value by the square of the cosines left, relatively (by the cosine itself, 1e-8,
    only if two singular values are equal to 1e-8): c <= 1e-4 leaves about 1e-16, round-off, so
    that sweep is the last (sec5: one sweep per sample; with the threshold
    at 1e-8, as before, two, for the same values: 2e-15 from LAPACK's along 2 s of sec5). The
    norms are kept updated through a sweep (LAPACK's dgesvj does the same) and recomputed at the
    start of each sweep and at the end.
    """
    n = J.shape[1]
    for j in range(n):  # modified Gram-Schmidt on the rows of Vs
        for i in range(j):
            d = 0.0
            for r in range(n):
                d += Vs[i, r] * Vs[j, r]
            for r in range(n):
                Vs[j, r] -= d * Vs[i, r]
        d = 0.0
        for r in range(n):
            d += Vs[j, r] * Vs[j, r]
        d = 1.0 / math.sqrt(d)
        for r in range(n):
            Vs[j, r] *= d
    m = J.shape[0]
    for i in range(m):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += J[i, k] * Vs[j, k]
            Aw[j, i] = s
    for _sweep in range(60):
        for j in range(n):
            s = 0.0
            for i in range(m):
                s += Aw[j, i] * Aw[j, i]
            d2[j] = s
        largest = 0.0
        for p in range(n - 1):
            for q in range(p + 1, n):
                al = d2[p]
                be = d2[q]
                ga = 0.0
                for i in range(m):
                    ga += Aw[p, i] * Aw[q, i]
                if ga == 0.0:
                    continue
                cosine = abs(ga) / math.sqrt(al * be)
                if cosine <= 1e-15:
                    continue
                largest = max(largest, cosine)
                zeta = (be - al) / (2.0 * ga)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(m):
                    ap = Aw[p, i]
                    aq = Aw[q, i]
                    Aw[p, i] = c * ap - s * aq
                    Aw[q, i] = s * ap + c * aq
                for i in range(n):
                    vp = Vs[p, i]
                    vq = Vs[q, i]
                    Vs[p, i] = c * vp - s * vq
                    Vs[q, i] = s * vp + c * vq
                d2[p] = al - t * ga  # the rotated vectors' squared norms
                d2[q] = be + t * ga
        if largest <= 1e-4:  # what is left is round-off (see above)
            break
    smax = 0.0
    smin = np.inf
    for j in range(n):
        s = 0.0
        for i in range(m):
            s += Aw[j, i] * Aw[j, i]
        s = math.sqrt(s)
        smax = max(smax, s)
        smin = min(smin, s)
    return smax / smin


@njit(cache=True, error_model="numpy")
def _terms(rob, q, dq):
    n = q.shape[0]
    wk = workspace(n)
    Rf = np.empty((3, 3))
    pf = np.empty(3)
    J = np.empty((6, n))
    M = np.empty((n, n))
    nle = np.empty(n)
    acc = np.empty(6)
    kinematics(rob, wk, q, Rf, pf, J)
    dynamics(rob, wk, dq, Rf, M, nle, acc)
    return M, nle, J, acc, Rf, pf


def chain_terms(chain: Chain, q: Vector, dq: Vector) -> dict[str, Vector]:
    """The kernels' dynamics at (q, dq): M (with armature), C qd + g, J, Jdot qd, tool pose.

    J is the tool's geometric Jacobian in LOCAL_WORLD_ALIGNED (rows [v; omega], frame 0);
    Jdot_qd the tool's classical acceleration at qdd = 0, [linear; angular].
    """
    M, nle, J, acc, Rf, pf = _terms(
        chain.params(), np.asarray(q, dtype=float), np.asarray(dq, dtype=float)
    )
    return {"M": M, "nle": nle, "J": J, "Jdot_qd": acc, "R": Rf, "p": pf}
