"""Hostile input, ownership and costly work (issue 16): one test (or a few) per class of attack.

Each attack is made for real, against the real app (FastAPI's ASGI app through the test client,
or a real `forcelab serve` where a socket, the relay or viser is concerned): markup in every text
field, out-of-range and non-finite values, bundles that amplify, writes from a foreign page,
another client's runs, the teacher token guessed, stalled bodies, crash leftovers. The longer
adversarial run is `-m slow` (test_many_hostile_bundles_leave_the_server_whole).
"""

from __future__ import annotations

import asyncio
import io
import json
import sqlite3
import threading
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import markdown_it
import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.lab.live import MAX_LIVE_SAMPLES
from app.lab.session import Attempts
from app.runs import import_schema
from app.runs.bundle import BundleError, import_bundle, read_bundle
from app.runs.figures import MAX_EVENT_LINES, render
from app.runs.jobs import RunExecutor
from app.runs.replay import list_label as listed_label
from app.runs.store import RunRecord, RunStore, events_json
from app.ui.text import md_body, md_text
from app.web.costly import BytesCache, RenderGate
from app.web.guard import GuardMiddleware, GuardSettings, sign, verify
from app.web.server import create_app
from sim.engine.runner import run
from sim.experiments import PRESETS, with_overrides
from tests.waiting import wait_for

TOKEN = "hostile-test-teacher"
ZIP = {"content-type": "application/zip"}
HTML_ATTACKS = (
    "<img src=x onerror=alert(1)>",
    "<script>alert(1)</script>",
    "[click](javascript:alert(1))",
    "![x](http://evil.example/x.png)",
    "**bold** <b>b</b> `code` | table |",
    "&lt;script&gt;",
    "line\nbreak <iframe src=//evil>",
)


# --- fixtures -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunStore, RunRecord]:
    """A store with one short, real, done run of exp1 (0.05 s)."""
    store = RunStore(tmp_path_factory.mktemp("hostile-base"))
    trace = run(with_overrides(PRESETS["exp1"], {"duration": 0.05}))
    run_id = store.create("exp1", "paper", {"duration": 0.05})
    store.save_trace(run_id, trace)
    store.update(
        run_id,
        status="done",
        progress=1.0,
        finished=time.time(),
        metrics={},
        events=events_json(trace),
    )
    rec = store.get(run_id)
    assert rec is not None
    return store, rec


def members(store: RunStore, rec: RunRecord, doc: dict[str, Any] | None = None) -> dict[str, bytes]:
    return {
        "run.json": json.dumps(doc if doc is not None else rec.to_json()).encode(),
        "trace.csv": store.ensure_csv(rec.id).read_bytes(),
        "trace.npz": store.trace_npz(rec.id).read_bytes(),
    }


