"""Lesson progress per student, in the lab's SQLite file (DATA_DIR/forcelab.sqlite).

Viser 1.1.1 tells the server nothing about a connection, but the relay does: every browser has
an identity in a signed cookie (app.web.guard), handed to its lab session. Progress is kept
under that identity (the key `id:<identity>`), so a reload brings it back without a typed name;
the name a student types is kept with it as a label. On another machine (another cookie) the
same name finds the newest progress saved under that label: a convenience for a classroom, not
an identity (anyone can type any name), and read only: it is saved under the new identity.

One table of its own (the run store's tables are app/runs/store.py's):

    lesson_progress(student, lesson, step, met, updated, label, predicted, answers, runs,
                    sweeps)

`met` is a JSON object {step id: [labels of the checkpoints met]}; `predicted` {step id: the
choice of the step's prediction}, `answers` {step id: the short written answer, at most
MAX_ANSWER characters}, `runs` {step id: the id of the run saved when the step was measured
(app.runs.store)}, `sweeps` {step id: the table of the sweep the student ran (Sweep: the setting,
the metric, (value, metric value) rows)}: what the student predicted and wrote is kept with the
step's run, under the
student's identity, for the teacher's class view (app.web.classview), which lists from it the
students of today whose tab has closed (identities_since). A table of an older
ForceLab gets the missing columns when the store opens it.
"""

from __future__ import annotations

import json
import math
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DB_NAME = "forcelab.sqlite"  # the run store's file (app/runs/store.py)


@contextmanager
def transaction(path: Path) -> Iterator[sqlite3.Connection]:
    """A connection to the store's SQLite file as one transaction (committed at the end,
    rolled back on an error), closed after: the lesson progress's and the presence's."""
    db = sqlite3.connect(path, timeout=10.0)
    try:
        with db:
            yield db
    finally:
        db.close()


MAX_NAME = 40
#: Longest written answer kept [characters] (a short answer, not an essay; bounded storage).
MAX_ANSWER = 500

_SCHEMA = """
CREATE TABLE IF NOT EXISTS lesson_progress (
    student TEXT NOT NULL,
    lesson  TEXT NOT NULL,
    step    INTEGER NOT NULL,
    met     TEXT NOT NULL,
    updated REAL NOT NULL,
    label   TEXT NOT NULL DEFAULT '',
    predicted TEXT NOT NULL DEFAULT '{}',
    answers TEXT NOT NULL DEFAULT '{}',
    runs    TEXT NOT NULL DEFAULT '{}',
    sweeps  TEXT NOT NULL DEFAULT '{}',
    PRIMARY KEY (student, lesson)
)
"""
#: Columns added since the first table, with their definitions (added to an older table).
_ADDED = (
    ("label", "TEXT NOT NULL DEFAULT ''"),
    ("predicted", "TEXT NOT NULL DEFAULT '{}'"),
    ("answers", "TEXT NOT NULL DEFAULT '{}'"),
    ("runs", "TEXT NOT NULL DEFAULT '{}'"),
    ("sweeps", "TEXT NOT NULL DEFAULT '{}'"),
)
_COLUMNS = "step, met, updated, predicted, answers, runs, sweeps"
#: A sweep table kept, at most this many rows (the lessons' bound: app.runs.jobs.MAX_SWEEP_RUNS).
MAX_SWEEP_ROWS = 12
#: The class view's identities of today (identities_since), by the index on `updated`.
IDENTITIES_SINCE = (
    f"SELECT student, label, lesson, {_COLUMNS} FROM lesson_progress AS p "
    "WHERE updated >= ? AND substr(student, 1, 3) = 'id:' AND updated = "
    "(SELECT MAX(updated) FROM lesson_progress AS q WHERE q.student = p.student) "
    "ORDER BY updated DESC LIMIT ?"
)


def clean_name(name: str) -> str:
    """A student's name as the key: trimmed, inner spaces collapsed, case kept, at most 40."""
    return " ".join(name.split())[:MAX_NAME]


def clean_answer(text: str) -> str:
    """A written answer as kept: printable characters and line breaks, trimmed, at most
    MAX_ANSWER characters (it is escaped again wherever it is shown: app.ui.text)."""
    kept = "".join(c if c.isprintable() or c == "\n" else " " for c in str(text))
    return kept.strip()[:MAX_ANSWER]


def _object(raw: object) -> dict[str, object]:
    """A JSON object of a column ({} for anything else: a damaged or hand-edited row)."""
    try:
        value = json.loads(raw) if isinstance(raw, str) else {}
    except ValueError:
        return {}
    return value if isinstance(value, dict) else {}


def _strings(raw: object) -> dict[str, str]:
    return {str(k): str(v) for k, v in _object(raw).items()}


@dataclass(frozen=True)
class SweepTable:
    """The table of a sweep a student ran: the setting swept, the metric, and per value the
    metric's value (NaN kept as None in the JSON)."""

    setting: str
    metric: str
    rows: tuple[tuple[float, float], ...]

    def to_json(self) -> dict[str, Any]:
        rows = [[v, x if math.isfinite(x) else None] for v, x in self.rows[:MAX_SWEEP_ROWS]]
        return {"setting": self.setting, "metric": self.metric, "rows": rows}

    @classmethod
    def from_json(cls, raw: object) -> SweepTable | None:
        """A table of the column (None for a damaged or hand-edited entry)."""
        if not isinstance(raw, dict) or not isinstance(raw.get("rows"), list):
            return None
        try:
            rows = tuple(
                (float(v), math.nan if x is None else float(x))
                for v, x in raw["rows"][:MAX_SWEEP_ROWS]
            )
        except (TypeError, ValueError):
            return None
        return cls(str(raw.get("setting", ""))[:40], str(raw.get("metric", ""))[:40], rows)


