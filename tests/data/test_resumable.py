"""The resumable training loader: per-epoch seeded order, position and RNG state across a restart."""

from __future__ import annotations

import random

import lightning as L
import numpy as np
import torch
from torch.utils.data import TensorDataset

from evo_toolkit.data.resumable import EpochShuffleSampler, ResumableDataLoader, rng_state, set_rng_state


def _ds(n: int = 10) -> TensorDataset:
    return TensorDataset(torch.arange(n))


def _epoch(loader, epoch: int) -> list[int]:
    loader.epoch_sampler.set_epoch(epoch)
    return [int(v) for (b,) in loader for v in b]


class TestSampler:
    def test_order_is_a_function_of_seed_and_epoch(self):
        s = EpochShuffleSampler(50, seed=3)
        p0, p1 = s.permutation(0), s.permutation(1)
        assert sorted(p0.tolist()) == list(range(50)) and not torch.equal(p0, p1)
        torch.manual_seed(123)  # the global RNG plays no part
        assert torch.equal(EpochShuffleSampler(50, seed=3).permutation(0), p0)
        assert not torch.equal(EpochShuffleSampler(50, seed=4).permutation(0), p0)

    def test_start_at_applies_once(self):
        s = EpochShuffleSampler(6, seed=0)
        full = list(s)
        s.start_at(4)
        assert list(s) == full[4:] and list(s) == full


class TestLoader:
    def test_resume_mid_epoch_yields_the_rest(self):
        a = ResumableDataLoader(_ds(), batch_size=3, seed=1)
        it = iter((a.epoch_sampler.set_epoch(2), a)[1])
        first = [next(it) for _ in range(2)]
        state = a.state_dict()
        assert (state["epoch"], state["batches_trained"]) == (2, 2)
        rest_uninterrupted = [int(v) for (b,) in it for v in b]
        b = ResumableDataLoader(_ds(), batch_size=3, seed=1)  # a new process
        b.load_state_dict(state)
        b.epoch_sampler.set_epoch(2)  # what Lightning does before the epoch (after the iterator exists)
        rest = [int(v) for (bb,) in b for v in bb]
        assert rest == rest_uninterrupted
        assert sorted([int(v) for (x,) in first for v in x] + rest) == list(range(10))
        assert _epoch(b, 3) == _epoch(a, 3)  # later epochs: full and identical

    def test_end_of_epoch_state_starts_the_next_epoch_whole(self):
        a = ResumableDataLoader(_ds(), batch_size=3, seed=1)
        everything = _epoch(a, 0)
        state = a.state_dict()
        assert (state["epoch"], state["batches_trained"]) == (0, 4)
        b = ResumableDataLoader(_ds(), batch_size=3, seed=1)
        b.load_state_dict(state)
        assert _epoch(b, 1) == _epoch(a, 1) and len(everything) == 10

    def test_rng_restored_before_the_first_resumed_batch(self):
        a = ResumableDataLoader(_ds(), batch_size=5, seed=0)
        it = iter(a)
        next(it)
        saved = a.state_dict()
        expected = torch.rand(3)
        torch.manual_seed(999)
        b = ResumableDataLoader(_ds(), batch_size=5, seed=0)
        b.load_state_dict(saved)
        next(iter(b))
        assert torch.equal(torch.rand(3), expected)

    def test_global_rng_untouched_by_iteration(self):
        torch.manual_seed(0)
        before = torch.get_rng_state()
        _epoch(ResumableDataLoader(_ds(), batch_size=2, seed=0), 0)
        assert torch.equal(torch.get_rng_state(), before)


def test_rng_state_roundtrip_all_generators():
    s = rng_state()
    want = (torch.rand(2), np.random.rand(2), random.random())
    torch.rand(5), np.random.rand(5), random.random()
    set_rng_state(s)
    got = (torch.rand(2), np.random.rand(2), random.random())
    assert torch.equal(got[0], want[0]) and np.array_equal(got[1], want[1]) and got[2] == want[2]
    # only tensors, ints, floats, strings and lists: loadable with weights_only=True
    import io

    buf = io.BytesIO()
    torch.save(s, buf)
    buf.seek(0)
    torch.load(buf, weights_only=True)


class _Toy(L.LightningModule):
    def __init__(self) -> None:
        super().__init__()
        self.lin = torch.nn.Linear(1, 1)
        self.drop = torch.nn.Dropout(0.5)

    def training_step(self, batch, batch_idx):
        (x,) = batch
        return (self.drop(self.lin(x.float()[:, None])) ** 2).mean()

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.01)


class _Crash(Exception):
    pass


class _Stop(L.Callback):
    def __init__(self, step: int) -> None:
        self.step = step

    def on_train_batch_end(self, trainer, *args) -> None:
        if trainer.global_step == self.step:
            raise _Crash  # an interruption after a checkpoint, in-process


def test_lightning_mid_epoch_resume_is_exact(tmp_path):
    """In-process: Lightning's own loader-state path (fit_loop ``combined_loader``) with dropout."""

    def run(root, callbacks=(), ckpt=None):
        L.seed_everything(0)
        model = _Toy()
        ckpt_cb = L.pytorch.callbacks.ModelCheckpoint(dirpath=root, filename="last", every_n_train_steps=1)
        trainer = L.Trainer(max_epochs=2, logger=False, enable_progress_bar=False, enable_model_summary=False,
                            callbacks=[*callbacks, ckpt_cb], accelerator="cpu")  # fmt: skip
        loader = ResumableDataLoader(_ds(12), batch_size=2, seed=0)
        try:
            trainer.fit(model, loader, ckpt_path=ckpt)
        except _Crash:
            pass
        return model

    ref = run(tmp_path / "a")
    run(tmp_path / "b", callbacks=[_Stop(8)])  # epoch 1, 2 of its 6 batches done
    resumed = run(tmp_path / "b", ckpt=tmp_path / "b" / "last.ckpt")
    for (k, v), w in zip(ref.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(v, w), k


def test_lightning_ddp_recreation_keeps_shuffling_and_resumes():
    """Under DDP Lightning re-creates the loader with a DistributedSampler (shuffle=True: our sampler is
    a RandomSampler); the trained batches are then skipped by drawing them."""
    from lightning.pytorch.utilities.data import _is_dataloader_shuffled, _update_dataloader
    from torch.utils.data.distributed import DistributedSampler

    a = ResumableDataLoader(_ds(12), batch_size=2, seed=5)
    assert _is_dataloader_shuffled(a)
    ddp = _update_dataloader(a, DistributedSampler(a.dataset, num_replicas=2, rank=0, shuffle=True, seed=5))
    assert isinstance(ddp, ResumableDataLoader) and isinstance(ddp.sampler, DistributedSampler)
    ddp.sampler.set_epoch(1)
    it = iter(ddp)
    next(it)
    state = ddp.state_dict()
    rest = [int(v) for (b,) in it for v in b]
    again = _update_dataloader(a, DistributedSampler(a.dataset, num_replicas=2, rank=0, shuffle=True, seed=5))
    again.load_state_dict(state)
    assert [int(v) for (b,) in again for v in b] == rest and len(rest) == 4
