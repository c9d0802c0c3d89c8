"""The server of `forcelab serve` over real HTTP: API, landing page, lab files, websocket relay.

One real server (a subprocess: `python -m app.cli serve --port 0`, data in a temporary
directory, at most one API run at a time) for the whole module. Every check goes through the
public port as a browser or `curl` would.
"""

from __future__ import annotations

import io
import json
import re
import struct
import time
import zipfile
from collections.abc import Iterator
from typing import Any, get_args

import httpx
import msgspec
import numpy as np
import pytest
from websockets.sync.client import connect

from app.runs.bundle import MEMBERS
from app.runs.figures import FIGURES
from app.web.api import ControllerName, PresetName
from sim.control.controller import CONTROLLER_NAMES
from sim.engine.runner import SCALAR_COLUMNS, VECTOR_COLUMNS
from sim.experiments import PRESETS
from tests.serving import running_server

RUN_TIMEOUT = 120.0  # [s] for a 0.2 s run
SHORT = {"duration": 0.2}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """Base URL of a real server on a free port."""
    with running_server(tmp_path_factory.mktemp("forcelab-data"), ("--max-runs", "1")) as url:
        yield url


@pytest.fixture(scope="module")
def http(server: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server, timeout=30.0) as client:
        # The server prints its URL once its socket is bound, a moment before uvicorn listens
        # on it: on a busy machine the first request can come in between and be refused.
        deadline = time.monotonic() + 30.0
        while True:
            try:
                client.get("/api/health")
                break
            except httpx.ConnectError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        yield client


def wait_for_run(http: httpx.Client, run_id: str, timeout: float = RUN_TIMEOUT) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        info: dict[str, Any] = http.get(f"/api/runs/{run_id}").json()
        if info["status"] not in ("queued", "running"):
            return info
        time.sleep(0.2)
    pytest.fail(f"run {run_id} did not finish in {timeout} s")


@pytest.fixture(scope="module")
def short_run(http: httpx.Client) -> dict[str, Any]:
    """exp1 for 0.2 s with xi2 changed, run to completion."""
    body = {"preset": "exp1", "controller": "paper", "set": {"xi2": 0.001, **SHORT}}
    r = http.post("/api/runs", json=body)
    assert r.status_code == 202, r.text
    return wait_for_run(http, r.json()["id"])


# --- the model of the API matches sim --------------------------------------------------------
def test_the_api_offers_exactly_the_presets_and_controllers_of_sim() -> None:
    assert set(get_args(PresetName)) == set(PRESETS)
    assert set(get_args(ControllerName)) == set(CONTROLLER_NAMES)


# --- health and presets ------------------------------------------------------------------------
def test_health(http: httpx.Client) -> None:
    r = http.get("/api/health")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok"
    assert body["max_concurrent_runs"] == 1


def test_presets_are_the_papers_experiments(http: httpx.Client) -> None:
    presets = {p["name"]: p for p in http.get("/api/presets").json()}
    assert set(presets) == set(PRESETS)
    for name, p in presets.items():
        assert p["T"] == PRESETS[name].T
        assert p["samples"] == PRESETS[name].n_samples
        assert set(p["gains"]) >= {"Kp", "xi1", "xi2", "kd", "k_eps"}
    assert presets["sec5"]["T"] == pytest.approx(1e-4)


# --- a run, its trace and its figures ----------------------------------------------------------
def test_a_short_run_completes_with_metrics(short_run: dict[str, Any]) -> None:
    assert short_run["status"] == "done", short_run
    assert short_run["progress"] == 1.0
    assert short_run["set"] == {"xi2": 0.001, "duration": 0.2}
    metrics = short_run["metrics"]
    assert metrics["samples"] == 20  # 0.2 s at T = 10 ms
    assert metrics["duration"] == pytest.approx(0.2)
    assert short_run["events"] is not None
    assert short_run["links"]["trace.csv"].endswith("/trace.csv")


