"""Entry point of the ``hoikit`` console script."""

from __future__ import annotations

import argparse
import sys

from .. import __version__
from . import eval as eval_cmd
from . import data, hand, train
from . import predict

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hoikit", description="hoikit: 3D hand-object interaction perception toolkit.")
    p.add_argument("--version", action="version", version=f"hoikit {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="{hand,data,train,eval,predict}")
    hand.add_parser(sub)
    data.add_parser(sub)
    train.add_parser(sub)
    eval_cmd.add_parser(sub)
    predict.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as e:
        print(f"hoikit: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
