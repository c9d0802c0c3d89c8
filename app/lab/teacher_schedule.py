"""The teacher's schedule: one file (`forcelab serve --schedule FILE`) of changes at set times
that every run of the lab meets, so that the students' runs can be compared fairly (issue 18
item 4). Read again when the file changes.

The file is the text of `--set schedule=...` with one event a line (examples/schedule.txt):

    # t [s]: name=value, name=value    (sim.spec.SETTINGS' names; `forcelab settings`)
    3: mu=0.5
    6: perturbation_amplitude=2, perturbation_frequency=1.5

`#` starts a comment; blank lines are skipped. Each event is checked by its settings' rules
(sim.spec.parse_schedule) and the whole schedule must apply to at least one preset.

    schedule = TeacherSchedule(Path("schedule.txt"))   # ScheduleFileError: "... line 3: ..."
    schedule.current()     # ScheduleState: the events in force, the file's name, a problem
    schedule.events()      # the events (sim.spec.Scheduled): what every run's start takes

How it reaches a run (app.lab.live.LiveRun): every run the lab starts (a preset loaded, Reset,
Play after the end, a change that restarts) takes the events in force then into its settings at
t = 0, as a `--set schedule` run does: its timeline, its `schedule` events, its bundle and its
replay's marks record them. A run under way keeps the schedule it started with: an edit of the
file acts from each session's next run. A lesson step's "Set up this step" is the step's whole
run: its own [[steps.schedule]], or none if it has none (its checkpoints are written and
checked, `forcelab lesson check`, without the teacher's events); loading a preset afterwards
brings the teacher's back. A student cannot switch it off: the panel has no control for it,
only the lesson step's set-up replaces it.

At run time an edit that does not read (or a file that is gone) keeps the previous events and
says so (`problem`, shown in every panel); at start a broken file is refused with its line.
Nothing watches in a thread: current() stats the file at most once every POLL_S
(app.folder_watch).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from app.folder_watch import FolderWatch, Stamp, stamp_of
from sim.experiments import PRESETS, with_overrides
from sim.spec import SCHEDULE_MAX, PresetError, Scheduled, parse_schedule, schedule_text

log = logging.getLogger(__name__)

POLL_S = 1.0
#: Largest schedule file read [bytes] (SCHEDULE_MAX events of a few settings each).
MAX_BYTES = 64 * 1024
#: Longest message kept of a broken file [characters].
MAX_MESSAGE = 400


class ScheduleFileError(ValueError):
    """A schedule file that cannot be used: the message names the file and the line."""


@dataclass(frozen=True)
class ScheduleState:
    """What the lab applies now: the events, the file, and why the last edit was not taken."""

    file: str  # the file's name (shown to the students)
    schedule: tuple[Scheduled, ...]
    problem: str = ""  # '' if the file as it is now is the schedule; else why it is not
    stamp: Stamp | None = None
    version: int = 0  # one more each time the events or the problem change

    @property
    def text(self) -> str:
        return schedule_text(self.schedule)


def read_schedule(path: Path) -> tuple[Scheduled, ...]:
    """The events of a schedule file, checked (ScheduleFileError naming the line if not)."""
    name = path.name
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise ScheduleFileError(f"{name}: {size} bytes; at most {MAX_BYTES}")
        raw = path.read_bytes()
    except OSError as exc:
        raise ScheduleFileError(f"{name}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScheduleFileError(f"{name}: not UTF-8 text (byte {exc.start})") from None
    events: list[Scheduled] = []
    for number, line in enumerate(text.splitlines(), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        if ";" in body:
            raise ScheduleFileError(f"{name} line {number}: one event a line (no ';')")
        try:
            events += parse_schedule(body)
        except ValueError as exc:  # PresetError, a gain's GainError
            raise ScheduleFileError(f"{name} line {number}: {exc}") from None
        if len(events) > SCHEDULE_MAX:
            raise ScheduleFileError(f"{name} line {number}: at most {SCHEDULE_MAX} events")
    schedule = parse_schedule(list(events))  # in time order
    if schedule and not presets_taking(schedule):
        try:
            with_overrides(PRESETS["exp1"], {"schedule": schedule})
        except PresetError as exc:
            raise ScheduleFileError(f"{name}: applies to no preset; exp1: {exc}") from None
    return schedule


def presets_taking(schedule: tuple[Scheduled, ...]) -> list[str]:
    """The presets whose runs can take the schedule (sec5's friction has no mu, for one)."""
    out = []
    for name, preset in PRESETS.items():
        try:
            with_overrides(preset, {"schedule": schedule})
        except PresetError:
            continue
        out.append(name)
    return out


class TeacherSchedule:
    """One schedule file, read again when it changes (see the module docstring)."""

    def __init__(
        self, path: Path, poll_s: float = POLL_S, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.path = Path(path).resolve()
        stamp = stamp_of(self._files(self.path.parent), 1)
        # at start a broken file is refused (ScheduleFileError), not kept
        self._good = ScheduleState(self.path.name, read_schedule(self.path), stamp=stamp)
        self._started = False
        self._watch: FolderWatch[ScheduleState] = FolderWatch(
            self.path.parent, self._files, self._load, max_files=1, poll_s=poll_s, clock=clock
        )
        self._started = True

    def _files(self, _directory: Path) -> list[Path]:
        return [self.path] if self.path.is_file() else []

    def _load(self, _directory: Path, stamp: Stamp | None) -> ScheduleState:
        """The watch's look at a changed file: its events, or the previous ones and why."""
        good = self._good
        if not self._started:  # the watch's first look: the file as read at start
            return good
        try:
            if not stamp:
                raise ScheduleFileError(f"{good.file}: the file is gone")
            schedule = read_schedule(self.path)
        except ScheduleFileError as exc:
            problem = str(exc)[:MAX_MESSAGE]
            log.warning("the teacher's schedule is kept as it was: %s", problem)
            version = good.version + (problem != good.problem)
            self._good = ScheduleState(good.file, good.schedule, problem, stamp, version)
            return self._good
        version = good.version + (schedule != good.schedule or bool(good.problem))
        log.warning("the teacher's schedule from %s: %s", good.file, schedule_text(schedule))
        self._good = ScheduleState(good.file, schedule, "", stamp, version)
        return self._good

    def current(self) -> ScheduleState:
        """The events in force; the same object until the file changes."""
        return self._watch.current()

    def events(self) -> tuple[Scheduled, ...]:
        return self.current().schedule


__all__ = [
    "ScheduleFileError",
    "ScheduleState",
    "TeacherSchedule",
    "presets_taking",
    "read_schedule",
]
