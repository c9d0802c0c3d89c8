"""The studies on dask.distributed (app/cluster.py): the same numbers as the local pool.

A small sweep (one T, its two starts, runs of 0.6 s scored after 0.5 s) runs twice: on the sweep's
own pool of forked processes and on a dask LocalCluster of two worker processes, each of which
imports sim afresh and loads the numba cache. Every number of every row must agree. They are
the same runs of the same engine on the same machine, so they agree to round-off at most (1e-12
relative); a remote worker on another CPU could differ by its summation order, which is why
this is not `==`.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

pytest.importorskip("distributed")  # the `cluster` extra, part of the `test` extra

from app.cluster import ClusterUnavailable, dask_executor  # noqa: E402
from sim.study.sweep import run_sweep  # noqa: E402

NUMBERS = (
    "force_p90", "position_p90", "force_max", "position_max", "search_score",
    "best_force_p90", "best_position_p90",
)  # fmt: skip


def _small_sweep(out: Path, executor: object = None) -> list[dict[str, object]]:
    sw = run_sweep(
        out, periods=(1e-4,), passes=1, duration=0.6, final_duration=0.6, quick=True,
        stages=(), svg=False, executor=executor,  # type: ignore[arg-type]
    )  # fmt: skip
    return sw.rows


def test_a_sweep_on_a_dask_cluster_gives_the_local_pools_numbers(tmp_path: Path) -> None:
    local = _small_sweep(tmp_path / "local")
    with dask_executor("local", workers=2) as pool:
        dask = _small_sweep(tmp_path / "dask", pool)
    assert len(local) == len(dask) == 1
    a, b = local[0], dask[0]
    assert a["candidates"] == b["candidates"] == 2  # the two starts (then the chosen again)
    assert a["status"] == b["status"] and a["gains"] == b["gains"]
    for key in NUMBERS:
        x, y = float(a[key]), float(b[key])  # type: ignore[arg-type]
        assert math.isfinite(x), key
        assert y == pytest.approx(x, rel=1e-12, abs=0.0), key


def test_an_unreachable_scheduler_is_named() -> None:
    with (
        pytest.raises(ClusterUnavailable, match="tcp://127.0.0.1:9"),
        dask_executor("tcp://127.0.0.1:9", timeout=2.0),
    ):
        pass
