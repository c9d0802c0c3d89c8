"""Two lab processes on loopback sharing one run store (docs/deployment.md).

What a reverse proxy with sticky sessions in front of several lab processes relies on, checked
without the proxy (none is installed on this machine): a student's identity cookie, made by
one process, is accepted by the other (both sign with DATA_DIR/secret.key); a run computed by
one is listed, read and downloaded from the other; ownership holds across them (the owner may
rename the run on either process, another student may not); one process starting does not
interrupt the run the other is computing, only a gone process's. The processes run on the same
host: SQLite's WAL mode, which the store uses, needs that (see docs/deployment.md). Processes
starting together on one empty data directory make one secret.key between them.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.runs.store import RunStore
from app.web.guard import COOKIE, SECRET_NAME, load_secret
from tests.serving import TEST_TEACHER_TOKEN, running_server, server_process

RUN_TIMEOUT = 120.0  # [s] for a 0.2 s run on a busy machine


@contextmanager
def _client(url: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=url, timeout=30.0) as client:
        deadline = time.monotonic() + 30.0
        while True:  # the URL is printed a moment before uvicorn listens
            try:
                client.get("/api/health")
                break
            except httpx.ConnectError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        yield client


@pytest.fixture(scope="module")
def two_labs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, str]]:
    data = tmp_path_factory.mktemp("shared-store")
    args = ("--max-runs", "1")
    with running_server(data, args) as a, running_server(data, args) as b:
        yield a, b


@pytest.mark.slow  # two servers and a run: about 30 s on a quiet machine, minutes under load
def test_two_lab_processes_share_identities_and_runs(two_labs: tuple[str, str]) -> None:
    url_a, url_b = two_labs
    assert url_a != url_b
    with _client(url_a) as a:
        body = {"preset": "exp1", "controller": "paper", "set": {"duration": 0.2}}
        r = a.post("/api/runs", json=body)
        assert r.status_code == 202, r.text
        run_id = r.json()["id"]
        identity = a.cookies[COOKIE]
        deadline = time.monotonic() + RUN_TIMEOUT
        while (info := a.get(f"/api/runs/{run_id}").json())["status"] in ("queued", "running"):
            assert time.monotonic() < deadline, f"run {run_id} did not finish"
            time.sleep(0.2)
        assert info["status"] == "done", info
        csv_a = a.get(f"/api/runs/{run_id}/trace.csv").content
    # the same student, sent to the other process (its sticky host went away)
    mine = {"Cookie": f"{COOKIE}={identity}"}
    with _client(url_b) as b:
        listed = [run["id"] for run in b.get("/api/runs", headers=mine).json()]
        assert run_id in listed
        r = b.get(f"/api/runs/{run_id}", headers=mine)
        assert r.json()["status"] == "done"
        assert "set-cookie" not in r.headers  # B accepts A's cookie: no new identity
        assert b.get(f"/api/runs/{run_id}/trace.csv", headers=mine).content == csv_a
        r = b.patch(f"/api/runs/{run_id}", json={"name": "renamed on B"}, headers=mine)
        assert r.status_code == 200, r.text  # still the owner
    with _client(url_b) as stranger:  # another student (a new identity) on B
        r = stranger.patch(f"/api/runs/{run_id}", json={"name": "taken"})
        assert r.status_code == 403
    with _client(url_a) as a2:
        assert a2.get(f"/api/runs/{run_id}").json()["name"] == "renamed on B"


def _race_for_the_secret(barrier: Any, dirs: list[Path], out: Any) -> None:
    """One process: for each empty directory, wait for all the others, then load its key."""
    keys = []
    try:
        for data in dirs:
            barrier.wait()
            keys.append(load_secret(data).hex())
    except Exception as exc:  # said, not lost in the child: the test fails on it at once
        barrier.abort()
        keys.append(f"failed: {exc!r}")
    out.put(keys)


def test_processes_starting_together_on_one_data_dir_share_one_secret(tmp_path: Path) -> None:
    """Lab processes start at once on one empty data directory: each must end with the same
    signing key (a second key written over the first would void the cookies signed with it).
    Six processes (spawned: real ones) race on each of 20 empty directories in turn."""
    dirs = [tmp_path / f"data{i}" for i in range(20)]
    ctx = multiprocessing.get_context("spawn")
    barrier, out = ctx.Barrier(6), ctx.Queue()
    procs = [ctx.Process(target=_race_for_the_secret, args=(barrier, dirs, out)) for _ in range(6)]
    for proc in procs:
        proc.start()
    try:
        keys = [out.get(timeout=120) for _ in procs]
    finally:
        for proc in procs:
            proc.join(30)
            proc.kill()
    assert not [each[-1] for each in keys if each[-1].startswith("failed")]
    assert all(proc.exitcode == 0 for proc in procs)
    for i, data in enumerate(dirs):
        seen = {each[i] for each in keys}
        assert len(seen) == 1, f"{data.name}: {len(seen)} different keys"
        assert (data / SECRET_NAME).read_bytes().hex() in seen
        assert [p.name for p in data.iterdir()] == [SECRET_NAME]  # no temporary file left
        assert (data / SECRET_NAME).stat().st_mode & 0o777 == 0o600
    assert len({each[i] for each in keys for i in range(len(dirs))}) == len(dirs)


@pytest.mark.slow  # two servers: about 20 s on a quiet machine, minutes under load
def test_a_second_process_starting_leaves_the_run_the_first_computes(tmp_path: Path) -> None:
    """B opens the store A is computing a run in: the run goes on (B lists it running, its
    progress grows), not interrupted as a store opening used to mark every going run. Once A is
    killed, the next store opening marks it interrupted."""
    with server_process(tmp_path, ("--max-runs", "1")) as (url_a, proc_a), _client(url_a) as a:
        body = {"preset": "exp1", "set": {"duration": 3600.0}}  # long: computing until killed
        r = a.post("/api/runs", json=body)
        assert r.status_code == 202, r.text
        run_id = r.json()["id"]
        deadline = time.monotonic() + RUN_TIMEOUT
        while a.get(f"/api/runs/{run_id}").json()["progress"] == 0.0:
            assert time.monotonic() < deadline, "the run did not start"
            time.sleep(0.2)
        teacher = {"X-Teacher-Token": TEST_TEACHER_TOKEN}
        with running_server(tmp_path, ("--max-runs", "1")) as url_b, _client(url_b) as b:
            seen = b.get(f"/api/runs/{run_id}", headers=teacher).json()
            assert seen["status"] == "running", seen
            deadline = time.monotonic() + RUN_TIMEOUT
            while (
                b.get(f"/api/runs/{run_id}", headers=teacher).json()["progress"] <= seen["progress"]
            ):
                assert time.monotonic() < deadline, "the run stopped computing"
                time.sleep(0.2)
            assert a.get(f"/api/runs/{run_id}").json()["status"] == "running"
            os.kill(proc_a.pid, signal.SIGKILL)  # as a crash
            proc_a.wait(30)
            assert b.get(f"/api/runs/{run_id}", headers=teacher).json()["status"] == "running"
            RunStore(tmp_path)  # the next opening (a process restarting): A is gone
            lost = b.get(f"/api/runs/{run_id}", headers=teacher).json()
            assert lost["status"] == "interrupted" and lost["error"] == "the server stopped"
