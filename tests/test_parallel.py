"""The engine of work in parallel (pqsr.core.parallel): schedulers that fail fail in one line."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time

import pytest

from pqsr.core import parallel
from pqsr.core.parallel import map_ordered


def _double(_: None, item: int) -> int:
    return 2 * item


def _no_state() -> None:
    return None


def _peer(answer: bytes | None) -> tuple[str, threading.Event]:
    """A server on the loopback address that answers each connection with ``answer`` (junk)
    or, for None, accepts and says nothing."""
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.2)
    done = threading.Event()

    def serve() -> None:
        held = []
        while not done.is_set():
            try:
                connection, _ = server.accept()
            except OSError:
                continue
            held.append(connection)
            if answer is not None:
                try:
                    connection.sendall(answer)
                except OSError:
                    pass
        for connection in held:
            connection.close()
        server.close()

    threading.Thread(target=serve, daemon=True).start()
    return f"tcp://127.0.0.1:{server.getsockname()[1]}", done


@pytest.mark.parametrize("answer", [b"\xff" * 4096, None], ids=["junk", "silent"])
def test_a_scheduler_that_is_not_one_is_named_within_the_timeout(tmp_path, answer):
    """Run as a user runs it, in a process of its own: a client that never got an answer
    leaves distributed's threads waiting in the process that tried."""
    from conftest import synthetic_desks
    from test_evaluation import write_bundle

    bundle = write_bundle(tmp_path / "b.json", synthetic_desks(3, 1))
    address, done = _peer(answer)
    began = time.perf_counter()
    try:
        run = subprocess.run(
            [sys.executable, "-m", "pqsr", "evaluate", str(bundle), "--scheduler", address],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "PQSR_DASK_TIMEOUT": "2"},
        )
    finally:
        done.set()
    assert run.returncode == 2, run.stderr
    assert f"error: cannot talk to the Dask scheduler {address} within 2 s" in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1, run.stderr  # and no log of distributed
    assert time.perf_counter() - began < 60  # not a hang


def test_a_scheduler_without_workers_is_named(monkeypatch):
    from distributed import LocalCluster

    monkeypatch.setattr(parallel, "DASK_TIMEOUT", 1.0)
    with LocalCluster(n_workers=0, dashboard_address=None) as cluster:
        with pytest.raises(ValueError, match="has no workers \\(waited 1 s"):
            list(map_ordered(_double, [1, 2], _no_state, 1, scheduler=cluster.scheduler_address))


def test_results_come_in_order_serially_and_on_processes():
    items = list(range(20))
    assert list(map_ordered(_double, items, _no_state)) == [2 * i for i in items]
    assert list(map_ordered(_double, items, _no_state, workers=2)) == [2 * i for i in items]
