"""A toy pipeline for the trainer's tests: a two-head regression MLP plus an auxiliary critic.

Importing this module registers it as ``toy`` (preset ``tiny``), so ``hoikit train --import
tests.train.toy toy --preset tiny`` works from the repository root.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from hoikit.train import OptimizerSpec, Phase, TrainConfig, register_pipeline


@dataclass
class ToyConfig:
    """The toy's own settings."""

    n_train: int = 24
    """Training samples."""
    n_eval: int = 16
    """Evaluation samples."""
    width: int = 16
    """Hidden width of the MLP."""
    dropout: float = 0.0
    """Dropout after the trunk (exercises the torch RNG)."""
    noise: float = 0.0
    """Std of numpy input noise added per sample (exercises the numpy RNG)."""
    jitter: float = 0.0
    """Relative python-random jitter of loss ``a`` (exercises the python RNG)."""
    aux: bool = True
    """Add the critic and its own optimiser ``aux``."""
    aux_every: int = 1
    """Step ``aux`` every this many steps."""
    warmup: int = 0
    """Steps of a warm-up phase that trains only ``main`` on loss ``a`` (0: one phase)."""
    nan_at: int = 0
    """Make loss ``nan_loss`` non-finite at this step (0: never)."""
    nan_loss: str = "a"
    """Which loss ``nan_at`` poisons."""
    nan_value: float = float("nan")
    """The poisoned value (nan or inf)."""
    nan_rank: int = -1
    """Poison only on this DDP rank (-1: every rank)."""
    per_sample_eval: bool = False
    """``evaluate`` also returns each evaluation sample's squared error of head a (``per_sample``)."""
    step_sleep: float = 0.0
    """Seconds each ``main`` step sleeps (a run that lasts long enough to be signalled mid-way)."""


class ToyData(torch.utils.data.Dataset):
    def __init__(self, n: int, seed: int, noise: float = 0.0):
        g = torch.Generator().manual_seed(seed)
        self.x = torch.randn(n, 4, generator=g)
        self.ya = torch.sin(self.x @ torch.tensor([[1.0], [-0.5], [0.25], [2.0]]))
        self.yb = self.x @ torch.tensor([[0.3], [0.2], [-1.0], [0.5]])
        self.noise = noise

    def __len__(self):
        return len(self.x)

    def __getitem__(self, i):
        x = self.x[i]
        if self.noise:
            x = x + torch.from_numpy(np.random.randn(4).astype(np.float32)) * self.noise
        return {"x": x, "ya": self.ya[i], "yb": self.yb[i]}


class Net(nn.Module):
    def __init__(self, width: int, dropout: float):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(4, width), nn.Tanh(), nn.Dropout(dropout))
        self.head_a = nn.Linear(width, 1)
        self.head_b = nn.Linear(width, 1)


class ToyPipeline:
    def __init__(self, c: ToyConfig):
        self.c = c
        self.net = Net(c.width, c.dropout)
        self.critic = nn.Linear(4, 1) if c.aux else None
        self.calls: list[tuple[int, str, str]] = []
        self.last_dtype = None
        self.eval_flags: list[tuple[bool, bool]] = []

    def modules(self):
        return {"net": self.net, **({"aux": self.critic} if self.critic is not None else {})}

    def optimizers(self):
        opts = {"main": self.net.parameters()}
        if self.critic is not None:
            opts["aux"] = OptimizerSpec(self.critic.parameters(), lr=5e-3, every=self.c.aux_every)
        return opts

    def phases(self):
        if not self.c.warmup:
            return None
        return [Phase("warmup", steps=self.c.warmup, optimizers=("main",), losses=("a",)), Phase("full")]

    def train_dataset(self):
        return ToyData(self.c.n_train, 1, self.c.noise)

    def eval_dataset(self):
        return ToyData(self.c.n_eval, 2)

    def _poison(self, name, loss, ctx):
        hit = self.c.nan_at == ctx.step and self.c.nan_loss == name and self.c.nan_rank in (-1, ctx.rank)
        return loss * self.c.nan_value if hit else loss

    def training_step(self, batch, ctx):
        self.calls.append((ctx.step, ctx.optimizer, ctx.phase))
        x = batch["x"]
        if ctx.optimizer == "main":
            if self.c.step_sleep:
                time.sleep(self.c.step_sleep)
            h = self.net.trunk(x)
            pa = self.net.head_a(h)
            self.last_dtype = pa.dtype
            a = torch.mean((pa.float() - batch["ya"]) ** 2)
            if self.c.jitter:
                a = a * (1 + self.c.jitter * random.random())
            out = {"a": self._poison("a", a, ctx)}
            if ctx.losses is None or "b" in ctx.losses:
                out["b"] = self._poison("b", torch.mean((self.net.head_b(h).float() - batch["yb"]) ** 2), ctx)
            return out
        with torch.no_grad():
            resid = batch["ya"] - self.net.head_a(self.net.trunk(x)).float()
        return {"critic": self._poison("critic", torch.mean((self.critic(x).float() - resid) ** 2), ctx)}

    def evaluate(self, loader, ctx):
        self.eval_flags.append((torch.is_grad_enabled(), self.net.training))
        se, n, per = 0.0, 0, []
        for batch in loader:
            pa = self.net.head_a(self.net.trunk(batch["x"])).float()
            se += float(((pa - batch["ya"]) ** 2).sum())
            n += len(pa)
            per.append(((pa - batch["ya"]) ** 2).sum(-1))
        out = {"mse_a": se / n, "samples": n}
        if self.c.per_sample_eval:
            out["per_sample"] = {"se_a": torch.cat(per), "const": [1.0] * n}
        return out


def make_toy(cfg: TrainConfig) -> ToyPipeline:
    return ToyPipeline(cfg.pipeline if cfg.pipeline is not None else ToyConfig())


def toy_config(tmp, **kw) -> TrainConfig:
    """A fast toy run config; ``pipeline.<field>`` overrides go in as ``p_<field>``."""
    pk = {k[2:]: kw.pop(k) for k in list(kw) if k.startswith("p_")}
    base = dict(steps=4, batch_size=8, progress=False, out_dir=str(tmp), device="cpu")
    base.update(kw)
    return TrainConfig(**base, pipeline=ToyConfig(**pk))


def register() -> None:
    register_pipeline("toy", make_toy, {
        "tiny": lambda: TrainConfig(steps=6, batch_size=8, progress=False, device="cpu", pipeline=ToyConfig()),
        "phased": lambda: TrainConfig(steps=6, batch_size=8, progress=False, device="cpu", pipeline=ToyConfig(warmup=2)),
    }, description="two-head regression MLP with a critic (tests only)", replace=True)


register()
