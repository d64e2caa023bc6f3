"""A real dask.distributed cluster on 127.0.0.1: a `dask scheduler` and N `dask worker`
processes started with the dask CLI beside this Python, always torn down.

Shared by the scaling benchmark and the cluster tests, which must exercise separate OS
processes (a worker can be SIGKILLed like the OOM killer does), not a LocalCluster.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

DASK = Path(sys.executable).with_name("dask")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def dask_processes(
    n_workers: int, env: dict[str, str], log_dir: Path | None = None, worker_args: tuple[str, ...] = (), timeout_s: float = 120.0
) -> Iterator[str]:
    """Yield the scheduler's address once ``n_workers`` workers have registered.

    Each process runs in its own session so teardown signals exactly the process groups
    started here. Logs go to ``log_dir/{scheduler,worker<i>}.log`` when given.
    """
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []
    logs: list[IO[str]] = []

    def start(args: list[str], name: str) -> None:
        out: IO[str] | int = subprocess.DEVNULL
        if log_dir is not None:
            log = open(log_dir / f"{name}.log", "w")  # noqa: SIM115 - closed in the finally below
            logs.append(log)
            out = log
        procs.append(subprocess.Popen([str(DASK), *args], env=env, stdout=out, stderr=subprocess.STDOUT, cwd=log_dir, start_new_session=True))

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard", "--no-show"], "scheduler")
        for i in range(n_workers):
            start(["worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-dashboard", "--name", f"w{i}", *worker_args], f"worker{i}")
        deadline = time.monotonic() + timeout_s
        with Client(address, timeout=timeout_s) as client:
            while len(client.scheduler_info()["workers"]) < n_workers:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{n_workers} dask worker(s) did not register with {address} in {timeout_s:.0f} s")
                time.sleep(0.2)
        yield address
    finally:
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
        for log in logs:
            log.close()
