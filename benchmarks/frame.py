"""What one display frame costs the server: the CPU of showing a snapshot to one client.

    .venv/bin/python benchmarks/frame.py               # exp1 and sec5, 150 frames each
    .venv/bin/python benchmarks/frame.py --frames 300 --profile   # and where the time goes

A real lab (app.lab.viser_lab.Lab, in this process) and one client speaking viser's protocol
(tests/load/viser_client.py) on loopback. The client presses Play and the run plays at 1x
for a second; then its publisher thread is stopped and this script shows the latest
snapshots itself, one per 1/30 s as the publisher does, through the session's own
Publisher.show (scene and panel: every message viser sends). CPU is this thread's
(time.thread_time), so the worker's loop and viser's sending thread are not counted, but the
serialisation into viser's queue is. Issue 19 asks for at most 1 ms per frame.

Not a test: the machine's load moves these numbers; run it when it is quiet.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The repository, not benchmarks/, first on the path: benchmarks/profile.py would shadow the
# standard library's profile module, which cProfile imports.
sys.path[0] = str(ROOT)

import argparse  # noqa: E402
import asyncio  # noqa: E402
import cProfile  # noqa: E402
import pstats  # noqa: E402
import statistics  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

from app.lab.session import DISPLAY_HZ, Session  # noqa: E402
from app.lab.viser_lab import Lab  # noqa: E402
from tests.load.viser_client import LabClient  # noqa: E402


def _client_thread(url: str, stop: threading.Event, ready: threading.Event) -> threading.Thread:
    """A client on its own event loop: connects, presses Play, reads until told to stop."""

    async def main() -> None:
        client = LabClient(url, name="bench")
        await client.connect()
        await client.play()
        client.decode_every = 1000  # playing: count the frames, decode few (not the server's cost)
        ready.set()
        while not stop.is_set():
            await asyncio.sleep(0.1)
        await client.close()

    def run() -> None:
        try:
            asyncio.run(main())
        except Exception as exc:  # say why, then let the waiting thread time out
            print(f"the benchmark's client failed: {exc!r}", file=sys.stderr, flush=True)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _session(lab: Lab, timeout: float = 60.0) -> Session:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        sessions = lab.session_list()
        if sessions:
            return sessions[0]
        time.sleep(0.05)
    raise TimeoutError("no session started")


def measure(preset: str, frames: int, profile: bool) -> dict[str, float]:
    lab = Lab()
    stop, ready = threading.Event(), threading.Event()
    try:
        session = None
        thread = _client_thread(f"ws://127.0.0.1:{lab.port}/", stop, ready)
        session = _session(lab)
        if preset != "exp1":
            from app.lab import messages as m

            session.inbox.post(m.LoadPreset(preset))
            session.inbox.post(m.Play())
        if not ready.wait(90.0):
            raise TimeoutError("the client did not get to play")
        time.sleep(1.0)  # the run plays at 1x; the plots fill
        session.publisher.stop()
        period = 1.0 / DISPLAY_HZ
        cpu: list[float] = []
        profiler = cProfile.Profile() if profile else None
        seq = -1
        for _ in range(frames):
            snap = session.slot.latest()
            assert snap is not None
            if snap.seq == seq:  # the worker had not published a newer one: wait for it
                snap = session.slot.wait_newer(seq, timeout=1.0) or snap
            seq = snap.seq
            start = time.thread_time()
            if profiler is not None:
                profiler.enable()
            session.publisher.show(snap)
            if profiler is not None:
                profiler.disable()
            cpu.append(time.thread_time() - start)
            time.sleep(period)
        cpu.sort()
        result = {
            "frames": float(frames),
            "median_ms": 1e3 * statistics.median(cpu),
            "p90_ms": 1e3 * cpu[int(0.9 * (len(cpu) - 1))],
            "mean_ms": 1e3 * statistics.fmean(cpu),
        }
        if profiler is not None:
            print(f"--- {preset}: where a frame's time goes (cumulative, top 25)")
            pstats.Stats(profiler).sort_stats("cumulative").print_stats(25)
        return result
    finally:
        stop.set()
        lab.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--presets", default="exp1,sec5")
    parser.add_argument("--profile", action="store_true", help="print a profile of the frames")
    args = parser.parse_args()
    for preset in args.presets.split(","):
        r = measure(preset, args.frames, args.profile)
        print(
            f"{preset}: one frame to one client: median {r['median_ms']:.2f} ms CPU, "
            f"90th percentile {r['p90_ms']:.2f} ms, mean {r['mean_ms']:.2f} ms "
            f"({int(r['frames'])} frames)",
            flush=True,
        )


if __name__ == "__main__":
    main()
