"""The `forcelab` command: the lab's entry point.

forcelab model                 print the A465 model summary (Appendix B)
forcelab run PRESET [...]      run a preset headless and write trace.csv and metrics.json
forcelab reproduce --out DIR   reproduce Sections 4 and 5: every preset, figures, report.md
forcelab sweep --out DIR       the sampling-time study (T = 10 ms .. 0.1 ms) alone
forcelab serve                 the live lab in the browser
forcelab export RUN_ID --out F a stored run as one offline HTML page (--compare RUN_ID2)
forcelab csv BUNDLE --out F    the trace of a bundle.zip as CSV (made from its trace.npz)
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from app.ui.look import GRAPHICS, PageLook


def _cmd_model(args: argparse.Namespace) -> int:
    from sim.model.robot import A465

    print(A465().summary())
    return 0


def parse_setting(text: str) -> tuple[str, object]:
    """NAME=VALUE of --set: a number, a comma-separated list of numbers, or a word.

    NAME is one of sim.spec.SETTINGS (`forcelab settings` lists them with units and rules);
    the value is checked by that setting's rule when the run is set up."""
    from sim.spec import SETTINGS

    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--set takes NAME=VALUE, got {text!r}")
    name, raw = (part.strip() for part in text.split("=", 1))
    if name not in SETTINGS:
        raise argparse.ArgumentTypeError(
            f"--set: unknown setting {name!r}; `forcelab settings` lists them: "
            + ", ".join(SETTINGS)
        )
    if SETTINGS[name].kind == "choice":
        return name, raw
    parts = [x.strip() for x in raw.strip("()[] ").split(",") if x.strip()]
    try:
        numbers = [float(x) for x in parts]
    except ValueError:
        return name, raw
    if not numbers:
        raise argparse.ArgumentTypeError(f"--set {name}= needs a value")
    return name, numbers[0] if len(numbers) == 1 else tuple(numbers)


