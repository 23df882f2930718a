"""Local Dask clusters for campaigns and tuning: started so that an interrupt always lands.

Ctrl-C in a terminal goes to the whole process group.  The worker processes are started inside
:func:`ehss._signals.deferred`, so they inherit a blocked SIGINT and never take it (no
"Process Dask Worker process (from Nanny): Traceback ... KeyboardInterrupt" on the screen), and
a Ctrl-C that arrives while they start is raised in this process as soon as they are up (it
used to be ignored for that time, and lost).  Dask's loggers are silenced below ERROR, and
during a shutdown after an interrupt below CRITICAL.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from typing import Any

from .. import _signals

__all__ = ["close", "local_cluster", "quiet_dask"]


def local_cluster(n_workers: int) -> tuple[Any, Any]:
    """A LocalCluster of ``n_workers`` single-threaded worker processes and its client, with
    every worker connected."""
    from dask.distributed import Client, LocalCluster

    _signals.start_resource_tracker()
    cluster = client = None
    try:
        with _signals.deferred(), warnings.catch_warnings():
            # the scheduler's HTTP server falls back to a free port when another Dask cluster
            # holds 8787 (no dashboard is served here): not the user's concern
            warnings.filterwarnings("ignore", message=".*[Pp]ort .* is already in use")
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
            client.wait_for_workers(n_workers)
    except BaseException:
        quiet_dask()
        close(client, cluster)
        raise
    return cluster, client


def quiet_dask() -> None:
    """Silence distributed's loggers (while shutting down after an interrupt or an error)."""
    for name in list(logging.root.manager.loggerDict):
        if name.startswith(("distributed", "tornado", "asyncio")):
            logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def close(client: Any, cluster: Any) -> None:
    """Close the client and, if this process started it, the cluster (its workers may log
    heartbeat errors while it shuts down: they are silenced first)."""
    if cluster is not None and client is not None:
        with contextlib.suppress(Exception):
            client.run(quiet_dask)
    if client is not None:
        with contextlib.suppress(Exception):
            client.close()
    if cluster is not None:
        with contextlib.suppress(Exception):
            cluster.close()
