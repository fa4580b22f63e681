"""Input preparation (loading, augmentation, kNN, pooling indices, GT encoding) in worker
processes, ahead of the network step (``Model.fit(workers=N)``, ``nervecore train --workers N``).

:func:`prepared` yields the prepared ``(NetworkInputs, Targets)`` of the given sample indices
in their order, whatever the number of workers: preparation is a pure function of (sample,
epoch, config) (augmentation is seeded per item from (seed, epoch, index)), so the results,
and the training run, do not depend on how many workers compute them. Workers are spawned
processes (no fork of a threaded framework), each given the sample sequence and the config
once; up to ``prefetch`` items are in flight ahead of the consumer.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import multiprocessing
from typing import Any, Callable, Iterable, Iterator, Optional, Sequence, Tuple

__all__ = ["prepared", "prepare_sample"]

_STATE: dict = {}  # per worker process: the sample sequence and the config (set by _init)


def prepare_sample(sample, config) -> tuple:
    """(NetworkInputs, Targets) of an object with ``points`` and ``curves`` (input frame); a
    :class:`~nervecore.network.PreparedSample` passes through."""
    from .network import PreparedSample, prepare_inputs, prepare_targets

    if isinstance(sample, PreparedSample):
        if sample.inputs.resolution != config.resolution:
            raise ValueError(f"prepared sample has resolution {sample.inputs.resolution}, the model {config.resolution}")
        return sample.inputs, sample.targets
    for attr in ("points", "curves"):
        if not hasattr(sample, attr):
            raise ValueError(f"training samples need .points and .curves; got a {type(sample).__name__} without .{attr}")
    inputs = prepare_inputs(sample.points, config)
    return inputs, prepare_targets(sample.curves, inputs.transform, config.resolution)


def _init(samples, config) -> None:
    from .threads import set_threads

    set_threads(1)  # one core per worker
    _STATE["samples"], _STATE["config"] = samples, config


def _job(index: int, epoch: Optional[int]) -> tuple:
    samples = _STATE["samples"]
    if epoch is not None and hasattr(samples, "set_epoch"):
        samples.set_epoch(epoch)
    return prepare_sample(samples[index], _STATE["config"])


def prepared(samples: Sequence, indices: Iterable[int], config, workers: int = 0, epoch: Optional[int] = None,
             prefetch: Optional[int] = None, local: Optional[Callable[[int], tuple]] = None) -> Iterator[tuple]:
    """``(index, (inputs, targets))`` for each of ``indices``, in order.

    ``workers`` 0: in this process, with ``local(index)`` (default: prepare ``samples[index]``).
    ``workers`` N >= 1: N spawned processes, ``prefetch`` (default 2 N) items ahead; ``samples``
    must pickle (a :class:`~nervecore.data.Dataset` does). ``epoch`` is passed to the workers'
    ``samples.set_epoch`` before each item.
    """
    if local is None:
        local = lambda i: prepare_sample(samples[i], config)  # noqa: E731
    if not workers:
        for i in indices:
            yield i, local(int(i))
        return
    ahead = max(1, int(prefetch or 2 * workers))
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(int(workers), mp_context=ctx, initializer=_init, initargs=(samples, config)) as pool:
        queue: "collections.deque[Tuple[int, Any]]" = collections.deque()
        it = iter(indices)
        try:
            for i in it:
                queue.append((int(i), pool.submit(_job, int(i), epoch)))
                if len(queue) >= ahead:
                    j, fut = queue.popleft()
                    yield j, fut.result()
            while queue:
                j, fut = queue.popleft()
                yield j, fut.result()
        finally:
            for _, fut in queue:
                fut.cancel()
