"""Running the solves: each representative's neighbour (its warm start), the tasks in-process or
on dask.distributed, and the connection to a scheduler or an embedded local cluster."""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import threading
import uuid

from ..checks import positive_integer
from ..errors import GeomechInputError
from .worker import solve_task

__all__ = ["CONNECT_TIMEOUT", "check_workers", "connect", "cores", "dask_setup", "neighbours", "run_solves"]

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
    with _interrupt_flag() as interrupted:
        for key in order:
            if interrupted.is_set():
                raise KeyboardInterrupt
            dep = futures[parent[key]] if parent[key] else None
            futures[key] = client.submit(
                solve_task,
                settings,
                list(key),
                dep,
                pure=False,
                key=f"geomech-primitive-{run}-{'_'.join(map(str, key))}",
            )
        back = {f.key: k for k, f in futures.items()}
        done = 0
        if progress:
            progress(0, total)
        finished = _relay(as_completed(list(futures.values())))
        while done < total:
            if interrupted.is_set():
                raise KeyboardInterrupt
            try:
                future = finished.get(timeout=POLL_SECONDS)
            except queue.Empty:
                continue
            if isinstance(future, BaseException):
                raise future
            if future is None:  # as_completed yields every future once: this would be a bug, not a wait
                raise RuntimeError(f"dask's as_completed ended after {done} of {total} solves")
            results[back[future.key]] = future.result()
            done += 1
            if progress:
                progress(done, total)
    return results


#: seconds between two looks at Ctrl-C while no solve finishes
POLL_SECONDS = 0.05


def _relay(iterator) -> queue.Queue:
    """The finished futures of ``iterator`` (dask's ``as_completed``) put on a queue by a thread,
    as they finish, then anything it raised, or None at its end: the main thread waits on the
    queue with a timeout, so that it reads the Ctrl-C flag while no solve finishes."""
    finished: queue.Queue = queue.Queue()

    def relay():
        try:
            for future in iterator:
                finished.put(future)
            finished.put(None)
        except BaseException as exc:  # handed to the main thread, which raises it
            finished.put(exc)

    threading.Thread(target=relay, name="geomech-solves", daemon=True).start()
    return finished


@contextlib.contextmanager
def _interrupt_flag():
    """Ctrl-C (SIGINT) while dask runs the solves, as a flag the submitting and waiting loops read
    (after each submission; every ``POLL_SECONDS`` while waiting), which then raise
    KeyboardInterrupt. Not raised by the handler itself, wherever the main thread is: raised inside
    one of distributed's garbage-collection callbacks in this process (its scheduler runs here)
    the exception is "ignored" with two tracebacks, and the library ran on to its end with exit 0
    (about one run in five of the interrupt test on a warm cache). Outside the main thread nothing
    is installed."""
    interrupted = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield interrupted
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.set())
    try:
        yield interrupted
    finally:
        signal.signal(signal.SIGINT, previous)


def cores() -> int:
    """The cores this process may run on (its CPU affinity where the system says, else the count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def check_workers(workers) -> int:
    """``--workers``: an integer from 1 to the cores of this machine (:func:`cores`). Each worker
    process runs one solve at a time and holds its own model and compiled flow (~70 MB): more
    processes than cores add memory and time, never speed (16 on 2 cores: +1.1 GB, 30 s instead
    of 3-8 s), so they are refused rather than clipped."""
    workers = positive_integer(workers, "--workers")
    if workers > cores():
        raise GeomechInputError(
            f"--workers {workers} is more than the {cores()} cores of this machine: worker "
            f"processes beyond the cores only add memory and time; give --workers <= {cores()}"
        )
    return workers


def _probe(address, timeout):
    """The identity of the dask server at ``address``, asked over its own protocol within
    ``timeout`` seconds in all (connect, handshake and reply: a listener that accepts and never
    answers, or an HTTP server, fails here instead of hanging the Client). Runs in a thread of
    its own, so that a caller's running event loop is no obstacle."""
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    from distributed.comm import connect as comm_connect

    async def identity():
        comm = await comm_connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    with ThreadPoolExecutor(max_workers=1) as pool:
        return pool.submit(asyncio.run, asyncio.wait_for(identity(), timeout)).result()


def connect(scheduler=None, workers=2):
    """``(client, cluster)``: a Client of the scheduler at ``scheduler`` (cluster None), or of an
    embedded LocalCluster of ``workers`` processes (:func:`check_workers`) on 127.0.0.1 without a
    dashboard, whose workers ignore Ctrl-C (the caller stops them) and print warnings one line
    each (:func:`dask_setup`). ``scheduler`` is a ``tcp://HOST:PORT`` address, checked to answer as
    a dask scheduler within :data:`CONNECT_TIMEOUT` seconds: anything else is a
    GeomechInputError."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise GeomechInputError(
            "the primitive solves run on dask.distributed, which is not installed: pip install 'dask[distributed]'"
        ) from None
    if scheduler is not None:
        if not isinstance(scheduler, str) or "://" not in scheduler:
            raise GeomechInputError(f"--scheduler: expected an address like tcp://HOST:8786, got {scheduler!r}")
        scheme = scheduler.split("://", 1)[0]
        if scheme != "tcp":
            raise GeomechInputError(
                f"--scheduler: {scheme}:// is not supported here, only tcp://HOST:PORT (a tls:// scheduler needs "
                "certificates, ucx:// the UCX library): connect a distributed.Client yourself and pass it to "
                "geomech.primitives.generate"
            )
        try:
            info = _probe(scheduler, CONNECT_TIMEOUT)
        except Exception as error:  # noqa: BLE001 (refused, closed, garbled, silent: all mean no scheduler)
            why = "no answer" if isinstance(error, TimeoutError) else f"{type(error).__name__}: {error}"
            raise GeomechInputError(
                f"--scheduler: no dask scheduler answered at {scheduler} within {CONNECT_TIMEOUT:g} "
                f"s ({' '.join(why.split())[:200]}); start one (dask scheduler) or drop "
                "--scheduler for a local cluster"
            ) from None
        if not isinstance(info, dict) or info.get("type") != "Scheduler":
            what = info.get("type") if isinstance(info, dict) else type(info).__name__
            raise GeomechInputError(f"--scheduler: {scheduler} answers as a dask {what}, not a scheduler")
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT), None
        except (OSError, TimeoutError, ValueError) as error:
            raise GeomechInputError(
                f"--scheduler: cannot reach a dask scheduler at {scheduler} ({error}); start one "
                "(dask scheduler) or drop --scheduler for a local cluster"
            ) from None
    workers = check_workers(workers)
    # no dashboard; the scheduler's small HTTP server (health checks) on a free local port
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        preload=[__name__],
    )
    return Client(cluster), cluster


def dask_setup(worker):
    """Dask's preload hook, run in each worker process of :func:`connect`'s local cluster as it
    starts (also one the nanny restarts): Ctrl-C from the terminal, which reaches the whole
    process group, is ignored there (the command stops the cluster itself, instead of ten
    tracebacks), warnings are one line each, as the command line prints its own, and dask's own
    records in the worker are errors only, one line each."""
    import logging
    import signal
    import sys
    import threading
    import warnings

    from ..cli import OneLineFormatter, show_warning

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    warnings.showwarning = show_warning
    handler = logging.StreamHandler(sys.stderr)  # the worker's own records: errors only, one line
    handler.setFormatter(OneLineFormatter("dask worker: "))
    handler.setLevel(logging.ERROR)
    logger = logging.getLogger("distributed")
    logger.handlers, logger.propagate = [handler], False
