"""Two lab processes on loopback sharing one run store (docs/deployment.md).

What a reverse proxy with sticky sessions in front of several lab processes relies on, checked
without the proxy (none is installed on this machine): a student's identity cookie, made by
one process, is accepted by the other (both sign with DATA_DIR/secret.key); a run computed by
one is listed, read and downloaded from the other; ownership holds across them (the owner may
rename the run on either process, another student may not). The processes run on the same
host: SQLite's WAL mode, which the store uses, needs that (see docs/deployment.md).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

import httpx
import pytest

from app.web.guard import COOKIE
from tests.serving import running_server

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
