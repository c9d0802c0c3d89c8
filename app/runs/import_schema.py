"""The strict, bounded schema of an imported bundle's run.json and trace.npz.

An archive is a file from anywhere: everything in it is bounded before it is stored, so no
imported run can make a page, a figure or the lab's panel slow, huge or broken:

* run.json: at most MAX_RUN_JSON bytes, no NaN / Infinity, nesting at most MAX_DEPTH (checked
  before Python's recursive parser sees it);
* text fields bounded (MAX_TEXT, MAX_ERROR, names by app.runs.store.check_name), valid UTF-8,
  printable where shown in one line;
* times `created`, `started`, `finished` finite and between MIN_TIME (2000-01-01) and MAX_TIME
  (2100-01-01) [s since 1970];
* `seed` an int64; `metrics` at most MAX_KEYS finite numbers (or null);
* `settings` a JSON object of at most MAX_KEYS keys, nested at most 3 deep, scalars bounded;
  its `timeline` (the run model, sim.spec.Timeline) is checked by Timeline.from_json in
  app.runs.bundle, bounded here by the size and depth of run.json;
* `events` at most MAX_EVENTS, each {t, kind, detail}: t finite and >= 0, kind one of
  sim.engine.trace.EVENT_KINDS (the set the run's emitters are held to), detail an object of
  at most MAX_DETAIL scalars (or lists of at most 6 numbers);
* `decimation` null (every sample) or {every, samples, kept, T}: integers 2 <= every <=
  samples <= MAX_RUN_SAMPLES, 1 <= kept <= samples, T finite and positive (app.runs.bundle
  checks that kept is trace.npz's length and T its T);
* trace.npz: at most MAX_SAMPLES samples (the live lab's cap, app.lab.live.MAX_LIVE_SAMPLES), `t`
  finite and strictly increasing, T finite and positive.

Each check raises SchemaError naming the field and the rule.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from sim.engine.trace import EVENT_KINDS

#: Largest run.json [bytes]: 2000 events of a few fields are about 300 kB.
MAX_RUN_JSON = 1024 * 1024
#: Deepest nesting of run.json: settings.timeline.initial.task.<part>.<vector> is 7 deep.
MAX_DEPTH = 12
#: Most samples of an imported trace: the live lab's cap (app.lab.live.MAX_LIVE_SAMPLES;
#: tests/test_hostile.py checks they agree). sec5 as printed is 80 000.
MAX_SAMPLES = 100_000
#: Most samples the run a decimated trace was taken from may have had (a `decimation`'s
#: `samples`): a bound on a number shown, not on anything stored.
MAX_RUN_SAMPLES = 10**9
MAX_EVENTS = 2_000
MAX_DETAIL = 16
MAX_KEYS = 64
MAX_TEXT = 200
MAX_ERROR = 2_000
#: Sane bounds of a time stamp [s since 1970]: 2000-01-01 .. 2100-01-01.
MIN_TIME = 946_684_800.0
MAX_TIME = 4_102_444_800.0
INT64 = 2**63

_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]{0,63}$")


class SchemaError(ValueError):
    """A field of a bundle that breaks a rule: says which and why."""


def _reject_constant(name: str) -> Any:
    raise SchemaError(f"run.json holds {name}: numbers must be finite")


def nesting_depth(raw: bytes) -> int:
    """The deepest nesting of [ and { in a JSON text (outside strings), without recursion."""
    depth = deepest = 0
    in_string = escaped = False
    for byte in raw:
        if in_string:
            if escaped:
                escaped = False
            elif byte == 0x5C:  # backslash
                escaped = True
            elif byte == 0x22:
                in_string = False
        elif byte == 0x22:
            in_string = True
        elif byte in (0x5B, 0x7B):
            depth += 1
            deepest = max(deepest, depth)
        elif byte in (0x5D, 0x7D):
            depth -= 1
    return deepest


def parse_run_json(raw: bytes) -> Any:
    """run.json as Python values, bounded in size and depth, NaN and Infinity refused."""
    if len(raw) > MAX_RUN_JSON:
        raise SchemaError(f"run.json has {len(raw)} bytes; at most {MAX_RUN_JSON}")
    if nesting_depth(raw) > MAX_DEPTH:
        raise SchemaError(f"run.json is nested more than {MAX_DEPTH} deep")
    try:
        text = raw.decode("utf-8")
        return json.loads(text, parse_constant=_reject_constant)
    except SchemaError:
        raise
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise SchemaError(f"run.json is not JSON: {exc}") from None


def check_text(value: Any, what: str, limit: int = MAX_TEXT, one_line: bool = True) -> str:
    if not isinstance(value, str):
        raise SchemaError(f"run.json: {what} is not text")
    if len(value) > limit:
        raise SchemaError(f"run.json: {what} has {len(value)} characters; at most {limit}")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise SchemaError(f"run.json: {what} is not valid Unicode (a lone surrogate)") from None
    if one_line and not value.isprintable():
        raise SchemaError(f"run.json: {what} holds control characters or line breaks")
    return value


def check_number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SchemaError(f"run.json: {what} is not a number")
    x = float(value) if not isinstance(value, int) or abs(value) < 2**1000 else math.inf
    if not math.isfinite(x):
        raise SchemaError(f"run.json: {what} = {str(value)[:40]} is not finite")
    return x


def check_time(value: Any, what: str, optional: bool = True) -> float | None:
    if value is None and optional:
        return None
    x = check_number(value, what)
    if not MIN_TIME <= x <= MAX_TIME:
        raise SchemaError(
            f"run.json: {what} = {x:g} is outside {MIN_TIME:g} .. {MAX_TIME:g} "
            "(2000-01-01 .. 2100-01-01, seconds since 1970)"
        )
    return x


def check_seed(value: Any) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise SchemaError("run.json: seed is not an integer")
    if not -INT64 <= value < INT64:
        raise SchemaError("run.json: seed is outside the 64-bit integers")
    return value


def _scalar(value: Any, what: str) -> Any:
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, int | float):
        check_number(value, what)
        if isinstance(value, int) and not -INT64 <= value < INT64:
            raise SchemaError(f"run.json: {what} is outside the 64-bit integers")
        return value
    if isinstance(value, str):
        return check_text(value, what)
    raise SchemaError(f"run.json: {what} is not a number, text, true/false or null")


def check_value(value: Any, what: str, depth: int = 0) -> Any:
    """A settings value: scalars, lists and objects, nested at most 3 deep, bounded."""
    if isinstance(value, dict):
        if depth >= 3:
            raise SchemaError(f"run.json: {what} is nested too deep")
        return check_object(value, what, depth + 1)
    if isinstance(value, list):
        if depth >= 3:
            raise SchemaError(f"run.json: {what} is nested too deep")
        if len(value) > MAX_KEYS:
            raise SchemaError(f"run.json: {what} has {len(value)} items; at most {MAX_KEYS}")
        return [check_value(v, f"{what}[{i}]", depth + 1) for i, v in enumerate(value)]
    return _scalar(value, what)


def check_object(value: Any, what: str, depth: int = 0) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise SchemaError(f"run.json: {what} is not an object")
    if len(value) > MAX_KEYS:
        raise SchemaError(f"run.json: {what} has {len(value)} keys; at most {MAX_KEYS}")
    out = {}
    for k, v in value.items():
        if not _KEY.match(k):
            raise SchemaError(f"run.json: {what} has a key {k[:40]!r} that is not a plain name")
        out[k] = check_value(v, f"{what}.{k}", depth)
    return out


def check_settings(value: Any) -> dict[str, Any]:
    """A run's settings: the flat ones bounded (check_object); `timeline` as it is (the caller
    has checked it with sim.spec.Timeline.from_json; run.json's size and depth bound it)."""
    if not isinstance(value, dict):
        raise SchemaError("run.json: settings is not an object")
    flat = check_object({k: v for k, v in value.items() if k != "timeline"}, "settings")
    if "timeline" in value:
        flat["timeline"] = value["timeline"]
    return flat


def check_metrics(value: Any) -> dict[str, float | None] | None:
    if value is None:
        return None
    if not isinstance(value, dict) or len(value) > MAX_KEYS:
        raise SchemaError(f"run.json: metrics is not an object of at most {MAX_KEYS} numbers")
    out: dict[str, float | None] = {}
    for k, v in value.items():
        if not _KEY.match(k):
            raise SchemaError(f"run.json: metrics has a key {k[:40]!r} that is not a plain name")
        out[k] = None if v is None else check_number(v, f"metrics.{k}")
    return out


def check_detail(value: Any, what: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise SchemaError(f"run.json: {what} is not an object")
    if len(value) > MAX_DETAIL:
        raise SchemaError(f"run.json: {what} has {len(value)} entries; at most {MAX_DETAIL}")
    out: dict[str, Any] = {}
    for k, v in value.items():
        if not _KEY.match(k):
            raise SchemaError(f"run.json: {what} has a key {k[:40]!r} that is not a plain name")
        if isinstance(v, list):
            if len(v) > 6:
                raise SchemaError(f"run.json: {what}.{k} has more than 6 numbers")
            out[k] = [check_number(x, f"{what}.{k}") for x in v]
        else:
            out[k] = _scalar(v, f"{what}.{k}")
    return out


def check_events(value: Any) -> list[dict[str, Any]] | None:
    if value is None:
        return None
    if not isinstance(value, list):
        raise SchemaError("run.json: events is not a list")
    if len(value) > MAX_EVENTS:
        raise SchemaError(f"run.json: {len(value)} events; at most {MAX_EVENTS}")
    out = []
    for i, e in enumerate(value):
        if not isinstance(e, dict) or set(e) - {"t", "kind", "detail"}:
            raise SchemaError(f"run.json: events[{i}] is not an object {{t, kind, detail}}")
        t = check_number(e.get("t"), f"events[{i}].t")
        if t < 0.0:
            raise SchemaError(f"run.json: events[{i}].t = {t:g} is negative")
        kind = e.get("kind")
        if kind not in EVENT_KINDS:
            shown = kind[:40] if isinstance(kind, str) else type(kind).__name__
            raise SchemaError(
                f"run.json: events[{i}].kind {shown!r} is not a kind of event; kinds are "
                + ", ".join(sorted(EVENT_KINDS))
            )
        out.append({"t": t, "kind": kind, "detail": check_detail(e.get("detail"), f"events[{i}]")})
    return out


def _count(value: Any, what: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise SchemaError(f"run.json: {what} is not an integer in {low} .. {high}")
    return value


def check_decimation(value: Any) -> dict[str, Any] | None:
    """A bundle's `decimation`: null, or which samples of how many its trace.npz holds."""
    if value is None:
        return None
    if not isinstance(value, dict) or set(value) != {"every", "samples", "kept", "T"}:
        raise SchemaError("run.json: decimation is not null or an object {every, samples, kept, T}")
    samples = _count(value["samples"], "decimation.samples", 2, MAX_RUN_SAMPLES)
    every = _count(value["every"], "decimation.every", 2, samples)
    kept = _count(value["kept"], "decimation.kept", 1, min(samples, MAX_SAMPLES))
    T = check_number(value["T"], "decimation.T")
    if not T > 0.0:
        raise SchemaError("run.json: decimation.T is not positive")
    return {"every": every, "samples": samples, "kept": kept, "T": T}


def check_arrays(arrays: Mapping[str, np.ndarray]) -> None:
    """The bounds on trace.npz beyond its columns and shapes (app.runs.bundle checks those)."""
    t = np.asarray(arrays["t"])
    if t.ndim != 1:
        raise SchemaError("trace.npz: t is not one column")
    n = len(t)
    if n > MAX_SAMPLES:
        raise SchemaError(f"trace.npz has {n} samples; at most {MAX_SAMPLES}")
    if not np.all(np.isfinite(t)):
        raise SchemaError("trace.npz: t holds a value that is not finite")
    if n > 1 and not np.all(np.diff(t) > 0.0):
        raise SchemaError("trace.npz: t is not strictly increasing")
    T = float(np.asarray(arrays["T"]))
    if not (math.isfinite(T) and T > 0.0):
        raise SchemaError("trace.npz: T is not a finite positive number")


__all__ = [
    "EVENT_KINDS",
    "MAX_EVENTS",
    "MAX_SAMPLES",
    "SchemaError",
    "check_arrays",
    "check_decimation",
    "check_events",
    "check_metrics",
    "check_object",
    "check_seed",
    "check_settings",
    "check_text",
    "check_time",
    "parse_run_json",
]
