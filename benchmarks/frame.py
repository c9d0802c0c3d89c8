"""What one display frame costs the server: the CPU of showing a snapshot to one client.

    .venv/bin/python benchmarks/frame.py               # exp1 and sec5, 150 frames each
    .venv/bin/python benchmarks/frame.py --profile     # and where the time goes (cumulative)
    .venv/bin/python benchmarks/frame.py --profile tottime   # by each function's own time
    .venv/bin/python benchmarks/frame.py --floor 1,22  # frames of 1 and of 22 positions only

A real lab (app.lab.viser_lab.Lab, in this process) and one client speaking viser's protocol
(tests/load/viser_client.py) in a process of its own, on loopback. The client presses Play;
the run plays at 1x while the snapshots its worker publishes are collected (the session's
publisher is stopped); then the run is paused and the collected snapshots are shown one per
1/30 s through the session's own Publisher.show (scene and panel), as the publisher does.

Three figures per frame: the publisher's thread (time.thread_time: building viser's
messages), the server's other threads (viser's event loop, which encodes, compresses and sends
them; the paused worker costs nothing) and the whole server process (time.process_time).
Issue 19 asks for at most 1 ms.

--floor K,...: instead of the lab's frames, frames of K scene positions each (one atomic block
one per 1/30 s, app.ui.send.set_position, the same lab and client): what viser's sending loop
costs for a frame whatever is in it, and what each message adds.

Environment: FRAME_CLOCK=cpu profiles by thread CPU time instead of the wall clock;
FRAME_VISER_STATS=FILE profiles viser's event-loop thread into FILE; FRAME_STATS=FILE keeps
the publisher's profile; FRAME_THREADS=1 prints each other thread's CPU a frame.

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
import cProfile  # noqa: E402
import os  # noqa: E402
import pstats  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

from app.lab import messages as m  # noqa: E402
from app.lab.session import DISPLAY_HZ, Session  # noqa: E402
from app.lab.snapshot import Snapshot  # noqa: E402
from app.lab.viser_lab import Lab  # noqa: E402
from app.ui.send import set_position  # noqa: E402

#: The client: connects, presses Play, then reads (decoding few frames) until stdin closes.
CLIENT = """
import asyncio, sys
from tests.load.viser_client import LabClient

async def main():
    client = LabClient(sys.argv[1], name="bench")
    await client.connect()
    await client.play()
    client.decode_every = 1000  # playing: count the frames, decode few (not the server's cost)
    print("playing", flush=True)
    await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)
    await client.close()

asyncio.run(main())
"""


def _session(lab: Lab, timeout: float = 60.0) -> Session:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        sessions = lab.session_list()
        if sessions:
            return sessions[0]
        time.sleep(0.05)
    raise TimeoutError("no session started")


def _collect(session: Session, count: int, timeout: float = 120.0) -> list[Snapshot]:
    """`count` successive snapshots of the playing run, as its worker publishes them."""
    out: list[Snapshot] = []
    seq = -1
    deadline = time.monotonic() + timeout
    while len(out) < count and time.monotonic() < deadline:
        snap = session.slot.wait_newer(seq, timeout=1.0)
        if snap is not None:
            seq = snap.seq
            out.append(snap)
    if len(out) < count:
        raise TimeoutError(f"only {len(out)} snapshots in {timeout} s")
    return out


def _client(lab: Lab) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", CLIENT, f"ws://127.0.0.1:{lab.port}/"],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )


def _close(client: subprocess.Popen[str], lab: Lab) -> None:
    if client.stdin is not None:
        client.stdin.close()
    try:
        client.wait(10.0)
    except subprocess.TimeoutExpired:
        client.kill()
    lab.stop()


def _started(lab: Lab, client: subprocess.Popen[str]) -> Session:
    """The client's session, its run playing, its publisher stopped."""
    session = _session(lab)
    if client.stdout is None or client.stdout.readline().strip() != "playing":
        raise RuntimeError("the benchmark's client did not get to play")
    session.publisher.stop()
    return session


def _other_clocks() -> list[int]:
    """The CPU clocks of the process's threads but this one (viser's event loop, ...)."""
    me = threading.current_thread()
    return [
        time.pthread_getcpuclockid(t.ident)
        for t in threading.enumerate()
        if t is not me and t.ident is not None
    ]


def floor(counts: list[int], frames: int) -> None:
    """Frames of k positions each (k in counts): viser's threads' and this thread's CPU."""
    lab = Lab()
    client = _client(lab)
    try:
        session = _started(lab, client)
        session.inbox.post(m.Pause())
        scene = session.scene.client
        nodes = [scene.scene.add_frame(f"/floor/{i}", show_axes=False) for i in range(max(counts))]
        time.sleep(1.0)
        clocks = _other_clocks()
        for k in counts:
            others, mine = sum(time.clock_gettime(c) for c in clocks), time.thread_time()
            for f in range(frames):
                with scene.atomic():
                    for i in range(k):
                        set_position(nodes[i], (0.001 * f, 0.0, float(i)))
                time.sleep(1.0 / DISPLAY_HZ)
            time.sleep(0.2)
            others = sum(time.clock_gettime(c) for c in clocks) - others
            mine = time.thread_time() - mine
            print(
                f"floor: frames of {k} position(s): {1e3 * others / frames:.3f} ms a frame in "
                f"viser's threads, {1e3 * mine / frames:.3f} ms in the sending thread "
                f"({frames} frames)",
                flush=True,
            )
    finally:
        _close(client, lab)


