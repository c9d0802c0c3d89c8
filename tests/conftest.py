"""Long runs only when asked for: tests marked `slow` or `load` are skipped unless -m names them
(`./run-tests -m slow`, `./run-tests -m load`), as tests/browser/conftest.py does for its own."""

from __future__ import annotations

import fcntl
from pathlib import Path

import pytest

ON_REQUEST = ("slow", "load")
#: Held while one process of the suite compiles the engine (compiled_engine).
COMPILE_LOCK = Path(__file__).resolve().parents[1] / "tmp" / "compile.lock"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    asked = config.getoption("-m") or ""
    for mark in ON_REQUEST:
        if mark in asked:
            continue
        skip = pytest.mark.skip(reason=f"{mark} run: run with -m {mark}")
        for item in items:
            if item.get_closest_marker(mark) is not None:  # (keywords hold dir names too)
                item.add_marker(skip)


@pytest.fixture(scope="session", autouse=True)
def compiled_engine() -> None:
    """Compile the engine's kernels (numba, cached on disk) once, before the first test.

    A fresh clone has no cache: the first run compiles for tens of seconds, several times that
    on a busy machine. Without this, the first test to start a lab server paid it inside its
    own deadline (a load test's client waited 90 s for its panel at a load of 8). The servers
    the tests start load the kernels from the cache this writes. The suite's workers
    (pytest-xdist, ./run-tests) take turns: the first compiles and writes the cache, the others
    wait on the lock and then load it, so that no two processes write one cache file at once.
    """
    from sim.engine.runner import run

    COMPILE_LOCK.parent.mkdir(parents=True, exist_ok=True)
    with open(COMPILE_LOCK, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file is closed
        for preset in ("exp1", "exp4", "sec5"):
            run(preset, duration=0.01)
