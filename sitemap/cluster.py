"""Run one task a site on dask.distributed: a LocalCluster here, or an existing scheduler
(``--scheduler tcp://HOST:PORT``), with each site reported exactly once.

A worker that dies while it runs a site (killed for memory, a crash in native code,
a node lost) makes that task fail with ``KilledWorker``. The task is then submitted
once more, under a new key; a second death makes it a failed site. Results are
kept by site key, so a site is never lost and never counted twice. The scheduler
should not retry on its own (``distributed.scheduler.allowed-failures: 0``, as the
LocalCluster here is set up); :func:`scheduler_retries` reads what it does.
"""

from __future__ import annotations

import contextlib
import logging
import uuid
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from sitemap.errors import SitemapError

log = logging.getLogger(__name__)


def _quiet_dask() -> None:
    # distributed resets its loggers to INFO on import; a command wants only errors.
    if not logging.getLogger().isEnabledFor(logging.DEBUG):
        for name in ("distributed", "dask"):
            logging.getLogger(name).setLevel(logging.ERROR)


@contextlib.contextmanager
def local_cluster(workers: int) -> Iterator[Any]:
    """A Client on single-threaded worker processes on this machine (one site a core)."""
    import dask
    from distributed import Client, LocalCluster

    _quiet_dask()
    with (
        dask.config.set({"distributed.scheduler.allowed-failures": 0}),
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # a free port: runs side by side must not fight over 8787
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


@contextlib.contextmanager
def connect(scheduler: str, timeout_s: float = 30.0) -> Iterator[Any]:
    """A Client of the running scheduler at ``scheduler`` (tcp://HOST:PORT), or a one-line error."""
    from distributed import Client

    _quiet_dask()
    try:
        client = Client(scheduler, timeout=timeout_s)
    except (OSError, TimeoutError) as exc:
        raise SitemapError(f"cannot reach the dask scheduler ({type(exc).__name__}: {exc})", scheduler) from None
    except ValueError as exc:
        raise SitemapError(f"not a scheduler address ({exc})", scheduler) from None
    try:
        yield client
    finally:
        client.close()


@contextlib.contextmanager
def client_for(scheduler: str | None, workers: int) -> Iterator[Any]:
    """``connect(scheduler)`` when given, else a LocalCluster of ``workers`` processes."""
    if scheduler:
        with connect(scheduler) as client:
            yield client
    else:
        with local_cluster(workers) as client:
            yield client


def scheduler_retries(client: Any) -> int | None:
    """How often the scheduler itself re-runs a task whose worker died (its allowed-failures)."""
    try:
        return int(client.run_on_scheduler(_allowed_failures))
    except Exception:  # noqa: BLE001 - a scheduler may refuse run_on_scheduler; then unknown
        return None


def _allowed_failures(dask_scheduler: Any = None) -> int:
    return dask_scheduler.allowed_failures


def run_each(
    client: Any,
    jobs: Mapping[str, Any],
    fn: Callable[[Any], dict[str, Any]],
    on_done: Callable[[str, dict[str, Any]], None] | None = None,
    retries: int = 1,
    prefix: str = "site",
) -> dict[str, dict[str, Any]]:
    """``fn(job)`` for every job on the cluster; ``{site key: result}``, each key once.

    ``fn`` reports its own failures in the result. A task whose worker died is
    resubmitted up to ``retries`` times; after that, or for any other task error,
    the site's result is ``{"success": False, "error": ...}``. Every result gets
    ``attempts`` (tasks run for it).
    """
    from distributed import as_completed
    from distributed.core import CommClosedError

    try:
        from distributed import KilledWorker
    except ImportError:  # older distributed
        from distributed.scheduler import KilledWorker

    run = uuid.uuid4().hex[:8]
    attempts: dict[str, int] = {}
    owner: dict[str, str] = {}  # future key -> site key
    results: dict[str, dict[str, Any]] = {}

    def submit(site: str) -> Any:
        attempts[site] = attempts.get(site, 0) + 1
        fut = client.submit(fn, jobs[site], key=f"{prefix}-{site}-{run}-{attempts[site]}", pure=False)
        owner[fut.key] = site
        return fut

    pending = as_completed([submit(s) for s in jobs])
    for fut in pending:
        site = owner[fut.key]
        if site in results:  # a late duplicate (cannot happen with one key an attempt; kept as a guard)
            continue
        try:
            r = fut.result()
        except (KilledWorker, CommClosedError) as exc:
            if attempts[site] <= retries:
                log.warning(f"{site}: its worker died ({type(exc).__name__}); retrying")
                pending.add(submit(site))
                continue
            r = {"success": False, "error": f"worker died running it {attempts[site]} times ({type(exc).__name__})"}
        except Exception as exc:  # noqa: BLE001 - a task error is that site's failure, not the batch's
            r = {"success": False, "error": f"task error: {type(exc).__name__}: {exc}"}
        finally:
            fut.release()
        r["attempts"] = attempts[site]
        results[site] = r
        if on_done:
            on_done(site, r)
    return results
