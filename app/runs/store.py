"""Where runs live: an embedded SQLite database (stdlib sqlite3) with the trace files beside it.

    DATA_DIR/forcelab.sqlite          one row per run: settings, status, metrics, events
    DATA_DIR/runs/<id>/trace.npz      the trace's arrays, exact (compressed, write_npz): the run
    DATA_DIR/runs/<id>/trace.csv      the same as text, one row per sample (Trace.to_csv), made
                                      from trace.npz on its first request (ensure_csv)
    DATA_DIR/runs/<id>/<figure>.png   figures, made on first request (and <figure>.svg)
    DATA_DIR/runs/<id>/cache/         bundle.zip (at most 10 MB), bundle-full.zip (every sample)
                                      and replay.html, keyed by the record's hash
    DATA_DIR/procs/<token>.lock       one per process using the store, locked while it lives

A run is one bundle: its row (settings, events, metrics, seed, code version, name, status and
times) and its trace files. The simulation has no random element (the sensors are ideal, as in
the paper): the same preset, controller, settings and code version give the same trace to the
last bit. `seed` records the seed of the only generator there is (sim.engine.plant.Sensors.seed, the
sensor noise, off in every preset), so that a run states everything that reproduces it.

Every file is written atomically: to a temporary file in the same directory, then os.replace,
so a reader never sees half a file. Each call opens its own connection (sqlite3 connections are
not shared between threads); WAL mode lets readers go on while a run is being stored.

The order of writes keeps every crash at the old state or the new one:
  * a run: row inserted (queued), then trace.npz, then the row set to done in one
    transaction; files are served only for a done row, so a crash before that leaves a run
    marked interrupted when a store next opens, never a done run with missing files. Several
    processes may share one store: a row names the process computing it (process_token), and
    only a run whose process has ended (its lock in DATA_DIR/procs/ is free) is marked;
  * an import: files first into a fresh directory, then the row inserted as done;
  * a rename: one UPDATE; cached bundles carry a hash of the record in their file name, so a
    bundle made before the rename is never served after it;
  * a delete: the row first (the run is gone for every reader), then its directory; a directory
    left by a crash between the two has no row and is removed when a store next opens, once
    nothing was written in it for ORPHAN_GRACE_S (an import of another process writes there).
"""

from __future__ import annotations

import fcntl
import functools
import json
import logging
import math
import os
import re
import shutil
import sqlite3
import subprocess
import tempfile
import threading
import time
import uuid
import zipfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np

from sim.engine.plant import Sensors
from sim.engine.runner import Trace
from sim.engine.trace import complete_columns
from sim.experiments import PRESETS, with_overrides
from sim.spec import SETTINGS, PresetError, RunSettings, Timeline, diff, make_surface

log = logging.getLogger(__name__)

#: Files derived from a run and cached under its directory (bundle-full.zip: every sample
#: whatever its size; bundle.zip: decimated if that does not fit, app.runs.bundle).
CACHED_FILES = ("bundle.zip", "bundle-full.zip", "replay.html")
#: The fields of a record's `decimation` (RunRecord).
DECIMATION_KEYS = ("every", "samples", "kept", "T")

RunStatus = Literal["queued", "running", "done", "failed", "interrupted"]

