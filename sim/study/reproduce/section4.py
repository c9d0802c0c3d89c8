"""The claims of Section 4 (Experiments 1-5 on the real A465 at T = 10 ms), one function each.

Each function reads the runs of one column (exp1 .. exp5) and measures what the paper's sentence
says, in the lab's reading written next to it. How to read the readings:

- "for most of the time" is the 90th percentile of |error| (p90), the lab's reading;
- "similar" is a ratio between 0.5 and 2, "slightly better" a ratio <= 1, "much better" <= 0.5;
- errors are norms of the position part of Δx (eq. 12) or z (eq. 13), |Δx_4..6| for the
  orientation, and Δλ = λ − λ_d (eq. 15) for the force;
- paths, the desired force (20 N) and the concave plate of Experiment 5 are the lab's choices
  where the paper gives no number (sim/experiments.py, docs/simulation.md).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from sim.experiments import get_preset
from sim.study.measure import (
    MM,
    amax,
    angle_text,
    divergence_time,
    duration_of,
    force_error,
    force_text,
    healthy,
    length_text,
    listing,
    number_text,
    observer_error,
    orientation_error,
    p90,
    p90_of,
    per_run,
    position_error,
    ratio,
    status_text,
)
from sim.study.reproduce.claim import Claim, ColumnRuns, Measured, all_within, claim, compared
from sim.study.reproduce.plan import DEEP_DISH_SAG

if TYPE_CHECKING:  # pragma: no cover
    from sim.engine.runner import Trace

PLANE = ("exp1", "exp2")  # Experiments 1 (unpolished, finger) and 2 (polished, ball)
SECTION4_RUNS = ("exp1", "exp2", "exp3", "exp4", "exp5")


@claim(
    "S4-0",
    "4.1",
    "Figs. 4-17",
    paper="We have carried out five experiments. [...] T = 10 ms is the sampling time.",
    reading="every run (T = 10 ms, the column's gains) finishes its whole path",
    runs=SECTION4_RUNS,
    must_finish=(),
)
def five_experiments_run(runs: ColumnRuns) -> Measured:
    """A run finishes when it did not stop as diverged and its last sample is the last sample
    of the path it was asked for (t = duration − T)."""
    done = {}
    for n in SECTION4_RUNS:
        tr = runs[n]
        end = float(tr.data["t"][-1]) if len(tr) else -math.inf
        done[n] = divergence_time(tr) is None and end >= duration_of(tr) - 1.5 * tr.T
    text = "; ".join(f"{n}: {status_text(runs[n])}" for n in SECTION4_RUNS)
    failed = [n for n, ok in done.items() if not ok]
    return Measured(
        not failed,
        text,
        {n: float(ok) for n, ok in done.items()},
        why_ok="all five runs finish their paths",
        why_not=f"{len(failed)} of 5 runs stop before the end of their paths: "
        + ", ".join(f"{n} at t = {divergence_time(runs[n]) or 0.0:.2f} s" for n in failed),
    )


@claim(
    "S4-1",
    "4.1",
    "Fig. 4",
    paper="As can be appreciated in both cases, they are under 2 mm for most of the time for "
    "the x- and z-axes.",
    reading="90th percentile of |dx1| and |dx3| <= 2 mm, both runs",
    runs=PLANE,
)
def position_under_2_mm(runs: ColumnRuns) -> Measured:
    vals = {
        f"{n}_{axis}": p90(runs[n].data["dx"][healthy(runs[n]), i])
        for n in PLANE
        for axis, i in (("x", 0), ("z", 2))
    }
    text = ", ".join(
        f"{n} x {length_text(vals[f'{n}_x'])}, z {length_text(vals[f'{n}_z'])}" for n in PLANE
    )
    ok = all(v <= 2 * MM for v in vals.values())
    return Measured(ok, text, vals, "below 2 mm", "above 2 mm")


@claim(
    "S4-2",
    "4.1",
    "Fig. 4",
    paper="Regarding the y-axis, the error became suddenly larger after 4 s. The reason is that "
    "[...] we have done a discontinuity in the desired velocities at t = 4 s, when the circle "
    "begins at point B",
    reading="90th percentile of |dx2| on [4 s, 10 s] >= 1.5 x that on [0, 4 s], both runs",
    runs=PLANE,
    until=5.0,
)
def y_error_grows_after_4_s(runs: ColumnRuns) -> Measured:
    vals = {
        f"{n}_{when}": p90(runs[n].data["dx"][healthy(runs[n], t0, t1), 1])
        for n in PLANE
        for when, t0, t1 in (("before", 0.0, 4.0), ("after", 4.0, math.inf))
    }
    text = ", ".join(
        f"{n}: {length_text(vals[f'{n}_before'])} before, {length_text(vals[f'{n}_after'])} after"
        for n in PLANE
    )
    ok = all(
        math.isfinite(vals[f"{n}_after"]) and vals[f"{n}_after"] >= 1.5 * vals[f"{n}_before"]
        for n in PLANE
    )
    return Measured(ok, text, vals, "the y error grows after the jump", "no such growth after 4 s")


@claim(
    "S4-3",
    "4.1",
    "Fig. 4",
    paper="On the other hand, keeping the orientation constant makes the desired joint angles to "
    "change rather abruptly, which causes increment in the errors at t = 6 s and 9 s, when "
    "the extremes of the circle are being done.",
    reading="the largest position element max(|dx1|, |dx2|, |dx3|) has a local maximum within "
    "0.75 s of t = 6 s and of t = 9 s (its largest value in [5.25 s, 6.75 s] and in "
    "[8.25 s, 9.75 s] lies inside the window), both runs",
    runs=PLANE,
    until=10.0,
)
def error_peaks_at_6_and_9_s(runs: ColumnRuns) -> Measured:
    """A peak counts when the window's largest error is not at its edge (50 ms margin).

    The errors are the elements of Δx, as Fig. 4 plots them and as the paragraph reads them
    ("for the x- and z-axes", "regarding the y-axis"), not their norm |dp|, which the paper
    never plots: on a circle run at constant speed the tracking error is a vector turning with
    the circle, whose norm changes little along it and need not peak where an element does,
    while the elements rise and fall with the direction of the motion. (Reading until issue 15:
    the largest |dp|.)
    """
    vals, parts, ok = {}, [], True
    for n in PLANE:
        t = runs[n]
        found = []
        for tc in (6.0, 9.0):
            m = healthy(t, tc - 0.75, tc + 0.75)
            if np.sum(m) < 5:
                ok = False
                found.append("n/a")
                continue
            tt = t.data["t"][m]
            element = np.max(np.abs(t.data["dx"][m, :3]), axis=1)  # the largest of Fig. 4's
            tp = float(tt[int(np.argmax(element))])
            inside = tt[0] + 0.05 < tp < tt[-1] - 0.05
            ok &= inside
            vals[f"{n}_{tc:g}"] = tp
            found.append(f"{tp:.2f} s" + ("" if inside else " (window edge: no peak)"))
        parts.append(f"{n}: peaks at {', '.join(found)}")
    return Measured(ok, "; ".join(parts), vals, "peaks near 6 s and 9 s", "no peak near 6 s or 9 s")


@claim(
    "S4-4",
    "4.1",
    "Fig. 4",
    paper="Note, however, that the last three elements of Δx show good outcomes. [...] As can "
    "be seen in Fig. 4, the maximal error is about 0.1 rad, caused also by the extremes of "
    "the trajectory.",
    reading="max |dx4..6| <= 0.15 rad, both runs",
    runs=PLANE,
)
def orientation_about_0_1_rad(runs: ColumnRuns) -> Measured:
    vals = {n: amax(runs[n].data["dx"][healthy(runs[n]), 3:]) for n in PLANE}
    return all_within(vals, 0.15, angle_text, "at most about 0.1 rad", "larger than about 0.1 rad")


@claim(
    "S4-5",
    "4.1",
    "Fig. 5",
    paper="It can be appreciated that the observer is working very well, and most remarkably, "
    "the outcomes are very similar for both cases, i.e. with and without friction.",
    reading="90th percentile of |z_p| <= 2 mm in both, and exp1/exp2 between 0.5 and 2",
    runs=PLANE,
)
def observer_works_with_and_without_friction(runs: ColumnRuns) -> Measured:
    vals, text = compared(runs, "exp1", "exp2", observer_error, length_text)
    r = vals["ratio"]
    small = all(vals[n] <= 2 * MM for n in PLANE)
    return Measured(
        small and 0.5 <= r <= 2.0,
        text,
        vals,
        "small and similar",
        "not small (> 2 mm)" if not small else f"not similar (ratio {number_text(r)})",
    )


@claim(
    "S4-6",
    "4.1",
    "Fig. 6",
    paper="Still, the error is bounded by ±10 N for most of the time",
    reading="90th percentile of |d lambda| <= 10 N, both runs",
    runs=PLANE,
)
def force_within_10_N(runs: ColumnRuns) -> Measured:
    vals = per_run(runs, PLANE, lambda tr: p90_of(tr, force_error))
    return all_within(vals, 10.0, force_text, "within ±10 N", "outside ±10 N")


def _force_ratio_exp1_exp2(runs: ColumnRuns) -> tuple[float, float, float]:
    f1, f2 = p90_of(runs["exp1"], force_error), p90_of(runs["exp2"], force_error)
    return f1, f2, ratio(f1, f2)


@claim(
    "S4-7",
    "4.1",
    "Fig. 6",
    paper="and it is quite similar in both cases so that one can conclude that friction is not "
    "the cause of these errors.",
    reading="90th percentile of |d lambda|, exp1 / exp2 between 0.5 and 2",
    runs=PLANE,
)
def friction_not_the_cause(runs: ColumnRuns) -> Measured:
    f1, f2, r = _force_ratio_exp1_exp2(runs)
    text = f"ratio {number_text(r)} ({force_text(f1)} / {force_text(f2)})"
    return Measured(
        0.5 <= r <= 2.0,
        text,
        {"exp1": f1, "exp2": f2, "ratio": r},
        "similar",
        "friction changes the force error",
    )


@claim(
    "S4-8",
    "4.1",
    "Fig. 6 (b, d)",
    paper="We have opened a window from t = 5.5 s to 6.5 s, where it can be seen that the errors "
    "remain bounded by ±10 N for the polished plane.",
    reading="max |d lambda| of exp2 on [5.5 s, 6.5 s] <= 10 N",
    runs=("exp2",),
    until=6.5,
)
def window_within_10_N(runs: ColumnRuns) -> Measured:
    e2 = runs["exp2"]
    m = healthy(e2, 5.5, 6.5)
    v = amax(force_error(e2)[m])
    text = f"exp2 {force_text(v)}" if np.any(m) else "no samples (diverged before)"
    return Measured(
        math.isfinite(v) and v <= 10.0, text, {"exp2": v}, "within ±10 N", "outside ±10 N"
    )


@claim(
    "S4-9",
    "4.2",
    "Fig. 7 vs Fig. 4",
    paper="It can be appreciated that the outcomes are slightly better for slower velocities.",
    reading="90th percentile of |dp|, exp3 / exp1 <= 1",
    runs=("exp3", "exp1"),
)
def slower_tracks_slightly_better(runs: ColumnRuns) -> Measured:
    vals, text = compared(runs, "exp3", "exp1", position_error, length_text)
    r = vals["ratio"]
    return Measured(
        r <= 1.0,
        text,
        vals,
        "better" + (" (by far more than 'slightly')" if r < 0.5 else ""),
        "not better",
    )


@claim(
    "S4-10",
    "4.2",
    "Fig. 8 vs Fig. 5",
    paper="On the other hand, by comparing Fig. 5 with Fig. 8, it can be seen that the "
    "observation errors improved.",
    reading="90th percentile of |z_p|, exp3 < exp1",
    runs=("exp3", "exp1"),
)
def slower_observer_improves(runs: ColumnRuns) -> Measured:
    vals = per_run(runs, ("exp3", "exp1"), lambda tr: p90_of(tr, observer_error))
    ok = vals["exp3"] < vals["exp1"]
    return Measured(ok, listing(vals, length_text), vals, "improved", "not improved")


@claim(
    "S4-11",
    "4.2",
    "Fig. 9 vs Fig. 6",
    paper="Finally, a comparison of Fig. 6 with Fig. 9 clearly shows an improvement. In "
    "conclusion, the results are slightly better in all cases, and much better in the force "
    "control, so that in this case the friction factor might be the reason for the "
    "improvement.",
    reading="90th percentile of |d lambda|, exp3 <= 0.5 x exp1",
    runs=("exp3", "exp1"),
)
def slower_force_much_better(runs: ColumnRuns) -> Measured:
    vals = per_run(runs, ("exp3", "exp1"), lambda tr: p90_of(tr, force_error))
    a, b = vals["exp3"], vals["exp1"]
    if a < b:
        why_not = f"better by a factor {number_text(ratio(a, b))} only"
        if "exp2" in runs and 0.5 <= _force_ratio_exp1_exp2(runs)[2] <= 2.0:
            why_not += (
                ": the paper credits friction, but in the lab friction barely changes the force "
                "error (row S4-7)"
            )
    else:
        why_not = "not better"
    return Measured(a <= 0.5 * b, listing(vals, force_text), vals, "much better", why_not)


@claim(
    "S4-12",
    "4.3",
    "Fig. 11 vs Fig. 4",
    paper="It can be appreciated that the errors are in fact smaller than for the flat surface.",
    reading="90th percentile of |dp|, exp4 < exp1 and < exp2",
    runs=("exp4", "exp1", "exp2"),
)
def sphere_tracks_better(runs: ColumnRuns) -> Measured:
    vals = per_run(runs, ("exp4", "exp1", "exp2"), lambda tr: p90_of(tr, position_error))
    ok = vals["exp4"] < min(vals["exp1"], vals["exp2"])
    return Measured(ok, listing(vals, length_text), vals, "smaller", "not smaller")


@claim(
    "S4-13",
    "4.3",
    "Fig. 12 vs Figs. 5, 8",
    paper="By comparing with Figs. 5 and 8, it can be seen that these are similar to other cases.",
    reading="90th percentile of |z_p|: exp4 between 0.5 x the smaller and 2 x the larger of "
    "exp1 (Fig. 5) and exp3 (Fig. 8)",
    runs=("exp4", "exp1", "exp3"),
)
def sphere_observer_similar(runs: ColumnRuns) -> Measured:
    """The sentence compares Fig. 12 with Figs. 5 and 8, the observer errors of Experiments 1-2
    and of the slow Experiment 3, which differ between themselves (S4-10: Fig. 8's improved):
    "similar to other cases" is similar to that range. (Reading until issue 15: exp4 / exp1
    alone, between 0.5 and 2, which left Fig. 8 out of the sentence.)"""
    z = per_run(runs, ("exp4", "exp1", "exp3"), lambda t: p90_of(t, observer_error))
    a, b, c = z["exp4"], z["exp1"], z["exp3"]
    lo, hi = min(b, c), max(b, c)
    text = (
        f"exp4 {length_text(a)}, exp1 {length_text(b)}, exp3 {length_text(c)}, "
        f"ratio to exp1 {number_text(ratio(a, b))}, to exp3 {number_text(ratio(a, c))}"
    )
    ok = 0.5 * lo <= a <= 2.0 * hi
    return Measured(
        ok,
        text,
        {**z, "ratio": ratio(a, b), "ratio_exp3": ratio(a, c)},
        "similar",
        f"not similar: on the sphere it is {number_text(ratio(a, lo if a < lo else hi))} x the "
        + ("smaller" if a < lo else "larger")
        + " of exp1's and exp3's",
    )


@claim(
    "S4-14",
    "4.3",
    "Fig. 13",
    paper="The results are indeed good, because for most of the time the errors are bounded by "
    "about ±5 N.",
    reading="90th percentile of |d lambda| <= 5 N",
    runs=("exp4",),
)
def sphere_force_within_5_N(runs: ColumnRuns) -> Measured:
    vals = per_run(runs, ("exp4",), lambda tr: p90_of(tr, force_error))
    return all_within(vals, 5.0, force_text, "within ±5 N", "outside ±5 N")


def force_p90(tr: Trace, t0: float, t1: float = math.inf) -> float:
    """The 90th percentile of |Δλ| [N] over t0 <= t <= t1."""
    return p90_of(tr, force_error, t0, t1)


def dish_departure(runs: ColumnRuns) -> float:
    """How far [m] the exp5 path departs from the flat model the controller is given (at most,
    over 400 samples of the path): the size of the mismatch of Section 4.4."""
    e5 = runs["exp5"]
    model = get_preset("exp5").surface_model
    pts = e5.data["p"][:: max(1, len(e5) // 400)]
    return max((abs(float(model.phi(x))) for x in pts), default=math.nan)


def _dish_note(runs: ColumnRuns) -> str:
    if divergence_time(runs["exp5"]) is not None:
        return ""
    return (
        f": along the path the lab's dish departs from the flat model by at most "
        f"{length_text(dish_departure(runs))}, too little to matter"
    )


@claim(
    "S4-15",
    "4.4",
    "Fig. 15 vs Fig. 4",
    paper="In general, the results are slightly worse for position but slightly better for "
    "orientation so that altogether we consider them to be similar.",
    reading="90th percentile of |dp|: exp5 / exp2 between 1.01 and 2; of |dx4..6|: exp5 <= "
    "0.99 x exp2",
    runs=("exp5", "exp2"),
)
def concave_position_worse_orientation_better(runs: ColumnRuns) -> Measured:
    """exp5_deep (full mode): the same on a far deeper dish, to see whether the pattern appears
    when the mismatch is larger; it only explains, it never changes the verdict."""
    e5, e2 = runs["exp5"], runs["exp2"]
    a, b = p90_of(e5, position_error), p90_of(e2, position_error)
    oa, ob = p90_of(e5, orientation_error), p90_of(e2, orientation_error)
    r = ratio(a, b)
    vals = {"pos_exp5": a, "pos_exp2": b, "ori_exp5": oa, "ori_exp2": ob, "ratio": r}
    text = (
        f"position exp5 {length_text(a)} vs exp2 {length_text(b)} (ratio {number_text(r)}); "
        f"orientation {angle_text(oa)} vs {angle_text(ob)}"
    )
    ok = 1.01 <= r <= 2.0 and oa <= 0.99 * ob
    why_not = "not the paper's pattern" + _dish_note(runs)
    deep = runs.get("exp5_deep")
    if deep is not None:
        da, do = p90_of(deep, position_error), p90_of(deep, orientation_error)
        vals.update({"pos_deep": da, "ori_deep": do})
        text += (
            f"; on a {DEEP_DISH_SAG / MM:g} mm deep dish: position {length_text(da)} "
            f"(ratio {number_text(ratio(da, b))}), orientation {angle_text(do)}"
        )
        if not ok and divergence_time(deep) is None and divergence_time(e5) is None:
            why_not = (
                "exp5 and exp2 are alike"
                + _dish_note(runs).replace(", too little to matter", "")
                + f"; a {DEEP_DISH_SAG / MM:g} mm deep dish makes the position error "
                f"{number_text(ratio(da, b))} x that on the plane, while the orientation error "
                + ("shrinks" if do <= 0.99 * ob else "does not shrink")
            )
    return Measured(ok, text, vals, "slightly worse position, better orientation", why_not)


@claim(
    "S4-16",
    "4.4",
    "Fig. 17 vs Fig. 6",
    paper="As to force tracking, it gets clearly worse when the circle is being made. For the "
    "first 4s the outcomes are similar in magnitude.",
    reading="90th percentile of |d lambda| exp5 / exp2: >= 1.5 on [4 s, 10 s], between 0.5 "
    "and 2 on [0, 4 s]",
    runs=("exp5", "exp2"),
    until=5.0,
)
def concave_force_worse_on_the_circle(runs: ColumnRuns) -> Measured:
    e5, e2 = runs["exp5"], runs["exp2"]

    before = ratio(force_p90(e5, 0.0, 4.0), force_p90(e2, 0.0, 4.0))
    circle = ratio(force_p90(e5, 4.0), force_p90(e2, 4.0))
    vals = {"ratio_before": before, "ratio_circle": circle}
    text = f"ratio {number_text(before)} on [0, 4 s], {number_text(circle)} during the circle"
    ok = math.isfinite(circle) and circle >= 1.5 and 0.5 <= before <= 2.0
    why_not = "not the paper's pattern" + _dish_note(runs)
    deep = runs.get("exp5_deep")
    if deep is not None:
        d = ratio(force_p90(deep, 4.0), force_p90(e2, 4.0))
        vals["ratio_circle_deep"] = d
        text += (
            f"; on a {DEEP_DISH_SAG / MM:g} mm deep dish: {number_text(d)} during the circle "
            f"({status_text(deep)})"
        )
        if not ok and divergence_time(deep) is None and d < 1.5:
            why_not = (
                f"the lab's force loop does not feel the mismatch: even a "
                f"{DEEP_DISH_SAG / MM:g} mm deep dish leaves the force error as on the plane"
                + _dish_note(runs).replace(", too little to matter", "")
            )
    return Measured(ok, text, vals, "clearly worse on the circle only", why_not)


#: The claims of Section 4 in the paper's order.
SECTION4_CLAIMS: tuple[Claim, ...] = (
    five_experiments_run,
    position_under_2_mm,
    y_error_grows_after_4_s,
    error_peaks_at_6_and_9_s,
    orientation_about_0_1_rad,
    observer_works_with_and_without_friction,
    force_within_10_N,
    friction_not_the_cause,
    window_within_10_N,
    slower_tracks_slightly_better,
    slower_observer_improves,
    slower_force_much_better,
    sphere_tracks_better,
    sphere_observer_similar,
    sphere_force_within_5_N,
    concave_position_worse_orientation_better,
    concave_force_worse_on_the_circle,
)

__all__ = ["SECTION4_CLAIMS", "dish_departure"]
