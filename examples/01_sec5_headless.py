"""01 - Section 5 headless: the paper's simulation run from Python, and its measures.

What it shows: the whole of Section 5 (the sphere of eq. (47), T = 0.1 ms, the gains of
Section 5, the paper's friction of eqs. (50)-(51)) run by the one engine with no GUI, and the
measures the paper reports for it, computed from the recorded trace:

* the tracking error Delta x of eq. (12), position part (Fig. 19: it tends to zero);
* the force error Delta lambda = lambda - lambda_d (Fig. 21(b): "a small residual term of
  about 0.1 N" at the end, while lambda_d goes from 200 N to about 10 N, Fig. 21(a));
* the orientation error, the angle of dR_n = R_d^T R_n (Fig. 24: the identity throughout).

Fig. 21's numbers are in Section 5 of the paper (the text under Fig. 21); this lab's
measurement of them is tests/test_closed_loop.py and docs/reproduction.md (`forcelab reproduce`).

Run it:   .venv/bin/python examples/01_sec5_headless.py                 (8 s, a few seconds)
          .venv/bin/python examples/01_sec5_headless.py --duration 0.5  (a short run)
"""

from __future__ import annotations

import argparse

import numpy as np

from sim import get_preset, run, run_metrics


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=get_preset("sec5").duration,
                        help="simulated seconds (the paper's run: 8)")  # fmt: skip
    args = parser.parse_args(argv)

    trace = run("sec5", duration=args.duration)  # the preset as in the paper, shortened or not
    d = trace.data
    m = run_metrics(trace)
    t = d["t"]
    print(f"sec5: {len(t)} samples of T = {trace.T * 1e3:g} ms, {t[-1] + trace.T:g} s, "
          f"status {trace.status}")  # fmt: skip

    # Delta x of eq. (12): its first three entries are the position error [m]
    pos_err = np.linalg.norm(d["dx"][:, :3], axis=1) * 1e3  # [mm]
    # Delta lambda of eq. (15) [N]
    force_err = d["lambda"] - d["lambda_d"]
    last = t >= t[-1] - min(1.0, t[-1] / 2)  # the last second (or half of a short run)
    print(f"final position error: {pos_err[-1]:.4g} mm   (Fig. 19)")
    print(f"max position error in the last part: {pos_err[last].max():.4g} mm")
    print(f"final force error: {abs(force_err[-1]):.4g} N   (Fig. 21(b): about 0.1 N)")
    print(f"rms force error in the last part: {np.sqrt(np.mean(force_err[last] ** 2)):.4g} N")
    print(f"desired force: {d['lambda_d'][0]:.4g} N at t = 0, {d['lambda_d'][-1]:.4g} N at the "
          "end   (Fig. 21(a): 200 N to about 10 N over 8 s)")  # fmt: skip
    print(f"max orientation error: {m['max_orientation_error']:.4g} mrad   (Fig. 24)")
    print(f"computed at {m['real_time_factor']:.3g}x real time")


if __name__ == "__main__":
    main()
