"""Cost of the shared training loop on the CPU.

    .venv/bin/python benchmarks/bm_train.py [--chunk 100] [--chunks 40] [--ddp-steps 40]
    .venv/bin/python benchmarks/bm_train.py --loader [--loader-data DIR] [--samples 96] [--workers 2] [--epochs 3]

1. Overhead per step of ``hoikit.train.Trainer`` over a bare PyTorch loop (DataLoader, AdamW,
   zero_grad, forward, MSE, backward, step; no logging) on toy regression MLPs of four sizes. The
   trainer runs with its defaults (fp32, a JSONL record every step, the loss sync and non-finite
   check, the phase and LR-schedule bookkeeping) minus the progress bar. The two loops run in
   alternating chunks of steps in one process, so both see the same machine noise; the table
   gives the medians over chunks and the median of the paired per-chunk ratios. Trainer
   start-up (construction + first step) and one checkpoint write are timed on their own.
2. DDP scaling: samples/s of a larger MLP with the same global batch in 1 process (1 and 2
   intra-op threads) and in 2 gloo processes on 127.0.0.1 with 1 thread each, next to the
   machine's ceiling: 2 independent processes, half the batch each, no communication.
3. ``--loader`` (only this): data loading per epoch with worker processes, on a dataset that caches
   per-sample work: rgbd_recon's training set, whose ``__getitem__`` shrink-wraps the object
   template once per sample and keeps the result. ``BatchStream`` keeps its workers for the whole
   run; the baseline re-creates the loader (and so its workers and their caches) every epoch, as
   ``BatchStream`` did before 2026-12-23. Without ``--loader-data`` it first generates ``--samples``
   frames of the ``rgbd`` preset (128x128, seed 0) in a temporary folder.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
import torch.multiprocessing as mp
from torch import nn

from hoikit.train import TrainConfig, Trainer


class Data(torch.utils.data.Dataset):
    def __init__(self, n: int, dim: int):
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(n, dim, generator=g)
        self.y = torch.sin(self.x.sum(1, keepdim=True))

    def __len__(self):
        return len(self.x)

    def __getitem__(self, i):
        return {"x": self.x[i], "y": self.y[i]}


def mlp(dim: int, width: int) -> nn.Module:
    return nn.Sequential(nn.Linear(dim, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(), nn.Linear(width, 1))


class Toy:
    """The benchmark's pipeline: one MLP, one optimiser, one loss."""

    def __init__(self, dim: int, width: int, n: int):
        self.net, self.data = mlp(dim, width), Data(n, dim)

    def modules(self):
        return {"net": self.net}

    def optimizers(self):
        return {"main": self.net.parameters()}

    def train_dataset(self):
        return self.data

    def training_step(self, batch, ctx):
        return {"mse": torch.mean((self.net(batch["x"]) - batch["y"]) ** 2)}


def bare_loop(dim: int, width: int, n: int, batch: int):
    """The plain loop as a generator: ``send(k)`` runs ``k`` steps and yields their seconds."""
    torch.manual_seed(0)
    net, data = mlp(dim, width), Data(n, dim)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=0.0)
    loader = torch.utils.data.DataLoader(data, batch_size=batch, shuffle=True, drop_last=True)
    it, k, dt = iter(loader), 0, 0.0
    while True:
        k = yield dt
        t0 = time.perf_counter()
        done = 0
        while done < k:
            try:
                b = next(it)
            except StopIteration:
                it = iter(loader)
                continue
            opt.zero_grad(set_to_none=True)
            loss = torch.mean((net(b["x"]) - b["y"]) ** 2)
            loss.backward()
            opt.step()
            done += 1
        dt = time.perf_counter() - t0


