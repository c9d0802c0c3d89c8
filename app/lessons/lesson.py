"""Guided lessons: data files in lessons/, loaded and validated here, and checked headless.

A lesson is one Markdown file with a TOML front-matter between two `+++` lines (see
lessons/README.md and lessons/TEMPLATE.md): id, title, section, figures, objectives and
[[steps]]; the Markdown after the front-matter is the theory recap. No Python in a lesson.

A step may set up the lab (`setup`: a preset and a settings change in the flat vocabulary of
sim.spec.SETTINGS: gain set, controller, T, surface, friction, gains, sensors, ...),
ask a question (`predict`), say how long to run (`run`, seconds of simulated time) and hold
checkpoints: a metric of sim.study.metrics over a time window, below and/or above a threshold, or as
a ratio to the same metric of an earlier step (`relative_to`). A step may also hold a sweep
(`sweep`: one setting at a few values, each run headless as long as the step, by
sim.study.sweep.setting_sweep); its checkpoints with `at` (the metric at one value) or
`first_above` (the first value whose metric is above it) read the sweep's table.

The set-up is expressed as the lab's own messages (app.lab.messages: LoadPreset, then one
ChangeSettings), so the lab and the headless check (`check_lesson`) go through the same Worker
onto the same LiveRun: a lesson that passes the check is a lesson whose checkpoints a student's
run in the lab can meet. Older keys stay readable: `gain_set` is the setting `gains`, a
`[setup.gains]` table names gains, `controller_knows` is `surface_model` ("true" / "flat").
"""

from __future__ import annotations

import math
import time
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.lab import messages as m
from app.lab.live import LiveRun, LoopFailed
from app.lab.snapshot import SnapshotSlot
from app.lab.worker import Worker
from app.runs.jobs import MAX_SWEEP_RUNS, MAX_SWEEP_SECONDS
from sim.control.controller import GainError
from sim.control.user import SampledController, is_user_name
from sim.experiments import GAIN_NAMES, PRESETS, PresetError, get_preset, with_overrides
from sim.spec import SETTINGS, RunSettings, describe, diff, scheduled_timeline
from sim.study.metrics import METRICS, window_metrics
from sim.study.sweep import SweepPoint, setting_sweep

ROOT = Path(__file__).resolve().parents[2]
LESSONS_DIR = ROOT / "lessons"
TEMPLATE = LESSONS_DIR / "TEMPLATE.md"
FENCE = "+++"

LESSON_KEYS = {"id", "number", "title", "section", "figures", "objectives", "steps"}
STEP_KEYS = {
    "id", "title", "text", "setup", "predict", "run", "checkpoints", "negative", "schedule",
    "sweep",
}  # fmt: skip
#: A set-up's keys: the preset, every flat setting (sim.spec.SETTINGS), and the older spellings.
SETUP_KEYS = {"preset", "gain_set", "controller_knows", *SETTINGS}
PREDICT_KEYS = {"question", "choices", "answer", "explain"}
CHECKPOINT_KEYS = {
    "label", "metric", "from", "to", "below", "above", "relative_to", "ref_window", "at",
    "first_above",
}  # fmt: skip
SWEEP_KEYS = {"setting", "values", "metric"}
#: A sweep's bounds (app.runs.jobs enforces the same when the lab runs one): at most this many
#: values, and at most this many seconds of simulated time in all (values x the step's run).
MAX_SWEEP_VALUES = MAX_SWEEP_RUNS
MAX_SWEEP_TIME = MAX_SWEEP_SECONDS


#: A step's `controller = "student"`: the controller the student chose (a controller of one's
#: own, sim.control.user), checked by the same checkpoints as the paper's.
STUDENT = "student"


class LessonError(ValueError):
    """A lesson file that cannot be used; the message names the file, the step and the key."""