DEFAULT_DATA_DIR = Path("data")
DB_NAME = "forcelab.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    id TEXT PRIMARY KEY,
    source TEXT NOT NULL,            -- 'api' or 'live'
    preset TEXT NOT NULL,
    controller TEXT NOT NULL,
    settings TEXT NOT NULL,          -- JSON: the overrides ("set") of the request
    status TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0,
    created REAL NOT NULL,
    started REAL,
    finished REAL,
    metrics TEXT,                    -- JSON
    events TEXT,                     -- JSON list of {t, kind, detail}
    error TEXT,
    name TEXT NOT NULL DEFAULT '',   -- given by the student (rename)
    seed INTEGER,                    -- see the module docstring: runs are deterministic
    code_version TEXT,               -- package version, git commit, dirty or not
    owner TEXT NOT NULL DEFAULT '',  -- identity of the client that made it ('' = nobody)
    process TEXT NOT NULL DEFAULT '', -- the process computing it (process_token; '' = unknown)
    decimation TEXT                  -- JSON {every, samples, kept, T} of an imported decimated
                                     -- trace (Decimation); NULL: every sample
);
"""

#: The class view's owners of today (RunStore.owners_since; EXPLAIN QUERY PLAN in the tests).
OWNERS_SINCE = (
    "SELECT owner, MAX(created) FROM runs WHERE owner != '' AND created >= ? "
    "GROUP BY +owner ORDER BY MAX(created) DESC LIMIT ?"
)

#: Columns added after the first schema: (name, SQL type and default), for ALTER TABLE.
_ADDED_COLUMNS = (
    ("name", "TEXT NOT NULL DEFAULT ''"),
    ("seed", "INTEGER"),
    ("code_version", "TEXT"),
    ("owner", "TEXT NOT NULL DEFAULT ''"),
    ("process", "TEXT NOT NULL DEFAULT ''"),
    ("decimation", "TEXT"),
)

#: [s] A run directory without a row is removed when a store opens only if nothing was written
#: in it for this long: another process sharing the store may be importing into it (files
#: first, then the row) right now. A save takes seconds (sec5's trace.npz: 1.4 s).
ORPHAN_GRACE_S = 300.0

#: The seed every run uses: the sensor-noise generator's (the only random element, unused).
RUN_SEED = Sensors().seed
MAX_NAME = 80
_ID = re.compile(r"^[0-9a-f]{1,32}$")
_ROOT = Path(__file__).resolve().parents[2]


class StoreError(ValueError):
    """A request the store refuses: names what and why."""


class RunBusy(StoreError):
    """The run is still being computed or written."""


def check_id(run_id: str) -> str:
    """A run id as the store makes them (lower-case hex), or StoreError: ids become paths."""
    if not isinstance(run_id, str) or not _ID.match(run_id):
        raise StoreError(f"not a run id: {run_id!r} (1..32 lower-case hex digits)")
    return run_id


def check_name(name: str) -> str:
    """A run's name: 1..80 printable characters, not only spaces (stripped at both ends)."""
    if not isinstance(name, str):
        raise StoreError("a name is text")
    text = name.strip()
    if not 1 <= len(text) <= MAX_NAME:
        raise StoreError(f"a name has 1..{MAX_NAME} characters (not only spaces), got {len(text)}")
    if not text.isprintable():
        raise StoreError("a name has only printable characters (no tabs, newlines, controls)")
    return text


@functools.cache
def code_version() -> str:
    """'forcelab 0.1.0' plus '+git <commit>' (and ' dirty') when the source is a git checkout.

    Computed once per process; never fails: without git, or outside a checkout, the package
    version alone.
    """
    try:
        from importlib.metadata import PackageNotFoundError, version

        try:
            base = f"forcelab {version('forcelab')}"
        except PackageNotFoundError:
            base = "forcelab (not installed)"
    except Exception:  # pragma: no cover - importlib.metadata is stdlib
        base = "forcelab"
    try:

        def git(*args: str) -> str:
            return subprocess.run(
                ["git", "-C", str(_ROOT), *args],
                capture_output=True,
                text=True,
                timeout=5.0,
                check=True,
            ).stdout.strip()

        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return base
    return f"{base} +git {commit[:12]}" + (" dirty" if dirty else "")


#: DATA_DIR/procs/<token>.lock: each process that opens the store holds an exclusive flock on
#: a file of its own for as long as it lives. The kernel drops a flock when its process ends,
#: however it ends (SIGKILL too; a power cut ends them all), and a lock belongs to no pid, so a
#: reused pid, another pid namespace (a container on the same volume) or a host name change
#: cannot make a gone process look alive or a live one gone.
PROCS_DIR = "procs"
_TOKEN = re.compile(r"^[0-9a-f]{32}$")
_presence_lock = threading.Lock()
_token = uuid.uuid4().hex
_held: dict[Path, int] = {}  # data dir -> descriptor of this process's locked file there


def process_token() -> str:
    """This process, as the runs it computes and its temporary files record it: a random
    token (32 hex digits), drawn once per process."""
    return _token


def _forget_after_fork() -> None:
    """A forked child is another process: its own token; the parent's locks are not its."""
    global _token, _presence_lock
    _presence_lock = threading.Lock()
    _token = uuid.uuid4().hex
    for fd in _held.values():
        os.close(fd)  # the parent's descriptor stays open: its lock stays held
    _held.clear()


os.register_at_fork(after_in_child=_forget_after_fork)


