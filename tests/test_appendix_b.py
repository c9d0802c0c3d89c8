"""Appendix B, printed formulas vs an independent Euler-Lagrange reference (no pinocchio).

`appendix_b` transcribes the paper's A1..A6, j_ij, h_ij and g_i symbol for symbol; here they are
checked against the Jacobian built from the printed DH frames, finite differences of the printed
0T6, and H / g computed from the link masses, centres of mass and inertias (Table IV).  The two
misprinted Jacobian elements (j11, j34) are asserted to be wrong, and their corrections right.
See docs/appendix_b_misprints.md.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import appendix_b as ab
import numpy as np
import pytest

N_CONFIGS = 50
CONFIGS = np.random.default_rng(0).uniform(-np.pi, np.pi, (N_CONFIGS, 6))

TOL_KIN = 1e-12  # analytic kinematics vs analytic kinematics
TOL_DYN = 1e-12  # analytic H / g vs the numerical Euler-Lagrange sum (errors are ~1e-14)
TOL_FD = 1e-8  # anything compared with central finite differences
MISPRINT_MARGIN = 0.1  # a misprinted element is off by at least this much somewhere

MISPRINTED_J = set(ab.JACOBIAN_MISPRINTS)  # {(1, 1), (3, 4)}, 1-based
ALL_J = [(i, j) for i in range(1, 7) for j in range(1, 7)]
LOWER_H = [(i, j) for i in range(1, 7) for j in range(1, i + 1)]

# Every parameter the printed formulas use (Tables I and IV).
PARAMS = (
    ["d1", "a2", "d4", "d6"]
    + [f"lc{i}" for i in range(1, 7)]
    + [f"m{i}" for i in range(1, 7)]
    + [f"I{i}{k}{k}" for i in range(1, 7) for k in range(1, 4)]
)


Fn = Callable[[np.ndarray], Any]


def _max_abs(f: Fn, g: Fn, idx: tuple[int, ...] | None = None) -> float:
    """max over CONFIGS of |f(q) - g(q)|, optionally of the element ``idx`` (0-based) only."""
    err = 0.0
    for q in CONFIGS:
        a, b = np.asarray(f(q)), np.asarray(g(q))
        if idx is not None:
            a, b = a[idx], b[idx]
        err = max(err, float(np.max(np.abs(a - b))))
    return err


# --- tables -----------------------------------------------------------------------------------
def test_tables_transcribed() -> None:
    """Tables I, III, IV: a few spot values and the derived motor matrices."""
    assert (ab.d1, ab.a2, ab.d4, ab.d6) == (0.330, 0.305, 0.330, 0.148)
    assert ab.MASSES.sum() == pytest.approx(18.3 + 15 + 13.5 + 10.8 + 5.8 + 1)
    assert ab.INERTIAS.shape == (6, 3) and ab.INERTIAS[4, 1] == 0.20  # I522
    assert np.allclose(np.diag(ab.reflected_rotor_inertia()), ab.R_GEAR**2 * ab.J_M, rtol=1e-14)
    dn, dj, df, dk = ab.motor_matrices()
    assert dn[3, 3] == pytest.approx(1 / 101**2)
    assert df[0, 0] == pytest.approx(9.70996e-5 + 0.14234 * 0.14229 / 0.84)
    assert dk[5, 5] == pytest.approx(0.0392 / (6.9 * 101))


# --- kinematics -------------------------------------------------------------------------------
@pytest.mark.parametrize("q", CONFIGS[:10])
def test_fk_is_a_rigid_transform(q: np.ndarray) -> None:
    """0T6 = A1..A6 is a proper rigid transform and its last frame is the product of the A_i."""
    T = ab.fk_printed(q)
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=TOL_KIN)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=TOL_KIN)
    assert np.array_equal(T[3], [0, 0, 0, 1])
    assert np.allclose(ab.frames(q)[6], T, atol=0)


def test_frame_jacobian_matches_finite_differences() -> None:
    """z_{i-1} x (p - o_{i-1}); z_{i-1} == finite differences of fk_printed (p and R^T dR)."""
    assert _max_abs(ab.jacobian_from_frames, ab.jacobian_numeric) < TOL_FD


@pytest.mark.parametrize("ij", ALL_J, ids=[f"j{i}{j}" for i, j in ALL_J])
def test_printed_jacobian_element(ij: tuple[int, int]) -> None:
    """Each printed j_ij vs the geometric Jacobian of the printed DH frames (1e-12)."""
    i, j = ij
    err = _max_abs(ab.jacobian_printed, ab.jacobian_from_frames, (i - 1, j - 1))
    if ij in MISPRINTED_J:
        assert err > MISPRINT_MARGIN, f"j{i}{j} is documented as misprinted but matches"
        corr = _max_abs(ab.jacobian_corrected, ab.jacobian_from_frames, (i - 1, j - 1))
        assert corr < TOL_KIN, f"corrected j{i}{j} off by {corr:.3g}"
    else:
        assert err < TOL_KIN, f"printed j{i}{j} off by {err:.3g}"


def test_corrected_jacobian_matches_finite_differences() -> None:
    """The corrected J(q) is the derivative of the printed 0T6."""
    assert _max_abs(ab.jacobian_corrected, ab.jacobian_numeric) < TOL_FD


def test_j11_misprint_physical_argument() -> None:
    """Joint 1 turns about z0, so j11 = -p_y and j21 = +p_x; the printed j11 is not -p_y."""

    def minus_py(q: np.ndarray) -> float:
        return -ab.fk_printed(q)[1, 3]

    def px(q: np.ndarray) -> float:
        return ab.fk_printed(q)[0, 3]

    def flipped_term_twice(q: np.ndarray) -> float:  # 2 d6 s1 s23 c5
        return 2 * ab.d6 * np.sin(q[0]) * np.sin(q[1] + q[2]) * np.cos(q[4])

    def j11_printed(q: np.ndarray) -> float:
        return ab.jacobian_printed(q)[0, 0]

    assert _max_abs(ab.j11_corrected, minus_py) < TOL_KIN
    assert _max_abs(ab.jacobian_printed, ab.jacobian_from_frames, (1, 0)) < TOL_KIN
    assert _max_abs(lambda q: ab.jacobian_printed(q)[1, 0], px) < TOL_KIN
    # the printed j11 misses -p_y by exactly 2 d6 s1 s23 c5 (the flipped term)
    assert _max_abs(lambda q: j11_printed(q) - minus_py(q), flipped_term_twice) < TOL_KIN
    assert _max_abs(j11_printed, minus_py) > MISPRINT_MARGIN


def test_j34_misprint_physical_argument() -> None:
    """Column 4 is d6 z3 x z5, of norm d6 |s5|; the printed j34 lacks the factor s5."""
    for q in CONFIGS:
        col = ab.jacobian_corrected(q)[:3, 3]
        assert np.linalg.norm(col) == pytest.approx(ab.d6 * abs(np.sin(q[4])), abs=TOL_KIN)
    q = CONFIGS[0].copy()
    q[4] = 0.0  # wrist singular: the whole linear column 4 must vanish
    assert np.allclose(ab.jacobian_corrected(q)[:3, 3], 0.0, atol=TOL_KIN)
    assert abs(ab.jacobian_printed(q)[2, 3]) > 1e-3  # ... but the printed j34 does not


# --- dynamics ---------------------------------------------------------------------------------
def test_com_positions_give_printed_gravity() -> None:
    """g(q) printed == -sum m_i Jv_i^T g_vec with the stated COM positions (1e-12)."""
    assert _max_abs(ab.gravity_printed, ab.gravity_from_links) < TOL_DYN


@pytest.mark.parametrize("ij", LOWER_H, ids=[f"h{i}{j}" for i, j in LOWER_H])
def test_printed_mass_matrix_element(ij: tuple[int, int]) -> None:
    """Each printed h_ij vs sum_i m_i Jv^T Jv + Jw^T R I R^T Jw (1e-12)."""
    i, j = ij
    err = _max_abs(ab.mass_matrix_printed, ab.mass_matrix_from_links, (i - 1, j - 1))
    assert err < TOL_DYN, f"printed h{i}{j} off by {err:.3g}"


def test_printed_formulas_are_identities_in_the_parameters(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """H, g, J hold for arbitrary parameter values, not only Table IV's.

    Table IV has repeated values (I122 = I311, I233 = I322, I111 = I222), which would hide a
    swapped inertia index; random distinct values expose any such swap.
    """
    rng = np.random.default_rng(1)
    for _ in range(3):
        for name in PARAMS:
            monkeypatch.setattr(ab, name, float(rng.uniform(0.1, 2.0)))
        assert _max_abs(ab.mass_matrix_printed, ab.mass_matrix_from_links) < 1e-11
        assert _max_abs(ab.gravity_printed, ab.gravity_from_links) < 1e-11
        assert _max_abs(ab.jacobian_corrected, ab.jacobian_from_frames) < 1e-11
        for i, j in MISPRINTED_J:
            err = _max_abs(ab.jacobian_printed, ab.jacobian_from_frames, (i - 1, j - 1))
            assert err > MISPRINT_MARGIN


def test_printed_mass_matrix_has_no_rotor_inertia() -> None:
    """H(q) of the paper is the rigid-body inertia; D_n^-1 D_j = diag(r_i^2 J_mi) is separate."""
    rotor = ab.reflected_rotor_inertia()
    assert np.all(np.diag(rotor) > 0.04)

    def with_rotor(q: np.ndarray) -> np.ndarray:
        return ab.mass_matrix_from_links(q) + rotor

    assert _max_abs(ab.mass_matrix_printed, ab.mass_matrix_from_links) < TOL_DYN
    for k in range(6):
        err = _max_abs(ab.mass_matrix_printed, with_rotor, (k, k))
        assert err == pytest.approx(rotor[k, k], rel=1e-9)


def test_printed_mass_matrix_symmetric_positive_definite() -> None:
    """H(q) = H(q)^T > 0 at every configuration."""
    for q in CONFIGS:
        H = ab.mass_matrix_printed(q)
        assert np.array_equal(H, H.T)
        assert np.linalg.eigvalsh(H).min() > 0.0


def test_christoffel_helper_matches_energy_balance() -> None:
    """dq^T (C dq) = 1/2 dq^T Hdot dq (skew-symmetry of Hdot - 2C), for the Christoffel helper."""
    rng = np.random.default_rng(2)
    for q in CONFIGS[:10]:
        dq = rng.uniform(-2, 2, 6)
        eps = 1e-6
        Hdot = (ab.mass_matrix_printed(q + eps * dq) - ab.mass_matrix_printed(q - eps * dq)) / (
            2 * eps
        )
        assert dq @ ab.coriolis_dq_printed(q, dq) == pytest.approx(0.5 * dq @ Hdot @ dq, abs=1e-7)


# --- the tolerances catch one-symbol errors ---------------------------------------------------
def test_tolerance_catches_one_percent_lc5() -> None:
    """lc5 * 1.01 in the reference alone moves H and g far beyond TOL_DYN."""
    coms = ab.com_local()
    coms[4, 2] *= 1.01  # link 5 COM (0, 0, lc5)
    dH = _max_abs(ab.mass_matrix_printed, lambda q: ab.mass_matrix_from_links(q, coms=coms))
    dg = _max_abs(ab.gravity_printed, lambda q: ab.gravity_from_links(q, coms=coms))
    assert dH > 1e4 * TOL_DYN and dg > 1e4 * TOL_DYN


def test_tolerance_catches_one_flipped_sign_or_missing_square() -> None:
    """Copies of h54 and h44 with one character changed fail against the reference."""

    def h54_flipped(q: np.ndarray) -> float:  # s5 c6 s6 (I611 - I622): operands swapped
        return float(np.sin(q[4]) * np.cos(q[5]) * np.sin(q[5]) * (ab.I611 - ab.I622))

    def h44_no_square(q: np.ndarray) -> float:  # "I511 s5^2" typed as "I511 s5"
        s5, c5, s6, c6 = np.sin(q[4]), np.cos(q[4]), np.sin(q[5]), np.cos(q[5])
        return float(
            ab.m5 * (ab.lc5 * s5) ** 2 + ab.m6 * (ab.lc6 * s5) ** 2 + ab.I422 + ab.I511 * s5
            + ab.I533 * c5**2 + ab.I611 * s5**2 * c6**2 + ab.I622 * s5**2 * s6**2
            + ab.I633 * c5**2
        )  # fmt: skip

    def ref(k: int, j: int) -> Fn:
        return lambda q: ab.mass_matrix_from_links(q)[k, j]

    assert _max_abs(ab.mass_matrix_printed, ab.mass_matrix_from_links, (4, 3)) < TOL_DYN
    assert _max_abs(h54_flipped, ref(4, 3)) > 1e6 * TOL_DYN
    assert _max_abs(ab.mass_matrix_printed, ab.mass_matrix_from_links, (3, 3)) < TOL_DYN
    assert _max_abs(h44_no_square, ref(3, 3)) > 1e6 * TOL_DYN


def test_every_lower_element_was_transcribed() -> None:
    """The printed lower triangle has all 21 entries (h11 .. h66)."""
    h = ab._h_lower_printed(CONFIGS[0])
    assert sorted(h) == sorted(LOWER_H) and len(h) == 21
