"""Where a study runs: a ``dask.distributed`` client on a local cluster or on a given scheduler.

By default a :class:`distributed.LocalCluster` of worker *processes* (one thread each: the work is
numpy on small matrices, which holds the GIL between calls) listening on 127.0.0.1 only, with no
dashboard (the scheduler's health and metrics endpoint takes a free port of 127.0.0.1).
``scheduler="tcp://host:port"`` connects to a running cluster instead; its workers need the
project installed (they import :mod:`flexhinge_robustness`).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator

__all__ = ["DEFAULT_WORKERS", "study_client"]

DEFAULT_WORKERS = 2
"""Workers of the default local cluster (this machine's core count)."""

CONNECT_TIMEOUT_S = 10
"""How long to try to reach a given scheduler before giving up (s)."""


@contextlib.contextmanager
def study_client(scheduler: str | None = None, workers: int = DEFAULT_WORKERS) -> Iterator:
    """A ``distributed.Client``, closed (with its local cluster) on exit.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:port``); default: start a local cluster.
    workers : int
        Worker processes of the local cluster (ignored with ``scheduler``).

    Yields
    ------
    distributed.Client
        The client.
    """
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler, timeout=CONNECT_TIMEOUT_S) as client:
            yield client
        return
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            worker_dashboard_address=None,
            # the scheduler's own HTTP endpoint (health, metrics): a free port of 127.0.0.1
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
            # a loaded machine makes the nannies warn that a worker took > 4 s to stop
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client
