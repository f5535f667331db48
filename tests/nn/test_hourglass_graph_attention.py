import math

import pytest
import torch
from torch.func import functional_call
from torch.nn import functional as F

from hoikit.nn.attention import MutualAttention, SpatialAttention, scaled_dot_attention
from hoikit.nn.graph import GraphConv, GraphResBlock, graph_propagate
from hoikit.nn.hourglass import BottleneckResidual, Hourglass, StackedHourglass


def _kipf(edges: list[tuple[int, int]], n: int) -> torch.Tensor:
    """D^-1/2 (A + I) D^-1/2 written out entry by entry (test reference)."""
    A = torch.eye(n, dtype=torch.float64)
    for i, j in edges:
        A[i, j] = A[j, i] = 1.0
    d = A.sum(1)
    return torch.tensor([[A[i, j] / math.sqrt(d[i] * d[j]) for j in range(n)] for i in range(n)], dtype=torch.float64)


PATH5 = [(0, 1), (1, 2), (2, 3), (3, 4), (1, 4)]


# ------------------------------------------------------------------------------------- hourglass
def test_stacked_hourglass_shapes_heads_and_errors():
    net = StackedHourglass(in_channels=1, channels=16, stacks=2, depth=2, head_channels=5)
    out = net(torch.rand(2, 1, 32, 48))
    assert out.features.shape == (2, 16, 8, 12) and len(out.stacks) == 2 and out.stacks[-1] is out.features
    assert [h.shape for h in out.heads] == [(2, 5, 8, 12)] * 2
    assert StackedHourglass(3, 8, 1, 1)(torch.rand(1, 3, 8, 8)).heads == []
    with pytest.raises(ValueError, match="divisible by 16"):
        net(torch.rand(1, 1, 36, 32))
    with pytest.raises(ValueError, match=r"\(B, 1, H, W\)"):
        net(torch.rand(1, 3, 32, 32))
    with pytest.raises(ValueError, match="depth"):
        Hourglass(8, 0)


def test_hourglass_is_skip_plus_upsampled_low_branch():
    """Newell et al. Sec. 3.1: out = up(x) + nearest_upsample(low3(low2(low1(maxpool(x)))))."""
    hg = Hourglass(8, depth=2).eval()
    x = torch.randn(2, 8, 8, 8)
    low = hg.low3(hg.low2(hg.low1(F.max_pool2d(x, 2))))
    ref = hg.up(x) + low.repeat_interleave(2, -1).repeat_interleave(2, -2)
    torch.testing.assert_close(hg(x), ref)
    r = BottleneckResidual(8, 4)
    torch.testing.assert_close(r(x), r.skip(x) + r.body(x))


def test_hourglass_receptive_field_is_global():
    """With depth 3 at a quarter of a 32x32 input the bottom level is 1x1, so one output cell sees
    the opposite corner of the image (a plain 3-conv stack would not)."""
    net = StackedHourglass(1, 8, stacks=1, depth=3).double()
    x = torch.rand(1, 1, 32, 32, dtype=torch.float64, requires_grad=True)
    net(x).features[0, :, 0, 0].sum().backward()
    assert x.grad[0, 0, -4:, -4:].abs().sum() > 0


# ------------------------------------------------------------------------------------- graph conv
def test_graph_conv_matches_per_node_neighbour_sum():
    """Kipf & Welling Eq. 2 per node: h'_i = sum_{j in N(i) + i} h_j W / sqrt(d_i d_j) + b."""
    A = _kipf(PATH5, 5)
    gc = GraphConv(3, 4, A).double()
    with torch.no_grad():
        gc.bias.normal_()
    x = torch.randn(2, 5, 3, dtype=torch.float64)
    deg = {i: 1 + sum(i in e for e in PATH5) for i in range(5)}
    nbrs = {i: [i] + [b if a == i else a for a, b in PATH5 if i in (a, b)] for i in range(5)}
    ref = torch.stack([sum(x[:, j] @ gc.weight / math.sqrt(deg[i] * deg[j]) for j in nbrs[i]) + gc.bias
                       for i in range(5)], 1)
    torch.testing.assert_close(gc(x), ref)


