"""03 - A gain sweep: one gain of the controller varied, the paper's measures tabled.

What it shows: K_beta, the gain of the integral of the sliding variable s_1 in eq. (31),

    sigma = integral( K_beta s_1 + sign(s_1) ) dt,        x_r dot = ... - K_gamma sigma  (29)

swept on Experiment 1 (the 45-degree plane, T = 10 ms, the printed gains of Section 4.1 with
K_beta = diag{20 19 20 19 19 19}). sigma is the integral that carries the loads the
controller does not model (gravity, friction): with K_beta = 0 only the sign term feeds it;
a larger K_beta integrates s_1 faster. When this was written, the 10 s runs gave a largest
position error of 17 mm at K_beta = 0 and 9 mm at 20, with about the same force error. One
number sets every diagonal entry. Each run is `run(with_overrides(preset, {"k_beta": value}))`:
the gain set by its name in the one table of settings (sim.spec.SETTINGS), as
`forcelab run exp1 --set k_beta=10` would.

Run it:   .venv/bin/python examples/03_gain_sweep.py                  (10 s runs, a few seconds)
          .venv/bin/python examples/03_gain_sweep.py --duration 0.5   (short runs)
          .venv/bin/python examples/03_gain_sweep.py --gain k_eps --values 1,10,100
"""

from __future__ import annotations

import argparse

from sim import get_preset, run, run_metrics, with_overrides


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="exp1")
    parser.add_argument("--gain", default="k_beta", help="a gain of sim.spec.SETTINGS")
    parser.add_argument("--values", default="0,5,10,20,40", help="comma-separated values")
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds")
    args = parser.parse_args(argv)

    preset = get_preset(args.preset)
    duration = preset.duration if args.duration is None else args.duration
    printed = getattr(preset.gains, args.gain)
    print(f"{args.preset}: {args.gain} swept ({args.gain} of the preset: {printed}), "
          f"{duration:g} s each")  # fmt: skip
    print(f"{args.gain:>8} {'status':>9} {'rms |dl| N':>11} {'max |dl| N':>11} "
          f"{'final |dl| N':>12} {'max |dx| mm':>12} {'max orient mrad':>16}")  # fmt: skip
    for value in (float(v) for v in args.values.split(",")):
        trace = run(with_overrides(preset, {"duration": duration, args.gain: value}))
        m = run_metrics(trace)
        print(f"{value:8g} {trace.status:>9} {m['rms_force_error']:11.4g} "
              f"{m['max_force_error']:11.4g} {m['final_force_error']:12.4g} "
              f"{m['max_position_error']:12.4g} {m['max_orientation_error']:16.4g}")  # fmt: skip


if __name__ == "__main__":
    main()
