"""Run bundles: the archive, its strict import, comparison figures and the offline replay page."""

from __future__ import annotations

import io
import json
import re
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.runs import bundle as bundle_module
from app.runs.bundle import (
    MEMBERS,
    REQUIRED,
    BundleError,
    bundle_file,
    import_bundle,
    read_bundle,
    record_key,
)
from app.runs.export import FPS, MAX_PLOT_POINTS, cluster, replay_html
from app.runs.figures import FIGURES, Other, aligned, render
from app.runs.jobs import RunExecutor
from app.runs.store import RunRecord, RunStore, json_safe
from sim.engine.runner import SCALAR_COLUMNS, VECTOR_COLUMNS, Event, Trace, run
from sim.engine.trace import ADDED_COLUMNS
from sim.experiments import PRESETS, with_overrides
from sim.model.robot import A465, LINK_NAMES


def store_run(store: RunStore, preset: str, settings: dict[str, Any], name: str = "") -> RunRecord:
    trace = run(with_overrides(PRESETS[preset], settings))
    executor = RunExecutor(store)
    executor._finish(rid := store.create(preset, "paper", settings, name=name), trace)
    rec = store.get(rid)
    assert rec is not None and rec.status == "done"
    return rec


@pytest.fixture(scope="module")
def stored(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunStore, RunRecord, RunRecord]:
    """A store with exp1 (0.3 s, named) and exp2 (0.25 s): two runs to bundle and compare."""
    store = RunStore(tmp_path_factory.mktemp("bundles"))
    a = store_run(store, "exp1", {"duration": 0.3}, name="exp1 short")
    b = store_run(store, "exp2", {"duration": 0.25})
    return store, a, b


@pytest.fixture(scope="module")
def archive(stored: tuple[RunStore, RunRecord, RunRecord]) -> bytes:
    store, a, _ = stored
    return bundle_file(store, a).read_bytes()


