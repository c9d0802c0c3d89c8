"""The sampling-time study the paper could only claim: how good is the loop at T = 10 ms .. 0.1 ms?

    from sim.study.sweep import run_sweep
    sw = run_sweep("out/sweep")               # T = 10, 5, 2, 1, 0.5, 0.1 ms; both cores
    sw.rows                                   # one dict per T: status, errors, chosen gains

Section 5 and the Conclusions say that 10 ms "proved to be too large" to set the gains well and
that a faster sampling improves the outcome; Remark 5.1 says how to tune. This module measures
it on Section 5's task (sec5: the sphere of eq. (47), the Fig. 18 path, lambda_d from 200 N
down, the paper's contact friction) at each sampling time T.

The gains per T: Remark 5.1's order, as a small greedy search.
  start   Section 5's gains with the observer gains scaled by 1/T up to Section 5's values,
          kd = Lambda_z = min(5000, 0.5 / T), Lambda_x = min(11000, 1.1 / T) (so kd T,
          Lambda_z T and Lambda_x T stay at Section 5's 0.5, 0.5 and 1.1, the forward-Euler
          integrals' stability bound being k T < 2), and the integral gains K_gamma = K_beta = 0
          ("kept zero until the tracking error becomes small enough"); the printed Section 4.1
          gains (integral gains zero) are tried as a second start.
  stage 1 observer first: kd T = Lambda_z T = 0.5 f, f in {1, 0.5, 0.25, 0.1};
  stage 2 Lambda_x T in {1.1, 0.5, 0.2, 0.1, 0.04};
  stage 3 xi1 in {5, 10.7, 20} x xi2 in {20, 1, 0.01, 1e-5};
  stage 4 Kp in {0.25, 0.75, 1.5, 2.625, 5, 10} ("not too large");
  stage 5 the integral gains last: (K_gamma, K_beta) in {0} u {0.07, 0.5, 1.5} x {0.5, 19}.
Each stage keeps the best candidate; the stages run twice (one pass in quick mode). All values
are capped at Section 5's. Every candidate runs the whole 8 s path (quick mode: 1.5 s); its
score over t >= 1 s (quick: 0.5 s) is p90 |Delta p| / 1 mm + p90 |Delta lambda| / 1 N (p90: the
90th percentile); a run that diverges scores worse than any that finishes, and among those the
later divergence is better. (A search over the first 4 s only picked gains that diverged after
5 s at three of the six T.) The chosen gains are run once more to record their traces: that is
the "best reachable" error plotted against T. The best of every candidate tried for each metric
alone is plotted dotted.

Plant integration: RK4 step min(T, 1 ms) (docs/simulation.md: 1 ms is converged at T = 10 ms);
at T = 0.1 ms Adams-Bashforth 2 as in the sec5 preset (sim.engine.plant.AB2_MAX_STEP).
Every run is sim.engine.runner.run("sec5", T=..., gains by name, ...), the one engine
(sim.engine.loop): a run that diverges is a result, an exception is a bug and stops the sweep.
A full sweep takes a few minutes on two cores.

A lesson's sweep (`setting_sweep`): one setting of a run (mu, sag, position_error0, a gain,
...) at each of a few values, every other setting the same, each run `seconds` long through
the same runner, and the metrics of sim.study.metrics over given windows per value: the table
value -> metric a student reads (app.lessons.lesson's sweep steps, run in the lab by
app.runs.jobs.RunExecutor.submit_sweep, bounded there in count and length).

Parallel: a concurrent.futures.ProcessPoolExecutor (2 workers by default), or any Executor given
(a dask cluster: app.cluster, `forcelab sweep --scheduler`), runs the candidates of a stage for
every T at once; progress(done, total, label) after each run.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import multiprocessing
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from sim.control.controller import Gains
from sim.engine.plant import AB2_MAX_STEP
from sim.engine.runner import run
from sim.experiments import get_preset, with_overrides
from sim.study.measure import amax, divergence_time, force_error, healthy, p90, position_error
from sim.study.metrics import window_metrics

Progress = Callable[[int, int, str], None]

PERIODS = (1e-2, 5e-3, 2e-3, 1e-3, 5e-4, 1e-4)  # [s]
QUICK_PERIODS = (1e-2, 1e-3, 1e-4)
SEARCH_DURATION, SEARCH_SETTLE = 8.0, 1.0  # [s] the whole Section 5 path
QUICK_DURATION, QUICK_SETTLE = 1.5, 0.5  # [s]
POSITION_UNIT, FORCE_UNIT = 1e-3, 1.0  # score = p90 |dp| / 1 mm + p90 |d lambda| / 1 N
S5 = Gains.section5()


def _cap(value: float, name: str) -> float:
    cap = float(np.max(S5.vec(name))) if name in Gains.VECTOR_GAINS else float(getattr(S5, name))
    return min(cap, value)


def rule_gains(T: float) -> Gains:
    """The start of the search at T: Section 5's gains, observer scaled by 1/T, integrals off."""
    return S5.with_values(
        kd=_cap(0.5 / T, "kd"),
        lambda_z=_cap(0.5 / T, "lambda_z"),
        lambda_x=_cap(1.1 / T, "lambda_x"),
        k_gamma=0.0,
        k_beta=0.0,
    )