def _cmd_settings(args: argparse.Namespace) -> int:
    """The table of sim.spec.SETTINGS: name, what it is and its rule, one line each."""
    from sim.spec import SETTINGS

    for name, s in SETTINGS.items():
        when = " (restarts a live run)" if s.restart else ""
        print(f"{name:24s} {s.rule}{when}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from tqdm import tqdm

    from sim.control.controller import CONTROLLER_NAMES
    from sim.control.user import ControllerFailed
    from sim.engine.runner import run
    from sim.experiments import PresetError, get_preset, with_overrides
    from sim.study.metrics import run_metrics

    box = None
    name = args.controller
    if name not in CONTROLLER_NAMES:  # a controller of one's own: FILE.py:Class, sandboxed
        from app.controllers.sandbox import Limits, Sandbox
        from sim.control.user import is_user_name, parse_spec, source_of

        try:
            path, cls = parse_spec(name)
            source = source_of(path, cls)
        except (ValueError, OSError) as exc:
            print(f"forcelab run: --controller {name}: {exc}", file=sys.stderr)
            return 2
        if not is_user_name(source.name):
            print(
                f"forcelab run: --controller {name}: a file name of letters, digits, '.', '_' "
                "and '-' only",
                file=sys.stderr,
            )
            return 2
        box = Sandbox(source, Limits(cpu_per_sample=args.cpu_per_sample), stderr=None)
        name = source.name
    overrides = {"controller": name, **dict(args.set or [])}  # --set wins
    try:
        preset = with_overrides(get_preset(args.preset), overrides)
    except (PresetError, ValueError) as exc:
        print(f"forcelab run: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bar = tqdm(
        total=preset.n_samples,
        unit="sample",
        desc=f"{preset.name} ({preset.controller}, T = {preset.T * 1e3:g} ms)",
        disable=args.quiet,
    )

    def progress(done: int, total: int) -> None:
        bar.update(done - bar.n)

    try:
        trace = run(preset, controller=box or preset.controller, progress=progress)
    except ControllerFailed as exc:  # the student's controller: its traceback, exit code 3
        bar.close()
        print(f"forcelab run: {exc}", file=sys.stderr)
        if exc.detail:
            print(exc.detail.rstrip(), file=sys.stderr)
        failed = getattr(exc, "trace", None)
        if failed is not None:
            failed.to_csv(out / "trace.csv")
            print(f"wrote the {len(failed)} samples before it to {out / 'trace.csv'}")
        return 3
    finally:
        bar.close()
        if box is not None:
            box.close()
    if box is not None:
        from app.lab.live import controller_source

        trace.settings.update(controller_source(box))
    trace.to_csv(out / "trace.csv")
    m = run_metrics(trace)
    (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    print(
        f"{preset.name}: max position error after {m['settle_time']:g} s "
        f"{m['max_position_error_settled']:.3f} mm, max orientation error "
        f"{m['max_orientation_error']:.2f} mrad, "
        f"final |force error| {m['final_force_error']:.3f} N, "
        f"computed at {m['real_time_factor']:.2f}x real time"
    )
    print(f"wrote {out / 'trace.csv'} and {out / 'metrics.json'}")
    # A diverged run is a result (the trace up to that sample is written), not a failure of
    # the command: metrics.json says "diverged": 1.
    for event in trace.events:
        if event.kind == "diverged":
            print(f"DIVERGED at t = {event.t:.4f} s: {event.detail['reason']}", file=sys.stderr)
    return 0


def _progress_bar(desc: str, quiet: bool, unit: str) -> tuple[Any, Callable[[int, int, str], None]]:
    """A tqdm bar and a progress(done, total, label) callback that drives it."""
    from tqdm import tqdm

    class _Lazy:
        """Opens the bar at the first report (its clock starts when its work does)."""

        bar: Any = None

        def close(self) -> None:
            if self.bar is not None:
                self.bar.close()

    lazy = _Lazy()

    def progress(done: int, total: int, label: str) -> None:
        if lazy.bar is None:
            lazy.bar = tqdm(total=total, unit=unit, desc=desc, disable=quiet,
                            unit_scale=unit == "sample")  # fmt: skip
        bar = lazy.bar
        if bar.total != total:
            bar.total = total
        bar.set_postfix_str(label, refresh=False)
        bar.update(done - bar.n)

    return lazy, progress


@contextmanager
def _executor(args: argparse.Namespace) -> Iterator[Executor | None]:
    """--scheduler: the runs on a dask cluster ("local": a LocalCluster of --workers
    processes); without it None, the studies' own local pool."""
    if args.scheduler is None:
        yield None
        return
    from app.cluster import dask_executor

    with dask_executor(args.scheduler, workers=args.workers) as pool:
        yield pool


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sim.study.reproduce import publish, reproduce

    bar, progress = _progress_bar("reproduce", args.quiet, "sample")
    sweep_bar: Any = None
    sweep_progress: Callable[[int, int, str], None] | None = None
    if not args.no_sweep:
        sweep_bar, sweep_progress = _progress_bar("sweep", args.quiet, "run")
    try:
        with _executor(args) as pool:
            res = reproduce(
                Path(args.out),
                quick=args.quick,
                progress=progress,
                sweep=not args.no_sweep,
                svg=not args.no_svg,
                workers=args.workers,
                sweep_progress=sweep_progress,
                executor=pool,
            )
    finally:
        bar.close()
        if sweep_bar is not None:
            sweep_bar.close()
    for col in [c.key for c in res.plan.columns] + ["sweep"]:
        cells = [r for r in res.results if r.column == col]
        if cells:
            n = {v: sum(r.verdict == v for r in cells) for v in ("holds", "differs")}
            print(f"{col}: {len(cells)} claims, {n['holds']} hold, {n['differs']} differ")
    for note in res.plan.notes:
        print(f"note: {note}")
    print(f"{len(res.figures)} figures; {res.wall_time:.0f} s")
    print(f"wrote {res.report_path}")
    if args.publish:
        written = publish(args.out, args.publish)
        print(f"published {written[0]} and {len(written) - 1} figures")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sim.study.sweep import run_sweep, sweep_markdown

    bar, progress = _progress_bar("sweep", args.quiet, "run")
    try:
        with _executor(args) as pool:
            sw = run_sweep(
                Path(args.out), quick=args.quick, progress=progress, workers=args.workers,
                svg=not args.no_svg, executor=pool,
            )  # fmt: skip
    finally:
        bar.close()
    (Path(args.out) / "sweep.md").write_text(sweep_markdown(sw) + "\n")
    for r in sw.rows:
        state = (
            "finished" if r["status"] == "finished" else f"diverged at t = {r['diverged_at']:.2f} s"
        )
        print(
            f"T = {r['T'] * 1e3:g} ms: {state}, p90 force error {r['force_p90']:.3g} N, "
            f"p90 position error {r['position_p90'] * 1e3:.3g} mm"
        )
    print(f"wrote {Path(args.out) / 'sweep.md'} and {sw.figure} ({sw.wall_time:.0f} s)")
    return 0


def _lessons_dir(text: str) -> Path:
    path = Path(text).expanduser()
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is not a folder")
    return path.resolve()


#: Lab processes per core by default (sandbox). One: since a process runs all its sessions in one
#: thread (app.lab.display), two processes of 15 sessions hold 30 clients as four of 8 did
#: (docs/performance.md, "A classroom on two cores"). A process costs about 240 MB.
LAB_PROCESSES_PER_CORE = 1


def _lab_processes(args: argparse.Namespace) -> int:
    """--lab-processes, or its default: one per CPU core in sandbox mode, one for a lecture."""
    if args.lab_processes is None:
        return 1 if args.lecture else LAB_PROCESSES_PER_CORE * max(1, os.cpu_count() or 1)
    if args.lecture and args.lab_processes > 1:
        raise SystemExit(
            "forcelab serve: a --lecture runs in one process (its one shared loop lives "
            "there): leave out --lab-processes or give 1"
        )
    if args.lab_processes < 0:
        raise SystemExit("forcelab serve: --lab-processes is 0 or more")
    return int(args.lab_processes)


def _cmd_serve(args: argparse.Namespace) -> int:
    if args.schedule is not None:  # read before anything starts: a broken file is refused
        from app.lab.teacher_schedule import ScheduleFileError, read_schedule

        try:
            read_schedule(args.schedule)
        except ScheduleFileError as exc:
            print(f"forcelab serve: --schedule {exc}", file=sys.stderr)
            return 2
    from app.web.server import serve

    serve(
        host=args.host,
        port=args.port,
        data_dir=args.data_dir,
        max_concurrent_runs=args.max_runs,
        lecture=args.lecture,
        teacher_token=args.teacher_token,
        public_url=args.public_url,
        max_sessions_per_address=args.sessions_per_address,
        run_budget_s=args.run_budget,
        lessons_dir=args.lessons,
        controllers_dir=args.controllers,
        look=PageLook(projector=args.projector, graphics=args.graphics),
        schedule_file=args.schedule,
        lab_processes=_lab_processes(args),
    )
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from pathlib import Path

    from app.runs.export import replay_html
    from app.runs.store import RunStore, StoreError, check_id, write_atomic
    from app.web.server import default_data_dir

    data_dir = Path(args.data_dir) if args.data_dir else default_data_dir()
    if not (data_dir / "forcelab.sqlite").exists():
        print(f"forcelab export: no run store in {data_dir} (see --data-dir)", file=sys.stderr)
        return 2
    store = RunStore(data_dir)
    recs = []
    for run_id in (args.run_id, *([args.compare] if args.compare else [])):
        try:
            rec = store.get(check_id(run_id))
        except StoreError as exc:
            print(f"forcelab export: {exc}", file=sys.stderr)
            return 2
        if rec is None or rec.status != "done":
            state = "no such run" if rec is None else f"the run is {rec.status}"
            print(f"forcelab export: {run_id}: {state} in {store.data_dir}", file=sys.stderr)
            return 2
        recs.append(rec)
    html = replay_html(store, recs[0], recs[1] if len(recs) > 1 else None)
    out = Path(args.out)

    def write(tmp: Path) -> None:
        tmp.write_text(html, encoding="utf-8")
        tmp.chmod(0o644)  # a page to share (mkstemp makes files private)

    write_atomic(out, write)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB): open it in a browser; no server")
    return 0


def _cmd_csv(args: argparse.Namespace) -> int:
    """A bundle's trace as CSV, offline: read (and checked) as an import reads it, written by
    the same Trace.to_csv as the server's GET /api/runs/{id}/trace.csv."""
    from app.runs.bundle import BundleError, read_bundle
    from app.runs.store import decimation_text, write_atomic
    from sim.engine.trace import Trace

    source = Path(args.bundle)
    if not source.is_file():
        print(f"forcelab csv: no file {source}", file=sys.stderr)
        return 2
    try:
        bundle = read_bundle(source)
    except BundleError as exc:
        print(f"forcelab csv: {source} is not a ForceLab bundle: {exc}", file=sys.stderr)
        return 2
    arrays = bundle.arrays
    data = {k: v for k, v in arrays.items() if k != "T"}
    rec = bundle.record
    trace = Trace(rec.preset, rec.controller, float(arrays["T"]), data, [], {})
    out = Path(args.out)
    write_atomic(out, trace.to_csv)
    out.chmod(0o644)
    print(f"wrote {out} ({len(trace)} samples, {out.stat().st_size / 1e6:.1f} MB)")
    if rec.decimation:
        print(
            f"the bundle's trace is decimated: {decimation_text(rec.decimation)}, with the "
            "first, the last and the samples around each change; the full-rate CSV is GET "
            "/api/runs/<id>/trace.csv on the server that made it"
        )
    return 0


# --- forcelab lesson: list the lessons, check them headless (app/lessons/lesson.py) ---------------
def _cmd_lesson(args: argparse.Namespace) -> int:
    from app.lessons.lesson import LessonError, check_lesson, find_lesson, load_lessons

    try:
        lessons = load_lessons(Path(args.dir)) if args.dir else load_lessons()
    except LessonError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.action == "list":
        for lesson in lessons.values():
            print(f"{lesson.number}  {lesson.id:12s} {lesson.title} ({lesson.section})")
        return 0
    if not args.lesson:
        print("error: forcelab lesson check ID|NUMBER|all", file=sys.stderr)
        return 2
    try:
        chosen = (
            list(lessons.values())
            if args.lesson == ["all"]
            else [find_lesson(key, lessons) for key in args.lesson]
        )
    except LessonError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    box = None
    if args.controller:  # the steps that ask for the student's controller run this one
        from app.controllers.sandbox import Sandbox
        from sim.control.user import parse_spec, source_of

        try:
            box = Sandbox(source_of(*parse_spec(args.controller)), stderr=None)
        except (ValueError, OSError) as exc:
            print(f"error: --controller {args.controller}: {exc}", file=sys.stderr)
            return 2
    failed = []
    for lesson in chosen:
        print(f"\nlesson {lesson.number} ({lesson.id}): {lesson.title}")
        try:
            report = check_lesson(lesson, student=box)
        finally:
            if box is not None:
                box.close()
        print(report.table())
        for s in report.steps:
            if s.detail:  # the student's controller failed in this step
                print(f"{s.step}: {s.status}\n{s.detail.rstrip()}")
        if report.broken_negatives:
            verdict = (
                "BROKEN: a negative control passes without the lesson's cause (steps "
                f"{', '.join(report.broken_negatives)})"
            )
        elif not report.passed:
            verdict = "BROKEN: a checkpoint the scripted run misses"
        else:
            verdict = "passes, and every negative control fails"
        print(f"-> {verdict} ({report.wall_time:.1f} s)")
        if report.without_negative:
            print(f"   steps without a negative control: {', '.join(report.without_negative)}")
        if not report.passed:
            failed.append(lesson.id)
    if failed:
        print(f"\nbroken lessons: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="forcelab", description="ForceLab: model-free robot force control, live."
    )
    sub = parser.add_subparsers(dest="command")
    p_model = sub.add_parser("model", help="print the A465 model summary (Appendix B)")
    p_model.set_defaults(func=_cmd_model)
    p_run = sub.add_parser("run", help="run a preset headless, write trace.csv and metrics.json")
    p_run.add_argument("preset", help="exp1 .. exp5 or sec5")
    p_run.add_argument(
        "--set",
        action="append",
        type=parse_setting,
        metavar="NAME=VALUE",
        help="change a setting of the preset (a gain by the paper's name, T, duration, "
        "friction, mu, force_noise, ...: `forcelab settings` lists them all)",
    )
    p_run.add_argument(
        "--controller",
        default="paper",
        metavar="NAME|FILE.py:Class",
        help="paper (the paper's control-observer, default), ref10, quat2, model_based, or "
        "a controller of one's own, FILE.py:Class (lessons/controllers/template.py), run in a "
        "sandboxed process",
    )
    p_run.add_argument(
        "--cpu-per-sample",
        type=float,
        default=0.2,
        metavar="SECONDS",
        help="a controller of one's own: the CPU time one step() may use (default 0.2 s)",
    )
    p_run.add_argument("--out", required=True, help="directory for trace.csv and metrics.json")
    p_run.add_argument("--quiet", action="store_true", help="no progress bar")
    p_run.set_defaults(func=_cmd_run)
    p_set = sub.add_parser(
        "settings", help="list every setting of --set (and the API, the lessons) with its rule"
    )
    p_set.set_defaults(func=_cmd_settings)
    p_rep = sub.add_parser(
        "reproduce",
        help="reproduce Sections 4 and 5: every preset, the baselines, the figures, report.md",
    )
    p_rep.add_argument("--out", required=True, help="directory for report.md and figures/")
    p_rep.add_argument("--quick", action="store_true", help="shortened runs (CI), quick sweep")
    p_rep.add_argument("--no-sweep", action="store_true", help="skip the sampling-time sweep")
    p_rep.add_argument("--no-svg", action="store_true", help="PNG figures only")
    p_rep.add_argument("--workers", type=int, default=2, help="processes of the sweep (2)")
    p_rep.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run on dask.distributed: 'local' (a LocalCluster of --workers processes) or a "
        "scheduler's address, e.g. tcp://host:8786 (needs the 'cluster' extra)",
    )
    p_rep.add_argument(
        "--publish",
        metavar="DOCS_DIR",
        default=None,
        help="then copy report.md to DOCS_DIR/reproduction.md and the PNGs to DOCS_DIR/figures",
    )
    p_rep.add_argument("--quiet", action="store_true", help="no progress bar")
    p_rep.set_defaults(func=_cmd_reproduce)
    p_sweep = sub.add_parser(
        "sweep", help="the sampling-time study alone: best errors at T = 10 ms .. 0.1 ms"
    )
    p_sweep.add_argument("--out", required=True, help="directory for sweep.md, .json, .png")
    p_sweep.add_argument("--quick", action="store_true", help="T = 10, 1, 0.1 ms, short runs")
    p_sweep.add_argument("--no-svg", action="store_true", help="PNG figures only")
    p_sweep.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    p_sweep.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run on dask.distributed: 'local' (a LocalCluster of --workers processes) or a "
        "scheduler's address, e.g. tcp://host:8786 (needs the 'cluster' extra)",
    )
    p_sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    p_sweep.set_defaults(func=_cmd_sweep)
    p_serve = sub.add_parser(
        "serve", help="the live lab, the API and its docs in the browser, on one port"
    )
    p_serve.add_argument(
        "--controllers",
        type=_lessons_dir,
        default=None,
        metavar="DIR",
        help="a folder of controllers of one's own (FILE.py with UserController classes, "
        "lessons/controllers/template.py): the lab's Controller list offers them, read again "
        "when a file changes; each runs in a sandboxed process",
    )
    p_serve.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine)"
    )
    p_serve.add_argument("--port", type=int, default=8000, help="port (default 8000; 0: any free)")
    p_serve.add_argument(
        "--data-dir",
        default=None,
        help="where runs are stored (default $FORCELAB_DATA_DIR or ./data)",
    )
    p_serve.add_argument(
        "--max-runs", type=int, default=2, help="headless API runs computed at once (default 2)"
    )
    p_serve.add_argument(
        "--projector",
        action="store_true",
        help="every page opens in projector mode (large type, thick lines, arrows and labels; "
        "the View folder's checkbox turns it off for one page)",
    )
    p_serve.add_argument(
        "--graphics",
        choices=GRAPHICS,
        default="full",
        help="full: shadows and the sky's light (default); fast: neither, for computers "
        "without a graphics card, whose browser draws the scene on the CPU (the View folder's "
        "checkbox changes it for one page)",
    )
    p_serve.add_argument(
        "--lecture",
        action="store_true",
        help="one shared live run; only the page given the teacher token controls it",
    )
    p_serve.add_argument(
        "--teacher-token",
        default=None,
        help="the teacher token: controls a --lecture (default: a random one, printed at "
        "start); in both modes it may rename and delete every run (lab, or the API's "
        "X-Teacher-Token header)",
    )
    p_serve.add_argument(
        "--public-url",
        default=None,
        help="the URL students open (e.g. http://lab.school.example:8000): its host name is "
        "allowed in the Host header besides the loopback names and --host",
    )
    p_serve.add_argument(
        "--sessions-per-address",
        type=int,
        default=None,
        help="live sessions one client address may open (default 6, "
        "$FORCELAB_MAX_SESSIONS_PER_ADDRESS)",
    )
    p_serve.add_argument(
        "--run-budget",
        type=float,
        default=None,
        help="wall-clock seconds one API run may compute before it is stopped (default 900)",
    )
    p_serve.add_argument(
        "--lessons",
        metavar="DIR",
        type=_lessons_dir,
        default=None,
        help="a folder of your own lessons, shown in place of the built-in lessons/ (copy one "
        "in to keep it); read again when a file changes; a broken file is an error line of the "
        "lesson list (check them with `forcelab lesson check --dir DIR`)",
    )
    p_serve.add_argument(
        "--schedule",
        metavar="FILE",
        type=Path,
        default=None,
        help="the teacher's schedule: changes at set times that every student's run meets, one "
        "event a line, e.g. '3: mu=0.5' (examples/schedule.txt); shown in every panel, "
        "recorded in every run; read again when the file changes (a broken edit keeps the "
        "previous schedule); a lesson step's set-up runs its own schedule instead",
    )
    p_serve.add_argument(
        "--lab-processes",
        metavar="N",
        type=int,
        default=None,
        help="sandbox mode: run the live sessions in N lab processes behind the one port, each "
        "session pinned to one, a crashed one restarted (default: one per CPU core; 0 or 1: "
        "the sessions in the server's own process). A --lecture is always one process: its "
        "one shared loop lives there. docs/deployment.md, 'Lab processes'",
    )
    p_serve.set_defaults(func=_cmd_serve)
    p_export = sub.add_parser(
        "export", help="a stored run as one self-contained HTML page that plays offline"
    )
    p_export.add_argument("run_id", metavar="RUN_ID", help="the id of a done run (GET /api/runs)")
    p_export.add_argument("--out", required=True, help="the HTML file to write")
    p_export.add_argument(
        "--compare", metavar="RUN_ID2", default=None, help="a second run: ghost arm, dashed series"
    )
    p_export.add_argument(
        "--data-dir", default=None, help="the run store (default $FORCELAB_DATA_DIR or ./data)"
    )
    p_export.set_defaults(func=_cmd_export)
    p_csv = sub.add_parser(
        "csv", help="the trace of a bundle.zip as CSV, one row per sample (from its trace.npz)"
    )
    p_csv.add_argument(
        "bundle", metavar="BUNDLE", help="a bundle.zip (GET /api/runs/{id}/bundle.zip)"
    )
    p_csv.add_argument("--out", required=True, help="the CSV file to write")
    p_csv.set_defaults(func=_cmd_csv)
    p_lesson = sub.add_parser(
        "lesson", help="the guided lessons: list them, or check that their checkpoints are met"
    )
    p_lesson.add_argument("action", choices=("list", "check"))
    p_lesson.add_argument("lesson", nargs="*", help="lesson ids or numbers, or all (check)")
    p_lesson.add_argument("--dir", default=None, help="a folder of lessons (default: lessons/)")
    p_lesson.add_argument(
        "--controller",
        default=None,
        metavar="FILE.py:Class",
        help='your own controller, for the steps that ask for it (controller = "student")',
    )
    p_lesson.set_defaults(func=_cmd_lesson)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 0
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