def zip_of(parts: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, data in parts.items():
            zf.writestr(name, data)
    return buf.getvalue()


def zeros_npz(shapes: dict[str, tuple[int, ...]], T: np.ndarray) -> bytes:
    """An .npz of zeros of these shapes, written in chunks (never held in memory whole)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        with zf.open("T.npy", "w") as fh:
            np.lib.format.write_array(fh, np.asarray(T))
        chunk = np.zeros(1 << 20, dtype=np.uint8).tobytes()
        for key, shape in shapes.items():
            with zf.open(f"{key}.npy", "w", force_zip64=True) as fh:
                header = {"descr": "<f8", "fortran_order": False, "shape": shape}
                np.lib.format.write_array_header_1_0(fh, header)
                left = int(np.prod(shape)) * 8
                while left > 0:
                    fh.write(chunk[: min(left, len(chunk))])
                    left -= len(chunk)
    return buf.getvalue()


def npz_of(arrays: dict[str, np.ndarray], compressed: bool = True) -> bytes:
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    return buf.getvalue()


@pytest.fixture()
def app_and_clients(
    tmp_path: Path,
) -> Iterator[tuple[Any, TestClient, TestClient, TestClient]]:
    """The API (no lab) and three clients with their own cookie jars: two students, a teacher."""
    app = create_app(tmp_path, lab=False, rate_per_s=1e6, teacher_token=TOKEN)
    url = "http://localhost"
    with (
        TestClient(app, base_url=url) as a,
        TestClient(app, base_url=url) as b,
        TestClient(app, base_url=url, headers={"X-Teacher-Token": TOKEN}) as t,
    ):
        yield app, a, b, t


def hostile_docs(rec: RunRecord) -> dict[str, dict[str, Any]]:
    """run.json variants, one per class found in issue 16, each of which must be refused."""
    good = rec.to_json()
    long_events = [{"t": 0.001 * (i + 1), "kind": "play", "detail": {}} for i in range(200_000)]
    nested: Any = 1
    for _ in range(100):
        nested = {"a": nested}
    return {
        "html event kind": {
            **good,
            "events": [{"t": 0.01, "kind": "<img src=x onerror=alert(1)>"}],
        },
        "created out of range": {**good, "created": 1e300},
        "created negative": {**good, "created": -5.0},
        "200 000 events": {**good, "events": long_events},
        "multi-MB code_version": {**good, "code_version": "x" * 3_000_000},
        "multi-MB error": {**good, "error": "e" * 100_000},
        "seed 10^30": {**good, "seed": 10**30},
        "deeply nested settings": {**good, "settings": nested},
        "details not scalars": {
            **good,
            "events": [{"t": 0.01, "kind": "play", "detail": {"x": {"y": [1]}}}],
        },
        "event t negative": {**good, "events": [{"t": -1.0, "kind": "play", "detail": {}}]},
        "metrics not numbers": {**good, "metrics": {"rms": "<b>"}},
        "settings key markup": {**good, "settings": {"<script>": 1}},
    }


# --- 1. inert text ------------------------------------------------------------------------------
@pytest.mark.parametrize("attack", HTML_ATTACKS)
def test_text_shown_in_markdown_renders_no_tag_link_or_image(attack: str) -> None:
    """Rendered by an independent CommonMark renderer with raw HTML on (as viser's is), the
    escaped text makes no element at all beyond its paragraph, and reads as the text itself."""
    md = markdown_it.MarkdownIt("commonmark", {"html": True})
    html = md.render(md_text(attack))
    inner = html.strip().removeprefix("<p>").removesuffix("</p>")
    assert "<" not in inner, html  # no tag: no img, script, a, b, code, iframe
    assert md.renderInline(md_text(attack)).count("<") == 0
    # the text is all there, as text (entities decoded by the browser)
    shown = inner.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", '"')
    assert shown.replace("&amp;", "&") == " ".join(attack.split())


def test_a_lessons_markdown_keeps_its_markup_but_no_raw_html() -> None:
    md = markdown_it.MarkdownIt("commonmark", {"html": True})
    html = md.render(md_body("**Predict** *this*: $x < 1$ <script>alert(1)</script>"))
    assert "<strong>Predict</strong>" in html and "<em>this</em>" in html
    assert "<script" not in html


def test_every_page_carries_csp_frame_options_and_nosniff(
    app_and_clients: tuple[Any, TestClient, TestClient, TestClient],
) -> None:
    _, a, _, _ = app_and_clients
    for path in ("/", "/docs", "/api/health", "/api/runs", "/api/runs/0123/trace.csv", "/x"):
        r = a.get(path)
        assert "frame-ancestors 'none'" in r.headers["content-security-policy"], path
        assert r.headers["x-frame-options"] == "DENY"
        assert r.headers["x-content-type-options"] == "nosniff"


# --- 2. a strict, bounded import schema ---------------------------------------------------------
def test_each_hostile_bundle_is_refused_naming_the_rule(
    base: tuple[RunStore, RunRecord], tmp_path: Path
) -> None:
    store, rec = base
    target = RunStore(tmp_path)
    for what, doc in hostile_docs(rec).items():
        archive = zip_of(members(store, rec, doc))
        with pytest.raises(BundleError) as info:
            import_bundle(target, io.BytesIO(archive))
        assert "run.json" in str(info.value), what
    assert target.list(10) == []  # nothing of them was stored
    assert not any((tmp_path / "runs").glob("*")) if (tmp_path / "runs").exists() else True


def test_trace_bombs_are_refused_before_they_are_unpacked(
    base: tuple[RunStore, RunRecord],
) -> None:
    """A zip of zeros declaring 10^6 samples (0.56 MB became 154 MB on disk), t not increasing,
    t not finite: refused, and the big one without allocating it."""
    store, rec = base
    with np.load(store.trace_npz(rec.id)) as npz:
        arrays = {k: npz[k] for k in npz.files}
    n = 300_000  # three times the cap
    bomb = zeros_npz({k: (n,) + v.shape[1:] for k, v in arrays.items() if k != "T"}, arrays["T"])
    assert len(bomb) < 2_000_000  # a small file ...
    for data, words in (
        (bomb, "samples"),
        (npz_of({**arrays, "t": arrays["t"][::-1].copy()}), "increasing"),
        (
            npz_of(
                {**arrays, "t": np.where(np.arange(len(arrays["t"])) == 1, np.nan, arrays["t"])}
            ),
            "finite",
        ),
    ):
        parts = {**members(store, rec), "trace.npz": data}
        with pytest.raises(BundleError, match=words):
            read_bundle(io.BytesIO(zip_of(parts)))


def test_the_import_cap_is_the_live_labs() -> None:
    assert import_schema.MAX_SAMPLES == MAX_LIVE_SAMPLES


def test_a_damaged_stored_record_never_breaks_the_list_a_page_or_a_label(
    base: tuple[RunStore, RunRecord], tmp_path: Path
) -> None:
    """Rows written by hand (or an older ForceLab): out-of-range time, events that are not
    JSON, an unknown status. The list loads, each is shown as failed and damaged, its files are
    refused with 409, the replay list labels it, and a sound row beside them is untouched."""
    store, rec = base
    target = RunStore(tmp_path)
    import_bundle(target, io.BytesIO(zip_of(members(store, rec))))
    bad = [
        ("0000000000a1", 1e300, "[]", "done"),
        ("0000000000a2", time.time(), "not json", "done"),
        ("0000000000a3", time.time(), "[]", "<b>odd</b>"),
        ("0000000000a4", "yesterday", "{}", "done"),
    ]
    with sqlite3.connect(target.db_path) as db:
        for run_id, created, events, status in bad:
            db.execute(
                "INSERT INTO runs (id, source, preset, controller, settings, status, created, "
                "events) VALUES (?, 'import', 'exp1', 'paper', '{}', ?, ?, ?)",
                (run_id, status, created, events),
            )
    listed = target.list(50)
    assert len(listed) == 5
    damaged = [r for r in listed if r.damaged]
    assert len(damaged) == 4 and all(r.status == "failed" for r in damaged)
    for r in listed:
        assert listed_label(r)  # the Replay panel's label (it formats `created`)
    app = create_app(tmp_path, lab=False, rate_per_s=1e6)
    with TestClient(app, base_url="http://localhost") as c:
        assert c.get("/api/runs").status_code == 200
        for run_id, *_ in bad:
            assert c.get(f"/api/runs/{run_id}").json()["status"] == "failed"
            for page in ("replay.html", "bundle.zip", "trace.csv", "figures/force.png"):
                assert c.get(f"/api/runs/{run_id}/{page}").status_code == 409


# --- 3. same-origin writes, content types, Host ------------------------------------------------
def test_a_foreign_page_cannot_write_and_a_foreign_host_is_not_served(
    app_and_clients: tuple[Any, TestClient, TestClient, TestClient],
) -> None:
    _, a, _, _ = app_and_clients
    evil = {"origin": "http://evil.example"}
    # The plant of the report: text/plain from a foreign Origin (no CORS preflight needed).
    r = a.post("/api/imports", content=b"PK", headers={**evil, "content-type": "text/plain"})
    assert r.status_code == 403
    r = a.post("/api/imports", content=b"PK", headers={"content-type": "text/plain"})
    assert r.status_code == 415
    body = {"preset": "exp1", "set": {"duration": 0.01}}
    assert a.post("/api/runs", json=body, headers=evil).status_code == 403
    r = a.post("/api/runs", content=json.dumps(body), headers={"content-type": "text/plain"})
    assert r.status_code == 415
    r = a.post("/api/runs", json=body, headers={"sec-fetch-site": "cross-site"})
    assert r.status_code == 403
    assert a.delete("/api/runs/0123", headers=evil).status_code == 403
    assert a.get("/api/health", headers={"host": "rebind.evil.example"}).status_code == 421
    assert a.get("/api/health", headers={"host": "localhost:8000"}).status_code == 200
    same = {"origin": "http://localhost"}
    assert a.post("/api/runs", json=body, headers=same).status_code == 202


def test_the_host_allow_list() -> None:
    s = GuardSettings.for_server(b"k" * 32, host="127.0.0.1")
    assert s.host_allowed("localhost:8000") and s.host_allowed("[::1]:80")
    assert not s.host_allowed("192.168.1.20:8000") and not s.host_allowed("lab.example")
    s = GuardSettings.for_server(b"k" * 32, host="0.0.0.0", public_url="http://lab.school.example")
    assert s.host_allowed("192.168.1.20:8000")  # an address cannot be re-bound
    assert s.host_allowed("lab.school.example") and not s.host_allowed("evil.example")
    assert s.origin_allowed("http://lab.school.example", "lab.school.example")
    assert not s.origin_allowed("http://evil.example", "lab.school.example")


# --- 4. identity and ownership ------------------------------------------------------------------
def test_identity_is_a_signed_cookie_that_cannot_be_forged() -> None:
    secret = b"s" * 32
    good = sign(secret, "0123456789abcdef")
    assert verify(secret, good) == "0123456789abcdef"
    assert verify(secret, good[:-1] + ("0" if good[-1] != "0" else "1")) is None
    assert verify(b"t" * 32, good) is None
    assert verify(secret, "0123456789abcdee" + good[16:]) is None


def test_one_client_cannot_rename_or_delete_anothers_run_and_the_teacher_can(
    base: tuple[RunStore, RunRecord],
    app_and_clients: tuple[Any, TestClient, TestClient, TestClient],
) -> None:
    store, rec = base
    _, a, b, t = app_and_clients
    r = a.post("/api/imports", content=zip_of(members(store, rec)), headers=ZIP)
    assert r.status_code == 201, r.text
    cookie = r.headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    mine = r.json()["id"]
    assert b.get(f"/api/runs/{mine}").status_code == 200  # others read it
    assert b.patch(f"/api/runs/{mine}", json={"name": "taken"}).status_code == 403
    assert b.delete(f"/api/runs/{mine}").status_code == 403
    assert a.patch(f"/api/runs/{mine}", json={"name": "my run"}).status_code == 200
    assert t.patch(f"/api/runs/{mine}", json={"name": "the teacher's"}).status_code == 200
    other = b.post("/api/imports", content=zip_of(members(store, rec)), headers=ZIP).json()["id"]
    assert a.delete(f"/api/runs/{other}").status_code == 403
    assert t.delete(f"/api/runs/{other}").status_code == 204
    assert a.delete(f"/api/runs/{mine}").status_code == 204


def test_wrong_teacher_tokens_are_refused_then_throttled(
    app_and_clients: tuple[Any, TestClient, TestClient, TestClient],
) -> None:
    _, a, _, _ = app_and_clients
    codes = [
        a.get("/api/live", headers={"X-Teacher-Token": f"guess{i}"}).status_code for i in range(8)
    ]
    assert codes[:5] == [403] * 5 and codes[5:] == [429] * 3, codes
    throttled = a.get("/api/live", headers={"X-Teacher-Token": TOKEN})
    assert throttled.status_code == 200  # the right token is never throttled


def test_lab_token_attempts_are_throttled_per_connection_and_per_address() -> None:
    now = [0.0]
    attempts = Attempts(per_connection=5, per_address=20, window=60.0, clock=lambda: now[0])
    for _ in range(5):
        assert attempts.wait("a#1", "a") == 0.0
        attempts.failed("a#1", "a")
    assert attempts.wait("a#1", "a") > 0.0  # this connection is done for a minute
    for c in range(2, 5):  # other tabs from the same address: 15 more
        for _ in range(5):
            attempts.failed(f"a#{c}", "a")
    assert attempts.wait("a#9", "a") > 0.0  # a fresh tab of that address waits too
    assert attempts.wait("b#1", "b") == 0.0  # another address does not
    now[0] += 61.0
    assert attempts.wait("a#1", "a") == 0.0


# --- 5. costly work bounded -------------------------------------------------------------------
def test_a_running_run_is_cancelled_by_its_owner_and_a_budget_stops_the_rest(
    tmp_path: Path,
) -> None:
    store = RunStore(tmp_path)
    # 80 000 samples: about a second of the engine's time on a free core, far beyond a budget
    # of 50 ms on any machine (a budget of 1 s was met by a quiet fast machine: the run ended)
    executor = RunExecutor(store, max_concurrent=2, budget_s=0.05)
    long = with_overrides(PRESETS["sec5"], {})
    over = executor.submit(long, "paper", {}, owner="a")
    cancelled = executor.submit(long, "paper", {}, owner="a")
    assert executor.cancel(cancelled, delete=True)

    def ended(run_id: str) -> bool:
        r = store.get(run_id)
        return r is None or r.status not in ("queued", "running")

    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and not (
        ended(over) and store.get(cancelled) is None and executor.running == 0
    ):  # the cancelled run is marked failed, then deleted by its thread
        time.sleep(0.1)
    assert store.get(cancelled) is None  # cancelled, then deleted
    r = store.get(over)
    assert r is not None and r.status == "failed" and "budget" in (r.error or "")
    assert executor.running == 0


def test_delete_of_a_running_api_run_cancels_it(
    app_and_clients: tuple[Any, TestClient, TestClient, TestClient],
) -> None:
    app, a, b, _ = app_and_clients
    r = a.post("/api/runs", json={"preset": "sec5", "set": {}})
    assert r.status_code == 202
    run_id = r.json()["id"]
    assert b.delete(f"/api/runs/{run_id}").status_code == 403
    assert a.delete(f"/api/runs/{run_id}").status_code == 202
    deadline = time.monotonic() + 120.0
    while a.get(f"/api/runs/{run_id}").status_code != 404 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert a.get(f"/api/runs/{run_id}").status_code == 404
    assert app.state.executor.running == 0


def test_a_figure_of_200000_events_costs_what_a_few_hundred_do(
    base: tuple[RunStore, RunRecord],
) -> None:
    store, rec = base
    arrays = store.load_arrays(rec.id)
    few = [{"t": 0.01 * i, "kind": "play"} for i in range(1, 5)]
    many = [
        {"t": float(arrays["t"][-1]) * (i + 1) / 200_000, "kind": "play"} for i in range(200_000)
    ]
    start = time.process_time()
    small = render("force", arrays, few, "t", "svg")
    base_cost = time.process_time() - start
    start = time.process_time()
    big = render("force", arrays, many, "t", "svg")
    cost = time.process_time() - start
    # at most MAX_EVENT_LINES lines a panel, not 200 000: as big as that many events make it
    bound = [
        {"t": float(arrays["t"][-1]) * (i + 1) / MAX_EVENT_LINES, "kind": "play"}
        for i in range(MAX_EVENT_LINES)
    ]
    assert len(big) <= 1.1 * len(render("force", arrays, bound, "t", "svg"))
    assert len(small) < len(big)
    assert cost < 5.0 * base_cost + 2.0


def test_renders_wait_for_a_slot_and_beyond_it_get_503_with_retry_after() -> None:
    from fastapi import HTTPException

    gate = RenderGate(slots=1, wait_s=0.2)
    release = threading.Event()

    def hold() -> None:
        with gate.slot():
            release.wait(5.0)

    holder = threading.Thread(target=hold)
    holder.start()
    time.sleep(0.05)
    with pytest.raises(HTTPException) as info, gate.slot():
        pass
    release.set()
    holder.join()
    assert info.value.status_code == 503 and info.value.headers == {"Retry-After": "10"}
    cache = BytesCache(max_bytes=10)
    made = []
    assert cache.get_or_make("k", lambda: made.append(1) or b"abc") == b"abc"
    assert cache.get_or_make("k", lambda: made.append(1) or b"abc") == b"abc"
    assert made == [1]  # rendered once
    cache.put("big", b"x" * 11)
    assert cache.get("big") is None  # over the bound: not kept


def test_a_stalled_body_is_answered_408() -> None:
    async def app(scope: Any, receive: Any, send: Any) -> None:
        await receive()  # never comes
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"late"})

    guard = GuardMiddleware(app, GuardSettings(secret=b"k" * 32, body_timeout=0.2))
    sent: list[dict[str, Any]] = []

    async def receive() -> dict[str, Any]:
        await asyncio.sleep(10.0)
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)

    scope = {
        "type": "http",
        "method": "POST",
        "path": "/api/runs",
        "headers": [
            (b"host", b"localhost"),
            (b"content-type", b"application/json"),
            (b"content-length", b"100"),
        ],
    }
    start = time.monotonic()
    asyncio.run(guard(scope, receive, send))
    assert time.monotonic() - start < 5.0
    assert sent[0]["status"] == 408
    assert len([m for m in sent if m["type"] == "http.response.start"]) == 1


def test_crash_leftovers_are_removed_when_the_store_opens(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    run_id = store.create("exp1", "paper", {})
    keep = store.run_dir(run_id) / "trace.csv"
    keep.parent.mkdir(parents=True)
    keep.write_text("t\n")
    leftovers = [
        store.run_dir(run_id) / ".trace.csv.abc123.tmp",
        store.run_dir(run_id) / "cache" / ".0123abcd-bundle.zip.x.tmp",
    ]
    for path in leftovers:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"\0" * 1000)
    again = RunStore(tmp_path)
    assert again.cleaned == 2000
    assert not any(p.exists() for p in leftovers) and keep.exists()


# --- 7. every 500 found is a 4xx ---------------------------------------------------------------
@pytest.mark.parametrize(
    "raw",
    [
        b'{"preset": "exp1", "set": {"duration": NaN}}',
        b'{"preset": "exp1", "set": {"duration": Infinity}}',
        b'{"preset": "exp1", "set": {"duration": -Infinity}}',
        b'{"preset": "exp1", "set": {"duration": 1e309}}',
        b'{"preset": "exp1", "set": {"xi1": [1e309, 1, 1, 1, 1, 1]}}',
        b'{"preset": "exp1", "set": {"\\ud800": 1.0}}',
        b'{"preset": "\\ud800"}',
        b'{"preset": "exp1", "set": {"friction": "\\udfff"}}',
        b'{"preset": "exp1", "set": {"duration": 1e308}}',
        b'{"preset": "exp1", "set": {"seed": 1000000000000000000000000000000}}',
        b"[" * 5000 + b"]" * 5000,
    ],
)
def test_odd_json_bodies_are_4xx_with_a_message(
    raw: bytes, app_and_clients: tuple[Any, TestClient, TestClient, TestClient]
) -> None:
    _, a, _, _ = app_and_clients
    r = a.post("/api/runs", content=raw, headers={"content-type": "application/json"})
    assert 400 <= r.status_code < 500, r.text
    assert r.json()["detail"]


def test_odd_names_and_imports_are_4xx(
    base: tuple[RunStore, RunRecord],
    app_and_clients: tuple[Any, TestClient, TestClient, TestClient],
) -> None:
    store, rec = base
    _, a, _, _ = app_and_clients
    run_id = a.post("/api/imports", content=zip_of(members(store, rec)), headers=ZIP).json()["id"]
    for raw in (b'{"name": "\\ud800"}', b'{"name": NaN}', b'{"name": "a\\u0000b"}'):
        r = a.patch(
            f"/api/runs/{run_id}", content=raw, headers={"content-type": "application/json"}
        )
        assert r.status_code == 422, r.text
    deep = json.dumps(rec.to_json())[:-1] + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}"
    r = a.post(
        "/api/imports",
        content=zip_of({**members(store, rec), "run.json": deep.encode()}),
        headers=ZIP,
    )
    assert r.status_code == 422 and "nested" in r.json()["detail"]
    name = "<script>alert(1)</script> $\\frac{1$"  # markup, and a mathtext that does not parse
    assert a.patch(f"/api/runs/{run_id}", json={"name": name}).status_code == 200
    other = a.post("/api/imports", content=zip_of(members(store, rec)), headers=ZIP).json()["id"]
    for path in (
        f"/api/runs/{run_id}/replay.html",
        f"/api/runs/{run_id}/figures/force.svg",
        f"/api/compare/{run_id}/{other}/figures/force.svg",
        f"/api/compare/{other}/{run_id}/figures/tracking.png",
    ):
        r = a.get(path)
        assert r.status_code == 200, path
        assert b"<script>alert" not in r.content, path


def test_the_spec_lists_the_statuses_of_the_guard(
    app_and_clients: tuple[Any, TestClient, TestClient, TestClient],
) -> None:
    _, a, _, _ = app_and_clients
    spec = a.get("/openapi.json").json()
    post_runs = spec["paths"]["/api/runs"]["post"]["responses"]
    for code in ("403", "408", "415", "413", "421", "422", "429"):
        assert code in post_runs, code
    assert "503" in spec["paths"]["/api/runs/{run_id}/figures/{name}.png"]["get"]["responses"]
    assert "202" in spec["paths"]["/api/runs/{run_id}"]["delete"]["responses"]


# --- the longer adversarial run ----------------------------------------------------------------
@pytest.mark.slow
def test_many_hostile_bundles_leave_the_server_whole(
    base: tuple[RunStore, RunRecord],
    app_and_clients: tuple[Any, TestClient, TestClient, TestClient],
) -> None:
    """Every hostile run.json, and random mutations of a good one (each field replaced by each
    odd value), through the API: every answer is 201 or 4xx, and afterwards the list loads and
    the pages of every stored run render (without the markup) or answer 4xx."""
    store, rec = base
    _, a, _, _ = app_and_clients
    good = rec.to_json()
    odd: list[Any] = [
        None,
        True,
        -1,
        10**30,
        1e308,
        "",
        "<b>x</b>",
        "x" * 5000,
        [],
        {},
        [1] * 100,
        {"<i>": 1},
        "\u202e",
        1.5,
    ]
    docs = list(hostile_docs(rec).values())
    for key in good:
        docs += [{**good, key: v} for v in odd]
    codes: dict[int, int] = {}
    for doc in docs:
        r = a.post("/api/imports", content=zip_of(members(store, rec, doc)), headers=ZIP)
        codes[r.status_code] = codes.get(r.status_code, 0) + 1
        assert r.status_code == 201 or 400 <= r.status_code < 500, r.text
    listed = a.get("/api/runs?limit=200")
    assert listed.status_code == 200
    pages = ("self", "trace.csv", "replay.html", "figure force svg", "bundle.zip")
    for info in listed.json():
        for key in pages:
            link = info["links"].get(key)
            if link is None:
                continue
            r = a.get(link)
            assert r.status_code == 200 or 400 <= r.status_code < 500, link
            assert b"<script>alert" not in r.content
    print(f"\nhostile imports: {len(docs)}; statuses {codes}")


# --- 4 and 6 in the lab: ownership in Replay & compare, lecture lesson state -----------------


def test_in_the_lab_a_client_changes_only_its_runs_and_the_teacher_all(
    base: tuple[RunStore, RunRecord], tmp_path: Path
) -> None:
    """Two real viser clients, each with the identity the relay would hand over (its ticket):
    Rename and Delete in Replay & compare refuse another's run; after the teacher token (typed
    under Replay & compare in sandbox mode) they act on it."""
    from app.lab.viser_lab import Lab
    from app.runs.store import RunStore as Store
    from tests.browser.raw_client import RawClient

    src, rec = base
    store = Store(tmp_path)
    theirs = import_bundle(store, io.BytesIO(zip_of(members(src, rec))), owner="b" * 16)
    lab = Lab(RunExecutor(store), teacher_token=TOKEN)
    clients = []
    try:
        lab.expect("ticket-a", "a" * 16, "10.0.0.1", False)
        clients.append(RawClient(f"ws://127.0.0.1:{lab.port}/?ticket=ticket-a"))
        wait_for(lambda: lab.session_count == 1)
        (session,) = lab.sessions.values()
        assert session.identity == "a" * 16 and session.address == "10.0.0.1"
        replay = session.replay
        replay.refresh_list()
        label = next(k for k, v in replay.runs.items() if v == theirs.id)
        replay.run.value = label
        replay.name.value = "not mine"
        replay._rename()
        assert "not yours" in replay.runs_msg.content
        replay._delete()
        assert "not yours" in replay.runs_msg.content
        assert store.get(theirs.id) is not None
        assert replay.token is not None
        replay.token.value = "a wrong guess"
        replay._token_entered()
        assert "not the teacher token" in replay.runs_msg.content
        replay.token.value = TOKEN
        replay._token_entered()
        assert session.teacher
        replay._rename()
        assert store.get(theirs.id).name == "not mine"  # type: ignore[union-attr]
        replay._delete()
        replay._delete()  # the second press confirms
        assert store.get(theirs.id) is None
    finally:
        for c in clients:
            c.close()
        lab.stop()


def test_a_lecture_viewer_choosing_a_lesson_does_not_change_the_teachers_windows(
    tmp_path: Path,
) -> None:
    from app.lab.viser_lab import Lab
    from tests.browser.raw_client import RawClient

    lab = Lab(RunExecutor(RunStore(tmp_path)), lecture=True, teacher_token=TOKEN)
    clients = []
    try:
        clients = [RawClient(f"ws://127.0.0.1:{lab.port}") for _ in range(2)]
        wait_for(lambda: lab.session_count == 2)
        viewer, teacher = (lab.sessions[cid] for cid in sorted(lab.sessions))
        teacher.panel.token.value = TOKEN  # type: ignore[union-attr]
        teacher.panel._token_entered()
        assert teacher.is_teacher and not viewer.is_teacher
        teacher.lesson_panel.select("friction")
        windows = teacher.worker.metric_windows
        assert windows  # the teacher's lesson measures its windows
        for lesson in ("slower", "curved", None):
            viewer.lesson_panel.select(lesson)
            assert teacher.worker.metric_windows == windows  # the viewer's choice is its own
        assert viewer.lesson_panel.lesson is None and teacher.lesson_panel.lesson is not None
    finally:
        for c in clients:
            c.close()
        lab.stop()


# --- the whole server: the relay, Origin, identity through the relay, sessions per address ----
def test_the_served_lab_holds_hostile_input_and_carries_identity(
    base: tuple[RunStore, RunRecord], tmp_path: Path
) -> None:
    """A real `forcelab serve` over a data directory holding a damaged row: hostile bundles are
    refused; then the run list loads and a new lab session starts, and GET /api/live shows it
    to the page whose cookie opened it (the relay handed its identity to the session) and to no
    other client. A websocket from a foreign Origin is refused; a second session from one
    address beyond its bound gets the message and no loop."""
    import httpx
    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    from tests.browser.raw_client import RawClient
    from tests.serving import TEACHER_HEADERS, server_process

    src, rec = base
    RunStore(tmp_path)  # the tables
    with sqlite3.connect(tmp_path / "forcelab.sqlite") as db:
        db.execute(
            "INSERT INTO runs (id, source, preset, controller, settings, status, created) "
            "VALUES ('00000000dead', 'import', 'exp1', 'paper', '{}', 'done', 1e300)"
        )
    env = {"FORCELAB_MAX_SESSIONS_PER_ADDRESS": "1"}
    with (
        server_process(tmp_path, env=env) as (url, _),
        httpx.Client(base_url=url, timeout=60) as page,
        httpx.Client(base_url=url, timeout=60) as stranger,
        httpx.Client(base_url=url, timeout=60, headers=TEACHER_HEADERS) as teacher,
    ):
        docs = hostile_docs(rec)  # the three of the report (all: the in-process test above)
        for what in ("html event kind", "created out of range", "200 000 events"):
            archive = zip_of(members(src, rec, docs[what]))
            r = page.post("/api/imports", content=archive, headers=ZIP)
            assert r.status_code == 422, what
        assert page.get("/api/runs").status_code == 200
        ws_url = url.replace("http://", "ws://") + "/lab"
        protocol = f"viser-v{viser.__version__}"
        with pytest.raises(InvalidStatus):
            connect(
                ws_url,
                subprotocols=[protocol],
                additional_headers={"Origin": "http://evil.example"},
            )  # type: ignore[list-item]
        cookie = "; ".join(f"{k}={v}" for k, v in page.cookies.items())
        headers = {"Cookie": cookie, "Origin": url}
        with connect(
            ws_url, subprotocols=[protocol], max_size=None, additional_headers=headers
        ) as ws:  # type: ignore[list-item]
            assert ws.recv(timeout=30)
            import msgspec

            from tests.test_app_api import CAMERA

            ws.send(msgspec.msgpack.encode(CAMERA))
            wait_for(lambda: len(page.get("/api/live").json()) == 1, 60.0)
            assert stranger.get("/api/live").json() == []  # not the stranger's session
            assert len(teacher.get("/api/live").json()) == 1
            second = RawClient(ws_url, read_gui=True)
            try:
                wait_for(
                    lambda: any("This address has 1 lab sessions" in c for c in second.contents)
                )
                assert len(teacher.get("/api/live").json()) == 1  # no loop for the second
            finally:
                second.close()


def test_an_oversized_websocket_message_closes_that_socket_only(tmp_path: Path) -> None:
    """uvicorn's ws_max_size is app.web.limits.MAX_WS_MESSAGE (not its 16 MiB default): a
    message over it closes that socket (1009, message too big); another lab socket goes on."""
    import httpx
    import msgspec
    import viser
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    from app.web.limits import MAX_WS_MESSAGE
    from tests.serving import server_process
    from tests.test_app_api import CAMERA

    with server_process(tmp_path) as (url, _), httpx.Client(base_url=url, timeout=60) as page:
        assert page.get("/api/health").status_code == 200
        ws_url = url.replace("http://", "ws://") + "/lab"
        cookie = "; ".join(f"{k}={v}" for k, v in page.cookies.items())
        headers = {"Cookie": cookie, "Origin": url}
        protocol = f"viser-v{viser.__version__}"

        def open_socket() -> Any:
            return connect(
                ws_url, subprotocols=[protocol], max_size=None, additional_headers=headers
            )  # type: ignore[list-item]

        with open_socket() as good, open_socket() as bad:
            assert good.recv(timeout=30) and bad.recv(timeout=30)
            bad.send(b"\0" * (MAX_WS_MESSAGE + 1))
            with pytest.raises(ConnectionClosed) as closed:
                while True:
                    bad.recv(timeout=30)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009
            good.send(msgspec.msgpack.encode(CAMERA))  # a legitimate message still goes through
            assert good.recv(timeout=30)
