"""Graph convolutions over a fixed graph (Kipf and Welling, "Semi-Supervised Classification with
Graph Convolutional Networks", ICLR 2017), with an optional learned adjacency.

A layer computes ``H' = A H W + b`` (Kipf and Welling Eq. 2) for node features ``H (B, N, cin)``,
where ``A`` is a normalised adjacency, typically ``D^-1/2 (A_0 + I) D^-1/2`` of the graph ``A_0``
(the renormalisation trick, their Sec. 2.2). The Sensors 2026 RGB-D paper (Sec. 3.1.2) adds a
data-driven adjacency to the fixed anatomical one ("implicit kinematic constraints"), as the
adaptive graph convolutions of HOPE-Net (Doosti et al. 2020) do: ``A = A_fixed + M`` with ``M`` a
learned ``(N, N)`` matrix that starts at zero (optionally restricted to a mask of node pairs).

Large fixed graphs (the 778- and 1000-vertex meshes) are applied sparsely: only the non-zero
entries of ``A`` are stored and ``A H`` is a gather / ``index_add`` over them, so a layer costs
``O(nnz C)`` instead of ``O(N^2 C)``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

__all__ = ["GraphConv", "GraphResBlock", "graph_propagate"]


def graph_propagate(x: Tensor, rows: Tensor, cols: Tensor, values: Tensor, n: int) -> Tensor:
    """``A x`` for a sparse ``A`` given by its non-zero entries ``A[rows[k], cols[k]] = values[k]``.

    Args:
        x: (B, N, C) node features.
        rows, cols: (nnz,) long indices.
        values: (nnz,) entries, dtype of ``x``.
        n: number of nodes N.

    Returns:
        (B, N, C) with ``out[:, i] = sum_k [rows[k] == i] values[k] x[:, cols[k]]``.
    """
    if x.dim() != 3 or x.shape[1] != n:
        raise ValueError(f"graph features must be (B, {n}, C), got {tuple(x.shape)}")
    msg = x[:, cols, :] * values.to(x.dtype)[None, :, None]
    return torch.zeros_like(x).index_add_(1, rows, msg)


class GraphConv(nn.Module):
    """``H' = A H W + b`` over a fixed normalised adjacency (Kipf and Welling 2017 Eq. 2).

    Args:
        cin, cout: feature channels in and out.
        adjacency: (N, N) normalised adjacency ``A`` (e.g. ``D^-1/2 (A_0 + I) D^-1/2``), stored
            as a buffer.
        learn_adjacency: add a learned ``(N, N)`` matrix ``M`` (zero at initialisation) to ``A``
            (the RGB-D paper's Sec. 3.1.2; HOPE-Net's adaptive graph convolution).
        learn_mask: optional (N, N) bool: the entries of ``M`` that may become non-zero (e.g. the
            hand block only); None: all.
        sparse: apply the fixed ``A`` through its non-zero entries (see :func:`graph_propagate`);
            None: sparse for graphs of more than 64 nodes without a learned adjacency.
        bias: learn ``b``.

    Shapes: ``(B, N, cin) -> (B, N, cout)``.
    """

    def __init__(self, cin: int, cout: int, adjacency: Tensor, learn_adjacency: bool = False,
                 learn_mask: Tensor | None = None, sparse: bool | None = None, bias: bool = True):
        super().__init__()
        if adjacency.dim() != 2 or adjacency.shape[0] != adjacency.shape[1]:
            raise ValueError(f"adjacency must be a square (N, N) matrix, got {tuple(adjacency.shape)}")
        n = int(adjacency.shape[0])
        if learn_mask is not None and tuple(learn_mask.shape) != (n, n):
            raise ValueError(f"learn_mask must have shape ({n}, {n}), got {tuple(learn_mask.shape)}")
        self.cin, self.cout, self.num_nodes = cin, cout, n
        self.sparse = (n > 64 and not learn_adjacency) if sparse is None else bool(sparse)
        A = adjacency.detach().float()
        if self.sparse:
            rows, cols = torch.nonzero(A, as_tuple=True)
            self.register_buffer("rows", rows)
            self.register_buffer("cols", cols)
            self.register_buffer("values", A[rows, cols].clone())
            self.adjacency = None
        else:
            self.register_buffer("adjacency", A.clone())
        if learn_adjacency:
            self.learned = nn.Parameter(torch.zeros(n, n))
            self.register_buffer("learn_mask", (learn_mask if learn_mask is not None else torch.ones(n, n)).float())
        else:
            self.learned = None
        self.weight = nn.Parameter(torch.empty(cin, cout))
        self.bias = nn.Parameter(torch.zeros(cout)) if bias else None
        nn.init.uniform_(self.weight, -1.0 / math.sqrt(cin), 1.0 / math.sqrt(cin))

    @property
    def nnz(self) -> int:
        """Non-zero entries of the fixed adjacency (for FLOP counts)."""
        return int(self.values.numel()) if self.sparse else int((self.adjacency != 0).sum())

    def effective_adjacency(self) -> Tensor:
        """The (N, N) matrix applied: ``A`` plus the masked learned part (dense)."""
        if self.sparse:
            A = torch.zeros(self.num_nodes, self.num_nodes, dtype=self.values.dtype, device=self.values.device)
            A[self.rows, self.cols] = self.values
        else:
            A = self.adjacency
        if self.learned is not None:
            A = A + self.learned * self.learn_mask
        return A

    def forward(self, x: Tensor) -> Tensor:
        if x.dim() != 3 or x.shape[1] != self.num_nodes or x.shape[2] != self.cin:
            raise ValueError(f"GraphConv expects (B, {self.num_nodes}, {self.cin}), got {tuple(x.shape)}")
        h = x @ self.weight.to(x.dtype)
        if self.sparse:
            h = graph_propagate(h, self.rows, self.cols, self.values, self.num_nodes)
        else:
            h = self.effective_adjacency().to(x.dtype) @ h
        return h + self.bias.to(x.dtype) if self.bias is not None else h


class GraphResBlock(nn.Module):
    """Two graph convolutions with a residual shortcut (the graph residual block of Kolotouros et al.
    2019 / Pose2Mesh, Choi et al. 2020): ``x + GC(relu(LN(GC(relu(LN(x))))))``, a linear shortcut
    when the widths differ.

    Shapes: ``(B, N, cin) -> (B, N, cout)``.
    """

    def __init__(self, cin: int, cout: int, adjacency: Tensor, learn_adjacency: bool = False,
                 learn_mask: Tensor | None = None):
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(cin), nn.LayerNorm(cout)
        self.conv1 = GraphConv(cin, cout, adjacency, learn_adjacency, learn_mask)
        self.conv2 = GraphConv(cout, cout, adjacency, learn_adjacency, learn_mask)
        self.skip = nn.Identity() if cin == cout else nn.Linear(cin, cout)

    def forward(self, x: Tensor) -> Tensor:
        h = self.conv1(torch.relu(self.norm1(x)))
        h = self.conv2(torch.relu(self.norm2(h)))
        return self.skip(x) + h
