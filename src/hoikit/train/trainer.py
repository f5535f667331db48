"""The shared training loop: one readable ``fit`` for every pipeline."""

from __future__ import annotations

import json
import os
import random
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np
import torch
from torch.utils.data import DataLoader

from ..jobs import FolderLock, FolderLockedError, JobStopped, StopRequest, signal_name
from . import distributed as D
from .checkpoint import (CheckpointError, checkpoint_path, config_mismatches, find_latest, load_checkpoint,
                         preserve_rng, prune_checkpoints, rng_state, save_checkpoint, set_rng_state)
from .config import TrainConfig, config_to_dict
from .data import BatchStream, DeviceLoader, move_to
from .logs import JsonlLogger, ProgressBar, tensorboard_writer
from .optim import LRSchedule, build_optimizer
from .pipeline import PhasePlan, StepContext
from .step import NonFiniteLossError, autocast_context, make_scaler, run_update

__all__ = ["Trainer", "TrainResult", "seed_everything", "RUN_OUTPUTS"]

#: What a run writes into its ``out_dir`` (``overwrite`` deletes these files of an old run).
RUN_OUTPUTS = ("checkpoints", "log.jsonl", "config.json", "eval", "tb")
_RUN_FILES = (("checkpoints", "step_*.pt"), ("checkpoints", ".step_*.pt.tmp*"), ("", "log.jsonl"),
              ("", "log.jsonl.tmp"), ("", "config.json"), ("", "config.json.tmp"), ("eval", "step_*.json"),
              ("eval", "step_*.json.tmp"), ("tb", "events.out.tfevents.*"))


