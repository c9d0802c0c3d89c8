"""02 - Friction injected mid-run: a run is its settings at t = 0 plus a timeline of changes.

What it shows: Experiment 1 (the 45-degree plane, unpolished surface and finger: this lab
models its contact with LuGre friction, mu_c = 0.47) where, half-way, the contact turns into
plain Coulomb friction with mu = 0.3: a sign law with no bristle dynamics, so the friction
force jumps to mu lambda as soon as the tool slides. The run is described by the run model
of sim/spec.py:

    initial = get_preset("exp1")                      # RunSettings at t = 0
    later = with_overrides(initial, {"friction": "coulomb", "mu": 0.3})
    timeline = Timeline(initial).then(t_change, later)   # Change(t, the fields that changed)
    timeline.settings_at(t)                           # what was in force at t

and `run_timeline` follows that timeline on the one engine: it runs up to the change, takes
the new settings (Engine.apply: from the next sample on, no restart) and goes on. The
controller is not told: it knows no friction model (Section 3). It prints the force and
position errors before and after the change: the model-free controller keeps the force error
small on the new surface.

Run it:   .venv/bin/python examples/02_friction_mid_run.py                 (10 s of exp1)
          .venv/bin/python examples/02_friction_mid_run.py --duration 0.5  (a short run)
"""

from __future__ import annotations

import argparse
import math

from sim import Timeline, get_preset, run_timeline, with_overrides
from sim.study.metrics import window_metrics


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=get_preset("exp1").duration,
                        help="simulated seconds (exp1: 10); the change comes half-way")  # fmt: skip
    parser.add_argument("--mu", type=float, default=0.3, help="Coulomb's mu after the change")
    args = parser.parse_args(argv)

    initial = with_overrides(get_preset("exp1"), {"duration": args.duration})
    t_change = round(args.duration / 2 / initial.T) * initial.T  # on a sample
    later = with_overrides(initial, {"friction": "coulomb", "mu": args.mu})
    timeline = Timeline(initial).then(t_change, later)
    for t, changed in timeline.shown():
        print(f"t = {t:g} s: " + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in changed.items()))
    print(
        f"in force at t = 0: {timeline.settings_at(0.0).friction.name}; "
        f"at t = {t_change:g} s: {timeline.settings_at(t_change).friction.name}"
    )

    trace = run_timeline(timeline)  # the one engine: Engine.apply at the change's sample
    data, diverged = trace.data, trace.status == "diverged"
    if diverged:
        print(f"diverged: {trace.events[-1].detail['reason']}")
    # the same span before and after the change, skipping the first tenth after t = 0
    span = min(t_change - 0.1 * args.duration, args.duration - t_change)
    windows = {"before": (t_change - span, t_change), "after": (t_change, t_change + span)}
    print(f"{'window':8} {'t from':>7} {'t to':>7} {'rms force err':>14} {'max force err':>14} "
          f"{'rms pos err':>12} {'mean |f_f|':>11}")  # fmt: skip
    for name, (a, b) in windows.items():
        w = window_metrics(data, a, b, diverged)
        print(f"{name:8} {a:7.3f} {b:7.3f} {w['rms_force_error']:12.4g} N "
              f"{w['max_force_error']:12.4g} N {w['rms_position_error']:9.4g} mm "
              f"{w['mean_friction_force']:8.4g} N")  # fmt: skip
        assert math.isfinite(w["rms_force_error"])


if __name__ == "__main__":
    main()
