"""`forcelab serve --lab-processes 2` (app.lab.pool): sessions in two lab processes behind the
one port. Real servers, real processes, real websockets (tests/load/viser_client.py speaks
viser's protocol through the relay, as a browser's tab does).

Every test here but the first starts a server with two lab processes (20 to 60 s on a busy
machine): slow.
"""

from __future__ import annotations

import asyncio
import http.cookiejar
import json
import os
import signal
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.lab.pool import SESSION_STRIDE
from tests.load.test_load import process_tree
from tests.load.viser_client import LabClient
from tests.serving import ROOT, TEACHER_HEADERS, server_process

TWO = ("--lab-processes", "2")


def test_lab_processes_default_to_the_cores_in_sandbox_mode_and_one_in_a_lecture() -> None:
    from app.cli import _lab_processes, build_parser

    def parse(*args: str) -> int:
        return _lab_processes(build_parser().parse_args(["serve", *args]))

    assert parse() == max(1, os.cpu_count() or 1)
    assert parse("--lab-processes", "3") == 3
    assert parse("--lab-processes", "0") == 0
    assert parse("--lecture") == 1
    assert parse("--lecture", "--lab-processes", "1") == 1
    with pytest.raises(SystemExit, match="a --lecture runs in one process"):
        parse("--lecture", "--lab-processes", "2")


def get_json(url: str, headers: dict[str, str] | None = None) -> Any:
    request = urllib.request.Request(url, headers=headers or TEACHER_HEADERS)
    with urllib.request.urlopen(request, timeout=30) as response:
        return json.loads(response.read())


def new_cookie(url: str) -> str:
    """A fresh identity: the Cookie header of what the server set on a first visit."""
    jar = http.cookiejar.CookieJar()
    opener = urllib.request.build_opener(urllib.request.HTTPCookieProcessor(jar))
    with opener.open(f"{url}/", timeout=30):
        pass
    (cookie,) = [c for c in jar if c.name == "forcelab_id"]
    return f"forcelab_id={cookie.value}"


def lab_children(server_pid: int) -> list[int]:
    """The server's lab processes (multiprocessing's spawned children, not its resource
    tracker)."""
    out = []
    for pid in process_tree(server_pid)[1:]:
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        if b"spawn_main" in cmd:
            out.append(pid)
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has ended


def live(url: str) -> dict[int, dict[str, Any]]:
    return {s["session"]: s for s in get_json(f"{url}/api/live")}


async def until(cond: Any, timeout: float = 90.0, what: str = "") -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = await asyncio.to_thread(cond)
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.3)


async def open_client(ws: str, cookie: str, name: str) -> LabClient:
    c = LabClient(ws, name=name, headers={"Cookie": cookie})
    await c.connect()
    await c.wait_for(lambda c: "Inject" in c.buttons)  # its panel is built: a session
    return c


def connected(url: str) -> set[int]:
    """The session numbers of the class view's connected rows (every session, played or not)."""
    return {r["client"] for r in get_json(f"{url}/api/class")["sessions"] if r["mode"] != "left"}


def session_of(url: str, cookie: str) -> set[int]:
    """The session numbers GET /api/live shows this identity (its own only)."""
    return {s["session"] for s in get_json(f"{url}/api/live", {"Cookie": cookie})}


DATA: dict[str, Path] = {}  # the module's server's data directory


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, int]]:
    """One server with two lab processes, at most 3 sessions in all, and the teacher's
    schedule of examples/ (each lab process reads it)."""
    data = tmp_path_factory.mktemp("procs")
    DATA["dir"] = data
    schedule = ("--schedule", str(ROOT / "examples" / "schedule.txt"))
    with server_process(data, (*TWO, *schedule), env={"FORCELAB_MAX_SESSIONS": "3"}) as (
        url,
        proc,
    ):
        assert len(lab_children(proc.pid)) == 2
        yield url, proc.pid


