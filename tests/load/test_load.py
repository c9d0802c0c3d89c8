"""Load on the real server (loopback only, bounded in time): many lab clients at once.

Each client is tests/load/viser_client.LabClient, viser's protocol spoken over the relay at
ws://127.0.0.1:PORT/lab as a browser tab speaks it (camera message, frames, button clicks),
without rendering. Sandbox mode: every client has its own session, chooses its preset in the
panel's Preset dropdown (issue 19's mix, `preset_mix`: one client sec5, the others exp1..exp5
in turn; GET /api/live must list that mix) and presses Play (and again whenever the run has
finished, as a student would). Measured while it runs, every
SAMPLE_EVERY seconds: each session's real-time factor and simulated time (GET /api/live), the
frames each client received, the server process's CPU (utime + stime from /proc/PID/stat) and
memory (VmRSS) and threads (/proc/PID/status). Then every client closes: the sessions, their
worker threads and their memory must go.

The default suite runs a short version (SHORT_CLIENTS for SHORT_SECONDS); `-m load` runs the
full ones (LOAD_CLIENTS sandbox clients, LECTURE_VIEWERS lecture viewers, LOAD_SECONDS each;
$FORCELAB_LOAD_SECONDS overrides). Figures go to tmp/artifacts/load-*.json and are printed.
Nothing here asserts a speed: the figures are reported (docs/reliability.md), the assertions
are about sessions working, frames arriving, limits holding and resources coming back.
"""

from __future__ import annotations

import asyncio
import collections
import json
import os
import statistics
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from app.cli import LAB_PROCESSES_PER_CORE
from tests.load.viser_client import LabClient
from tests.serving import ROOT, TEST_TEACHER_TOKEN, server_process

ARTIFACTS = Path(os.environ.get("FORCELAB_ARTIFACTS", ROOT / "tmp" / "artifacts"))
SHORT_CLIENTS, SHORT_SECONDS = 5, 15.0
LOAD_CLIENTS, LECTURE_VIEWERS = 30, 100
LOAD_SECONDS = float(os.environ.get("FORCELAB_LOAD_SECONDS", "600"))
#: `serve --lab-processes` of the sandbox runs ($FORCELAB_LOAD_LAB_PROCESSES; default: the
#: server's own default, one per core). The figures count the server and its lab processes.
LAB_PROCESSES = os.environ.get(
    "FORCELAB_LOAD_LAB_PROCESSES", str(LAB_PROCESSES_PER_CORE * (os.cpu_count() or 1))
)
SAMPLE_EVERY = 5.0  # [s]
#: viser runs sync callbacks on a ThreadPoolExecutor(max_workers=32): idle pool threads stay.
VISER_POOL_THREADS = 32
#: asyncio's default executor of viser's event loop (run_in_executor(None, ...)): at most
#: min(32, cores + 4) threads, idle ones stay; and the process's display thread
#: (app.lab.display), started with the first session. Seen after 100 viewers closed: 32 + 6 +
#: 1 beside the server's own (py-spy dump, 25 December 2026).
PROCESS_POOL_THREADS = VISER_POOL_THREADS + min(32, (os.cpu_count() or 1) + 4) + 1
#: Issue 19's classroom: the clients cycle through the paper's five experiments, one plays sec5.
CYCLED, ONE_OF = ("exp1", "exp2", "exp3", "exp4", "exp5"), "sec5"
CONNECT_PER_S = 5.0  # clients opened per second (a lecture hall's tabs do not open at once)
#: The lecture's teacher token: the one GET /api/live is asked with (tests.serving.TEACHER_HEADERS).
TEACHER_TOKEN = TEST_TEACHER_TOKEN


