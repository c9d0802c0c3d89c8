"""The reproduction (sim/study/reproduce/, sim/study/measure.py, sim/study/sweep.py) on short runs.

Every verdict checked here is recomputed in the test from the trace's arrays with numpy, by the
tolerance the claim states (its `reading`), independently of sim.study.measure: a claim
function that measured the wrong column, the wrong window or the wrong unit fails. The runs are
the quick plan's (2 s of Section 4, 1 s of Section 5); the whole quick and full reproductions,
with the model-based baseline (minutes of CPU), are marked slow.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sim.engine.runner import Trace, run
from sim.experiments import get_preset, with_overrides
from sim.study.reproduce import (
    COLUMN_CLAIMS,
    DIFFERS,
    HOLDS,
    NOT_EVALUATED,
    NOT_RUN,
    Column,
    ColumnRuns,
    Plan,
    make_plan,
    reproduce,
    run_spec,
)
from sim.study.reproduce.plan import plant_setting_exists

PAPER, LAB = "printed/paper", "printed/lab"
CLAIMS = {c.id: c for c in COLUMN_CLAIMS}


def _event_time(tr: Trace) -> float | None:
    """The divergence time as the runner records it (an event), read without sim.study."""
    if tr.status != "diverged":
        return None
    return next(float(e.t) for e in tr.events if e.kind == "diverged")


def _mask(tr: Trace, t0: float = 0.0, t1: float = math.inf) -> np.ndarray:
    """t0 <= t <= t1 and, for a diverged run, t < t_div - 0.3 s (the report's stated rule)."""
    t = tr.data["t"]
    m = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    td = _event_time(tr)
    return m if td is None else m & (t < td - 0.3)


def _pct90(x: np.ndarray) -> float:
    return float(np.percentile(np.abs(x), 90.0))


@pytest.fixture(scope="module")
def plan() -> Plan:
    return make_plan(quick=True)


@pytest.fixture(scope="module")
def runs(plan: Plan) -> dict[str, ColumnRuns]:
    """The quick plan's runs of the paper's controller (the model-based baseline is slow)."""
    keep = {"exp1", "exp2", "exp3", "exp4", "exp5", "sec5", "sec5_ref10", "sec5_quat2"}
    out = {}
    for col in (PAPER, LAB):
        specs = [s for s in plan.specs if s.column == col and s.name in keep]
        traces = {s.name: run_spec(s) for s in specs}
        out[col] = ColumnRuns(col, traces, plan.skipped.get(col, {}), quick=True)
    return out


# --- the plan --------------------------------------------------------------------------------
def test_columns_are_settings_every_run_passes(plan: Plan) -> None:
    # every run of a column carries that column's gain set, and sim.experiments takes it
    for s in plan.specs:
        col = next(c for c in plan.columns if c.key == s.column)
        assert s.overrides["gains"] == col.gains, s.key
        if plant_setting_exists():
            assert s.overrides["plant"] == col.plant, s.key
        again = with_overrides(get_preset(s.preset_name), dict(s.overrides))
        assert (again.gains, again.T, again.duration) == (s.preset.gains, s.preset.T,
                                                         s.preset.duration)  # fmt: skip
    assert plan.columns[0] == Column("printed", "paper")
    # the lab's gains are the preset's lab set, the paper's the printed Section 4.1 set
    lab = next(s for s in plan.specs if s.key == f"{LAB}:exp1")
    paper = next(s for s in plan.specs if s.key == f"{PAPER}:exp1")
    assert lab.preset.gains == get_preset("exp1").lab_gains
    assert paper.preset.gains == get_preset("exp1").gains


def test_a_column_whose_settings_do_not_exist_is_left_out_with_a_note() -> None:
    p = make_plan(quick=True, columns=(Column("no-such-plant", "paper"),))
    assert p.columns == () and p.specs == ()
    assert any("no-such-plant/paper" in n and "left out" in n for n in p.notes)
    if not plant_setting_exists():  # today: the plausible plant is waited for, visibly
        p = make_plan(quick=True)
        assert "plausible/paper" not in [c.key for c in p.columns]
        assert any("plausible/paper left out" in n for n in p.notes)


def test_a_run_whose_setting_is_refused_is_not_run_and_says_why(plan: Plan) -> None:
    # sec5 has no lab gains: the lab column's Section 5 claims are "not run", with the reason
    assert "lab gains" in plan.skipped[LAB]["sec5"]
    runs = ColumnRuns(LAB, {}, plan.skipped[LAB], quick=True)
    r = CLAIMS["S5-4"].judge(runs)
    assert r.verdict == NOT_RUN and "lab gains" in r.why


# --- Section 4 verdicts, recomputed ------------------------------------------------------------
def test_s4_0_is_computed_from_how_each_run_ended(runs: dict[str, ColumnRuns]) -> None:
    for col in (PAPER, LAB):
        rr = runs[col]
        ended = {  # finished, and the last sample is the path's last (t = duration - T)
            n: rr[n].status == "finished"
            and rr[n].data["t"][-1] >= rr[n].settings["duration"] - 2 * rr[n].T
            for n in ("exp1", "exp2", "exp3", "exp4", "exp5")
        }
        r = CLAIMS["S4-0"].judge(rr)
        assert r.verdict == (HOLDS if all(ended.values()) else DIFFERS), col
        for n, ok in ended.items():
            if not ok:
                assert f"{n} at t = {_event_time(rr[n]):.2f} s" in r.why
    # the printed Section 4.1 gains stop on the printed plant (docs/section4_gains.md: the
    # wrist's V4 beyond the 100 V bound), and the lab's set runs
    assert CLAIMS["S4-0"].judge(runs[PAPER]).verdict == DIFFERS
    assert "V4" in CLAIMS["S4-0"].judge(runs[PAPER]).measured
    assert CLAIMS["S4-0"].judge(runs[LAB]).verdict == HOLDS


@pytest.mark.parametrize("col", [PAPER, LAB])
def test_s4_1_position_under_2_mm(runs: dict[str, ColumnRuns], col: str) -> None:
    rr = runs[col]
    p90s = {}
    for n in ("exp1", "exp2"):
        m = _mask(rr[n])
        p90s[n, 0] = _pct90(rr[n].data["dx"][m, 0])
        p90s[n, 2] = _pct90(rr[n].data["dx"][m, 2])
    r = CLAIMS["S4-1"].judge(rr)
    for (n, i), v in p90s.items():
        assert r.values[f"{n}_{'xz'[i // 2]}"] == pytest.approx(v, rel=1e-12)
    diverged = any(_event_time(rr[n]) is not None for n in ("exp1", "exp2"))
    expect = HOLDS if not diverged and max(p90s.values()) <= 2e-3 else DIFFERS
    assert r.verdict == expect
    assert r.measured.count("mm") == 4


@pytest.mark.parametrize("col", [PAPER, LAB])
def test_s4_6_and_s4_7_force_errors(runs: dict[str, ColumnRuns], col: str) -> None:
    rr = runs[col]
    f = {n: _pct90((rr[n].data["lambda"] - rr[n].data["lambda_d"])[_mask(rr[n])]) for n in
         ("exp1", "exp2")}  # fmt: skip
    diverged = [n for n in ("exp1", "exp2") if _event_time(rr[n]) is not None]
    r6, r7 = CLAIMS["S4-6"].judge(rr), CLAIMS["S4-7"].judge(rr)
    assert r6.values["exp1"] == pytest.approx(f["exp1"], rel=1e-12)
    assert r6.verdict == (HOLDS if not diverged and max(f.values()) <= 10.0 else DIFFERS)
    ratio = f["exp1"] / f["exp2"]
    assert r7.values["ratio"] == pytest.approx(ratio, rel=1e-12)
    assert r7.verdict == (HOLDS if not diverged and 0.5 <= ratio <= 2.0 else DIFFERS)
    for n in diverged:  # a divergence is named with its time and reason
        assert f"{n} diverged at t = {_event_time(rr[n]):.2f} s" in r6.why


def test_s4_9_to_s4_11_slower_experiment(runs: dict[str, ColumnRuns]) -> None:
    rr = runs[LAB]
    e1, e3 = rr["exp1"], rr["exp3"]
    pos = {n: _pct90(np.linalg.norm(t.data["dx"][_mask(t), :3], axis=1)) for n, t in
           (("exp1", e1), ("exp3", e3))}  # fmt: skip
    obs = {n: _pct90(np.linalg.norm(t.data["z"][_mask(t), :3], axis=1)) for n, t in
           (("exp1", e1), ("exp3", e3))}  # fmt: skip
    frc = {n: _pct90((t.data["lambda"] - t.data["lambda_d"])[_mask(t)]) for n, t in
           (("exp1", e1), ("exp3", e3))}  # fmt: skip
    assert e1.status == e3.status == "finished"
    r9, r10, r11 = (CLAIMS[c].judge(rr) for c in ("S4-9", "S4-10", "S4-11"))
    assert r9.values["ratio"] == pytest.approx(pos["exp3"] / pos["exp1"], rel=1e-12)
    assert r9.verdict == (HOLDS if pos["exp3"] <= pos["exp1"] else DIFFERS)
    assert r10.verdict == (HOLDS if obs["exp3"] < obs["exp1"] else DIFFERS)
    assert r11.verdict == (HOLDS if frc["exp3"] <= 0.5 * frc["exp1"] else DIFFERS)


def test_s4_14_sphere_force(runs: dict[str, ColumnRuns]) -> None:
    for col in (PAPER, LAB):
        e4 = runs[col]["exp4"]
        v = _pct90((e4.data["lambda"] - e4.data["lambda_d"])[_mask(e4)])
        r = CLAIMS["S4-14"].judge(runs[col])
        ok = _event_time(e4) is None and v <= 5.0
        assert r.values["exp4"] == pytest.approx(v, rel=1e-12)
        assert r.verdict == (HOLDS if ok else DIFFERS), col


def _scaled(tr: Trace, key: str, factor: float) -> Trace:
    """The same run with one recorded error scaled (lambda: the force error around lambda_d)."""
    d = dict(tr.data)
    if key == "lambda":
        d["lambda"] = d["lambda_d"] + factor * (d["lambda"] - d["lambda_d"])
    else:
        d[key] = factor * d[key]
    return replace(tr, data=d)


@pytest.mark.parametrize(
    ("cid", "run", "key", "measure", "tolerance"),
    [
        ("S4-1", "exp1", "dx",
         lambda t: max(_pct90(t.data["dx"][:, 0]), _pct90(t.data["dx"][:, 2])), 2e-3),
        ("S4-4", "exp2", "dx", lambda t: float(np.max(np.abs(t.data["dx"][:, 3:]))), 0.15),
        ("S4-6", "exp1", "lambda",
         lambda t: _pct90(t.data["lambda"] - t.data["lambda_d"]), 10.0),
        ("S4-14", "exp4", "lambda",
         lambda t: _pct90(t.data["lambda"] - t.data["lambda_d"]), 5.0),
    ],
)  # fmt: skip
def test_a_verdict_turns_at_the_tolerance_of_its_reading(
    runs: dict[str, ColumnRuns], cid: str, run: str, key: str, measure: object, tolerance: float
) -> None:
    # a finished run of the lab's gains, its error scaled to put the measure 2 % on either side
    # of the reading's tolerance (the other runs the claim reads are scaled to stay within it)
    rr = runs[LAB]
    assert rr[run].status == "finished"
    for side, expect in ((0.98, HOLDS), (1.02, DIFFERS)):
        traces = dict(rr.traces)
        for n in CLAIMS[cid].runs:
            f = measure(rr[n])  # type: ignore[operator]
            traces[n] = _scaled(rr[n], key, (side if n == run else 0.5) * tolerance / f)
        r = CLAIMS[cid].judge(ColumnRuns(LAB, traces, {}, quick=True))
        assert r.verdict == expect, (cid, side, r.measured)


def test_a_claim_needing_more_time_than_the_quick_runs_is_not_evaluated(
    runs: dict[str, ColumnRuns],
) -> None:
    # S4-3 looks for peaks near 6 s and 9 s: the quick runs end at 2 s
    r = CLAIMS["S4-3"].judge(runs[LAB])
    assert r.verdict == NOT_EVALUATED and "t = 10 s" in r.why and "quick" in r.why
    assert CLAIMS["S4-8"].judge(runs[LAB]).verdict == NOT_EVALUATED  # window 5.5 to 6.5 s


def test_s4_13_sphere_observer_against_figs_5_and_8(runs: dict[str, ColumnRuns]) -> None:
    """S4-13 compares Fig. 12 with Figs. 5 and 8: exp4's observer error against the range of
    exp1's and exp3's, 0.5 x the smaller to 2 x the larger (recomputed); scaled just outside
    that range on either side it differs."""
    rr = runs[LAB]
    z = {n: _pct90(np.linalg.norm(rr[n].data["z"][_mask(rr[n]), :3], axis=1))
         for n in ("exp4", "exp1", "exp3")}  # fmt: skip
    lo, hi = min(z["exp1"], z["exp3"]), max(z["exp1"], z["exp3"])
    r = CLAIMS["S4-13"].judge(rr)
    assert r.values["exp4"] == pytest.approx(z["exp4"], rel=1e-12)
    assert r.verdict == (HOLDS if 0.5 * lo <= z["exp4"] <= 2.0 * hi else DIFFERS)
    for target, expect in ((0.51 * lo, HOLDS), (0.49 * lo, DIFFERS), (1.99 * hi, HOLDS),
                           (2.01 * hi, DIFFERS)):  # fmt: skip
        traces = {**rr.traces, "exp4": _scaled(rr["exp4"], "z", target / z["exp4"])}
        assert CLAIMS["S4-13"].judge(ColumnRuns(LAB, traces, {}, quick=True)).verdict == expect


def _bump(t: np.ndarray, centre: float, width: float = 0.3) -> np.ndarray:
    return np.exp(-(((t - centre) / width) ** 2))


def test_s4_3_reads_the_elements_of_dx_not_their_norm() -> None:
    """S4-3 on the full plane runs (default settings): the window maxima of the largest
    position element of Δx, recomputed; then on made-up errors: an element that peaks at
    6.3 s and 9.2 s holds; an error turning with a circle whose y element peaks 1.5 s away
    from 6 s and 9 s (its largest element at the windows' edges) differs."""
    rr = ColumnRuns("default", {n: run(n) for n in ("exp1", "exp2")})
    r = CLAIMS["S4-3"].judge(rr)
    ok = True
    for n in ("exp1", "exp2"):
        t, dx = rr[n].data["t"], rr[n].data["dx"]
        for tc in (6.0, 9.0):
            m = (t >= tc - 0.75 - 1e-12) & (t <= tc + 0.75 + 1e-12)
            tp = t[m][np.argmax(np.abs(dx[m, :3]).max(axis=1))]
            assert r.values[f"{n}_{tc:g}"] == pytest.approx(tp, abs=1e-12)
            ok &= bool(t[m][0] + 0.05 < tp < t[m][-1] - 0.05)
    assert r.verdict == (HOLDS if ok else DIFFERS)

    def made_up(dx_of_t: object) -> ColumnRuns:
        out = {}
        for n in ("exp1", "exp2"):
            d = dict(rr[n].data)
            d["dx"] = np.zeros_like(d["dx"])
            d["dx"][:, :3] = dx_of_t(d["t"])  # type: ignore[operator]
            out[n] = replace(rr[n], data=d)
        return ColumnRuns("made-up", out)

    w = 2 * math.pi / 6.0  # once around in 6 s, along y at 4.5 s, 7.5 s and 10.5 s
    peaks = made_up(lambda t: np.stack([0 * t, 1e-3 * (_bump(t, 6.3) + _bump(t, 9.2)), 0 * t], 1))
    turning = made_up(
        lambda t: (
            1e-3
            * np.stack(
                [0.5 * np.cos(w * (t - 3.0)), np.sin(w * (t - 3.0)), 0.5 * np.cos(w * (t - 3.0))], 1
            )
        )  # fmt: skip
    )
    assert CLAIMS["S4-3"].judge(peaks).verdict == HOLDS
    assert CLAIMS["S4-3"].judge(turning).verdict == DIFFERS


# --- the plausible plant (issue 15): the printed Section 4.1 gains run on it --------------------
def test_printed_section4_gains_run_on_the_plausible_plant(plan: Plan) -> None:
    """exp1..exp5 with the printed gains on the plausible plant (docs/plant_parameters.md):
    every quick run finishes, so S4-0 holds, and the force error of Fig. 6 (+-10 N for 90 % of
    the samples, recomputed here) holds as well. (The lab's tuned set on the printed plant it
    was tuned for: test_s4_0_is_computed_from_how_each_run_ended.)"""
    col = "plausible/paper"
    names = ("exp1", "exp2", "exp3", "exp4", "exp5")
    specs = [s for s in plan.specs if s.column == col and s.name in names]
    assert sorted(s.name for s in specs) == sorted(names)
    assert all(s.overrides["plant"] == "plausible" and s.preset.plant == "plausible" for s in specs)
    traces = {s.name: run_spec(s) for s in specs}
    rr = ColumnRuns(col, traces, plan.skipped.get(col, {}), quick=True)
    for n in names:
        assert rr[n].status == "finished", n
    assert CLAIMS["S4-0"].judge(rr).verdict == HOLDS
    f = {n: _pct90((rr[n].data["lambda"] - rr[n].data["lambda_d"])[_mask(rr[n])]) for n in
         ("exp1", "exp2")}  # fmt: skip
    r6 = CLAIMS["S4-6"].judge(rr)
    assert r6.values["exp1"] == pytest.approx(f["exp1"], rel=1e-12)
    assert max(f.values()) <= 10.0 and r6.verdict == HOLDS


# --- Section 5 verdicts, recomputed ------------------------------------------------------------
def test_s5_3_and_s5_4_force_error_to_zero(runs: dict[str, ColumnRuns]) -> None:
    s5 = runs[PAPER]["sec5"]
    t, fe = s5.data["t"], s5.data["lambda"] - s5.data["lambda_d"]
    # first time from which |d lambda| < 1 N holds to the end, by a plain loop
    t_in = 0.0
    for k in range(len(t)):
        if abs(fe[k]) >= 1.0:
            t_in = float(t[k + 1]) if k + 1 < len(t) else math.inf
    r3 = CLAIMS["S5-3"].judge(runs[PAPER])
    assert r3.values["t_below_1N"] == t_in
    assert r3.verdict == (HOLDS if t_in <= 1.0 else DIFFERS)
    last = t >= s5.settings["duration"] - 0.5 - 1e-12
    residual = float(np.mean(fe[last]))
    r4 = CLAIMS["S5-4"].judge(runs[PAPER])
    assert r4.values["residual"] == pytest.approx(residual, rel=1e-12)
    assert r4.verdict == (HOLDS if abs(residual) <= 0.15 else DIFFERS)
    # the paper: "a small residual term of about 0.1 N"; the lab's, within 0.15 N
    assert r4.verdict == HOLDS


def test_s5_1_s5_2_s5_7_zero_at_the_experiments_scale(runs: dict[str, ColumnRuns]) -> None:
    s5 = runs[PAPER]["sec5"]
    after = s5.data["t"] >= 0.5  # the quick run is 1 s: measured after 0.5 s
    pos = float(np.max(np.linalg.norm(s5.data["dx"][after, :3], axis=1)))
    ori = float(np.max(np.abs(s5.data["dx"][after, 3:])))
    r1 = CLAIMS["S5-1"].judge(runs[PAPER])
    assert r1.values["position"] == pytest.approx(pos, rel=1e-12)
    assert r1.verdict == (HOLDS if pos <= 0.5e-3 and ori <= 0.01 else DIFFERS)
    obs = float(np.max(np.linalg.norm(s5.data["z"][after, :3], axis=1)))
    r2 = CLAIMS["S5-2"].judge(runs[PAPER])
    assert r2.values["position"] == pytest.approx(obs, rel=1e-12)
    dev = float(np.max(np.abs(s5.data["dR"] - np.eye(3).ravel())))
    r7 = CLAIMS["S5-7"].judge(runs[PAPER])
    assert r7.values["entry"] == pytest.approx(dev, rel=1e-12)
    assert r7.verdict == (HOLDS if dev <= 0.01 and r7.values["angle"] <= 0.01 else DIFFERS)


def test_s5_6b_the_estimate_of_eq_24_on_the_sphere(runs: dict[str, ColumnRuns]) -> None:
    s5 = runs[PAPER]["sec5"]
    after = s5.data["t"] >= 0.5
    vmax = float(np.max(np.linalg.norm(np.diff(s5.data["pd"], axis=0), axis=1)) / s5.T)
    zdot = _pct90(np.linalg.norm(s5.data["zdot"][after, :3], axis=1))
    r = CLAIMS["S5-6b"].judge(runs[PAPER])
    assert r.values["vmax"] == pytest.approx(vmax, rel=1e-12)
    assert r.values["zdot"] == pytest.approx(zdot, rel=1e-12)
    assert r.verdict == (HOLDS if zdot <= 0.05 * vmax else DIFFERS)


def test_b1_ref10_and_b2_quat2(runs: dict[str, ColumnRuns]) -> None:
    rr = runs[PAPER]
    ref, s5 = rr["sec5_ref10"], rr["sec5"]
    n = min(len(ref), len(s5))
    a = _pct90(np.linalg.norm(ref.data["dx"][:n, :3], axis=1)[_mask(ref)[:n]])
    b = _pct90(np.linalg.norm(s5.data["dx"][:n, :3], axis=1))
    r = CLAIMS["B-1"].judge(rr)
    ok = s5.status == "finished" and (ref.status == "diverged" or a >= 10 * b)
    assert r.verdict == (HOLDS if ok else DIFFERS)
    # Section 1: ref. [10]'s observer "would simply not work" with the sphere
    assert r.verdict == HOLDS
    ang = float(np.max(s5.data["orient_err"]))
    r2 = CLAIMS["B-2"].judge(rr)
    assert r2.values["paper"] == pytest.approx(ang, rel=1e-12)
    assert r2.verdict == (HOLDS if ang <= 0.01 else DIFFERS)


# --- the sweep -------------------------------------------------------------------------------
def test_tiny_sweep_picks_the_better_start_and_measures_it(tmp_path: Path) -> None:
    from sim.study.sweep import (
        gain_overrides,
        plant_overrides,
        printed_start,
        rule_gains,
        run_sweep,
    )

    duration = 0.8  # quick settle 0.5 s: the errors over [0.5 s, 0.8 s]
    sw = run_sweep(tmp_path, periods=(1e-2, 1e-3), stages=(), passes=1, duration=duration,
                   final_duration=duration, svg=False, quick=True, workers=1)  # fmt: skip
    assert [r["T"] for r in sw.rows] == [1e-2, 1e-3]
    for row in sw.rows:
        T = row["T"]
        scores = {}
        for g in (rule_gains(T), printed_start(T)):
            tr = run("sec5", T=T, duration=duration, **plant_overrides(T), **gain_overrides(g))
            m = _mask(tr, 0.5)
            pe = np.linalg.norm(tr.data["dx"][:, :3], axis=1)[m]
            fe = (tr.data["lambda"] - tr.data["lambda_d"])[m]
            td = _event_time(tr)
            score = 1e9 - td if td is not None else _pct90(pe) / 1e-3 + _pct90(fe)
            scores[g] = (score, _pct90(fe) if m.any() else math.nan, tr.status, td)
        best = min(scores, key=lambda g: scores[g][0])
        assert row["gains_obj"] == best
        assert row["search_score"] == pytest.approx(scores[best][0], rel=1e-9)
        assert row["status"] == scores[best][2] and row["diverged_at"] == scores[best][3]
        if row["status"] == "finished":
            assert row["force_p90"] == pytest.approx(scores[best][1], rel=1e-9)
    assert sw.figure.is_file() and sw.figure.stat().st_size > 10_000
    assert (tmp_path / "sweep.json").is_file()
    # W-1 on these rows: 10 ms against the fastest T swept (1 ms here)
    from sim.study.reproduce.sampling import judge_sampling

    hi, lo = sw.rows
    if lo["status"] != "finished":
        expect = DIFFERS
    elif hi["status"] != "finished":
        expect = HOLDS
    else:
        better = hi["force_p90"] >= 2 * lo["force_p90"] and hi["position_p90"] >= 2 * lo[
            "position_p90"]  # fmt: skip
        expect = HOLDS if better else DIFFERS
    assert judge_sampling(sw.rows).verdict == expect


# --- the report, end to end on a small plan ------------------------------------------------------
def test_report_of_a_small_plan(tmp_path: Path, plan: Plan) -> None:
    from sim.study.reproduce.report import publish

    small = replace(
        plan,
        specs=tuple(s for s in plan.specs if s.name in ("exp1", "exp2") and s.column == LAB),
    )
    res = reproduce(tmp_path / "out", quick=True, sweep=False, svg=False, plan=small)
    text = res.report_path.read_text()
    # the verdict table: one column per (plant, gain set), one row per claim
    header = next(line for line in text.splitlines() if line.startswith("| # |"))
    for col in small.columns:
        assert col.title in header
    for c in COLUMN_CLAIMS:
        assert f"| [{c.id}](#{c.id.lower()}) |" in text
        assert f"### {c.id}\n" in text and f"> {c.paper}" in text
    r1 = res.result("S4-1", LAB)
    assert r1.verdict in (HOLDS, DIFFERS) and r1.measured in text
    assert res.result("S4-14", LAB).verdict == NOT_RUN  # exp4 is not in this small plan
    for note in small.notes:
        assert note in text
    for f in res.figures:
        data = (res.out_dir / "figures" / f.file).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, f.file
        assert f"(figures/{f.file})" in text
    assert {f.file for f in res.figures} >= {"fig04_printed_lab.png", "fig06_printed_lab.png"}
    docs = tmp_path / "docs"
    (docs / "figures").mkdir(parents=True)
    (docs / "figures" / "fig04_tuned.png").write_bytes(b"stale")
    (docs / "figures" / "a465_preview.png").write_bytes(b"not ours")
    publish(res.out_dir, docs)
    assert (docs / "reproduction.md").read_text() == text
    assert not (docs / "figures" / "fig04_tuned.png").exists()  # an old figure is removed
    assert (docs / "figures" / "a465_preview.png").exists()  # what is not a figure of it stays


def test_cli_has_reproduce_and_sweep() -> None:
    from app.cli import build_parser

    args = build_parser().parse_args(["reproduce", "--out", "x", "--quick", "--no-sweep"])
    assert args.quick and args.no_sweep and args.func.__name__ == "_cmd_reproduce"
    args = build_parser().parse_args(["sweep", "--out", "x"])
    assert args.func.__name__ == "_cmd_sweep"


# --- the whole reproduction (minutes of CPU) -------------------------------------------------
@pytest.mark.slow
def test_quick_reproduction_with_the_baselines(tmp_path: Path) -> None:
    res = reproduce(tmp_path, quick=True, sweep=False, svg=False)
    b3 = res.result("B-3", PAPER)
    v = b3.values
    # Abstract: the model-free controller compensates friction it does not know; the
    # computed-torque baseline that knows the rigid-body model but not the friction does not
    ok = v["paper_friction"] <= 1.5 * v["paper"] and v["paper_friction"] < v["model_friction"]
    assert b3.verdict == (HOLDS if ok else DIFFERS) == HOLDS
    for r in res.results:
        assert r.why, (r.id, r.column)
