"""The HTTP API under /api: presets, headless runs, their traces and figures (FastAPI).

    GET  /api/health
    GET  /api/presets
    GET  /api/lessons                   the lessons the lab shows (and the files that failed)
    POST /api/runs                      {"preset": "exp1", "controller": "paper",
                                         "set": {"xi2": 0.001, "duration": 2.0}}
    GET  /api/runs?name=friction        the latest runs (whose name holds the text)
    GET  /api/runs/{id}                 status, progress, metrics, events, name, seed, version
    PATCH /api/runs/{id}                {"name": "exp1 with friction"}
    DELETE /api/runs/{id}
    GET  /api/runs/{id}/trace.csv
    GET  /api/runs/{id}/trace.npz       the arrays, every sample, exact (np.load)
    GET  /api/runs/{id}/figures/{name}.png   (and .svg)
    GET  /api/runs/{id}/bundle.zip      the whole run: run.json, trace, figures, replay.html, at
                                        most 10 MB (the trace decimated if need be: run.json's
                                        `decimation`); ?full=true: every sample, any size
    GET  /api/runs/{id}/replay.html     the run played offline, one self-contained page
    POST /api/imports                   a bundle.zip as the body: stored as a new run
    GET  /api/compare/{a}/{b}/figures/{name}.png   (and .svg; ?diff=true for a - b)
    GET  /api/compare/{a}/{b}/replay.html

Settings are validated by sim.experiments.with_overrides, the same rules as `forcelab run
--set`: a refused setting is a 422 whose detail names the field and the reason.
"""

from __future__ import annotations

import math
import tempfile
from typing import Annotated, Any, Literal, Protocol

from fastapi import APIRouter, HTTPException, Path, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, Response
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, StrictStr

from app.lab.snapshot import Snapshot
from app.lessons.library import LessonLibrary, default_library
from app.runs.bundle import (
    MAX_ARCHIVE_BYTES,
    BundleError,
    figure_file,
    figure_title,
    import_bundle,
    record_key,
    run_label,
    write_bundle,
)
from app.runs.export import replay_html
from app.runs.figures import FIGURES, Format, Other, render
from app.runs.jobs import Busy, RunExecutor
from app.runs.store import (
    RunBusy,
    RunRecord,
    RunStore,
    StoreError,
    check_name,
    json_safe,
)
from app.web.costly import BytesCache, RenderGate
from sim.control.controller import CONTROLLER_NAMES, GainError
from sim.experiments import OVERRIDE_NAMES, PRESETS, Preset, PresetError, with_overrides
from sim.spec import SETTINGS, surface_choice

#: Every setting of the run model with its unit and rule, for the API's documentation.
SETTINGS_DOC = "; ".join(
    f"`{name}`: {s.rule}" for name, s in SETTINGS.items() if s.group != "gains"
)

#: Most samples one API run may compute (duration / T); sec5 as printed is 80 000.
MAX_SAMPLES = 1_000_000
#: Most plant integration steps of one API run (samples x ceil(T / max_step)): a tiny max_step
#: must not make one run take hours. sec5 is 80 000, exp1 as set up 10 000.
MAX_PLANT_STEPS = 20_000_000

PresetName = Literal["exp1", "exp2", "exp3", "exp4", "exp5", "sec5"]
ControllerName = Literal["paper", "ref10", "quat2", "model_based"]
#: A setting's value: a number, a name (friction model, gain set), or six numbers of a gain.
#: Strict: true/false is not a number (lax pydantic would read it as 1.0).
SettingValue = (
    StrictFloat
    | Annotated[StrictStr, Field(max_length=64)]
    | Annotated[list[StrictFloat], Field(max_length=6)]
)

RunId = Annotated[str, Path(pattern=r"^[0-9a-f]{1,32}$", description="the id POST /api/runs gave")]


