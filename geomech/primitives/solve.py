"""Running the solves: each representative's neighbour (its warm start), the tasks in-process or
on dask.distributed, and the connection to a scheduler or an embedded local cluster."""

from __future__ import annotations

import uuid

from ..errors import GeomechInputError
from .worker import solve_task

__all__ = ["CONNECT_TIMEOUT", "connect", "neighbours", "run_solves"]

#: seconds to wait for a dask scheduler given by address
CONNECT_TIMEOUT = 10.0


def neighbours(reps):
    """Each representative's neighbour: the nearest end position among the representatives with
    the same start and end headings ordered before it (by distance from the origin), or None."""
    order = sorted(reps, key=lambda k: (k[0], k[3], k[1] ** 2 + k[2] ** 2, k[1], k[2]))
    parent, seen = {}, {}
    for key in order:
        group = seen.setdefault((key[0], key[3]), [])
        if (key[1], key[2]) == (0, 0) or not group:
            parent[key] = None
        else:
            parent[key] = min(group, key=lambda g: ((g[1] - key[1]) ** 2 + (g[2] - key[2]) ** 2, g))
        group.append(key)
    return order, parent


def run_solves(settings, order, parent, client, progress):
    results = {}
    total = len(order)
    if client is None:
        if progress:
            progress(0, total)
        for done, key in enumerate(order, 1):
            results[key] = solve_task(settings, key, results[parent[key]] if parent[key] else None)
            if progress:
                progress(done, total)
        return results
    from distributed import as_completed

    run = uuid.uuid4().hex[:12]
    futures = {}
    for key in order:
        dep = futures[parent[key]] if parent[key] else None
        futures[key] = client.submit(solve_task, settings, list(key), dep, pure=False,
                                     key=f"geomech-primitive-{run}-{'_'.join(map(str, key))}")
    back = {f.key: k for k, f in futures.items()}
    done = 0
    if progress:
        progress(0, total)
    for future in as_completed(list(futures.values())):
        results[back[future.key]] = future.result()
        done += 1
        if progress:
            progress(done, total)
    return results



def connect(scheduler=None, workers=2):
    """``(client, cluster)``: a Client of the scheduler at ``scheduler`` (cluster None), or of an
    embedded LocalCluster of ``workers`` processes on 127.0.0.1 without a dashboard. An
    unreachable address is a GeomechInputError."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise GeomechInputError("the primitive solves run on dask.distributed, which is not installed: "
                                "pip install 'dask[distributed]'") from None
    if scheduler is not None:
        if not isinstance(scheduler, str) or "://" not in scheduler:
            raise GeomechInputError(f"--scheduler: expected an address like tcp://HOST:8786, got {scheduler!r}")
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT), None
        except (OSError, TimeoutError, ValueError) as error:
            raise GeomechInputError(f"--scheduler: cannot reach a dask scheduler at {scheduler} ({error}); start one "
                                    "(dask scheduler) or drop --scheduler for a local cluster") from None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise GeomechInputError(f"--workers: must be an integer >= 1, got {workers!r}")
    # no dashboard; the scheduler's small HTTP server (health checks) on a free local port
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
    return Client(cluster), cluster