def printed_start(T: float) -> Gains:
    """The Section 4.1 gains as printed, integral gains zero (Remark 5.1)."""
    return Gains.section4().with_values(k_gamma=0.0, k_beta=0.0)


def _stage_observer(T: float, g: Gains) -> list[Gains]:
    return [
        g.with_values(kd=_cap(0.5 * f / T, "kd"), lambda_z=_cap(0.5 * f / T, "lambda_z"))
        for f in (1.0, 0.5, 0.25, 0.1)
    ]


def _stage_lambda_x(T: float, g: Gains) -> list[Gains]:
    return [g.with_values(lambda_x=_cap(a / T, "lambda_x")) for a in (1.1, 0.5, 0.2, 0.1, 0.04)]


def _stage_xi(T: float, g: Gains) -> list[Gains]:
    return [
        g.with_values(xi1=a, xi2=b)
        for a, b in itertools.product((5.0, 10.7, 20.0), (20.0, 1.0, 1e-2, 1e-5))
    ]


def _stage_kp(T: float, g: Gains) -> list[Gains]:
    return [g.with_values(Kp=k) for k in (0.25, 0.75, 1.5, 2.625, 5.0, 10.0)]


def _stage_integral(T: float, g: Gains) -> list[Gains]:
    combos = [(0.0, 0.0)] + list(itertools.product((0.07, 0.5, 1.5), (0.5, 19.0)))
    return [g.with_values(k_gamma=a, k_beta=b) for a, b in combos]


STAGES: tuple[tuple[str, Callable[[float, Gains], list[Gains]]], ...] = (
    ("observer kd, Lambda_z", _stage_observer),
    ("Lambda_x", _stage_lambda_x),
    ("xi1, xi2", _stage_xi),
    ("Kp", _stage_kp),
    ("integral gains K_gamma, K_beta", _stage_integral),
)


def gains_text(g: Gains) -> str:
    def v(x: Any) -> str:
        if isinstance(x, tuple):
            return (
                f"{x[0]:.4g}" if len(set(x)) == 1 else "(" + " ".join(f"{y:.4g}" for y in x) + ")"
            )
        return f"{x:.4g}"

    names = ("Kp", "lambda_x", "lambda_z", "kd", "xi1", "xi2", "k_gamma", "k_beta", "k_eps")
    return ", ".join(f"{n} {v(getattr(g, n))}" for n in names)


def _key(g: Gains) -> tuple[Any, ...]:
    return tuple(getattr(g, f.name) for f in fields(g))


# --- one run (in a worker process) ----------------------------------------------------------------
def plant_overrides(T: float) -> dict[str, Any]:
    """The plant's integration at T: steps of min(T, 1 ms), Adams-Bashforth 2 where it is
    within the paper's resolution (steps up to AB2_MAX_STEP = 0.1 ms, as the sec5 preset),
    Runge-Kutta 4 above (tests/test_plant.py)."""
    step = min(T, 1e-3)
    return {"max_step": step, "integrator": "ab2" if step <= AB2_MAX_STEP * (1 + 1e-9) else "rk4"}


def gain_overrides(g: Gains) -> dict[str, Any]:
    """The gains as sim.engine.runner.run's overrides, by the paper's names (Kp, xi1, ...)."""
    return {f.name: getattr(g, f.name) for f in fields(g)}


