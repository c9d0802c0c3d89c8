"""The claims of Section 5 (the simulation on the sphere at T = 0.1 ms), one function each.

The paper draws Figs. 19 and 20 "with the same scale as for the experimental results" and calls
the errors zero on that scale: the lab reads "zero at the experiments' scale" as a quarter of
Section 4's 2 mm for positions (0.5 mm) and a tenth of its 0.1 rad for orientations (0.01 rad),
after the first second (the start-up transient from λ = 200 N). "Very good" velocity errors are
read as 90 % of the samples within 5 % of the largest desired speed.

In the quick reproduction sec5 runs 1 s only; the measurements then start at 0.5 s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from sim.experiments import get_preset
from sim.study.measure import (
    MM,
    Vector,
    amax,
    angle_text,
    desired_speed_max,
    duration_of,
    force_error,
    force_text,
    healthy,
    length_text,
    number_text,
    p90,
    position_error,
    speed_text,
    time_text,
    z_derivative,
)
from sim.study.reproduce.claim import Claim, ColumnRuns, Measured, claim

if TYPE_CHECKING:  # pragma: no cover
    from sim.engine.runner import Trace

ZERO_POSITION = 0.5 * MM  # [m] "zero at the experiments' scale": a quarter of Section 4's 2 mm
ZERO_ANGLE = 0.01  # [rad] a tenth of Section 4's "about 0.1 rad"
SETTLE, QUICK_SETTLE = 1.0, 0.5  # [s] the measurements of S5-1, 2, 5, 6 start here
SEC5_PATH = get_preset("sec5").duration  # [s] the whole Fig. 18 path (8 s)
SPEED_SHARE = 0.05  # "very good" velocity errors: within 5 % of the largest desired speed


def _after(runs: ColumnRuns) -> tuple[np.ndarray, str]:
    """The samples after the settling time, and a note for quick runs."""
    s5 = runs["sec5"]
    settle = QUICK_SETTLE if runs.quick else SETTLE
    note = f" (quick run: {duration_of(s5):g} s, after {settle:g} s)" if runs.quick else ""
    return healthy(s5, settle), note


def _zero_at_experiment_scale(runs: ColumnRuns, key: str, p_name: str, o_name: str) -> Measured:
    """After the settling time, max of the position part of `key` (dx or z) <= ZERO_POSITION
    and of its orientation part <= ZERO_ANGLE (S5-1, S5-2)."""
    s5 = runs["sec5"]
    after, note = _after(runs)
    a, o = amax(position_error(s5, key)[after]), amax(s5.data[key][after, 3:])
    return Measured(
        a <= ZERO_POSITION and o <= ZERO_ANGLE,
        f"max {p_name} {length_text(a)}, max {o_name} {angle_text(o)}{note}",
        {"position": a, "orientation": o},
        "zero at the experiments' scale",
        "visible at the experiments' scale",
    )


def _speed_within_share(
    runs: ColumnRuns,
    key: str,
    speed: Callable[[Trace], Vector],
    text: Callable[[float, float], str],
    why_not: str = "not within 5 % of the speed",
) -> Measured:
    """After the settling time, p90 of |speed| <= SPEED_SHARE of the largest desired speed
    (S5-5, S5-6, S5-6b); text(p90, largest speed) says what was measured."""
    s5 = runs["sec5"]
    after, note = _after(runs)
    vmax = desired_speed_max(s5)
    a = p90(speed(s5)[after])
    ok = a <= SPEED_SHARE * vmax
    return Measured(ok, text(a, vmax) + note, {key: a, "vmax": vmax}, "very good", why_not)


@claim(
    "S5-1",
    "5",
    "Fig. 19",
    paper="We kept the same scale as for the experimental results, this makes more evident that "
    "tracking has been accomplished.",
    reading="after 1 s: max |dp| <= 0.5 mm (a quarter of Section 4's 2 mm) and max |dx4..6| "
    "<= 0.01 rad (a tenth of Section 4's 0.1 rad)",
    runs=("sec5",),
)
def tracking_zero_at_experiment_scale(runs: ColumnRuns) -> Measured:
    return _zero_at_experiment_scale(runs, "dx", "|dp|", "|dx4..6|")


@claim(
    "S5-2",
    "5",
    "Fig. 20",
    paper="Figures 19 and 20 show tracking and observer errors, respectively. We kept the same "
    "scale as for the experimental results",
    reading="after 1 s: max |z_p| <= 0.5 mm and max |z4..6| <= 0.01 rad",
    runs=("sec5",),
)
def observer_zero_at_experiment_scale(runs: ColumnRuns) -> Measured:
    return _zero_at_experiment_scale(runs, "z", "|z_p|", "|z4..6|")


def time_below(t: np.ndarray, err: np.ndarray, bound: float) -> float:
    """The first time [s] from which |err| stays below `bound` to the end (inf if never)."""
    big = np.nonzero(np.abs(err) >= bound)[0]
    if not big.size:
        return 0.0
    return float(t[big[-1] + 1]) if big[-1] + 1 < len(t) else math.inf


@claim(
    "S5-3",
    "5",
    "Fig. 21 (a)",
    paper="The desired values go from 200 N to nearly 10 N. It can be appreciated in Fig. 21(a) "
    "how fast the error tends to zero",
    reading="|d lambda| stays below 1 N from t <= 1 s on",
    runs=("sec5",),
)
def force_error_fast_to_zero(runs: ColumnRuns) -> Measured:
    s5 = runs["sec5"]
    fe = force_error(s5)
    t_in = time_below(s5.data["t"], fe, 1.0)
    return Measured(
        t_in <= 1.0,
        f"below 1 N from t = {time_text(t_in)} on (largest |d lambda| {force_text(amax(fe))} "
        "at the start)",
        {"t_below_1N": t_in, "max_initial": amax(fe)},
        "fast",
        "slow",
    )


@claim(
    "S5-4",
    "5",
    "Fig. 21 (b)",
    paper="although in the end there is a small residual term of about 0.1 N (Fig. 21(b)).",
    reading="|mean d lambda| over the last 0.5 s <= 0.15 N",
    runs=("sec5",),
)
def residual_force_about_0_1_N(runs: ColumnRuns) -> Measured:
    s5 = runs["sec5"]
    fe = force_error(s5)
    last = healthy(s5, duration_of(s5) - 0.5)
    v = float(np.mean(fe[last])) if np.any(last) else math.nan
    note = _after(runs)[1]
    small = math.isfinite(v) and abs(v) < 0.05
    return Measured(
        math.isfinite(v) and abs(v) <= 0.15,
        f"{force_text(v)} (last sample {force_text(float(fe[-1]))}){note}",
        {"residual": v, "final": float(fe[-1])},
        "small residual (the lab's is smaller than the paper's 0.1 N)" if small else "about 0.1 N",
        "larger than about 0.1 N",
    )


_VELOCITY_SENTENCE = (
    "Since for simulation joint and Cartesian velocities are available, in Figs. 22 and 23 the "
    "corresponding tracking and observation errors are shown. As could have been expected, "
    "these are also very good and in accordance with the theoretical development of Section 3."
)


@claim(
    "S5-5",
    "5",
    "Fig. 22",
    paper=_VELOCITY_SENTENCE,
    reading="after 1 s: 90th percentile of |d p_dot| <= 5 % of the largest desired speed",
    runs=("sec5",),
)
def velocity_tracking_very_good(runs: ColumnRuns) -> Measured:
    return _speed_within_share(
        runs,
        "dxdot",
        lambda s5: position_error(s5, "dxdot"),
        lambda a, vmax: f"|d p_dot| {speed_text(a)} (largest desired speed {speed_text(vmax)})",
    )


@claim(
    "S5-6",
    "5",
    "Fig. 23",
    paper=_VELOCITY_SENTENCE,
    reading="after 1 s: 90th percentile of |d z_p / dt| <= 5 % of the largest desired speed "
    "(z dot read as the time derivative of z = x - x_hat)",
    runs=("sec5",),
)
def velocity_observation_very_good(runs: ColumnRuns) -> Measured:
    return _speed_within_share(
        runs,
        "dz_dt",
        lambda s5: np.linalg.norm(z_derivative(s5)[:, :3], axis=1),
        lambda a, vmax: f"|d z_p / dt| {speed_text(a)} (difference quotient of z)",
    )


@claim(
    "S5-6b",
    "5",
    "Fig. 23",
    paper=_VELOCITY_SENTENCE,
    reading="after 1 s: 90th percentile of |x_dot_p - x_hat_dot_p| <= 5 % of the largest "
    "desired speed (z dot read as the error of the observer's velocity estimate x_hat dot of "
    "eq. (24), the signal the control law uses)",
    runs=("sec5",),
)
def velocity_estimate_very_good(runs: ColumnRuns) -> Measured:
    return _speed_within_share(
        runs,
        "zdot",
        lambda s5: position_error(s5, "zdot"),
        lambda b, vmax: (
            f"|x_dot_p - x_hat_dot_p| {speed_text(b)} = "
            f"{number_text(100 * b / vmax, '%')} of {speed_text(vmax)}"
        ),
        "on the sphere x_hat dot of eq. (24) is not the derivative of x_hat of eq. (23): "
        "d/dt x_hat = Q_x x_hat_dot + Qdot_x int(x_hat_dot) + d/dt (P_x x), and Q_x turns with "
        "the normal; z itself stays at the experiments' zero (row S5-2), and on the plane both "
        "readings agree",
    )


@claim(
    "S5-7",
    "5",
    "Fig. 24",
    paper="It can be checked that it is the unit matrix during the whole simulation, meaning "
    "that the end-effector acquires the desired orientation.",
    reading="max over t and entries of |dR_n - I| <= 0.01 (and its angle <= 0.01 rad)",
    runs=("sec5",),
)
def dRn_is_the_unit_matrix(runs: ColumnRuns) -> Measured:
    s5 = runs["sec5"]
    m = healthy(s5)
    dev = amax(s5.data["dR"][m] - np.eye(3).ravel())
    ang = amax(s5.data["orient_err"][m])
    return Measured(
        dev <= 0.01 and ang <= ZERO_ANGLE,
        f"max |dR_n - I| {number_text(dev)}, max angle {angle_text(ang)}",
        {"entry": dev, "angle": ang},
        "the unit matrix",
        "not I",
    )


@claim(
    "S5-8",
    "5",
    "Fig. 25",
    paper="Certainly, this can also be seen by drawing both 0R_d and 0R_n together, as done in "
    "Fig. 25. It can be recognized the rotation of the end-effector as depicted in Fig. 18.",
    reading="max |0R_n - 0R_d| <= 0.01 while the entries of 0R_d change by >= 0.2, over the "
    "whole 8 s path (in a shorter run R_d turns too little to show it)",
    runs=("sec5",),
    until=SEC5_PATH,
)
def Rn_follows_Rd(runs: ColumnRuns) -> Measured:
    s5 = runs["sec5"]
    m = healthy(s5)
    dev = amax(s5.data["Rn"][m] - s5.data["Rd"][m])
    swing = float(np.max(np.ptp(s5.data["Rd"][m], axis=0))) if np.any(m) else math.nan
    return Measured(
        dev <= 0.01 and swing >= 0.2,
        f"max |R_n - R_d| {number_text(dev)}, largest change of an entry of R_d "
        f"{number_text(swing)}",
        {"deviation": dev, "swing": swing},
        "R_n follows R_d",
        "R_n does not follow R_d" if dev > 0.01 else "R_d turns too little to show it",
    )


#: The claims of Section 5 in the paper's order.
SECTION5_CLAIMS: tuple[Claim, ...] = (
    tracking_zero_at_experiment_scale,
    observer_zero_at_experiment_scale,
    force_error_fast_to_zero,
    residual_force_about_0_1_N,
    velocity_tracking_very_good,
    velocity_observation_very_good,
    velocity_estimate_very_good,
    dRn_is_the_unit_matrix,
    Rn_follows_Rd,
)

__all__ = ["SECTION5_CLAIMS", "time_below"]
