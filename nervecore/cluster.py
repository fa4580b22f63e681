"""Dask clusters for builds and batch extraction: one way to turn ``--scheduler`` into a client.

``--scheduler`` takes either ``local:N`` (start a :class:`distributed.LocalCluster` of N worker
processes on this machine, one thread each, torn down afterwards) or the address of a running
scheduler (``tcp://host:8786``, or anything :class:`distributed.Client` accepts). Dask is the
``[distributed]`` extra; it is imported only here and only when a scheduler is asked for.
"""
from __future__ import annotations

import contextlib
import os
import re
from typing import Iterator

__all__ = ["parse_scheduler", "dask_client"]

_LOCAL = re.compile(r"^local:(\d+)$")


def parse_scheduler(spec: str) -> tuple[str, int | str]:
    """``("local", N)`` for ``local:N`` (1 <= N <= 1024), else ``("address", spec)``.

    Raises ValueError with a one-line message for an empty spec or a bad worker count.
    """
    spec = (spec or "").strip()
    if not spec:
        raise ValueError("--scheduler: empty; give local:N or a scheduler address such as tcp://host:8786")
    m = _LOCAL.match(spec)
    if m:
        n = int(m.group(1))
        if not 1 <= n <= 1024:
            raise ValueError(f"--scheduler {spec}: the number of local workers must be 1-1024")
        return "local", n
    if spec.startswith("local"):
        raise ValueError(f"--scheduler {spec}: write local:N with N the number of workers, e.g. local:2")
    return "address", spec


# Thread-count variables Dask's nanny sets to 1 in every worker by default. A local worker gets
# the calling process's own values instead (unset stays unset): BLAS results depend on their
# thread count in the last bit, and a local cluster must write what one process writes.
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def _worker_environ(dask) -> dict:
    """Dask's pre-spawn environment of the workers with the thread variables of this process."""
    env = {k: v for k, v in dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {}).items()
           if k not in _THREAD_VARS}
    env.update({k: os.environ[k] for k in _THREAD_VARS if k in os.environ})
    return env


@contextlib.contextmanager
def dask_client(spec: str) -> Iterator["object"]:
    """A ``distributed.Client`` for ``spec`` (see :func:`parse_scheduler`), closed on exit.

    ``local:N`` starts N single-threaded worker processes without the dashboard (with this
    process's BLAS / OpenMP thread variables, not Dask's 1: :func:`_worker_environ`); the cluster is
    closed with the client. Raises ImportError naming the extra when Dask is missing.
    """
    kind, value = parse_scheduler(spec)
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("--scheduler needs Dask: pip install 'nervecore[distributed]'") from exc
    if kind == "local":
        import dask

        with dask.config.set({"distributed.nanny.pre-spawn-environ": _worker_environ(dask)}):
            cluster = LocalCluster(n_workers=int(value), threads_per_worker=1, processes=True,
                                   dashboard_address=None)
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
    else:
        with Client(str(value)) as client:
            yield client
