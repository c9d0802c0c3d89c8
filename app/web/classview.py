"""The class view: one page for the teacher, who is connected, who was here today, and where
each student is.

    GET  /class               the page (HTML; it asks GET /api/class every POLL_MS)
    GET  /api/class           the lab sessions connected now, then the students of today whose
                              tabs have closed (JSON)
    POST /api/class/compare   {"run": id}: the run opens in the teacher's own lab tab, in
                              Replay & compare, with the teacher's newest run overlaid

Only the teacher: the request carries the teacher token (X-Teacher-Token, app.web.guard), or
its identity cookie is that of a lab page open now that has given the token (the teacher opens
the lab, types the token, then opens /class in another tab). Everyone else gets 403.

Each connected row is one lab session (a browser tab): the identity of its cookie and the name
typed in the Lesson folder, the lesson and step it is at, the checkpoints met, the prediction
chosen and the short answer written for the step (app.lessons.progress keeps them with the
step's run), the live run's time and state, and the newest run stored under that identity.

A student whose tab has closed does not vanish: every identity with a lab page opened, lesson
progress saved or a run stored since the server's local midnight (app.lab.presence.Presence.
since, app.lessons.progress.ProgressStore.identities_since, app.runs.store.RunStore.
owners_since) and no page connected now has a row built from that record: the name saved with
it (or typed in its Lesson folder when the page closed), the lesson last saved and its step, the
checkpoints met, the prediction and answer, the newest run, and `left` = when its last tab
closed (the presence table has it, written by every process of the lab, and the lab remembers
it since it started: "left at HH:MM", server time), else when it was last seen or its record
last saved ("last saved HH:MM", after a crash). A student who connected, saved nothing and
closed the tab is listed too, from the presence table alone. An identity connected now appears
once, as connected. Connected rows come first, then those who left, newest first.

The page builds its rows with textContent only: a name or an answer is shown as text, never as
markup; the JSON carries at most MAX_ROWS rows and each text bounded.
"""

from __future__ import annotations

import html
import logging
import time
from datetime import datetime
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import HTMLResponse
from pydantic import BaseModel, ConfigDict, Field

from app.lab.presence import Presence
from app.lessons.library import default_library
from app.lessons.progress import MAX_ANSWER, MAX_NAME, Progress, ProgressStore
from app.runs.store import RunStore, run_label

log = logging.getLogger(__name__)

#: How often the page asks [ms]: a student's change shows within a second.
POLL_MS = 700
#: Most rows listed, connected first (a lecture has at most
#: app.lab.viser_lab.MAX_LECTURE_VIEWERS), then the students of today who left.
MAX_ROWS = 200
#: Longest checkpoint label or title sent [characters].
MAX_LABEL = 160

FORBIDDEN = (
    "the class view is the teacher's: open the lab, give the teacher token there, then reload "
    "this page (or send the token as the X-Teacher-Token header)"
)


def _cut(value: object, limit: int) -> str:
    text = "".join(c if c.isprintable() or c == "\n" else " " for c in str(value))
    return text if len(text) <= limit else text[:limit] + "…"


def is_teacher(request: Request, lab: Any) -> bool:
    """The teacher token came with the request, or the caller's identity has a lab page open
    that gave it."""
    state = request.scope.get("state") or {}
    if state.get("teacher"):
        return True
    identity = str(state.get("identity", ""))
    return bool(identity) and lab is not None and identity in lab.teacher_identities()