# --- the server process, read from /proc ------------------------------------------------------
def process_tree(pid: int) -> list[int]:
    """`pid` and its descendants (the server and its lab processes, app.lab.pool)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return out


def proc_stats(pid: int) -> dict[str, float]:
    """CPU seconds (user + system), resident memory [MB] and threads of a process and its
    descendants (the lab processes of `serve --lab-processes N`), summed."""
    ticks = os.sysconf("SC_CLK_TCK")
    total = {"cpu_s": 0.0, "rss_mb": 0.0, "threads": 0.0, "processes": 0.0}
    for p in process_tree(pid):
        try:
            with open(f"/proc/{p}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            status = Path(f"/proc/{p}/status").read_text().splitlines()
        except OSError:
            continue  # ended meanwhile
        values = {line.split(":")[0]: line.split(":")[1].split() for line in status if ":" in line}
        total["cpu_s"] += (int(fields[11]) + int(fields[12])) / ticks  # utime, stime (14, 15)
        total["rss_mb"] += int(values["VmRSS"][0]) / 1024.0
        total["threads"] += float(values["Threads"][0])
        total["processes"] += 1
    return total


def get_json(url: str) -> Any:
    from tests.serving import TEACHER_HEADERS  # GET /api/live in detail: the teacher's

    request = urllib.request.Request(url, headers=TEACHER_HEADERS)
    with urllib.request.urlopen(request, timeout=30) as response:
        return json.loads(response.read())


def load_average() -> str:
    return Path("/proc/loadavg").read_text().split(" ", 3)[:3].__str__()


def preset_mix(n: int) -> list[str]:
    """The preset of each of n sandbox clients: the first sec5, the rest exp1..exp5 in turn."""
    return [ONE_OF, *(CYCLED[i % len(CYCLED)] for i in range(n - 1))][:n]


@dataclass
class Figures:
    """What a load run measured."""

    mode: str
    clients: int
    seconds: float
    samples: list[dict[str, Any]] = field(default_factory=list)
    baseline: dict[str, float] = field(default_factory=dict)
    after_close: dict[str, float] = field(default_factory=dict)
    load_before: str = ""
    load_after: str = ""
    refused: int = 0
    restarts: int = 0  # Play pressed again after a run finished
    frames_during: list[int] = field(default_factory=list)  # per client, while measured
    lab_processes: int = 0  # serve --lab-processes (0: the lab in the server's process)
    client_cpu_percent: float | None = None  # the load clients' process while measured
    mix: dict[str, int] = field(default_factory=dict)  # preset -> clients (sandbox)

    def summary(self) -> dict[str, Any]:
        s = self.samples
        steady = s[len(s) // 3 :] or s  # after start-up
        rtf = [r for x in steady for r in x["rtf"] if r is not None]
        by_preset: dict[str, list[float]] = {}
        for x in steady:
            for name, r in x.get("rtf_by_preset", {}).items():
                by_preset.setdefault(name, []).extend(r)
        fps = [f for x in steady for f in x["fps"]]
        return {
            "mode": self.mode,
            "lab_processes": self.lab_processes,
            "clients": self.clients,
            "mix": self.mix,
            "seconds": self.seconds,
            "load_average_before": self.load_before,
            "load_average_after": self.load_after,
            "sessions_max": max((x["sessions"] for x in s), default=0),
            "rtf_median": statistics.median(rtf) if rtf else None,
            "rtf_min": min(rtf) if rtf else None,
            "rtf_p10": sorted(rtf)[len(rtf) // 10] if rtf else None,
            "rtf_by_preset": {
                name: {
                    "median": statistics.median(r),
                    "p10": sorted(r)[len(r) // 10],
                    "min": min(r),
                    "n": len(r),
                }
                for name, r in sorted(by_preset.items())
                if r
            },
            "fps_per_client_median": statistics.median(fps) if fps else None,
            "fps_per_client_min": min(fps) if fps else None,
            "cpu_percent_median": statistics.median(x["cpu_percent"] for x in steady)
            if steady
            else None,
            "rss_mb_start": s[0]["rss_mb"] if s else None,
            "rss_mb_after_warmup": steady[0]["rss_mb"] if steady else None,
            "rss_mb_end": s[-1]["rss_mb"] if s else None,
            "rss_mb_max": max((x["rss_mb"] for x in s), default=None),
            "threads_running": s[-1]["threads"] if s else None,
            "baseline": self.baseline,
            "after_close": self.after_close,
            "refused": self.refused,
            "client_cpu_percent": self.client_cpu_percent,
            "restarts": self.restarts,
            "frames_per_client_min": min(self.frames_during, default=0),
            "fps_per_client_mean": statistics.mean(self.frames_during) / self.seconds
            if self.frames_during
            else None,
        }


async def _open(ws_url: str, n: int, names: str) -> list[LabClient]:
    clients = []
    for i in range(n):
        c = LabClient(ws_url, name=f"{names}{i}")
        await c.connect()
        clients.append(c)
        await asyncio.sleep(1.0 / CONNECT_PER_S)
    return clients


async def _student(c: LabClient, stop: asyncio.Event, preset: str = "exp1") -> None:
    """Choose `preset` (the panel opens on exp1), play, and press Play again whenever the run
    has finished (or failed), as a student would. Every frame is decoded to read the panel's
    status (a browser decodes them too)."""
    await c.choose_preset(preset)
    await c.play()
    while not stop.is_set():
        await asyncio.sleep(0.5)
        if c.finished or "**failed**" in c.status:
            c.restarts += 1
            await c.play()


async def _measure(
    url: str, pid: int, clients: list[LabClient], seconds: float, fig: Figures
) -> None:
    loop = asyncio.get_running_loop()
    t0 = time.monotonic()
    last = proc_stats(pid)
    last_t = t0
    frames = [c.frames for c in clients]
    start_frames = list(frames)
    while time.monotonic() - t0 < seconds:
        await asyncio.sleep(min(SAMPLE_EVERY, max(0.0, seconds - (time.monotonic() - t0))))
        now = time.monotonic()
        st = proc_stats(pid)
        live = await loop.run_in_executor(None, get_json, f"{url}/api/live")
        dt = now - last_t
        by_preset: dict[str, list[float]] = {}
        for x in live:
            if x["status"] == "playing" and x["real_time_factor"] is not None:
                by_preset.setdefault(x["preset"], []).append(x["real_time_factor"])
        fig.samples.append(
            {
                "t": round(now - t0, 1),
                "sessions": len(live),
                "playing": sum(1 for x in live if x["status"] == "playing"),
                "rtf": [x["real_time_factor"] for x in live if x["status"] == "playing"],
                "rtf_by_preset": by_preset,
                "presets": sorted(x["preset"] for x in live),
                "sim_t": [round(x["t"], 2) for x in live],
                "fps": [(c.frames - f) / dt for c, f in zip(clients, frames, strict=True)],
                "cpu_percent": 100.0 * (st["cpu_s"] - last["cpu_s"]) / dt,
                "rss_mb": st["rss_mb"],
                "threads": st["threads"],
            }
        )
        frames = [c.frames for c in clients]
        last, last_t = st, now
    fig.frames_during = [c.frames - f for c, f in zip(clients, start_frames, strict=True)]


async def _wait_sessions(url: str, n: int, timeout: float = 60.0) -> int:
    loop = asyncio.get_running_loop()
    deadline = time.monotonic() + timeout
    while True:
        count = (await loop.run_in_executor(None, get_json, f"{url}/api/health"))["live_sessions"]
        if count == n or time.monotonic() > deadline:
            return int(count)
        await asyncio.sleep(0.5)


def sandbox_run(tmp: Path, n_clients: int, seconds: float, tag: str) -> dict[str, Any]:
    """n_clients students playing `preset_mix(n_clients)` for `seconds`; then all close."""
    fig = Figures("sandbox", n_clients, seconds, lab_processes=int(LAB_PROCESSES))
    with server_process(tmp, ("--lab-processes", LAB_PROCESSES)) as (url, proc):
        fig.load_before = load_average()
        fig.baseline = proc_stats(proc.pid)

        async def main() -> None:
            clients = await _open(url.replace("http://", "ws://") + "/lab", n_clients, "s")
            stop = asyncio.Event()
            mix = preset_mix(n_clients)
            students = [
                asyncio.create_task(_student(c, stop, p)) for c, p in zip(clients, mix, strict=True)
            ]
            await asyncio.wait_for(_wait_playing(clients), timeout=120.0 + 10.0 * n_clients)
            live = await asyncio.get_running_loop().run_in_executor(
                None, get_json, f"{url}/api/live"
            )
            assert sorted(x["preset"] for x in live) == sorted(mix), "the sessions run the mix"
            fig.mix = dict(sorted(collections.Counter(mix).items()))
            used = time.process_time()  # the load clients' own CPU (this process)
            await _measure(url, proc.pid, clients, seconds, fig)
            fig.client_cpu_percent = 100.0 * (time.process_time() - used) / seconds
            stop.set()
            await asyncio.gather(*students, return_exceptions=True)
            assert all(c.frames > 0 for c in clients)
            fig.restarts = sum(c.restarts for c in clients)
            await asyncio.gather(*(c.close() for c in clients))
            assert await _wait_sessions(url, 0) == 0, "closed tabs must free their sessions"

        asyncio.run(main())
        time.sleep(3.0)  # worker and publisher threads end; memory settles
        fig.after_close = proc_stats(proc.pid)
        fig.load_after = load_average()
    out = fig.summary()
    out["samples"] = fig.samples
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / f"load-{tag}.json").write_text(json.dumps(out, indent=1))
    print(json.dumps({k: v for k, v in out.items() if k != "samples"}, indent=1))
    return out


async def _wait_playing(clients: list[LabClient]) -> None:
    while not all(c.playing or c.finished for c in clients):
        await asyncio.sleep(0.5)


def _check_freed(out: dict[str, Any]) -> None:
    base, after = out["baseline"], out["after_close"]
    # every session's lesson thread has ended (its loop and its frames were turns of the
    # process's display thread, app.lab.display, not threads: the sessions' end is checked by
    # GET /api/health); the pools may stay (bounded), one set per process: the server's and
    # each lab process's
    pools = PROCESS_POOL_THREADS * max(1, int(base.get("processes", 1)))
    assert after["threads"] <= base["threads"] + pools + 2, (base, after)
    assert after["threads"] < out["threads_running"], out


# --- the default suite: the code path, short ----------------------------------------------------
def test_a_few_clients_play_and_closing_frees_their_sessions(tmp_path: Path) -> None:
    out = sandbox_run(tmp_path, SHORT_CLIENTS, SHORT_SECONDS, "short")
    assert out["sessions_max"] == SHORT_CLIENTS
    assert out["mix"] == {"exp1": 1, "exp2": 1, "exp3": 1, "exp4": 1, "sec5": 1}
    assert set(out["rtf_by_preset"]) <= set(out["mix"]) and out["rtf_by_preset"]
    assert out["frames_per_client_min"] > 0, "every client receives frames"
    assert max(max(x["sim_t"]) for x in out["samples"]) > 0.0  # the loops advanced
    _check_freed(out)


def test_beyond_max_sessions_a_client_is_told_the_lab_is_full(tmp_path: Path) -> None:
    limit = 2
    with server_process(tmp_path, env={"FORCELAB_MAX_SESSIONS": str(limit)}) as (url, _):

        async def main() -> None:
            clients = await _open(url.replace("http://", "ws://") + "/lab", limit, "s")
            for c in clients:
                await c.wait_for(lambda c: "Inject" in c.buttons)
            extra = LabClient(url.replace("http://", "ws://") + "/lab", name="extra")
            await extra.connect()
            await extra.wait_for(lambda c: any("lab is full" in m for m in c.markdown))
            assert f"The lab is full ({limit} sessions): try again later" in " ".join(
                extra.markdown
            )
            assert not extra.buttons, "a refused client gets no controls (and no loop)"
            assert await _wait_sessions(url, limit) == limit
            await clients[0].close()  # a place frees up: the next client gets a session
            assert await _wait_sessions(url, limit - 1) == limit - 1
            again = LabClient(url.replace("http://", "ws://") + "/lab", name="again")
            await again.connect()
            await again.wait_for(lambda c: "Inject" in c.buttons)
            for c in (*clients[1:], extra, again):
                await c.close()
            assert await _wait_sessions(url, 0) == 0

        asyncio.run(main())


# --- the long runs: -m load -----------------------------------------------------------------------
@pytest.mark.load
def test_sandbox_load_30_clients(tmp_path: Path) -> None:
    out = sandbox_run(tmp_path, LOAD_CLIENTS, LOAD_SECONDS, "sandbox")
    assert out["sessions_max"] == LOAD_CLIENTS
    assert out["mix"] == {"exp1": 6, "exp2": 6, "exp3": 6, "exp4": 6, "exp5": 5, "sec5": 1}
    assert out["frames_per_client_min"] > 0, "every client receives frames"
    # memory flat: after warm-up, the resident size grows by less than 15 %
    assert out["rss_mb_end"] < 1.15 * out["rss_mb_after_warmup"], out
    _check_freed(out)


@pytest.mark.load
def test_lecture_load_100_viewers(tmp_path: Path) -> None:
    fig = Figures("lecture", LECTURE_VIEWERS, LOAD_SECONDS)
    args = ("--lecture", "--teacher-token", TEACHER_TOKEN)
    with server_process(tmp_path, args) as (url, proc):
        fig.load_before = load_average()
        fig.baseline = proc_stats(proc.pid)

        async def main() -> None:
            ws = url.replace("http://", "ws://") + "/lab"
            teacher = LabClient(ws, name="teacher")
            await teacher.connect()
            await teacher.become_teacher(TEACHER_TOKEN)
            viewers = await _open(ws, LECTURE_VIEWERS, "v")
            for v in viewers:
                v.decode_every = 30
            # The teacher plays, and plays again whenever the run has finished (exp1: 10 s).
            stop = asyncio.Event()
            lecturer = asyncio.create_task(_student(teacher, stop))
            await asyncio.wait_for(_wait_playing([teacher]), timeout=120.0)
            used = time.process_time()  # the load clients' own CPU (this process)
            await _measure(url, proc.pid, [teacher, *viewers], LOAD_SECONDS, fig)
            fig.client_cpu_percent = 100.0 * (time.process_time() - used) / LOAD_SECONDS
            stop.set()
            await asyncio.gather(lecturer, return_exceptions=True)
            fig.restarts = teacher.restarts
            assert all(v.frames > 0 for v in viewers)
            await asyncio.gather(*(c.close() for c in (teacher, *viewers)))

        asyncio.run(main())
        time.sleep(3.0)
        fig.after_close = proc_stats(proc.pid)
        fig.load_after = load_average()
    out = fig.summary()
    out["samples"] = fig.samples
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "load-lecture.json").write_text(json.dumps(out, indent=1))
    print(json.dumps({k: v for k, v in out.items() if k != "samples"}, indent=1))
    assert out["rss_mb_end"] < 1.15 * out["rss_mb_after_warmup"], out
    _check_freed(out)