def test_graph_conv_sparse_equals_dense_and_propagate():
    n = 80
    edges = [(i, (i + 1) % n) for i in range(n)] + [(i, (i + 7) % n) for i in range(0, n, 3)]
    A = _kipf(edges, n)
    dense = GraphConv(6, 5, A, sparse=False).double()
    sparse = GraphConv(6, 5, A).double()
    assert sparse.sparse and not dense.sparse and sparse.nnz == dense.nnz == n + 2 * len(set(map(tuple, map(sorted, edges))))
    with torch.no_grad():
        sparse.weight.copy_(dense.weight)
        dense.bias.normal_()
        sparse.bias.copy_(dense.bias)
    x = torch.randn(3, n, 6, dtype=torch.float64)
    torch.testing.assert_close(sparse(x), dense(x))
    r, c = torch.nonzero(A, as_tuple=True)
    torch.testing.assert_close(graph_propagate(x, r, c, A[r, c], n), A @ x)
    torch.testing.assert_close(sparse.effective_adjacency(), A)


def test_graph_conv_gradcheck_float64():
    A = _kipf(PATH5, 5)
    gc = GraphConv(3, 2, A, learn_adjacency=True).double()
    with torch.no_grad():
        gc.learned.normal_(0, 0.1)
    x = torch.randn(2, 5, 3, dtype=torch.float64, requires_grad=True)
    w = gc.weight.detach().clone().requires_grad_()
    m = gc.learned.detach().clone().requires_grad_()

    def f(x, w, m):  # the module's own forward, differentiated w.r.t. input, weight and learned adjacency
        return functional_call(gc, {"weight": w, "learned": m, "bias": gc.bias}, (x,))

    assert torch.autograd.gradcheck(f, (x, w, m))
    sp = GraphConv(3, 2, _kipf([(i, i + 1) for i in range(69)], 70)).double()
    xs = torch.randn(1, 70, 3, dtype=torch.float64, requires_grad=True)
    assert sp.sparse and torch.autograd.gradcheck(sp, (xs,))


def test_learned_adjacency_starts_at_fixed_and_respects_mask():
    A = _kipf(PATH5, 5).float()
    mask = torch.zeros(5, 5, dtype=torch.bool)
    mask[:3, :3] = True
    gc = GraphConv(2, 2, A, learn_adjacency=True, learn_mask=mask)
    plain = GraphConv(2, 2, A)
    plain.load_state_dict({k: v for k, v in gc.state_dict().items() if k in plain.state_dict()})
    x = torch.randn(1, 5, 2)
    torch.testing.assert_close(gc(x), plain(x))  # M = 0 at initialisation
    gc(x).pow(2).sum().backward()
    assert gc.learned.grad[:3, :3].abs().sum() > 0
    with torch.no_grad():
        gc.learned.fill_(1.0)
    eff = gc.effective_adjacency()
    torch.testing.assert_close(eff - A, mask.float())


def test_graph_errors_and_res_block():
    A = _kipf(PATH5, 5).float()
    with pytest.raises(ValueError, match="square"):
        GraphConv(2, 2, torch.zeros(5, 4))
    with pytest.raises(ValueError, match=r"\(B, 5, 2\)"):
        GraphConv(2, 2, A)(torch.zeros(1, 4, 2))
    with pytest.raises(ValueError, match="learn_mask"):
        GraphConv(2, 2, A, True, torch.ones(4, 4, dtype=torch.bool))
    blk = GraphResBlock(4, 6, A)
    x = torch.randn(2, 5, 4)
    out = blk(x)
    assert out.shape == (2, 5, 6)
    h = blk.conv2(torch.relu(blk.norm2(blk.conv1(torch.relu(blk.norm1(x))))))
    torch.testing.assert_close(out, blk.skip(x) + h)


