"""``hoikit train ...``: train a registered pipeline from a preset, with config overrides.

    hoikit train --list
    hoikit train <pipeline> --preset cpu-tiny --steps 100 --batch-size 8 --set width=32
    torchrun --nproc_per_node 2 -m hoikit.cli.main train <pipeline> --preset cpu    # DDP

Every :class:`~hoikit.train.TrainConfig` field is an option (``--batch-size``, ``--lr``,
``--progress/--no-progress``, ...); the pipeline's own fields go through ``--set name=value``
(or ``--set pipeline.name=value``).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import os
import sys

__all__ = ["add_parser", "resolve_from_args", "format_config", "main"]


def _config_fields():
    from ..train import TrainConfig, field_docs

    docs = field_docs(TrainConfig)
    return [(f, docs.get(f.name, "")) for f in dataclasses.fields(TrainConfig) if f.name != "pipeline"], TrainConfig


def add_parser(sub) -> None:
    """Add the ``train`` command to an argparse subparsers object."""
    p = sub.add_parser("train", help="train a pipeline (presets, overrides, resume, DDP via torchrun)",
                       description="Train a registered pipeline from a named preset; options override the "
                                   "preset's config, which is printed before training.")
    p.add_argument("pipeline", nargs="?", help="registered pipeline name (see --list)")
    p.add_argument("--preset", default=None, help="named preset of the pipeline (default: its first)")
    p.add_argument("--list", action="store_true", help="list the pipelines and their presets, then exit")
    p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                   help="import a module first (one that registers more pipelines); repeatable")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override any field, the pipeline's included (width=32 or pipeline.width=32); repeatable")
    p.add_argument("--dry-run", action="store_true", help="print the resolved config and exit")
    g = p.add_argument_group("config overrides (default: the preset's value)")
    fields, _ = _config_fields()
    for f, doc in fields:
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("bool", bool):
            g.add_argument(flag, dest=f"cfg_{f.name}", action=argparse.BooleanOptionalAction, default=None, help=doc)
        else:
            g.add_argument(flag, dest=f"cfg_{f.name}", default=None, metavar=f.name.upper(), help=doc)
    p.set_defaults(func=_run)


def resolve_from_args(args: argparse.Namespace):
    """The pipeline entry and the resolved config of parsed ``train`` arguments.

    Raises:
        ValueError: an unknown pipeline, preset or field, a malformed ``--set``, a bad value.
    """
    from ..train import get_pipeline, resolve_config

    entry = get_pipeline(args.pipeline)
    preset = args.preset or next(iter(entry.presets))
    overrides = {k[4:]: v for k, v in vars(args).items() if k.startswith("cfg_") and v is not None}
    for item in args.sets:
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        overrides[key.strip()] = value
    return entry, preset, resolve_config(entry.name, preset, overrides)


def format_config(cfg) -> str:
    """``key = value`` lines of a config, nested fields dotted, in field order."""
    from ..train import config_to_dict
    from ..train.config import flatten_config

    flat = flatten_config(config_to_dict(cfg))
    width = max(len(k) for k in flat)
    return "\n".join(f"  {k:<{width}} = {json.dumps(v)}" for k, v in flat.items() if not k.endswith("._class"))


def _list() -> int:
    from ..train import list_pipelines

    entries = list_pipelines()
    if not entries:
        print("no pipelines registered")
        return 0
    print("pipelines (hoikit train <pipeline> --preset <preset>):")
    width = max(len(e.name) for e in entries)
    for e in entries:
        print(f"  {e.name:<{width}}  {e.description}")
        for name in e.presets:
            c = e.preset(name)
            length = f"{c.steps} steps" if c.steps else f"{c.epochs} epochs"
            print(f"  {'':<{width}}    --preset {name}: {length}, batch {c.batch_size}, lr {c.lr:g}, {c.precision}")
    return 0


def _run(args: argparse.Namespace) -> int:
    for mod in args.imports:
        importlib.import_module(mod)
    if args.list:
        return _list()
    if not args.pipeline:
        raise ValueError("name a pipeline (hoikit train <pipeline> --preset P) or pass --list")
    from ..train import NonFiniteLossError, Trainer

    entry, preset, cfg = resolve_from_args(args)
    main_rank = int(os.environ.get("RANK", "0")) == 0
    if main_rank:
        print(f"hoikit train {entry.name} --preset {preset}: resolved config")
        print(format_config(cfg), flush=True)
    if args.dry_run:
        return 0
    from ..data.checks import check_output_dir

    check_output_dir(cfg.out_dir, "--out-dir")
    try:
        result = Trainer(cfg, entry.factory, name=entry.name).fit()
    except NonFiniteLossError as e:
        print(f"hoikit: training stopped: {e}", file=sys.stderr)
        return 3
    if main_rank:
        losses = ", ".join(f"{k}={v:.4g}" for k, v in result.losses.items())
        print(f"done: {result.step} steps in {result.elapsed_s:.1f} s; last losses {losses}")
        if result.metrics:
            print("metrics: " + ", ".join(f"{k}={v:.4g}" for k, v in result.metrics.items()))
        print(f"checkpoint: {result.checkpoint}\nlog: {result.log_path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m hoikit.cli.train ARGS`` is ``hoikit train ARGS``."""
    from .main import main as hoikit_main

    return hoikit_main(["train", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
