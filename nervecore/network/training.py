"""The training loop every backend shares: epochs, shuffled global batches over ranks, resuming
mid-epoch, learning-rate warm-up and the weight average (EMA). Mixed into :class:`Model`; a
backend supplies only the optimizer step (``_train_step`` at batch 1, ``_train_batch``)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Dict, Iterable, List, Optional

import numpy as np

from .weights import write_weights

__all__ = ["Training"]


class Training:
    """``fit`` and its bookkeeping, on the counters and hooks of :class:`~nervecore.network.Model`."""

    def _train_step(self, inputs, targets) -> Dict[str, float]:
        """One Adam step at batch 1 on a (NetworkInputs, Targets) pair -> dict of float losses."""
        raise NotImplementedError

    def fit(
        self,
        samples: Iterable,
        epochs: int = 1,
        shuffle: bool = True,
        progress: Optional[Callable[[int, int, Dict[str, float]], None]] = None,
        cache: bool = False,
        ema_decay: Optional[float] = None,
        batch_size: int = 1,
        rank: int = 0,
        world_size: int = 1,
        workers: int = 0,
    ) -> List[float]:
        """Train with Adam; returns the mean total loss of each epoch (over its steps).

        ``samples``: any iterable of objects with ``points`` (N, 3) and ``curves`` (polylines,
        same frame); a one-shot iterator is materialised when ``epochs > 1``. Sequences are
        shuffled per epoch with a generator seeded by (seed, epochs trained so far), so
        ``fit(s, 2)`` equals ``fit(s, 1); fit(s, 1)``. ``progress(step, total, losses)`` is
        called after every step (total: steps of the epoch, None when unknown). ``cache``
        keeps the prepared inputs in memory between epochs (kNN and GT encoding run once per
        shape). A ``samples.set_epoch(n)`` method, if any, is called before each epoch (n =
        epochs trained).

        Batches (:mod:`nervecore.sampler`): each step takes a global batch of ``batch_size *
        world_size`` samples of the epoch's order; this process (``rank`` of ``world_size``
        data-parallel ranks, whose gradients the backend sums, e.g. torch.distributed) trains
        on its slice. The loss of a step is the mean over the global batch of each sample's
        loss (the per-sample losses of batch 1); ``batch_size=1`` on one rank is exactly the
        batch-1 training. ``workers`` N > 0 prepares the inputs in N processes ahead of the
        network step (:mod:`nervecore.prefetch`; the same results for every N).

        Resumable mid-epoch: ``epoch_step`` counts the steps done in the current epoch (saved in
        checkpoints); an unfinished epoch continues with the rest of the same shuffled order
        (resume with the same global batch). ``ema_decay`` (e.g. 0.999) keeps ``self.ema``, an
        exponential moving average of the weights updated after every step (the first step
        starts it at the weights).
        """
        from ..prefetch import prepared as prepared_stream
        from ..sampler import check_batch, epoch_order, num_steps, step_indices

        if ema_decay is not None:
            if not 0.0 <= float(ema_decay) < 1.0:
                raise ValueError(f"ema_decay must lie in [0, 1), got {ema_decay!r}")
            self.ema_decay = float(ema_decay)
        if isinstance(epochs, bool) or not isinstance(epochs, (int, np.integer)) or epochs < 0:
            raise ValueError(f"epochs must be a non-negative int, got {epochs!r}")
        check_batch(batch_size, rank, world_size)
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 0:
            raise ValueError(f"workers must be an int >= 0, got {workers!r}")
        indexable = hasattr(samples, "__len__") and hasattr(samples, "__getitem__")
        if (world_size > 1 or workers) and not indexable:
            samples = list(samples)
            indexable = True
        if epochs > 1 and iter(samples) is samples:
            samples = list(samples)
            indexable = True
        prepared: Dict[int, tuple] = {}
        history = []
        for _ in range(int(epochs)):
            if hasattr(samples, "set_epoch"):  # e.g. nervecore.data.Dataset: per-epoch augmentation
                samples.set_epoch(self.epochs_trained)
            start = self.epoch_step
            if not indexable:
                if start:
                    raise ValueError("resuming mid-epoch needs an indexable training set (len and [])")
                losses = self._fit_stream(samples, batch_size, progress)
            else:
                n = len(samples)
                order = epoch_order(n, self.seed, self.epochs_trained, shuffle)
                total = num_steps(n, batch_size, world_size)
                steps = [step_indices(order, s, batch_size, rank, world_size) for s in range(start, total)]
                mine = [int(i) for idx, _ in steps for i in idx]
                need = [i for i in mine if not (cache and i in prepared)]
                stream = prepared_stream(samples, need, self.config, workers, epoch=self.epochs_trained,
                                         local=lambda i: self.prepare(samples[i]))
                losses = []
                try:
                    for step, (idx, count) in enumerate(steps, start):
                        batch = []
                        for i in (int(j) for j in idx):
                            if cache and i in prepared:
                                batch.append(prepared[i])
                                continue
                            j, item = next(stream)
                            assert j == i, (j, i)
                            if cache:
                                prepared[i] = item
                            batch.append(item)
                        parts = self._step(batch, count, world_size)
                        self.epoch_step = step + 1
                        losses.append(parts["loss"])
                        if progress is not None:
                            progress(step + 1, total, parts)
                finally:
                    stream.close()
            if not losses and not start:
                raise ValueError("fit got no training samples")
            self.epochs_trained += 1
            self.epoch_step = 0
            history.append(float(np.mean(losses)) if losses else float("nan"))
        return history

    def _fit_stream(self, samples: Iterable, batch_size: int, progress) -> List[float]:
        """One epoch over a one-shot iterable, in batches of ``batch_size`` (one rank)."""
        losses: List[float] = []
        batch: list = []
        step = 0

        def flush() -> None:
            nonlocal step
            parts = self._step(batch, len(batch), 1)
            step += 1
            self.epoch_step = step
            losses.append(parts["loss"])
            if progress is not None:
                progress(step, None, parts)
            batch.clear()

        for sample in samples:
            batch.append(self.prepare(sample))
            if len(batch) == batch_size:
                flush()
        if batch:
            flush()
        return losses

    def _step(self, batch: list, count: int, world_size: int) -> Dict[str, float]:
        """One optimizer step on this rank's ``batch`` of a global batch of ``count`` samples."""
        if world_size == 1 and count == 1 and len(batch) == 1:
            parts = self._train_step(*batch[0])  # batch 1: exactly the per-sample step
        else:
            parts = self._train_batch(batch, count, world_size)
        self.steps_trained += 1
        if self.ema_decay > 0:
            self._update_ema()
        return parts

    def _train_batch(self, batch: list, count: int, world_size: int) -> Dict[str, float]:
        """One Adam step on the gradient of ``sum(per-sample loss) / count`` over the global
        batch: this rank's ``batch`` of (NetworkInputs, Targets) pairs, summed over the
        ``world_size`` ranks by the backend. Returns the global batch's mean losses."""
        raise NotImplementedError(f"the {self.backend} backend trains at batch size 1 only")

    def lr_scale(self) -> float:
        """The learning rate of the next step as a fraction of ``config.learning_rate``: a linear
        ramp ``(steps_trained + 1) / warmup`` over the first ``warmup`` steps, then 1."""
        if self.warmup <= 0:
            return 1.0
        return min(1.0, (self.steps_trained + 1) / float(self.warmup))

    def _update_ema(self) -> None:
        w = self._get_weights()
        if self.ema is None:
            self.ema = {n: np.array(v, dtype=np.float32) for n, v in w.items()}
            return
        d = np.float32(self.ema_decay)
        for n, v in w.items():
            e = self.ema[n]
            e *= d
            e += (np.float32(1.0) - d) * np.asarray(v, dtype=np.float32)

    def save_ema(self, path: str | os.PathLike) -> Optional[Path]:
        """Write the weight average (see ``fit(ema_decay=...)``) as a weights file; None if none."""
        if self.ema is None:
            return None
        extra = {"backend": self.backend, "seed": self.seed, "epochs_trained": self.epochs_trained,
                 "steps_trained": self.steps_trained, "epoch_step": self.epoch_step, "ema_decay": self.ema_decay}
        return write_weights(path, self.config, self.ema, None, extra)
