"""Shared helpers of the da_pose tests."""

import torch

from hoikit.train import StepContext

JOINT_LOSSES = ("heat", "pos", "img_adv", "img_l1", "d")


def ctx(step=1, optimizer="generator", phase="joint", losses=JOINT_LOSSES):
    """The StepContext the trainer would pass."""
    return StepContext(step, 0, phase, optimizer, losses, torch.device("cpu"))
