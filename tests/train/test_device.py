"""Device names (hoikit.train.device): parsed once for training and for every command that loads a model."""

import pytest
import torch

from hoikit.train.device import parse_device, resolve_device


def test_parse_device_accepts_the_names_and_nothing_else():
    assert parse_device("auto") is None
    assert parse_device("cpu") == torch.device("cpu") and parse_device("cuda:1") == torch.device("cuda", 1)
    for bad in ("bogus", "", "cpu:3", "gpu", "cuda:x", "xla", None):
        with pytest.raises(ValueError, match=r"--device .*: not a device; fix: use auto, cpu, cuda, cuda:N or mps"):
            parse_device(bad)
    with pytest.raises(ValueError, match="^device 'nope'"):
        parse_device("nope", "device")


def test_resolve_device():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    n = torch.cuda.device_count()
    with pytest.raises(ValueError, match=r"--device cuda:99: (CUDA is not available|this machine has)"):
        resolve_device("cuda:99")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="--device cuda: CUDA is not available .*; fix: use cpu or auto"):
            resolve_device("cuda")
    else:
        assert resolve_device("cuda", local_rank=n - 1) == torch.device("cuda", n - 1)
