"""Where runs live: an embedded SQLite database (stdlib sqlite3) with the trace files beside it.

    DATA_DIR/forcelab.sqlite          one row per run: settings, status, metrics, events
    DATA_DIR/runs/<id>/trace.csv      one row per sample (sim.runner.Trace.to_csv)
    DATA_DIR/runs/<id>/trace.npz      the same arrays, for figures
    DATA_DIR/runs/<id>/<figure>.png   figures, made on first request

Every file is written atomically: to a temporary file in the same directory, then os.replace,
so a reader never sees half a file. Each call opens its own connection (sqlite3 connections are
not shared between threads); WAL mode lets readers go on while a run is being stored.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from sim.runner import Trace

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
    error TEXT
);
"""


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


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Call write(tmp) on a temporary file beside `path`, then rename it onto `path`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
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
        with self._connect() as db:
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(_SCHEMA)
            # Runs that were going when the server stopped will never finish.
            db.execute(
                "UPDATE runs SET status = 'interrupted', error = 'the server stopped' "
                "WHERE status IN ('queued', 'running')"
            )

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
    ) -> str:
        run_id = run_id or self.new_id()
        with self._connect() as db:
            db.execute(
                "INSERT INTO runs (id, source, preset, controller, settings, status, created) "
                "VALUES (?, ?, ?, ?, ?, 'queued', ?)",
                (run_id, source, preset, controller, json.dumps(json_safe(settings)), time.time()),
            )
        return run_id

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

    def list(self, limit: int = 50) -> list[RunRecord]:
        with self._connect() as db:
            rows = db.execute(
                "SELECT * FROM runs ORDER BY created DESC LIMIT ?", (limit,)
            ).fetchall()
        return [self._decode(r) for r in rows]

    @staticmethod
    def _decode(row: sqlite3.Row) -> RunRecord:
        return RunRecord(
            id=row["id"],
            source=row["source"],
            preset=row["preset"],
            controller=row["controller"],
            settings=json.loads(row["settings"]),
            status=row["status"],
            progress=float(row["progress"]),
            created=row["created"],
            started=row["started"],
            finished=row["finished"],
            metrics=json.loads(row["metrics"]) if row["metrics"] else None,
            events=json.loads(row["events"]) if row["events"] else None,
            error=row["error"],
        )

    # --- files --------------------------------------------------------------------------------
    def run_dir(self, run_id: str) -> Path:
        return self.data_dir / "runs" / run_id

    def trace_csv(self, run_id: str) -> Path:
        return self.run_dir(run_id) / "trace.csv"

    def trace_npz(self, run_id: str) -> Path:
        return self.run_dir(run_id) / "trace.npz"

    def figure_path(self, run_id: str, name: str) -> Path:
        return self.run_dir(run_id) / f"{name}.png"

    def save_trace(self, run_id: str, trace: Trace) -> None:
        """trace.csv and trace.npz, each written atomically."""
        write_atomic(self.trace_csv(run_id), trace.to_csv)

        def write_npz(tmp: Path) -> None:
            with open(tmp, "wb") as fh:  # a file object: np.savez would append '.npz' to a name
                arrays: dict[str, Any] = {"T": np.array(trace.T), **trace.data}
                np.savez(fh, **arrays)

        write_atomic(self.trace_npz(run_id), write_npz)

    def load_arrays(self, run_id: str) -> dict[str, np.ndarray]:
        with np.load(self.trace_npz(run_id)) as npz:
            return {k: npz[k] for k in npz.files}


def events_json(trace: Trace) -> list[dict[str, Any]]:
    return [{"t": e.t, "kind": e.kind, "detail": json_safe(e.detail)} for e in trace.events]
