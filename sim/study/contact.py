"""The contact friction force of a trace split at the surface: its normal and tangential parts.

The trace records f_f (3 components, frame 0) and the tool position p. At the contact the unit
normal is n = ∇φ(p) / |∇φ(p)| (eq. 6's J_φx without its zero rows, footnote 3); then

    f_n = f_f · n             the normal part (0 for a model that acts in the tangent plane)
    f_t = |f_f − f_n n|       the tangential part, what resists the sliding (eqs. 50-51)

A run whose surface changes is split at the changes: each sample uses the surface in force.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim.model.kernel import ALLOCATING
from sim.model.surfaces import Surface, surface_gradient

Vector = NDArray[np.float64]


@njit(**ALLOCATING)
def _gradients(sp, p):
    g = np.empty_like(p)
    for i in range(p.shape[0]):
        surface_gradient(sp, p[i], g[i])  # the kernel's own ∇φ (eq. 6)
    return g


def normals(p: Vector, surface: Surface) -> Vector:
    """Unit normals ∇φ/|∇φ| at the rows of p (n, 3)."""
    p = np.ascontiguousarray(np.asarray(p, dtype=float).reshape(-1, 3))
    g = _gradients(surface.params(), p)
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)


def friction_parts(
    f_f: Vector,
    p: Vector,
    surfaces: Sequence[tuple[float, Surface]],
    t: Vector,
) -> tuple[Vector, Vector]:
    """(f_n, f_t) [N] of each sample: `surfaces` is ((from t, surface), ...) in time order."""
    f_f = np.asarray(f_f, dtype=float).reshape(-1, 3)
    t = np.asarray(t, dtype=float)
    n = np.zeros_like(f_f)
    starts = [t0 for t0, _ in surfaces]
    for i, (t0, surface) in enumerate(surfaces):
        t1 = starts[i + 1] if i + 1 < len(starts) else np.inf
        sel = (t >= t0 - 1e-12) & (t < t1 - 1e-12) if i else t < t1 - 1e-12
        if sel.any():
            n[sel] = normals(np.asarray(p)[sel], surface)
    f_n = np.einsum("ij,ij->i", f_f, n)
    f_t = np.linalg.norm(f_f - f_n[:, None] * n, axis=1)
    return f_n, f_t
