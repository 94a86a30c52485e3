"""Where independent jobs run: a Dask cluster (an embedded ``LocalCluster`` by default, or the
scheduler at an address), or this process."""

from __future__ import annotations

import contextlib
import logging
import os
from concurrent.futures import CancelledError

from biorob_ocp.common.compile import build_pending
from biorob_ocp.common.errors import ClusterLostError, ConfigError
from biorob_ocp.common.native import KEEP_FREED_MEMORY_ENVIRONMENT

SERIAL = "serial"


CONNECT_TIMEOUT = "10s"  # how long a scheduler address may take to answer
DASK_LOGS = ("distributed", "distributed.client", "distributed.core", "distributed.comm")


def held(value):
    """``value`` itself: submitted as a Dask task, an argument many tasks share, which the cluster
    computes again if the worker holding it is lost (scattered data is forgotten then:
    dask/distributed#3149, measured here as "cancelled for reason: already forgotten")."""
    return value


class Cluster:
    """A Dask client for as long as the ``with`` block: ``scheduler`` ``None`` (an embedded
    ``LocalCluster``, one single-threaded worker process per core), a Dask scheduler address, or
    ``"serial"`` (no client: this process). ``source``: the (file, field) that gave the address,
    named in the error when nothing answers there."""

    def __init__(self, scheduler: str | None = None, source: tuple[str, str] = ("--scheduler", "scheduler")):
        self.scheduler, self.source = scheduler, source
        self.client = self.cluster = None
        self._levels: dict[str, int] = {}  # the Dask logs' levels before a remote client silenced them

    def __enter__(self) -> Cluster:
        if self.scheduler == SERIAL:
            return self
        import dask
        from dask.distributed import Client, LocalCluster

        if self.scheduler is None:
            # the workers keep the memory their solvers free (native.keep_freed_memory), from their start
            environment = dask.config.get("distributed.nanny.pre-spawn-environ") | KEEP_FREED_MEMORY_ENVIRONMENT
            with dask.config.set({"distributed.nanny.pre-spawn-environ": environment}):
                self.cluster = LocalCluster(
                    n_workers=os.cpu_count() or 1,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",
                    silence_logs=50,
                )
            self.client = Client(self.cluster)
            return self
        # Dask's own log stays off the terminal, as the local cluster's does (silence_logs): a lost
        # scheduler is this package's one line, not the client's reconnect tracebacks
        self._levels = {name: logging.getLogger(name).level for name in DASK_LOGS}
        for name in DASK_LOGS:
            logging.getLogger(name).setLevel(logging.CRITICAL)
        try:
            self.client = Client(self.scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(
                *self.source,
                f"no Dask scheduler answers at {self.scheduler} ({type(exc).__name__})",
                "start one (dask scheduler; dask worker ADDRESS) or leave it out for a local cluster",
            ) from None
        return self

    @contextlib.contextmanager
    def kept(self):
        """Work on the cluster: a scheduler lost meanwhile (its futures cancelled, its connection
        closed) is one line (:class:`~biorob_ocp.common.errors.ClusterLostError`)."""
        try:
            yield
        except (CancelledError, OSError) as exc:
            if isinstance(exc, OSError) and not type(exc).__module__.startswith(("distributed", "tornado")):
                raise  # a task's own error
            text = str(exc)
            if "scheduler-connection-lost" not in text and self.client is not None and self.client.status == "running":
                raise  # the scheduler is still there: not this error (a lost worker's work, say)
            reason = text.split("reason: ", 1)[1].split(".")[0] if "reason: " in text else type(exc).__name__
            raise ClusterLostError(self.source[0], self.scheduler or "the local cluster", reason) from None

    def __exit__(self, exc_type, *exc) -> None:
        if self.client is not None:
            if exc_type is None:  # the workers' optimized libraries, before they close (compile.build_pending)
                try:
                    self.client.run(build_pending)
                except Exception:  # best effort: a worker gone; a later run builds what it left
                    pass
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        for name, level in self._levels.items():
            logging.getLogger(name).setLevel(level)