# ------------------------------------------------------------------------------------- attention
def test_spatial_attention_analytic_and_gradcheck():
    """With a 1x1 kernel (w_avg, w_max) the map is sigmoid(w_avg mean_c + w_max max_c) exactly."""
    sa = SpatialAttention(kernel=1).double()
    with torch.no_grad():
        sa.conv.weight.copy_(torch.tensor([0.7, -1.3], dtype=torch.float64).view(1, 2, 1, 1))
    x = torch.randn(2, 5, 4, 3, dtype=torch.float64)
    m = torch.sigmoid(0.7 * x.mean(1, keepdim=True) - 1.3 * x.amax(1, keepdim=True))
    torch.testing.assert_close(sa.weights(x), m)
    torch.testing.assert_close(sa(x), m * x)
    sa7 = SpatialAttention().double()
    assert sa7.conv.weight.shape == (1, 2, 7, 7)
    xg = torch.randn(1, 3, 6, 6, dtype=torch.float64, requires_grad=True)
    xg = xg + torch.linspace(0, 1, 3, dtype=torch.float64).view(1, 3, 1, 1)  # distinct maxima (max is kinked at ties)
    assert torch.autograd.gradcheck(sa7, (xg.detach().requires_grad_(),))
    with pytest.raises(ValueError, match="odd"):
        SpatialAttention(4)


def test_mutual_attention_reference_and_invariants():
    torch.manual_seed(1)
    ma = MutualAttention(6, attn_channels=4, fusion_hidden=5).double()
    h = torch.randn(2, 7, 6, dtype=torch.float64)
    o = torch.randn(2, 9, 6, dtype=torch.float64)
    out = ma(h, o, return_weights=True)
    assert out.hand.shape == h.shape and out.object.shape == o.shape
    assert out.object_to_hand.shape == (2, 7, 9) and out.hand_to_object.shape == (2, 9, 7)
    torch.testing.assert_close(out.object_to_hand.sum(-1), torch.ones(2, 7, dtype=torch.float64))

    def lin(conv, x):  # a kernel-1 Conv1d is a per-node linear map
        return x @ conv.weight[:, :, 0].T + conv.bias

    q, k, v = lin(ma.q_h, h), lin(ma.k_o, o), lin(ma.v_o, o)
    w = torch.softmax(torch.einsum("bnd,bmd->bnm", q, k) / 2.0, -1)  # sqrt(4) = 2
    agg = torch.einsum("bnm,bmc->bnc", w, v)
    f = lin(ma.f_h[2], torch.relu(lin(ma.f_h[0], torch.cat([h, agg], -1))))
    torch.testing.assert_close(out.hand, h + f)
    # permuting the object nodes permutes the object output and leaves the hand output unchanged
    perm = torch.randperm(9)
    out_p = ma(h, o[:, perm])
    torch.testing.assert_close(out_p.hand, out.hand)
    torch.testing.assert_close(out_p.object, out.object[:, perm])
    a, b = scaled_dot_attention(q, k, v)
    torch.testing.assert_close(a, agg) and torch.testing.assert_close(b, w)


def test_mutual_attention_gradcheck_and_errors():
    ma = MutualAttention(3, fusion_hidden=4).double()
    h = torch.randn(1, 4, 3, dtype=torch.float64, requires_grad=True)
    o = torch.randn(1, 5, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: torch.cat([x.flatten() for x in (ma(a, b).hand, ma(a, b).object)]), (h, o))
    with pytest.raises(ValueError, match="MutualAttention expects"):
        ma(torch.zeros(1, 4, 3), torch.zeros(1, 5, 2))
    with pytest.raises(ValueError, match="expected q"):
        scaled_dot_attention(torch.zeros(1, 2, 3), torch.zeros(1, 4, 2), torch.zeros(1, 4, 5))
