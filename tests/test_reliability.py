"""The lab under faults: a server killed mid-run, diverging loops, oversized and too many
requests, paths from the client. Each test injects the fault for real (SIGKILL of the server
process, gains or bounds that make the loop leave its region, HTTP requests over the socket).

* nothing lost: a server killed with SIGKILL restarts with every finished run intact (same
  bytes, same metrics) and the interrupted run marked `interrupted`, with its reason;
* store writes: files are written atomically and a run is 'done' only after its files are in
  place (a failure while writing leaves no file and no 'done');
* divergence: every check (V beyond saturation, |phi|, cond(J), ...) stops the reference and
  the compiled loop at the same sample with the same message; the live lab keeps the trace up
  to it, names the last change before it, offers Reset, and other sessions carry on;
* bounds: 413 for a body over 64 kB (by Content-Length or streamed), 429 with Retry-After
  beyond the request rate, 127.0.0.1 unless told otherwise, downloads by run id only.
"""

from __future__ import annotations

import asyncio
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from app.lab import messages as m
from app.lab.live import LiveRun, LoopFailed
from app.lab.snapshot import SnapshotSlot
from app.lab.worker import Worker
from app.runs import store as store_module
from app.runs.jobs import RunExecutor
from app.runs.store import RunStore
from app.web.limits import BURST, MAX_BODY_BYTES, RATE_PER_S, TokenBucket
from sim.engine import limits
from sim.engine.runner import V_LIMIT, DivergenceError, run
from sim.experiments import get_preset, with_overrides
from tests.serving import server_process
from tests.waiting import wait_for

WAIT = 240.0  # [s] longest wait for a run on a busy machine


# --- nothing lost: SIGKILL mid-run ------------------------------------------------------------
def test_a_server_killed_mid_run_loses_no_finished_run(tmp_path: Path) -> None:
    with server_process(tmp_path) as (url, proc):
        c = httpx.Client(base_url=url, timeout=60)
        done_id = c.post("/api/runs", json={"preset": "exp1", "set": {"duration": 0.5}}).json()[
            "id"
        ]
        wait_for(lambda: c.get(f"/api/runs/{done_id}").json()["status"] == "done", WAIT, 0.2)
        before = c.get(f"/api/runs/{done_id}").json()
        csv_before = c.get(f"/api/runs/{done_id}/trace.csv").content
        # the reference loop (model_based is not compiled): 80 000 samples take a while
        long_id = c.post("/api/runs", json={"preset": "sec5", "controller": "model_based"}).json()[
            "id"
        ]
        wait_for(lambda: c.get(f"/api/runs/{long_id}").json()["progress"] > 0.0, WAIT, 0.2)
        assert c.get(f"/api/runs/{long_id}").json()["status"] == "running"
        os.kill(proc.pid, signal.SIGKILL)  # no shutdown, no cleanup: as a power cut
        proc.wait(30)
        assert proc.returncode == -signal.SIGKILL
    leftovers = [p.name for p in tmp_path.rglob("*.tmp")]
    with server_process(tmp_path) as (url, _):
        c = httpx.Client(base_url=url, timeout=60)
        after = c.get(f"/api/runs/{done_id}").json()
        assert after["status"] == "done"
        assert after["metrics"] == before["metrics"] and after["events"] == before["events"]
        assert c.get(f"/api/runs/{done_id}/trace.csv").content == csv_before  # same bytes
        assert c.get(f"/api/runs/{done_id}/figures/force.png").status_code == 200
        lost = c.get(f"/api/runs/{long_id}").json()
        assert lost["status"] == "interrupted" and lost["error"] == "the server stopped"
        assert c.get(f"/api/runs/{long_id}/trace.csv").status_code == 409
        assert "interrupted" in c.get(f"/api/runs/{long_id}/trace.csv").json()["detail"]
    assert not (tmp_path / "runs" / long_id / "trace.csv").exists()
    assert leftovers == [], "a killed computation leaves no half-written file"