def overhead(name: str, dim: int, width: int, batch: int, chunk: int, chunks: int) -> None:
    """Alternate chunks of ``chunk`` steps of the bare loop and of ``Trainer.fit``; medians over chunk pairs."""
    n = 4096
    with tempfile.TemporaryDirectory() as d:
        cfg = TrainConfig(steps=chunk * (chunks + 2), batch_size=batch, device="cpu", progress=False, out_dir=d)
        t0 = time.perf_counter()
        tr = Trainer(cfg, lambda c: Toy(dim, width, n))
        save = tr.save_checkpoint
        tr.save_checkpoint = lambda *a, **k: None  # timed on its own below
        tr.fit(stop_at=1)
        start = time.perf_counter() - t0
        bare = bare_loop(dim, width, n, batch)
        next(bare)
        bare.send(chunk), tr.fit(stop_at=chunk)  # warm-up
        b_t, o_t = [], []
        for i in range(chunks):
            b_t.append(bare.send(chunk) / chunk)
            t0 = time.perf_counter()
            tr.fit(stop_at=tr.step + chunk)
            o_t.append((time.perf_counter() - t0) / chunk)
        t1 = time.perf_counter()
        save()
        ck = time.perf_counter() - t1
    b, o = statistics.median(b_t), statistics.median(o_t)
    q = statistics.median([y / x for x, y in zip(b_t, o_t)])
    print(f"| {name} (MLP {dim}-{width}-{width}-1, batch {batch}) | {b * 1e3:.3f} | {o * 1e3:.3f} | "
          f"{(o - b) * 1e6:+.0f} | {100 * (q - 1):+.1f} % | {start * 1e3:.0f} | {ck * 1e3:.1f} |")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank(rank: int, world: int, port: int, cfg_kw: dict, model: tuple, threads: int, q) -> None:
    torch.set_flush_denormal(True)
    torch.set_num_threads(threads)
    if world > 1:
        os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                          LOCAL_RANK=str(rank))
    else:
        os.environ["WORLD_SIZE"] = "1"
    dim, width, n = model
    tr = Trainer(TrainConfig(**cfg_kw), lambda c: Toy(dim, width, n))
    tr.save_checkpoint = lambda *a, **k: None
    tr.fit(stop_at=10)  # warm-up
    if world > 1:
        torch.distributed.barrier()
    t0 = time.perf_counter()
    tr.fit()
    q.put((rank, time.perf_counter() - t0))