def test_trace_csv_has_every_column_and_one_row_per_sample(
    http: httpx.Client, short_run: dict[str, Any]
) -> None:
    r = http.get(f"/api/runs/{short_run['id']}/trace.csv")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/csv")
    rows = r.text.strip().splitlines()
    header = rows[0].split(",")
    expected = list(SCALAR_COLUMNS) + [c for cols in VECTOR_COLUMNS.values() for c in cols]
    assert header == expected
    assert len(rows) - 1 == 20
    t = [float(line.split(",")[0]) for line in rows[1:]]
    assert t[0] == 0.0
    assert t[-1] == pytest.approx(0.19)


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_figures_are_png(http: httpx.Client, short_run: dict[str, Any], name: str) -> None:
    r = http.get(f"/api/runs/{short_run['id']}/figures/{name}.png")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png"
    png = r.content
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", png[16:24])  # the IHDR chunk
    assert (width, height) == (800, 550)


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_figures_are_svg_too(http: httpx.Client, short_run: dict[str, Any], name: str) -> None:
    r = http.get(f"/api/runs/{short_run['id']}/figures/{name}.svg")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("image/svg+xml")
    assert "<svg" in r.text[:500]
    keys = [s.key for panel in FIGURES[name].panels for s in panel.series]
    assert all(f'id="a-{key}"' in r.text for key in keys)


# --- bundles: names, archive, replay, import, delete ----------------------------------------------
@pytest.fixture(scope="module")
def second_run(http: httpx.Client, short_run: dict[str, Any]) -> dict[str, Any]:
    """exp2 for 0.25 s: the other run of a comparison (friction against none, as Figs. 2, 5)."""
    body = {"preset": "exp2", "set": {"duration": 0.25}}
    deadline = time.monotonic() + RUN_TIMEOUT
    while (r := http.post("/api/runs", json=body)).status_code == 429:  # one run at a time
        assert time.monotonic() < deadline
        time.sleep(0.5)
    assert r.status_code == 202, r.text
    return wait_for_run(http, r.json()["id"])


def test_a_run_says_its_seed_code_version_and_files(short_run: dict[str, Any]) -> None:
    assert short_run["seed"] == 0
    assert short_run["code_version"].startswith("forcelab ")
    links = short_run["links"]
    for key in ("bundle.zip", "replay.html", "figure force svg"):
        assert key in links, links
    assert links["bundle.zip"] == f"/api/runs/{short_run['id']}/bundle.zip"


def test_naming_a_run_and_finding_it_by_name(http: httpx.Client, short_run: dict[str, Any]) -> None:
    rid = short_run["id"]
    r = http.patch(f"/api/runs/{rid}", json={"name": "  exp1, xi2 small  "})
    assert r.status_code == 200, r.text
    assert r.json()["name"] == "exp1, xi2 small"
    assert http.get(f"/api/runs/{rid}").json()["name"] == "exp1, xi2 small"
    found = [run["id"] for run in http.get("/api/runs", params={"name": "XI2 SM"}).json()]
    assert found == [rid]
    assert http.get("/api/runs", params={"name": "no run has this name"}).json() == []


@pytest.mark.parametrize("bad", ["", "   ", "x" * 81, "line\nbreak", "tab\there"])
def test_a_bad_name_is_422(http: httpx.Client, short_run: dict[str, Any], bad: str) -> None:
    r = http.patch(f"/api/runs/{short_run['id']}", json={"name": bad})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "name"]


def test_renaming_or_deleting_an_unknown_run_is_404(http: httpx.Client) -> None:
    assert http.patch("/api/runs/0123456789ab", json={"name": "x"}).status_code == 404
    assert http.delete("/api/runs/0123456789ab").status_code == 404
    assert http.delete("/api/runs/..%2F..%2Fdata").status_code in (404, 422)
    assert http.get("/api/runs/NOT-HEX/bundle.zip").status_code == 422


