"""The resumable batch stream: the same order with and without workers, and workers that outlast an epoch."""

import os

import pytest
import torch

from hoikit.train import Trainer
from hoikit.train.data import BatchStream

from .test_checkpoint import _state
from .toy import make_toy, toy_config


class CachingData(torch.utils.data.Dataset):
    """Reports, per item, whether this process had already computed it (the way rgbd_recon caches
    its shrink-wrapped object labels) and which process served it."""

    def __init__(self, n: int = 12):
        self.n, self.cache = n, set()

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        hit = i in self.cache
        self.cache.add(i)
        return {"i": torch.tensor(i), "hit": torch.tensor(hit), "pid": torch.tensor(os.getpid())}


def _epochs(stream: BatchStream, n: int) -> list[list[dict]]:
    out: list[list[dict]] = [[] for _ in range(n)]
    while True:
        start = stream.state()[0]
        batch, epoch = stream.next()
        if epoch >= n:
            return out
        assert epoch >= start
        out[epoch].append(batch)


@pytest.mark.parametrize("workers", [0, 1, 2])
def test_a_dataset_cache_outlasts_the_epoch(workers):
    stream = BatchStream(CachingData(), batch_size=4, seed=3, num_workers=workers)
    epochs = _epochs(stream, 3)
    assert [len(e) for e in epochs] == [3, 3, 3]
    # Every item is computed once per serving process; with one process per worker that lives for
    # the whole stream, the second and third epochs are all cache hits. (A loader re-created every
    # epoch starts fresh workers, and every item of every epoch misses.)
    later = torch.cat([b["hit"] for e in epochs[1:] for b in e])
    if workers <= 1:
        assert not torch.cat([b["hit"] for b in epochs[0]]).any()
        assert later.all()
    else:  # two workers each meet a sample for the first time at most once
        assert (~later).sum() <= 12
    pids = {int(p) for e in epochs for b in e for p in b["pid"]}
    assert len(pids) == max(1, workers) and (os.getpid() in pids) == (workers == 0)


def test_the_order_and_a_resume_position_do_not_depend_on_the_workers():
    def order(workers, seek=None):
        s = BatchStream(CachingData(), batch_size=4, seed=5, num_workers=workers)
        if seek is not None:
            s.seek(*seek)
        return [b["i"].tolist() for e in _epochs(s, 3) for b in e]

    ref = order(0)
    assert sorted(sum(ref[:3], [])) == list(range(12)) and ref[:3] != ref[3:6]  # each epoch a new permutation
    assert order(1) == ref and order(2) == ref
    # Resuming at epoch 1, batch 2 continues exactly where the straight stream was.
    assert order(2, (1, 2)) == ref[5:]
    assert order(0, (1, 2)) == ref[5:]


def test_resume_with_a_worker_is_bit_identical_to_a_straight_run(tmp_path):
    rich = dict(steps=5, schedule="cosine", warmup_steps=2, grad_clip=0.5, p_dropout=0.2, p_jitter=0.05,
                p_warmup=2, num_workers=1)
    straight = Trainer(toy_config(tmp_path / "a", **rich), make_toy)
    straight.fit()
    first = Trainer(toy_config(tmp_path / "b", **rich), make_toy)
    first.fit(stop_at=4)  # mid-epoch 1 (3 batches an epoch)
    resumed = Trainer(toy_config(tmp_path / "b", resume="last", **rich), make_toy)
    resumed.fit()
    a, b = _state(straight), _state(resumed)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    zero = Trainer(toy_config(tmp_path / "c", **{**rich, "num_workers": 0}), make_toy)
    zero.fit()
    z = _state(zero)
    assert all(torch.equal(a[k], z[k]) for k in a)