@pytest.mark.slow
def test_two_identities_on_two_processes_play_and_the_views_see_both(
    two_processes: tuple[str, int],
) -> None:
    url, _ = two_processes
    ws = url.replace("http://", "ws://") + "/lab"
    cookies = [new_cookie(url), new_cookie(url)]

    async def main() -> None:
        a = await open_client(ws, cookies[0], "a")
        b = await open_client(ws, cookies[1], "b")
        try:
            (sa,) = await until(lambda: session_of(url, cookies[0]), what="a's session")
            (sb,) = await until(lambda: session_of(url, cookies[1]), what="b's session")
            assert sa // SESSION_STRIDE != sb // SESSION_STRIDE, "one process each"
            for c in (a, b):  # each process's Lab took the teacher's schedule
                await c.wait_for(lambda c: any("The teacher's schedule" in m for m in c.markdown))
            await a.play()
            await b.play()
            first = live(url)
            await until(
                lambda: all(live(url)[s]["t"] > first[s]["t"] + 0.2 for s in (sa, sb)),
                what="both runs to advance",
            )
            assert get_json(f"{url}/api/health")["live_sessions"] == 2
            rows = get_json(f"{url}/api/class")["sessions"]
            connected = {r["client"]: r for r in rows if r["mode"] == "sandbox"}
            assert set(connected) == {sa, sb}  # the class view lists both processes' sessions
            assert all(r["status"] == "playing" for r in connected.values())
            # the same identity again (a reload) lands on the same process
            await a.close()
            await until(lambda: not session_of(url, cookies[0]), what="a's session to close")
            a = await open_client(ws, cookies[0], "a again")
            (again,) = await until(lambda: session_of(url, cookies[0]), what="a's new session")
            assert again != sa and again // SESSION_STRIDE == sa // SESSION_STRIDE
        finally:
            await asyncio.gather(a.close(), b.close())
        await until(lambda: get_json(f"{url}/api/health")["live_sessions"] == 0, what="0 left")

    asyncio.run(main())