def get_bundle(http: httpx.Client, run_id: str) -> bytes:
    r = http.get(f"/api/runs/{run_id}/bundle.zip", timeout=300.0)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/zip"
    assert f"forcelab-{run_id}.zip" in r.headers["content-disposition"]
    return r.content


def test_the_bundle_is_the_whole_run(http: httpx.Client, short_run: dict[str, Any]) -> None:
    rid = short_run["id"]
    http.patch(f"/api/runs/{rid}", json={"name": "bundled"})
    with zipfile.ZipFile(io.BytesIO(get_bundle(http, rid))) as zf:
        assert set(zf.namelist()) == set(MEMBERS) - {"trace.csv"}  # the CSV: its own route
        doc = json.loads(zf.read("run.json"))
        with np.load(io.BytesIO(zf.read("trace.npz"))) as npz:
            t = npz["t"]
    info = http.get(f"/api/runs/{rid}").json()
    assert doc["name"] == "bundled"
    assert doc["settings"] == {**info["set"], "timeline": info["timeline"]}
    assert info["timeline"]["initial"]["name"] == "exp1"  # the run model's settings at t = 0
    assert doc["events"] == info["events"]
    assert doc["code_version"] == info["code_version"]
    rows = http.get(f"/api/runs/{rid}/trace.csv").text.strip().splitlines()[1:]
    assert [float(r.split(",")[0]) for r in rows] == [float(f"{x:.10g}") for x in t]


def test_the_replay_page_is_self_contained(http: httpx.Client, short_run: dict[str, Any]) -> None:
    r = http.get(f"/api/runs/{short_run['id']}/replay.html")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    page = r.text
    assert "const DATA = {" in page
    assert not re.search(r"\b(src|href)\s*=|https?:", page)


def test_an_imported_bundle_is_a_new_run_and_can_be_deleted(
    http: httpx.Client, short_run: dict[str, Any]
) -> None:
    archive = get_bundle(http, short_run["id"])
    r = http.post("/api/imports", content=archive, headers={"content-type": "application/zip"})
    assert r.status_code == 201, r.text
    new = r.json()
    assert new["id"] != short_run["id"]
    assert new["source"] == "import"
    assert new["status"] == "done"
    assert new["set"] == short_run["set"]
    original = http.get(f"/api/runs/{short_run['id']}/trace.csv").text
    assert http.get(f"/api/runs/{new['id']}/trace.csv").text == original
    assert http.delete(f"/api/runs/{new['id']}").status_code == 204
    for path in ("", "/trace.csv", "/bundle.zip"):
        assert http.get(f"/api/runs/{new['id']}{path}").status_code == 404
    assert http.delete(f"/api/runs/{new['id']}").status_code == 404


ZIP = {"content-type": "application/zip"}


def test_import_refuses_what_is_not_a_bundle(http: httpx.Client) -> None:
    r = http.post("/api/imports", content=b"not a zip at all", headers=ZIP)
    assert r.status_code == 422
    assert "zip" in r.json()["detail"]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("../../escape.txt", "x")
        zf.writestr("run.json", "{}")
    r = http.post("/api/imports", content=buf.getvalue(), headers=ZIP)
    assert r.status_code == 422
    assert "unexpected members" in r.json()["detail"]


@pytest.mark.parametrize("fmt", ["png", "svg"])
def test_two_runs_compared_in_one_figure(
    http: httpx.Client, short_run: dict[str, Any], second_run: dict[str, Any], fmt: str
) -> None:
    a, b = short_run["id"], second_run["id"]
    r = http.get(f"/api/compare/{a}/{b}/figures/force.{fmt}")
    assert r.status_code == 200, r.text
    if fmt == "png":
        assert r.content[:8] == b"\x89PNG\r\n\x1a\n"
        return
    for key in ("lambda", "lambda_d", "dlambda"):
        assert f'id="a-{key}"' in r.text and f'id="b-{key}"' in r.text
    d = http.get(f"/api/compare/{a}/{b}/figures/force.svg", params={"diff": "true"})
    assert d.status_code == 200
    assert 'id="diff-lambda"' in d.text and 'id="b-lambda"' not in d.text
    assert http.get(f"/api/compare/{a}/0123456789ab/figures/force.svg").status_code == 404
    assert http.get(f"/api/compare/{a}/{b}/figures/nonsense.svg").status_code == 404