def test_a_run_is_done_only_after_its_files_are_in_place(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """RunExecutor._finish: trace.npz (via write_atomic), then the row."""
    store = RunStore(tmp_path)
    trace = run(with_overrides(get_preset("exp1"), {"duration": 0.05}))
    run_id = store.create("exp1", "paper", {})

    def broken_npz(fh: Any, arrays: Any) -> None:
        fh.write(b"PK\x03\x04half")  # half a file, then the disk fails
        raise OSError("disk full")

    monkeypatch.setattr(store_module, "write_npz", broken_npz)
    with pytest.raises(OSError, match="disk full"):
        RunExecutor(store)._finish(run_id, trace)
    rec = store.get(run_id)
    assert rec is not None and rec.status == "queued"  # never 'done'
    assert not store.trace_npz(run_id).exists(), "no half-written trace.npz"
    assert list(store.run_dir(run_id).glob("*")) == [], "the temporary file is removed"


# --- divergence: the run stops at the first sample beyond a bound, the lab says why ---------
@pytest.fixture
def lowered(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """Set one of sim.engine.limits' bounds (the engine reads them at every call)."""

    def set_bound(name: str, value: float) -> None:
        monkeypatch.setattr(limits, name, value)

    yield set_bound


@pytest.mark.parametrize(
    ("bound", "value", "words"),
    [
        # exp2 as it opens (printed gains, plausible plant): |V| peaks at 7.3 V (first above 5 V
        # at sample 168), |phi| at 2.8e-12 m (first above 1e-12 m at sample 414), cond(J) starts
        # at 23.315 and passes 23.318 at sample 11
        ("V_LIMIT", 5.0, ("input voltage", "beyond saturation", "|V| <= 5 V")),
        ("PHI_LIMIT", 1e-12, ("|phi| =", "> 1e-12 m")),
        ("COND_LIMIT", 23.318, ("near-singular", "cond(J) =", "Assumption 2.1", "<= 23.318")),
    ],
    ids=["voltage", "phi", "jacobian"],
)
def test_each_divergence_stops_the_run_at_the_first_sample_beyond_its_bound(
    lowered: Any, bound: str, value: float, words: tuple[str, ...]
) -> None:
    """With a bound lowered, the run stops at the first sample of the unbounded run that is
    beyond it (found here from that run's own recording), that sample not recorded."""
    preset = get_preset("exp2")  # the printed gains on the plausible plant: they finish
    free = run(preset)
    column = {"V_LIMIT": "V", "PHI_LIMIT": "phi", "COND_LIMIT": "cond_J"}[bound]
    over = np.abs(free.data[column]).reshape(len(free), -1).max(axis=1) > value
    first = int(np.argmax(over))
    assert over.any() and first > 0
    lowered(bound, value)
    tr = run(preset)
    assert tr.status == "diverged", tr.events[-1:]
    assert len(tr) == first and tr.events[-1].t == pytest.approx(first * preset.T)
    reason = tr.events[-1].detail["reason"]
    for w in words:
        assert w in reason, reason
    np.testing.assert_array_equal(tr.data["V"], free.data["V"][:first])


def test_the_voltage_bound_stops_the_printed_gains_before_the_other_checks() -> None:
    tr = run("exp2", duration=4.0, plant="printed")  # the printed gains diverge on this plant
    assert tr.status == "diverged"
    assert np.abs(tr.data["V"]).max() <= V_LIMIT  # the trace ends before the failing sample
    e = tr.events[-1]
    assert "V4" in e.detail["reason"] and f"{V_LIMIT:g} V" in e.detail["reason"]


def _gain_then_fail(live: LiveRun) -> LoopFailed:
    live.advance(5)
    live.change({"kd": 50000.0})  # an extreme slider: the observer's loop blows up
    with pytest.raises(LoopFailed) as exc:
        live.advance(live.remaining)
    return exc.value


def test_live_failure_names_what_and_the_last_change() -> None:
    live = LiveRun("sec5")
    a = _gain_then_fail(live)
    assert "beyond saturation" in a.reason
    assert a.preceded == "t = 0.0005 s: gains kd=5e+04", a.preceded
    assert "the last change before it: t = 0.0005 s: gains kd=5e+04" in str(a)
    assert live.recorder.k == round(a.t / live.T)  # kept up to the failure
    assert np.abs(live.recorder.trimmed()["V"]).max() <= V_LIMIT


def test_a_failing_session_pauses_with_reset_offered_and_another_carries_on(
    tmp_path: Path,
) -> None:
    store = RunStore(tmp_path)
    save = RunExecutor(store).save_live
    workers = []
    for speed in (None, 1.0):  # the failing one as fast as possible, the other in real time
        inbox, slot = m.Inbox(), SnapshotSlot()
        w = Worker(LiveRun("sec5"), inbox, slot, speed=speed, on_save=save)
        w.start()
        workers.append((w, inbox, slot))
    (bad, bad_in, bad_slot), (good, good_in, good_slot) = workers
    try:
        wait_for(
            lambda: bad_slot.latest() is not None and good_slot.latest() is not None, WAIT, 0.2
        )
        good_in.post(m.Play())
        bad_in.post(m.Step(3))
        bad_in.set_gain("kd", 50000.0)
        bad_in.post(m.Play())
        wait_for(lambda: bad_slot.latest().status == "failed", WAIT, 0.2)  # type: ignore[union-attr]
        snap = bad_slot.latest()
        assert snap is not None
        assert "beyond saturation" in snap.failure and "kd=5e+04" in snap.failure
        assert "Reset" in snap.failure and "Save run" in snap.failure
        t_fail = snap.t
        bad_in.post(m.SaveRun())  # the trace up to the failure can be saved
        wait_for(lambda: bool(bad_slot.latest().saved_run), WAIT, 0.2)  # type: ignore[union-attr]
        run_id = bad_slot.latest().saved_run  # type: ignore[union-attr]
        wait_for(lambda: store.get(run_id).status == "done", WAIT, 0.2)  # type: ignore[union-attr]
        saved = store.load_arrays(run_id)
        assert len(saved["t"]) == round(t_fail / snap.preset.T)
        assert np.abs(saved["V"]).max() <= V_LIMIT
        # the other session carries on
        t0 = good_slot.latest().t  # type: ignore[union-attr]
        wait_for(lambda: good_slot.latest().t > t0 + 0.01, WAIT, 0.2)  # type: ignore[union-attr]
        assert good_slot.latest().status == "playing"  # type: ignore[union-attr]
        bad_in.post(m.Reset())  # offered: back to t = 0, no failure
        wait_for(lambda: bad_slot.latest().status == "paused", WAIT, 0.2)  # type: ignore[union-attr]
        assert bad_slot.latest().failure == "" and bad_slot.latest().t == 0.0  # type: ignore[union-attr]
    finally:
        for w, _, _ in workers:
            w.stop()


def test_a_divergence_error_names_the_jacobian_bound() -> None:
    exc = DivergenceError(0.25, "the Jacobian is near-singular, cond(J) = 2.1e+04 (Assumption 2.1)")
    assert str(exc) == (
        "the run diverged at t = 0.2500 s: the Jacobian is near-singular, cond(J) = 2.1e+04 "
        "(Assumption 2.1); the limit is cond(J) <= 10000"
    )


# --- bounds on requests, over HTTP --------------------------------------------------------------
@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, int]]:
    with server_process(tmp_path_factory.mktemp("forcelab-limits")) as (url, proc):
        yield url, proc.pid