# --- the lesson as data ------------------------------------------------------------------------
@dataclass(frozen=True)
class Setup:
    """What "Set up this step" does: load a preset, then change the settings named (one flat
    change of sim.spec.SETTINGS, e.g. {"gains": "lab", "controller": "paper", "T": 0.001})."""

    preset: str
    change: Mapping[str, Any] = field(default_factory=dict)

    @property
    def student(self) -> bool:
        """The step runs the student's own controller (controller = "student")."""
        return self.change.get("controller") == STUDENT

    def _change(self, student: str = "") -> dict[str, Any]:
        change = dict(self.change)
        # a step's run is its own: its [[steps.schedule]], or none (not the teacher's schedule
        # of `serve --schedule`, which its checkpoints were not written for)
        change.setdefault("schedule", ())
        if self.student:  # validated with the paper's controller until the student's is known
            change["controller"] = student or "paper"
        return change

    def settings(self, student: str = "") -> RunSettings:
        """The settings this set-up gives (validates every value: PresetError / GainError);
        student: the run name of the student's controller, for a step that asks for it."""
        return with_overrides(get_preset(self.preset), self._change(student))

    def preset_after(self) -> RunSettings:
        return self.settings()

    def settings_at(self, t: float, student: str = "") -> RunSettings:
        """The settings this set-up has in force at t [s]: its schedule's events up to t."""
        s = self.settings(student)
        return scheduled_timeline(s, PRESETS).settings_at(t) if s.schedule else s

    def differences(self, now: RunSettings, base: str, t: float = 0.0) -> list[str]:
        """What of a run's settings (in force now, at t [s], loaded from preset `base`) is not
        this set-up, one sentence per setting ([] when the run is this step's)."""
        mine_now = now.controller if is_user_name(now.controller) else ""
        want = self.settings_at(t, mine_now)
        out = []
        if self.student and not mine_now:
            out.append(
                f"controller {now.controller} (the step's: your own, chosen in the Controller list)"
            )
        if base != self.preset:
            out.append(f"preset {base} (the step's: {self.preset})")
        for name, (theirs, mine) in diff(want, now).items():
            if name in GAIN_NAMES and now.controller == "model_based":
                continue  # it has no such gains
            if name == "controller" and self.student:
                continue  # said above
            if name in SETTINGS:
                # named as the lab's forms name it too ('initial position error: ...')
                symbol = SETTINGS[name].symbol
                named = f"{symbol}: " if symbol != name else ""
                out.append(f"{named}{describe(name, mine)} (the step's: {describe(name, theirs)})")
            elif name == "task":
                out.append("the path differs from the step's")
        return out

    def messages(self, student: str = "") -> list[m.Event]:
        """The lab's messages for this set-up, in order (student: as in settings)."""
        return [m.LoadPreset(self.preset), m.ChangeSettings(self._change(student))]


@dataclass(frozen=True)
class Predict:
    question: str
    choices: tuple[str, ...]
    answer: int | None = None  # index into choices (0-based); None: an open question
    explain: str = ""


