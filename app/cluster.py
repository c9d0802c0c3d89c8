"""The studies' runs on a dask.distributed cluster (the optional `cluster` extra).

    with dask_executor("local", workers=2) as pool:       # a LocalCluster of 2 worker processes
        run_sweep(out, executor=pool)
    with dask_executor("tcp://10.0.0.5:8786") as pool:    # an existing cluster's scheduler
        reproduce(out, executor=pool)

`pool` is a concurrent.futures.Executor (distributed's ClientExecutor), the interface the sweep
and reproduce take, so a run is the same function with the same arguments on either: the
numbers are the local pool's (tests/test_cluster.py). Each worker imports sim and loads the
numba cache from disk (its own compile if the cache is not there: a minute or two, once per
kernel edit); a remote worker needs the same version of the project installed.

Why here and not in sim: a dask client talks over the network and keeps threads; sim is free of
both. The sweep's default pool (local processes) stays in sim.study.sweep.
"""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import Executor
from contextlib import contextmanager

#: The address that asks for a LocalCluster instead of an existing scheduler.
LOCAL = "local"
#: [s] How long to wait for a scheduler (and a LocalCluster's workers) before giving up.
CONNECT_TIMEOUT = 60.0


class ClusterUnavailable(RuntimeError):
    """dask is not installed, or the scheduler cannot be reached."""


@contextmanager
def dask_executor(
    scheduler: str = LOCAL, workers: int = 2, timeout: float = CONNECT_TIMEOUT
) -> Iterator[Executor]:
    """An Executor on a dask cluster: a LocalCluster of `workers` processes (one thread each,
    the runs hold the GIL only between compiled calls) for "local", else the scheduler at that
    address (e.g. tcp://host:8786). Closed (the LocalCluster stopped) on leaving."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - the extra is part of the test extra
        raise ClusterUnavailable(
            "dask.distributed is not installed: pip install -e '.[cluster]'"
        ) from exc
    cluster = None
    try:
        if scheduler == LOCAL:
            cluster = LocalCluster(
                n_workers=max(1, workers), threads_per_worker=1, processes=True,
                dashboard_address=None,
            )  # fmt: skip
            client = Client(cluster, timeout=timeout)
        else:
            client = Client(scheduler, timeout=timeout)
    except OSError as exc:
        if cluster is not None:
            cluster.close()
        raise ClusterUnavailable(f"no dask scheduler at {scheduler}: {exc}") from exc
    try:
        yield client.get_executor(pure=False)  # every submit is a run, none is deduplicated
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
