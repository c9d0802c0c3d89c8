"""Run the plan, judge every claim in every column, draw the figures, write the report.

Every run is sim.engine.runner.run(preset, controller=..., progress=..., **overrides). A run
that diverges is a result (the runner returns its trace up to the divergence, status
"diverged"); an exception is a bug, and it stops the reproduction with its traceback.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Executor, as_completed
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sim.engine.runner import run
from sim.study.measure import divergence_reason, divergence_time
from sim.study.reproduce.baselines import BASELINE_CLAIMS
from sim.study.reproduce.claim import Claim, ClaimResult
from sim.study.reproduce.paper_figures import FigureFile, column_figures
from sim.study.reproduce.plan import Plan, RunSpec, make_plan
from sim.study.reproduce.report import write_report
from sim.study.reproduce.result import Reproduction, column_runs
from sim.study.reproduce.sampling import SAMPLING_CLAIM, judge_sampling
from sim.study.reproduce.section4 import SECTION4_CLAIMS
from sim.study.reproduce.section5 import SECTION5_CLAIMS

if TYPE_CHECKING:  # pragma: no cover
    from sim.engine.runner import Trace

Progress = Callable[[int, int, str], None]  # (done, total, what is running now)

#: Every claim judged on the runs of a column, in the report's order.
COLUMN_CLAIMS: tuple[Claim, ...] = SECTION4_CLAIMS + SECTION5_CLAIMS + BASELINE_CLAIMS
FIGURE_COST = 100  # samples of progress one figure is worth


def run_spec(spec: RunSpec, progress: Callable[[int, int], None] | None = None) -> Trace:
    """One run of the plan by sim.engine.runner.run."""
    return run(spec.preset_name, controller=spec.controller, progress=progress, **spec.overrides)


def judge_all(plan: Plan, traces: Mapping[str, Trace]) -> list[ClaimResult]:
    """Every claim of COLUMN_CLAIMS in every column of the plan."""
    out = []
    for col in plan.columns:
        runs = column_runs(plan, traces, col.key)
        out += [c.judge(runs) for c in COLUMN_CLAIMS]
    return out


def reproduce(
    out_dir: Path | str,
    quick: bool = False,
    progress: Progress | None = None,
    sweep: bool = True,
    svg: bool = True,
    workers: int = 2,
    sweep_progress: Progress | None = None,
    plan: Plan | None = None,
    executor: Executor | None = None,
) -> Reproduction:
    """Run the plan, judge the claims, draw the figures, write out_dir/report.md and
    out_dir/claims.json (and run the sampling-time sweep unless sweep=False).

    plan: make_plan(quick) unless given (a test may run a part of it). executor: where the runs
    run (e.g. a dask cluster, app.cluster.dask_executor), the plan's and the sweep's, all at
    once; by default the plan's runs one after the other here and the sweep's on `workers`
    local processes. The runs are the same either way.
    """
    start = time.perf_counter()
    out = Path(out_dir)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    plan = make_plan(quick) if plan is None else plan
    n_fig = 24 * len(plan.columns)
    total = sum(s.n_samples for s in plan.specs) + n_fig * FIGURE_COST
    done = 0
    traces: dict[str, Trace] = {}
    if executor is not None:  # every run at once; progress as each one ends
        futures = {executor.submit(run_spec, spec): spec for spec in plan.specs}
        for fut in as_completed(futures):
            spec = futures[fut]
            traces[spec.key] = fut.result()
            done += spec.n_samples
            if progress is not None:
                progress(done, total, spec.key)
    else:
        for spec in plan.specs:
            base = done

            def cb(k: int, n: int, _base: int = base, _key: str = spec.key) -> None:
                if progress is not None:
                    progress(_base + k, total, _key)

            traces[spec.key] = run_spec(spec, cb)
            done = base + spec.n_samples
            if progress is not None:
                progress(done, total, spec.key)

    def fig_cb(stem: str) -> None:
        nonlocal done
        done += FIGURE_COST
        if progress is not None:
            progress(min(done, total), total, stem)

    figures: list[FigureFile] = []
    q = " (quick run)" if quick else ""
    for col in plan.columns:
        runs = column_runs(plan, traces, col.key)
        figures += column_figures(runs, col.key, col.slug, fig_dir, f"{col.title}{q}", svg, fig_cb)

    results = judge_all(plan, traces)
    claims: tuple[Claim, ...] = COLUMN_CLAIMS
    sweep_rows = None
    sweep_md = None
    if sweep:
        from sim.study.sweep import run_sweep, sweep_markdown

        sw = run_sweep(
            out / "sweep",
            quick=quick,
            progress=sweep_progress,
            workers=workers,
            svg=svg,
            fig_dir=fig_dir,
            executor=executor,
        )
        sweep_rows = sw.rows
        sweep_md = sweep_markdown(sw, figure_prefix="figures/")
        results.append(judge_sampling(sweep_rows))
        claims += (SAMPLING_CLAIM,)
        figures.append(
            FigureFile(
                "sweep.png", "Sampling-time sweep", "best reachable errors against T", "sweep"
            )
        )

    res = Reproduction(
        out, out / "report.md", plan, traces, claims, results, figures, sweep_rows, 0.0, quick
    )
    res.wall_time = time.perf_counter() - start
    write_report(res, sweep_md)
    summary = {
        "quick": quick,
        "wall_time": res.wall_time,
        "columns": [c.key for c in plan.columns],
        "notes": list(plan.notes),
        "runs": {
            s.key: {
                "status": traces[s.key].status,
                "diverged_at": divergence_time(traces[s.key]),
                "reason": divergence_reason(traces[s.key]),
                "controller": s.controller,
                "overrides": {k: v for k, v in s.overrides.items()},
                "T": s.preset.T,
                "duration": s.preset.duration,
                "wall_time": traces[s.key].wall_time,
            }
            for s in plan.specs
        },
        "skipped": {c: dict(v) for c, v in plan.skipped.items()},
        "claims": [
            {
                "id": c.id,
                "section": c.section,
                "figure": c.figure,
                "paper": c.paper,
                "reading": c.reading,
                "function": c.name,
            }
            for c in claims
        ],
        "results": [r.as_dict() for r in results],
    }
    (out / "claims.json").write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    return res


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return str(o)


__all__ = ["COLUMN_CLAIMS", "Reproduction", "column_runs", "judge_all", "reproduce", "run_spec"]