def measure(preset: str, frames: int, profile: str) -> dict[str, float]:
    lab = Lab()
    client = _client(lab)
    try:
        session = _started(lab, client)
        if preset != "exp1":
            session.inbox.post(m.LoadPreset(preset))
            session.inbox.post(m.Play())
        time.sleep(1.0)  # the run plays at 1x; the plots fill
        snaps = _collect(session, frames)
        session.inbox.post(m.Pause())
        time.sleep(0.5)
        period = 1.0 / DISPLAY_HZ
        thread_cpu: list[float] = []
        # FRAME_CLOCK=cpu: profile by each thread's CPU time (time.thread_time), not the wall
        # clock, which counts the waits (the event loop's in epoll, either thread's for the GIL)
        timer = time.thread_time if os.environ.get("FRAME_CLOCK") == "cpu" else None
        profiler = (cProfile.Profile(timer) if timer else cProfile.Profile()) if profile else None
        # viser's event loop (encoding and sending), profiled in its own thread: FRAME_VISER_STATS
        loop = lab.server._websock_server._background_event_loop
        viser_profiler = (
            (cProfile.Profile(timer) if timer else cProfile.Profile())
            if os.environ.get("FRAME_VISER_STATS")
            else None
        )
        if viser_profiler is not None and loop is not None:
            loop.call_soon_threadsafe(viser_profiler.enable)
        others = [
            t
            for t in threading.enumerate()
            if t is not threading.current_thread() and t.ident is not None
        ]
        clocks = [time.pthread_getcpuclockid(t.ident) for t in others]  # type: ignore[arg-type]
        others_start = [time.clock_gettime(c) for c in clocks]
        process_start = time.process_time()
        for snap in snaps:
            start = time.thread_time()
            if profiler is not None:
                profiler.enable()
            session.publisher.show(snap)
            if profiler is not None:
                profiler.disable()
            thread_cpu.append(time.thread_time() - start)
            time.sleep(period)
        time.sleep(0.2)  # viser's thread sends the last frame
        process_cpu = time.process_time() - process_start
        if viser_profiler is not None and loop is not None:
            done = threading.Event()
            loop.call_soon_threadsafe(lambda: (viser_profiler.disable(), done.set()))
            done.wait(5.0)
            viser_profiler.dump_stats(os.environ["FRAME_VISER_STATS"])
        others_each = [time.clock_gettime(c) - s for c, s in zip(clocks, others_start, strict=True)]
        others_cpu = sum(others_each)
        if os.environ.get("FRAME_THREADS"):  # each of the other threads' CPU per frame
            for t, cpu in sorted(zip(others, others_each, strict=True), key=lambda x: -x[1]):
                if cpu > 0.0:
                    print(f"  thread {t.name}: {1e3 * cpu / frames:.3f} ms a frame")
        result = {
            "frames": float(frames),
            "thread_ms": 1e3 * statistics.fmean(thread_cpu),
            "thread_median_ms": 1e3 * statistics.median(thread_cpu),
            "process_ms": 1e3 * process_cpu / frames,
            "others_ms": 1e3 * others_cpu / frames,
        }
        if profiler is not None:
            print(f"--- {preset}: where a frame's time goes (by {profile}, top 25)")
            pstats.Stats(profiler).sort_stats(profile).print_stats(25)
            if os.environ.get("FRAME_STATS"):  # for pstats' callers and callees
                profiler.dump_stats(os.environ["FRAME_STATS"])
        return result
    finally:
        _close(client, lab)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--presets", default="exp1,sec5")
    parser.add_argument(
        "--profile",
        nargs="?",
        const="cumulative",
        default="",
        help="print a profile of the frames, sorted by this pstats key (cumulative, tottime)",
    )
    parser.add_argument("--repeat", type=int, default=1, help="measure each preset this often")
    parser.add_argument(
        "--floor", default="", help="frames of K positions only (K,...), not the lab's frames"
    )
    args = parser.parse_args()
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}", flush=True)
    if args.floor:
        floor([int(k) for k in args.floor.split(",")], args.frames)
        return
    for preset in args.presets.split(","):
        for _ in range(args.repeat):
            r = measure(preset, args.frames, args.profile)
            print(
                f"{preset}: one frame to one client: {r['process_ms']:.2f} ms of the server "
                f"process's CPU, of which {r['thread_ms']:.2f} ms in the publisher "
                f"(median {r['thread_median_ms']:.2f} ms) and {r['others_ms']:.2f} ms in "
                f"viser's thread ({int(r['frames'])} frames)",
                flush=True,
            )


if __name__ == "__main__":
    main()
