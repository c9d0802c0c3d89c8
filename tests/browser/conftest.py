"""The real server for the browser tests: `python -m app.cli serve --port 0`, one per module."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.serving import ROOT, running_server

ARTIFACTS = Path(os.environ.get("FORCELAB_ARTIFACTS", ROOT / "tmp" / "artifacts"))


@pytest.fixture(scope="module")
def server(
    tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest
) -> Iterator[str]:
    data = tmp_path_factory.mktemp("forcelab-browser")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    level = {"FORCELAB_LOG": os.environ.get("FORCELAB_LOG", "DEBUG")}
    # a module whose screenshots show the lab as students see it sets GRAPHICS = "full"
    graphics = ("--graphics", getattr(request.module, "GRAPHICS", "fast"))
    with (
        open(ARTIFACTS / f"server-{request.module.__name__}.log", "w") as log,
        running_server(data, graphics, log=log, env=level) as url,
    ):
        yield url


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The `slow` measurements here run only when asked for (-m slow), as pyproject says."""
    if "slow" in (config.getoption("-m") or ""):
        return
    here = Path(__file__).parent
    skip = pytest.mark.skip(reason="slow measurement: run with -m slow")
    for item in items:
        if "slow" in item.keywords and here in Path(str(item.fspath)).parents:
            item.add_marker(skip)
