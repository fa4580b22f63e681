"""How many threads the network and the heavy numeric work use (``--threads`` on the commands).

One setting, :func:`set_threads`, for everything that can run on several cores:

- the torch backend's intra-op threads, set around each forward pass and training step (and
  restored after, so other torch code in the process keeps its own setting);
- JAX: XLA reads its flags once, when jax is imported, so ``set_threads(1)`` before the JAX
  backend is first used adds ``--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1``
  to ``XLA_FLAGS`` (see :func:`jax_flags`); other counts, or a call after jax was imported,
  leave XLA's default (on the measured 2-core machine XLA ran the network on about one core
  either way);
- the kNN of the network inputs (``scipy.spatial.cKDTree.query(workers=...)``, see
  :func:`knn_workers`).

The default, ``"auto"``, is chosen so that a busy machine does not collapse: with OpenMP, a
two-thread torch step waits at every one of its hundreds of parallel regions for the thread
whose core another process holds (measured on a shared 2-core machine: one training step
0.34 s with one thread, 1.65 s with two). So ``auto`` is

- one network thread for inference (a 32768-point cloud's network pass is too short for a
  second thread to pay off reliably),
- for training, the cores other processes leave free (``os.getloadavg`` minus this process's
  own CPU use), re-read every :data:`RECHECK_SECONDS`; at least 1,
- the kNN on every core for clouds of :data:`KNN_PARALLEL_POINTS` points or more (its workers
  split the queries once, so a busy core slows it at most to the one-thread time), else one.
"""

from __future__ import annotations

import os
import time
from typing import Optional, Union

__all__ = ["AUTO", "set_threads", "get_threads", "parse_threads", "network_threads", "knn_workers",
           "jax_flags", "free_cores", "torch_threads"]

AUTO = "auto"
#: Clouds at least this big run the kNN query on every core under ``auto``.
KNN_PARALLEL_POINTS = 100_000
#: How often ``auto`` re-reads the load during training (seconds).
RECHECK_SECONDS = 30.0
_JAX_FLAGS_ONE = ("--xla_cpu_multi_thread_eigen=false", "intra_op_parallelism_threads=1")

_threads: Optional[int] = None  # None = auto
# The last auto decision, and this process's CPU / wall clocks when its own CPU use was last read
# (from import on: a training run's first decision already knows how busy the process itself is).
_auto_cache = {"t": -1e9, "n": 1, "cpu": time.process_time(), "wall": time.monotonic()}


def parse_threads(value: Union[str, int, None]) -> Optional[int]:
    """``"auto"`` / None -> None, else a positive int (what ``--threads`` accepts)."""
    if value is None or (isinstance(value, str) and value.strip().lower() == AUTO):
        return None
    if isinstance(value, bool):
        raise ValueError(f"threads must be 'auto' or a positive int, got {value!r}")
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"threads must be 'auto' or a positive int, got {value!r}") from None
    if n < 1 or (isinstance(value, float) and value != n):
        raise ValueError(f"threads must be 'auto' or a positive int, got {value!r}")
    return n


def set_threads(threads: Union[str, int, None] = AUTO) -> Optional[int]:
    """Use ``threads`` threads from now on (``"auto"``: see the module docstring); returns the
    parsed count (None for auto). Call it before the JAX backend is first used for its flags."""
    global _threads
    _threads = parse_threads(threads)
    if _threads == 1:
        jax_flags()
    return _threads


def get_threads() -> Optional[int]:
    """The explicit thread count, or None under ``auto``."""
    return _threads


def _cpu_count() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def free_cores() -> float:
    """Cores not used by other processes: the CPU count minus the 1-minute load average, less
    this process's own average CPU use since the previous call (the load counts it too)."""
    n = _cpu_count()
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # pragma: no cover - no load average
        return float(n)
    cpu, wall = time.process_time(), time.monotonic()
    c = _auto_cache
    own = max(0.0, (cpu - c["cpu"]) / (wall - c["wall"])) if wall > c["wall"] else 0.0
    c["cpu"], c["wall"] = cpu, wall
    return max(0.0, n - max(0.0, load - own))


def network_threads(training: bool = False) -> int:
    """Threads for a forward pass (``training=False``) or a training step."""
    if _threads is not None:
        return _threads
    if not training:
        return 1
    now = time.monotonic()
    if now - _auto_cache["t"] >= RECHECK_SECONDS:
        # 2 free cores on a 2-core machine -> 2; 1.5 (another process on half a core) -> 1.
        _auto_cache["n"] = max(1, min(_cpu_count(), int(free_cores() + 0.3)))
        _auto_cache["t"] = now
    return _auto_cache["n"]


def knn_workers(num_points: int) -> int:
    """``workers`` for ``cKDTree.query`` on ``num_points`` query points (-1 = every core)."""
    if _threads is not None:
        return _threads
    return -1 if num_points >= KNN_PARALLEL_POINTS else 1


def jax_flags() -> bool:
    """Add the one-thread XLA flags to ``XLA_FLAGS`` if jax is not imported yet (XLA reads them
    at import); True if they are in effect. Only for an explicit one-thread setting."""
    import sys

    if "jax" in sys.modules or "jaxlib" in sys.modules:
        flags = os.environ.get("XLA_FLAGS", "")
        return all(f.split("=")[0] in flags for f in _JAX_FLAGS_ONE)
    flags = os.environ.get("XLA_FLAGS", "").split()
    names = {f.split("=")[0] for f in flags}
    flags += [f for f in _JAX_FLAGS_ONE if f.split("=")[0] not in names]
    os.environ["XLA_FLAGS"] = " ".join(flags)
    return True


class torch_threads:
    """``with torch_threads(torch, n):`` run with ``n`` intra-op threads, then restore."""

    def __init__(self, torch, n: int) -> None:
        self.torch, self.n, self.prev = torch, int(n), None

    def __enter__(self):
        self.prev = self.torch.get_num_threads()
        if self.prev != self.n:
            self.torch.set_num_threads(self.n)
        return self

    def __exit__(self, *exc) -> None:
        if self.prev is not None and self.prev != self.n:
            self.torch.set_num_threads(self.prev)


def _threads_arg(text: str):
    import argparse

    try:
        parse_threads(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_threads_option(parser) -> None:
    """``--threads N|auto`` on a command (apply it with ``set_threads(args.threads)``)."""
    parser.add_argument(
        "--threads", type=_threads_arg, default=AUTO, metavar="N",
        help="threads for the network (torch; JAX only 1 or its default) and the kNN; default auto: one "
             "for inference, the cores other processes leave free for training, every core for the kNN "
             "of clouds of 100k+ points",
    )
