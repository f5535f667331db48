"""A multi-layer perceptron with a configurable last-layer initialisation."""

from __future__ import annotations

from typing import Sequence

from torch import Tensor, nn

__all__ = ["MLP"]


class MLP(nn.Module):
    """``Linear -> ReLU -> ... -> Linear``.

    Args:
        cin: input features.
        hidden: widths of the hidden layers (may be empty: one linear layer).
        cout: output features.
        dropout: dropout after each hidden activation.
        last_scale: the last layer's weights are scaled by this after the default initialisation and
            its bias zeroed, so a regression head starts near zero (its mean) while every earlier
            layer still receives gradient (a zero last layer would block it).

    Shapes: ``(B, cin) -> (B, cout)``.
    """

    def __init__(self, cin: int, hidden: Sequence[int], cout: int, dropout: float = 0.0, last_scale: float = 1.0):
        super().__init__()
        layers, c = [], cin
        for h in hidden:
            layers += [nn.Linear(c, h), nn.ReLU(inplace=True)]
            if dropout:
                layers.append(nn.Dropout(dropout))
            c = h
        last = nn.Linear(c, cout)
        if last_scale != 1.0:
            last.weight.data.mul_(last_scale)
            last.bias.data.zero_()
        layers.append(last)
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        if x.dim() != 2:
            raise ValueError(f"MLP expects (B, features), got {tuple(x.shape)}")
        return self.net(x)
