"""What a lecture's frames cost the server: the shared scene drawn once, the viewers' panels.

    .venv/bin/python benchmarks/lecture.py                  # 30 viewers, 20 s of exp1 at 1x
    .venv/bin/python benchmarks/lecture.py --viewers 100 --seconds 30

A real lab in lecture mode (app.lab.viser_lab.Lab, in this process) and `--viewers` clients
speaking viser's protocol (tests/browser/raw_client.RawClient: frames received and counted,
not decoded) in a process of their own, on loopback. The shared run plays (the teacher's Play
posted to its inbox). Reported, CPU by each thread's own clock (the wall time of a frame
includes waiting for the GIL among 200 threads): the lecture publisher's per frame (one build
of the server's scene, app.lab.session.LecturePublisher), a viewer publisher's per frame (its
panel alone: the status and the charts; its scene is the server's), viser's event-loop thread
(it encodes and sends), the broadcast windows encoded and the ones sent from the cache
(app.ui.broadcast), the server process's CPU and the shared run's real-time factor.

Not a test: the machine's load moves these numbers; give the load average with them.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # the repository first (as benchmarks/frame.py)

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

from app.lab import messages as m  # noqa: E402
from app.lab.viser_lab import Lab  # noqa: E402
from app.runs.jobs import RunExecutor  # noqa: E402
from app.runs.store import RunStore  # noqa: E402
from app.ui import broadcast  # noqa: E402

CLIENTS = """
import sys, time
sys.path[0] = {root!r}
from tests.browser.raw_client import RawClient
clients = []
for _ in range({n}):
    clients.append(RawClient("ws://127.0.0.1:{port}"))
    time.sleep(0.05)
print("connected", flush=True)
sys.stdin.readline()
print(sum(c.frames for c in clients) / len(clients), flush=True)
for c in clients:
    c.close()
"""


def thread_cpu(thread: threading.Thread | None) -> float:
    """CPU seconds of a running thread (its own clock: not the time it waited for the GIL)."""
    if thread is None or thread.native_id is None:
        return 0.0
    try:
        return time.clock_gettime(time.pthread_getcpuclockid(thread.ident or 0))
    except (OSError, OverflowError):
        return 0.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--viewers", type=int, default=30)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--switch", type=float, default=None, help="sys.setswitchinterval [s]")
    args = ap.parse_args()
    if args.switch is not None:
        sys.setswitchinterval(args.switch)
    with tempfile.TemporaryDirectory() as tmp:
        lab = Lab(RunExecutor(RunStore(Path(tmp))), lecture=True, teacher_token="bench")
        lecture = lab.lecture
        assert lecture is not None and lecture.publisher is not None
        code = CLIENTS.format(root=str(ROOT), n=args.viewers, port=lab.port)
        proc = subprocess.Popen(
            [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        assert proc.stdin is not None and proc.stdout is not None
        proc.stdout.readline()
        while lab.session_count < args.viewers:
            time.sleep(0.1)
        lecture.loop.inbox.post(m.Play())
        time.sleep(3.0)  # warm-up
        sessions = lab.session_list()
        pub = lecture.publisher
        loop_thread = getattr(lab.server._websock_server, "_server_thread", None)  # viser's
        before = [(s.publisher.frames, thread_cpu(s.publisher)) for s in sessions]
        lec_cpu0 = thread_cpu(pub)
        loop_cpu0 = thread_cpu(loop_thread)
        lec0 = (pub.frames, pub.show_time)
        enc0 = (broadcast.COUNTS.broadcast, broadcast.COUNTS.reused, broadcast.COUNTS.encoded)
        cpu0, wall0 = time.process_time(), time.monotonic()
        sim0 = lecture.loop.latest()
        end = time.monotonic() + args.seconds
        rates = []
        while time.monotonic() < end:
            time.sleep(1.0)
            snap = lecture.loop.latest()
            if snap is not None and snap.status == "finished":
                lecture.loop.inbox.post(m.Reset())
                lecture.loop.inbox.post(m.Play())
            if snap is not None and snap.rate is not None and snap.status == "playing":
                rates.append(snap.rate)
        wall = time.monotonic() - wall0
        cpu = time.process_time() - cpu0
        per_viewer = [
            (thread_cpu(s.publisher) - t) / max(1, s.publisher.frames - f)
            for s, (f, t) in zip(sessions, before, strict=True)
        ]
        viewer_fps = [
            (s.publisher.frames - f) / wall for s, (f, _) in zip(sessions, before, strict=True)
        ]
        out = {
            "viewers": args.viewers,
            "seconds": round(wall, 1),
            "load_average": os.getloadavg(),
            "lecture_frames_per_s": round((pub.frames - lec0[0]) / wall, 1),
            "lecture_ms_per_frame_wall": round(
                1e3 * (pub.show_time - lec0[1]) / max(1, pub.frames - lec0[0]), 2
            ),
            "lecture_cpu_ms_per_frame": round(
                1e3 * (thread_cpu(pub) - lec_cpu0) / max(1, pub.frames - lec0[0]), 2
            ),
            "event_loop_cpu_percent": None
            if loop_thread is None
            else round(100.0 * (thread_cpu(loop_thread) - loop_cpu0) / wall, 1),
            "viewer_panel_frames_per_s": round(statistics.median(viewer_fps), 2),
            "viewer_cpu_ms_per_frame_median": round(1e3 * statistics.median(per_viewer), 2),
            "broadcast_windows_encoded": broadcast.COUNTS.broadcast - enc0[0],
            "broadcast_windows_reused": broadcast.COUNTS.reused - enc0[1],
            "client_windows_encoded": broadcast.COUNTS.encoded
            - enc0[2]
            - (broadcast.COUNTS.broadcast - enc0[0]),
            "server_cpu_percent": round(100.0 * cpu / wall, 1),
            "real_time_factor_median": round(statistics.median(rates), 3) if rates else None,
            "t_start": None if sim0 is None else round(sim0.t, 2),
        }
        proc.stdin.write("\n")
        proc.stdin.flush()
        out["client_frames_received_mean"] = float(proc.stdout.readline())
        proc.wait(30)
        lab.stop()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
