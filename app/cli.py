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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="forcelab", description="ForceLab: model-free robot force control, live."
    )
    sub = parser.add_subparsers(dest="command")
    p_model = sub.add_parser("model", help="print the A465 model summary (Appendix B)")
    p_model.set_defaults(func=_cmd_model)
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