def _sweeps(raw: object) -> dict[str, SweepTable]:
    out = {}
    for k, v in _object(raw).items():
        table = SweepTable.from_json(v)
        if table is not None:
            out[str(k)] = table
    return out


@dataclass
class Progress:
    lesson: str
    step: int = 0  # index of the current step
    met: dict[str, list[str]] = field(default_factory=dict)  # step id -> checkpoint labels met
    updated: float = 0.0
    predicted: dict[str, str] = field(default_factory=dict)  # step id -> the choice predicted
    answers: dict[str, str] = field(default_factory=dict)  # step id -> the written answer
    runs: dict[str, str] = field(default_factory=dict)  # step id -> the step's saved run
    sweeps: dict[str, SweepTable] = field(default_factory=dict)  # step id -> its sweep's table


def _progress(lesson: str, row: Any) -> Progress:
    """A Progress of a row of _COLUMNS (a fresh one for None)."""
    if row is None:
        return Progress(lesson)
    step, met, updated, predicted, answers, runs, sweeps = row
    return Progress(
        lesson, int(step), json.loads(str(met)), float(updated),
        _strings(predicted), _strings(answers), _strings(runs), _sweeps(sweeps),
    )  # fmt: skip


class ProgressStore:
    """Read and write lesson progress; safe to share between sessions (one lock, short writes)."""

    def __init__(self, data_dir: Path | str) -> None:
        self.path = Path(data_dir) / DB_NAME
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        with transaction(self.path) as db:
            db.execute(_SCHEMA)
            have = {row[1] for row in db.execute("PRAGMA table_info(lesson_progress)")}
            for name, definition in _ADDED:  # a table of an older ForceLab
                if name not in have:
                    db.execute(f"ALTER TABLE lesson_progress ADD COLUMN {name} {definition}")
            # the class view's identities_since asks for the rows saved since midnight
            db.execute(
                "CREATE INDEX IF NOT EXISTS lesson_progress_updated ON lesson_progress (updated)"
            )

    def load(self, student: str, lesson: str) -> Progress:
        """The saved progress (a fresh one if there is none)."""
        with self._lock, transaction(self.path) as db:
            row = db.execute(
                f"SELECT {_COLUMNS} FROM lesson_progress WHERE student = ? AND lesson = ?",
                (clean_name(student), lesson),
            ).fetchone()
        return _progress(lesson, row)

    def save(self, student: str, progress: Progress, label: str = "") -> None:
        """Save under the key `student` (an `id:<identity>` or a name), with the typed name as
        `label` (kept if the new one is empty)."""
        name = clean_name(student)
        if not name:
            raise ValueError("progress needs a student name")
        progress.updated = time.time()
        with self._lock, transaction(self.path) as db:
            db.execute(
                "INSERT INTO lesson_progress (student, lesson, step, met, updated, label, "
                "predicted, answers, runs, sweeps) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) "
                "ON CONFLICT (student, lesson) DO UPDATE SET "
                "step = excluded.step, met = excluded.met, updated = excluded.updated, "
                "label = CASE WHEN excluded.label = '' THEN label ELSE excluded.label END, "
                "predicted = excluded.predicted, answers = excluded.answers, runs = excluded.runs, "
                "sweeps = excluded.sweeps",
                (
                    name,
                    progress.lesson,
                    progress.step,
                    json.dumps(progress.met),
                    progress.updated,
                    clean_name(label),
                    json.dumps(progress.predicted),
                    json.dumps({k: clean_answer(v) for k, v in progress.answers.items()}),
                    json.dumps(progress.runs),
                    json.dumps({k: v.to_json() for k, v in progress.sweeps.items()}),
                ),
            )

    def load_by_label(self, label: str, lesson: str) -> Progress:
        """The newest progress saved with this typed name (a fresh one if there is none)."""
        with self._lock, transaction(self.path) as db:
            row = db.execute(
                f"SELECT {_COLUMNS} FROM lesson_progress WHERE (label = ? OR student = ?) "
                "AND lesson = ? ORDER BY updated DESC LIMIT 1",
                (clean_name(label), clean_name(label), lesson),
            ).fetchone()
        return _progress(lesson, row)

    def identities_since(self, since: float, limit: int) -> list[tuple[str, str, Progress]]:
        """The identities whose progress was saved at or after `since` (a time.time()), newest
        first, at most `limit`: (identity, label, its newest lesson's progress) once each (the
        class view's students of today, app.web.classview; a name-keyed row has no identity)."""
        with self._lock, transaction(self.path) as db:
            rows = db.execute(
                IDENTITIES_SINCE,
                (since, max(0, int(limit))),
            ).fetchall()
        out: dict[str, tuple[str, str, Progress]] = {}
        for student, label, lesson, *row in rows:
            identity = str(student)[3:]
            if identity and identity not in out:
                out[identity] = (identity, str(label), _progress(str(lesson), row))
        return list(out.values())

    def lessons_of(self, student: str) -> dict[str, Progress]:
        with self._lock, transaction(self.path) as db:
            rows = db.execute(
                f"SELECT lesson, {_COLUMNS} FROM lesson_progress WHERE student = ?",
                (clean_name(student),),
            ).fetchall()
        return {r[0]: _progress(r[0], r[1:]) for r in rows}


__all__ = [
    "MAX_ANSWER",
    "Progress",
    "ProgressStore",
    "SweepTable",
    "clean_answer",
    "clean_name",
]
