"""A run as one archive: run.json, the trace's arrays, its figures and its offline replay.

    forcelab-<id>.zip
        README.txt             what each member is and how to read it (README_TEXT)
        run.json               every field of the record (app.runs.store.RunRecord.to_json)
        trace.npz              the trace: every column of sim.engine.runner, float64 exactly as
                               stored (a compressed numpy archive, no pickles; np.load), at every
                               sample when that fits BUDGET, else decimated (below)
        figures/<name>.png     each figure of app.runs.figures.FIGURES
        figures/<name>.svg
        replay.html            the run played without a server (app.runs.export)

The arrays are the primary trace, exact. The CSV is not in the archive (since FORMAT 2): it is
the same arrays as text, from GET /api/runs/{id}/trace.csv (the store makes it from trace.npz on
its first request) or offline from the archive by `forcelab csv forcelab-<id>.zip --out trace.csv`.

A bundle weighs at most BUDGET (10 MB, issue 17 item 9). A run whose exact arrays fit is bundled
whole: every sample, bit for bit (exp1..exp5 at T = 10 ms: about 1 MB). A run whose arrays do not
fit (sec5 as printed: 80 000 samples, 40 MB of deflated float64; no lossless coder gets them
under 17 MB, docs/performance.md) carries a decimated trace.npz (FORMAT 3): the rows of every
k-th sample from the first, the last sample, and the three samples around each event and change
of settings (so that a step stays at its time), k the smallest that fits. Rows are chosen, never
made: every value kept is the float64 the simulation wrote. run.json's `decimation` says so
({"every": k, "samples": N, "kept": n, "T": T}; null for a whole trace), and so do README.txt,
replay.html and, once imported, the lab's run list and replay. The figures and replay.html of
such a bundle are drawn from the full-rate arrays. The full-rate arrays stay beside it: GET
/api/runs/{id}/trace.npz (and trace.csv), and GET /api/runs/{id}/bundle.zip?full=true, the
whole archive at every sample whatever its size (write_bundle(full=True), cached as
bundle-full.zip).

`read_bundle` takes such an archive back, strictly: a size limit on the archive and on what it
unpacks to (the arrays inside trace.npz too, by the sizes their members declare, before any is
decompressed), only the member names above (so no name from an archive ever becomes a path:
the importer writes its own fixed file names), run.json of the right shape for a known preset
and controller, and trace.npz with every column of sim.engine.runner at one length. Archives of
FORMAT 1 (trace.csv beside an uncompressed trace.npz) are read too: their CSV's header is
checked, its rows are not read. `import_bundle` stores it as a new run: a new id (ids are this
store's), source "import", every other field as the archive has it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from app.runs import import_schema as schema
from app.runs.export import page_json, render_page, trace_json
from app.runs.figures import FIGURES, Format, render_formats
from app.runs.store import (
    RunRecord,
    RunStore,
    StoreError,
    check_name,
    count,
    decimation_text,
    figure_title,
    json_safe,
    ordinal,
    run_label,
    write_atomic,
    write_npz,
)
from sim.control.controller import CONTROLLER_NAMES
from sim.control.user import is_user_name
from sim.engine.runner import SCALAR_COLUMNS, VECTOR_COLUMNS
from sim.engine.trace import ADDED_COLUMNS, complete_columns
from sim.experiments import PRESETS
from sim.spec import PresetError, Timeline

#: Bump when the archive's layout changes (part of every cached bundle's key). 2: no trace.csv,
#: trace.npz compressed, README.txt. 3: at most BUDGET, trace.npz decimated if need be
#: (run.json's `decimation`).
FORMAT = 3
#: The most a bundle weighs [bytes] (issue 17, item 9), unless asked for in full.
BUDGET = 10_000_000
#: Room kept in BUDGET for README.txt (deflated: under 1 kB), run.json's `decimation` and the
#: zip's headers and directory [bytes]; run.json itself is measured.
HEADROOM = 8 * 1024
#: Largest archive accepted by an import [bytes] (sec5 as printed: 74 MB in FORMAT 1, with CSV).
MAX_ARCHIVE_BYTES = 256 * 1024 * 1024
#: Largest total size its members may unpack to [bytes].
MAX_UNPACKED_BYTES = 1024 * 1024 * 1024
#: Largest trace.npz [bytes], and largest total its arrays may unpack to: MAX_SAMPLES samples of
#: every column, plus the zip's headers.
MAX_NPZ_BYTES = (
    schema.MAX_SAMPLES
    * (1 + len(SCALAR_COLUMNS) + sum(len(c) for c in VECTOR_COLUMNS.values()))
    * 8
    + 1024 * 1024
)
REQUIRED = ("run.json", "trace.npz")
OPTIONAL = (
    "README.txt",
    "trace.csv",  # bundles of FORMAT 1
    *(f"figures/{n}.{fmt}" for n in FIGURES for fmt in ("png", "svg")),
    "replay.html",
)
MEMBERS = frozenset((*REQUIRED, *OPTIONAL))


__all__ = [
    "Bundle",
    "BundleError",
    "bundle_file",
    "figure_file",
    "figure_title",  # app.runs.store's, here for the callers that found it here
    "import_bundle",
    "read_bundle",
    "record_key",
    "run_label",
    "write_bundle",
]


class BundleError(ValueError):
    """An archive that is not a ForceLab bundle: says what is wrong with it."""


# --- figures of a stored run ------------------------------------------------------------------
def figure_file(
    store: RunStore,
    rec: RunRecord,
    name: str,
    fmt: Format,
    arrays: dict[str, np.ndarray] | None = None,
) -> Path:
    """The figure of a done run, rendered on first request (in both formats at once, the cost
    of little more than one) and kept beside its trace; `arrays` if the caller has them."""
    path = store.figure_path(rec.id, name, fmt)
    if not path.exists():
        data = render_formats(
            name,
            store.load_arrays(rec.id) if arrays is None else arrays,
            rec.events or [],
            figure_title(rec),
        )
        for each, content in data.items():

            def write(tmp: Path, content: bytes = content) -> None:
                tmp.write_bytes(content)

            write_atomic(store.figure_path(rec.id, name, each), write)
    return path


# --- writing --------------------------------------------------------------------------------
def record_key(rec: RunRecord, *more: RunRecord) -> str:
    """A hash of what a bundle or replay of these records shows (changes with a rename, and
    with the budget that decides a bundle's decimation)."""
    text = json.dumps(
        [FORMAT, BUDGET, *(json_safe(r.to_json()) for r in (rec, *more))], sort_keys=True
    ).encode()
    return hashlib.sha256(text).hexdigest()[:16]


README_TEXT = """\
A ForceLab run (bundle format {format}), run {id}.

run.json      the run's record: preset, controller, settings at t = 0 and their timeline of
              changes, events, metrics, seed, code version, name; `decimation` says whether
              trace.npz holds every sample (null) or not.
trace.npz     the trace, the primary record: {rows}
              float64 exactly as the simulation wrote it. Read it with
                  import numpy as np
                  arrays = dict(np.load("trace.npz"))   # t, lambda, q (n x 6), ...
trace.csv     not included (it was 91 MB for sec5): the same arrays as text come from
              GET /api/runs/<id>/trace.csv on a ForceLab server, or offline from
                  forcelab csv <this zip> --out trace.csv
figures/      PNG and SVG figures; replay.html plays the run in a browser without a server.
{drawn}
A ForceLab server imports this zip as a new run: POST /api/imports.
"""
WHOLE_ROWS = """one row per control sample, every sample ({n} at T = {T} ms),
              every column at full rate,"""
DECIMATED_ROWS = """DECIMATED to fit {budget} MB: {text}, that is
              the rows of every {k_th} sample from the first, the last sample and the three
              samples around each event and change of settings ({kept} rows of {n}); rows are
              chosen, no value is made up: every column,"""
DRAWN_FULL = """\
              The figures and replay.html were drawn from all {n} samples. The full-rate
              arrays: GET /api/runs/<id>/trace.npz, or the whole archive at every sample,
              GET /api/runs/<id>/bundle.zip?full=true, on the server that made this bundle.
"""
DRAWN_IMPORTED = """\
              This run was imported from a decimated bundle: the figures and replay.html
              show the rows kept; the full-rate arrays are on the server that made it.
"""


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """The arrays as a compressed .npz (app.runs.store.write_npz)."""
    buf = io.BytesIO()
    write_npz(buf, arrays)
    return buf.getvalue()


def trace_npz(store: RunStore, rec: RunRecord, arrays: dict[str, np.ndarray]) -> bytes:
    """The run's trace.npz, compressed: the stored file as it is (runs stored since FORMAT 2),
    else (an older store's uncompressed file) the same arrays compressed now."""
    raw = store.trace_npz(rec.id).read_bytes()
    with zipfile.ZipFile(io.BytesIO(raw)) as zf:
        if all(i.compress_type == zipfile.ZIP_DEFLATED for i in zf.infolist()):
            return raw
    return npz_bytes(arrays)


def marks_of(rec: RunRecord) -> list[float]:
    """The times [s] of the run's events and of the changes of its settings (its timeline)."""
    times = [float(e["t"]) for e in rec.events or [] if isinstance(e.get("t"), int | float)]
    try:
        timeline = rec.timeline()
        times += [float(c.t) for c in timeline.changes] + [float(m.t) for m in timeline.marks]
    except (PresetError, ValueError, TypeError, KeyError):
        pass  # an older record: its events hold its changes
    return [x for x in times if math.isfinite(x)]


def kept_rows(t: np.ndarray, marks: list[float], every: int) -> np.ndarray:
    """The rows of a decimated trace, in order: every `every`-th sample from the first, the
    last sample, and at each mark the sample nearest it with its two neighbours (a step in the
    force or a gain stays at its sample). Indices into the trace: no value is made."""
    n = len(t)
    keep = np.zeros(n, dtype=bool)
    keep[::every] = True
    keep[-1] = True
    if marks and n:
        m = np.asarray(marks, dtype=np.float64)
        at = np.clip(np.searchsorted(t, m), 0, n - 1)
        before = np.clip(at - 1, 0, n - 1)  # the nearer of the two samples around the mark
        nearest = np.where(np.abs(t[before] - m) < np.abs(t[at] - m), before, at)
        for shift in (-1, 0, 1):
            keep[np.clip(nearest + shift, 0, n - 1)] = True
    return np.flatnonzero(keep)


def _rows(arrays: dict[str, np.ndarray], rows: np.ndarray) -> dict[str, np.ndarray]:
    return {k: (v if k == "T" else v[rows]) for k, v in arrays.items()}


def fitted_trace(
    store: RunStore, rec: RunRecord, arrays: dict[str, np.ndarray], budget: int
) -> tuple[bytes, dict[str, Any] | None]:
    """trace.npz at most `budget` bytes, and the record's decimation: the stored file as it is
    if it fits (the record's own decimation: None for a run of this store), else the rows of
    kept_rows for the smallest `every` whose compressed archive fits."""
    whole = trace_npz(store, rec, arrays)
    if len(whole) <= budget:
        return whole, rec.decimation
    t = np.asarray(arrays["t"])
    n, marks = len(t), marks_of(rec)
    tried: dict[int, tuple[bytes, int]] = {}

    def attempt(every: int) -> int:
        if every not in tried:
            rows = kept_rows(t, marks, every)
            tried[every] = (npz_bytes(_rows(arrays, rows)), len(rows))
        return len(tried[every][0])

    # the size falls about as 1/every: start from that estimate, go up until it fits, then
    # down while the next smaller one fits too
    every = max(2, math.ceil(len(whole) / budget))
    while attempt(every) > budget:
        if every >= n:
            raise BundleError(f"run {rec.id}: no decimation of its trace fits {budget} bytes")
        every = min(n, max(every + 1, math.ceil(every * attempt(every) / budget)))
    while every > 2 and attempt(every - 1) <= budget:
        every -= 1
    data, kept = tried[every]
    before = rec.decimation  # an imported run decimated already: of the first run's samples
    T = float(arrays["T"]) if "T" in arrays else float("nan")
    return data, {
        "every": every * (int(before["every"]) if before else 1),
        "samples": int(before["samples"]) if before else n,
        "kept": kept,
        "T": float(before["T"]) if before else T,
    }


def _zip_size(zf: zipfile.ZipFile) -> int:
    """Bytes the members written so far take in the archive (local headers and directory
    entries included)."""
    return sum(i.compress_size + 2 * len(i.filename) + 30 + 46 for i in zf.infolist())


def write_bundle(store: RunStore, rec: RunRecord, dest: Path, full: bool = False) -> None:
    """The archive of a done run, written to `dest` (a temporary file of write_atomic): at
    most BUDGET bytes, its trace decimated if the whole one does not fit (module docstring);
    `full`: every sample, whatever the size."""
    arrays = store.load_arrays(rec.id)
    n = len(arrays["t"])
    with zipfile.ZipFile(dest, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
        for name in FIGURES:
            for fmt in ("png", "svg"):
                fmt_: Format = "png" if fmt == "png" else "svg"
                zf.write(figure_file(store, rec, name, fmt_, arrays), f"figures/{name}.{fmt}")
        page = page_json([(rec, arrays, run_label(rec))])
        if full:
            npz, decimation = trace_npz(store, rec, arrays), rec.decimation
        else:
            # the page's size hardly depends on the decimation (one line of text): measured
            # as it would be deflated, before the trace is fitted into what is left
            html_size = len(zlib.compress(render_page(page).encode(), 6))
            record = json.dumps(json_safe(rec.to_json()), indent=2).encode()
            left = BUDGET - _zip_size(zf) - html_size - len(zlib.compress(record, 6)) - HEADROOM
            npz, decimation = fitted_trace(store, rec, arrays, left)
        out = dataclasses.replace(rec, decimation=decimation)
        here = decimation is not None and decimation is not rec.decimation  # decimated now
        T = float(arrays["T"]) if "T" in arrays else float("nan")
        page["runs"][0]["trace"] = trace_json(out, n, T, drawn_from_full=here, budget=BUDGET)
        zf.writestr("replay.html", render_page(page))
        if decimation is None:
            rows = WHOLE_ROWS.format(n=count(n), T=f"{T * 1e3:g}")
        else:
            rows = DECIMATED_ROWS.format(
                budget=f"{BUDGET / 1e6:g}",
                text=decimation_text(decimation),
                k_th=ordinal(int(decimation["every"])),
                kept=count(decimation["kept"]),
                n=count(decimation["samples"]),
            )
        drawn = DRAWN_FULL.format(n=count(n)) if here else DRAWN_IMPORTED if decimation else ""
        readme = README_TEXT.format(format=FORMAT, id=rec.id, rows=rows, drawn=drawn)
        zf.writestr("README.txt", readme)
        zf.writestr("run.json", json.dumps(json_safe(out.to_json()), indent=2) + "\n")
        # compressed already: stored as it is (deflating it again would cost time for nothing)
        zf.writestr("trace.npz", npz, compress_type=zipfile.ZIP_STORED)


def bundle_file(store: RunStore, rec: RunRecord, full: bool = False) -> Path:
    """The run's archive, made once per state of its record (cached under its directory):
    at most BUDGET bytes, or (`full`) every sample."""
    return store.cached(
        rec.id,
        record_key(rec),
        "bundle-full.zip" if full else "bundle.zip",
        lambda tmp: write_bundle(store, rec, tmp, full),
    )


# --- reading --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Bundle:
    """What an archive holds, checked: the record (as the archive has it) and the arrays."""

    record: RunRecord
    arrays: dict[str, np.ndarray]


def _record(doc: Any) -> RunRecord:
    """The record of run.json, every field checked by app.runs.import_schema's rules."""
    if not isinstance(doc, dict):
        raise BundleError("run.json is not an object")
    for key in ("id", "source", "preset", "controller", "status"):
        if not isinstance(doc.get(key), str):
            raise BundleError(f"run.json: {key} is missing or not a str")
    if not isinstance(doc.get("settings"), dict):
        raise BundleError("run.json: settings is missing or not a dict")
    if doc["preset"] not in PRESETS:
        raise BundleError(f"run.json: unknown preset {doc['preset'][:40]!r}")
    if doc["controller"] not in CONTROLLER_NAMES and not is_user_name(doc["controller"]):
        raise BundleError(f"run.json: unknown controller {doc['controller'][:40]!r}")
    if doc["status"] != "done":
        raise BundleError(
            f"run.json: the run is {doc['status'][:40]!r}; only done runs are bundled"
        )
    if "timeline" in doc["settings"]:  # the run model's settings at t = 0 and changes
        try:
            Timeline.from_json(doc["settings"]["timeline"])
        except (PresetError, ValueError, TypeError, KeyError, AttributeError) as exc:
            raise BundleError(f"run.json: settings.timeline: {str(exc)[:200]}") from None
    try:
        schema.check_text(doc["id"], "id", 64)
        schema.check_text(doc["source"], "source", 16)
        name = doc.get("name") or ""
        try:
            name = check_name(name) if name else ""
        except StoreError as exc:
            raise BundleError(f"run.json: name: {exc}") from exc
        version = doc.get("code_version")
        if version is not None:
            schema.check_text(version, "code_version")
        error = doc.get("error")
        if error is not None:
            error = schema.check_text(error, "error", schema.MAX_ERROR, one_line=False)
        created = schema.check_time(doc.get("created"), "created", optional=False)
        assert created is not None
        return RunRecord(
            id=doc["id"],
            source=doc["source"],
            preset=doc["preset"],
            controller=doc["controller"],
            settings=schema.check_settings(doc["settings"]),
            status="done",
            progress=1.0,
            created=created,
            started=schema.check_time(doc.get("started"), "started"),
            finished=schema.check_time(doc.get("finished"), "finished"),
            # None where a metric is undefined, as the store keeps it
            metrics=schema.check_metrics(doc.get("metrics")),  # type: ignore[arg-type]
            events=schema.check_events(doc.get("events")),
            error=error,
            name=name,
            seed=schema.check_seed(doc.get("seed")),
            code_version=version,
            decimation=schema.check_decimation(doc.get("decimation")),
        )
    except schema.SchemaError as exc:
        raise BundleError(str(exc)) from None


def _check_npy_headers(raw: bytes) -> None:
    """Refuse before loading an array whose header declares more than MAX_SAMPLES rows: a
    compressed .npz could otherwise unpack a few kB into gigabytes."""
    widest = max(len(c) for c in VECTOR_COLUMNS.values())
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as inner:
            infos = inner.infolist()
            if len(infos) > 64:
                raise BundleError(f"trace.npz has {len(infos)} arrays; too many")
            # A compressed member could unpack a few kB into gigabytes: the sizes the archive
            # declares bound what zipfile unpacks (it stops there, and a member that holds more
            # fails its CRC), so they are checked before anything is decompressed.
            unpacked = sum(i.file_size for i in infos)
            if unpacked > MAX_NPZ_BYTES:
                raise BundleError(
                    f"trace.npz's arrays unpack to {unpacked} bytes; at most {MAX_NPZ_BYTES} "
                    f"({schema.MAX_SAMPLES} samples)"
                )
            for info in infos:
                with inner.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    read = (
                        np.lib.format.read_array_header_1_0
                        if version == (1, 0)
                        else np.lib.format.read_array_header_2_0
                    )
                    shape, _, dtype = read(fh, max_header_size=10_000)
                count = int(np.prod(shape, dtype=np.int64)) if shape else 1
                if count > schema.MAX_SAMPLES * widest or dtype.itemsize > 16:
                    raise BundleError(
                        f"trace.npz: {info.filename} declares shape {shape}; at most "
                        f"{schema.MAX_SAMPLES} samples"
                    )
    except BundleError:
        raise
    except Exception as exc:
        raise BundleError(f"trace.npz is not a numpy archive of arrays: {exc}") from exc


def _arrays(raw: bytes) -> dict[str, np.ndarray]:
    _check_npy_headers(raw)
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except Exception as exc:
        raise BundleError(f"trace.npz is not a numpy archive of arrays: {exc}") from exc
    expected = {"T", *SCALAR_COLUMNS, *VECTOR_COLUMNS}
    # a bundle made before ADDED_COLUMNS existed lacks them: read as NaN (complete_columns)
    if set(arrays) != expected and set(arrays) != expected - set(ADDED_COLUMNS):
        missing = sorted(expected - set(arrays))
        extra = sorted(set(arrays) - expected)
        raise BundleError(f"trace.npz: missing columns {missing}, unexpected {extra}")
    n = len(arrays["t"]) if arrays["t"].ndim == 1 else 0
    if n < 1:
        raise BundleError("trace.npz has no samples (t is not one column of values)")
    if n > schema.MAX_SAMPLES:
        raise BundleError(f"trace.npz has {n} samples; at most {schema.MAX_SAMPLES}")
    for key, arr in arrays.items():
        if arr.dtype.kind != "f":
            raise BundleError(f"trace.npz: {key} is not floating point")
        if key == "T":
            if arr.shape != () or not float(arr) > 0:
                raise BundleError("trace.npz: T is not one positive number")
            continue
        width = len(VECTOR_COLUMNS[key]) if key in VECTOR_COLUMNS else None
        shape = (n,) if width is None else (n, width)
        if arr.shape != shape:
            raise BundleError(f"trace.npz: {key} has shape {arr.shape}, expected {shape}")
    try:
        schema.check_arrays(arrays)
    except schema.SchemaError as exc:
        raise BundleError(str(exc)) from None
    return complete_columns({k: v.astype(np.float64) for k, v in arrays.items()})


def read_bundle(source: Path | IO[bytes]) -> Bundle:
    """The record and arrays of an archive, or BundleError naming what is wrong."""
    if isinstance(source, Path):
        size = source.stat().st_size
    else:
        size = source.seek(0, io.SEEK_END)
        source.seek(0)
    if size > MAX_ARCHIVE_BYTES:
        raise BundleError(f"the archive has {size} bytes; at most {MAX_ARCHIVE_BYTES} are taken")
    try:
        zf = zipfile.ZipFile(source)
    except (zipfile.BadZipFile, OSError) as exc:
        raise BundleError(f"not a zip archive: {exc}") from exc
    with zf:
        infos = zf.infolist()
        names = [i.filename for i in infos]
        strange = sorted(n for n in names if n not in MEMBERS)
        if strange:
            raise BundleError(
                f"unexpected members {strange!r}; a bundle holds only "
                f"{', '.join(REQUIRED)}, README.txt, figures/<name>.png|svg, replay.html (and the "
                "trace.csv of older bundles)"
            )
        if len(set(names)) != len(names):
            raise BundleError("a member appears twice")
        missing = [n for n in REQUIRED if n not in names]
        if missing:
            raise BundleError(f"missing members {missing!r}")
        if sum(i.file_size for i in infos) > MAX_UNPACKED_BYTES:
            raise BundleError(f"the members unpack to more than {MAX_UNPACKED_BYTES} bytes")
        sizes = {i.filename: i.file_size for i in infos}
        if sizes["run.json"] > schema.MAX_RUN_JSON:
            raise BundleError(
                f"run.json unpacks to {sizes['run.json']} bytes; at most {schema.MAX_RUN_JSON}"
            )
        if sizes["trace.npz"] > MAX_NPZ_BYTES:
            raise BundleError(
                f"trace.npz unpacks to {sizes['trace.npz']} bytes; at most {MAX_NPZ_BYTES} "
                f"({schema.MAX_SAMPLES} samples)"
            )
        try:
            doc = schema.parse_run_json(zf.read("run.json"))
        except schema.SchemaError as exc:
            raise BundleError(str(exc)) from None
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            raise BundleError(f"run.json: {exc}") from exc
        record = _record(doc)
        header = None
        try:
            arrays = _arrays(zf.read("trace.npz"))
            if "trace.csv" in names:  # an archive of FORMAT 1: only its header is read
                with zf.open("trace.csv") as fh:
                    header = fh.readline(64 * 1024).decode("utf-8", "replace").strip().split(",")
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            raise BundleError(f"a damaged member: {exc}") from exc
    expected = list(SCALAR_COLUMNS) + [c for cols in VECTOR_COLUMNS.values() for c in cols]
    before = list(SCALAR_COLUMNS) + [
        c for key, cols in VECTOR_COLUMNS.items() if key not in ADDED_COLUMNS for c in cols
    ]  # the header of a trace recorded before ADDED_COLUMNS
    if header is not None and header not in (expected, before):
        raise BundleError("trace.csv does not have the columns of sim.engine.runner's trace")
    dec = record.decimation
    if dec is not None:
        if dec["kept"] != len(arrays["t"]):
            raise BundleError(
                f"run.json: decimation.kept = {dec['kept']}, but trace.npz has "
                f"{len(arrays['t'])} samples"
            )
        if dec["T"] != float(arrays["T"]):
            raise BundleError(f"run.json: decimation.T = {dec['T']:g} is not trace.npz's T")
    return Bundle(record, arrays)


def import_bundle(store: RunStore, source: Path | IO[bytes], owner: str = "") -> RunRecord:
    """Store an archive as a new run: files first (a fresh directory), then its row as done.

    Nothing of the archive but the checked record and arrays is kept; trace.csv is written
    again from the arrays, figures and replay are made again on request.
    """
    bundle = read_bundle(source)
    rec = bundle.record
    new_id = store.new_id()
    imported = dataclasses.replace(rec, id=new_id, source="import", owner=owner)
    try:
        store.save_arrays(new_id, bundle.arrays)
        store.insert_done(imported)
    except BaseException:
        store.discard_files(new_id)
        raise
    got = store.get(new_id)
    assert got is not None
    return got