def test_two_runs_compared_in_one_replay_page(
    http: httpx.Client, short_run: dict[str, Any], second_run: dict[str, Any]
) -> None:
    r = http.get(f"/api/compare/{short_run['id']}/{second_run['id']}/replay.html")
    assert r.status_code == 200
    data = json.loads(re.search(r"const DATA = (\{.*?\});\n", r.text, re.S).group(1))  # type: ignore[union-attr]
    assert [run["id"] for run in data["runs"]] == [short_run["id"], second_run["id"]]


# --- refusals ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("settings", "field", "words"),
    [
        ({"xi2": -1.0}, "xi2", ("xi_2 > 0", "eq. (16)")),
        ({"kd": 0.0}, "kd", ("k_d > 0", "eq. (24)")),
        ({"Kp": "abc"}, "Kp", ("Kp",)),
        ({"k_gamma": -0.5}, "k_gamma", (">= 0",)),
        ({"no_such_gain": 1.0}, "no_such_gain", ("unknown setting",)),
        ({"duration": -1.0}, "duration", ("duration > 0", "[s]")),
        ({"T": 1e-8}, "duration", ("samples",)),
        ({"friction": "glue"}, "friction", ("one of none, paper", "eqs. (50)-(51)")),
        ({"alpha": 0.0}, "alpha", ("alpha > 0", "eq. (54)")),
        ({"force_noise": -1.0}, "force_noise", ("force_noise >= 0", "[N]")),
    ],
)
def test_bad_settings_are_422_naming_field_and_reason(
    http: httpx.Client, settings: dict[str, Any], field: str, words: tuple[str, ...]
) -> None:
    r = http.post("/api/runs", json={"preset": "exp1", "set": settings})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    hit = [d for d in detail if d["loc"][-1] == field]
    assert hit, detail
    for word in words:
        assert word in hit[0]["msg"], hit[0]["msg"]