def evaluate(
    T: float, gains: Gains, duration: float, settle: float, series: bool = False
) -> dict[str, Any]:
    """Run sec5 at T with these gains for `duration` s; the errors after `settle` s.

    A run that diverges is a result (its time and the errors before it); an exception of the
    loop is a bug and is raised.
    """
    from sim.study.figures import decimate

    start = time.perf_counter()
    tr = run(
        "sec5",
        controller="paper",
        T=T,
        **plant_overrides(T),
        duration=duration,
        **gain_overrides(gains),
    )
    wall = time.perf_counter() - start
    t = tr.data["t"]
    td = divergence_time(tr)
    m = healthy(tr, settle)
    fe = np.abs(force_error(tr))
    pe = position_error(tr)
    out: dict[str, Any] = {
        "T": T,
        "status": tr.status,
        "diverged_at": td,
        "force_p90": p90(fe[m]),
        "position_p90": p90(pe[m]),
        "force_max": amax(fe[m]),
        "position_max": amax(pe[m]),
        "wall_time": wall,
        "gains": gains,
    }
    if td is None:
        out["score"] = out["position_p90"] / POSITION_UNIT + out["force_p90"] / FORCE_UNIT
    else:
        out["score"] = 1e9 - td
    if series:
        n = min(len(t), int(np.searchsorted(t, td)) if td is not None else len(t))
        tt, ff = decimate(t[:n], fe[:n], 1500)
        _, pp = decimate(t[:n], pe[:n], 1500)
        out["series"] = {"t": tt, "force": ff, "position": pp}
    return out


def _warm_up() -> None:
    """Compile (or load) the engine in the parent once, so that forked workers inherit it."""
    run("sec5", controller="paper", duration=0.002)


@contextmanager
def _pool(workers: int, executor: Executor | None) -> Iterator[Executor]:
    """The given executor (left open), or `workers` forked processes that inherit the engine."""
    if executor is not None:
        yield executor
        return
    _warm_up()
    ctx = multiprocessing.get_context("fork") if hasattr(__import__("os"), "fork") else None
    with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=ctx) as pool:
        yield pool


# --- the search ----------------------------------------------------------------------------
@dataclass
class SweepResult:
    rows: list[dict[str, Any]]
    out_dir: Path
    figure: Path
    wall_time: float
    quick: bool
    duration: float
    final_duration: float
    n_runs: int
    workers: int = 2


