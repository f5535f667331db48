"""Entry point of the ``hoikit`` console script."""

from __future__ import annotations

import argparse
import os
import signal
import sys

from .. import __version__
from ..jobs import FolderLockedError, JobStopped, raise_on_signals
from . import eval as eval_cmd
from . import data, hand, train
from . import predict, report, sparse_view, sparse_view_fit

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hoikit", description="hoikit: 3D hand-object interaction perception toolkit.")
    p.add_argument("--version", action="version", version=f"hoikit {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="{hand,data,train,eval,predict,fit,render,report}")
    hand.add_parser(sub)
    data.add_parser(sub)
    train.add_parser(sub)
    eval_cmd.add_parser(sub)
    predict.add_parser(sub)
    f = sub.add_parser("fit", help="fit hand and object poses to observed views (Qu et al. ICCV 2023)",
                       description="Pose fitting commands.")
    fs = f.add_subparsers(dest="fit_cmd", required=True, metavar="{sparse-view}")
    sparse_view_fit.add_fit_parser(fs)
    r = sub.add_parser("render", help="render trained neural hand / object models (Qu et al. ICCV 2023)",
                       description="Rendering commands.")
    rs = r.add_subparsers(dest="render_cmd", required=True, metavar="{sparse-view}")
    sparse_view.add_render_parser(rs)
    report.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run a command. Bad input and an output folder in use by another job: exit 2 with one line;
    SIGINT / SIGTERM: one line saying what was kept, exit 130 / 143."""
    args = build_parser().parse_args(argv)
    try:
        with raise_on_signals():
            return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FolderLockedError) as e:
        print(f"hoikit: error: {e}", file=sys.stderr)
        return 2
    except JobStopped as e:
        print(f"hoikit: {e}", file=sys.stderr, flush=True)
        code = e.exit_code
    except KeyboardInterrupt:
        print("hoikit: interrupted", file=sys.stderr, flush=True)
        code = 130
    if argv is None:  # the process ends now: another Ctrl-C during its shutdown ends it at once, quietly
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, lambda signum, frame: os._exit(128 + signum))
    return code


if __name__ == "__main__":
    sys.exit(main())
