"""Long runs only when asked for: tests marked `slow` or `load` are skipped unless -m names them
(`./run-tests -m slow`, `./run-tests -m load`), as tests/browser/conftest.py does for its own."""

from __future__ import annotations

import pytest

ON_REQUEST = ("slow", "load")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    asked = config.getoption("-m") or ""
    for mark in ON_REQUEST:
        if mark in asked:
            continue
        skip = pytest.mark.skip(reason=f"{mark} run: run with -m {mark}")
        for item in items:
            if item.get_closest_marker(mark) is not None:  # (keywords hold dir names too)
                item.add_marker(skip)