def run_sweep(
    out_dir: Path | str,
    quick: bool = False,
    progress: Progress | None = None,
    workers: int = 2,
    periods: tuple[float, ...] | None = None,
    passes: int | None = None,
    duration: float | None = None,
    final_duration: float | None = None,
    stages: tuple[tuple[str, Callable[[float, Gains], list[Gains]]], ...] = STAGES,
    svg: bool = True,
    fig_dir: Path | str | None = None,
    executor: Executor | None = None,
) -> SweepResult:
    """The sweep over T (see the module's doc); writes sweep.json, sweep.csv and the figure.

    executor: where the runs run (e.g. app.cluster.dask_executor); by default `workers` local
    processes. The runs and so the numbers are the same on either.
    """
    from sim.study.figures import save, sweep_figure

    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig_dir = Path(fig_dir) if fig_dir is not None else out
    periods = tuple(periods or (QUICK_PERIODS if quick else PERIODS))
    passes = passes or (1 if quick else 2)
    duration = duration or (QUICK_DURATION if quick else SEARCH_DURATION)
    settle = QUICK_SETTLE if quick else SEARCH_SETTLE
    task_length = get_preset("sec5").duration
    final_duration = final_duration or (duration if quick else task_length)
    n_cand = sum(len(make(1e-3, S5)) for _, make in stages)
    total = len(periods) * (2 + passes * n_cand + 1)
    done = 0
    tried: dict[float, dict[tuple[Any, ...], dict[str, Any]]] = {T: {} for T in periods}
    best: dict[float, dict[str, Any]] = {}

    def tick(label: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total, label)

    with _pool(workers, executor) as pool:

        def batch(jobs: list[tuple[float, Gains]], label: str) -> None:
            futures = {}
            for T, g in jobs:
                if _key(g) in tried[T]:
                    tick(label)
                    continue
                tried[T][_key(g)] = {}  # placeholder: no duplicate submission
                futures[pool.submit(evaluate, T, g, duration, settle)] = (T, g)
            for fut in as_completed(futures):
                T, g = futures[fut]
                res = fut.result()
                tried[T][_key(g)] = res
                if T not in best or res["score"] < best[T]["score"]:
                    best[T] = res
                tick(f"{label}, T = {T * 1e3:g} ms")

        batch(
            [(T, rule_gains(T)) for T in periods] + [(T, printed_start(T)) for T in periods],
            "start",
        )
        for _ in range(passes):
            for name, make in stages:
                jobs = [(T, g) for T in periods for g in make(T, best[T]["gains"])]
                batch(jobs, name)

        finals: dict[float, dict[str, Any]] = {}
        futures = {
            pool.submit(
                evaluate,
                T,
                best[T]["gains"],
                final_duration,
                SEARCH_SETTLE if not quick else settle,
                True,
            ): T
            for T in periods
        }
        for fut in as_completed(futures):
            finals[futures[fut]] = fut.result()
            tick(f"chosen gains again (recorded), T = {futures[fut] * 1e3:g} ms")

    rows = []
    for T in periods:
        f = finals[T]
        cands = [r for r in tried[T].values() if r]
        ok = [r for r in cands if r["status"] == "finished"]
        rows.append(
            {
                "T": T,
                "status": f["status"],
                "diverged_at": f["diverged_at"],
                "force_p90": f["force_p90"],
                "position_p90": f["position_p90"],
                "force_max": f["force_max"],
                "position_max": f["position_max"],
                "search_score": best[T]["score"],
                "best_force_p90": min((r["force_p90"] for r in ok), default=math.nan),
                "best_position_p90": min((r["position_p90"] for r in ok), default=math.nan),
                "candidates": len(cands),
                "candidates_diverged": len(cands) - len(ok),
                "gains": gains_text(best[T]["gains"]),
                "gains_obj": best[T]["gains"],
                "series": f.get("series"),
            }
        )
    note = (
        f"sec5 task; gains per T by the Remark 5.1 search over {duration:g} s, "
        f"errors over t >= {SEARCH_SETTLE if not quick else settle:g} s of "
        f"{final_duration:g} s" + (" (quick)" if quick else "")
    )
    fig = sweep_figure(rows, "Sampling-time sweep (lab): best reachable errors against T", note)
    save(fig, fig_dir, "sweep", svg=svg)
    fig2 = _series_figure(rows, note)
    save(fig2, fig_dir, "sweep_traces", svg=svg)
    plain = [{k: v for k, v in r.items() if k not in ("gains_obj", "series")} for r in rows]
    (out / "sweep.json").write_text(json.dumps(plain, indent=2) + "\n")
    with open(out / "sweep.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(plain[0]))
        w.writeheader()
        w.writerows(plain)
    wall = time.perf_counter() - start
    return SweepResult(
        rows,
        out,
        fig_dir / "sweep.png",
        wall,
        quick,
        duration,
        final_duration,
        sum(len(v) for v in tried.values()) + len(periods),
        workers,
    )


def _series_figure(rows: list[dict[str, Any]], note: str) -> Any:
    """|Delta lambda| and |Delta p| against t of the chosen gains at each T (log y)."""
    from sim.study.figures import DIVERGED_COLOR, _new_figure

    fig, axes = _new_figure(2, 1, (9.0, 6.4), sharex=True)
    ax_f, ax_p = axes[0][0], axes[1][0]
    for i, r in enumerate(rows):
        s = r.get("series")
        if not s:
            continue
        lab = f"T = {r['T'] * 1e3:g} ms" + (
            f" (diverged at t = {r['diverged_at']:.2f} s)" if r["diverged_at"] is not None else ""
        )
        ax_f.plot(s["t"], np.maximum(s["force"], 1e-4), lw=0.8, color=f"C{i}", label=lab)
        ax_p.plot(s["t"], np.maximum(s["position"] * 1e3, 1e-5), lw=0.8, color=f"C{i}")
        if r["diverged_at"] is not None:
            for ax in (ax_f, ax_p):
                ax.axvline(r["diverged_at"], color=DIVERGED_COLOR, lw=0.8, ls=":")
    for ax in (ax_f, ax_p):
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    ax_f.set_ylim(bottom=1e-3)
    ax_p.set_ylim(bottom=1e-2)
    ax_f.set_ylabel(r"$|\Delta\lambda|$ [N]")
    ax_p.set_ylabel(r"$|\Delta p|$ [mm]")
    ax_p.set_xlabel("t [s]")
    ax_f.legend(loc="upper right", fontsize=7)
    fig.suptitle(
        f"Sampling-time sweep (lab): errors of the chosen gains at each T\n{note}", fontsize=10
    )
    return fig


def sweep_markdown(sw: SweepResult, figure_prefix: str = "") -> str:
    """The report's section on the sweep: the rule, a table per T, the figures."""
    passes = "one pass" if sw.quick else "two passes"
    lines = [
        "## Sampling-time sweep",
        "",
        "Section 5's sphere task at each sampling time T, gains per T by Remark 5.1's order as a "
        "greedy search (`sim/study/sweep.py`): start from Section 5's gains with kd = Lambda_z = "
        "min(5000, 0.5/T), Lambda_x = min(11000, 1.1/T) and the integral gains zero (and, as a "
        "second start, the printed Section 4.1 gains with the integral gains zero), then tune "
        "(1) kd and Lambda_z, (2) Lambda_x, (3) xi1 and xi2, (4) Kp, (5) the integral gains "
        f"K_gamma, K_beta, keeping the best of each stage; {passes}. "
        f"Every candidate runs {sw.duration:g} s of the path; score over t >= "
        f"{QUICK_SETTLE if sw.quick else SEARCH_SETTLE:g} s: p90 |dp| / 1 mm + p90 |d lambda| / "
        f"1 N (p90: 90th percentile; a diverged run ranks below every finished one). The table "
        f"gives the chosen gains' errors over {sw.final_duration:g} s. {sw.n_runs} runs, "
        f"{sw.wall_time:.0f} s wall time on {sw.workers} processes.",
        "",
        "| T | status (whole path) | p90 \\|d lambda\\| | p90 \\|dp\\| | max \\|d lambda\\| | "
        "max \\|dp\\| | best p90 of any candidate (force / position) | candidates (diverged) | "
        "chosen gains |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sw.rows:
        st = (
            "finished" if r["status"] == "finished" else f"diverged at t = {r['diverged_at']:.2f} s"
        )
        lines.append(
            f"| {r['T'] * 1e3:g} ms | {st} | {_f(r['force_p90'])} N | "
            f"{_f(r['position_p90'] * 1e3)} mm | {_f(r['force_max'])} N | "
            f"{_f(r['position_max'] * 1e3)} mm | {_f(r['best_force_p90'])} N / "
            f"{_f(r['best_position_p90'] * 1e3)} mm | {r['candidates']} "
            f"({r['candidates_diverged']}) | {r['gains']} |"
        )
    lines += [
        "",
        f"![sweep]({figure_prefix}sweep.png)",
        "",
        f"![sweep traces]({figure_prefix}sweep_traces.png)",
    ]
    return "\n".join(lines)


def _f(v: float) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.3g}"


@dataclass(frozen=True)
class SweepPoint:
    """One value of a setting sweep: how its run ended ("finished" or "diverged", with the
    reason) and its metrics per window (sim.study.metrics.window_metrics, diverged included)."""

    value: float
    status: str
    reason: str
    metrics: dict[tuple[float, float], dict[str, float]]


def setting_sweep(
    settings: Any,
    setting: str,
    values: tuple[float, ...],
    seconds: float,
    windows: tuple[tuple[float, float], ...],
    progress: Callable[[float], None] | None = None,
) -> list[SweepPoint]:
    """Run `settings` (a RunSettings) with `setting` at each of `values` for `seconds` of
    simulated time, one after the other, and measure each over `windows`.

    progress(fraction done, 0..1) after each chunk of samples; an exception it raises stops the
    sweep (app.runs.jobs: a cancel or the wall-clock budget). A value sim refuses raises."""
    out: list[SweepPoint] = []
    n = len(values)
    for i, value in enumerate(values):
        s = with_overrides(settings, {setting: value, "duration": seconds})

        def step(done: int, total: int, i: int = i) -> None:
            if progress is not None:
                progress((i + done / max(total, 1)) / n)

        trace = run(s, controller=s.controller, progress=step)
        diverged = trace.status != "finished"
        reason = next(
            (str(e.detail.get("reason", "")) for e in trace.events if e.kind == trace.status), ""
        )
        metrics = {w: window_metrics(trace.data, w[0], w[1], diverged) for w in windows}
        out.append(SweepPoint(float(value), trace.status, reason, metrics))
        if progress is not None:
            progress((i + 1) / n)
    return out


__all__ = [
    "PERIODS",
    "STAGES",
    "SweepPoint",
    "SweepResult",
    "evaluate",
    "gain_overrides",
    "rule_gains",
    "run_sweep",
    "setting_sweep",
    "sweep_markdown",
]