def _launch(procs: int, world: int, threads: int, cfg_kw: dict, model: tuple) -> float:
    """Start ``procs`` processes (a DDP group of ``world`` or independent runs); the slowest one's seconds."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    port = _free_port()
    with tempfile.TemporaryDirectory() as d:
        ps = [ctx.Process(target=_rank, args=(r if world > 1 else 0, world, port, {**cfg_kw, "out_dir": f"{d}/{r}"},
                                              model, threads, q)) for r in range(procs)]
        for p in ps:
            p.start()
        times = [q.get(timeout=600)[1] for _ in ps]
        for p in ps:
            p.join()
    return max(times)


def ddp_scaling(steps: int, dim: int = 64, width: int = 512, batch: int = 1024) -> None:
    n = 16384
    cfg_kw = dict(steps=steps + 10, batch_size=batch, device="cpu", progress=False)
    half = {**cfg_kw, "batch_size": batch // 2}
    rows = [
        ("1 process x 1 thread", batch * steps / _launch(1, 1, 1, cfg_kw, (dim, width, n))),
        ("1 process x 2 threads", batch * steps / _launch(1, 1, 2, cfg_kw, (dim, width, n))),
        ("DDP: 2 processes x 1 thread (gloo)", batch * steps / _launch(2, 2, 1, cfg_kw, (dim, width, n))),
        ("ceiling: 2 independent processes x 1 thread, half batch each, no communication",
         batch * steps / _launch(2, 1, 1, half, (dim, width, n))),
    ]
    base = rows[0][1]
    print(f"\nDDP scaling: MLP {dim}-{width}-{width}-1, global batch {batch}, {steps} timed steps, 127.0.0.1\n")
    print("| configuration | samples/s | vs 1 x 1 |")
    print("|---|---:|---:|")
    for name, sps in rows:
        print(f"| {name} | {sps:.0f} | {sps / base:.2f}x |")


def loader_epochs(data: str | None, samples: int, workers: int, epochs: int, batch: int = 8) -> None:
    from torch.utils.data import Subset

    from hoikit.pipelines.rgbd_recon.batch import RGBDDataset, collate
    from hoikit.train.data import BatchStream

    with tempfile.TemporaryDirectory() as tmp:
        if data is None:
            from hoikit.data.synth.generate import generate

            t0 = time.perf_counter()
            data = str(Path(tmp) / "rgbd")
            generate(data, samples, preset="rgbd", seed=0, progress=False, image_size=128)
            print(f"generated {samples} rgbd frames in {time.perf_counter() - t0:.0f} s")

        def make() -> Subset:
            full = RGBDDataset(data)
            return Subset(full, range(min(samples, len(full))))

        def run_epoch(stream: BatchStream) -> float:
            t0 = time.perf_counter()
            for _ in range(stream.batches_per_epoch):
                stream.next()
            return time.perf_counter() - t0

        kept = BatchStream(make(), batch, seed=0, num_workers=workers, collate_fn=collate)
        persistent = [run_epoch(kept) for _ in range(epochs)]
        recreated = []
        for e in range(epochs):
            fresh = BatchStream(make(), batch, seed=0, num_workers=workers, collate_fn=collate)
            fresh.seek(e, 0)
            recreated.append(run_epoch(fresh))
        n = len(make())
        print(f"\n{n} samples, batch {batch}, {workers} worker(s), {torch.get_num_threads()} main-process thread(s)\n")
        print("| epoch | workers kept for the run, s | loader re-created each epoch, s | ratio |")
        print("|---:|---:|---:|---:|")
        for e, (a, b) in enumerate(zip(persistent, recreated)):
            print(f"| {e} | {a:.2f} | {b:.2f} | {b / a:.2f}x |")
        a, b = sum(persistent[1:]), sum(recreated[1:])
        print(f"| epochs 1-{epochs - 1} | {a:.2f} | {b:.2f} | {b / a:.2f}x |")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunk", type=int, default=100, help="steps per timed chunk")
    ap.add_argument("--chunks", type=int, default=40, help="alternating chunk pairs of bare / trainer")
    ap.add_argument("--ddp-steps", type=int, default=40, help="timed steps per DDP configuration")
    ap.add_argument("--loader", action="store_true", help="only time data loading across epochs (section 3)")
    ap.add_argument("--loader-data", help="an rgbd dataset folder (default: generate --samples frames)")
    ap.add_argument("--samples", type=int, default=96, help="samples of the loader benchmark's dataset")
    ap.add_argument("--workers", type=int, default=2, help="loader worker processes")
    ap.add_argument("--epochs", type=int, default=3, help="epochs timed per loader")
    args = ap.parse_args(argv)
    if args.loader:
        loader_epochs(args.loader_data, args.samples, args.workers, args.epochs)
        return
    # Adam's second moments of a converging toy turn subnormal, and sqrt of subnormals is ~1000x
    # slower on x86: flush them so the figures measure the loop, not that stall (both loops alike).
    torch.set_flush_denormal(True)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} intra-op threads, python {sys.version.split()[0]}\n")
    with tempfile.TemporaryDirectory() as d:  # pay torch's lazy imports (the optimiser's dynamo) outside the table
        Trainer(TrainConfig(steps=1, batch_size=1, device="cpu", progress=False, out_dir=d), lambda c: Toy(1, 1, 8)).fit()
    print("| toy | bare PyTorch ms/step | Trainer ms/step | overhead us/step | overhead (median of paired ratios) "
          "| Trainer start-up ms | one checkpoint ms |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    overhead("tiny", 1, 1, 1, args.chunk, args.chunks)
    overhead("small", 16, 64, 32, args.chunk, args.chunks)
    overhead("larger", 64, 256, 128, args.chunk, args.chunks)
    overhead("medium", 64, 512, 256, max(1, args.chunk // 4), args.chunks)
    ddp_scaling(args.ddp_steps)


if __name__ == "__main__":
    main()
