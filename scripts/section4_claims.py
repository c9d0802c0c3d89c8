"""The Section 4 claims in one column of the reproduction table, and nothing else.

    .venv/bin/python scripts/section4_claims.py          # plausible plant, printed gains
    .venv/bin/python scripts/section4_claims.py --plant printed --gains lab
    .venv/bin/python scripts/section4_claims.py --set sag=0.01 --json out.json

It makes the same runs as `forcelab reproduce` does for that column (sim.study.reproduce.plan,
full length, exp5_deep included), judges only SECTION4_CLAIMS on them, and prints each claim's
verdict and measured numbers. `--set NAME=VALUE` adds a setting to every run (a study, never a
preset: the presets stay as they are). About 3-4 minutes on one core.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from sim.study.reproduce.claim import HOLDS
from sim.study.reproduce.plan import Column, make_plan
from sim.study.reproduce.reproduction import run_spec
from sim.study.reproduce.result import column_runs
from sim.study.reproduce.section4 import SECTION4_CLAIMS, SECTION4_RUNS

RUNS = (*SECTION4_RUNS, "exp5_deep")


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--plant", default="plausible", choices=("printed", "plausible"))
    ap.add_argument("--gains", default="paper", choices=("paper", "lab"))
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--json", help="write the verdicts and values to this file")
    a = ap.parse_args(argv)
    extra = {k: _value(v) for k, v in (s.split("=", 1) for s in a.set)}
    col = Column(a.plant, a.gains)
    plan = make_plan(quick=False, columns=(col,))
    traces = {}
    for spec in plan.specs:
        if spec.name not in RUNS:
            continue
        if extra:
            spec = type(spec)(
                spec.column, spec.name, spec.preset_name, spec.controller,
                {**spec.overrides, **extra}, spec.label, spec.preset,
            )  # fmt: skip
        t0 = time.perf_counter()
        traces[spec.key] = run_spec(spec)
        tr = traces[spec.key]
        print(f"# {spec.key} {tr.status} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    runs = column_runs(plan, traces, col.key)
    results = [c.judge(runs) for c in SECTION4_CLAIMS]
    held = sum(r.verdict == HOLDS for r in results)
    label = f"{col.key}" + "".join(f" {s}" for s in a.set)
    print(f"## Section 4 claims, {label}: {held} of {len(results)} hold")
    for r in results:
        print(f"{r.id:6s} {r.verdict:8s} {r.measured}")
        if r.verdict != HOLDS:
            print(f"{'':15s}{r.why}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"column": label, "results": [r.as_dict() for r in results]}, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