def hold_presence(data_dir: Path) -> str:
    """Lock DATA_DIR/procs/<this process's token>.lock for the rest of this process (once per
    data directory); the token. The file is locked under another name and then renamed, so
    no other process ever sees it unlocked while this one lives."""
    data_dir = Path(data_dir).resolve()
    with _presence_lock:
        if data_dir not in _held:
            folder = data_dir / PROCS_DIR
            folder.mkdir(parents=True, exist_ok=True)
            fresh = folder / f".{_token}.new"
            fd = os.open(fresh, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a new file: nobody holds it
                os.replace(fresh, folder / f"{_token}.lock")
            except BaseException:
                os.close(fd)
                fresh.unlink(missing_ok=True)
                raise
            _held[data_dir] = fd
        return _token


def process_alive(data_dir: Path, token: str) -> bool:
    """Does the process of `token` still hold its lock in data_dir (hold_presence)? An empty
    token (a row of an older ForceLab) or one without a lock file is a process that is gone."""
    if not _TOKEN.match(token):
        return False
    try:
        fd = os.open(Path(data_dir) / PROCS_DIR / f"{token}.lock", os.O_RDONLY)
    except FileNotFoundError:
        return False
    except OSError:
        return True  # (not readable by this user) cannot tell: not taken as gone
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # held (by this process too): refused
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # and with it the lock, if this call took it
    return False


def forget_gone_processes(data_dir: Path) -> int:
    """Remove the lock files of the processes that ended (their runs are marked already); the
    number removed. A token is never drawn again, so a removed file is never wanted back."""
    removed = 0
    for path in (Path(data_dir) / PROCS_DIR).glob("*.lock"):
        if not process_alive(data_dir, path.stem):
            path.unlink(missing_ok=True)
            removed += 1
    return removed


@dataclass(frozen=True)
class RunRecord:
    """One row of the runs table, decoded."""

    id: str
    source: str
    preset: str
    controller: str
    settings: dict[str, Any]
    status: RunStatus
    progress: float
    created: float
    started: float | None
    finished: float | None
    metrics: dict[str, float] | None
    events: list[dict[str, Any]] | None
    error: str | None
    name: str = ""
    seed: int | None = None
    code_version: str | None = None
    #: The identity (app.web.guard) of the client that made it; '' for nobody (older rows,
    #: the lecture's shared loop). Not part of a bundle: an identity is this server's.
    owner: str = ""
    #: Why the stored row could not be read ('' for a sound one): such a record is listed as
    #: failed, its files are never served.
    damaged: str = ""
    #: None: the trace holds every sample of the run. A run imported from a bundle whose trace
    #: was decimated to fit (app.runs.bundle) holds only some: {"every": k, "samples": N,
    #: "kept": n, "T": T} (decimation_text says it for a person).
    decimation: dict[str, Any] | None = None

    def timeline(self) -> Timeline:
        """The run as sim.spec models it: its settings at t = 0 and the changes in time.

        Rows written since the run model hold it (settings["timeline"]); older rows are read
        as far as they say: an API run is its preset with its flat settings, an older live run
        its preset on the surface it ended on (its mid-run changes stay in its events).
        PresetError if the record names no known preset.
        """
        doc = self.settings.get("timeline") if isinstance(self.settings, dict) else None
        if doc is not None:
            return Timeline.from_json(doc)
        base = PRESETS.get(self.preset)
        if base is None:
            raise PresetError(f"run {self.id}: unknown preset {self.preset!r}")
        base = replace(base, controller=self.controller)
        # an older live row's surface and friction are what it ended on, not flat settings
        skip = ("live", "surface", "friction", "played") if self.source == "live" else ()
        flat = {k: v for k, v in self.settings.items() if k not in skip}
        try:
            initial = with_overrides(base, {"controller": self.controller, **flat})
        except (PresetError, ValueError, TypeError):
            initial = base
        choice = self.settings.get("surface")
        if self.source == "live" and isinstance(choice, str):
            try:
                surface = make_surface(choice)
                initial = replace(initial, surface=surface, surface_model=surface)
            except (PresetError, ValueError):
                pass
        return Timeline(initial)

    @property
    def initial(self) -> RunSettings:
        """The settings at t = 0 (sim.spec.RunSettings)."""
        return self.timeline().initial

    def to_json(self) -> dict[str, Any]:
        """Every field, as run.json of a bundle holds it."""
        return {
            "id": self.id,
            "source": self.source,
            "preset": self.preset,
            "controller": self.controller,
            "settings": self.settings,
            "status": self.status,
            "progress": self.progress,
            "created": self.created,
            "started": self.started,
            "finished": self.finished,
            "metrics": self.metrics,
            "events": self.events,
            "error": self.error,
            "name": self.name,
            "seed": self.seed,
            "code_version": self.code_version,
            "decimation": self.decimation,
        }


#: What a person calls the two gain sets (sim.spec.GAIN_SETS).
GAIN_SET_TEXT = {"paper": "printed gains", "lab": "lab gains"}
#: The contact friction's parameters: named with the model when the model changes.
_CONTACT_PARAMS = frozenset({"mu", "mu_s", "b", "cb", "v_smooth", "sigma0", "sigma1", "v_s"})
MAX_SUMMARY = 120


def _number(value: float) -> str:
    return f"{value:.3g}"


def changed_text(changed: dict[str, tuple[Any, Any]]) -> str:
    """A change as a short phrase in the paper's notation: 'coulomb μ 0.2', 'K_β 0.02, T 1 ms'.

    `changed` is sim.spec.diff's {flat name: (old, new)}; values that do not apply (None) and
    the whole-object fields and what follows from another change are left out."""
    parts: list[str] = []
    if "friction" in changed:
        model = str(changed["friction"][1])
        mu = changed.get("mu", (None, None))[1]
        if model == "none":
            parts.append("no friction")
        else:
            parts.append(f"{model} μ {_number(mu)}" if isinstance(mu, float) else model)
    for name, (old, new) in changed.items():
        setting = SETTINGS.get(name)
        if setting is None or name in ("friction", "gains", "controller") or old is None:
            continue  # (None: a setting that did not apply before, e.g. the sag of a plate)
        if "friction" in changed and name in _CONTACT_PARAMS:
            continue
        if "surface" in changed and name == "duration":
            continue  # the surface's path sets it
        if isinstance(new, tuple) and new and all(v == new[0] for v in new):
            new = new[0]  # a gain that is the same on every axis: one number
        if isinstance(new, bool) or new is None or isinstance(new, tuple):
            continue
        if isinstance(new, int | float):
            unit = f" {setting.unit}" if setting.unit and setting.group != "gains" else ""
            parts.append(f"{setting.symbol} {_number(float(new))}{unit}")
        elif isinstance(new, str):
            parts.append(f"{setting.symbol} {new}")
    return ", ".join(parts)


#: run_summary of done runs by (id, created, finished): a done run's timeline never changes (a
#: rename changes its name, which run_label puts first), and decoding it is what a run list
#: spends its time on (50 timelines a refresh, one refresh each time a session's run is saved:
#: 6 % of a classroom's lab process, py-spy). Bounded, oldest dropped first.
_SUMMARIES: dict[tuple[str, float, float | None], str] = {}
_SUMMARIES_MAX = 4096
_summaries_lock = threading.Lock()


def run_summary(rec: RunRecord) -> str:
    """A run's default name, from what defines it (its timeline): the preset, the gain set, the
    controller if not the paper's, what differs at t = 0 from the preset, and each change at its
    time: 'exp1 · printed gains · coulomb μ 0.2 at 2.9 s'."""
    if rec.status != "done":
        return _summary(rec)
    key = (rec.id, rec.created, rec.finished)
    with _summaries_lock:
        known = _SUMMARIES.get(key)
    if known is not None:
        return known
    text = _summary(rec)
    with _summaries_lock:
        _SUMMARIES[key] = text
        while len(_SUMMARIES) > _SUMMARIES_MAX:
            del _SUMMARIES[next(iter(_SUMMARIES))]
    return text


def _summary(rec: RunRecord) -> str:
    try:
        timeline = rec.timeline()
    except (PresetError, ValueError, TypeError, KeyError):
        return f"{rec.preset} · {rec.controller}"
    s0 = timeline.initial
    parts = [s0.name, GAIN_SET_TEXT.get(s0.gain_set, f"{s0.gain_set} gains")]
    if s0.controller != "paper":
        parts.append(s0.controller)
    ref = PRESETS.get(s0.name)
    if ref is not None:
        if ref.gain_set != s0.gain_set:
            ref = with_overrides(ref, {"gains": s0.gain_set})
        if ref.controller != s0.controller:
            ref = replace(ref, controller=s0.controller)
        first = changed_text(diff(ref, s0))
        if first:
            parts.append(first)
    for t, changed in timeline.shown():
        text = changed_text(changed)
        if text:
            parts.append(f"{text} at {t:.3g} s")
    text = " · ".join(parts)
    return text if len(text) <= MAX_SUMMARY else text[: MAX_SUMMARY - 1] + "…"


def run_label(rec: RunRecord) -> str:
    """How comparisons, legends and figures name a run: its name, else its summary."""
    return rec.name or run_summary(rec)


def ordinal(k: int) -> str:
    """1st, 2nd, 3rd, 4th, 11th, 12th, 21st, ..."""
    if 10 <= k % 100 <= 20:
        return f"{k}th"
    return f"{k}{ {1: 'st', 2: 'nd', 3: 'rd'}.get(k % 10, 'th') }"


def decimation_text(decimation: dict[str, Any] | None) -> str:
    """A decimated trace as a person reads it: 'every 5th sample of 80 000 (T = 0.1 ms)';
    '' for a trace of every sample."""
    if not decimation:
        return ""
    every, samples = int(decimation["every"]), int(decimation["samples"])
    T = float(decimation["T"])
    return f"every {ordinal(every)} sample of {count(samples)} (T = {T * 1e3:g} ms)"


def count(n: int) -> str:
    """A count as the lab writes it: 80 000."""
    return f"{int(n):,}".replace(",", " ")


def figure_title(rec: RunRecord) -> str:
    """The title over a run's figures: preset, controller, changed settings (not the name: a
    figure is cached once per run, and a rename must not make it stale)."""
    title = f"{rec.preset}, {rec.controller}"
    if rec.settings and rec.source != "live":
        shown = {k: v for k, v in rec.settings.items() if k != "timeline"}
        if shown:
            title += ", " + ", ".join(f"{k}={v}" for k, v in shown.items())
    return title


def json_safe(value: Any) -> Any:
    """Numbers as JSON can hold them (NaN and infinities become None)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    return str(value)


#: write_atomic's temporary files: .<name>.<process token>.<random>.tmp
_TMP_TAG = re.compile(r"\.([0-9a-f]{32})\.[^.]+\.tmp$")


def _written_by_live_process(data_dir: Path, tmp: Path) -> bool:
    match = _TMP_TAG.search(tmp.name)
    # a name without a token (an older ForceLab's): a crash's
    return match is not None and process_alive(data_dir, match.group(1))


def clean_leftovers(data_dir: Path) -> int:
    """Remove the temporary files of write_atomic a crash left (.<name>.<process>.<random>.tmp)
    under data_dir/runs; the number of bytes freed. Called when the store opens, before any
    write. A file whose process still runs (another process on the same store) is kept."""
    freed = 0
    runs = data_dir / "runs"
    if not runs.is_dir():
        return 0
    for tmp in runs.glob("**/.*.tmp"):
        try:
            if tmp.is_file() and not _written_by_live_process(data_dir, tmp):
                freed += tmp.stat().st_size
                tmp.unlink()
        except OSError:
            log.warning("could not remove the leftover %s", tmp)
    if freed:
        log.warning("removed %d bytes of files a crash left under %s", freed, runs)
    return freed


#: zlib level of trace.npz: float64 samples deflate to the same size at 1 as at 6 (sec5: 51 MB
#: to 39.6 MB both), in half the time (1.4 s).
NPZ_LEVEL = 1


def write_npz(fh: IO[bytes], arrays: dict[str, Any], level: int = NPZ_LEVEL) -> None:
    """The arrays as a compressed .npz (what np.savez_compressed writes, at zlib `level`; no
    pickles): the form a run's trace is kept in, and bundled as it is."""
    with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for key, value in arrays.items():
            with zf.open(f"{key}.npy", "w", force_zip64=True) as out:
                np.lib.format.write_array(out, np.asanyarray(value), allow_pickle=False)


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Call write(tmp) on a temporary file beside `path`, then rename it onto `path`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.name}.{process_token()}.", suffix=".tmp"
    )
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


