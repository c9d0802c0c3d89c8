"""Who opened the lab, and when their last page closed: one table in the lab's SQLite file
(DATA_DIR/forcelab.sqlite), so that the teacher's class view (app.web.classview) lists a student
who connected, saved nothing and closed the tab ("left at HH:MM"), whichever process of the
lab served them (each writes its own connections; SQLite is shared by every process).

    presence(identity, name, first_seen, last_seen, left, teacher)

The lab writes a row when a page connects (Lab._connect: last_seen now, left NULL) and when it
closes (Lab._disconnect: last_seen = left = now, and the name typed in its Lesson folder). Times
are time.time(). Bounded: rows not seen for KEEP_S are removed, and at most MAX_ROWS are kept
(the oldest go first), both when a page connects.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from app.lessons.progress import DB_NAME, clean_name, transaction

#: Most identities remembered (a school's students over a term, many times over).
MAX_ROWS = 10_000
#: [s] A presence not seen for this long is forgotten (the class view lists today's only).
KEEP_S = 30 * 24 * 3600.0
#: Longest identity kept [characters] (app.web.guard's are 16 hex digits).
MAX_IDENTITY = 64

_SCHEMA = (
    """
CREATE TABLE IF NOT EXISTS presence (
    identity   TEXT PRIMARY KEY,
    name       TEXT NOT NULL DEFAULT '',  -- typed in the Lesson folder (last known)
    first_seen REAL NOT NULL,
    last_seen  REAL NOT NULL,
    left       REAL,                      -- when its last page closed; NULL: open (or a crash)
    teacher    INTEGER NOT NULL DEFAULT 0
)
""",
    # the class view asks for the rows seen since midnight, newest first
    "CREATE INDEX IF NOT EXISTS presence_last_seen ON presence (last_seen)",
)

#: The class view's identities seen today (Presence.since), by the index on last_seen.
SINCE = (
    "SELECT identity, name, first_seen, last_seen, left, teacher FROM presence "
    "WHERE last_seen >= ? ORDER BY last_seen DESC LIMIT ?"
)


@dataclass(frozen=True)
class Seen:
    """One identity's presence."""

    identity: str
    name: str
    first_seen: float
    last_seen: float
    left: float | None  # None: a page of it was open when last written
    teacher: bool


class Presence:
    """Read and write the presence table (a connection per call: safe from any thread)."""

    def __init__(self, data_dir: Path | str) -> None:
        self.path = Path(data_dir) / DB_NAME
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with transaction(self.path) as db:
            for statement in _SCHEMA:
                db.execute(statement)

    def connected(self, identity: str, teacher: bool = False, now: float | None = None) -> None:
        """A page of `identity` opened; old rows are pruned here."""
        if not identity:
            return
        now = time.time() if now is None else now
        with transaction(self.path) as db:
            db.execute(
                "INSERT INTO presence (identity, first_seen, last_seen, left, teacher) "
                "VALUES (?, ?, ?, NULL, ?) ON CONFLICT (identity) DO UPDATE SET "
                "last_seen = excluded.last_seen, left = NULL, "
                "teacher = MAX(teacher, excluded.teacher)",
                (identity[:MAX_IDENTITY], now, now, int(teacher)),
            )
            db.execute("DELETE FROM presence WHERE last_seen < ?", (now - KEEP_S,))
            db.execute(
                "DELETE FROM presence WHERE identity IN (SELECT identity FROM presence "
                "ORDER BY last_seen DESC LIMIT -1 OFFSET ?)",
                (MAX_ROWS,),
            )

    def left(
        self, identity: str, name: str = "", teacher: bool = False, now: float | None = None
    ) -> None:
        """A page of `identity` closed (its name as typed; kept if empty)."""
        if not identity:
            return
        now = time.time() if now is None else now
        with transaction(self.path) as db:
            db.execute(
                "INSERT INTO presence (identity, name, first_seen, last_seen, left, teacher) "
                "VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (identity) DO UPDATE SET "
                "last_seen = excluded.last_seen, left = excluded.left, "
                "name = CASE WHEN excluded.name = '' THEN name ELSE excluded.name END, "
                "teacher = MAX(teacher, excluded.teacher)",
                (identity[:MAX_IDENTITY], clean_name(name), now, now, now, int(teacher)),
            )

    def since(self, since: float, limit: int) -> list[Seen]:
        """The identities seen at or after `since`, newest first, at most `limit`."""
        with transaction(self.path) as db:
            rows = db.execute(SINCE, (since, max(0, int(limit)))).fetchall()
        return [
            Seen(str(i), str(n), float(f), float(s), None if g is None else float(g), bool(t))
            for i, n, f, s, g, t in rows
        ]


__all__ = ["KEEP_S", "MAX_ROWS", "Presence", "Seen"]