def _where(
    name: str,
    lesson: Any,
    index: int,
    met: dict[str, list[str]],
    predicted: dict[str, str],
    written: dict[str, str],
    runs: dict[str, str],
    sweeps: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Where a student is in a lesson (app.lessons.lesson.Lesson, or None): the row's lesson,
    step, checkpoints met, predictions and answers, and the table of the sweep the student ran
    for the step (app.lessons.progress.SweepTable), as one line of text."""
    out: dict[str, Any] = {"name": _cut(name, MAX_NAME), "lesson": None, "step": None}
    if lesson is None:
        return out
    index = max(0, min(len(lesson.steps) - 1, index))
    step = lesson.steps[index]
    out["lesson"] = {
        "id": lesson.id,
        "number": lesson.number,
        "title": _cut(lesson.title, MAX_LABEL),
    }
    out["step"] = {
        "index": index,
        "of": len(lesson.steps),
        "id": step.id,
        "title": _cut(step.title, MAX_LABEL),
        "checkpoints": [_cut(cp.label, MAX_LABEL) for cp in step.checkpoints],
        "met": [_cut(label, MAX_LABEL) for label in met.get(step.id, [])],
        "prediction": _cut(predicted.get(step.id, ""), MAX_LABEL),
        "answer": _cut(written.get(step.id, ""), MAX_ANSWER),
        "run": _cut(runs.get(step.id, ""), 64),
        "sweep": _cut(sweep_line(sweeps.get(step.id)) if sweeps else "", MAX_ANSWER),
    }
    out["met_in_lesson"] = sum(
        len(v) for k, v in met.items() if any(s.id == k for s in lesson.steps)
    )
    out["checkpoints_in_lesson"] = sum(len(s.checkpoints) for s in lesson.steps)
    out["answers"] = [
        {
            "step": i + 1,
            "title": _cut(s.title, MAX_LABEL),
            "prediction": _cut(predicted.get(s.id, ""), MAX_LABEL),
            "answer": _cut(written.get(s.id, ""), MAX_ANSWER),
        }
        for i, s in enumerate(lesson.steps)
        if predicted.get(s.id) or written.get(s.id)
    ]
    return out


def sweep_line(table: Any) -> str:
    """A sweep's table as one line: "mu -> diverged: 0.3: 0, 1: 0, 1.1: 1" ("" for None)."""
    if table is None:
        return ""
    cells = ", ".join(f"{v:g}: {x:.3g}" for v, x in table.rows)
    return f"{table.setting} -> {table.metric}: {cells}"


def _saved_row(label: str, saved: Progress | None, lessons: dict[str, Any]) -> dict[str, Any]:
    """Where a student's saved progress (app.lessons.progress) left them, as _where says it; a
    lesson whose file is gone is named by its id, without a step."""
    if saved is None:
        return _where(label, None, 0, {}, {}, {}, {})
    lesson = lessons.get(saved.lesson)
    out = _where(
        label, lesson, saved.step, saved.met, saved.predicted, saved.answers, saved.runs,
        saved.sweeps,
    )  # fmt: skip
    if lesson is None:
        out["lesson"] = {"id": _cut(saved.lesson, 64), "number": None, "title": "(not loaded)"}
    return out


def _run(rec: Any) -> dict[str, Any] | None:
    if rec is None:
        return None
    return {"id": rec.id, "name": _cut(run_label(rec), 80), "preset": rec.preset}


def midnight(now: float | None = None) -> float:
    """The time.time() of the server's local midnight that began the day of `now`."""
    day = datetime.fromtimestamp(time.time() if now is None else now).astimezone()
    return day.replace(hour=0, minute=0, second=0, microsecond=0).timestamp()


def _lessons(lab: Any) -> dict[str, Any]:
    """The lessons the lab shows now (its folder's, else the built-in lessons/)."""
    library = getattr(lab, "lessons", None) or default_library()
    try:
        return dict(library.current().lessons)
    except Exception:  # a folder that cannot be read: the rows say the lesson by its id
        log.exception("class view: the lessons")
        return {}


def class_state(lab: Any, store: RunStore | None) -> dict[str, Any]:
    """The class today (the JSON of GET /api/class): one row per connected lab session, then
    one per identity seen since midnight whose pages have all closed, newest first."""
    sessions = lab.session_summaries()[:MAX_ROWS]  # app.lab.viser_lab.SessionSummary
    connected = {s.identity for s in sessions if s.identity}
    since = midnight()
    room = MAX_ROWS - len(sessions)
    # who was here today: saved lesson progress and runs since midnight, under an identity
    saved: dict[str, tuple[str, Progress | None]] = {}
    owners: dict[str, float] = {}
    if store is not None and room > 0:
        wanted = room + len(connected)  # the connected ones are among them: skipped below
        for identity, label, progress in ProgressStore(store.data_dir).identities_since(
            since, wanted
        ):
            saved[identity] = (label, progress)
        owners = store.owners_since(since, wanted)
        seen = {s.identity: s for s in Presence(store.data_dir).since(since, wanted)}
    else:
        seen = {}
    departed = dict(lab.departures()) if hasattr(lab, "departures") else {}
    last = {i: p.updated for i, (_, p) in saved.items() if p is not None}
    for owner, created in owners.items():
        last[owner] = max(last.get(owner, 0.0), created)
    for identity, s in seen.items():  # a page opened today, saved or not (any process's)
        last[identity] = max(last.get(identity, 0.0), s.last_seen)
        if s.left is not None and identity not in departed:
            departed[identity] = (s.left, s.teacher)
    for identity, (gone, _) in departed.items():  # the lab saw its tab close today
        if identity in last and gone >= since:
            last[identity] = gone
    left = sorted((i for i in last if i not in connected), key=lambda i: -last[i])[: max(0, room)]
    newest = store.newest_of(connected | set(left)) if store else {}
    rows = []
    for s in sessions:
        rows.append(
            {
                "client": s.client,
                "identity": s.identity,
                "teacher": s.teacher,
                "mode": s.mode,
                "left": None,
                **_where(*s.lesson),
                "t": s.t,
                "status": s.status,
                "preset": s.preset,
                "run": _run(newest.get(s.identity)),
            }
        )
    lessons = _lessons(lab) if left else {}
    for identity in left:
        label, record = saved.get(identity, ("", None))
        if not label and identity in seen:  # the name its Lesson folder had when it closed
            label = seen[identity].name
        gone, teacher = departed.get(identity, (0.0, False))
        exact = gone >= since  # the lab saw the tab close (since it started), else: last saved
        at = last[identity]  # that time, or the record's
        rows.append(
            {
                "client": None,
                "identity": _cut(identity, 64),
                "teacher": teacher and exact,
                "mode": "left",
                "left": {
                    "at": round(at, 3),
                    "time": datetime.fromtimestamp(at).astimezone().strftime("%H:%M"),
                    "exact": exact,
                },
                **_saved_row(label, record, lessons),
                "t": None,
                "status": "",
                "preset": "",
                "run": _run(newest.get(identity)),
            }
        )
    return {"lecture": lab.lecture is not None, "sessions": rows, "poll_ms": POLL_MS}


class CompareBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    run: str = Field(min_length=1, max_length=64)


def make_router(lab: Any, store: RunStore) -> APIRouter:
    router = APIRouter()

    def teacher_only(request: Request) -> None:
        if not is_teacher(request, lab):
            raise HTTPException(status_code=403, detail=FORBIDDEN)

    @router.get("/class", response_class=HTMLResponse, include_in_schema=False)
    def class_page(request: Request) -> HTMLResponse:
        if not is_teacher(request, lab):
            return HTMLResponse(
                f"<!doctype html><title>ForceLab · class view</title><p>{html.escape(FORBIDDEN)}"
                '</p><p><a href="/lab/">Open the lab</a></p>',
                status_code=403,
            )
        return HTMLResponse(PAGE.replace("{POLL_MS}", str(POLL_MS)))

    @router.get(
        "/api/class",
        summary="The connected lab sessions, then the students of today who left: identity, "
        "name, lesson, step, checkpoints, prediction and answer, latest run (the teacher only)",
        responses={403: {"description": "not the teacher"}},
    )
    def class_json(request: Request) -> dict[str, Any]:
        teacher_only(request)
        return class_state(lab, store)

    @router.post(
        "/api/class/compare",
        summary="Open a run in the teacher's own lab tab (Replay & compare), the teacher's "
        "newest run overlaid",
        responses={403: {"description": "not the teacher"}, 404: {}, 409: {}},
    )
    def compare(request: Request, body: CompareBody) -> dict[str, Any]:
        teacher_only(request)
        rec = store.get(body.run)
        if rec is None:
            raise HTTPException(status_code=404, detail=f"no run with id {body.run[:64]!r}")
        identity = str((request.scope.get("state") or {}).get("identity", ""))
        if not identity or identity not in lab.teacher_identities():
            raise HTTPException(
                status_code=409,
                detail="no lab page of yours is open as the teacher: open the lab in this "
                "browser and give the teacher token there",
            )
        own = store.newest_of({identity}).get(identity)
        against = own.id if own is not None and own.id != body.run else None
        what = f"Run {rec.id} is in Replay & compare" + (
            f", your run {against} overlaid" if against else ""
        )
        opened = lab.compare_for(identity, body.run, against, what)
        return {"opened": opened, "run": body.run, "against": against}

    return router


#: The page: a table that fills a projector (1366x768) with large type; rows are built with
#: textContent (never innerHTML) from GET /api/class.
PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>ForceLab · class view</title>
<style>
body { font: 17px/1.35 system-ui, sans-serif; margin: 0; color: #1d2430; background: #f6f7f9; }
header { background: #285aa0; color: #fff; padding: 8px 18px; display: flex;
         align-items: baseline; gap: 18px; }
header h1 { font-size: 22px; margin: 0; }
#summary { font-size: 16px; opacity: 0.9; }
#updated { margin-left: auto; font-size: 14px; opacity: 0.8; }
table { border-collapse: collapse; width: 100%; table-layout: fixed; }
th { text-align: left; font-size: 14px; color: #5b6575; padding: 6px 10px;
     border-bottom: 2px solid #cfd5de; background: #fff; position: sticky; top: 0; }
td { padding: 7px 10px; border-bottom: 1px solid #e0e4ea; vertical-align: top;
     overflow-wrap: anywhere; background: #fff; }
tr.teacher td { background: #eef3fb; }
tr.left td { background: #f3f4f6; color: #5b6575; }
.gone { color: #b35c00; font-weight: 600; font-size: 14px; }
.who { font-weight: 600; font-size: 18px; }
.id { font: 12px ui-monospace, monospace; color: #7a8494; }
.step { font-weight: 600; }
.muted { color: #8a93a2; }
.met { color: #2b8a3e; font-weight: 600; }
.cp { font-size: 14px; }
.cp.ok::before { content: "\\2713  "; color: #2b8a3e; font-weight: 700; }
.cp.no::before { content: "\\2022  "; color: #a0a8b5; }
.answer { font-style: italic; white-space: pre-wrap; }
button { font: inherit; font-size: 15px; padding: 4px 10px; border-radius: 6px;
         border: 1px solid #285aa0; background: #fff; color: #285aa0; cursor: pointer; }
button:hover { background: #285aa0; color: #fff; }
#note { padding: 6px 18px; font-size: 15px; min-height: 1.3em; }
col.c1 { width: 17%; } col.c2 { width: 22%; } col.c3 { width: 25%; } col.c4 { width: 22%; }
col.c5 { width: 14%; }
</style></head>
<body>
<header><h1>Class view</h1><span id="summary">connecting …</span>
<span id="updated"></span></header>
<div id="note"></div>
<table><colgroup><col class="c1"><col class="c2"><col class="c3"><col class="c4">
<col class="c5"></colgroup>
<thead><tr><th>Student</th><th>Lesson · step</th><th>Checkpoints of the step</th>
<th>Prediction · answer</th><th>Latest run</th></tr></thead>
<tbody id="rows"></tbody></table>
<script>
"use strict";
const POLL = {POLL_MS};
function el(tag, text, cls) {
  const e = document.createElement(tag);
  if (text !== undefined && text !== null) e.textContent = String(text);
  if (cls) e.className = cls;
  return e;
}
async function compare(run) {
  const note = document.getElementById("note");
  try {
    const r = await fetch("/api/class/compare", {method: "POST",
      headers: {"content-type": "application/json"}, body: JSON.stringify({run: run})});
    const j = await r.json();
    note.textContent = r.ok ? "Run " + run + " opened in your lab (Replay & compare)"
      + (j.against ? ", your run " + j.against + " overlaid" : "") + "."
      : String(j.detail || r.status);
  } catch (e) { note.textContent = "could not reach the server"; }
}
function leftText(s) {
  return s.left.exact ? "left at " + s.left.time : "left · last saved " + s.left.time;
}
function row(s) {
  const tr = el("tr", null, s.left ? "left" : (s.teacher ? "teacher" : ""));
  tr.dataset.identity = s.identity;
  const who = el("td");
  who.append(el("div", s.name || "(no name yet)", s.name ? "who" : "who muted"));
  who.append(el("div", (s.identity || "anonymous") + " · " + (s.left ? "left" : s.mode)
    + (s.teacher ? " · teacher" : ""), "id"));
  if (s.left) who.append(el("div", leftText(s), "gone"));
  tr.append(who);
  const where = el("td");
  if (s.lesson && s.step) {
    where.append(el("div", "Lesson " + s.lesson.number + ": " + s.lesson.title));
    where.append(el("div", "Step " + (s.step.index + 1) + " of " + s.step.of + ": "
      + s.step.title, "step"));
  } else if (s.lesson) where.append(el("div", "Lesson " + s.lesson.id + " " + s.lesson.title));
  else where.append(el("div", "no lesson open", "muted"));
  const live = (s.preset ? s.preset + " · " : "") + (s.status || "") +
    (s.t !== null ? " · t = " + s.t.toFixed(2) + " s" : "");
  if (!s.left) where.append(el("div", live, "muted"));  // a left row says when, under the name
  tr.append(where);
  const cps = el("td");
  if (s.step) {
    const met = new Set(s.step.met);
    cps.append(el("div", met.size + " of " + s.step.checkpoints.length + " met"
      + " (lesson: " + s.met_in_lesson + " of " + s.checkpoints_in_lesson + ")",
      met.size ? "met" : "muted"));
    for (const label of s.step.checkpoints)
      cps.append(el("div", label, "cp " + (met.has(label) ? "ok" : "no")));
  }
  tr.append(cps);
  const ans = el("td");
  if (s.step) {
    ans.append(el("div", s.step.prediction ? "predicted: " + s.step.prediction
      : "no prediction", s.step.prediction ? "" : "muted"));
    if (s.step.answer) ans.append(el("div", s.step.answer, "answer"));
    if (s.step.sweep) ans.append(el("div", "sweep " + s.step.sweep, "muted"));
    const others = (s.answers || []).filter(a => a.step !== s.step.index + 1).length;
    if (others) ans.append(el("div", "+ " + others + " other step(s) answered", "muted"));
  }
  tr.append(ans);
  const run = el("td");
  if (s.run) {
    run.append(el("div", s.run.name, ""));  // its name, else what defines it (run_label)
    run.append(el("div", s.run.id, "muted"));
    const b = el("button", "Compare in my lab");
    b.addEventListener("click", () => compare(s.run.id));
    run.append(b);
  } else run.append(el("div", "no run stored", "muted"));
  tr.append(run);
  return tr;
}
async function poll() {
  try {
    const r = await fetch("/api/class", {cache: "no-store"});
    if (!r.ok) {
      document.getElementById("summary").textContent = "not allowed (" + r.status + ")";
    } else {
      const j = await r.json();
      const connected = j.sessions.filter(s => !s.teacher && !s.left).length;
      const left = j.sessions.filter(s => !s.teacher && s.left).length;
      document.getElementById("summary").textContent = (j.lecture ? "lecture" : "sandbox")
        + " · " + connected + " connected, " + left + " left today";
      const body = document.getElementById("rows");
      body.replaceChildren(...j.sessions.map(row));
      document.getElementById("updated").textContent =
        "updated " + new Date().toLocaleTimeString();
    }
  } catch (e) {
    document.getElementById("summary").textContent = "the server does not answer";
  }
  setTimeout(poll, POLL);
}
poll();
</script></body></html>
"""

__all__ = ["MAX_ROWS", "POLL_MS", "class_state", "make_router"]
