"""What a controller of one's own costs per sample (sim.control.user, app.controllers):

    .venv/bin/python benchmarks/user_controller.py      # about a minute

For exp1 (T = 10 ms) and sec5 (T = 0.1 ms): microseconds per closed-loop sample of the compiled
controller, of a Python controller in the engine's process (LocalController), and through the
sandbox (a process of its own, one pipe round trip per sample); each with the worked answer
(lessons/controllers/paper.py, eqs. 12-45 in numpy) and with a controller that returns zeros
(the cost of the interface alone). Real-time factor = T / time per sample: the live lab holds
1x while it is above 1. Each figure is the fastest of `--repeat` runs (the machine is shared).
Then the live lab itself: one session playing exp1 at 1x with the sandboxed answer for `--wall`
seconds (the worker and pacer of app.lab, a consumer of its snapshots as benchmarks/live.py).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.controllers.sandbox import Sandbox  # noqa: E402
from sim import run  # noqa: E402
from sim.control.user import LocalController, load_controller, source_of  # noqa: E402

PAPER = ROOT / "lessons" / "controllers" / "paper.py"
ZERO = ROOT / "tests" / "user_controllers" / "broken.py"


def per_sample(preset: str, duration: float, make, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        c = make()
        t0 = time.perf_counter()
        trace = run(preset, controller=c, duration=duration)
        best = min(best, (time.perf_counter() - t0) / len(trace))
        if hasattr(c, "close"):
            c.close()
    return best


def live_1x(wall: float) -> str:
    """exp1 played at 1x in the live lab with the sandboxed answer: simulated s per wall s."""
    from app.lab import messages as m
    from app.lab.live import LiveRun
    from app.lab.snapshot import SnapshotSlot
    from app.lab.worker import Worker
    from benchmarks.live import Consumer

    box = Sandbox(source_of(PAPER, "Paper"))
    live = LiveRun("exp1", controllers=lambda name: box)
    live.change({"controller": box.name})
    live.advance(1)  # the sandbox started before the clock
    inbox, slot = m.Inbox(), SnapshotSlot()
    worker, consumer = Worker(live, inbox, slot, speed=1.0), Consumer(slot)
    worker.start()
    consumer.start()
    t0, w0 = live.t, time.perf_counter()
    inbox.post(m.Play())
    time.sleep(wall)
    t1, w1 = live.t, time.perf_counter()
    inbox.post(m.Pause())
    consumer.stop()
    worker.stop()
    box.close()
    return (
        f"live exp1 at 1x with the sandboxed answer: {(t1 - t0) / (w1 - w0):.3f} simulated s per "
        f"wall s over {w1 - w0:.1f} s ({worker.status}, {worker.pacer.resyncs} resyncs, "
        f"{consumer.frames / (w1 - w0):.1f} snapshots/s)"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--wall", type=float, default=8.0)
    ap.add_argument("--live-only", action="store_true")
    args = ap.parse_args()
    if args.live_only:
        print(live_1x(args.wall))
        return
    for preset, T, duration in (("exp1", 0.01, 2.0), ("sec5", 1e-4, 0.2)):
        run(preset, duration=duration)  # warm
        rows = [("compiled paper", lambda: "paper")]
        for label, path, cls in (("answer", PAPER, "Paper"), ("zeros", ZERO, "Zero")):
            src = source_of(path, cls)
            rows.append(
                (f"in-process {label}", lambda s=src: LocalController(load_controller(s), s.name))
            )
            box = Sandbox(src)  # one process for every repeat: its start is not a sample's cost
            box.close = lambda: None  # type: ignore[method-assign]
            rows.append((f"sandbox {label}", lambda b=box: b))
        print(f"{preset} (T = {T * 1e3:g} ms, {duration:g} s)")
        for label, make in rows:
            us = per_sample(preset, duration, make, args.repeat) * 1e6
            print(f"  {label:22s} {us:9.1f} us/sample   real-time factor {T / (us * 1e-6):8.2f}")
    print(live_1x(args.wall))


if __name__ == "__main__":
    main()
