"""What the study measures on a recorded run, and how it writes the numbers down.

    from sim.study.measure import healthy, p90, position_error, length_text
    m = healthy(trace, 1.0)                       # samples after 1 s, away from a blow-up
    length_text(p90(position_error(trace)[m]))    # "0.342 mm"

Every measurement of the reproduction (`sim.study.reproduce`) and of the sampling-time sweep
(`sim.study.sweep`) is made here, on the arrays of `sim.engine.runner.Trace.data`, which are in
SI units: m, rad, N, s. The numbers stay in SI until they are written down; the `*_text`
functions at the end are the one place where metres become millimetres for a reader (the
paper's figures are in mm and rad), so a change of units is a change of this file only.

The paper's "for most of the time" (Sections 4.1 and 4.3) is read as 90 % of the samples: the
90th percentile of |error|, `p90`.

A run that diverged keeps its samples up to the divergence (the runner stops there). The last
BLOWUP_MARGIN seconds before it are left out of every measurement (`healthy`): they describe the
blow-up, not the controller the paper analyses.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # pragma: no cover
    from sim.engine.runner import Trace

Vector = NDArray[np.float64]

P90 = 90.0  # [%] "most of the time": the 90th percentile of the samples
BLOWUP_MARGIN = 0.3  # [s] samples this close to a divergence are left out of the measurements


# --- how a run ended ------------------------------------------------------------------------------
def divergence_time(trace: Trace) -> float | None:
    """The time [s] of the divergence event of a run, or None if it finished."""
    if trace.status != "diverged":
        return None
    for e in trace.events:
        if e.kind == "diverged":
            return float(e.t)
    return float(trace.data["t"][-1]) if len(trace) else 0.0


def divergence_reason(trace: Trace) -> str:
    """What stopped a diverged run (the runner's DivergenceError reason), or ""."""
    for e in trace.events:
        if e.kind == "diverged":
            return str(e.detail.get("reason", ""))
    return ""


def duration_of(trace: Trace) -> float:
    """The duration [s] the run was asked for (a diverged run records less)."""
    return float(trace.settings.get("duration", trace.data["t"][-1] + trace.T))


def status_text(trace: Trace) -> str:
    """'finished (10 s)' or 'diverged at t = 1.27 s (the reason)'."""
    td = divergence_time(trace)
    if td is None:
        return f"finished ({duration_of(trace):g} s)"
    return f"diverged at t = {td:.2f} s ({divergence_reason(trace)})"


# --- which samples count --------------------------------------------------------------------------
def healthy(trace: Trace, t0: float = 0.0, t1: float = math.inf) -> NDArray[np.bool_]:
    """Mask of the samples with t0 <= t <= t1 [s] that are not within BLOWUP_MARGIN of a
    divergence."""
    t = trace.data["t"]
    m = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    td = divergence_time(trace)
    if td is not None:
        m &= t < td - BLOWUP_MARGIN
    return m


# --- statistics -----------------------------------------------------------------------------------
def p90(x: Vector) -> float:
    """The 90th percentile of |x| over the finite samples (NaN when there are none)."""
    a = np.abs(np.asarray(x, dtype=float))
    a = a[np.isfinite(a)]
    return float(np.percentile(a, P90)) if a.size else math.nan


def amax(x: Vector) -> float:
    """The largest |x| over the finite samples (NaN when there are none)."""
    a = np.abs(np.asarray(x, dtype=float))
    a = a[np.isfinite(a)]
    return float(np.max(a)) if a.size else math.nan


def ratio(a: float, b: float) -> float:
    """a / b, infinite when b is not positive (a ratio of two error measures)."""
    return a / b if b > 0 else math.inf


# --- the errors of the paper, per sample (SI units) ------------------------------------------
def force_error(trace: Trace) -> Vector:
    """Δλ = λ − λ_d [N] (eq. 15)."""
    return trace.data["lambda"] - trace.data["lambda_d"]


def position_error(trace: Trace, key: str = "dx") -> Vector:
    """|Δx_1..3| [m], the norm of the position part of Δx (eq. 12); key="z": of z (eq. 13)."""
    return np.linalg.norm(trace.data[key][:, :3], axis=1)


def orientation_error(trace: Trace, key: str = "dx") -> Vector:
    """|Δx_4..6| [rad], the norm of the orientation part of Δx (eq. 12), or of z (key="z")."""
    return np.linalg.norm(trace.data[key][:, 3:], axis=1)


def observer_error(trace: Trace) -> Vector:
    """|z_1..3| [m], the norm of the position part of the observer's error z (eq. 13)."""
    return position_error(trace, "z")


def p90_of(
    trace: Trace, error: Callable[[Trace], Vector], t0: float = 0.0, t1: float = math.inf
) -> float:
    """p90 of error(trace) over the healthy samples with t0 <= t <= t1 [s]: "for most of the
    time" on one run."""
    return p90(error(trace)[healthy(trace, t0, t1)])


def per_run(
    runs: Mapping[str, Trace], names: Iterable[str], measure: Callable[[Trace], float]
) -> dict[str, float]:
    """{name: measure(run)} for the named runs, in their order."""
    return {n: measure(runs[n]) for n in names}


def z_derivative(trace: Trace) -> Vector:
    """d z / dt [m/s, rad/s] by central differences of the recorded z (one-sided at the ends)."""
    z = trace.data["z"]
    if len(z) < 2:
        return np.zeros_like(z)
    return np.gradient(z, trace.T, axis=0)


def desired_speed_max(trace: Trace) -> float:
    """The largest desired speed |ṗ_d| [m/s], by differences of the recorded p_d."""
    speed = np.linalg.norm(np.diff(trace.data["pd"], axis=0), axis=1) / trace.T
    return float(np.max(speed)) if speed.size else math.nan


# --- writing the numbers down (the one place where units change) -------------------------------
MM = 1e-3  # [m] the paper's figures show positions in mm


def number_text(v: float | None, unit: str = "", digits: int = 3) -> str:
    """v with `digits` significant digits and its unit; 'n/a' for None, NaN or infinity."""
    if v is None or not math.isfinite(v):
        return "n/a"
    a = abs(v)
    if a != 0 and (a < 10 ** -(digits - 1) or a >= 1e5):
        s = f"{v:.{digits - 1}e}"
    else:
        s = f"{v:.{digits}g}" if a >= 1 else f"{v:.{digits}f}".rstrip("0").rstrip(".")
        if s in ("", "-"):
            s = "0"
    return f"{s} {unit}".strip()


def listing(values: Mapping[str, float], text: Callable[[float], str]) -> str:
    """Each run's value written down: "exp1 0.342 mm, exp2 0.401 mm"."""
    return ", ".join(f"{n} {text(v)}" for n, v in values.items())


def length_text(v_m: float) -> str:
    """A length given in m, written in mm."""
    return number_text(v_m / MM, "mm")


def speed_text(v_m_s: float) -> str:
    """A speed given in m/s, written in mm/s."""
    return number_text(v_m_s / MM, "mm/s")


def angle_text(v_rad: float) -> str:
    return number_text(v_rad, "rad")


def force_text(v_n: float) -> str:
    return number_text(v_n, "N")


def time_text(v_s: float) -> str:
    return number_text(v_s, "s")


__all__ = [
    "BLOWUP_MARGIN",
    "P90",
    "amax",
    "angle_text",
    "desired_speed_max",
    "divergence_reason",
    "divergence_time",
    "duration_of",
    "force_error",
    "force_text",
    "healthy",
    "length_text",
    "number_text",
    "orientation_error",
    "p90",
    "position_error",
    "ratio",
    "speed_text",
    "status_text",
    "time_text",
    "z_derivative",
]
