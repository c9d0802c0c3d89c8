"""The `forcelab` command: the lab's entry point.

forcelab model                 print the A465 model summary (Appendix B)
forcelab run PRESET [...]      run a preset headless and write trace.csv and metrics.json
forcelab serve                 the live lab in the browser
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def _cmd_model(args: argparse.Namespace) -> int:
    from sim.robot import A465

    print(A465().summary())
    return 0


def parse_setting(text: str) -> tuple[str, object]:
    """NAME=VALUE of --set: a number, a comma-separated list of numbers, or a word."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--set takes NAME=VALUE, got {text!r}")
    name, raw = (part.strip() for part in text.split("=", 1))
    parts = [x.strip() for x in raw.strip("()[] ").split(",") if x.strip()]
    try:
        numbers = [float(x) for x in parts]
    except ValueError:
        return name, raw
    if not numbers:
        raise argparse.ArgumentTypeError(f"--set {name}= needs a value")
    return name, numbers[0] if len(numbers) == 1 else tuple(numbers)


def _cmd_run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from tqdm import tqdm

    from sim.experiments import PresetError, get_preset, with_overrides
    from sim.runner import metrics, run

    overrides = dict(args.set or [])
    try:
        preset = with_overrides(get_preset(args.preset), overrides)
    except (PresetError, ValueError) as exc:
        print(f"forcelab run: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bar = tqdm(
        total=preset.n_samples,
        unit="sample",
        desc=f"{preset.name} ({args.controller}, T = {preset.T * 1e3:g} ms)",
        disable=args.quiet,
    )

    def progress(done: int, total: int) -> None:
        bar.update(done - bar.n)

    try:
        trace = run(preset, controller=args.controller, progress=progress)
    finally:
        bar.close()
    trace.to_csv(out / "trace.csv")
    m = metrics(trace)
    (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    print(
        f"{preset.name}: max position error after {m['settle_time']:g} s "
        f"{m['max_position_error_settled'] * 1e3:.3f} mm, max orientation error "
        f"{m['max_orientation_error']:.4f} rad, final force error {m['final_force_error']:+.3f} N, "
        f"real-time factor {m['real_time_factor']:.2f}"
    )
    print(f"wrote {out / 'trace.csv'} and {out / 'metrics.json'}")
    for event in trace.events:
        if event.kind == "diverged":
            print(f"DIVERGED at t = {event.t:.4f} s: {event.detail['reason']}", file=sys.stderr)
            return 3
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="forcelab", description="ForceLab: model-free robot force control, live."
    )
    sub = parser.add_subparsers(dest="command")
    p_model = sub.add_parser("model", help="print the A465 model summary (Appendix B)")
    p_model.set_defaults(func=_cmd_model)
    p_run = sub.add_parser("run", help="run a preset headless, write trace.csv and metrics.json")
    p_run.add_argument("preset", help="exp1 .. exp5 or sec5")
    p_run.add_argument(
        "--set",
        action="append",
        type=parse_setting,
        metavar="NAME=VALUE",
        help="change a setting of the preset (a gain by the paper's name, T, duration, ...)",
    )
    p_run.add_argument(
        "--controller",
        default="paper",
        choices=("paper", "ref10", "quat2", "model_based"),
        help="the paper's control-observer (default) or a baseline",
    )
    p_run.add_argument("--out", required=True, help="directory for trace.csv and metrics.json")
    p_run.add_argument("--quiet", action="store_true", help="no progress bar")
    p_run.set_defaults(func=_cmd_run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 0
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