def test_unknown_preset_and_controller_are_422(http: httpx.Client) -> None:
    r = http.post("/api/runs", json={"preset": "exp9"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "preset"]
    r = http.post("/api/runs", json={"preset": "exp1", "controller": "pid"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "controller"]


def test_unknown_ids_and_figures_are_404(http: httpx.Client, short_run: dict[str, Any]) -> None:
    for path in ("", "/trace.csv", "/figures/force.png"):
        r = http.get(f"/api/runs/0123456789ab{path}")
        assert r.status_code == 404, path
        assert "no run" in r.json()["detail"]
    r = http.get(f"/api/runs/{short_run['id']}/figures/nonsense.png")
    assert r.status_code == 404
    assert "force" in r.json()["detail"]  # names the figures there are


def test_the_concurrency_limit_answers_429_and_files_wait_with_409(http: httpx.Client) -> None:
    r = http.post("/api/runs", json={"preset": "sec5", "set": {"duration": 0.3}})
    assert r.status_code == 202, r.text
    long_id = r.json()["id"]
    r2 = http.post("/api/runs", json={"preset": "exp1", "set": SHORT})
    assert r2.status_code == 429
    assert "limit" in r2.json()["detail"]
    assert r2.headers["retry-after"] == "5"
    r3 = http.get(f"/api/runs/{long_id}/trace.csv")
    if r3.status_code != 200:  # done already on a fast machine
        assert r3.status_code == 409
    assert wait_for_run(http, long_id)["status"] == "done"
    listed = [run["id"] for run in http.get("/api/runs").json()]
    assert long_id in listed


# --- pages ----------------------------------------------------------------------------------------
def test_landing_page_says_how_to_run_the_first_lesson(http: httpx.Client) -> None:
    r = http.get("/")
    assert r.status_code == 200
    page = r.text
    assert 'href="/lab/"' in page
    for words in ("exp1", "Play", "Friction", "mu", "sphere", "sec5", "/docs"):
        assert words in page


def test_landing_page_says_true_things_in_both_modes(http: httpx.Client) -> None:
    from app.web.landing import landing_page

    sandbox = http.get("/").text
    assert "Each browser tab has its own simulation" in sandbox
    assert "slower than real time" not in sandbox  # sec5 keeps up on a free core
    lecture = landing_page(lecture=True)
    assert "lecture" in lecture and "own simulation" not in lecture


def test_openapi_docs(http: httpx.Client) -> None:
    assert http.get("/docs").status_code == 200
    spec = http.get("/openapi.json").json()
    assert {"/api/health", "/api/presets", "/api/runs", "/api/runs/{run_id}"} <= set(spec["paths"])


def test_the_lab_page_is_viser_client(http: httpx.Client) -> None:
    r = http.get("/lab/", headers={"accept-encoding": "gzip"})
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    assert '<div id="root">' in r.text
    r = http.get("/lab", follow_redirects=False)
    assert r.status_code == 307
    assert r.headers["location"] == "/lab/"
    assert http.get("/lab/../pyproject.toml").status_code == 404


# --- the websocket relay and the sessions -------------------------------------------------------
CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": [1.0, 0.0, 0.0, 0.0],
    "position": [1.0, -1.0, 1.0],
    "fov": 1.0,
    "near": 0.01,
    "far": 100.0,
    "image_height": 480,
    "image_width": 640,
    "look_at": [0.4, 0.0, 0.4],
    "up_direction": [0.0, 0.0, 1.0],
}


def live_sessions(http: httpx.Client) -> list[dict[str, Any]]:
    sessions: list[dict[str, Any]] = http.get("/api/live").json()
    return sessions


def wait_sessions(http: httpx.Client, count: int, timeout: float = 30.0) -> list[dict[str, Any]]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        sessions = live_sessions(http)
        if len(sessions) == count:
            return sessions
        time.sleep(0.2)
    pytest.fail(f"expected {count} live sessions, have {live_sessions(http)}")


def test_the_websocket_is_relayed_and_a_closed_socket_ends_its_session(
    server: str, http: httpx.Client
) -> None:
    import viser

    protocol = f"viser-v{viser.__version__}"
    url = server.replace("http://", "ws://") + "/lab"
    # The page's own cookie (app.web.guard's identity): GET /api/live shows a client its own
    # sessions (the teacher: all of them).
    cookie = "; ".join(f"{k}={v}" for k, v in http.cookies.items())
    with connect(
        url,
        subprotocols=[protocol],  # type: ignore[list-item]
        max_size=None,
        additional_headers={"Cookie": cookie, "Origin": server},
    ) as ws:
        assert ws.subprotocol == protocol
        first = ws.recv(timeout=20)
        assert isinstance(first, bytes) and first  # viser's messages arrive through the relay
        ws.send(msgspec.msgpack.encode(CAMERA))  # a client is registered on its first camera
        (session,) = wait_sessions(http, 1)
        assert session["preset"] == "exp1"
        assert session["status"] == "paused"
        assert session["t"] == 0.0
    wait_sessions(http, 0)  # the tab is closed: its loop ends


def test_a_controller_of_ones_own_is_not_run_by_the_api(http: httpx.Client) -> None:
    name = "user:mine.py:Mine@0123456789ab"  # a valid name: the API still takes no code
    r = http.post("/api/runs", json={"preset": "exp1", "set": {"controller": name}})
    assert r.status_code == 422, r.text
    assert "takes no code" in r.json()["detail"]
