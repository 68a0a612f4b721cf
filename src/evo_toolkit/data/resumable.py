"""Exact mid-epoch resumption: a training DataLoader whose order and position survive a restart.

What Lightning 2.x does on ``fit(ckpt_path=...)`` with a checkpoint written in the middle of an epoch
(``ModelCheckpoint(every_n_train_steps=...)``): it restores the weights, optimiser, schedulers and loop
counters, but a plain ``DataLoader`` starts the epoch again with a *new* shuffle (``RandomSampler``
seeds itself from the global torch RNG) and no skipping, and the global RNGs are not restored, so the
resumed run trains on other batches than an uninterrupted one would have. Lightning does save and
restore the ``state_dict`` of a loader that has one (``fit_loop.state_dict()["combined_loader"]``,
loaded before the resumed epoch's first ``iter()``), which is the hook used here:

- :class:`EpochShuffleSampler`: the permutation of epoch ``e`` is a function of ``(seed, e)`` only
  (Lightning calls ``set_epoch`` before every epoch), so the order never depends on the global RNG;
- :class:`ResumableDataLoader`: counts the batches it handed out in this epoch; its ``state_dict``
  is the epoch, that count (Lightning's training fetcher does not pre-fetch from a loader that has a
  length, so a handed-out batch is a trained one when ``ModelCheckpoint`` saves in
  ``on_train_batch_end``) and the global RNG states (torch, numpy, python: :func:`rng_state`). After
  ``load_state_dict`` the next iteration restores the RNGs and starts at the first untrained batch
  (indices are skipped in the sampler, no sample is loaded for nothing). The iterator's base seed
  (worker seeds) comes from its own generator, seeded per epoch, not from the global RNG.

As batches are fetched one at a time between training steps, random numbers drawn by the training
step (dropout) and by augmentations in the main process (``num_workers=0``) continue exactly where
they stopped. With worker processes, a random augmentation depends on which worker loads a sample,
which shifts after a resume: exact only without random augmentation.

Lightning 2.6 hands a loader its saved state only if the loader did not exist yet when the checkpoint
was restored, but a ``configure_optimizers`` that reads ``trainer.estimated_stepping_batches`` (our
schedulers do) builds the training loader *before* the restore, so the state would be dropped
silently. The data modules (``evo_toolkit.data.datamodules``) therefore also carry the loader state in
their own ``state_dict``, keep it in ``load_state_dict`` until the training loader exists, and hand it
over then.
"""

from __future__ import annotations

import random
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, RandomSampler, Sampler

__all__ = ["EpochShuffleSampler", "ResumableDataLoader", "rng_state", "set_rng_state"]


def _epoch_seed(seed: int, epoch: int, stream: int) -> int:
    """A 63-bit seed derived from ``(seed, epoch, stream)`` (numpy's SeedSequence hashing)."""
    return int(
        np.random.SeedSequence([int(seed), int(epoch), int(stream)]).generate_state(1, np.uint64)[0] >> 1
    )


class EpochShuffleSampler(RandomSampler):
    """A random permutation per epoch, a pure function of ``(seed, epoch)``, with an optional start offset.

    A ``RandomSampler`` for Lightning (which then knows the loader shuffles: under DDP it puts a
    shuffling ``DistributedSampler`` in its place, deterministic per epoch as well).

    Args:
        num_samples: dataset length.
        seed: base seed of every epoch's permutation.
    """

    def __init__(self, num_samples: int, seed: int = 0) -> None:
        super().__init__(range(int(num_samples)))
        self.n = int(num_samples)
        self.seed = int(seed)
        self.epoch = 0
        self._start = 0

    def set_epoch(self, epoch: int) -> None:
        """Select epoch ``epoch``'s permutation (Lightning calls this before every training epoch)."""
        self.epoch = int(epoch)

    def start_at(self, index: int) -> None:
        """Begin the *next* iteration at position ``index`` of the permutation (then back to 0)."""
        self._start = int(index)

    def permutation(self, epoch: int | None = None) -> torch.Tensor:
        """The ``(num_samples,)`` int64 permutation of ``epoch`` (default: the current one)."""
        e = self.epoch if epoch is None else int(epoch)
        g = torch.Generator().manual_seed(_epoch_seed(self.seed, e, 0))
        return torch.randperm(self.n, generator=g)

    def __iter__(self) -> Iterator[int]:
        start, self._start = self._start, 0
        yield from self.permutation()[start:].tolist()

    def __len__(self) -> int:
        return self.n


