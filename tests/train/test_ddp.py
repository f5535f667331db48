"""Data parallel over 2 gloo processes on 127.0.0.1: equal ranks, equal to one process with the same global batch."""

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from hoikit.train import Trainer, read_jsonl

from .ddp_worker import run_rank
from .toy import make_toy, toy_config

ROOT = Path(__file__).resolve().parents[2]
# Two optimisers (the critic every 2nd step), two phases, Adam, cosine with warm-up, clipping, an
# epoch boundary (24 samples, global batch 8: 3 steps an epoch) and an evaluation.
KW = dict(steps=5, batch_size=8, checkpoint_every=2, eval_every=5, schedule="cosine", warmup_steps=1, grad_clip=0.5,
          p_warmup=2, p_aux_every=2)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _spawn_once(world: int, out: Path, kw: dict, timeout: float) -> None:
    ctx = mp.spawn(run_rank, args=(world, _free_port(), str(out), kw), nprocs=world, join=False)
    deadline = time.monotonic() + timeout
    while not ctx.join(timeout=1):
        if time.monotonic() > deadline:
            for p in ctx.processes:
                p.kill()
            pytest.fail(f"DDP processes did not finish in {timeout} s")


def _spawn(world: int, out: Path, kw: dict, timeout: float = 60.0) -> None:
    try:
        _spawn_once(world, out, kw, timeout)
    except mp.ProcessExitedException as e:
        # The known gloo teardown race (a rank aborts with SIGABRT, "terminate called without an
        # active exception", while its peer tears the group down): one retry on a clean directory;
        # any other failure, or a second one, fails the test.
        if e.signal_name != "SIGABRT":
            raise
        shutil.rmtree(out)
        out.mkdir()
        _spawn_once(world, out, kw, timeout)


@pytest.fixture(scope="module")
def ddp_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ddp")
    _spawn(2, out, KW)
    return out


def test_two_ranks_end_identical_and_match_one_process(ddp_run, tmp_path):
    r0, r1 = (torch.load(ddp_run / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    assert r0["state"].keys() == r1["state"].keys()
    assert all(torch.equal(r0["state"][k], r1["state"][k]) for k in r0["state"])
    assert r0["calls"] == r1["calls"] == [(1, "main", "warmup"), (2, "main", "warmup"), (3, "main", "full"),
                                          (4, "main", "full"), (4, "aux", "full"), (5, "main", "full")]
    single = Trainer(toy_config(tmp_path, **KW), make_toy)
    result = single.fit()
    state = {f"{m}.{k}": v for m, mod in single.modules.items() for k, v in mod.state_dict().items()}
    for k, v in state.items():
        assert torch.allclose(r0["state"][k], v, atol=1e-5, rtol=0), k
    # The rank-mean losses logged by rank 0 are the single process's global-batch losses.
    assert r0["losses"] == pytest.approx(result.losses, abs=1e-5)
    ddp_log = [x for x in read_jsonl(ddp_run / "log.jsonl") if x["kind"] == "train"]
    one_log = [x for x in read_jsonl(tmp_path / "log.jsonl") if x["kind"] == "train"]
    for a, b in zip(ddp_log, one_log, strict=True):
        assert a["losses"] == pytest.approx(b["losses"], abs=1e-5)


def test_rank_zero_alone_logs_and_checkpoints(ddp_run):
    recs = read_jsonl(ddp_run / "log.jsonl")
    starts = [x for x in recs if x["kind"] == "start"]
    assert len(starts) == 1 and starts[0]["world_size"] == 2  # one writer
    assert [x["step"] for x in recs if x["kind"] == "train"] == [1, 2, 3, 4, 5]
    assert [x["step"] for x in recs if x["kind"] == "eval"] == [5]
    assert sorted(p.name for p in (ddp_run / "checkpoints").iterdir()) == [
        "step_00000002.pt", "step_00000004.pt", "step_00000005.pt"]
    assert sorted(p.name for p in ddp_run.iterdir()) == ["checkpoints", "config.json", "log.jsonl", "rank0.pt", "rank1.pt"]


def test_a_ddp_checkpoint_resumes_in_one_process(ddp_run, tmp_path):
    """Batch k of the 2 ranks together is batch k of one process, so the world size may change on resume."""
    ck = ddp_run / "checkpoints" / "step_00000002.pt"
    tr = Trainer(toy_config(tmp_path, resume=str(ck), **KW), make_toy)
    tr.fit()
    ref = torch.load(ddp_run / "rank0.pt", weights_only=True)["state"]
    for m, mod in tr.modules.items():
        for k, v in mod.state_dict().items():
            assert torch.allclose(ref[f"{m}.{k}"], v, atol=1e-5, rtol=0), k


def test_a_nan_on_one_rank_stops_every_rank_at_the_same_step(tmp_path):
    """Losses are averaged over the ranks before the check, so no rank is left waiting in a collective."""
    _spawn(2, tmp_path, dict(steps=4, checkpoint_every=2, p_nan_at=3, p_nan_rank=1))
    good = str(tmp_path / "checkpoints" / "step_00000002.pt")
    errors = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True)["error"] for r in (0, 1)]
    assert errors == [[3, "a", good], [3, "a", good]]
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["step_00000002.pt"]


def test_torchrun_entry_point(tmp_path):
    """The real launcher: torchrun, 2 processes, the train command (rank 0 prints, both train)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    for attempt in range(3):
        out = tmp_path / f"run{attempt}"
        cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
               "--master_port", str(_free_port()), "-m", "hoikit.cli.train", "--import", "tests.train.toy", "toy",
               "--preset", "tiny", "--steps", "3", "--out-dir", str(out)]
        r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=90)
        # Known gloo teardown race: a peer aborts at exit ("terminate called without an active
        # exception") after the run is complete, and the launcher then stops the other rank, possibly
        # before it prints. Retried only for that signature with all three steps logged; any other
        # failure fails at once.
        logged = (out / "log.jsonl").is_file() and sum(x["kind"] == "train" for x in read_jsonl(out / "log.jsonl")) == 3
        if r.returncode == 0 or "terminate called without an active exception" not in r.stderr or not logged:
            break
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.count("resolved config") == 1 and "done: 3 steps" in r.stdout
    recs = read_jsonl(out / "log.jsonl")
    assert recs[0]["world_size"] == 2 and [x["step"] for x in recs if x["kind"] == "train"] == [1, 2, 3]