@dataclass(frozen=True)
class Checkpoint:
    label: str
    metric: str
    t_from: float
    t_to: float
    below: float | None = None
    above: float | None = None
    relative_to: str | None = None  # a step id: the value is the ratio to that step's
    ref_from: float | None = None  # the window of that step's metric (default: the same)
    ref_to: float | None = None
    at: float | None = None  # a sweep's value: the metric of that value's run
    first_above: float | None = None  # a sweep: the first value whose metric is above this

    @property
    def on_sweep(self) -> bool:
        """The checkpoint reads the step's sweep table, not the live run."""
        return self.at is not None or self.first_above is not None

    @property
    def window(self) -> tuple[float, float]:
        return (self.t_from, self.t_to)

    @property
    def ref_window(self) -> tuple[float, float]:
        if self.ref_from is None or self.ref_to is None:
            return self.window
        return (self.ref_from, self.ref_to)

    def threshold_text(self) -> str:
        parts = []
        if self.above is not None:
            parts.append(f"> {self.above:g}")
        if self.below is not None:
            parts.append(f"< {self.below:g}")
        if self.first_above is not None:  # a value of the swept setting, not the metric
            return " and ".join(parts)
        unit = "" if self.relative_to else METRICS[self.metric][0]
        what = f" x {self.relative_to}" if self.relative_to else (f" {unit}" if unit else "")
        return " and ".join(parts) + what

    def passes(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.below is not None and not value < self.below:
            return False
        return not (self.above is not None and not value > self.above)


@dataclass(frozen=True)
class Negative:
    """A step's negative control: the same run with the lesson's cause removed (`removed` says
    what, `setup` is the step's set-up with that change). Its checkpoints must fail: a
    checkpoint that also passes without its cause does not test what the step teaches."""

    removed: str
    setup: Setup


@dataclass(frozen=True)
class Sweep:
    """[steps.sweep]: the step's set-up run with `setting` at each of `values` (the step's run
    long each), the table value -> `metric` shown to the student; `negative_values`: the values
    of the negative control's sweep (default: the same)."""

    setting: str
    values: tuple[float, ...]
    metric: str
    negative_values: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Step:
    id: str
    title: str
    text: str
    setup: Setup | None = None
    predict: Predict | None = None
    run: float = 0.0  # [s] of simulated time to run (0: nothing to run)
    checkpoints: tuple[Checkpoint, ...] = ()
    negative: Negative | None = None
    sweep: Sweep | None = None

    @property
    def live_checkpoints(self) -> tuple[Checkpoint, ...]:
        """The checkpoints the live run (the lab's Play) decides."""
        return tuple(c for c in self.checkpoints if not c.on_sweep)

    @property
    def sweep_checkpoints(self) -> tuple[Checkpoint, ...]:
        """The checkpoints the sweep's table decides."""
        return tuple(c for c in self.checkpoints if c.on_sweep)

    def sweep_windows(self) -> tuple[tuple[float, float], ...]:
        """The windows the sweep measures: its checkpoints' and the whole run."""
        return tuple(sorted({(0.0, self.run), *(c.window for c in self.sweep_checkpoints)}))


@dataclass(frozen=True)
class Lesson:
    id: str
    number: int
    title: str
    section: str
    figures: tuple[str, ...]
    objectives: tuple[str, ...]
    steps: tuple[Step, ...]
    body: str  # the theory recap (Markdown)
    path: Path

    def step_index(self, step_id: str) -> int:
        return [s.id for s in self.steps].index(step_id)

    def windows(self) -> tuple[tuple[float, float], ...]:
        """Every time window a checkpoint of this lesson measures."""
        found = {c.window for s in self.steps for c in s.checkpoints}
        found |= {c.ref_window for s in self.steps for c in s.checkpoints}
        return tuple(sorted(found))


# --- loading and validating ------------------------------------------------------------------
class _Where:
    """Builds error messages that name the file, the step and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.step: str | None = None

    def err(self, key: str, what: str) -> LessonError:
        step = f", step {self.step!r}" if self.step is not None else ""
        return LessonError(f"{self.path.name}{step}, key {key!r}: {what}")


def _unknown(where: _Where, table: dict[str, Any], allowed: Iterable[str], prefix: str) -> None:
    extra = sorted(set(table) - set(allowed))
    if extra:
        raise where.err(
            f"{prefix}{extra[0]}",
            f"unknown key; allowed here: {', '.join(sorted(allowed))}",
        )


def _str(where: _Where, table: dict[str, Any], key: str, required: bool = True) -> str:
    if key not in table:
        if required:
            raise where.err(key, "missing")
        return ""
    value = table[key]
    if not isinstance(value, str) or (required and not value.strip()):
        raise where.err(key, f"needs a non-empty string, got {value!r}")
    return value


def _number(where: _Where, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise where.err(key, f"needs a finite number, got {value!r}")
    return float(value)


def _str_list(where: _Where, table: dict[str, Any], key: str) -> tuple[str, ...]:
    value = table.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise where.err(key, f"needs a list of strings, got {value!r}")
    return tuple(value)


def split_front_matter(text: str, where: _Where) -> tuple[dict[str, Any], str]:
    lines = text.splitlines()
    if not lines or lines[0].strip() != FENCE:
        raise where.err(FENCE, "a lesson starts with a TOML front-matter between two +++ lines")
    try:
        end = next(i for i in range(1, len(lines)) if lines[i].strip() == FENCE)
    except StopIteration:
        raise where.err(FENCE, "the front-matter has no closing +++ line") from None
    try:
        data = tomllib.loads("\n".join(lines[1:end]))
    except tomllib.TOMLDecodeError as exc:
        raise where.err(FENCE, f"the front-matter is not valid TOML: {exc}") from None
    return data, "\n".join(lines[end + 1 :]).strip() + "\n"


def _setup(where: _Where, table: Any) -> Setup:
    if not isinstance(table, dict):
        raise where.err("setup", "needs a table")
    _unknown(where, table, SETUP_KEYS, "setup.")
    preset = _str(where, table, "preset")
    if preset not in PRESETS:
        raise where.err("setup.preset", f"unknown preset {preset!r}; presets: {', '.join(PRESETS)}")
    change: dict[str, Any] = {}
    # the lab's defaults for a step: the paper's controller and the printed gains (they run the
    # Section 4 presets on the plausible plant, docs/plant_parameters.md)
    change["controller"] = table.get("controller", "paper")
    gain_set = table.get(
        "gain_set", table["gains"] if isinstance(table.get("gains"), str) else "paper"
    )
    if PRESETS[preset].lab_gains is not None or gain_set != "paper":
        change["gains"] = gain_set
    for key, value in table.items():
        if key in ("preset", "gain_set", "controller_knows", "controller", "gains"):
            continue
        change[key] = tuple(value) if isinstance(value, list) else value
    if "surface" in table:
        knows = table.get("controller_knows", False)
        if not isinstance(knows, bool):
            raise where.err("setup.controller_knows", f"needs true or false, got {knows!r}")
        change.setdefault("surface_model", "true" if knows else "flat")
    gains = table.get("gains", {})
    if isinstance(gains, dict):
        for name, value in gains.items():
            if name not in GAIN_NAMES:
                raise where.err(
                    f"setup.gains.{name}", f"unknown gain; gains: {', '.join(GAIN_NAMES)}"
                )
            change[name] = tuple(value) if isinstance(value, list) else value
    setup = Setup(preset=preset, change=change)
    try:
        setup.settings()  # sim's own validation of every setting and gain
    except GainError as exc:
        raise where.err(f"setup.gains.{exc.name}", str(exc)) from None
    except PresetError as exc:
        key = getattr(exc, "name", None)
        raise where.err(f"setup.{key}" if key else "setup", str(exc)) from None
    return setup


def _predict(where: _Where, table: Any) -> Predict:
    if not isinstance(table, dict):
        raise where.err("predict", "needs a table")
    _unknown(where, table, PREDICT_KEYS, "predict.")
    question = _str(where, table, "question")
    choices = _str_list(where, table, "choices")
    if len(choices) < 2:
        raise where.err("predict.choices", "needs at least two choices")
    answer = table.get("answer")
    if answer is not None and (
        isinstance(answer, bool) or not isinstance(answer, int) or not 0 <= answer < len(choices)
    ):
        raise where.err("predict.answer", f"needs an index 0..{len(choices) - 1}, got {answer!r}")
    explain = _str(where, table, "explain", required=False)
    return Predict(question, choices, answer, explain)


def _checkpoint(
    where: _Where,
    table: Any,
    i: int,
    run: float,
    earlier: dict[str, Step],
    sweep: Sweep | None = None,
) -> Any:
    key = f"checkpoints[{i}]"
    if not isinstance(table, dict):
        raise where.err(key, "needs a table")
    _unknown(where, table, CHECKPOINT_KEYS, f"{key}.")
    label = _str(where, table, "label")
    metric = _str(where, table, "metric")
    if metric not in METRICS:
        raise where.err(
            f"{key}.metric", f"unknown metric {metric!r}; metrics: {', '.join(METRICS)}"
        )
    t_from = _number(where, f"{key}.from", table.get("from", 0.0))
    t_to = _number(where, f"{key}.to", table.get("to", run))
    if run <= 0.0:
        raise where.err(key, "a step with checkpoints needs run = seconds to run")
    if not 0.0 <= t_from < t_to <= run + 1e-9:
        raise where.err(
            f"{key}.to", f"needs 0 <= from < to <= run ({run:g} s), got {t_from:g}..{t_to:g}"
        )
    below = _number(where, f"{key}.below", table["below"]) if "below" in table else None
    above = _number(where, f"{key}.above", table["above"]) if "above" in table else None
    if below is None and above is None:
        raise where.err(key, "needs below, above or both")
    if below is not None and above is not None and not above < below:
        raise where.err(key, f"above ({above:g}) must be less than below ({below:g})")
    ref = table.get("relative_to")
    ref_from = ref_to = None
    if "ref_window" in table:
        if ref is None:
            raise where.err(f"{key}.ref_window", "only with relative_to")
        rw = table["ref_window"]
        if not isinstance(rw, list) or len(rw) != 2:
            raise where.err(f"{key}.ref_window", f"needs [from, to], got {rw!r}")
        ref_from = _number(where, f"{key}.ref_window", rw[0])
        ref_to = _number(where, f"{key}.ref_window", rw[1])
        if not 0.0 <= ref_from < ref_to:
            raise where.err(f"{key}.ref_window", f"needs 0 <= from < to, got {rw!r}")
    if ref is not None:
        if ref not in earlier:
            raise where.err(
                f"{key}.relative_to",
                f"{ref!r} is not an earlier step of this lesson (earlier: {', '.join(earlier)})",
            )
        if not earlier[ref].run or earlier[ref].sweep and not earlier[ref].live_checkpoints:
            raise where.err(f"{key}.relative_to", f"step {ref!r} plays no live run")
        if earlier[ref].run + 1e-9 < (t_to if ref_to is None else ref_to):
            raise where.err(f"{key}.relative_to", f"step {ref!r} does not run that long")
    at = _number(where, f"{key}.at", table["at"]) if "at" in table else None
    first = None
    if "first_above" in table:
        first = _number(where, f"{key}.first_above", table["first_above"])
    if at is not None or first is not None:
        if sweep is None:
            raise where.err(f"{key}.{'at' if at is not None else 'first_above'}",
                            "only in a step with a [steps.sweep]")  # fmt: skip
        if at is not None and first is not None:
            raise where.err(key, "needs at or first_above, not both")
        if ref is not None:
            raise where.err(f"{key}.relative_to", "not with a sweep's at or first_above")
        if at is not None and not any(math.isclose(at, v) for v in sweep.values):
            raise where.err(f"{key}.at", f"{at:g} is not a value of the sweep {sweep.values}")
        negative = sweep.negative_values or sweep.values
        if at is not None and not any(math.isclose(at, v) for v in negative):
            # else the negative control would fail for want of a run, not for want of a cause
            raise where.err(f"{key}.at", f"{at:g} is not a value of the negative's sweep")
    return Checkpoint(label, metric, t_from, t_to, below, above, ref, ref_from, ref_to, at, first)


def _sweep(where: _Where, table: Any, setup: Setup | None, run: float, raw_negative: Any) -> Sweep:
    """[steps.sweep]: setting (a number setting of sim.spec.SETTINGS), values (2..the bound,
    each one sim accepts for the step's set-up), metric; the negative control may give its own
    `values`."""
    if not isinstance(table, dict):
        raise where.err("sweep", "needs a table ([steps.sweep])")
    _unknown(where, table, SWEEP_KEYS, "sweep.")
    if setup is None or run <= 0.0:
        raise where.err("sweep", "a sweep needs the step's [steps.setup] and run")
    if setup.student:
        raise where.err("sweep", "a sweep runs the lab's controllers, not the student's own")
    setting = _str(where, table, "setting")
    if setting not in SETTINGS or SETTINGS[setting].kind != "number":
        numbers = sorted(n for n, x in SETTINGS.items() if x.kind == "number")
        raise where.err("sweep.setting", f"needs a number setting; settings: {', '.join(numbers)}")
    metric = _str(where, table, "metric")
    if metric not in METRICS:
        raise where.err("sweep.metric", f"unknown metric {metric!r}; metrics: {', '.join(METRICS)}")

    def values_of(key: str, raw: Any) -> tuple[float, ...]:
        if not isinstance(raw, list) or not 2 <= len(raw) <= MAX_SWEEP_VALUES:
            raise where.err(key, f"needs a list of 2 to {MAX_SWEEP_VALUES} numbers, got {raw!r}")
        values = tuple(_number(where, key, v) for v in raw)
        if len(set(values)) != len(values):
            raise where.err(key, "lists a value twice")
        if len(values) * run > MAX_SWEEP_TIME + 1e-9:
            raise where.err(key, f"{len(values)} runs of {run:g} s are more than the "
                            f"{MAX_SWEEP_TIME:g} s of simulated time a sweep may take")  # fmt: skip
        for v in values:
            try:
                with_overrides(setup.settings(), {setting: v})
            except (PresetError, GainError) as exc:
                raise where.err(key, str(exc)) from None
        return values

    values = values_of("sweep.values", table.get("values"))
    negative_values = None
    if isinstance(raw_negative, dict) and "values" in raw_negative:
        negative_values = values_of("negative.values", raw_negative["values"])
    return Sweep(setting, values, metric, negative_values)


def _step(where: _Where, table: Any, i: int, earlier: dict[str, Step]) -> Step:
    if not isinstance(table, dict):
        raise where.err(f"steps[{i}]", "needs a table")
    step_id = table.get("id")
    if not isinstance(step_id, str) or not step_id.strip():
        raise where.err(f"steps[{i}].id", f"needs a non-empty string, got {step_id!r}")
    where.step = step_id
    if step_id in earlier:
        raise where.err("id", "two steps have this id")
    _unknown(where, table, STEP_KEYS, "")
    title = _str(where, table, "title")
    text = _str(where, table, "text")
    if "schedule" in table:  # [[steps.schedule]]: at = t and flat settings, into the set-up
        if not isinstance(table.get("setup"), dict):
            raise where.err("schedule", "a schedule needs the step's [steps.setup]")
        if not isinstance(table["schedule"], list):
            raise where.err("schedule", "needs an array of tables ([[steps.schedule]])")
        table = {**table, "setup": {**table["setup"], "schedule": table["schedule"]}}
    setup = _setup(where, table["setup"]) if "setup" in table else None
    predict = _predict(where, table["predict"]) if "predict" in table else None
    run = _number(where, "run", table.get("run", 0.0))
    if run < 0.0:
        raise where.err("run", "needs a number of seconds >= 0")
    if run > 0.0 and setup is None:
        raise where.err("run", "a step that runs needs a setup (what to run)")
    if setup is not None and run > setup.preset_after().duration + 1e-9:
        raise where.err(
            "run", f"{run:g} s is longer than the run ({setup.preset_after().duration:g} s)"
        )
    sweep = (
        _sweep(where, table["sweep"], setup, run, table.get("negative"))
        if "sweep" in table
        else None
    )
    raw = table.get("checkpoints", [])
    if not isinstance(raw, list):
        raise where.err("checkpoints", "needs an array of tables ([[steps.checkpoints]])")
    cps = tuple(_checkpoint(where, c, j, run, earlier, sweep) for j, c in enumerate(raw))
    negative = _negative(where, table, setup, cps, sweep) if "negative" in table else None
    where.step = None
    return Step(step_id, title, text, setup, predict, run, cps, negative, sweep)


def _negative(
    where: _Where,
    table: dict[str, Any],
    setup: Setup | None,
    cps: tuple[Checkpoint, ...],
    sweep: Sweep | None = None,
) -> Negative:
    """[steps.negative]: `removed` (what of the cause is taken away) and the set-up keys that
    change, merged over the step's own [steps.setup] (a gains table is merged gain by gain);
    in a step with a sweep, `values` gives the negative control's sweep its own values."""
    raw = table["negative"]
    if not isinstance(raw, dict):
        raise where.err("negative", "needs a table ([steps.negative])")
    if setup is None or not cps:
        raise where.err("negative", "only a step with a setup and checkpoints has one")
    _unknown(where, raw, {"removed", *SETUP_KEYS, *(("values",) if sweep else ())}, "negative.")
    removed = _str(where, raw, "removed")
    merged = dict(table["setup"])
    for key, value in raw.items():
        if key in ("removed", "values"):
            continue
        if key == "gains" and isinstance(value, dict) and isinstance(merged.get("gains"), dict):
            merged["gains"] = {**merged["gains"], **value}
        else:
            merged[key] = value
    negative = Negative(removed, _setup(where, merged))
    other_values = sweep is not None and sweep.negative_values not in (None, sweep.values)
    if not diff(negative.setup.settings(), setup.settings()) and not other_values:
        raise where.err("negative", "changes nothing of the step's set-up")
    return negative


def load_lesson(path: Path | str) -> Lesson:
    """Read and validate one lesson file; LessonError names the file, step and key."""
    path = Path(path)
    where = _Where(path)
    data, body = split_front_matter(path.read_text(encoding="utf-8"), where)
    _unknown(where, data, LESSON_KEYS, "")
    lesson_id = _str(where, data, "id")
    number = data.get("number")
    if isinstance(number, bool) or not isinstance(number, int):
        raise where.err("number", f"needs an integer, got {number!r}")
    raw_steps = data.get("steps")
    if not isinstance(raw_steps, list) or not raw_steps:
        raise where.err("steps", "needs at least one [[steps]] table")
    steps: dict[str, Step] = {}
    for i, raw in enumerate(raw_steps):
        step = _step(where, raw, i, steps)
        steps[step.id] = step
    objectives = _str_list(where, data, "objectives")
    if not objectives:
        raise where.err("objectives", "needs at least one objective")
    return Lesson(
        id=lesson_id,
        number=number,
        title=_str(where, data, "title"),
        section=_str(where, data, "section"),
        figures=_str_list(where, data, "figures"),
        objectives=objectives,
        steps=tuple(steps.values()),
        body=body,
        path=path,
    )


def lesson_files(directory: Path = LESSONS_DIR) -> list[Path]:
    """The lessons of a directory: every *.md but README.md and TEMPLATE.md."""
    return sorted(p for p in directory.glob("*.md") if p.name not in ("README.md", TEMPLATE.name))


def load_lessons(directory: Path = LESSONS_DIR) -> dict[str, Lesson]:
    """Every lesson, by id, in the order of their numbers (ids and numbers unique)."""
    lessons = [load_lesson(p) for p in lesson_files(directory)]
    out: dict[str, Lesson] = {}
    numbers: dict[int, str] = {}
    for lesson in sorted(lessons, key=lambda x: x.number):
        if lesson.id in out:
            raise LessonError(f"{lesson.path.name}, key 'id': {lesson.id!r} is used twice")
        if lesson.number in numbers:
            raise LessonError(
                f"{lesson.path.name}, key 'number': {lesson.number} is used by "
                f"{numbers[lesson.number]}"
            )
        out[lesson.id] = lesson
        numbers[lesson.number] = lesson.id
    return out


def find_lesson(key: str, lessons: dict[str, Lesson]) -> Lesson:
    """A lesson by id or by number ("3" is lesson 3)."""
    if key in lessons:
        return lessons[key]
    for lesson in lessons.values():
        if key.isdigit() and lesson.number == int(key):
            return lesson
    raise LessonError(f"no lesson {key!r}; lessons: {', '.join(lessons)}")


# --- evaluating checkpoints -------------------------------------------------------------------
@dataclass(frozen=True)
class CheckpointResult:
    step: str
    checkpoint: Checkpoint
    value: float  # the metric, or the ratio for relative_to
    passed: bool


def evaluate(
    step: Step,
    metrics_by_window: dict[tuple[float, float], dict[str, float]],
    earlier: dict[str, dict[tuple[float, float], dict[str, float]]],
) -> list[CheckpointResult | None]:
    """Each live checkpoint of a step (Step.live_checkpoints) against measured metrics; None
    where it cannot be told yet (its window was not measured, or the step it is relative to
    has no result). A sweep's checkpoints: evaluate_sweep."""
    out: list[CheckpointResult | None] = []
    for cp in step.live_checkpoints:
        mine = metrics_by_window.get(cp.window)
        if mine is None:
            out.append(None)
            continue
        value = mine[cp.metric]
        if cp.relative_to is not None:
            theirs = earlier.get(cp.relative_to, {}).get(cp.ref_window)
            if theirs is None:
                out.append(None)
                continue
            ref = theirs[cp.metric]
            value = value / ref if ref != 0.0 and math.isfinite(ref) else math.nan
        out.append(CheckpointResult(step.id, cp, value, cp.passes(value)))
    return out


def sweep_rows(step: Step, points: Iterable[SweepPoint]) -> list[tuple[float, float]]:
    """The sweep's table: (value, the sweep's metric over the whole run) per value."""
    assert step.sweep is not None
    return [(p.value, p.metrics[(0.0, step.run)][step.sweep.metric]) for p in points]


def evaluate_sweep(step: Step, points: list[SweepPoint]) -> list[CheckpointResult]:
    """Each sweep checkpoint of a step on the sweep's points: `at` reads the metric of that
    value's run; `first_above` gives the first value (in the sweep's order) whose metric is
    above it (NaN if none), and below/above bound that value."""
    out = []
    for cp in step.sweep_checkpoints:
        if cp.at is not None:
            at = cp.at
            point = next((p for p in points if math.isclose(p.value, at)), None)
            value = math.nan if point is None else point.metrics[cp.window][cp.metric]
        else:
            assert cp.first_above is not None
            limit = cp.first_above
            value = next(
                (p.value for p in points if p.metrics[cp.window][cp.metric] > limit), math.nan
            )
        out.append(CheckpointResult(step.id, cp, value, cp.passes(value)))
    return out


def run_sweep(
    step: Step, negative: bool = False, progress: Callable[[float], None] | None = None
) -> list[SweepPoint]:
    """The step's sweep, headless (the one engine, sim.study.sweep.setting_sweep): its set-up
    (or its negative control's, with the negative's values) at each value."""
    assert step.sweep is not None and step.setup is not None
    setup, values = step.setup, step.sweep.values
    if negative:
        assert step.negative is not None
        setup, values = step.negative.setup, step.sweep.negative_values or values
    return setting_sweep(
        setup.settings(), step.sweep.setting, values, step.run, step.sweep_windows(), progress
    )


# --- the headless check -----------------------------------------------------------------------
@dataclass
class NegativeReport:
    """The step's negative control as run: it must fail (a checkpoint missed, or diverged)."""

    removed: str
    status: str  # "finished" or "diverged"
    results: list[CheckpointResult]
    sweep: list[tuple[float, float]] | None = None  # its sweep's table (value, metric)

    @property
    def failed(self) -> bool:
        return not all(r.passed for r in self.results)


@dataclass
class StepReport:
    step: str
    ran: float  # [s] of simulated time reached
    status: str  # "finished", "diverged", "no run", "needs your controller", "failed: why"
    results: list[CheckpointResult]
    wall_time: float
    negative: NegativeReport | None = None
    detail: str = ""  # the student's controller failed: its traceback
    sweep: list[tuple[float, float]] | None = None  # the sweep's table (value, metric)


@dataclass
class LessonReport:
    lesson: Lesson
    steps: list[StepReport]
    wall_time: float

    @property
    def passed(self) -> bool:
        """Every checkpoint met, and every negative control failed (else the lesson is broken)."""
        return all(r.passed for s in self.steps for r in s.results) and not self.broken_negatives

    @property
    def broken_negatives(self) -> list[str]:
        """The steps whose checkpoints also pass with the lesson's cause removed."""
        return [s.step for s in self.steps if s.negative is not None and not s.negative.failed]

    @property
    def without_negative(self) -> list[str]:
        """The steps with checkpoints and no negative control."""
        return [s.step for s in self.steps if s.results and s.negative is None]

    def table(self) -> str:
        rows = [("step", "checkpoint", "value", "threshold", "pass")]
        steps = {st.id: st for st in self.lesson.steps}

        def sweep_row(step_id: str, table: list[tuple[float, float]] | None, indent: str) -> None:
            sweep = steps[step_id].sweep
            if table is not None and sweep is not None:
                cells = ", ".join(f"{v:g}: {x:.3g}" for v, x in table)
                rows.append(("", f"{indent}sweep {sweep.setting} -> {sweep.metric}", cells, "", ""))

        for s in self.steps:
            if not s.results:
                rows.append((s.step, f"({s.status}, {s.ran:g} s)", "", "", ""))
            for r in s.results:
                rows.append(
                    (s.step, r.checkpoint.label, f"{r.value:.4g}", r.checkpoint.threshold_text(),
                     "PASS" if r.passed else "FAIL")
                )  # fmt: skip
            sweep_row(s.step, s.sweep, "")
            if s.negative is not None:
                verdict = "fails, as it must" if s.negative.failed else "PASSES: BROKEN"
                rows.append((s.step, f"negative control, without {s.negative.removed}",
                             f"({s.negative.status})", "must fail", verdict))  # fmt: skip
                sweep_row(s.step, s.negative.sweep, "  ")
                for r in s.negative.results:
                    rows.append(
                        ("", f"  {r.checkpoint.label}", f"{r.value:.4g}",
                         r.checkpoint.threshold_text(), "pass" if r.passed else "fail")
                    )  # fmt: skip
        widths = [max(len(row[i]) for row in rows) for i in range(5)]
        lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return "\n".join(lines)


def apply_setup(worker: Worker, inbox: m.Inbox, setup: Setup, student: str = "") -> None:
    """Post the set-up's messages and let the worker apply them, as the lab does; then check
    that the run is what the set-up asks for (LessonError if not)."""
    for event in setup.messages(student):
        inbox.post(event)
    worker._apply(inbox.take())
    live = worker.live
    problems = setup.differences(live.settings, live.base.name)
    if problems:
        raise LessonError(
            f"the lab did not set up as asked: {'; '.join(problems)} ({worker.message})"
        )


def run_step(live: LiveRun, seconds: float) -> str:
    """Advance the live run by `seconds` of simulated time; 'finished', 'diverged', or
    'failed: <why>' when a controller of one's own failed (its traceback: live.failure_detail)."""
    n = int(round(seconds / live.T))
    live.failure_detail = ""
    try:
        while n > 0 and not live.finished:
            n -= live.advance(min(n, 20_000))
    except LoopFailed as exc:
        if exc.detail or is_user_name(live.controller) and "your controller" in exc.reason:
            live.failure_detail = exc.detail
            return f"failed: {exc.reason}"
        return "diverged"
    return "finished"


def measure(live: LiveRun, windows: Iterable[tuple[float, float]], diverged: bool) -> Any:
    data = live.recorder.trimmed()
    return {w: window_metrics(data, w[0], w[1], diverged) for w in windows}


def check_lesson(
    lesson: Lesson,
    progress: Callable[[str], None] | None = None,
    student: SampledController | None = None,
) -> LessonReport:
    """Play every step as scripted (set up, run, measure) and evaluate its checkpoints.

    student: the student's controller (e.g. app.controllers.sandbox.Sandbox) for the steps
    that ask for it; without one those steps do not run (status "needs your controller")."""
    start = time.perf_counter()
    inbox = m.Inbox()
    first = next((s.setup.preset for s in lesson.steps if s.setup is not None), "exp1")

    def resolve(name: str) -> SampledController:
        if student is None or name != student.name:
            raise PresetError(f"no controller {name!r} is given to this check")
        return student

    live = LiveRun(first, controllers=resolve)
    worker = Worker(live, inbox, SnapshotSlot(), speed=None, name=f"lesson-check-{lesson.id}")
    windows = lesson.windows()
    results: dict[str, dict[tuple[float, float], dict[str, float]]] = {}
    reports: list[StepReport] = []
    for step in lesson.steps:
        t0 = time.perf_counter()
        if progress is not None:
            progress(step.id)
        if step.setup is None or step.run <= 0.0:
            reports.append(StepReport(step.id, 0.0, "no run", [], time.perf_counter() - t0))
            continue
        if step.setup.student and student is None:
            reports.append(
                StepReport(step.id, 0.0, "needs your controller", [], time.perf_counter() - t0)
            )
            continue
        mine = student.name if student is not None and step.setup.student else ""
        # a step whose checkpoints all read its sweep does not play the live run
        live_run = bool(step.live_checkpoints) or step.sweep is None
        status, detail, done, ran, table = "finished", "", [], 0.0, None
        if live_run:
            apply_setup(worker, inbox, step.setup, mine)
            status = run_step(worker.live, step.run)
            detail = worker.live.failure_detail
            measured = measure(worker.live, windows, status != "finished")
            results[step.id] = measured
            evaluated = evaluate(step, measured, results)
            done = [r for r in evaluated if r is not None]
            if len(done) != len(evaluated):  # cannot happen for a loaded lesson: say so loudly
                raise LessonError(
                    f"{lesson.path.name}, step {step.id!r}: a checkpoint was not measured"
                )
            ran = worker.live.t
        if step.sweep is not None:
            if progress is not None:
                progress(f"{step.id} (sweep of {step.sweep.setting})")
            points = run_sweep(step)
            table = sweep_rows(step, points)
            done += evaluate_sweep(step, points)
            ran = step.run
            status = "swept" if not live_run else status
        negative = None
        if step.negative is not None:  # the same step without its cause: it must fail
            if progress is not None:
                progress(f"{step.id} (negative control)")
            neg_status, neg_done, neg_table = "finished", [], None
            if live_run:
                apply_setup(worker, inbox, step.negative.setup, mine)
                neg_status = run_step(worker.live, step.run)
                neg_measured = measure(worker.live, windows, neg_status != "finished")
                neg_done = [r for r in evaluate(step, neg_measured, results) if r is not None]
            if step.sweep is not None:
                neg_points = run_sweep(step, negative=True)
                neg_table = sweep_rows(step, neg_points)
                neg_done += evaluate_sweep(step, neg_points)
                neg_status = "swept" if not live_run else neg_status
            negative = NegativeReport(step.negative.removed, neg_status, neg_done, neg_table)
        reports.append(
            StepReport(
                step.id, ran, status, done, time.perf_counter() - t0, negative, detail, table
            )
        )
    return LessonReport(lesson, reports, time.perf_counter() - start)


__all__ = [
    "Checkpoint",
    "CheckpointResult",
    "Lesson",
    "LessonError",
    "LessonReport",
    "Negative",
    "NegativeReport",
    "Setup",
    "Step",
    "Sweep",
    "check_lesson",
    "evaluate",
    "evaluate_sweep",
    "find_lesson",
    "load_lesson",
    "load_lessons",
    "run_sweep",
    "sweep_rows",
]
