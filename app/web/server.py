"""`forcelab serve`: the landing page, the live lab and the API on one port (FastAPI + uvicorn).

    /            landing page: what to do first
    /lab/        the live lab (viser's client; its websocket is relayed to viser, app.web.relay)
    /api/...     presets, headless runs, traces, figures, live sessions (app.web.api)
    /class       the teacher's class view: who is where in which lesson (app.web.classview)
    /docs        the API's OpenAPI documentation

Viser listens on an internal loopback port chosen by the OS; only uvicorn's port is public, and
it binds 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import html
import logging
import os
import secrets
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse

from app.lab.teacher_schedule import TeacherSchedule
from app.lessons.library import LessonLibrary, default_library
from app.runs.bundle import MAX_ARCHIVE_BYTES
from app.runs.jobs import MAX_CONCURRENT_RUNS, RUN_BUDGET_S, RunExecutor
from app.runs.store import DEFAULT_DATA_DIR, RunStore
from app.ui.look import DEFAULT_LOOK, PageLook
from app.web import api, classview, errors, relay
from app.web.guard import GuardMiddleware, GuardSettings, load_secret
from app.web.landing import landing_page
from app.web.limits import LIMIT_RESPONSES, MAX_WS_MESSAGE, RATE_PER_S, LimitsMiddleware

#: Statuses any route may answer from app.web.guard (for the OpenAPI spec).
GUARD_RESPONSES: dict[int | str, dict[str, Any]] = {
    403: {"description": "a wrong X-Teacher-Token (or a write from another site)"},
    421: {"description": "the Host header names another server (DNS rebinding is refused)"},
}

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8000
DATA_DIR_ENV = "FORCELAB_DATA_DIR"
LOG_ENV = "FORCELAB_LOG"


def default_data_dir() -> Path:
    return Path(os.environ.get(DATA_DIR_ENV, DEFAULT_DATA_DIR))


def create_app(
    data_dir: Path | str | None = None,
    *,
    lab: bool = True,
    max_concurrent_runs: int = MAX_CONCURRENT_RUNS,
    rate_per_s: float = RATE_PER_S,
    lecture: bool = False,
    teacher_token: str | None = None,
    host: str = DEFAULT_HOST,
    public_url: str | None = None,
    extra_hosts: tuple[str, ...] = (),
    max_sessions_per_address: int | None = None,
    run_budget_s: float = RUN_BUDGET_S,
    lessons_dir: Path | str | None = None,
    controllers_dir: Path | str | None = None,
    look: PageLook = DEFAULT_LOOK,
    schedule_file: Path | str | None = None,
    lab_processes: int = 0,
) -> FastAPI:
    """The whole server as an ASGI app. lab=False leaves out the live lab (API only).

    Every request passes app.web.guard first (Host allow-list from `host`, `public_url` and
    `extra_hosts`; same-origin writes; content types; the identity cookie; the teacher header;
    body read timeout; security headers).

    Every request passes app.web.limits first: bodies over 64 kB get 413, more than `rate_per_s`
    requests per second from one address (beyond a burst) get 429.

    lecture=True: one shared live run; only clients that enter `teacher_token` (one is made
    with secrets.token_urlsafe if None; see app.state.teacher_token) control it.

    lessons_dir: the folder of lessons the lab and GET /api/lessons show, in place of the
    built-in lessons/ (app.lessons.library: read again when its files change).

    controllers_dir: a folder of controllers of one's own the lab offers in its Controller list
    (app.controllers.library: read again when its files change; each runs sandboxed). Code is
    only ever taken from that folder, never from a browser.

    look: how every page of the lab opens (projector mode, fast graphics: app.ui.panel.PageLook).

    schedule_file: the teacher's schedule (app.lab.teacher_schedule): every run of the lab
    meets its events; read again when the file changes. A broken file raises
    ScheduleFileError (naming the line) here, before anything starts.

    lab_processes: 2 or more runs the sandbox's sessions in that many lab processes behind the
    one port (app.lab.pool.LabPool; it returns once they are ready); 0 or 1, the lab in this
    process. A lecture is always in this process (its one shared loop is one process's).
    """
    if lecture and lab_processes > 1:
        raise ValueError("a lecture runs in one process: lab_processes must be 0 or 1")
    schedule = TeacherSchedule(Path(schedule_file)) if schedule_file is not None else None
    if lecture and not teacher_token:
        teacher_token = secrets.token_urlsafe(12)
    store = RunStore(default_data_dir() if data_dir is None else data_dir)
    executor = RunExecutor(store, max_concurrent=max_concurrent_runs, budget_s=run_budget_s)
    library = LessonLibrary(Path(lessons_dir)) if lessons_dir is not None else default_library()
    the_lab: Any = None
    if lab:
        from app.lab.pool import LabPool, LabSettings  # viser starts a thread
        from app.lab.viser_lab import MAX_SESSIONS_PER_ADDRESS

        settings = LabSettings(
            data_dir=str(store.data_dir),
            max_concurrent_runs=max_concurrent_runs,
            run_budget_s=run_budget_s,
            teacher_token=teacher_token,
            max_per_address=max_sessions_per_address or MAX_SESSIONS_PER_ADDRESS,
            lessons_dir=str(Path(lessons_dir).resolve()) if lessons_dir is not None else None,
            controllers_dir=(
                str(Path(controllers_dir).resolve()) if controllers_dir is not None else None
            ),
            look=look,
            log_level=logging.getLevelName(logging.getLogger().getEffectiveLevel()),
            schedule_file=str(schedule.path) if schedule is not None else None,
        )
        if lab_processes > 1:
            the_lab = LabPool(settings, lab_processes, lessons=library)
        else:
            the_lab = settings.build(executor, lecture=lecture, lessons=library, schedule=schedule)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        yield
        if the_lab is not None:
            the_lab.stop()

    app = FastAPI(
        title="ForceLab",
        version="0.1.0",
        summary="Robot force control without dynamic model: the CRS A465, live and headless.",
        lifespan=lifespan,
        responses={**LIMIT_RESPONSES, **GUARD_RESPONSES},
    )
    errors.install(app)
    # A bundle upload is the one big body: POST /api/imports bounds it itself (app.runs.bundle).
    app.add_middleware(
        LimitsMiddleware, rate=rate_per_s, large_bodies={"/api/imports": MAX_ARCHIVE_BYTES}
    )
    guard = GuardSettings.for_server(
        load_secret(store.data_dir),
        host=host,
        public_url=public_url,
        teacher_token=teacher_token,
        extra_hosts=extra_hosts,
    )
    app.add_middleware(GuardMiddleware, settings=guard)  # outermost: before the limits
    app.state.guard = guard
    app.state.store = store
    app.state.executor = executor
    app.state.lab = the_lab
    app.state.teacher_token = teacher_token if lecture else None  # for serve() to print, once
    app.state.lessons = library
    app.state.schedule = schedule
    app.include_router(api.make_router(store, executor, the_lab, lessons=library))
    if the_lab is not None:
        app.include_router(relay.make_router(the_lab))
        app.include_router(classview.make_router(the_lab, store))  # /class, for the teacher

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def landing(request: Request) -> HTMLResponse:
        base = str(request.base_url).rstrip("/")
        return HTMLResponse(landing_page(lecture).replace("{HOST}", html.escape(base)))

    return app


def serve(
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    data_dir: Path | str | None = None,
    max_concurrent_runs: int = MAX_CONCURRENT_RUNS,
    lecture: bool = False,
    teacher_token: str | None = None,
    public_url: str | None = None,
    max_sessions_per_address: int | None = None,
    run_budget_s: float | None = None,
    lessons_dir: Path | str | None = None,
    controllers_dir: Path | str | None = None,
    look: PageLook = DEFAULT_LOOK,
    schedule_file: Path | str | None = None,
    lab_processes: int = 0,
) -> None:
    """Run the server until interrupted (Ctrl-C). port 0 picks a free port (printed).

    lab_processes: see create_app (2 or more: that many lab processes, sandbox mode only).

    lecture=True: one shared run; the teacher token (given, or made here) is printed once.

    $FORCELAB_LOG sets the log level (e.g. DEBUG: every GUI message and every event applied).
    """
    import socket

    import uvicorn

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise SystemExit(f"forcelab serve: cannot listen on {host}:{port}: {exc.strerror}") from exc
    sock.listen(2048)  # connections wait in the backlog from now on, before uvicorn accepts
    bound = sock.getsockname()[1]
    level = os.environ.get(LOG_ENV, "WARNING").upper()
    logging.basicConfig(level=level, format="%(asctime)s %(threadName)s %(name)s: %(message)s")
    for noisy in ("websockets", "uvicorn", "asyncio", "matplotlib", "PIL"):
        logging.getLogger(noisy).setLevel(max(logging.INFO, logging.getLevelName(level)))
    app = create_app(
        data_dir,
        max_concurrent_runs=max_concurrent_runs,
        lecture=lecture,
        teacher_token=teacher_token,
        host=host,
        public_url=public_url,
        max_sessions_per_address=max_sessions_per_address,
        run_budget_s=run_budget_s if run_budget_s is not None else RUN_BUDGET_S,
        lessons_dir=lessons_dir,
        controllers_dir=controllers_dir,
        look=look,
        schedule_file=schedule_file,
        lab_processes=lab_processes,
    )
    shown = f"[{host}]" if ":" in host else host
    store: RunStore = app.state.store
    print(f"ForceLab is running: open http://{shown}:{bound}/", flush=True)
    print(
        f"  the lab: http://{shown}:{bound}/lab/   API docs: http://{shown}:{bound}/docs",
        flush=True,
    )
    print(f"  runs are stored in {store.data_dir}; stop with Ctrl-C", flush=True)
    catalogue = app.state.lessons.current()
    print(
        f"  lessons from {catalogue.directory}: {len(catalogue.lessons)} "
        f"(read again when a file changes)"
        + (f"; {len(catalogue.problems)} could not be loaded" if catalogue.problems else ""),
        flush=True,
    )
    schedule: TeacherSchedule | None = app.state.schedule
    if schedule is not None:
        state = schedule.current()
        print(
            f"  the teacher's schedule from {schedule.path}: {len(state.schedule)} events, in "
            "every run (read again when the file changes)",
            flush=True,
        )
        for event in state.schedule:
            print(f"    t = {event.text()}", flush=True)
    pool = app.state.lab
    if getattr(pool, "pids", None):
        times = ", ".join(f"{t:.1f}" for t in pool.start_times)
        print(
            f"  {len(pool.pids)} lab processes (pids {', '.join(map(str, pool.pids))}; "
            f"started in {times} s)",
            flush=True,
        )
    if lecture:
        print("  lecture mode: one shared run; the teacher types this token in the lab", flush=True)
        print(f"  teacher token: {app.state.teacher_token}", flush=True)
    config = uvicorn.Config(
        app,
        log_level="warning",
        ws_per_message_deflate=False,  # the relayed viser stream is not worth compressing
        ws_max_size=MAX_WS_MESSAGE,  # what a lab client legitimately sends, not 16 MiB
    )
    uvicorn.Server(config).run(sockets=[sock])
