"""Which samples each training step sees: one global order per epoch, cut into global batches,
each global batch split among the ranks (the distributed sampler of ``Model.fit``).

The order of epoch ``e`` is ``default_rng([seed, e]).permutation(n)`` (the order batch-1
training always used). Step ``s`` takes the global batch ``order[s*G : (s+1)*G]`` with
``G = batch_size * world_size``; rank ``q`` reads its slice ``[q*b : (q+1)*b]`` of it
(``b = batch_size``), so every rank reads its own shard of the data, the shards of one epoch
are disjoint and cover the set once, and the global batches do not depend on how many ranks
share them (``world_size`` ranks at batch ``b`` see exactly the batches one process at batch
``world_size * b`` sees). The last global batch may be short; a rank may then get fewer
samples, or none (it still takes part in the gradient sum).
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

__all__ = ["epoch_order", "num_steps", "step_indices", "check_batch"]


def check_batch(batch_size: int, rank: int = 0, world_size: int = 1) -> None:
    """ValueError unless ``batch_size >= 1`` and ``0 <= rank < world_size``."""
    for name, v, lo in (("batch_size", batch_size, 1), ("world_size", world_size, 1), ("rank", rank, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
    if rank >= world_size:
        raise ValueError(f"rank {rank} must be below world_size {world_size}")


def epoch_order(n: int, seed: int, epoch: int, shuffle: bool = True) -> np.ndarray:
    """(n,) int64 sample indices of epoch ``epoch``: shuffled from (seed, epoch), or 0..n-1."""
    if not shuffle:
        return np.arange(n, dtype=np.int64)
    return np.random.default_rng([int(seed), int(epoch)]).permutation(n).astype(np.int64)


def num_steps(n: int, batch_size: int = 1, world_size: int = 1) -> int:
    """Steps of one epoch over ``n`` samples at global batch ``batch_size * world_size``."""
    return math.ceil(n / (batch_size * world_size))


def step_indices(order: np.ndarray, step: int, batch_size: int = 1, rank: int = 0, world_size: int = 1,
                 ) -> tuple[np.ndarray, int]:
    """(this rank's sample indices of ``step``, the size of the step's global batch)."""
    g = batch_size * world_size
    glob = order[step * g: (step + 1) * g]
    return glob[rank * batch_size: (rank + 1) * batch_size], len(glob)


def rank_order(order: np.ndarray, batch_size: int, rank: int, world_size: int, start: int = 0,
               steps: Optional[int] = None):
    """Yield ``(step, indices, global_count)`` for the steps ``start ..`` of an epoch."""
    total = num_steps(len(order), batch_size, world_size) if steps is None else steps
    for s in range(start, total):
        idx, count = step_indices(order, s, batch_size, rank, world_size)
        yield s, idx, count
