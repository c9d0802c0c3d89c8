"""What a run's bundle costs: sec5 as printed stored, then its bundle.zip made the first time.

    .venv/bin/python benchmarks/bundle.py

Stores sec5 (80 000 samples at T = 0.1 ms) in a fresh temporary store as an API run is stored,
then times app.runs.bundle.bundle_file once (its figures are made then too, as on the first
request) in CPU time (time.process_time: the machine is shared) and wall time, prints the size of
the archive and of each member, and times read_bundle. tests/test_bundles.py's slow test holds
the bounds (-m slow). Not a test.
"""

from __future__ import annotations

import tempfile
import time
import zipfile
from pathlib import Path

from app.runs.bundle import bundle_file, read_bundle
from app.runs.jobs import RunExecutor
from app.runs.store import RunStore
from sim.engine.runner import run
from sim.experiments import PRESETS


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        store = RunStore(Path(tmp))
        trace = run(PRESETS["sec5"])
        rid = store.create("sec5", "paper", {})
        start = time.process_time()
        RunExecutor(store)._finish(rid, trace)
        print(f"sec5 stored ({len(trace)} samples): {time.process_time() - start:.2f} s CPU")
        for f in sorted(store.run_dir(rid).iterdir()):
            print(f"  {f.name}: {f.stat().st_size / 1e6:.1f} MB")
        rec = store.get(rid)
        assert rec is not None
        cpu, wall = time.process_time(), time.perf_counter()
        path = bundle_file(store, rec)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        size = path.stat().st_size / 1e6
        print(f"first bundle: {size:.1f} MB in {cpu:.2f} s CPU ({wall:.2f} s wall)")
        with zipfile.ZipFile(path) as zf:
            for i in zf.infolist():
                print(f"  {i.filename}: {i.file_size / 1e6:.2f} MB, {i.compress_size / 1e6:.2f} MB")
        cpu = time.process_time()
        read_bundle(path)
        cpu = time.process_time() - cpu
        print(f"read_bundle (the import's checks and arrays): {cpu:.2f} s CPU")


if __name__ == "__main__":
    main()