def test_a_body_over_the_bound_is_413(server: tuple[str, int]) -> None:
    url, _ = server
    with httpx.Client(base_url=url, timeout=30) as c:
        big = b'{"preset": "exp1", "set": {"x": "' + b"a" * MAX_BODY_BYTES + b'"}}'
        r = c.post("/api/runs", content=big, headers={"content-type": "application/json"})
        assert r.status_code == 413 and str(MAX_BODY_BYTES) in r.json()["detail"]

        def chunks() -> Iterator[bytes]:  # no Content-Length: the bound is counted as it comes
            yield b'{"preset": "exp1", "set": {"x": "'
            for _ in range(20):
                yield b"a" * 8192
            yield b'"}}'

        r = c.post("/api/runs", content=chunks(), headers={"content-type": "application/json"})
        assert r.status_code == 413
        ok = c.post("/api/runs", json={"preset": "exp1", "set": {"Kp": -1}})
        assert ok.status_code == 422  # a small body still reaches validation
        assert "eq. (40)" in ok.text


def test_too_many_requests_are_429_with_retry_after(server: tuple[str, int]) -> None:
    """A flood from one address is cut to BURST + RATE_PER_S x elapsed answers, then 429.

    The bound is counted, not timed: on a busy machine a flood arrives more slowly and the
    bucket refills meanwhile, so the number of 200s allowed grows with the elapsed time. Rounds
    of 2 x BURST concurrent requests go on until one is refused (an unbounded server is never).
    """
    url, _ = server

    async def flood() -> tuple[int, list[httpx.Response], float]:
        limits = httpx.Limits(max_connections=50)
        ok = 0
        start = time.monotonic()
        async with httpx.AsyncClient(base_url=url, timeout=60, limits=limits) as c:
            for _ in range(10):
                codes = await asyncio.gather(*(c.get("/api/health") for _ in range(2 * int(BURST))))
                assert {r.status_code for r in codes} <= {200, 429}
                ok += sum(r.status_code == 200 for r in codes)
                limited = [r for r in codes if r.status_code == 429]
                if limited:
                    return ok, limited, time.monotonic() - start
        return ok, [], time.monotonic() - start

    ok, limited, elapsed = asyncio.run(flood())
    assert limited, f"the burst was not bounded: {ok} answers in {elapsed:.1f} s"
    assert ok <= BURST + RATE_PER_S * elapsed + 1, (ok, elapsed)
    assert all(int(r.headers["retry-after"]) >= 1 for r in limited)
    assert "too many requests" in limited[0].json()["detail"]
    time.sleep(3.0)  # the bucket refills
    assert httpx.get(f"{url}/api/health", timeout=30).status_code == 200


