"""Entry of the DDP test processes (a module-level function, so ``spawn`` can pickle it)."""

from __future__ import annotations

import os

import torch

from hoikit.train import NonFiniteLossError, Trainer

from .toy import make_toy, toy_config


def run_rank(rank: int, world: int, port: int, out_dir: str, kw: dict) -> None:
    """Train the toy as rank ``rank`` of ``world`` (torchrun's environment variables, set by hand)."""
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    tr = Trainer(toy_config(out_dir, **kw), make_toy, name="toy")
    assert tr.dist.world_size == world and tr.dist.rank == rank
    try:
        result = tr.fit()
    except NonFiniteLossError as e:
        torch.save({"error": [e.step, e.loss, str(e.checkpoint)]}, os.path.join(out_dir, f"rank{rank}.pt"))
        return
    state = {f"{m}.{k}": v for m, mod in tr.modules.items() for k, v in mod.state_dict().items()}
    torch.save({"state": state, "losses": result.losses, "calls": tr.pipeline.calls},
               os.path.join(out_dir, f"rank{rank}.pt"))
