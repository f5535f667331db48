"""Device names as users give them (``auto``, ``cpu``, ``cuda``, ``cuda:N``, ``mps``): checked once,
for the training loop and for every command that loads a model."""

from __future__ import annotations

import torch

__all__ = ["DEVICE_CHOICES", "parse_device", "resolve_device"]

#: What a device option accepts, for messages and help texts.
DEVICE_CHOICES = "auto, cpu, cuda, cuda:N or mps"


def parse_device(name: str, what: str = "--device") -> torch.device | None:
    """The :class:`torch.device` a name asks for (None for ``auto``), without checking that this
    machine has it: a configuration made on one machine may run on another.

    Raises:
        ValueError: not a device name of :data:`DEVICE_CHOICES`.
    """
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"{what} {name!r}: not a device; fix: use {DEVICE_CHOICES}")
    if name == "auto":
        return None
    try:
        d = torch.device(name)
    except (RuntimeError, ValueError):
        d = None
    if d is None or d.type not in ("cpu", "cuda", "mps") or (d.type != "cuda" and d.index not in (None, 0)):
        raise ValueError(f"{what} {name!r}: not a device; fix: use {DEVICE_CHOICES}")
    return d


def resolve_device(name: str, what: str = "--device", local_rank: int | None = None) -> torch.device:
    """The device to run on: ``auto`` is CUDA when available, else the CPU; ``cuda`` is
    ``cuda:local_rank`` when ``local_rank`` is given (a DDP rank's GPU).

    Raises:
        ValueError: not a device name, or a device this machine or torch build lacks.
    """
    d = parse_device(name, what)
    if d is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if d.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"{what} {name}: CUDA is not available (torch {torch.__version__}, "
                             f"{'no CUDA build' if torch.version.cuda is None else 'no GPU found'}); "
                             "fix: use cpu or auto")
        if d.index is None and local_rank is not None:
            d = torch.device("cuda", local_rank)
        if d.index is not None and d.index >= torch.cuda.device_count():
            raise ValueError(f"{what} {name}: this machine has {torch.cuda.device_count()} CUDA device(s); "
                             f"fix: use cuda:0..cuda:{torch.cuda.device_count() - 1}, or auto")
    if d.type == "mps" and not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
        raise ValueError(f"{what} {name}: MPS is not available on this machine; fix: use cpu or auto")
    return d
