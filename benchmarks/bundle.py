"""What a run's bundle costs: sec5 as printed stored, then its two bundles made the first time.

    .venv/bin/python benchmarks/bundle.py           # sec5, then exp1..exp5
    .venv/bin/python benchmarks/bundle.py --sec5    # sec5 only

Stores sec5 (80 000 samples at T = 0.1 ms) in a fresh temporary store as an API run is stored,
then makes its default bundle.zip (at most app.runs.bundle.BUDGET, the trace decimated if the
whole one does not fit; the figures are made then too, as on the first request) and its full
bundle (bundle_file(full=True): every sample), each timed once in CPU time
(time.process_time: the machine is shared) and wall time. Prints the size of each archive and
of its members, the decimation run.json states, and the time read_bundle takes. Then exp1..exp5
as printed (T = 10 ms), each stored and bundled: size, and whether it is whole.
tests/test_bundles.py's slow test holds the bounds (-m slow). Not a test.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
import zipfile
from pathlib import Path

from app.runs.bundle import bundle_file, read_bundle
from app.runs.jobs import RunExecutor
from app.runs.store import RunRecord, RunStore
from sim.engine.runner import run
from sim.experiments import PRESETS


def store_preset(store: RunStore, preset: str) -> RunRecord:
    trace = run(PRESETS[preset])
    rid = store.create(preset, "paper", {})
    start = time.process_time()
    RunExecutor(store)._finish(rid, trace)
    print(f"{preset} stored ({len(trace)} samples): {time.process_time() - start:.2f} s CPU")
    rec = store.get(rid)
    assert rec is not None
    return rec


def timed_bundle(store: RunStore, rec: RunRecord, full: bool) -> Path:
    cpu, wall = time.process_time(), time.perf_counter()
    path = bundle_file(store, rec, full=full)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    size = path.stat().st_size / 1e6
    what = "full bundle (every sample)" if full else "default bundle"
    print(f"{rec.preset} {what}: {size:.2f} MB, first build {cpu:.2f} s CPU ({wall:.2f} s wall)")
    return path


def members(path: Path) -> None:
    with zipfile.ZipFile(path) as zf:
        for i in zf.infolist():
            if not i.filename.startswith("figures/"):
                print(f"  {i.filename}: {i.file_size / 1e6:.2f} MB, {i.compress_size / 1e6:.2f} MB")
        figures = [i for i in zf.infolist() if i.filename.startswith("figures/")]
        size = sum(i.compress_size for i in figures) / 1e6
        print(f"  figures/ ({len(figures)} files): {size:.2f} MB")
        print(f"  run.json decimation: {json.loads(zf.read('run.json'))['decimation']}")


def main(argv: list[str]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        store = RunStore(Path(tmp))
        rec = store_preset(store, "sec5")
        for f in sorted(store.run_dir(rec.id).iterdir()):
            if f.is_file():
                print(f"  {f.name}: {f.stat().st_size / 1e6:.1f} MB")
        for full in (False, True):
            for figure in [
                *store.run_dir(rec.id).glob("*.png"),
                *store.run_dir(rec.id).glob("*.svg"),
            ]:
                figure.unlink()  # each bundle's first build makes the figures, as a first visit
            path = timed_bundle(store, rec, full)
            members(path)
            cpu = time.process_time()
            got = read_bundle(path)
            cpu = time.process_time() - cpu
            print(f"  read_bundle (the import's checks and arrays): {cpu:.2f} s CPU, "
                  f"{len(got.arrays['t'])} samples")  # fmt: skip
        if "--sec5" in argv:
            return
        for preset in ("exp1", "exp2", "exp3", "exp4", "exp5"):
            rec = store_preset(store, preset)
            path = timed_bundle(store, rec, full=False)
            with zipfile.ZipFile(path) as zf:
                dec = json.loads(zf.read("run.json"))["decimation"]
            print(f"  {'whole (every sample)' if dec is None else f'decimated: {dec}'}")


if __name__ == "__main__":
    main(sys.argv[1:])
