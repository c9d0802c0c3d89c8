"""The sliding-mode views' data: the last samples of s, s_d, s1, sigma, x_bar and its rate.

Chattering happens from one sample to the next (sign(s1) of eq. 31 may switch at every
sample), so these views are never decimated: they show every sample of the last
SLIDING_SAMPLES (at most WINDOW seconds). At T = 0.1 ms that is the last 0.1 s; at T = 10 ms
the last 10 s. Units as sim.engine.trace records them (m/s and rad/s; sigma in s; x_bar in m
and rad), not scaled: the panel scales for display.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]

#: [s] The time the lab's plots span, the last WINDOW seconds (app.lab.snapshot), live and in a
#: replay; the sliding-mode views show at most that.
WINDOW = 10.0
#: Samples shown by the sliding-mode views (every one of them).
SLIDING_SAMPLES = 1000
#: The recorded groups the views show (sim.engine.trace.VECTOR_COLUMNS keys), 6 columns each;
#: and x_bar = xhat - x_a (eq. 14) = dx - z, with its rate xhat_dot - xa_dot = dxdot - zdot
#: (the trace records each once).
SLIDING_KEYS = ("s", "s_d", "s1", "sigma")


@dataclass(frozen=True)
class SlidingWindow:
    """Every sample of the last SLIDING_SAMPLES: t [s], each of SLIDING_KEYS, x_bar and
    x_bar_dot (n, 6)."""

    t: Vector
    series: dict[str, Vector]
    lambda_x: Vector  # (6,) Lambda_x in force now [1/s]: the sliding line x_bar_dot = -Lx x_bar


def _ro(a: Any) -> Vector:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


def sliding_window(
    data: dict[str, Vector], k_end: int, T: float, lambda_x: Any, window: float = WINDOW
) -> SlidingWindow | None:
    """The views' samples of a recorder's arrays up to sample k_end (None before 2 samples)."""
    n = min(SLIDING_SAMPLES, max(2, int(round(window / T))))
    k0 = max(0, k_end - n)
    if k_end - k0 < 2:
        return None
    part = slice(k0, k_end)
    series = {key: _ro(data[key][part]) for key in SLIDING_KEYS}
    series["x_bar"] = _ro(data["dx"][part] - data["z"][part])  # xhat - x_a, eq. (14)
    series["x_bar_dot"] = _ro(data["dxdot"][part] - data["zdot"][part])  # xhat dot - xa dot
    return SlidingWindow(t=_ro(data["t"][part]), series=series, lambda_x=_ro(lambda_x))
