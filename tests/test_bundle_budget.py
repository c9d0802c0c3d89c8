"""A bundle of at most 10 MB (issue 17, item 9): whole and exact when it fits, else decimated
and saying so, the full-rate arrays beside it.

The default suite scales the budget down to a short run (exp1, 5 s, 500 samples, with events
off the decimation's grid) instead of running sec5: app.runs.bundle.BUDGET is set to the run's
full bundle minus 70 % of its trace.npz, so that the whole trace does not fit. sec5 as printed
against the real 10 MB is tests/test_bundles.py's slow test (and benchmarks/bundle.py).
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.runs import bundle as bundle_module
from app.runs.bundle import (
    BundleError,
    bundle_file,
    fitted_trace,
    import_bundle,
    kept_rows,
    npz_bytes,
    read_bundle,
)
from app.runs.export import replay_html
from app.runs.jobs import RunExecutor
from app.runs.replay import list_label, load_run
from app.runs.store import RunRecord, RunStore
from app.web.api import make_router
from app.web.costly import RenderGate
from sim.engine.runner import Event, Trace, run
from sim.experiments import PRESETS, with_overrides

#: Events at sample instants that are not multiples of any k tried here (nor their neighbours).
EVENT_TIMES = (1.23, 2.57, 3.01)


def members_of(data: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def page_data(html: str) -> dict[str, Any]:
    match = re.search(r"const DATA = (\{.*?\});\n", html, re.S)
    assert match, "the page carries its data inline"
    data: dict[str, Any] = json.loads(match.group(1))
    return data


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> RunStore:
    return RunStore(tmp_path_factory.mktemp("budget"))


@pytest.fixture(scope="module")
def rec(store: RunStore) -> RunRecord:
    """exp1 for 5 s (500 samples) with a pause, a play and a gain change off the k-grid."""
    trace = run(with_overrides(PRESETS["exp1"], {"duration": 5.0}))
    events = [
        Event(0.0, "load", {"preset": "exp1"}),
        Event(EVENT_TIMES[0], "pause", {}),
        Event(EVENT_TIMES[1], "play", {}),
        Event(EVENT_TIMES[2], "gains", {"xi2": 0.002}),
    ]
    shaped = Trace("exp1", "paper", trace.T, trace.data, events, {})
    rid = store.create("exp1", "paper", {"duration": 5.0})
    RunExecutor(store)._finish(rid, shaped)
    got = store.get(rid)
    assert got is not None and got.status == "done"
    return got


@pytest.fixture(scope="module")
def full_archive(store: RunStore, rec: RunRecord) -> bytes:
    return bundle_file(store, rec, full=True).read_bytes()


@pytest.fixture(scope="module")
def budget(full_archive: bytes) -> Iterator[int]:
    """The budget scaled to this run: its whole trace does not fit."""
    npz = len(members_of(full_archive)["trace.npz"])
    scaled = len(full_archive) - int(0.7 * npz)
    saved = bundle_module.BUDGET
    bundle_module.BUDGET = scaled
    try:
        yield scaled
    finally:
        bundle_module.BUDGET = saved


@pytest.fixture(scope="module")
def light(store: RunStore, rec: RunRecord, budget: int) -> bytes:
    return bundle_file(store, rec).read_bytes()


def rows_of(full_t: np.ndarray, kept_t: np.ndarray) -> np.ndarray:
    """The row of the full trace each kept sample is (its time is one of the full trace's)."""
    rows = np.searchsorted(full_t, kept_t)
    assert np.array_equal(full_t[rows], kept_t), "a kept time that is no sample of the run"
    return rows


# --- a run that fits is bundled whole ----------------------------------------------------------
def test_a_bundle_that_fits_is_whole_and_exact(store: RunStore, rec: RunRecord) -> None:
    """exp1 as the budget of 10 MB sees it: every sample, bit for bit, and run.json says so."""
    data = bundle_file(store, rec).read_bytes()  # (the module's scaled budget is not set yet)
    assert len(data) <= 10_000_000
    members = members_of(data)
    assert json.loads(members["run.json"])["decimation"] is None
    assert members["trace.npz"] == store.trace_npz(rec.id).read_bytes()  # the very file
    got = read_bundle(io.BytesIO(data))
    arrays = store.load_arrays(rec.id)
    for key in arrays:
        np.testing.assert_array_equal(got.arrays[key], arrays[key], strict=True)
    assert "every sample (500 at T = 10 ms)" in members["README.txt"].decode()
    assert page_data(members["replay.html"].decode())["runs"][0]["trace"]["decimated"] is False


# --- a run that does not fit carries a decimated trace -------------------------------------------
def test_the_decimated_bundle_fits_and_states_k(light: bytes, budget: int, rec: RunRecord) -> None:
    assert len(light) <= budget
    members = members_of(light)
    dec = json.loads(members["run.json"])["decimation"]
    assert dec is not None and dec["every"] >= 2 and dec["samples"] == 500
    assert dec["T"] == pytest.approx(0.01)
    with np.load(io.BytesIO(members["trace.npz"])) as npz:
        assert len(npz["t"]) == dec["kept"] < 500
    k = dec["every"]
    th = {2: "2nd", 3: "3rd"}.get(k, f"{k}th")
    text = f"every {th} sample of 500 (T = 10 ms)"
    readme = members["README.txt"].decode()
    assert "DECIMATED" in readme and text in readme
    page = page_data(members["replay.html"].decode())["runs"][0]["trace"]
    assert page["decimated"] is True and text in page["text"], page
    assert "drawn from all 500 samples" in page["text"]
    assert f"to fit {budget / 1e6:g} MB" in page["text"] and f"to fit {budget / 1e6:g} MB" in readme


def test_the_decimated_trace_keeps_first_last_and_event_samples_exactly(
    store: RunStore, rec: RunRecord, light: bytes
) -> None:
    """Rows of the run, never made: every kept value is the stored float64 of its row; the
    first and last samples, every k-th one, and the samples around each event are there."""
    full = store.load_arrays(rec.id)
    got = read_bundle(io.BytesIO(light))
    dec = got.record.decimation
    assert dec is not None
    rows = rows_of(full["t"], got.arrays["t"])
    for key, value in full.items():
        expected = value if key == "T" else value[rows]
        np.testing.assert_array_equal(got.arrays[key], expected, strict=True)
    assert rows[0] == 0 and rows[-1] == 499
    assert set(range(0, 500, dec["every"])) <= set(rows.tolist())
    for t in EVENT_TIMES:
        at = int(np.argmin(np.abs(full["t"] - t)))
        assert {at - 1, at, at + 1} <= set(rows.tolist()), t
        assert at % dec["every"] != 0  # (the test's events are off the grid)


def test_k_is_the_smallest_that_fits(store: RunStore, rec: RunRecord) -> None:
    arrays = store.load_arrays(rec.id)
    whole = store.trace_npz(rec.id).stat().st_size
    budget = whole // 3
    data, dec = fitted_trace(store, rec, arrays, budget)
    assert dec is not None and len(data) <= budget
    k = dec["every"]
    marks = [t for t in (0.0, *EVENT_TIMES)]
    smaller = kept_rows(arrays["t"], marks, k - 1)
    assert len(npz_bytes({key: v if key == "T" else v[smaller] for key, v in arrays.items()})) > (
        budget
    )
    assert len(kept_rows(arrays["t"], marks, k)) == dec["kept"]
    # a budget the whole trace fits: the stored file itself, no decimation
    same, none = fitted_trace(store, rec, arrays, whole)
    assert none is None and same == store.trace_npz(rec.id).read_bytes()


def test_kept_rows_are_in_order_without_repeats() -> None:
    t = np.arange(10) * 0.5
    rows = kept_rows(t, [1.5, 1.6, 4.5, 99.0], 4)
    assert rows.tolist() == [0, 2, 3, 4, 8, 9]  # 0, 4, 8 by k; 2-4 around 1.5 (and 1.6); 9 last


# --- the full-rate arrays beside it ------------------------------------------------------------
def test_the_full_bundle_is_exact_whatever_the_budget(
    store: RunStore, rec: RunRecord, budget: int
) -> None:
    data = bundle_file(store, rec, full=True).read_bytes()
    assert len(data) > budget
    members = members_of(data)
    assert json.loads(members["run.json"])["decimation"] is None
    assert members["trace.npz"] == store.trace_npz(rec.id).read_bytes()


def test_the_routes_serve_the_light_the_full_bundle_and_the_arrays(
    store: RunStore, rec: RunRecord, light: bytes, budget: int
) -> None:
    app = FastAPI()
    app.include_router(make_router(store, RunExecutor(store)))
    with TestClient(app) as http:
        info = http.get(f"/api/runs/{rec.id}").json()
        assert info["decimation"] is None  # the stored run holds every sample
        assert info["links"]["trace.npz"] == f"/api/runs/{rec.id}/trace.npz"
        npz = http.get(info["links"]["trace.npz"])
        assert npz.status_code == 200
        assert npz.content == store.trace_npz(rec.id).read_bytes()
        default = http.get(f"/api/runs/{rec.id}/bundle.zip")
        assert default.status_code == 200 and default.content == light
        full = http.get(info["links"]["bundle.zip full"])
        assert full.status_code == 200 and len(full.content) > budget
        assert "-full.zip" in full.headers["content-disposition"]
        assert members_of(full.content)["trace.npz"] == npz.content
        assert http.get("/api/runs/ffffffffffff/trace.npz").status_code == 404


def test_the_full_bundle_waits_for_a_render_slot_like_the_other_costly_answers(
    store: RunStore, rec: RunRecord, budget: int
) -> None:
    """app.web.costly: a full bundle not made yet is made under the render gate; with every
    slot taken the request is a 503 with Retry-After, not a second build at once."""
    gate = RenderGate(slots=1, wait_s=0.2)
    app = FastAPI()
    app.include_router(make_router(store, RunExecutor(store), gate=gate))
    for made in (store.run_dir(rec.id) / "cache").glob("*-bundle-full.zip"):
        made.unlink()
    with TestClient(app) as http, gate.slot():
        busy = http.get(f"/api/runs/{rec.id}/bundle.zip?full=true")
        assert busy.status_code == 503 and "Retry-After" in busy.headers
    with TestClient(app) as http:
        assert http.get(f"/api/runs/{rec.id}/bundle.zip?full=true").status_code == 200


# --- importing a decimated bundle ----------------------------------------------------------------
def test_a_decimated_bundle_imports_marked_as_decimated(
    store: RunStore, rec: RunRecord, light: bytes, budget: int
) -> None:
    got = read_bundle(io.BytesIO(light))
    imported = import_bundle(store, io.BytesIO(light))
    try:
        dec = imported.decimation
        assert dec is not None and dec == got.record.decimation
        assert store.get(imported.id) == imported  # the store keeps it
        arrays = store.load_arrays(imported.id)
        for key in got.arrays:
            np.testing.assert_array_equal(arrays[key], got.arrays[key], strict=True)
        # the run list, the lab's replay and the offline page say so
        assert f"decimated: every {dec['every']}" in list_label(imported)
        assert "decimated" not in list_label(rec)
        assert load_run(store, imported.id).decimation == dec
        page = page_data(replay_html(store, imported))["runs"][0]["trace"]
        assert page["decimated"] and "imported from a bundle decimated" in page["text"]
        assert "of 500" in page["text"]
        # bundled again: it fits, so it stays as it is, still marked
        again = members_of(bundle_file(store, imported).read_bytes())
        assert json.loads(again["run.json"])["decimation"] == dec
        assert "imported from a decimated bundle" in again["README.txt"].decode()
    finally:
        store.delete(imported.id)


@pytest.mark.parametrize(
    "change, words",
    [
        ({"kept": 7}, "decimation.kept = 7, but trace.npz has"),
        ({"every": 1}, "decimation.every is not an integer"),
        ({"every": "3"}, "decimation.every is not an integer"),
        ({"T": 0.02}, "decimation.T = 0.02 is not trace.npz's T"),
        ({"samples": 10**12}, "decimation.samples is not an integer"),
        ({"extra": 1}, "decimation is not null or an object"),
    ],
)
def test_import_refuses_a_decimation_that_does_not_match(
    store: RunStore, light: bytes, change: dict[str, Any], words: str
) -> None:
    members = members_of(light)
    doc = json.loads(members["run.json"])
    doc["decimation"] = {**doc["decimation"], **change}
    members["run.json"] = json.dumps(doc).encode()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    before = {r.id for r in store.list(200)}
    with pytest.raises(BundleError, match=re.escape(words)):
        import_bundle(store, io.BytesIO(buf.getvalue()))
    assert {r.id for r in store.list(200)} == before


def test_a_bundle_of_format_2_without_decimation_reads_as_whole(
    store: RunStore, rec: RunRecord, tmp_path: Path
) -> None:
    doc = rec.to_json()
    del doc["decimation"]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("run.json", json.dumps(doc))
        zf.writestr("trace.npz", store.trace_npz(rec.id).read_bytes())
    assert read_bundle(io.BytesIO(buf.getvalue())).record.decimation is None