def test_token_bucket_refills_at_its_rate() -> None:
    now = [0.0]
    bucket = TokenBucket(rate=2.0, burst=3.0, clock=lambda: now[0])
    assert [bucket.take("a") for _ in range(3)] == [0.0, 0.0, 0.0]
    assert bucket.take("a") == pytest.approx(0.5)  # one token takes 1/rate
    assert bucket.take("b") == 0.0  # per address
    now[0] += 0.5
    assert bucket.take("a") == 0.0


def test_the_server_listens_on_loopback_only(server: tuple[str, int]) -> None:
    """Every listening socket of the server process and its lab processes (uvicorn's and each
    lab's internal viser server, app.lab.pool)."""
    from tests.load.test_load import process_tree

    _, pid = server
    inodes = set()
    for p in process_tree(pid):
        for fd in Path(f"/proc/{p}/fd").iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    listening = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # LISTEN
                listening.append(cols[1].split(":")[0])
    assert len(listening) >= 2, listening  # uvicorn and viser (one per lab process)
    assert set(listening) == {"0100007F"}, listening  # 127.0.0.1 (little-endian hex)


@pytest.mark.parametrize(
    "path",
    [
        "/api/runs/..%2F..%2Fforcelab.sqlite/trace.csv",
        "/api/runs/../../etc/passwd",
        "/api/runs/abc/figures/..%2F..%2Fforcelab.sqlite.png",
        "/api/runs/0123456789ab/figures/%2Fetc%2Fpasswd.png",
        "/lab/..%2F..%2F..%2Fetc%2Fpasswd",
        "/lab/%2e%2e/%2e%2e/pyproject.toml",
    ],
)
def test_no_path_from_the_client_reaches_the_file_system(
    server: tuple[str, int], path: str
) -> None:
    url, _ = server
    r = httpx.get(url + path, timeout=30)
    assert r.status_code in (404, 422), (path, r.status_code, r.text[:200])
    assert b"sqlite" not in r.content[:16] and b"root:" not in r.content
