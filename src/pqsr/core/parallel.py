"""One engine for work that splits into independent items: serial, on local processes, or on
a Dask cluster, with results in the order of the items.

``map_ordered(task, items, setup)`` runs ``task(state, item)`` for each item, where ``state``
is what ``setup()`` returns, made once per worker (a loaded model, for example) and never sent
again. Items are taken from the iterable only as workers free up (at most a few per worker
in flight), so a recording of thousands of frames is never held in memory at once, and
results come back in item order, each as soon as it and those before it are done.

* ``workers=1`` and no scheduler: a plain loop in this process.
* ``workers=N``: N processes on this machine (``concurrent.futures``, spawn-safe).
* ``scheduler="local"``: a Dask ``LocalCluster`` of ``workers`` single-threaded processes;
  ``scheduler="tcp://host:8786"``: an existing Dask cluster. Needs ``pqsr[dask]``. Each
  Dask task is a batch of ``batch`` items, to pay the scheduling cost once for several.

Every mode computes on one thread per process (BLAS and OpenMP pools limited to 1), so the
results are the same to the bit serially, on processes and on Dask.

``setup`` and ``task`` must be picklable (module-level functions, or ``functools.partial``
of them) for anything but the serial loop.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from threadpoolctl import threadpool_limits

_STATE: dict[str, Any] = {}
"""Each worker process's states, by the digest of the setup that made them."""


_LIMITED: list[Any] = []
"""The thread limit of this worker process, once it is set (kept so it stays in force)."""


def _state(setup: Callable[[], Any], key: str) -> Any:
    """A worker's state, made on its first task; the worker then computes on one thread, as
    the serial loop does (see :func:`map_ordered`)."""
    if not _LIMITED:
        _LIMITED.append(threadpool_limits(limits=1))
    if key not in _STATE:
        _STATE.clear()  # one setup at a time per worker
        _STATE[key] = setup()
    return _STATE[key]


def _run_batch(
    setup: Callable[[], Any], key: str, task: Callable[..., Any], items: list[Any]
) -> list[Any]:
    state = _state(setup, key)
    return [task(state, item) for item in items]


def map_ordered(
    task: Callable[[Any, Any], Any],
    items: Iterable[Any],
    setup: Callable[[], Any],
    workers: int = 1,
    scheduler: str | None = None,
    batch: int = 1,
) -> Iterator[Any]:
    """``task(setup(), item)`` for every item, in item order (see the module docstring).

    Parameters
    ----------
    task : callable (state, item) -> result
    items : iterable
    setup : callable () -> state
        Run once per worker.
    workers : int, default 1
    scheduler : str, optional
        ``"local"`` or a Dask scheduler address.
    batch : int, default 1
        Items per task sent to a worker.

    Yields
    ------
    result
        One per item, in order.
    """
    if workers < 1:
        raise ValueError(f"workers must be at least 1; got {workers}")
    if batch < 1:
        raise ValueError(f"batch must be at least 1; got {batch}")
    if scheduler is None and workers == 1:
        # One thread, as every worker: a BLAS on several threads sums in another order (the
        # results would differ in the last bits between modes) and, with N workers, N pools
        # oversubscribe the cores (2 workers ran slower than 1 on a 2-core machine).
        with threadpool_limits(limits=1):
            state = setup()
            for item in items:
                yield task(state, item)
        return
    key = hashlib.sha256(pickle.dumps(setup)).hexdigest()
    batches = _batches(items, batch)
    if scheduler is None:
        pool = ProcessPoolExecutor(
            max_workers=workers, initializer=_worker_started, initargs=(os.getpid(),)
        )
        try:
            yield from _ordered(
                lambda b: pool.submit(_run_batch, setup, key, task, b), batches, 2 * workers
            )
        except BaseException:  # Ctrl-C, SIGTERM, an error, or the caller stopped early
            _stop(pool)
            raise
        pool.shutdown()
        return
    yield from _on_dask(task, batches, setup, key, workers, scheduler)


def _worker_started(parent: int) -> None:
    """Set up a worker process: Ctrl-C, which the terminal sends to every process of the
    group, is the parent's to handle (it stops the workers; a worker would print its own
    traceback); a worker whose parent is gone, even killed, ends by itself; and a worker,
    pqsr's own process, keeps the memory it frees for its next arrays as the ``pqsr``
    command does (:func:`pqsr.core.allocator.keep_freed_memory`; a forked one has it from
    its parent already, a spawned one would not)."""
    from .allocator import keep_freed_memory

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_end_with, args=(parent,), daemon=True).start()
    keep_freed_memory()


