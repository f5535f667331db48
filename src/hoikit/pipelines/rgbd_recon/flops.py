"""Parameter and multiply-accumulate counts of a forward pass, with forward hooks.

Counted: ``nn.Conv1d`` / ``nn.Conv2d`` (``out elements x cin / groups x kernel``), ``nn.Linear``
(``out elements x in_features``), :class:`~hoikit.nn.graph.GraphConv` (the feature transform plus
the propagation: ``B x nnz x cout`` sparse, ``B x N^2 x cout`` dense) and the two attention
products of :class:`~hoikit.nn.attention.MutualAttention` (``Q K^T`` and ``A V`` each way).
Normalisations, activations, pooling and sampling are not counted (as in the usual counters, e.g.
thop / fvcore, whose "FLOPs" are these multiply-accumulates).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from ...nn.attention import MutualAttention
from ...nn.graph import GraphConv

__all__ = ["ComplexityReport", "count_parameters", "count_macs"]


@dataclass
class ComplexityReport:
    """MACs of one forward pass, in total and by top-level child module (``by_module``)."""

    macs: int
    by_module: dict[str, int] = field(default_factory=dict)

    @property
    def gmacs(self) -> float:
        return self.macs / 1e9


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def _macs(m: nn.Module, inputs: tuple, out) -> int:
    if isinstance(m, (nn.Conv1d, nn.Conv2d)):
        k = 1
        for s in m.kernel_size:
            k *= s
        return out.numel() * (m.in_channels // m.groups) * k
    if isinstance(m, nn.Linear):
        return out.numel() * m.in_features
    if isinstance(m, GraphConv):
        x = inputs[0]
        B, N = x.shape[0], x.shape[1]
        prop = m.nnz if m.sparse and m.learned is None else N * N
        return B * N * m.cin * m.cout + B * prop * m.cout
    if isinstance(m, MutualAttention):
        h, o = inputs[0], inputs[1]
        B, nh, no = h.shape[0], h.shape[1], o.shape[1]
        d, c = m.q_h.out_channels, m.v_h.out_channels
        return 2 * B * nh * no * (d + c)
    return 0


def count_macs(model: nn.Module, *args, **kwargs) -> ComplexityReport:
    """Run ``model(*args, **kwargs)`` without gradients and count its multiply-accumulates.

    Returns:
        :class:`ComplexityReport`; ``by_module`` keys are the model's top-level children.
    """
    counts: dict[str, int] = {}
    handles = []
    for top, child in model.named_children():
        for m in child.modules():
            if isinstance(m, (nn.Conv1d, nn.Conv2d, nn.Linear, GraphConv, MutualAttention)):
                def hook(mod, inp, out, top=top):
                    counts[top] = counts.get(top, 0) + _macs(mod, inp, out)
                handles.append(m.register_forward_hook(hook))
    try:
        with torch.no_grad():
            model(*args, **kwargs)
    finally:
        for h in handles:
            h.remove()
    return ComplexityReport(sum(counts.values()), counts)