def seed_everything(seed: int) -> None:
    """Seed python ``random``, numpy and torch (all devices)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


@dataclass
class TrainResult:
    """How a :meth:`Trainer.fit` call ended.

    Attributes:
        step: steps done.
        epoch: epoch of the next batch.
        losses: the losses of the last step (rank mean).
        metrics: the last evaluation's metrics (empty if none ran).
        checkpoint: the last checkpoint written, or ``None``.
        log_path: the JSONL log.
        elapsed_s: wall-clock seconds of this call.
        finished: whether the run reached its last step (``False`` after ``fit(stop_at=...)``).
    """

    step: int
    epoch: int
    losses: dict[str, float]
    metrics: dict[str, float]
    checkpoint: Path | None
    log_path: Path
    elapsed_s: float
    finished: bool


class Trainer:
    """Trains a pipeline as its config says; see the package docstring for the loop's order of work.

    Args:
        cfg: the run's config.
        pipeline: the pipeline, or a factory ``cfg -> pipeline`` (called after seeding, so model
            initialisation is seeded too).
        name: the pipeline's registry name (stored in checkpoints and the log).

    The trainer holds ``out_dir``'s lock (:class:`hoikit.jobs.FolderLock`) from construction to
    the end of each :meth:`fit` (and again from the start of the next one): a second job on the
    folder is refused, naming this one.

    Raises:
        ValueError: a bad pipeline (no modules, unknown phase optimisers, ...), an impossible
            config (batch size not divisible by the number of ranks, fp16 on a CPU), or a fresh
            run (no ``resume``) into an ``out_dir`` that holds a run, without ``overwrite``.
        CheckpointError: ``cfg.resume`` names a corrupt checkpoint or one from another config.
        hoikit.jobs.FolderLockedError: another job writes ``out_dir``.
    """

    def __init__(self, cfg: TrainConfig, pipeline: Any | Callable[[TrainConfig], Any], name: str = ""):
        self.cfg, self.name = cfg, name
        self.dist = D.setup_distributed(cfg.device)
        self.device = self.dist.device
        W = self.dist.world_size
        if cfg.batch_size % W:
            raise ValueError(f"batch_size {cfg.batch_size} (global) is not divisible by the {W} DDP processes")
        self.out_dir = Path(cfg.out_dir)
        self._lock = FolderLock(self.out_dir) if self.dist.is_main else None
        self._claim_out_dir(check=True)
        try:
            with self._kernels():
                self._build(pipeline)
        except BaseException:
            self._release_out_dir()
            raise

    @contextmanager
    def _kernels(self) -> Iterator[None]:
        """With ``cfg.deterministic``, torch's deterministic kernels (warn-only) for the block; the
        process's setting is restored afterwards."""
        if not self.cfg.deterministic:
            yield
            return
        before = torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled()
        if self.device.type == "cuda":  # cuBLAS is deterministic only with a fixed workspace
            os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)
        try:
            yield
        finally:
            torch.use_deterministic_algorithms(before[0], warn_only=before[1])

    def _build(self, pipeline: Any) -> None:
        cfg, W = self.cfg, self.dist.world_size
        seed_everything(cfg.seed)
        if isinstance(pipeline, type) or (callable(pipeline) and not hasattr(pipeline, "training_step")):
            pipeline = pipeline(cfg)  # a factory (a class taking the config counts as one)
        for m in ("modules", "optimizers", "train_dataset", "training_step"):
            if not callable(getattr(pipeline, m, None)):
                raise ValueError(f"{type(pipeline).__name__} is not a pipeline: it lacks {m}()")
        self.pipeline = pipeline
        self.modules = dict(pipeline.modules())
        if not self.modules or not all(isinstance(m, torch.nn.Module) for m in self.modules.values()):
            raise ValueError("pipeline.modules() must return a non-empty {name: nn.Module} dict")
        for m in self.modules.values():
            m.to(self.device)
        self.optimizers, self.specs, self.params = {}, {}, {}
        for oname, spec in dict(pipeline.optimizers()).items():
            opt, self.specs[oname] = build_optimizer(spec, cfg, oname)
            self.optimizers[oname] = opt
            self.params[oname] = [p for g in opt.param_groups for p in g["params"]]
        if not self.optimizers:
            raise ValueError("pipeline.optimizers() declared no optimiser")
        phases = pipeline.phases() if callable(getattr(pipeline, "phases", None)) else None
        self.plan = PhasePlan(phases, list(self.optimizers))
        autocast_context(cfg.precision, self.device)  # fails early on fp16 without CUDA
        self.scaler = make_scaler(cfg.precision, self.device)
        collate = getattr(pipeline, "collate", None)
        self.collate = collate if callable(collate) else None
        self.stream = BatchStream(pipeline.train_dataset(), cfg.batch_size // W, cfg.seed, self.dist.rank, W,
                                  cfg.shuffle, cfg.num_workers, self.collate, pin_memory=self.device.type == "cuda")
        self.total_steps = cfg.steps or cfg.epochs * self.stream.batches_per_epoch
        self.schedules = {k: LRSchedule(o, cfg, self.total_steps) for k, o in self.optimizers.items()}
        self.step, self.metrics, self.last_losses = 0, {}, {}
        self.log_path = self.out_dir / "log.jsonl"
        self.last_checkpoint: Path | None = None
        self._eval_loader: DeviceLoader | None = None
        self.resumed_from: Path | None = None
        self.branched: list[str] | None = None  # the config changes of a branched resume
        self.last_eval_samples: Path | None = None  # the newest per-sample evaluation file
        if cfg.resume:
            self._resume(cfg.resume)
        else:
            seed_everything(cfg.seed + self.dist.rank)
        if self.dist.distributed:  # every rank starts from rank 0's weights (as DDP does)
            D.broadcast_([t for m in self.modules.values() for t in list(m.parameters()) + list(m.buffers())])
        self._logger: JsonlLogger | None = None
        self._tb = None
        self._started = self._closed = False

    # -- the output folder -------------------------------------------------------------------------
    def _fresh_run(self) -> bool:
        """Whether this run starts a new run in ``out_dir`` (no resume, or a branch from elsewhere)."""
        r = self.cfg.resume
        if not r:
            return True
        if not self.cfg.branch or r == "last":
            return False
        return Path(r).resolve().parent.parent != self.out_dir.resolve()  # else _resume refuses it

    def _existing_run(self) -> str:
        """What of a run ``out_dir`` holds, in words: its checkpoints, or the logged steps of a run
        that wrote none ("" when neither: a run that failed before its first step is no run)."""
        steps = [int(p.stem[5:]) for p in (self.out_dir / "checkpoints").glob("step_*.pt") if p.stem[5:].isdigit()]
        if steps:
            return f"{len(steps)} checkpoint{'s' if len(steps) > 1 else ''} up to step {max(steps)}"
        log = self.out_dir / "log.jsonl"
        if log.is_file():
            with open(log) as f:
                if any('"kind": "train"' in line or '"kind":"train"' in line for line in f):
                    return f"{log.name} of a run without a checkpoint"
        return ""

    def _claim_out_dir(self, check: bool = False) -> None:
        """Lock ``out_dir`` (rank 0) and, with ``check``, refuse a fresh run into a folder that
        holds one; every rank raises when rank 0 does."""
        problem: BaseException | None = None
        if self._lock is not None:
            try:
                self._lock.acquire()
                held = self._existing_run() if check and self._fresh_run() else ""
                if held and not self.cfg.overwrite:
                    resume = "continue it with --resume last, " if find_latest(self.out_dir) else ""
                    raise ValueError(
                        f"{self.out_dir} holds a training run ({held}); {resume}start afresh with --overwrite "
                        f"(deletes its {', '.join(RUN_OUTPUTS)}), or choose another --out-dir")
            except (FolderLockedError, ValueError) as e:
                self._release_out_dir()
                problem = e
        if self.dist.distributed:
            text = D.broadcast_object(None if problem is None else (type(problem).__name__, str(problem)))
            if problem is None and text is not None:
                kind, msg = text
                problem = FolderLockedError(msg, self.out_dir, []) if kind == "FolderLockedError" else ValueError(msg)
        if problem is not None:
            raise problem

    def _clear_run(self) -> None:
        """Delete the files a run wrote into ``out_dir`` (only those: other files stay)."""
        for folder, pattern in _RUN_FILES:
            d = self.out_dir / folder
            for p in d.glob(pattern) if d.is_dir() else ():
                if p.is_file():
                    p.unlink()
            if folder and d.is_dir() and not any(d.iterdir()):
                d.rmdir()

    def _release_out_dir(self) -> None:
        if self._lock is not None:
            self._lock.release()

    # -- checkpoints -------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything a checkpoint holds, except the RNG states of the other ranks."""
        extra = self.pipeline.state_dict() if callable(getattr(self.pipeline, "state_dict", None)) else None
        return {
            "step": self.step, "epoch": self.stream.state()[0], "position": self.stream.state()[1],
            "config": json.dumps(config_to_dict(self.cfg), sort_keys=True), "pipeline_name": self.name,
            "modules": {k: m.state_dict() for k, m in self.modules.items()},
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            "schedulers": {k: s.state_dict() for k, s in self.schedules.items()},
            "scaler": self.scaler.state_dict() if self.scaler is not None else None,
            "pipeline": extra, "world_size": self.dist.world_size, "metrics": dict(self.metrics),
            "torch_version": str(torch.__version__),
        }

    def save_checkpoint(self, path: str | Path | None = None) -> Path:
        """Write a checkpoint of the current state (rank 0 writes; every rank must call it under DDP)."""
        rng = rng_state()
        rngs = D.all_gather_object(rng, self.dist.world_size) if self.dist.distributed else [rng]
        path = Path(path) if path is not None else checkpoint_path(self.out_dir, self.step)
        if self.dist.is_main:
            save_checkpoint({**self.state_dict(), "rng": rngs}, path)
            prune_checkpoints(self.out_dir, self.cfg.keep_checkpoints)
        self.last_checkpoint = path
        return path

    def _resume(self, where: str) -> None:
        path = find_latest(self.out_dir) if where == "last" else Path(where)
        if path is None:
            raise FileNotFoundError(f"resume=last, but {self.out_dir / 'checkpoints'} holds no checkpoint")
        ckpt = load_checkpoint(path)
        if self.name and ckpt.get("pipeline_name") and ckpt["pipeline_name"] != self.name:
            raise CheckpointError(f"checkpoint {path} is of pipeline {ckpt['pipeline_name']!r}, not {self.name!r}")
        diffs = config_mismatches(json.loads(ckpt["config"]), config_to_dict(self.cfg))
        if self.cfg.branch:
            if path.resolve().parent.parent == self.out_dir.resolve():
                raise CheckpointError(f"branch=true continues {path} into a new run: give another out_dir than "
                                      f"{self.out_dir} (its own run resumes without branch)")
            self.branched = diffs
            if self.dist.is_main:
                print(f"hoikit: branching from {path} (step {int(ckpt['step'])}) with "
                      + ("; ".join(diffs) if diffs else "no config change"), file=sys.stderr)
        elif diffs:
            raise CheckpointError(f"checkpoint {path} was written with another config; resume with the same "
                                  f"settings or start a fresh out_dir:\n  " + "\n  ".join(diffs))
        # a branch keeps the checkpoint's optimiser moments but takes the new config's hyperparameters
        # (learning rates, betas, weight decay) and schedule base rates: loading a state restores the old ones
        fresh_groups = {k: [{h: v for h, v in g.items() if h != "params"} for g in o.param_groups]
                        for k, o in self.optimizers.items()}
        fresh_schedules = {k: s.state_dict() for k, s in self.schedules.items()}
        for kind, mine in (("modules", self.modules), ("optimizers", self.optimizers), ("schedulers", self.schedules)):
            if set(ckpt[kind]) != set(mine):
                raise CheckpointError(f"checkpoint {path} holds {kind} {sorted(ckpt[kind])}, the pipeline has {sorted(mine)}")
            for k, obj in mine.items():
                try:
                    obj.load_state_dict(ckpt[kind][k])
                except (RuntimeError, ValueError, KeyError) as e:
                    raise CheckpointError(f"checkpoint {path}: {kind[:-1]} {k!r} does not fit: {e}") from e
        if self.cfg.branch:
            for k, o in self.optimizers.items():
                for g, f in zip(o.param_groups, fresh_groups[k]):
                    g.update({h: v for h, v in f.items() if h != "initial_lr"})
            for k, sch in self.schedules.items():
                sch.load_state_dict(fresh_schedules[k])
        if self.scaler is not None and ckpt.get("scaler"):
            self.scaler.load_state_dict(ckpt["scaler"])
        if ckpt.get("pipeline") is not None and callable(getattr(self.pipeline, "load_state_dict", None)):
            self.pipeline.load_state_dict(ckpt["pipeline"])
        self.step, self.metrics = int(ckpt["step"]), dict(ckpt.get("metrics") or {})
        self.stream.seek(int(ckpt["epoch"]), int(ckpt["position"]))
        rngs = ckpt["rng"]
        if len(rngs) == self.dist.world_size:
            set_rng_state(rngs[self.dist.rank])
        else:  # another world size: same data order, fresh (seeded) per-rank randomness
            seed_everything(self.cfg.seed + self.dist.rank + 1_000_003 * self.step)
        self.last_checkpoint = self.resumed_from = path

    # -- evaluation --------------------------------------------------------------------------------
    def evaluate(self) -> dict[str, float]:
        """Run the pipeline's ``evaluate`` without gradients, in eval mode, on rank 0 (metrics reach every rank).

        The RNG states are restored afterwards, so evaluating never changes the training run.
        Returns ``{}`` when the pipeline has no evaluation set or method. Per-sample scores the
        pipeline returns under ``per_sample`` go to ``out_dir/eval/step_XXXXXXXX.json``
        (``last_eval_samples``), not into the returned metrics.
        """
        ev = getattr(self.pipeline, "evaluate", None)
        metrics: dict[str, float] = {}
        if callable(ev) and self.dist.is_main and self._eval_loader is None:
            make = getattr(self.pipeline, "eval_dataset", None)
            ds = make() if callable(make) else None
            if ds is not None:
                bs = self.cfg.eval_batch_size or self.cfg.batch_size
                self._eval_loader = DeviceLoader(DataLoader(ds, batch_size=bs, shuffle=False, collate_fn=self.collate,
                                                            num_workers=self.cfg.num_workers,
                                                            persistent_workers=self.cfg.num_workers > 0), self.device)
        if callable(ev) and self.dist.is_main and self._eval_loader is not None:
            ctx = StepContext(self.step, self.stream.state()[0], self.plan.at(max(0, self.step - 1)).name, "", None,
                              self.device, self.dist.rank, self.dist.world_size)
            modes = {k: m.training for k, m in self.modules.items()}
            for m in self.modules.values():
                m.eval()
            try:
                with preserve_rng(), torch.no_grad(), autocast_context(self.cfg.precision, self.device):
                    out = ev(self._eval_loader, ctx)
            finally:
                for k, m in self.modules.items():
                    m.train(modes[k])
            out = dict(out or {})
            per = out.pop("per_sample", None)
            metrics = {k: float(v) for k, v in out.items()}
            if per:
                self.last_eval_samples = self._write_eval_samples(per)
        if self.dist.distributed:
            metrics = D.broadcast_object(metrics)
        self.metrics = metrics
        return metrics

    def _write_eval_samples(self, per: Mapping[str, Any]) -> Path:
        """``out_dir/eval/step_XXXXXXXX.json``: the evaluation's per-sample scores (None: no value),
        written atomically."""
        rows: dict[str, list] = {}
        for k, v in per.items():
            x = np.asarray(v.detach().cpu() if torch.is_tensor(v) else v, np.float64).reshape(-1)
            rows[str(k)] = [float(t) if np.isfinite(t) else None for t in x]
        lengths = {len(v) for v in rows.values()}
        if len(lengths) > 1:
            raise ValueError(f"evaluate() returned per_sample scores of different lengths: "
                             f"{ {k: len(v) for k, v in rows.items()} }")
        path = self.out_dir / "eval" / f"step_{self.step:08d}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps({"step": self.step, "samples": lengths.pop(), "per_sample": rows}))
        os.replace(tmp, path)
        return path

    # -- the loop ----------------------------------------------------------------------------------
    def _start(self) -> None:
        self._started = True
        for m in self.modules.values():
            m.train()
        if not self.dist.is_main:
            return
        if self._fresh_run():  # one run per folder: an old one goes (refused in __init__ unless overwrite)
            self._clear_run()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.out_dir / "config.json.tmp"
        tmp.write_text(json.dumps(config_to_dict(self.cfg), indent=2))
        os.replace(tmp, self.out_dir / "config.json")
        self._logger = JsonlLogger(self.log_path, truncate_after=self.step if self.resumed_from else None)
        if self.cfg.tensorboard:
            self._tb = tensorboard_writer(self.out_dir / "tb")
        self._logger.write({"kind": "start", "step": self.step, "pipeline": self.name, "world_size": self.dist.world_size,
                            "device": str(self.device), "total_steps": self.total_steps,
                            "resumed_from": str(self.resumed_from) if self.resumed_from else None})
        if self.branched is not None:
            self._logger.write({"kind": "branch", "step": self.step, "from": str(self.resumed_from),
                                "changes": self.branched})

    def _log(self, record: dict) -> None:
        if self._logger is not None:
            self._logger.write(record)
        if self._tb is not None:
            s = record["step"]
            for group in ("losses", "lr", "metrics", "grad_norm"):
                for k, v in record.get(group, {}).items():
                    self._tb.add_scalar(f"{'eval' if group == 'metrics' else group}/{k}", v, s)
            if "samples_per_s" in record:
                self._tb.add_scalar("throughput/samples_per_s", record["samples_per_s"], s)

    def _train_step(self) -> dict:
        t0 = time.perf_counter()
        phase = self.plan.at(self.step)
        if self.dist.distributed:  # buffers follow rank 0, as DDP's broadcast_buffers does
            bufs = [b for m in self.modules.values() for b in m.buffers()]
            if bufs:
                D.broadcast_(bufs)
        batch, epoch = self.stream.next()
        if self.device.type != "cpu":  # loader batches are on the CPU already
            batch = move_to(batch, self.device, non_blocking=True)
        n = self.step + 1
        losses, norms, lrs = {}, {}, {}
        for oname, sched in self.schedules.items():
            for i, lr in enumerate(sched.apply(self.step)):
                lrs[oname if i == 0 else f"{oname}/{i}"] = lr
        for oname in self.plan.order[phase.name]:
            if n % self.specs[oname].every:
                continue
            ctx = StepContext(n, epoch, phase.name, oname, phase.losses, self.device, self.dist.rank, self.dist.world_size)
            res = run_update(self.pipeline, batch, ctx, self.optimizers[oname], self.params[oname], self.dist,
                             self.cfg.precision, self.scaler, self.cfg.grad_clip, self.last_checkpoint)
            losses.update(res.losses)
            if res.grad_norm is not None:
                norms[oname] = res.grad_norm
        if self.scaler is not None:
            self.scaler.update()
        self.step = n
        dt = time.perf_counter() - t0
        rec = {"kind": "train", "step": n, "epoch": epoch, "phase": phase.name, "losses": losses, "lr": lrs,
               "samples_per_s": self.cfg.batch_size / dt, "step_s": dt}
        if norms:
            rec["grad_norm"] = norms
        return rec

    def fit(self, stop_at: int | None = None) -> TrainResult:
        """Train to ``cfg.steps`` (or ``stop_at`` steps, for a pause; the schedule still spans the run).

        Per step: the phase, the batch, and per optimiser of the phase a ``training_step``, backward,
        rank mean of gradients and losses, the non-finite check, clipping and the update; then the
        log record, the progress bar, and when due an evaluation and a checkpoint (in this order).

        Returns:
            The :class:`TrainResult`.

        SIGINT or SIGTERM stops the run after the step in flight (a second signal: at once): it
        writes a checkpoint of that step whatever ``checkpoint_every`` is, logs a ``stop`` record
        and raises :class:`hoikit.jobs.JobStopped`; ``resume="last"`` continues from there.

        Raises:
            NonFiniteLossError: a loss was NaN/inf; nothing was written for that step.
            hoikit.jobs.JobStopped: stopped by SIGINT / SIGTERM (its message names the checkpoint).
            hoikit.jobs.FolderLockedError: another job took ``out_dir`` during a pause.
        """
        if self._closed:
            raise RuntimeError("this trainer has finished and closed; build a new one (resume='last') to train on")
        t_start = time.perf_counter()
        end = self.total_steps if stop_at is None else min(stop_at, self.total_steps)
        self._claim_out_dir()  # held since construction, or again after a pause
        if not self._started:
            self._start()
        main, cfg = self.dist.is_main, self.cfg
        bar = ProgressBar(self.total_steps, self.step, enabled=cfg.progress and main)
        window: list[dict] = []
        ok, consistent, stopped, saved_at = False, True, 0, -1
        try:
            with StopRequest() as stop, self._kernels():
                while self.step < end:
                    rec = self._train_step()
                    self.last_losses = rec["losses"]
                    bar.update(self.step, rec["losses"], rec["step_s"], rec["samples_per_s"], rec["phase"])
                    window.append(rec)
                    if len(window) >= cfg.log_every or self.step == end:
                        rec = _mean_record(window, cfg.batch_size) if len(window) > 1 else rec
                        rec["time_s"] = time.perf_counter() - t_start
                        if main:
                            self._log(rec)
                        window = []
                    if (cfg.eval_every and self.step % cfg.eval_every == 0) or self.step == self.total_steps:
                        self._log_eval(self.evaluate())
                    if (cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0) or self.step == end:
                        self.save_checkpoint()
                        saved_at = self.step
                    stopped = self._stop_signal(stop) if self.step < self.total_steps else 0
                    if stopped:
                        break
                if stopped:
                    if window and main:  # the records of the steps since the last one written
                        self._log({**_mean_record(window, cfg.batch_size), "time_s": time.perf_counter() - t_start})
                    if saved_at != self.step:
                        self.save_checkpoint()
                    if main:
                        self._log({"kind": "stop", "step": self.step, "signal": signal_name(stopped),
                                   "checkpoint": str(self.last_checkpoint)})
            ok = True
        except NonFiniteLossError as e:
            if main and self._logger is not None:
                self._logger.write({"kind": "error", "step": e.step, "loss": e.loss, "value": str(e.value),
                                    "checkpoint": str(e.checkpoint) if e.checkpoint else None})
            raise
        except JobStopped as e:  # a second signal, mid-step
            consistent = False
            last = (f"the last checkpoint is {self.last_checkpoint}" if self.last_checkpoint else
                    "no checkpoint was written")
            raise JobStopped(e.signum, f"training stopped at once by a second {signal_name(e.signum)} during step "
                                       f"{self.step + 1}; {last}") from None
        except BaseException:
            consistent = False  # maybe this rank only: no barrier that the others might never reach
            raise
        finally:
            bar.close()
            if self._logger is not None:
                self._logger.flush()
            if self._tb is not None:
                self._tb.flush()
            finished = ok and self.step >= self.total_steps
            if finished or not ok or stopped:
                self.close(barrier=consistent)
            else:  # a pause: the folder is free until the next fit()
                self._release_out_dir()
        if stopped:
            raise JobStopped(stopped, f"training stopped by {signal_name(stopped)} at step {self.step} of "
                                      f"{self.total_steps}; checkpoint {self.last_checkpoint}; continue with "
                                      "--resume last")
        return TrainResult(self.step, self.stream.state()[0], dict(self.last_losses), dict(self.metrics), self.last_checkpoint,
                           self.log_path, time.perf_counter() - t_start, self.step >= self.total_steps)

    def _stop_signal(self, stop: StopRequest) -> int:
        """The stop signal any rank received (0: none); under DDP a collective every rank calls."""
        if not self.dist.distributed:
            return stop.signum
        flag = torch.tensor([stop.signum], dtype=torch.int64, device=self.device)
        torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
        return int(flag.item())

    def _log_eval(self, metrics: dict) -> None:
        if metrics and self.dist.is_main:
            self._log({"kind": "eval", "step": self.step, "metrics": metrics})

    def close(self, barrier: bool = True) -> None:
        """Close the log and TensorBoard files and leave the process group (if the trainer made it).

        Args:
            barrier: wait for the other ranks first (gloo aborts a rank whose peer quits under it).
        """
        if self._closed:
            return
        self._closed = True
        if self._logger is not None:
            self._logger.close()
        self._release_out_dir()
        if self._tb is not None:
            self._tb.close()
        if barrier and self.dist.owns_group and self.dist.distributed:
            torch.distributed.barrier()
            if self.dist.rank == 0:
                # gloo can still be finishing the barrier's last messages on the other ranks; if
                # rank 0 tears its sockets down first, a peer may abort at exit ("terminate called
                # without an active exception", seen about once in five runs under load).
                import time

                time.sleep(0.25)
        D.teardown_distributed(self.dist)


def _mean_record(window: list[dict], batch_size: int) -> dict:
    """The last record of a window with its losses, samples/s and grad norms averaged over the window."""
    rec = dict(window[-1])
    for group in ("losses", "grad_norm"):
        keys = {k for r in window for k in r.get(group, {})}
        if keys:
            rec[group] = {k: float(np.mean([r[group][k] for r in window if k in r.get(group, {})])) for k in sorted(keys)}
    dt = sum(r["step_s"] for r in window)
    rec["samples_per_s"] = batch_size * len(window) / dt if dt > 0 else rec["samples_per_s"]
    rec["step_s"] = dt / len(window)
    return rec