def _end_with(parent: int) -> None:
    """Wait, in a worker's thread, until the parent process is gone; then end the worker."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: queued work cancelled, running workers ended (not waited for)."""
    processes = list(getattr(pool, "_processes", {}).values())  # not public: none to end if renamed
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(5)


def _batches(items: Iterable[Any], size: int) -> Iterator[list[Any]]:
    current: list[Any] = []
    for item in items:
        current.append(item)
        if len(current) == size:
            yield current
            current = []
    if current:
        yield current


def _ordered(
    submit: Callable[[list[Any]], Any], batches: Iterator[list[Any]], window: int
) -> Iterator[Any]:
    """Keep ``window`` batches in flight; yield their results in order."""
    pending: deque[Any] = deque()
    for items in batches:
        pending.append(submit(items))
        if len(pending) >= window:
            yield from pending.popleft().result()
    while pending:
        yield from pending.popleft().result()


DASK_TIMEOUT = float(os.environ.get("PQSR_DASK_TIMEOUT", "10"))
"""Seconds to wait for a Dask scheduler to answer, and for it to have a worker
(``PQSR_DASK_TIMEOUT``)."""


def _connect(scheduler: str) -> Any:
    """A Dask client of ``scheduler``, within :data:`DASK_TIMEOUT`; whatever the peer does
    (no answer, junk, an unknown address), one error naming it.

    The scheduler is first asked who it is on a connection of its own, every step under
    one deadline; only one that answers as a Dask scheduler gets a client. (A client made
    for a peer that never answers waits whatever its timeouts, and one that failed prints
    its own traceback when it is collected.)

    Raises
    ------
    ValueError
    """
    import asyncio
    import logging

    from distributed import Client
    from distributed.comm import connect

    async def identity() -> Any:
        comm = await connect(scheduler, timeout=DASK_TIMEOUT)
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)  # its log of a failed connection is the error below
    try:
        answer = asyncio.run(asyncio.wait_for(identity(), DASK_TIMEOUT))
        if not (isinstance(answer, dict) and answer.get("type") == "Scheduler"):
            raise ValueError(f"it answers as {str(answer)[:80]!r}, not as a Dask scheduler")
        return Client(scheduler, timeout=DASK_TIMEOUT, set_as_default=False)
    except Exception as error:  # OSError, TimeoutError, a protocol error, MemoryError on junk
        problem = (
            "no answer"
            if isinstance(error, TimeoutError)
            else f"{type(error).__name__}: {error}"
            if str(error)
            else type(error).__name__
        )
        raise ValueError(
            f"cannot talk to the Dask scheduler {scheduler} within {DASK_TIMEOUT:g} s "
            f"({problem[:200]})"
        ) from None
    finally:
        quiet.setLevel(level)


def _on_dask(
    task: Callable[..., Any],
    batches: Iterator[list[Any]],
    setup: Callable[..., Any],
    key: str,
    workers: int,
    scheduler: str,
) -> Iterator[Any]:
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ValueError(
            "--scheduler needs Dask: pip install 'pqsr[dask]' (dask[distributed])"
        ) from None
    if scheduler == "local":
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    else:
        cluster = None
        client = _connect(scheduler)
    try:
        if cluster is None:
            try:
                client.wait_for_workers(1, timeout=DASK_TIMEOUT)
            except Exception:  # distributed's own TimeoutError, or the link lost meanwhile
                raise ValueError(
                    f"the Dask scheduler {scheduler} has no workers (waited {DASK_TIMEOUT:g} s; "
                    "PQSR_DASK_TIMEOUT sets how long)"
                ) from None
        size = max(len(client.scheduler_info().get("workers", {})), 1)

        def submit(items: list[Any]) -> Any:
            # The items go to the cluster first (scattered), then the task that names them:
            # a task graph stays small however large the clouds.
            scattered = client.scatter(items, hash=False)
            return client.submit(_run_batch, setup, key, task, scattered, pure=False)

        yield from _ordered(submit, batches, 2 * size)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