class ResumableDataLoader(DataLoader):
    """A shuffling training loader that Lightning can stop and resume mid-epoch at the same batch.

    Args:
        dataset: the training dataset.
        batch_size: samples per batch.
        seed: shuffle seed (epoch ``e`` uses the permutation of ``(seed, e)``).
        drop_last: drop a last incomplete batch.
        sampler: leave out (an :class:`EpochShuffleSampler` is made). Lightning passes one when it
            re-creates the loader with a ``DistributedSampler`` (DDP); resuming then skips the trained
            batches by drawing them (their samples are loaded and dropped).
        shuffle: leave out (only ``None``/``False`` are accepted, as Lightning passes with ``sampler``).
        **kwargs: the other ``DataLoader`` arguments (``num_workers``, ``collate_fn``, ...); not
            ``batch_sampler``.
    """

    def __init__(
        self,
        dataset: Dataset,
        batch_size: int = 1,
        seed: int = 0,
        drop_last: bool = False,
        sampler: Sampler | None = None,
        shuffle: bool | None = None,
        **kwargs: Any,
    ) -> None:
        if shuffle or kwargs.get("batch_sampler") is not None:
            raise ValueError(
                "ResumableDataLoader shuffles through its sampler: pass neither shuffle nor batch_sampler"
            )
        kwargs.pop("batch_sampler", None)
        if sampler is None:
            sampler = EpochShuffleSampler(len(dataset), seed)  # type: ignore[arg-type]
        kwargs.setdefault("generator", torch.Generator().manual_seed(int(seed)))
        super().__init__(dataset, batch_size=batch_size, sampler=sampler, drop_last=drop_last, **kwargs)
        self.seed = int(seed)  # Lightning re-creates the loader from its attributes
        self.epoch_sampler = sampler if isinstance(sampler, EpochShuffleSampler) else None
        self._handed_out = 0
        self._resume_batches = 0
        self._resume_epoch = -1
        self._resume_rng: dict[str, Any] | None = None

    @property
    def epoch(self) -> int:
        """The sampler's epoch (what Lightning last set)."""
        return int(getattr(self.sampler, "epoch", 0))

    def __iter__(self) -> Iterator[Any]:  # type: ignore[override]
        # Lightning creates the epoch's iterator before it loads the loader state and sets the sampler
        # epoch; both are read lazily, when the first batch is asked for.
        return self._counting()

    def _counting(self) -> Iterator[Any]:
        if self._resume_rng is not None:  # right before the first resumed batch is drawn and trained
            set_rng_state(self._resume_rng)
            self._resume_rng = None
        # a checkpoint from the end of an epoch resumes at the start of the next one: nothing to skip
        same_epoch = self.epoch == self._resume_epoch and self._resume_batches < len(self)
        skip = self._resume_batches if same_epoch else 0
        self._resume_batches, self._resume_epoch = 0, -1
        if self.epoch_sampler is not None:
            self.epoch_sampler.start_at(skip * int(self.batch_size or 1))
        if self.generator is not None:  # worker seeds: a function of (seed, epoch), not of the history
            self.generator.manual_seed(_epoch_seed(self.seed, self.epoch, 1))
        it = DataLoader.__iter__(self)
        if self.epoch_sampler is None:  # a foreign sampler (DDP): draw the trained batches and drop them
            for _ in range(skip):
                next(it)
        self._handed_out = skip
        for batch in it:
            self._handed_out += 1
            yield batch

    def state_dict(self) -> dict[str, Any]:
        """``{"epoch", "batches_trained", "rng"}``: where a resumed run starts and the global RNG states."""
        return {"epoch": self.epoch, "batches_trained": self._handed_out, "rng": rng_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Make the next iteration (of epoch ``state["epoch"]``) start after the trained batches.

        With ``state["rng"]`` (what :func:`rng_state` returned at checkpoint time), the global RNGs are
        restored when that iteration starts, right before its first batch.
        """
        if hasattr(self.sampler, "set_epoch"):
            self.sampler.set_epoch(int(state["epoch"]))
        self._resume_epoch = int(state["epoch"])
        self._resume_batches = int(state["batches_trained"])
        if state.get("rng") is not None:
            self._resume_rng = state["rng"]


def rng_state() -> dict[str, Any]:
    """The global RNG states: torch CPU (and CUDA when initialised), numpy's legacy global, python's.

    Stored as tensors, ints and lists only, so checkpoints stay loadable with ``weights_only=True``.
    """
    name, keys, pos, has_gauss, gauss = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    out: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": [
            str(name),
            torch.from_numpy(np.asarray(keys, dtype=np.int64)),
            int(pos),
            int(has_gauss),
            float(gauss),
        ],  # fmt: skip
        "python": [int(version), list(internal), gauss_next],
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned (a missing entry is left alone)."""
    if "torch" in state:
        torch.set_rng_state(state["torch"])
    if "numpy" in state:
        name, keys, pos, has_gauss, gauss = state["numpy"]
        np.random.set_state((name, np.asarray(keys, dtype=np.int64).astype(np.uint32), pos, has_gauss, gauss))
    if "python" in state:
        version, internal, gauss_next = state["python"]
        random.setstate((version, tuple(internal), gauss_next))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
