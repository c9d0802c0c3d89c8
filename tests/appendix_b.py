"""Appendix B of the paper, transcribed symbol for symbol (pure numpy, no pinocchio).

"Robot force control without dynamic model: theory and experiments", Appendix B:
"Kinematics and Dynamic Model of Robot A465 of CRS Robotics".

Contents
--------
* Tables I, III, IV as module-level constants.
* ``dh_transforms`` / ``fk_printed``: the printed A1..A6 and 0T6 = A1 A2 A3 A4 A5 A6.
* ``jacobian_printed``: the printed elements j11..j66 (rows [linear; angular], frame 0).
* ``mass_matrix_printed``: the printed lower triangle h11..h66, mirrored.
* ``gravity_printed``: the printed g1..g6.
* ``mass_matrix_from_links`` / ``gravity_from_links``: an independent numerical
  Euler-Lagrange reference built from the printed DH frames (no pinocchio).
* ``j11_corrected``, ``j34_corrected``, ``jacobian_corrected``: the two misprinted Jacobian
  elements, corrected (evidence in ``docs/appendix_b_misprints.md``).  The printed H(q) and
  g(q) agree with the reference identically (for arbitrary parameter values) and need no
  correction.

The seed text is an OCR of a two-column PDF: the long ``aligned`` block of H(q) has the
left and right columns interleaved line by line.  Each ``h_ij`` below carries a comment
saying from which lines it was reassembled.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

# --------------------------------------------------------------------------------------
# Table I. Direct kinematic parameters (m)
# --------------------------------------------------------------------------------------
d1 = 0.330
a2 = 0.305
d4 = 0.330
d6 = 0.148

# --------------------------------------------------------------------------------------
# Table IV. Masses, friction coefficients, moments of inertia, centres of mass
# --------------------------------------------------------------------------------------
lc1, lc2, lc3, lc4, lc5, lc6 = 0.150, 0.140, 0.070, 0.140, 0.03, 0.04  # (m)
m1, m2, m3, m4, m5, m6 = 18.3, 15.0, 13.5, 10.8, 5.8, 1.0  # (kg)
I111, I122, I133 = 0.8, 0.7, 0.9  # (kg m^2)
I211, I222, I233 = 0.85, 0.8, 0.75
I311, I322, I333 = 0.70, 0.75, 0.60
I411, I422, I433 = 0.45, 0.50, 0.40
I511, I522, I533 = 0.18, 0.20, 0.15
I611, I622, I633 = 0.10, 0.08, 0.09
d11, d22, d33, d44, d55, d66 = 3.0, 2.6, 2.5, 1.8, 1.5, 1.2  # viscous (kg m^2/s), eq. (49)
b_x, b_y, b_z = 0.61, 0.61, 0.61  # (N s), eq. (50)
cb_x, cb_y, cb_z = 0.47, 0.47, 0.47  # (N), eq. (51)

g = 9.81  # gravity constant (m/s^2), text after g6

# --------------------------------------------------------------------------------------
# Table III. Motor parameters (motor i = 1..6)
# --------------------------------------------------------------------------------------
r1, r2, r3, r4, r5, r6 = 100.0, 100.0, 100.0, 101.0, 100.0, 101.0  # gear ratio
Jm1, Jm2, Jm3 = 9.0376e-5, 9.0376e-5, 9.0376e-5  # rotor inertia (kg m^2)
Jm4, Jm5, Jm6 = 4.9e-6, 4.9e-6, 4.9e-6
fm1, fm2, fm3 = 9.70996e-5, 9.70996e-5, 9.70996e-5  # rotor friction (kg m^2/s)
fm4, fm5, fm6 = 0.02234, 0.02234, 4.6792e-5
Ka1, Ka2, Ka3, Ka4, Ka5, Ka6 = 0.14234, 0.14234, 0.14234, 0.053, 0.053, 0.0392  # (N m/A)
Ra1, Ra2, Ra3, Ra4, Ra5, Ra6 = 0.84, 0.84, 0.84, 2.7, 2.7, 6.9  # (Ohm)
Kb1, Kb2, Kb3, Kb4, Kb5, Kb6 = 0.14229, 0.14229, 0.14229, 0.0534, 0.0534, 0.0392  # (V s/rad)

R_GEAR: Array = np.array([r1, r2, r3, r4, r5, r6])
J_M: Array = np.array([Jm1, Jm2, Jm3, Jm4, Jm5, Jm6])
F_M: Array = np.array([fm1, fm2, fm3, fm4, fm5, fm6])
K_A: Array = np.array([Ka1, Ka2, Ka3, Ka4, Ka5, Ka6])
R_A: Array = np.array([Ra1, Ra2, Ra3, Ra4, Ra5, Ra6])
K_B: Array = np.array([Kb1, Kb2, Kb3, Kb4, Kb5, Kb6])

MASSES: Array = np.array([m1, m2, m3, m4, m5, m6])
INERTIAS: Array = np.array(
    [
        [I111, I122, I133],
        [I211, I222, I233],
        [I311, I322, I333],
        [I411, I422, I433],
        [I511, I522, I533],
        [I611, I622, I633],
    ]
)
D_VISCOUS: Array = np.diag([d11, d22, d33, d44, d55, d66])  # eq. (49)
B_V: Array = np.diag([b_x, b_y, b_z, 0.0, 0.0, 0.0])  # eq. (50)
B_C: Array = np.diag([cb_x, cb_y, cb_z, 0.0, 0.0, 0.0])  # eq. (51)


def motor_matrices() -> tuple[Array, Array, Array, Array]:
    """D_n, D_j, D_f, D_K of the motor-dynamics model (Appendix B, Table III)."""
    dn = np.diag(1.0 / R_GEAR**2)
    dj = np.diag(J_M)
    df = np.diag(F_M + K_A * K_B / R_A)
    dk = np.diag(K_A / (R_A * R_GEAR))
    return dn, dj, df, dk


def reflected_rotor_inertia() -> Array:
    """D_n^{-1} D_j = diag(r_i^2 J_mi): the motor term added to H(q) in the dynamic model."""
    dn, dj, _, _ = motor_matrices()
    return np.linalg.inv(dn) @ dj


# --------------------------------------------------------------------------------------
# Trigonometric nomenclature (Table II)
# --------------------------------------------------------------------------------------
def _trig(q: Array) -> tuple[float, ...]:
    """s1..s6, c1..c6, s23, c23 of Table II."""
    q = np.asarray(q, dtype=float)
    s = np.sin(q)
    c = np.cos(q)
    s23 = float(np.sin(q[1] + q[2]))
    c23 = float(np.cos(q[1] + q[2]))
    return (*(float(x) for x in s), *(float(x) for x in c), s23, c23)


# --------------------------------------------------------------------------------------
# Direct kinematics
# --------------------------------------------------------------------------------------
def dh_transforms(q: Array) -> list[Array]:
    """A1..A6 exactly as printed in Appendix B (with Table I)."""
    s1, s2, s3, s4, s5, s6, c1, c2, c3, c4, c5, c6, _, _ = _trig(q)
    A1 = np.array([[c1, 0, s1, 0], [s1, 0, -c1, 0], [0, 1, 0, d1], [0, 0, 0, 1]], dtype=float)
    A2 = np.array(
        [[c2, -s2, 0, a2 * c2], [s2, c2, 0, a2 * s2], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float
    )
    A3 = np.array([[c3, 0, s3, 0], [s3, 0, -c3, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)
    A4 = np.array([[c4, 0, -s4, 0], [s4, 0, c4, 0], [0, -1, 0, d4], [0, 0, 0, 1]], dtype=float)
    A5 = np.array([[c5, 0, s5, 0], [s5, 0, -c5, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)
    A6 = np.array([[c6, -s6, 0, 0], [s6, c6, 0, 0], [0, 0, 1, d6], [0, 0, 0, 1]], dtype=float)
    return [A1, A2, A3, A4, A5, A6]


def frames(q: Array) -> list[Array]:
    """0T0, 0T1, ..., 0T6 (cumulative products of the printed A_i)."""
    out = [np.eye(4)]
    for A in dh_transforms(q):
        out.append(out[-1] @ A)
    return out


def fk_printed(q: Array) -> Array:
    """0T6 = A1 A2 A3 A4 A5 A6 (Appendix B)."""
    return frames(q)[-1]


# --------------------------------------------------------------------------------------
# Geometric Jacobian
# --------------------------------------------------------------------------------------
def jacobian_printed(q: Array) -> Array:
    """J(q) from the printed j11..j66 (rows [linear; angular], frame 0)."""
    s1, s2, s3, s4, s5, s6, c1, c2, c3, c4, c5, c6, s23, c23 = _trig(q)
    J = np.zeros((6, 6))
    # row 1
    J[0, 0] = (
        -d6 * s5 * s1 * c23 * c4
        + d6 * s5 * c1 * s4
        + d6 * s1 * s23 * c5
        - s1 * s23 * d4
        - s1 * a2 * c2
    )
    J[0, 1] = -c1 * (d6 * s23 * c4 * s5 - d6 * c23 * c5 - c23 * d4 + a2 * s2)
    J[0, 2] = c1 * (-d6 * s23 * c4 * s5 + d6 * c23 * c5 + c23 * d4)
    J[0, 3] = -d6 * s5 * (-s1 * c4 + c1 * c23 * s4)
    J[0, 4] = d6 * (c1 * c4 * c23 * c5 - c1 * s23 * s5 + s4 * s1 * c5)
    J[0, 5] = 0.0
    # row 2
    J[1, 0] = (
        d6 * s5 * c1 * c23 * c4
        + d6 * s5 * s1 * s4
        + d6 * c1 * s23 * c5
        + c1 * s23 * d4
        + c1 * a2 * c2
    )
    J[1, 1] = -s1 * (d6 * s23 * c4 * s5 - d6 * c23 * c5 - c23 * d4 + a2 * s2)
    J[1, 2] = s1 * (-d6 * s23 * c4 * s5 + d6 * c23 * c5 + c23 * d4)
    J[1, 3] = -d6 * s5 * (s1 * c23 * s4 + c1 * c4)
    J[1, 4] = -d6 * (s1 * s23 * s5 + s4 * c1 * c5 - s1 * c4 * c23 * c5)
    J[1, 5] = 0.0
    # row 3
    J[2, 0] = 0.0
    J[2, 1] = d6 * s5 * c23 * c4 + d6 * s23 * c5 + s23 * d4 + a2 * c2
    J[2, 2] = d6 * s5 * c23 * c4 + d6 * s23 * c5 + s23 * d4
    J[2, 3] = -s23 * d6 * s4
    J[2, 4] = d6 * (s23 * c4 * c5 + c23 * s5)
    J[2, 5] = 0.0
    # row 4
    J[3, 0] = 0.0
    J[3, 1] = s1
    J[3, 2] = s1
    J[3, 3] = c1 * s23
    J[3, 4] = -c1 * c23 * s4 + s1 * c4
    J[3, 5] = s5 * c1 * c23 * c4 + s5 * s1 * s4 + c1 * s23 * c5
    # row 5
    J[4, 0] = 0.0
    J[4, 1] = -c1
    J[4, 2] = -c1
    J[4, 3] = s1 * s23
    J[4, 4] = -s1 * c23 * s4 - c1 * c4
    J[4, 5] = s5 * s1 * c23 * c4 - s5 * c1 * s4 + s1 * s23 * c5
    # row 6
    J[5, 0] = 1.0
    J[5, 1] = 0.0
    J[5, 2] = 0.0
    J[5, 3] = -c23
    J[5, 4] = -s23 * s4
    J[5, 5] = s23 * c4 * s5 - c23 * c5
    return J


# Misprints of the printed Jacobian (evidence in docs/appendix_b_misprints.md).  Both the
# DH-frame construction ``jacobian_from_frames`` and finite differences of ``fk_printed``
# disagree with the print by up to ~0.25 at random configurations; with the one-symbol
# corrections below they agree to ~1e-16.  The print is wrong, not the reference: the reference
# is built from the printed A1..A6 themselves, and every other j_ij of the print agrees with it.
def j11_corrected(q: Array) -> float:
    """j11 corrected: the third term is ``- d6 s1 s23 c5`` (printed ``+ d6 s1 s23 c5``).

    j11 = d(p_x)/d(q1) = -p_y for a first joint about z0; with the printed sign it is not
    -p_y (p_y = s1 (a2 c2 + d4 s23 + d6 (s23 c5 + c23 c4 s5)) - d6 c1 s4 s5), and it breaks the
    pattern j11 = -s1 (.) / j21 = +c1 (.) of the printed j21.
    """
    s1, s2, s3, s4, s5, s6, c1, c2, c3, c4, c5, c6, s23, c23 = _trig(q)
    return (
        -d6 * s5 * s1 * c23 * c4
        + d6 * s5 * c1 * s4
        - d6 * s1 * s23 * c5  # printed: + d6 s1 s23 c5
        - s1 * s23 * d4
        - s1 * a2 * c2
    )


def j34_corrected(q: Array) -> float:
    """j34 corrected: ``-s23 d6 s4 s5`` (printed ``-s23 d6 s4``, factor s5 missing).

    Column 4 is z3 x (p - o3) = d6 z3 x z5, whose norm is d6 |s5| (j14 and j24 both carry the
    factor d6 s5); at s5 = 0 the wrist is singular and the whole column vanishes.
    """
    s1, s2, s3, s4, s5, s6, c1, c2, c3, c4, c5, c6, s23, c23 = _trig(q)
    return -s23 * d6 * s4 * s5  # printed: -s23 d6 s4


JACOBIAN_MISPRINTS: dict[tuple[int, int], str] = {
    (1, 1): "third term printed '+ d6 s1 s23 c5', must be '- d6 s1 s23 c5'",
    (3, 4): "printed '-s23 d6 s4', must be '-s23 d6 s4 s5' (factor s5 missing)",
}
"""(row, column), 1-based -> description of the misprint of the printed j_ij."""


def jacobian_corrected(q: Array) -> Array:
    """J(q) from the printed j_ij with the misprinted j11 and j34 corrected."""
    J = jacobian_printed(q)
    J[0, 0] = j11_corrected(q)
    J[2, 3] = j34_corrected(q)
    return J


def jacobian_from_frames(q: Array) -> Array:
    """Geometric Jacobian of frame 6 from the printed DH frames: [z_{i-1} x (p - o_{i-1}); z_{i-1}].

    Independent of the printed j_ij (standard construction for revolute joints).
    """
    T = frames(q)
    p = T[6][:3, 3]
    J = np.zeros((6, 6))
    for i in range(6):
        z = T[i][:3, 2]
        o = T[i][:3, 3]
        J[:3, i] = np.cross(z, p - o)
        J[3:, i] = z
    return J


def jacobian_numeric(q: Array, eps: float = 1e-6) -> Array:
    """Geometric Jacobian of ``fk_printed`` by central finite differences.

    Linear part: d p / d q_i.  Angular part: vee(dR/dq_i R^T), i.e. the angular velocity in
    frame 0 (equivalently R vee(R^T dR/dq_i)).
    """
    q = np.asarray(q, dtype=float)
    T0 = fk_printed(q)
    R0 = T0[:3, :3]
    J = np.zeros((6, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        Tp = fk_printed(q + dq)
        Tm = fk_printed(q - dq)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * eps)
        dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * eps)
        W_body = R0.T @ dR  # skew(omega_body)
        w_body = 0.5 * np.array(
            [W_body[2, 1] - W_body[1, 2], W_body[0, 2] - W_body[2, 0], W_body[1, 0] - W_body[0, 1]]
        )
        J[3:, i] = R0 @ w_body
    return J


# --------------------------------------------------------------------------------------
# Inertia matrix H(q): printed lower triangle
# --------------------------------------------------------------------------------------
def _h_lower_printed(q: Array) -> dict[tuple[int, int], float]:
    """Printed h_ij (i >= j, 1-based) of Appendix B, reassembled from the two-column OCR."""
    s1, s2, s3, s4, s5, s6, c1, c2, c3, c4, c5, c6, s23, c23 = _trig(q)
    h: dict[tuple[int, int], float] = {}

    # Recurring brackets of the print (named only to shorten the code; each one is
    # substituted literally wherever the print writes it).
    P5a = s23 * c4 * c5 + c23 * s5  # (s23 c4 c5 + c23 s5)
    P5b = s23 * c4 * s5 - c23 * c5  # (s23 c4 s5 - c23 c5)
    P6a = s23 * c4 * c5 * c6 + c23 * s5 * c6 - s23 * s4 * s6  # (s23c4c5c6 + c23s5c6 - s23s4s6)
    P6b = s23 * c4 * c5 * s6 + c23 * s5 * s6 + s23 * s4 * c6  # (s23c4c5s6 + c23s5s6 + s23s4c6)
    Q6a = s4 * c5 * c6 + c4 * s6  # (s4 c5 c6 + c4 s6)
    Q6b = s4 * c5 * s6 - c4 * c6  # (s4 c5 s6 - c4 c6)

    # h11: LEFT column of the big aligned block, lines 1-9 (first line "h11 = m2 lc2^2 c2^2
    # + ... + m4(...)^2" up to "+ I633 (s23 c4 s5 - c23 c5)^2,").  The right-column text on
    # those lines ("- I422 c23 - I511 s5 ...", h51, h61) is NOT part of h11.
    h[1, 1] = (
        m2 * lc2**2 * c2**2
        + m3 * (a2 * c2 + lc3 * s23) ** 2
        + m4 * (a2 * c2 + lc4 * s23) ** 2
        + m5 * ((a2 * c2 + lc5 * s23 * c5 + d4 * s23 + lc5 * c23 * c4 * s5) ** 2
                + lc5**2 * s4**2 * s5**2)
        + m6 * ((a2 * c2 + lc6 * s23 * c5 + d4 * s23 + lc6 * c23 * c4 * s5) ** 2
                + lc6**2 * s4**2 * s5**2)
        + I122 + I211 * s2**2 + I222 * c2**2 + I311 * s23**2 + I333 * c23**2
        + I411 * s23**2 * c4**2 + I422 * c23**2 + I433 * s23**2 * s4**2
        + I511 * P5a**2 + I522 * s23**2 * s4**2 + I533 * P5b**2
        + I611 * P6a**2 + I622 * P6b**2 + I633 * P5b**2
    )  # fmt: skip

    # h21: LEFT column, lines 10-18 ("h21 = m5 lc5 s4 s5 (...)" to "+ I633 s4 s5 (...),").
    # The right column beside it is h61 (line 10) and h22 (lines 12-18).
    h[2, 1] = (
        m5 * lc5 * s4 * s5 * (c23 * (d4 + lc5 * c5) - a2 * s2 - lc5 * s23 * c4 * s5)
        + m6 * lc6 * s4 * s5 * (c23 * (d4 + lc6 * c5) - a2 * s2 - lc6 * s23 * c4 * s5)
        + s23 * c4 * s4 * (I411 - I433)
        + I511 * s4 * c5 * P5a
        - I522 * s23 * s4 * c4
        + I533 * s4 * s5 * P5b
        + I611 * P6a * Q6a
        + I622 * P6b * Q6b
        + I633 * s4 * s5 * P5b
    )

    # h31: LEFT column, lines 19-26 ("h31 = -m5 lc5 s4 s5 (...)" to "+ I633 s4 s5 (...),").
    # The right column beside it is the tail of h22 (lines 19-22) and h32 (lines 23-26).
    h[3, 1] = (
        -m5 * lc5 * s4 * s5 * (lc5 * s23 * c4 * s5 - c23 * (d4 + lc5 * c5))
        - m6 * lc6 * s4 * s5 * (lc6 * s23 * c4 * s5 - c23 * (d4 + lc6 * c5))
        + s23 * c4 * s4 * (I411 - I433)
        + I511 * s4 * c5 * P5a
        - I522 * s23 * s4 * c4
        + I533 * s4 * s5 * P5b
        + I611 * P6a * Q6a
        + I622 * P6b * Q6b
        + I633 * s4 * s5 * P5b
    )

    # h41: LEFT column, last two lines of the block ("h41 = -m5 lc5 s5 (...)" and
    # "- m6 lc6 s5 (...)"), continued by the RIGHT column of the FIRST FOUR lines of the block
    # ("- I422 c23 - I511 s5 (s23 c4 c5 + c23 s5) + I533 c5 (s23 c4 s5 - c23 c5)
    #   - I611 s5 c6 (...) - I622 s5 s6 (...) + I633 c5 (s23 c4 s5 - c23 c5),"): in the PDF
    # h41 ends the left column and continues at the top of the right column.
    h[4, 1] = (
        -m5 * lc5 * s5 * (lc5 * c23 * s5 + a2 * c2 * c4 + s23 * c4 * (d4 + lc5 * c5))
        - m6 * lc6 * s5 * (lc6 * c23 * s5 + a2 * c2 * c4 + s23 * c4 * (d4 + lc6 * c5))
        - I422 * c23
        - I511 * s5 * P5a
        + I533 * c5 * P5b
        - I611 * s5 * c6 * P6a
        - I622 * s5 * s6 * P6b
        + I633 * c5 * P5b
    )

    # h51: RIGHT column, lines 5-8 of the block ("h51 = -m5 lc5 s4 (...)" to
    # "- I622 c6 (s23 c4 c5 s6 + c23 s5 s6 + s23 s4 c6),").
    h[5, 1] = (
        -m5 * lc5 * s4 * (s23 * (lc5 + d4 * c5) + a2 * c2 * c5)
        - m6 * lc6 * s4 * (s23 * (lc6 + d4 * c5) + a2 * c2 * c5)
        - s23 * s4 * I522
        + I611 * s6 * P6a
        - I622 * c6 * P6b
    )

    # h61: RIGHT column, line 10 (beside the first line of h21).
    h[6, 1] = P5b * I633

    # h22: RIGHT column, lines 12-22 ("h22 = m2 lc2^2 + m3 (...)" to
    # "+ I622 (s4 c5 s6 - c4 c6)^2 + I633 s4^2 s5^2,"), beside h21 and the start of h31.
    h[2, 2] = (
        m2 * lc2**2
        + m3 * (a2**2 + lc3**2 + 2 * a2 * lc3 * s3)
        + m4 * (a2**2 + lc4**2 + 2 * a2 * lc4 * s3)
        + m5 * (a2**2 + (s5 * c4 * lc5) ** 2 + (d4 + c5 * lc5) ** 2
                + 2 * a2 * s3 * (d4 + c5 * lc5) + 2 * lc5 * a2 * c3 * c4 * s5)
        + m6 * (a2**2 + (s5 * c4 * lc6) ** 2 + (d4 + c5 * lc6) ** 2
                + 2 * a2 * s3 * (d4 + c5 * lc6) + 2 * lc6 * a2 * c3 * c4 * s5)
        + I233 + I322 + I411 * s4**2 + I433 * c4**2 + I511 * s4**2 * c5**2
        + I522 * c4**2 + I533 * s4**2 * s5**2 + I611 * Q6a**2
        + I622 * Q6b**2 + I633 * s4**2 * s5**2
    )  # fmt: skip

    # h32: RIGHT column, lines 23-30 ("h32 = m3 lc3 (lc3 + a2 s3) + ..." to
    # "+ I511 s4^2 c5^2 + I522 c4^2 + I533 s4^2 s5^2 + I611 (s4 c5 c6 + c4 s6)^2"), beside
    # h31 and h41, CONTINUED by the first line of the aligned block after Table IV
    # ("+ I622 (s4c5s6 - c4c6)^2 + I633 s4^2 s5^2,").
    h[3, 2] = (
        m3 * lc3 * (lc3 + a2 * s3)
        + m4 * lc4 * (lc4 + a2 * s3)
        + m5 * ((d4 + lc5 * c5) ** 2 + a2 * s3 * (d4 + lc5 * c5) + (lc5 * c4 * s5) ** 2
                + lc5 * a2 * c3 * c4 * s5)
        + m6 * ((d4 + lc6 * c5) ** 2 + a2 * s3 * (d4 + lc6 * c5) + (lc6 * c4 * s5) ** 2
                + lc6 * a2 * c3 * c4 * s5)
        + I322 + I411 * s4**2 + I433 * c4**2
        + I511 * s4**2 * c5**2 + I522 * c4**2 + I533 * s4**2 * s5**2 + I611 * Q6a**2
        + I622 * Q6b**2 + I633 * s4**2 * s5**2
    )  # fmt: skip

    # h42: block after Table IV, lines 2-5 (single column, no interleaving).
    h[4, 2] = (
        -m5 * lc5 * s4 * s5 * (d4 + lc5 * c5 + a2 * s3)
        - m6 * lc6 * s4 * s5 * (d4 + lc6 * c5 + a2 * s3)
        + s4 * c5 * s5 * (I533 - I511)
        - I611 * s5 * c6 * Q6a
        - I622 * s5 * s6 * Q6b
        + I633 * s4 * s5 * c5
    )

    # h52: block after Table IV, lines 6-9 (single column).
    h[5, 2] = (
        m5 * lc5 * c4 * (lc5 + d4 * c5)
        + m5 * lc5 * a2 * (s3 * c4 * c5 + c3 * s5)
        + m6 * lc6 * c4 * (lc6 + d4 * c5)
        + m6 * lc6 * a2 * (s3 * c4 * c5 + c3 * s5)
        + I522 * c4
        + I611 * s6 * Q6a
        - I622 * c6 * Q6b
    )

    # h62: own display equation (single column).
    h[6, 2] = s5 * s4 * I633

    # h33: own aligned block (single column).
    h[3, 3] = (
        m3 * lc3**2 + m4 * lc4**2 + m5 * (d4 + lc5 * c5) ** 2 + m5 * (lc5 * c4 * s5) ** 2
        + m6 * (d4 + lc6 * c5) ** 2 + m6 * (lc6 * c4 * s5) ** 2 + I322 + I411 * s4**2
        + I433 * c4**2 + I511 * s4**2 * c5**2 + I522 * c4**2 + I533 * s4**2 * s5**2
        + I611 * Q6a**2 + I622 * Q6b**2 + I633 * s4**2 * s5**2
    )  # fmt: skip

    # h43: own aligned block (single column).
    h[4, 3] = (
        -m5 * lc5 * s4 * s5 * (d4 + lc5 * c5)
        - m6 * lc6 * s4 * s5 * (d4 + lc6 * c5)
        + s4 * c5 * s5 * (I533 - I511)
        - I611 * s5 * c6 * Q6a
        - I622 * s5 * s6 * Q6b
        + I633 * s4 * s5 * c5
    )

    # h53: own aligned block (single column).
    h[5, 3] = (
        m5 * lc5 * c4 * (lc5 + d4 * c5)
        + m6 * lc6 * c4 * (lc6 + d4 * c5)
        + I522 * c4
        + I611 * s6 * Q6a
        - I622 * c6 * Q6b
    )

    # h63: own display equation.
    h[6, 3] = s4 * s5 * I633

    # h44: own aligned block.
    h[4, 4] = (
        m5 * (lc5 * s5) ** 2 + m6 * (lc6 * s5) ** 2 + I422 + I511 * s5**2 + I533 * c5**2
        + I611 * s5**2 * c6**2 + I622 * s5**2 * s6**2 + I633 * c5**2
    )  # fmt: skip

    # h54, h64, h55, h65, h66: own display equations.
    h[5, 4] = s5 * c6 * s6 * (I622 - I611)
    h[6, 4] = I633 * c5
    h[5, 5] = m5 * lc5**2 + m6 * lc6**2 + I522 + I611 * s6**2 + I622 * c6**2
    h[6, 5] = 0.0
    h[6, 6] = I633
    return h


def _assemble(h: dict[tuple[int, int], float]) -> Array:
    """Symmetric 6x6 matrix from a lower triangle {(i, j): h_ij} (1-based)."""
    H = np.zeros((6, 6))
    for (i, j), v in h.items():
        H[i - 1, j - 1] = v
        H[j - 1, i - 1] = v
    return H


def mass_matrix_printed(q: Array) -> Array:
    """H(q) from the printed h11..h66 (lower triangle mirrored to the upper)."""
    return _assemble(_h_lower_printed(q))


# --------------------------------------------------------------------------------------
# Gravity vector
# --------------------------------------------------------------------------------------
def gravity_printed(q: Array) -> Array:
    """g(q) from the printed g1..g6 (g = 9.81)."""
    s1, s2, s3, s4, s5, s6, c1, c2, c3, c4, c5, c6, s23, c23 = _trig(q)
    g1 = 0.0
    g2 = (
        m2 * g * lc2 * c2
        + m3 * g * (a2 * c2 + lc3 * s23)
        + m4 * g * (a2 * c2 + lc4 * s23)
        + m5 * g * (a2 * c2 + d4 * s23 + (c23 * c4 * s5 + s23 * c5) * lc5)
        + m6 * g * (a2 * c2 + d4 * s23 + (c23 * c4 * s5 + s23 * c5) * lc6)
    )
    g3 = (
        m3 * g * lc3 * s23
        + m4 * g * lc4 * s23
        + m5 * g * (d4 * s23 + (c23 * c4 * s5 + s23 * c5) * lc5)
        + m6 * g * (d4 * s23 + (c23 * c4 * s5 + s23 * c5) * lc6)
    )
    g4 = -m5 * g * s23 * s4 * s5 * lc5 - m6 * g * s23 * s4 * s5 * lc6
    g5 = m5 * g * (s23 * c4 * c5 + c23 * s5) * lc5 + m6 * g * (s23 * c4 * c5 + c23 * s5) * lc6
    g6 = 0.0
    return np.array([g1, g2, g3, g4, g5, g6])


# --------------------------------------------------------------------------------------
# Independent reference: numerical Euler-Lagrange from the DH link frames
# --------------------------------------------------------------------------------------
def current_masses() -> Array:
    """m1..m6 as currently bound in this module (tests may rebind them to random values)."""
    return np.array([m1, m2, m3, m4, m5, m6])


def current_inertias() -> Array:
    """Rows (I_i11, I_i22, I_i33), i = 1..6, as currently bound in this module."""
    return np.array(
        [
            [I111, I122, I133],
            [I211, I222, I233],
            [I311, I322, I333],
            [I411, I422, I433],
            [I511, I522, I533],
            [I611, I622, I633],
        ]
    )


def com_local() -> Array:
    """Centre of mass of link i (rows i = 1..6) in DH frame i, derived from the printed g(q)."""
    return np.array(
        [
            [0.0, lc1 - d1, 0.0],
            [lc2 - a2, 0.0, 0.0],
            [0.0, 0.0, lc3],
            [0.0, d4 - lc4, 0.0],
            [0.0, 0.0, lc5],
            [0.0, 0.0, lc6 - d6],
        ]
    )


def link_jacobians(q: Array, coms: Array | None = None) -> list[tuple[Array, Array, Array]]:
    """For each link i: (Jv_i, Jw_i, R_i), COM linear / angular Jacobians in frame 0."""
    coms = com_local() if coms is None else coms
    T = frames(q)
    out = []
    for i in range(1, 7):
        Ti = T[i]
        p = Ti[:3, :3] @ coms[i - 1] + Ti[:3, 3]
        Jv = np.zeros((3, 6))
        Jw = np.zeros((3, 6))
        for k in range(i):
            z = T[k][:3, 2]
            o = T[k][:3, 3]
            Jv[:, k] = np.cross(z, p - o)
            Jw[:, k] = z
        out.append((Jv, Jw, Ti[:3, :3]))
    return out


def mass_matrix_from_links(
    q: Array,
    masses: Array | None = None,
    inertias: Array | None = None,
    coms: Array | None = None,
) -> Array:
    """H = sum_i m_i Jv_i^T Jv_i + Jw_i^T R_i I_i R_i^T Jw_i (Euler-Lagrange, no rotor terms)."""
    masses = current_masses() if masses is None else masses
    inertias = current_inertias() if inertias is None else inertias
    H = np.zeros((6, 6))
    for i, (Jv, Jw, R) in enumerate(link_jacobians(q, coms=coms)):
        Ic = R @ np.diag(inertias[i]) @ R.T
        H += masses[i] * Jv.T @ Jv + Jw.T @ Ic @ Jw
    return H


def gravity_from_links(q: Array, masses: Array | None = None, coms: Array | None = None) -> Array:
    """g(q) = -sum_i m_i Jv_i^T g_vec, g_vec = (0, 0, -g) along -z0."""
    masses = current_masses() if masses is None else masses
    g_vec = np.array([0.0, 0.0, -g])
    out = np.zeros(6)
    for i, (Jv, _, _) in enumerate(link_jacobians(q, coms=coms)):
        out -= masses[i] * Jv.T @ g_vec
    return out


# --------------------------------------------------------------------------------------
# C(q, dq) dq from the Christoffel symbols of the printed H(q) (not printed in the paper)
# --------------------------------------------------------------------------------------
def coriolis_dq_printed(q: Array, dq: Array, eps: float = 1e-5) -> Array:
    """C(q, dq) dq from the printed H(q): sum_ij (dH_kj/dq_i - 1/2 dH_ij/dq_k) dq_i dq_j.

    The paper omits C ("computed by using the Christoffel symbols after H(q)"); here dH/dq_i
    comes from central differences of ``mass_matrix_printed`` (truncation error ~eps^2).
    """
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    dH = np.zeros((6, 6, 6))  # dH[i] = dH/dq_i
    for i in range(6):
        e = np.zeros(6)
        e[i] = eps
        dH[i] = (mass_matrix_printed(q + e) - mass_matrix_printed(q - e)) / (2 * eps)
    Hdot = np.einsum("i,ikj->kj", dq, dH)
    return Hdot @ dq - 0.5 * np.einsum("i,kij,j->k", dq, dH, dq)