class RunStore:
    """Runs and their files under one data directory."""

    def __init__(self, data_dir: Path | str = DEFAULT_DATA_DIR) -> None:
        self.data_dir = Path(data_dir).resolve()
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.db_path = self.data_dir / DB_NAME
        hold_presence(self.data_dir)  # before any row or file of this process: its runs live
        self._cache_lock = threading.Lock()
        self._making: dict[Path, threading.Lock] = {}  # one maker per cached file at a time
        with self._connect() as db:
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(_SCHEMA)
            have = {row["name"] for row in db.execute("PRAGMA table_info(runs)")}
            for column, decl in _ADDED_COLUMNS:  # a database of an older ForceLab
                if column not in have:
                    db.execute(f"ALTER TABLE runs ADD COLUMN {column} {decl}")
            # the class view's owners_since (runs created since midnight) and newest_of (each
            # owner's newest run) ask on every poll of its page
            db.execute("CREATE INDEX IF NOT EXISTS runs_created ON runs (created, owner)")
            db.execute("CREATE INDEX IF NOT EXISTS runs_owner_created ON runs (owner, created)")
            # Runs whose process ended will never finish. Another process sharing this store
            # (several `forcelab serve` on one data dir: docs/deployment.md) computes its own.
            going = db.execute(
                "SELECT id, process FROM runs WHERE status IN ('queued', 'running')"
            ).fetchall()
            lost = [r["id"] for r in going if not process_alive(self.data_dir, r["process"])]
            db.executemany(
                "UPDATE runs SET status = 'interrupted', error = 'the server stopped' "
                "WHERE id = ? AND status IN ('queued', 'running')",
                [(run_id,) for run_id in lost],
            )
            known = {row["id"] for row in db.execute("SELECT id FROM runs")}
        runs = self.data_dir / "runs"
        if runs.is_dir():  # directories a crash left between deleting a row and its files
            quiet_since = time.time() - ORPHAN_GRACE_S
            for entry in runs.iterdir():
                if entry.is_dir() and _ID.match(entry.name) and entry.name not in known:
                    try:
                        if entry.stat().st_mtime > quiet_since:
                            continue  # being written now (an import of another process)
                    except OSError:
                        continue
                    shutil.rmtree(entry, ignore_errors=True)
        forget_gone_processes(self.data_dir)
        self.cleaned = clean_leftovers(self.data_dir)

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        db = sqlite3.connect(self.db_path, timeout=10.0)
        db.row_factory = sqlite3.Row
        try:
            with db:  # commit or roll back
                yield db
        finally:
            db.close()

    # --- rows ---------------------------------------------------------------------------------
    @staticmethod
    def new_id() -> str:
        return uuid.uuid4().hex[:12]

    def create(
        self,
        preset: str,
        controller: str,
        settings: dict[str, Any],
        source: str = "api",
        run_id: str | None = None,
        name: str = "",
        seed: int = RUN_SEED,
        owner: str = "",
    ) -> str:
        run_id = check_id(run_id) if run_id else self.new_id()
        with self._connect() as db:
            db.execute(
                "INSERT INTO runs (id, source, preset, controller, settings, status, created, "
                "name, seed, code_version, owner, process) "
                "VALUES (?, ?, ?, ?, ?, 'queued', ?, ?, ?, ?, ?, ?)",
                (
                    run_id,
                    source,
                    preset,
                    controller,
                    json.dumps(json_safe(settings)),
                    time.time(),
                    check_name(name) if name else "",
                    seed,
                    code_version(),
                    owner,
                    hold_presence(self.data_dir),  # (a forked child: its own lock)
                ),
            )
        return run_id

    def rename(self, run_id: str, name: str) -> RunRecord:
        """Give the run a name (check_name's rules); the record, or KeyError for no such run."""
        text = check_name(name)
        with self._connect() as db:
            changed = db.execute(
                "UPDATE runs SET name = ? WHERE id = ?", (text, check_id(run_id))
            ).rowcount
        rec = self.get(run_id)
        if not changed or rec is None:
            raise KeyError(run_id)
        return rec

    def delete(self, run_id: str) -> None:
        """Remove the run's row, then its directory; KeyError for no such run, RunBusy while
        it is being computed or written (its thread would write the files again)."""
        check_id(run_id)
        with self._connect() as db:
            row = db.execute("SELECT status FROM runs WHERE id = ?", (run_id,)).fetchone()
            if row is None:
                raise KeyError(run_id)
            if row["status"] in ("queued", "running"):
                raise RunBusy(f"run {run_id} is {row['status']}; delete it once it has ended")
            db.execute("DELETE FROM runs WHERE id = ?", (run_id,))
        shutil.rmtree(self.run_dir(run_id), ignore_errors=True)

    def insert_done(self, rec: RunRecord) -> None:
        """The row of a run whose files are in place already (an import), as done, in one
        transaction: readers see the whole run or none of it."""
        check_id(rec.id)
        with self._connect() as db:
            db.execute(
                "INSERT INTO runs (id, source, preset, controller, settings, status, progress, "
                "created, started, finished, metrics, events, error, name, seed, code_version, "
                "owner, decimation) "
                "VALUES (?, ?, ?, ?, ?, 'done', 1.0, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    rec.id,
                    rec.source,
                    rec.preset,
                    rec.controller,
                    json.dumps(json_safe(rec.settings)),
                    rec.created,
                    rec.started,
                    rec.finished,
                    json.dumps(json_safe(rec.metrics)) if rec.metrics is not None else None,
                    json.dumps(json_safe(rec.events)) if rec.events is not None else None,
                    rec.error,
                    check_name(rec.name) if rec.name else "",
                    rec.seed,
                    rec.code_version,
                    rec.owner,
                    json.dumps(json_safe(rec.decimation)) if rec.decimation else None,
                ),
            )

    def update(self, run_id: str, **fields: Any) -> None:
        allowed = {"status", "progress", "started", "finished", "metrics", "events", "error"}
        unknown = set(fields) - allowed
        if unknown:
            raise ValueError(f"not a column of runs: {', '.join(sorted(unknown))}")
        values = [
            json.dumps(json_safe(v)) if k in ("metrics", "events") and v is not None else v
            for k, v in fields.items()
        ]
        columns = ", ".join(f"{k} = ?" for k in fields)
        with self._connect() as db:
            db.execute(f"UPDATE runs SET {columns} WHERE id = ?", (*values, run_id))

    def get(self, run_id: str) -> RunRecord | None:
        with self._connect() as db:
            row = db.execute("SELECT * FROM runs WHERE id = ?", (run_id,)).fetchone()
        return None if row is None else self._decode(row)

    def newest_of(self, owners: Iterable[str]) -> dict[str, RunRecord]:
        """The newest run of each of these owners (identities) that has one (at most 500
        owners asked at once: the class view's, app.web.classview)."""
        wanted = sorted({o for o in owners if o})[:500]
        if not wanted:
            return {}
        marks = ", ".join("?" * len(wanted))
        with self._connect() as db:
            rows = db.execute(
                f"SELECT * FROM runs WHERE owner IN ({marks}) AND created = "
                "(SELECT MAX(created) FROM runs AS r WHERE r.owner = runs.owner)",
                wanted,
            ).fetchall()
        return {rec.owner: rec for rec in map(self._decode, rows)}

    def owners_since(self, since: float, limit: int) -> dict[str, float]:
        """The owners (identities) with a run created at or after `since` (a time.time()), with
        the time of their newest run, newest first, at most `limit` (the class view's students
        of today, app.web.classview)."""
        with self._connect() as db:
            rows = db.execute(
                # `+owner`: the rows of today by the index on created, not every run's owner
                # by the owner's index (what the planner picks for a plain GROUP BY owner)
                OWNERS_SINCE,
                (since, max(0, int(limit))),
            ).fetchall()
        return {str(owner): float(created) for owner, created in rows}

    def list(self, limit: int = 50, name: str | None = None) -> list[RunRecord]:
        """The latest runs, newest first; with `name`, those whose name holds it (any case)."""
        with self._connect() as db:
            if name:
                pattern = (
                    "%" + name.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
                )
                rows = db.execute(
                    "SELECT * FROM runs WHERE name LIKE ? ESCAPE '\\' "
                    "ORDER BY created DESC LIMIT ?",
                    (pattern, limit),
                ).fetchall()
            else:
                rows = db.execute(
                    "SELECT * FROM runs ORDER BY created DESC LIMIT ?", (limit,)
                ).fetchall()
        return [self._decode(r) for r in rows]

    @staticmethod
    def _decode(row: sqlite3.Row) -> RunRecord:
        """The record of a row; a row that cannot be read (a hand-edited or damaged database,
        an import of an older ForceLab) is logged and given as a failed, damaged record: it
        never breaks the run list, a page or a lab session."""
        try:
            return _decode_row(row)
        except Exception as exc:  # any damage at all: the row must not take the list down
            log.warning("run %r: a damaged row: %s", row["id"], exc)
            return RunRecord(
                id=str(row["id"]) if _ID.match(str(row["id"])) else "0",
                source=_text(row["source"], "?"),
                preset=_text(row["preset"], "?"),
                controller=_text(row["controller"], "?"),
                settings={},
                status="failed",
                progress=0.0,
                created=0.0,
                started=None,
                finished=None,
                metrics=None,
                events=None,
                error=f"this stored run is damaged and cannot be shown ({_text(str(exc), '')})",
                name="",
                damaged=_text(str(exc), "damaged"),
                owner=_text(row["owner"], "") if "owner" in row.keys() else "",
            )

    # --- files --------------------------------------------------------------------------------
    def run_dir(self, run_id: str) -> Path:
        return self.data_dir / "runs" / check_id(run_id)

    def trace_csv(self, run_id: str) -> Path:
        return self.run_dir(run_id) / "trace.csv"

    def trace_npz(self, run_id: str) -> Path:
        return self.run_dir(run_id) / "trace.npz"

    def figure_path(self, run_id: str, name: str, fmt: str = "png") -> Path:
        """The cached figure; `name` must be a key of app.runs.figures.FIGURES (the caller
        checks)."""
        if fmt not in ("png", "svg"):
            raise StoreError(f"figures are png or svg, not {fmt!r}")
        return self.run_dir(run_id) / f"{name}.{fmt}"

    def cached(self, run_id: str, key: str, filename: str, write: Callable[[Path], None]) -> Path:
        """A derived file (bundle.zip, replay.html) made once per `key` (a hash of what it
        shows): cache/<key>-<filename>, written atomically by write(tmp); older keys of it are
        removed."""
        if not re.fullmatch(r"[0-9a-f]{8,64}", key) or filename not in CACHED_FILES:
            raise StoreError(f"no cached file {filename!r} with key {key!r}")
        folder = self.run_dir(run_id) / "cache"
        path = folder / f"{key}-{filename}"
        with self._cache_lock:
            making = self._making.setdefault(path, threading.Lock())
        with making:  # a second request for the same file waits for the first (sec5: 40 s)
            if not path.exists():
                write_atomic(path, write)
            for old in folder.glob(f"*-{filename}"):
                if old != path:
                    old.unlink(missing_ok=True)
        return path

    def save_trace(self, run_id: str, trace: Trace) -> None:
        """trace.npz (compressed), written atomically: the run's one stored trace.

        Not the CSV: in Python it cost 20-40 times the arrays' write (a classroom's lab process
        spent 62 % of its CPU writing the CSVs of runs nobody downloaded, py-spy, 30 clients,
        docs/performance.md), so it is made on its first request (ensure_csv)."""

        def write_arrays(tmp: Path) -> None:
            with open(tmp, "wb") as fh:
                write_npz(fh, {"T": np.array(trace.T), **trace.data})

        write_atomic(self.trace_npz(run_id), write_arrays)

    def ensure_csv(self, run_id: str) -> Path:
        """trace.csv of a stored run, made from trace.npz the first time (atomically; a second
        caller waits for the first). Costly for a long run (sec5: 80 000 rows): the server
        asks under its render gate."""
        path = self.trace_csv(run_id)
        with self._cache_lock:
            making = self._making.setdefault(path, threading.Lock())
        with making:
            if not path.exists():
                arrays = self.load_arrays(run_id)
                T = float(arrays.pop("T"))
                trace = Trace(preset="", controller="", T=T, data=arrays, events=[], settings={})
                write_atomic(path, trace.to_csv)
        return path

    def discard_files(self, run_id: str) -> None:
        """Remove a run's directory (an import that failed half-way; no row points to it)."""
        shutil.rmtree(self.run_dir(run_id), ignore_errors=True)

    def save_arrays(self, run_id: str, arrays: dict[str, np.ndarray]) -> None:
        """trace.npz from arrays (as load_arrays gives them)."""
        data = {k: np.asarray(v) for k, v in arrays.items() if k != "T"}
        trace = Trace(
            preset="", controller="", T=float(arrays["T"]), data=data, events=[], settings={}
        )
        self.save_trace(run_id, trace)

    def load_arrays(self, run_id: str) -> dict[str, np.ndarray]:
        with np.load(self.trace_npz(run_id)) as npz:
            arrays = {k: npz[k] for k in npz.files}
        return complete_columns(arrays)  # a run stored before ADDED_COLUMNS: those NaN


