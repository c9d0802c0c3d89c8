"""Unit quaternions of rotation matrices (Remark 3.2: the orientation error dR_n = 0R_d^T 0R_n).

`quaternion` is the kernel (numba) the controllers use; `quaternion_from_rotation` calls it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim.model.kernel import ALLOCATING, KERNEL

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]


@njit(**KERNEL)
def quaternion(m, out):
    """out = [x, y, z, w], the unit quaternion of the rotation m, with w >= 0 (Shepperd's method:
    from the largest of the trace and the diagonal, then normalised; then the sign that puts it
    in the hemisphere eta >= 0, the lab's rule: q and -q are the same rotation)."""
    shepperd(m, out)
    if out[3] < 0.0:
        for c in range(4):
            out[c] = -out[c]


@njit(**KERNEL)
def shepperd(m, out):
    """out = [x, y, z, w], a unit quaternion of the rotation m with the sign Shepperd's method
    happens to give (w > 0 where the trace is the largest, else the largest diagonal's entry
    > 0): either of the two covering m, the one a conversion without a hemisphere rule
    returns (quaternion_hemisphere = "free"). Eigen's and pinocchio's conversions choose alike.
    """
    t = m[0, 0] + m[1, 1] + m[2, 2]
    if t > 0.0:
        t = math.sqrt(t + 1.0)
        out[3] = 0.5 * t
        t = 0.5 / t
        out[0] = (m[2, 1] - m[1, 2]) * t
        out[1] = (m[0, 2] - m[2, 0]) * t
        out[2] = (m[1, 0] - m[0, 1]) * t
    else:
        i = 0
        if m[1, 1] > m[0, 0]:
            i = 1
        if m[2, 2] > m[i, i]:
            i = 2
        j = (i + 1) % 3
        k = (j + 1) % 3
        t = math.sqrt(m[i, i] - m[j, j] - m[k, k] + 1.0)
        out[i] = 0.5 * t
        t = 0.5 / t
        out[3] = (m[k, j] - m[j, k]) * t
        out[j] = (m[j, i] + m[i, j]) * t
        out[k] = (m[k, i] + m[i, k]) * t
    nrm = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
    for c in range(4):
        out[c] = out[c] / nrm


@njit(**ALLOCATING)
def _quaternion(m):
    out = np.empty(4)
    quaternion(m, out)
    return out


def quaternion_from_rotation(R: Matrix) -> tuple[float, Vector]:
    """Unit quaternion (eta, eps) of a rotation matrix, eta >= 0."""
    x = _quaternion(np.ascontiguousarray(R, dtype=float))
    return float(x[3]), np.array(x[:3])


def quaternion_angle(eta: float, eps: Vector) -> float:
    """The rotation angle [rad] of the unit quaternion (eta, eps): 2 atan2(|eps|, eta).

    Resolves small angles that acos((trace R - 1) / 2) cannot (below about 1e-8 rad).
    """
    return 2.0 * math.atan2(math.sqrt(float(np.dot(eps, eps))), eta)


def rotation_angle(R: Matrix) -> float:
    """The angle [rad] of a rotation matrix, in [0, pi]."""
    c = (float(np.trace(R)) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, c)))