def zip_of(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def members_of(archive: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(archive)) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


# --- the archive -------------------------------------------------------------------------------
def test_a_bundle_holds_every_member(archive: bytes) -> None:
    assert set(members_of(archive)) == set(MEMBERS) - {"trace.csv"}  # CSV: older bundles only


def test_the_trace_is_a_compressed_npz_stored_as_it_is(archive: bytes) -> None:
    """trace.npz is deflated inside (np.load reads it), not deflated a second time outside; the
    README says where the CSV comes from."""
    with zipfile.ZipFile(io.BytesIO(archive)) as zf:
        assert zf.getinfo("trace.npz").compress_type == zipfile.ZIP_STORED
        inner = zipfile.ZipFile(io.BytesIO(zf.read("trace.npz")))
        readme = zf.read("README.txt").decode()
    assert {i.compress_type for i in inner.infolist()} == {zipfile.ZIP_DEFLATED}
    assert sum(i.compress_size for i in inner.infolist()) < sum(
        i.file_size for i in inner.infolist()
    )
    assert "forcelab csv" in readme and "/trace.csv" in readme and "np.load" in readme


def test_an_older_stores_uncompressed_trace_is_bundled_compressed(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    rec = store_run(store, "exp1", {"duration": 0.1})
    arrays = store.load_arrays(rec.id)
    with zipfile.ZipFile(store.trace_npz(rec.id)) as zf:  # this store writes it compressed
        assert {i.compress_type for i in zf.infolist()} == {zipfile.ZIP_DEFLATED}
    with open(store.trace_npz(rec.id), "wb") as fh:  # as a store before FORMAT 2 wrote it
        np.savez(fh, **arrays)
    with zipfile.ZipFile(bundle_file(store, rec)) as zf:
        inner = zipfile.ZipFile(io.BytesIO(zf.read("trace.npz")))
        assert {i.compress_type for i in inner.infolist()} == {zipfile.ZIP_DEFLATED}
    got = read_bundle(bundle_file(store, rec))
    for key in arrays:
        np.testing.assert_array_equal(got.arrays[key], arrays[key])


def test_forcelab_csv_writes_the_stores_csv_from_a_bundle(
    stored: tuple[RunStore, RunRecord, RunRecord], archive: bytes, tmp_path: Path
) -> None:
    from app.cli import main

    store, a, _ = stored
    zipped = tmp_path / "run.zip"
    zipped.write_bytes(archive)
    out = tmp_path / "trace.csv"
    assert main(["csv", str(zipped), "--out", str(out)]) == 0
    assert out.read_bytes() == store.ensure_csv(a.id).read_bytes()
    (tmp_path / "bad.zip").write_bytes(b"not a zip")
    assert main(["csv", str(tmp_path / "bad.zip"), "--out", str(out)]) == 2


def test_run_json_has_every_field_of_the_record(
    stored: tuple[RunStore, RunRecord, RunRecord], archive: bytes
) -> None:
    _, a, _ = stored
    doc = json.loads(members_of(archive)["run.json"])
    assert doc == json_safe(a.to_json())
    assert set(doc) >= {"settings", "events", "metrics", "seed", "code_version", "status", "name"}
    assert doc["name"] == "exp1 short"
    assert doc["seed"] == 0


def test_the_figures_of_a_bundle_are_png_and_svg(archive: bytes) -> None:
    files = members_of(archive)
    for name in FIGURES:
        assert files[f"figures/{name}.png"][:8] == b"\x89PNG\r\n\x1a\n"
        assert b"<svg" in files[f"figures/{name}.svg"][:400]


def test_a_rename_makes_a_new_bundle(stored: tuple[RunStore, RunRecord, RunRecord]) -> None:
    store, a, _ = stored
    first = bundle_file(store, a)
    renamed = store.rename(a.id, "renamed for the test")
    try:
        assert record_key(renamed) != record_key(a)
        second = bundle_file(store, renamed)
        doc = json.loads(members_of(second.read_bytes())["run.json"])
        assert doc["name"] == "renamed for the test"
        assert not first.exists()  # the stale bundle is gone
    finally:
        store.rename(a.id, a.name)


def test_a_bundle_reads_back_to_the_same_record_and_arrays(
    stored: tuple[RunStore, RunRecord, RunRecord], archive: bytes
) -> None:
    store, a, _ = stored
    got = read_bundle(io.BytesIO(archive))
    assert got.record.to_json() == a.to_json()
    arrays = store.load_arrays(a.id)
    assert set(got.arrays) == set(arrays)
    for key in arrays:
        np.testing.assert_array_equal(got.arrays[key], arrays[key])


def test_an_older_bundle_with_its_csv_is_still_read(
    stored: tuple[RunStore, RunRecord, RunRecord],
) -> None:
    """FORMAT 1: trace.csv beside an uncompressed trace.npz, the whole archive deflated."""
    store, a, _ = stored
    old = zip_of(
        {
            "run.json": json.dumps(json_safe(a.to_json())).encode(),
            "trace.csv": store.ensure_csv(a.id).read_bytes(),
            "trace.npz": store.trace_npz(a.id).read_bytes(),
        }
    )
    got = read_bundle(io.BytesIO(old))
    arrays = store.load_arrays(a.id)
    for key in arrays:
        np.testing.assert_array_equal(got.arrays[key], arrays[key])


def test_a_bundle_from_before_the_sliding_mode_columns_imports_with_them_nan(
    stored: tuple[RunStore, RunRecord, RunRecord], archive: bytes
) -> None:
    """A bundle made before sim.engine.trace.ADDED_COLUMNS (s, s_d, s1, sigma) has neither those
    arrays nor those CSV columns: it still imports, with them NaN; one that lacks only some of
    them is refused."""
    store, a, _ = stored
    members = members_of(archive)
    with np.load(io.BytesIO(members["trace.npz"])) as npz:
        arrays: dict[str, Any] = {k: npz[k] for k in npz.files if k not in ADDED_COLUMNS}
    header = list(SCALAR_COLUMNS) + [
        c for key, cols in VECTOR_COLUMNS.items() if key not in ADDED_COLUMNS for c in cols
    ]
    members["trace.npz"] = npz_bytes(arrays)
    members["trace.csv"] = (",".join(header) + "\n").encode()  # FORMAT 1's CSV, its header
    rec = import_bundle(store, io.BytesIO(zip_of(members)))
    got = store.load_arrays(rec.id)
    n = len(arrays["t"])
    for key in ADDED_COLUMNS:
        assert got[key].shape == (n, 6) and np.all(np.isnan(got[key])), key
    for key in arrays:
        np.testing.assert_array_equal(got[key], arrays[key])
    store.delete(rec.id)
    with np.load(io.BytesIO(members_of(archive)["trace.npz"])) as npz:
        partial = {k: npz[k] for k in npz.files if k != "sigma"}
    members["trace.npz"] = npz_bytes(partial)
    del members["trace.csv"]
    refused(store, zip_of(members), r"missing columns \['sigma'\]")


def test_an_import_is_a_new_run_with_the_same_trace(
    stored: tuple[RunStore, RunRecord, RunRecord], archive: bytes
) -> None:
    store, a, _ = stored
    rec = import_bundle(store, io.BytesIO(archive))
    assert rec.id != a.id
    assert rec.source == "import"
    assert (rec.name, rec.preset, rec.settings, rec.events) == (
        a.name,
        a.preset,
        a.settings,
        a.events,
    )
    assert rec.metrics == a.metrics
    assert store.ensure_csv(rec.id).read_bytes() == store.ensure_csv(a.id).read_bytes()
    store.delete(rec.id)


def test_the_events_of_a_live_run_reach_its_bundle(tmp_path: Path) -> None:
    """Whatever events the trace has (here the lab's pauses) are stored and bundled."""
    store = RunStore(tmp_path)
    trace = run(with_overrides(PRESETS["exp1"], {"duration": 0.1}))
    events = [
        Event(0.0, "load", {"preset": "exp1"}),
        Event(0.03, "pause", {}),
        Event(0.03, "play", {}),
        Event(0.05, "gains", {"xi2": 0.002}),
    ]
    live = Trace("exp1", "paper", trace.T, trace.data, events, {"live": True, "surface": "plane"})
    rid = RunExecutor(store).save_live(live, name="paused once")
    deadline = time.monotonic() + 60
    while (rec := store.get(rid)) is not None and rec.status != "done":
        assert time.monotonic() < deadline and rec.status != "failed", rec
        time.sleep(0.05)
    assert rec is not None
    assert [e["kind"] for e in rec.events or []] == ["load", "pause", "play", "gains"]
    doc = json.loads(members_of(bundle_file(store, rec).read_bytes())["run.json"])
    assert [e["kind"] for e in doc["events"]] == ["load", "pause", "play", "gains"]
    assert doc["name"] == "paused once"
    page = replay_data(replay_html(store, rec))
    assert [e["kind"] for e in page["runs"][0]["events"]] == ["pause", "play", "gains"]


# --- imports that are refused ---------------------------------------------------------------
def refused(store: RunStore, data: bytes, words: str) -> None:
    before = {r.id for r in store.list(200)}
    dirs = set((store.data_dir / "runs").iterdir())
    with pytest.raises(BundleError, match=words):
        import_bundle(store, io.BytesIO(data))
    assert {r.id for r in store.list(200)} == before
    assert set((store.data_dir / "runs").iterdir()) == dirs


@pytest.mark.parametrize(
    "evil", ["../evil.txt", "/etc/evil", "figures/../../evil.png", "run.json/../x", "notes.txt"]
)
def test_import_refuses_names_outside_the_bundle(
    stored: tuple[RunStore, RunRecord, RunRecord], archive: bytes, evil: str
) -> None:
    store, _, _ = stored
    members = members_of(archive)
    members[evil] = b"x"
    refused(store, zip_of(members), "unexpected members")
    assert not (store.data_dir.parent / "evil.txt").exists()


@pytest.mark.parametrize("missing", REQUIRED)
def test_import_refuses_a_bundle_without_a_required_member(
    stored: tuple[RunStore, RunRecord, RunRecord], archive: bytes, missing: str
) -> None:
    store, _, _ = stored
    members = members_of(archive)
    del members[missing]
    refused(store, zip_of(members), "missing members")


def test_import_refuses_too_large_archives_and_contents(
    stored: tuple[RunStore, RunRecord, RunRecord],
    archive: bytes,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    store, _, _ = stored
    monkeypatch.setattr(bundle_module, "MAX_ARCHIVE_BYTES", len(archive) - 1)
    refused(store, archive, "at most")
    monkeypatch.setattr(bundle_module, "MAX_ARCHIVE_BYTES", len(archive))
    members = members_of(archive)
    unpacked = sum(len(v) for v in members.values())
    monkeypatch.setattr(bundle_module, "MAX_UNPACKED_BYTES", unpacked - 1)
    refused(store, archive, "unpack to more")


def test_import_refuses_an_npz_whose_arrays_unpack_too_large(
    stored: tuple[RunStore, RunRecord, RunRecord],
    archive: bytes,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The sizes trace.npz's members declare are bounded before one is decompressed: a real
    array followed by more than MAX_NPZ_BYTES of zeros (about 100 kB compressed; numpy alone
    would read the array and never look at the rest) is refused, and so is a real trace under a
    lower limit."""
    store, _, _ = stored
    members = members_of(archive)
    with np.load(io.BytesIO(members["trace.npz"])) as npz:
        arrays = {k: npz[k] for k in npz.files}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as inner:
        for key, value in arrays.items():
            with inner.open(f"{key}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, value)
                if key == "q":  # more zeros than MAX_NPZ_BYTES: the row's width sets it
                    for _ in range(bundle_module.MAX_NPZ_BYTES // (1 << 20) + 1):
                        fh.write(bytes(1 << 20))
    padded = buf.getvalue()
    assert len(padded) < len(members["trace.npz"]) + 200_000  # a small file ...
    refused(store, zip_of({**members, "trace.npz": padded}), "unpack to")
    unpacked = sum(v.nbytes for v in arrays.values())
    monkeypatch.setattr(bundle_module, "MAX_NPZ_BYTES", unpacked - 1)
    assert len(members["trace.npz"]) < unpacked - 1  # compressed: the outer check passes
    refused(store, archive, "unpack to")


def test_import_refuses_what_is_not_a_zip(stored: tuple[RunStore, RunRecord, RunRecord]) -> None:
    refused(stored[0], b"PK\x03\x04 not really a zip", "not a zip")


def npz_bytes(arrays: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda m, d, a: d.update(preset="exp9"), "unknown preset"),
        (lambda m, d, a: d.update(controller="pid"), "unknown controller"),
        (lambda m, d, a: d.update(status="running"), "only done runs"),
        (lambda m, d, a: d.update(name="x" * 81), "name"),
        (lambda m, d, a: d.update(events=[{"kind": "no time"}]), "events"),
        (lambda m, d, a: d.pop("settings"), "settings"),
        (lambda m, d, a: a.update(t=np.array([1, 2], dtype=object)), "trace.npz"),
        (lambda m, d, a: a.update(q=a["q"][:, :3]), "shape"),
        (lambda m, d, a: a.pop("lambda"), "missing columns"),
        (lambda m, d, a: a.update(extra=np.zeros(3)), "unexpected"),
        (lambda m, d, a: m.update({"trace.csv": b"a,b\n1,2\n"}), "columns"),
        (lambda m, d, a: m.update({"run.json": b"{not json"}), "not JSON"),
    ],
)
def test_import_refuses_a_bundle_of_the_wrong_shape(
    stored: tuple[RunStore, RunRecord, RunRecord], archive: bytes, change: Any, words: str
) -> None:
    store, _, _ = stored
    members = members_of(archive)
    doc = json.loads(members["run.json"])
    with np.load(io.BytesIO(members["trace.npz"])) as npz:
        arrays: dict[str, Any] = {k: npz[k] for k in npz.files}
    members["run.json"] = json.dumps(doc).encode()
    members["trace.npz"] = npz_bytes(arrays)
    change(members, doc, arrays)
    if members["run.json"] != b"{not json":
        members["run.json"] = json.dumps(doc).encode()
    if members.get("trace.csv") != b"a,b\n1,2\n":  # an older bundle's CSV of other columns
        members["trace.npz"] = npz_bytes(arrays)
    refused(store, zip_of(members), words)


# --- comparison figures -----------------------------------------------------------------------
def test_b_is_interpolated_onto_the_times_of_a() -> None:
    t_a = np.linspace(0.0, 1.0, 11)
    t_b = np.linspace(0.05, 0.8, 7)
    y = aligned(t_a, t_b, 3.0 * t_b - 1.0)
    inside = (t_a >= 0.05) & (t_a <= 0.8)
    np.testing.assert_allclose(y[inside], 3.0 * t_a[inside] - 1.0)  # exact on a straight line
    assert np.isnan(y[~inside]).all()


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_a_comparison_draws_both_runs_in_every_panel(
    stored: tuple[RunStore, RunRecord, RunRecord], name: str
) -> None:
    store, a, b = stored
    other = Other(store.load_arrays(b.id), b.events or [], "b")
    svg = render(name, store.load_arrays(a.id), [], "t", "svg", other).decode()
    keys = [s.key for p in FIGURES[name].panels for s in p.series]
    for key in keys:
        assert f'id="a-{key}"' in svg
        assert f'id="b-{key}"' in svg
    diff = render(name, store.load_arrays(a.id), [], "t", "svg", other, diff=True).decode()
    for key in keys:
        assert f'id="diff-{key}"' in diff
        assert f'id="a-{key}"' not in diff


def test_the_difference_of_a_run_with_itself_is_zero(
    stored: tuple[RunStore, RunRecord, RunRecord],
) -> None:
    from matplotlib.figure import Figure

    from app.runs.figures import draw

    store, a, _ = stored
    arrays = store.load_arrays(a.id)
    fig = Figure()
    draw(fig, FIGURES["force"], arrays, [], Other(arrays, [], "same"), diff=True)
    for ax in fig.axes:
        for line in ax.get_lines():
            if str(line.get_gid()).startswith("diff-"):
                y = np.asarray(line.get_ydata(), dtype=float)
                assert np.nanmax(np.abs(y)) == 0.0


# --- the offline replay page --------------------------------------------------------------------
def replay_data(html: str) -> dict[str, Any]:
    match = re.search(r"const DATA = (\{.*?\});\n", html, re.S)
    assert match, "the page carries its data inline"
    data: dict[str, Any] = json.loads(match.group(1))
    return data


def test_the_replay_page_needs_no_network(stored: tuple[RunStore, RunRecord, RunRecord]) -> None:
    store, a, b = stored
    for html in (replay_html(store, a), replay_html(store, a, b)):
        assert "http:" not in html and "https:" not in html and "//cdn" not in html
        assert not re.search(r"<(link|img|iframe|object)\b", html)
        assert not re.search(r"\b(src|href)\s*=", html)
        assert "default-src 'none'" in html  # and the browser is told to load nothing


def test_the_replay_poses_are_the_robots_at_the_traced_joint_angles(
    stored: tuple[RunStore, RunRecord, RunRecord],
) -> None:
    store, a, _ = stored
    data = replay_data(replay_html(store, a))
    (run_a,) = data["runs"]
    frames = run_a["frames"]
    arrays = store.load_arrays(a.id)
    t = arrays["t"]
    assert len(frames["t"]) == int(np.ceil((t[-1] - t[0]) * FPS)) + 1
    assert len(frames["poses"]) == 84 * len(frames["t"])  # 7 links, R and p
    robot = A465()
    k = len(frames["t"]) // 2
    i = int(np.searchsorted(t, frames["t"][k] + 1e-9, side="right")) - 1
    poses = robot.link_poses(arrays["q"][i])
    row = np.asarray(frames["poses"][84 * k : 84 * (k + 1)]).reshape(7, 12)
    for j, name in enumerate(LINK_NAMES):
        np.testing.assert_allclose(row[j, :9], poses[name][:3, :3].reshape(-1), atol=1e-5)
        np.testing.assert_allclose(row[j, 9:], poses[name][:3, 3], atol=1e-5)
    assert data["links"] == list(LINK_NAMES)
    assert len(run_a["series"]["t"]) == min(len(t), MAX_PLOT_POINTS)
    assert run_a["name"] == "exp1 short"


def test_a_comparison_page_carries_both_runs(stored: tuple[RunStore, RunRecord, RunRecord]) -> None:
    store, a, b = stored
    data = replay_data(replay_html(store, a, b))
    assert [r["id"] for r in data["runs"]] == [a.id, b.id]
    assert data["runs"][1]["preset"] == "exp2"


def test_vertex_clustering_keeps_a_valid_coarser_mesh() -> None:
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    same = cluster(sphere.vertices, sphere.faces, 1e-6)
    assert len(same.faces) == len(sphere.faces)
    coarse = cluster(sphere.vertices, sphere.faces, 0.03)
    assert 20 < len(coarse.faces) < len(sphere.faces) / 2
    assert coarse.faces.max() == len(coarse.vertices) - 1
    r = np.linalg.norm(coarse.vertices, axis=1)
    assert np.all((r > 0.06) & (r <= 0.1 + 1e-12))  # means of points on the sphere


def test_forcelab_export_writes_the_page_and_refuses_unknown_runs(
    stored: tuple[RunStore, RunRecord, RunRecord],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from app.cli import main

    store, a, b = stored
    out = tmp_path / "slides" / "exp1.html"
    args = ["export", a.id, "--out", str(out), "--data-dir", str(store.data_dir)]
    assert main(args) == 0
    assert replay_data(out.read_text())["runs"][0]["id"] == a.id
    assert main([*args, "--compare", b.id]) == 0
    assert [r["id"] for r in replay_data(out.read_text())["runs"]] == [a.id, b.id]
    assert (
        main(["export", "0123456789ab", "--out", str(out), "--data-dir", str(store.data_dir)]) == 2
    )
    assert "no such run" in capsys.readouterr().err
    assert main(["export", "../../etc", "--out", str(out), "--data-dir", str(store.data_dir)]) == 2
    assert main(["export", a.id, "--out", str(out), "--data-dir", str(tmp_path / "none")]) == 2


@pytest.mark.filterwarnings("ignore:Using `httpx` with `starlette.testclient`")
def test_the_import_route_stops_reading_at_the_size_limit(
    stored: tuple[RunStore, RunRecord, RunRecord],
    archive: bytes,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The API's own router (in-process, the real store): a body over the limit is 413."""
    from fastapi import FastAPI
    from fastapi.testclient import TestClient

    from app.web import api
    from app.web.guard import GuardMiddleware, GuardSettings

    store, _, _ = stored
    app = FastAPI()
    app.include_router(api.make_router(store, RunExecutor(store)))
    # The guard gives the client its identity: the imported run is its own, it may delete it.
    app.add_middleware(GuardMiddleware, settings=GuardSettings(secret=b"k" * 32))
    before = len(store.list(200))
    zipped = {"content-type": "application/zip"}
    with TestClient(app, base_url="http://localhost") as client:
        monkeypatch.setattr(api, "MAX_ARCHIVE_BYTES", len(archive) - 1)
        r = client.post("/api/imports", content=archive, headers=zipped)
        assert r.status_code == 413, r.text
        assert len(store.list(200)) == before
        monkeypatch.setattr(api, "MAX_ARCHIVE_BYTES", len(archive))
        r = client.post("/api/imports", content=archive, headers=zipped)
        assert r.status_code == 201, r.text
        assert client.delete(f"/api/runs/{r.json()['id']}").status_code == 204


def test_the_envelope_of_a_long_line_keeps_every_extreme() -> None:
    """figures.envelope: a short line is drawn whole; a long one by few samples that hold the
    first, last, lowest and highest sample of every run of samples (so the drawn line spans
    the same band at every pixel column), gaps (NaN) kept."""
    from app.runs.figures import ENVELOPE_BUCKETS, envelope

    rng = np.random.default_rng(7)
    t = np.arange(80_003) * 1e-4
    y = np.cumsum(rng.standard_normal(len(t)))
    y[40_000] = np.nan
    te, ye = envelope(t, y)
    assert len(te) <= 4 * ENVELOPE_BUCKETS + len(t) % ENVELOPE_BUCKETS
    assert te[0] == t[0] and te[-1] == t[-1] and np.all(np.diff(te) > 0)
    np.testing.assert_array_equal(ye, y[np.searchsorted(t, te)])  # samples, not made-up points
    assert np.nanmin(ye) == np.nanmin(y) and np.nanmax(ye) == np.nanmax(y)
    assert np.isnan(ye).any()
    k = len(t) // ENVELOPE_BUCKETS
    for b in rng.integers(0, ENVELOPE_BUCKETS, 20):
        run = y[b * k : (b + 1) * k]
        inside = ye[(te >= t[b * k]) & (te <= t[(b + 1) * k - 1])]
        if not np.isnan(run).any():
            assert inside.min() == run.min() and inside.max() == run.max()
    short = np.arange(100.0)
    assert envelope(short, short)[1] is short


@pytest.mark.slow
def test_a_sec5_bundle_is_light_and_quick(tmp_path: Path) -> None:
    """Issue 17, item 9: sec5 as printed (80 000 samples at T = 0.1 ms) bundled the first time
    (figures not yet made) in at most 5 s of CPU time (process time: the machine is shared) and
    at most 10 MB: its exact arrays deflate to 51 MB, so its trace.npz is decimated, and run.json
    says so; the full bundle beside it holds every sample exactly."""
    store = RunStore(tmp_path)
    rec = store_run(store, "sec5", {})
    start = time.process_time()
    path = bundle_file(store, rec)
    cpu = time.process_time() - start
    size = path.stat().st_size
    with zipfile.ZipFile(path) as zf:
        npz = zf.getinfo("trace.npz").compress_size
        assert "trace.csv" not in zf.namelist()
        dec = json.loads(zf.read("run.json"))["decimation"]
    print(
        f"sec5 bundle: {size / 1e6:.2f} MB (trace.npz {npz / 1e6:.2f} MB), {cpu:.2f} s CPU, {dec}"
    )
    assert cpu <= 5.0
    assert size <= 10_000_000
    assert dec["samples"] == 80_000 and dec["every"] >= 2
    got = read_bundle(path)
    assert len(got.arrays["t"]) == dec["kept"]
    arrays = store.load_arrays(rec.id)
    assert len(arrays["t"]) == 80_000
    full = read_bundle(bundle_file(store, rec, full=True))
    assert full.record.decimation is None
    for key in arrays:
        np.testing.assert_array_equal(full.arrays[key], arrays[key])


def test_a_live_run_restarted_by_a_change_of_settings_imports(tmp_path: Path) -> None:
    """A live change that restarts the run (here the plant's parameter set) logs a `settings`
    event; the run's bundle imports back with that event (the schema knows every kind)."""
    from app.lab.live import LiveRun

    live = LiveRun("exp1")
    live.advance(20)
    assert live.change({"plant": "printed" if live.settings.plant != "printed" else "plausible"})
    live.advance(30)
    assert [e.kind for e in live.events] == ["settings"]
    store = RunStore(tmp_path)
    rid = RunExecutor(store).save_live(live.trace(), name="restarted once")
    deadline = time.monotonic() + 60
    while (rec := store.get(rid)) is not None and rec.status != "done":
        assert time.monotonic() < deadline and rec.status != "failed", rec
        time.sleep(0.05)
    assert rec is not None
    back = import_bundle(store, io.BytesIO(bundle_file(store, rec).read_bytes()))
    assert [e["kind"] for e in back.events or []] == [e["kind"] for e in rec.events or []]
    assert "settings" in [e["kind"] for e in back.events or []]


def test_every_kind_an_emitter_can_log_is_one_the_schema_takes() -> None:
    """One set of kinds (sim.engine.trace.EVENT_KINDS): Event refuses others, the import
    schema reads the same set, and the plant's and the session's kinds are in it."""
    from typing import get_args, get_type_hints

    from app.runs import import_schema
    from sim.engine.plant import PlantEvent
    from sim.engine.trace import EVENT_KINDS
    from sim.spec import TIMELINE_MARKS

    assert import_schema.EVENT_KINDS is EVENT_KINDS
    assert TIMELINE_MARKS <= EVENT_KINDS
    assert set(get_args(get_type_hints(PlantEvent)["kind"])) <= EVENT_KINDS
    with pytest.raises(ValueError, match="not one of EVENT_KINDS"):
        Event(0.0, "settings_changed", {})
