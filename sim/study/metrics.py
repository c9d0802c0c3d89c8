"""Named measurements of a run: the one metric vocabulary (lesson checkpoints, `forcelab run`'s
metrics.json, the API's and the store's metrics, the export page).

    window_metrics(trace.data, t_from=1.0, t_to=4.0, diverged=False)
    -> {"rms_force_error": 0.8, "p90_position_error": 0.3, ...}
    run_metrics(trace)   # the whole run and after settling: the same names, the same units

One pure function of the recorded arrays (sim.engine.runner's Trace.data, or the live recorder's
arrays up to the current sample), so the headless lesson check and the live lab measure the
same thing. Each name has one unit, the one a student reads on the plots (METRICS: N, mm,
mrad, s, ...); `run_metrics` adds the same names with `_settled` (from the preset's settle time on)
and the run's own figures (duration, wall time, real-time factor of the computation).

"p90" is the 90th percentile of |error| over the window: the lab's reading of the paper's "for
most of the time" (docs/reproduction.md). Errors:

* force error        Δλ = λ − λ_d                       (eq. 15)
* position error     |Δx_1..3|, the position part of Δx  (eq. 12)
* orientation error  the angle of the unit quaternion of dR_n = R_d^T R_n (Remark 3.2)
* observer error     |z_1..3|, the position part of z    (eq. 13)
* chattering         s1 = s − s_d (eq. 32) and σ (eq. 31), the position axes 1..3; the
                     sample-to-sample change of V
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.experiments import PRESETS

Vector = NDArray[np.float64]

#: Every metric a checkpoint may name, with its unit and what it measures.
METRICS: dict[str, tuple[str, str]] = {
    "rms_force_error": ("N", "RMS of the force error Δλ = λ − λ_d (eq. 15)"),
    "max_force_error": ("N", "largest |Δλ|"),
    "p90_force_error": ("N", "90th percentile of |Δλ| ('most of the time')"),
    "final_force_error": ("N", "|Δλ| at the last sample of the window"),
    "mean_force": ("N", "mean contact force λ"),
    "rms_position_error": ("mm", "RMS of |Δx_1..3|, the position part of eq. (12)"),
    "max_position_error": ("mm", "largest |Δx_1..3|"),
    "p90_position_error": ("mm", "90th percentile of |Δx_1..3|"),
    "rms_orientation_error": ("mrad", "RMS of the orientation error angle of dR_n"),
    "max_orientation_error": ("mrad", "largest orientation error angle of dR_n"),
    "p90_orientation_error": ("mrad", "90th percentile of the orientation error angle"),
    "orientation_decay_rate": (
        "1/s",
        "the rate r of tan(θ/4) ∝ exp(−r t) fitted to the "
        "orientation error angle θ: eq. (45) gives r = k_ε/2",
    ),
    "rms_observer_error": ("mm", "RMS of |z_1..3|, the observer error of eq. (13)"),
    "p90_observer_error": ("mm", "90th percentile of |z_1..3|"),
    "max_abs_phi": ("mm", "largest |φ(x)|: how far the tool is off the surface, eq. (5)"),
    "mean_friction_force": ("N", "mean |f_f|, the tangential contact friction force"),
    "s1_sign_changes_rate": (
        "1/s",
        "sign changes of s1 = s − s_d (eq. 32) per second, the "
        "mean over the position axes 1..3: how fast the sign(s1) of "
        "eq. (31) switches (at most 1/T)",
    ),
    "rms_s1": ("mm/s", "RMS of |s1_1..3|, the position part of s1 = s − s_d (eq. 32)"),
    "rms_sigma": (
        "s",
        "RMS of |σ_1..3|, the position part of σ = ∫(K_β s1 + sign(s1)) dt (eq. 31)",
    ),
    "rms_dV": (
        "mV",
        "RMS of |V(k) − V(k−1)|, the change of the six input voltages from one "
        "sample to the next: the chattering that reaches the motors",
    ),
    "diverged": ("", "1 if the run diverged (left the surface, a joint limit, ...), else 0"),
    "reached": ("s", "the last time the run reached within the window"),
    "samples": ("", "how many samples lie in the window"),
}
#: run_metrics' names beyond METRICS (each window metric also comes as NAME_settled).
RUN_METRICS: dict[str, tuple[str, str]] = {
    "duration": ("s", "simulated time of the run (samples x T)"),
    "settle_time": ("s", "the _settled metrics start here"),
    "wall_time": ("s", "wall time of the computation"),
    "real_time_factor": ("", "simulated s per wall s of the computation (not the lab's pace)"),
    "metrics_version": ("", "2: the units of METRICS; absent in older records (m and rad)"),
}
METRICS_VERSION = 2.0


class MetricError(ValueError):
    """An unknown metric name."""


def check_metric(name: str) -> str:
    if name not in METRICS:
        raise MetricError(f"unknown metric {name!r}; metrics are: {', '.join(METRICS)}")
    return name


def _rms(x: Vector) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def _max(x: Vector) -> float:
    return float(np.max(x)) if x.size else math.nan


def _p90(x: Vector) -> float:
    return float(np.percentile(x, 90.0)) if x.size else math.nan


def window_metrics(
    data: Mapping[str, Vector],
    t_from: float = 0.0,
    t_to: float = math.inf,
    diverged: bool = False,
) -> dict[str, float]:
    """Every metric of METRICS over the samples with t_from <= t < t_to (NaN if none).

    The window is half-open so that a run of d seconds (samples 0, T, ..., d - T) covers
    [0, d) whole, whether or not the run went on past d (the live lab) or stopped there.

    `data` holds the arrays of sim.engine.runner.Trace.data (t, lambda, lambda_d, dx, z, orient_err,
    phi, f_f), one row per sample; rows whose t is NaN (not recorded yet) are left out.
    """
    t = np.asarray(data["t"], dtype=float)
    tol = 1e-9  # [s] sample times are k T in floating point
    sel = np.isfinite(t) & (t >= t_from - tol) & (t < t_to - tol)
    dlam = np.abs(data["lambda"][sel] - data["lambda_d"][sel])
    pos = np.linalg.norm(data["dx"][sel, :3], axis=1) * 1e3
    orient = np.abs(data["orient_err"][sel]) * 1e3
    obs = np.linalg.norm(data["z"][sel, :3], axis=1) * 1e3
    phi = np.abs(data["phi"][sel]) * 1e3
    ff = np.linalg.norm(data["f_f"][sel], axis=1)
    sliding = _sliding(data, sel, t)
    return {
        "rms_force_error": _rms(dlam),
        "max_force_error": _max(dlam),
        "p90_force_error": _p90(dlam),
        "final_force_error": float(dlam[-1]) if dlam.size else math.nan,
        "mean_force": float(np.mean(data["lambda"][sel])) if dlam.size else math.nan,
        "rms_position_error": _rms(pos),
        "max_position_error": _max(pos),
        "p90_position_error": _p90(pos),
        "rms_orientation_error": _rms(orient),
        "max_orientation_error": _max(orient),
        "p90_orientation_error": _p90(orient),
        "orientation_decay_rate": _decay_rate(t[sel], orient * 1e-3),
        "rms_observer_error": _rms(obs),
        "p90_observer_error": _p90(obs),
        "max_abs_phi": _max(phi),
        "mean_friction_force": float(np.mean(ff)) if ff.size else math.nan,
        **sliding,
        "diverged": float(diverged),
        "reached": float(t[sel][-1]) if dlam.size else math.nan,
        "samples": float(np.count_nonzero(sel)),
    }


def _sliding(data: Mapping[str, Vector], sel: NDArray[np.bool_], t: Vector) -> dict[str, float]:
    """The chattering metrics of METRICS over the window (NaN where the trace has no sliding
    variables: the model-based baseline, or a trace recorded before they were)."""
    nan = {k: math.nan for k in ("s1_sign_changes_rate", "rms_s1", "rms_sigma", "rms_dV")}
    n = int(np.count_nonzero(sel))
    if "s1" not in data or n < 2:
        return nan
    s1 = np.asarray(data["s1"])[sel, :3]
    if not np.all(np.isfinite(s1)):
        return nan
    ts = t[sel]
    span = float(ts[-1] - ts[0]) * n / (n - 1)  # n samples cover n T seconds
    # a change of sign between two samples; an exact 0 counts with the positive side
    changes = np.count_nonzero(np.diff(np.signbit(s1), axis=0), axis=0)
    sigma = np.linalg.norm(np.asarray(data["sigma"])[sel, :3], axis=1)
    dV = np.linalg.norm(np.diff(np.asarray(data["V"])[sel], axis=0), axis=1) * 1e3
    return {
        "s1_sign_changes_rate": float(np.mean(changes)) / span,
        "rms_s1": _rms(np.linalg.norm(s1, axis=1) * 1e3),
        "rms_sigma": _rms(sigma),
        "rms_dV": _rms(dV),
    }


def _decay_rate(t: Vector, theta: Vector) -> float:
    """-slope of log tan(theta / 4) against t (least squares) over the samples where theta is
    above 1e-4 rad (below, the tracking error's own residue masks the decay); NaN with fewer
    than 3 such samples. Eq. (45) with eq. (44): d eps/dt = -(k_eps/2) eta eps, so
    d theta/dt = -k_eps sin(theta/2) and tan(theta/4) = tan(theta0/4) exp(-k_eps t / 2)."""
    keep = theta > 1e-4
    if np.count_nonzero(keep) < 3:
        return math.nan
    slope = np.polyfit(t[keep], np.log(np.tan(theta[keep] / 4.0)), 1)[0]
    return float(-slope)


def run_metrics(trace: Any, settle_time: float | None = None) -> dict[str, float]:
    """The metrics of a whole run (sim.engine.runner.Trace), in METRICS' names and units:
    every window metric over the run and, with the suffix _settled, from `settle_time` on (the
    preset's settle_time by default), plus RUN_METRICS."""
    preset = PRESETS.get(trace.preset)
    t_settle = (preset.settle_time if preset else 1.0) if settle_time is None else settle_time
    diverged = trace.status == "diverged"
    out = window_metrics(trace.data, 0.0, math.inf, diverged)
    settled = window_metrics(trace.data, t_settle, math.inf, diverged)
    out.update({f"{k}_settled": v for k, v in settled.items() if k not in ("diverged",)})
    t = np.asarray(trace.data["t"], dtype=float)
    duration = float(t[-1] + trace.T) if t.size else 0.0
    wall = float(trace.wall_time)
    out.update(
        duration=duration,
        settle_time=float(t_settle),
        wall_time=wall,
        real_time_factor=duration / wall if wall > 0 else math.nan,
        metrics_version=METRICS_VERSION,
    )
    return out


__all__ = [
    "METRICS",
    "METRICS_VERSION",
    "RUN_METRICS",
    "MetricError",
    "check_metric",
    "run_metrics",
    "window_metrics",
]