class RunRequest(BaseModel):
    """A headless run of a preset with some settings changed."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"preset": "exp1", "controller": "paper", "set": {"xi2": 0.001, "duration": 2.0}}
            ]
        }
    )

    preset: PresetName = Field(description="exp1 .. exp5 (Section 4) or sec5 (Section 5)")
    controller: ControllerName = Field(
        "paper", description="the paper's control-observer or a baseline"
    )
    set: dict[str, SettingValue] = Field(
        default_factory=dict,
        max_length=len(OVERRIDE_NAMES),
        description=(
            "settings by name, as `forcelab run --set` (sim.spec.SETTINGS): gains by the "
            "paper's names (a number sets all entries of a diagonal gain, or a list of 6), "
            "then: " + SETTINGS_DOC
        ),
    )


class RunName(BaseModel):
    """A new name for a run."""

    model_config = ConfigDict(json_schema_extra={"examples": [{"name": "exp1 with friction"}]})

    name: str = Field(description="1..80 printable characters")


class RunCreated(BaseModel):
    id: str
    status: str
    url: str


class RunInfo(BaseModel):
    id: str
    source: str = Field(description="'api' or 'live' (saved from the live lab)")
    preset: str
    controller: str
    set: dict[str, Any] = Field(description="the settings as asked (flat names, as `--set`)")
    timeline: dict[str, Any] | None = Field(
        None,
        description="the run as the run model holds it (sim.spec.Timeline): its settings at "
        "t = 0, each change (t, the fields that changed) and the marks play/pause/...; "
        "null for runs stored before the run model",
    )
    status: str = Field(description="queued, running, done, failed or interrupted")
    progress: float = Field(description="fraction of the samples computed")
    created: float
    started: float | None
    finished: float | None
    metrics: dict[str, float | None] | None
    events: list[dict[str, Any]] | None
    error: str | None
    name: str = Field(description="given by the student ('' until renamed)")
    label: str = Field(
        description="how the lab names the run: its name, else a summary of what defines it "
        "('exp1 · printed gains · coulomb μ 0.2 at 2.91 s')"
    )
    seed: int | None = Field(description="seed of the run (runs are deterministic; see store)")
    code_version: str | None = Field(description="ForceLab version and git commit of the run")
    decimation: dict[str, Any] | None = Field(
        None,
        description="null: the trace holds every sample. A run imported from a decimated "
        "bundle: {every: k, samples: N, kept: n, T} (every k-th sample of N, plus the first, "
        "the last and those around each change)",
    )
    links: dict[str, str]


class PresetInfo(BaseModel):
    name: str
    title: str
    section: str
    T: float = Field(description="sampling time [s]")
    duration: float = Field(description="[s]")
    samples: int
    surface: str
    friction: str
    tool: str
    gains: dict[str, Any]


class LessonInfo(BaseModel):
    id: str
    number: int
    title: str
    section: str
    file: str = Field(description="the lesson's file name in the served folder")
    steps: int


class LessonProblem(BaseModel):
    file: str
    message: str = Field(description="why the file is not shown: the loader's message")


class LessonList(BaseModel):
    """The lessons the lab shows now (`forcelab serve --lessons DIR`, else lessons/)."""

    folder: str = Field(description="the folder's name (not its path on the server)")
    lessons: list[LessonInfo]
    problems: list[LessonProblem] = Field(description="each file that could not be loaded")


class LiveSession(BaseModel):
    """What one live session of the lab shows now (read from its latest snapshot)."""

    session: int
    preset: str
    controller: str
    status: str
    t: float = Field(description="simulated time [s]")
    T: float = Field(description="sampling time [s]")
    real_time_factor: float | None
    speed: float | None = Field(description="asked real-time factor; null = as fast as possible")
    surface: str
    friction: str
    lam: float | None = Field(description="measured contact force [N]")
    lam_d: float | None = Field(description="desired contact force [N]")
    gains: dict[str, Any]
    events: list[dict[str, Any]]
    message: str = Field(description="the last note shown to the student")
    failure: str = Field(description="why the run failed ('' unless status is failed)")


class SnapshotSource(Protocol):
    """Anything that lists the latest snapshot of each live session (app.lab.viser_lab.Lab)."""

    def snapshots(self) -> dict[int, Snapshot | None]: ...

    def sessions_of(self, identity: str) -> set[int]: ...


#: Events of a run listed by GET /api/runs (all of them: GET /api/runs/{id}).
MAX_LISTED_EVENTS = 100

#: Statuses any write may answer beyond its own (app.web.guard): for the OpenAPI spec.
WRITE_RESPONSES: dict[int | str, dict[str, Any]] = {
    403: {"description": "a write from another site, or not the owner of the run (nor teacher)"},
    408: {"description": "the request body stalled (app.web.guard.BODY_TIMEOUT)"},
    415: {"description": "the body is not of the content type the route takes"},
}
#: Statuses of a route that renders (a figure, a comparison, a bundle, a replay page).
RENDER_RESPONSES: dict[int | str, dict[str, Any]] = {
    503: {"description": "the server renders at its limit already: try again after Retry-After"},
}


def who(request: Request) -> tuple[str, bool]:
    """The caller's identity (app.web.guard's signed cookie) and whether it is the teacher."""
    state = request.scope.get("state") or {}
    return str(state.get("identity", "")), bool(state.get("teacher", False))


def check_may_change(request: Request, rec: RunRecord) -> None:
    """403 unless the caller made the run or is the teacher."""
    identity, teacher = who(request)
    if teacher or (identity and rec.owner == identity):
        return
    raise HTTPException(
        status_code=403,
        detail=f"run {rec.id} is not yours: only the client that made it (or the teacher, "
        "X-Teacher-Token) may rename or delete it",
    )


def _finite(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    return True


class Health(BaseModel):
    status: str
    runs_running: int
    max_concurrent_runs: int
    live_sessions: int


def _field_error(field: str, reason: str, value: Any = None) -> dict[str, Any]:
    return {"loc": ["body", "set", field], "msg": reason, "type": "value_error", "input": value}


def validate_settings(preset: Preset, settings: dict[str, Any]) -> Preset:
    """The preset with the settings, or an HTTP 422 naming the field and the reason."""
    try:
        changed = with_overrides(preset, settings)
    except (PresetError, GainError, ValueError) as exc:
        errors = []
        unknown = [k for k in settings if k not in OVERRIDE_NAMES]
        for key in unknown:
            errors.append(
                _field_error(
                    key, f"unknown setting; settings are: {', '.join(OVERRIDE_NAMES)}", key
                )
            )
        for key, value in settings.items():
            if key in unknown:
                continue
            try:
                with_overrides(preset, {key: value})
            except GainError as e:
                errors.append(
                    _field_error(key, f"{e.name} = {e.value!r} is not allowed: {e.rule}", value)
                )
            except (PresetError, ValueError) as e:
                errors.append(_field_error(key, str(e), value))
        if not errors:  # only the combination is refused
            errors.append(
                {"loc": ["body", "set"], "msg": str(exc), "type": "value_error", "input": settings}
            )
        raise HTTPException(status_code=422, detail=errors) from exc
    n = changed.n_samples
    if n > MAX_SAMPLES:
        raise HTTPException(
            status_code=422,
            detail=[
                _field_error(
                    "duration",
                    f"duration / T = {n} samples; this server computes at most {MAX_SAMPLES}",
                    changed.duration,
                )
            ],
        )
    steps = n * math.ceil(changed.T / changed.max_step - 1e-9)
    if steps > MAX_PLANT_STEPS:
        raise HTTPException(
            status_code=422,
            detail=[
                _field_error(
                    "max_step",
                    f"{n} samples of ceil(T / max_step) plant steps each = {steps} steps; this "
                    f"server computes at most {MAX_PLANT_STEPS} (raise max_step or shorten)",
                    changed.max_step,
                )
            ],
        )
    if n < 1:
        raise HTTPException(
            status_code=422,
            detail=[
                _field_error("duration", "the run needs at least one sample", changed.duration)
            ],
        )
    return changed


def _gains_json(gains: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, value in vars(gains).items():
        out[name] = list(value) if isinstance(value, tuple) else value
    return out


def _info(rec: RunRecord, max_events: int | None = None) -> RunInfo:
    base = f"/api/runs/{rec.id}"
    links = {"self": base}
    if rec.status == "done":
        links["trace.csv"] = f"{base}/trace.csv"
        links["trace.npz"] = f"{base}/trace.npz"
        links["bundle.zip"] = f"{base}/bundle.zip"
        links["bundle.zip full"] = f"{base}/bundle.zip?full=true"
        links["replay.html"] = f"{base}/replay.html"
        links.update({f"figure {n}": f"{base}/figures/{n}.png" for n in FIGURES})
        links.update({f"figure {n} svg": f"{base}/figures/{n}.svg" for n in FIGURES})
    metrics = (
        {
            k: (v if isinstance(v, float | int) and math.isfinite(v) else None)
            for k, v in rec.metrics.items()
        }
        if rec.metrics
        else None
    )
    return RunInfo(
        id=rec.id,
        source=rec.source,
        preset=rec.preset,
        controller=rec.controller,
        set={k: v for k, v in rec.settings.items() if k != "timeline"},
        timeline=rec.settings.get("timeline"),
        status=rec.status,
        progress=rec.progress,
        created=rec.created,
        started=rec.started,
        finished=rec.finished,
        metrics=metrics,
        events=rec.events if max_events is None or rec.events is None else rec.events[:max_events],
        error=rec.error,
        name=rec.name,
        label=run_label(rec),
        seed=rec.seed,
        code_version=rec.code_version,
        decimation=rec.decimation,
        links=links,
    )


MEDIA = {"png": "image/png", "svg": "image/svg+xml"}
FIGURE_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {"content": {"image/png": {}, "image/svg+xml": {}}},
    404: {"description": "no such run or figure"},
    409: {"description": "not done yet"},
    503: {"description": "the server renders at its limit already: try again after Retry-After"},
}


def _check_figure(name: str) -> None:
    if name not in FIGURES:
        raise HTTPException(
            status_code=404,
            detail=f"no figure {name!r}; figures are: {', '.join(FIGURES)}",
        )


def _writer(store: RunStore, rec: RunRecord, other: RunRecord | None) -> Any:
    def write(tmp: Any) -> None:
        tmp.write_text(replay_html(store, rec, other), encoding="utf-8")

    return write


def make_router(
    store: RunStore,
    executor: RunExecutor,
    lab: SnapshotSource | None = None,
    gate: RenderGate | None = None,
    cache: BytesCache | None = None,
    lessons: LessonLibrary | None = None,
) -> APIRouter:
    router = APIRouter(prefix="/api")
    library = lessons or default_library()
    gate = gate or RenderGate()
    cache = cache or BytesCache()

    def get_done(run_id: str) -> RunRecord:
        rec = store.get(run_id)
        if rec is None:
            raise HTTPException(status_code=404, detail=f"no run with id {run_id!r}")
        if rec.status != "done":
            raise HTTPException(
                status_code=409,
                detail=f"run {run_id} is {rec.status}; its files exist once it is done"
                + (f" ({rec.error})" if rec.error else ""),
            )
        return rec

    @router.get("/health", response_model=Health, summary="Is the server up?")
    def health() -> Health:
        return Health(
            status="ok",
            runs_running=executor.running,
            max_concurrent_runs=executor.max_concurrent,
            live_sessions=len(lab.snapshots()) if lab is not None else 0,
        )

    @router.get(
        "/live",
        response_model=list[LiveSession],
        summary="The live sessions of the lab, now: all for the teacher, else the caller's own",
    )
    def live_sessions(request: Request) -> list[LiveSession]:
        identity, teacher = who(request)
        out = []
        mine = lab.sessions_of(identity) if lab is not None and not teacher else set()
        for cid, snap in (lab.snapshots() if lab is not None else {}).items():
            if snap is None or not (teacher or cid in mine):
                continue
            out.append(
                LiveSession(
                    session=cid,
                    preset=snap.base_preset,
                    controller=snap.controller,
                    status=snap.status,
                    t=snap.t,
                    T=snap.preset.T,
                    real_time_factor=snap.rate,
                    speed=snap.speed,
                    surface=surface_choice(snap.preset.surface),
                    friction=snap.preset.friction.name,
                    lam=json_safe(snap.lam),
                    lam_d=json_safe(snap.lam_d),
                    gains=_gains_json(snap.gains),
                    events=[
                        {"t": e.t, "kind": e.kind, "detail": json_safe(e.detail)}
                        for e in snap.recent_events
                    ],
                    message=snap.message,
                    failure=snap.failure,
                )
            )
        return out

    @router.get("/presets", response_model=list[PresetInfo], summary="The experiments of the paper")
    def presets() -> list[PresetInfo]:
        return [
            PresetInfo(
                name=p.name,
                title=p.title,
                section=p.section,
                T=p.T,
                duration=p.duration,
                samples=p.n_samples,
                surface=p.surface.name,
                friction=p.friction.name,
                tool=p.tool,
                gains=_gains_json(p.gains),
            )
            for p in PRESETS.values()
        ]

    @router.get(
        "/lessons",
        response_model=LessonList,
        summary="The lessons the lab shows, and each lesson file that could not be loaded",
    )
    def lesson_list() -> LessonList:
        catalogue = library.current()  # read again if a file changed (app.lessons.library)
        return LessonList(
            folder=catalogue.directory.name,
            lessons=[
                LessonInfo(
                    id=x.id,
                    number=x.number,
                    title=x.title,
                    section=x.section,
                    file=x.path.name,
                    steps=len(x.steps),
                )
                for x in catalogue.lessons.values()
            ],
            problems=[LessonProblem(file=p.file, message=p.message) for p in catalogue.problems],
        )

    @router.post(
        "/runs",
        response_model=RunCreated,
        status_code=202,
        summary="Start a headless run",
        responses={
            400: {"description": "the body cannot be parsed (not JSON, or not UTF-8)"},
            422: {"description": "a setting is refused: detail names the field and the reason"},
            429: {"description": "the limit of concurrent runs is reached; try again later"},
            **WRITE_RESPONSES,
        },
    )
    def create_run(body: RunRequest, request: Request) -> RunCreated:
        if body.controller not in CONTROLLER_NAMES:  # pragma: no cover - Literal guards it
            raise HTTPException(status_code=422, detail=f"unknown controller {body.controller}")
        bad = [k for k, v in body.set.items() if not _finite(v)]
        if bad:
            raise HTTPException(
                status_code=422,
                detail=[_field_error(k, "a setting is a finite number", "not finite") for k in bad],
            )
        asked = {"controller": body.controller, **body.set}  # one change of the run model
        preset = validate_settings(PRESETS[body.preset], asked)
        if preset.controller not in CONTROLLER_NAMES:  # a controller of one's own: no code here
            raise HTTPException(
                status_code=422,
                detail="a controller of one's own runs in the lab (serve --controllers DIR) or "
                "with forcelab run --controller FILE.py:Class; the API takes no code",
            )
        try:
            run_id = executor.submit(
                preset, preset.controller, dict(body.set), owner=who(request)[0]
            )
        except Busy as exc:
            raise HTTPException(
                status_code=429, detail=str(exc), headers={"Retry-After": "5"}
            ) from exc
        return RunCreated(id=run_id, status="queued", url=f"/api/runs/{run_id}")

    @router.get("/runs", response_model=list[RunInfo], summary="The latest runs")
    def list_runs(limit: int = 20, name: str | None = None) -> list[RunInfo]:
        """Newest first; `name` keeps the runs whose name holds that text (any case)."""
        return [
            _info(r, MAX_LISTED_EVENTS)
            for r in store.list(max(1, min(limit, 200)), name=(name or "")[:80] or None)
        ]

    @router.post(
        "/imports",
        response_model=RunInfo,
        status_code=201,
        summary="Store a bundle (the body: a bundle.zip of GET /api/runs/{id}/bundle.zip)",
        responses={
            413: {"description": f"the archive is larger than {MAX_ARCHIVE_BYTES} bytes"},
            422: {"description": "not a ForceLab bundle: detail says why"},
            **WRITE_RESPONSES,
        },
    )
    async def import_run(request: Request) -> RunInfo:
        with tempfile.SpooledTemporaryFile(max_size=8 * 1024 * 1024) as spool:
            size = 0
            async for chunk in request.stream():
                size += len(chunk)
                if size > MAX_ARCHIVE_BYTES:
                    raise HTTPException(
                        status_code=413,
                        detail=f"a bundle has at most {MAX_ARCHIVE_BYTES} bytes",
                    )
                spool.write(chunk)
            spool.seek(0)
            try:
                rec = await run_in_threadpool(import_bundle, store, spool, who(request)[0])
            except BundleError as exc:
                raise HTTPException(status_code=422, detail=str(exc)) from exc
        return _info(rec)

    @router.get(
        "/runs/{run_id}",
        response_model=RunInfo,
        summary="Status and metrics of a run",
        responses={404: {"description": "no such run"}},
    )
    def get_run(run_id: RunId) -> RunInfo:
        rec = store.get(run_id)
        if rec is None:
            raise HTTPException(status_code=404, detail=f"no run with id {run_id!r}")
        return _info(rec)

    @router.patch(
        "/runs/{run_id}",
        response_model=RunInfo,
        summary="Name a run",
        responses={
            400: {"description": "the body cannot be parsed (not JSON, or not UTF-8)"},
            404: {"description": "no such run"},
            422: {"description": "a bad name"},
            **WRITE_RESPONSES,
        },
    )
    def rename_run(run_id: RunId, body: RunName, request: Request) -> RunInfo:
        current = store.get(run_id)
        if current is None:
            raise HTTPException(status_code=404, detail=f"no run with id {run_id!r}")
        check_may_change(request, current)
        try:
            check_name(body.name)
            rec = store.rename(run_id, body.name)
        except StoreError as exc:
            raise HTTPException(
                status_code=422,
                detail=[
                    {
                        "loc": ["body", "name"],
                        "msg": str(exc),
                        "type": "value_error",
                        "input": body.name,
                    }
                ],
            ) from exc
        except KeyError:
            raise HTTPException(status_code=404, detail=f"no run with id {run_id!r}") from None
        return _info(rec)

    @router.delete(
        "/runs/{run_id}",
        status_code=204,
        summary="Delete a run and its files (a running API run is cancelled, then deleted: 202)",
        responses={
            202: {"description": "the run was running: it is cancelled and deleted once stopped"},
            404: {"description": "no such run"},
            409: {"description": "still being written (a live run being saved)"},
            **WRITE_RESPONSES,
        },
    )
    def delete_run(run_id: RunId, request: Request) -> Response:
        current = store.get(run_id)
        if current is None:
            raise HTTPException(status_code=404, detail=f"no run with id {run_id!r}")
        check_may_change(request, current)
        if current.status in ("queued", "running") and executor.cancel(run_id, delete=True):
            return Response(status_code=202)
        try:
            store.delete(run_id)
        except KeyError:
            raise HTTPException(status_code=404, detail=f"no run with id {run_id!r}") from None
        except RunBusy as exc:
            raise HTTPException(status_code=409, detail=str(exc)) from exc
        return Response(status_code=204)

    def cached_or_made(rec: RunRecord, filename: str, write: Any) -> Any:
        """A file of store.cached, made under the render gate only if it is not there yet."""
        key = record_key(rec)
        path = store.run_dir(rec.id) / "cache" / f"{key}-{filename}"
        if path.exists():
            return path
        with gate.slot():
            return store.cached(rec.id, key, filename, write)

    @router.get(
        "/runs/{run_id}/bundle.zip",
        summary="The run as one archive: run.json, trace.npz, figures, replay.html; at most "
        "10 MB, its trace decimated if the whole one does not fit (run.json's decimation says "
        "so); full=true: every sample, whatever the size",
        response_class=FileResponse,
        responses={
            404: {"description": "no such run"},
            409: {"description": "not done yet"},
            **RENDER_RESPONSES,
        },
    )
    def bundle(run_id: RunId, full: bool = False) -> FileResponse:
        rec = get_done(run_id)
        name = "bundle-full.zip" if full else "bundle.zip"
        path = cached_or_made(rec, name, lambda tmp: write_bundle(store, rec, tmp, full))
        return FileResponse(
            path,
            media_type="application/zip",
            filename=f"forcelab-{run_id}{'-full' if full else ''}.zip",
        )

    @router.get(
        "/runs/{run_id}/replay.html",
        summary="The run as a self-contained page that plays offline (for slides)",
        response_class=FileResponse,
        responses={
            404: {"description": "no such run"},
            409: {"description": "not done yet"},
            **RENDER_RESPONSES,
        },
    )
    def replay(run_id: RunId) -> FileResponse:
        rec = get_done(run_id)
        path = cached_or_made(rec, "replay.html", _writer(store, rec, None))
        return FileResponse(path, media_type="text/html; charset=utf-8")

    @router.get(
        "/compare/{run_a}/{run_b}/replay.html",
        summary="Two runs in one offline page: b as a ghost arm and dashed series",
        response_class=Response,
        responses={
            200: {"content": {"text/html": {}}},
            404: {"description": "no such run"},
            409: {"description": "not done yet"},
            **RENDER_RESPONSES,
        },
    )
    def compare_replay(run_a: RunId, run_b: RunId) -> Response:
        a, b = get_done(run_a), get_done(run_b)

        def make() -> bytes:
            with gate.slot():
                return replay_html(store, a, b).encode()

        html = cache.get_or_make(f"replay:{record_key(a, b)}", make)
        return Response(content=html, media_type="text/html; charset=utf-8")

    def compare_figure(run_a: str, run_b: str, name: str, fmt: Format, diff: bool) -> Response:
        _check_figure(name)
        a, b = get_done(run_a), get_done(run_b)

        def make() -> bytes:
            with gate.slot():
                other = Other(store.load_arrays(b.id), b.events or [], run_label(b))
                title = f"a: {figure_title(a)}\nb: {figure_title(b)}"
                return render(
                    name,
                    store.load_arrays(a.id),
                    a.events or [],
                    title,
                    fmt,
                    other,
                    diff,
                    run_label(a),
                )

        data = cache.get_or_make(f"figure:{record_key(a, b)}:{name}:{fmt}:{diff}", make)
        return Response(content=data, media_type=MEDIA[fmt])

    @router.get(
        "/compare/{run_a}/{run_b}/figures/{name}.png",
        summary="Two runs in one figure (b interpolated onto a's times); diff=true: a - b",
        response_class=Response,
        responses=FIGURE_RESPONSES,
    )
    def compare_png(run_a: RunId, run_b: RunId, name: str, diff: bool = False) -> Response:
        return compare_figure(run_a, run_b, name, "png", diff)

    @router.get(
        "/compare/{run_a}/{run_b}/figures/{name}.svg",
        summary="Two runs in one figure, SVG (each series has an id a-*, b-* or diff-*)",
        response_class=Response,
        responses=FIGURE_RESPONSES,
    )
    def compare_svg(run_a: RunId, run_b: RunId, name: str, diff: bool = False) -> Response:
        return compare_figure(run_a, run_b, name, "svg", diff)

    @router.get(
        "/runs/{run_id}/trace.csv",
        summary="The trace, one row per sample (made from trace.npz on its first request)",
        response_class=FileResponse,
        responses={
            404: {"description": "no such run"},
            409: {"description": "not done yet"},
            **RENDER_RESPONSES,
        },
    )
    def trace_csv(run_id: RunId) -> FileResponse:
        get_done(run_id)
        path = store.trace_csv(run_id)
        if not path.exists():  # made on its first request (sec5: 80 000 rows)
            with gate.slot():
                path = store.ensure_csv(run_id)
        return FileResponse(path, media_type="text/csv", filename=f"forcelab-{run_id}.csv")

    @router.get(
        "/runs/{run_id}/trace.npz",
        summary="The trace's arrays, every sample, float64 exactly as computed (np.load)",
        response_class=FileResponse,
        responses={404: {"description": "no such run"}, 409: {"description": "not done yet"}},
    )
    def trace_npz(run_id: RunId) -> FileResponse:
        get_done(run_id)
        return FileResponse(
            store.trace_npz(run_id),
            media_type="application/octet-stream",
            filename=f"forcelab-{run_id}.npz",
        )

    def run_figure(run_id: str, name: str, fmt: Format) -> Response:
        _check_figure(name)
        rec = get_done(run_id)
        path = store.figure_path(rec.id, name, fmt)
        if not path.exists():
            with gate.slot():
                path = figure_file(store, rec, name, fmt)
        return Response(content=path.read_bytes(), media_type=MEDIA[fmt])

    @router.get(
        "/runs/{run_id}/figures/{name}.png",
        summary="A figure of the run: " + ", ".join(FIGURES),
        response_class=Response,
        responses=FIGURE_RESPONSES,
    )
    def figure(run_id: RunId, name: str) -> Response:
        return run_figure(run_id, name, "png")

    @router.get(
        "/runs/{run_id}/figures/{name}.svg",
        summary="A figure of the run, SVG: " + ", ".join(FIGURES),
        response_class=Response,
        responses=FIGURE_RESPONSES,
    )
    def figure_svg(run_id: RunId, name: str) -> Response:
        return run_figure(run_id, name, "svg")

    return router