#: Bounds of a stored time [s since 1970]: any that time.localtime can format (an import is held
#: to 2000 .. 2100 by app.runs.import_schema).
_MIN_TIME, _MAX_TIME = 0.0, 4_102_444_800.0
_STATUSES = ("queued", "running", "done", "failed", "interrupted")


def _text(value: Any, default: str, limit: int = 200) -> str:
    if not isinstance(value, str):
        return default
    return value.encode("utf-8", "replace").decode("utf-8")[:limit]


def _time(value: Any, optional: bool) -> float | None:
    if value is None and optional:
        return None
    x = float(value)
    if not (math.isfinite(x) and _MIN_TIME <= x <= _MAX_TIME):
        raise StoreError(f"a time of {x!r} s is outside 1970 .. 2100")
    return x


def _decode_row(row: sqlite3.Row) -> RunRecord:
    status = row["status"]
    if status not in _STATUSES:
        raise StoreError(f"unknown status {str(status)[:40]!r}")
    settings = json.loads(row["settings"])
    metrics = json.loads(row["metrics"]) if row["metrics"] else None
    events = json.loads(row["events"]) if row["events"] else None
    if not isinstance(settings, dict):
        raise StoreError("settings is not an object")
    if metrics is not None and not isinstance(metrics, dict):
        raise StoreError("metrics is not an object")
    if events is not None and not (
        isinstance(events, list)
        and all(isinstance(e, dict) and isinstance(e.get("t"), int | float) for e in events)
    ):
        raise StoreError("events is not a list of {t, kind, detail}")
    for e in events or []:
        e["kind"] = _text(e.get("kind"), "?", 40)
        if not isinstance(e.get("detail"), dict):
            e["detail"] = {}
    seed = row["seed"]
    if seed is not None and not isinstance(seed, int):
        raise StoreError("seed is not an integer")
    name = row["name"] or ""
    decimation = json.loads(row["decimation"]) if row["decimation"] else None
    if decimation is not None and not (
        isinstance(decimation, dict)
        and all(isinstance(decimation.get(k), int | float) for k in DECIMATION_KEYS)
    ):
        raise StoreError("decimation is not an object {every, samples, kept, T}")
    return RunRecord(
        id=check_id(row["id"]),
        source=_text(row["source"], "?", 16),
        preset=_text(row["preset"], "?", 40),
        controller=_text(row["controller"], "?", 40),
        settings=settings,
        status=status,
        progress=float(row["progress"]),
        created=_time(row["created"], optional=False) or 0.0,
        started=_time(row["started"], optional=True),
        finished=_time(row["finished"], optional=True),
        metrics=metrics,
        events=events,
        error=_text(row["error"], "", 2_000) if row["error"] is not None else None,
        name=_text(name, "", MAX_NAME),
        seed=seed,
        code_version=_text(row["code_version"], "", 200) if row["code_version"] else None,
        owner=_text(row["owner"], "", 64) if "owner" in row.keys() else "",
        decimation=decimation,
    )


def events_json(trace: Trace) -> list[dict[str, Any]]:
    return [{"t": e.t, "kind": e.kind, "detail": json_safe(e.detail)} for e in trace.events]