@pytest.mark.slow
def test_the_class_view_opens_a_comparison_in_the_teachers_tab_on_its_process(
    two_processes: tuple[str, int],
) -> None:
    """The teacher's tab (the token on its upgrade) is on one lab process and a student on the
    other: /class answers the teacher's cookie, and Compare opens the run in that tab."""
    url, _ = two_processes
    ws = url.replace("http://", "ws://") + "/lab"
    from app.lab.live import LiveRun
    from app.runs.jobs import RunExecutor
    from app.runs.store import RunStore

    store = RunStore(DATA["dir"])  # the server's run store, from this process too
    live_run = LiveRun("exp1")
    live_run.advance(5)
    run = RunExecutor(store).save_live(live_run.trace(), owner="00000000000000a1")
    teacher_cookie, student_cookie = new_cookie(url), new_cookie(url)

    def post_compare() -> Any:
        request = urllib.request.Request(
            f"{url}/api/class/compare",
            data=json.dumps({"run": run}).encode(),
            headers={"Cookie": teacher_cookie, "Content-Type": "application/json"},
            method="POST",
        )
        with urllib.request.urlopen(request, timeout=30) as response:
            return json.loads(response.read())

    async def main() -> None:
        student = await open_client(ws, student_cookie, "student")
        teacher = LabClient(
            ws, name="teacher", headers={"Cookie": teacher_cookie, **TEACHER_HEADERS}
        )
        await teacher.connect()
        await teacher.wait_for(lambda c: "Inject" in c.buttons)
        try:
            rows = await until(lambda: len(connected(url)) == 2 and connected(url), what="2")
            assert len({n // SESSION_STRIDE for n in rows}) == 2
            await until(lambda: store.get(run) and store.get(run).status == "done", what="run")
            page = await asyncio.to_thread(get_json, f"{url}/api/class", {"Cookie": teacher_cookie})
            assert any(r["teacher"] for r in page["sessions"])  # its tab made it the teacher
            answer = await asyncio.to_thread(post_compare)
            assert answer["opened"] == 1
            await teacher.wait_for(
                lambda c: any(f"Run {run} is in Replay & compare" in n for n in c.notifications),
                timeout=30,
            )
            assert not student.notifications
        finally:
            await asyncio.gather(student.close(), teacher.close())

    asyncio.run(main())


@pytest.mark.slow
def test_the_session_limit_holds_across_processes(two_processes: tuple[str, int]) -> None:
    url, _ = two_processes
    ws = url.replace("http://", "ws://") + "/lab"

    async def main() -> None:
        clients = [await open_client(ws, new_cookie(url), f"s{i}") for i in range(3)]
        extra = LabClient(ws, name="extra", headers={"Cookie": new_cookie(url)})
        try:
            # (a panel is sent while its session is still being built: wait for the lab's word)
            numbers = await until(lambda: len(connected(url)) == 3 and connected(url), what="3")
            assert len({n // SESSION_STRIDE for n in numbers}) == 2  # spread over both
            await extra.connect()
            await extra.wait_for(lambda c: any("lab is full" in m for m in c.markdown))
            assert "Inject" not in extra.buttons
            assert get_json(f"{url}/api/health")["live_sessions"] == 3
            await clients[0].close()  # a place frees up, whichever process it was on
            await until(lambda: len(live(url)) == 2, what="a place to free")
            clients[0] = await open_client(ws, new_cookie(url), "s0 again")
        finally:
            await asyncio.gather(*(c.close() for c in (*clients, extra)))
        await until(lambda: get_json(f"{url}/api/health")["live_sessions"] == 0, what="0 left")

    asyncio.run(main())


@pytest.mark.slow
def test_a_killed_process_loses_only_its_sessions_and_says_so(
    two_processes: tuple[str, int],
) -> None:
    url, server = two_processes
    ws = url.replace("http://", "ws://") + "/lab"
    cookies = [new_cookie(url), new_cookie(url)]
    before = lab_children(server)

    async def main() -> None:
        clients = [await open_client(ws, c, f"c{i}") for i, c in enumerate(cookies)]
        try:
            for c in clients:
                await c.play()
            numbers = [
                (await until(lambda c=c: session_of(url, c), what="a session")).pop()
                for c in cookies
            ]
            assert numbers[0] // SESSION_STRIDE != numbers[1] // SESSION_STRIDE
            os.kill(before[0], signal.SIGKILL)
            await until(
                lambda: any(c._reader is not None and c._reader.done() for c in clients),
                timeout=30,
                what="the killed process's client to be closed",
            )
            gone = next(i for i, c in enumerate(clients) if c._reader and c._reader.done())
            kept = 1 - gone
            assert not clients[kept]._reader.done()  # type: ignore[union-attr]
            # the other process's session goes on: its run still advances, its frames come
            t0, frames0 = live(url)[numbers[kept]]["t"], clients[kept].frames
            await until(
                lambda: live(url).get(numbers[kept], {}).get("t", 0.0) > t0 + 0.3,
                what="the other run to go on",
            )
            assert clients[kept].frames > frames0
            assert numbers[gone] not in live(url)
            # the pool starts a process in the dead one's place (another pid, another port)
            await until(
                lambda: len(lab_children(server)) == 2 and before[0] not in lab_children(server),
                timeout=120,
                what="a new lab process",
            )
            # the closed tab reconnects (viser's client does so by itself) and is told
            again = await open_client(ws, cookies[gone], "reconnected")
            clients[gone] = again
            await again.wait_for(
                lambda c: any("process for your session stopped at" in m for m in c.markdown),
                timeout=30,
            )
            assert any("Saved runs are kept" in m for m in again.markdown)
            await again.play()  # and its new session works
            # the kept client was never told anything of the kind
            assert not any("stopped at" in m for m in clients[kept].markdown)
        finally:
            await asyncio.gather(*(c.close() for c in clients))
        await until(lambda: get_json(f"{url}/api/health")["live_sessions"] == 0, what="0 left")

    asyncio.run(main())


@pytest.mark.slow
def test_no_lab_process_outlives_its_server(tmp_path: Path) -> None:
    """Ctrl-C (SIGINT) stops the children with the server; so does a killed server (SIGKILL):
    each child ends when its pipe to the server closes. The per-address limit is global."""
    env = {"FORCELAB_MAX_SESSIONS_PER_ADDRESS": "2"}
    with server_process(tmp_path / "a", TWO, env=env) as (url, proc):
        ws = url.replace("http://", "ws://") + "/lab"

        async def crowd() -> None:
            clients = [await open_client(ws, new_cookie(url), f"p{i}") for i in range(2)]
            third = LabClient(ws, name="third", headers={"Cookie": new_cookie(url)})
            await third.connect()
            await third.wait_for(lambda c: any("This address has 2" in m for m in c.markdown))
            both = await until(lambda: len(connected(url)) == 2 and connected(url), what="2")
            assert len({n // SESSION_STRIDE for n in both}) == 2  # one on each process
            await asyncio.gather(*(c.close() for c in (*clients, third)))

        asyncio.run(crowd())
        children = lab_children(proc.pid)
        assert len(children) == 2
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
        deadline = time.monotonic() + 15
        while any(alive(p) for p in children) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(alive(p) for p in children), "a lab process outlived Ctrl-C"
    with server_process(tmp_path / "b", TWO) as (url, proc):
        children = lab_children(proc.pid)
        assert len(children) == 2
        proc.kill()
        proc.wait(10)
        deadline = time.monotonic() + 15
        while any(alive(p) for p in children) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(alive(p) for p in children), "a lab process outlived a killed server"
