"""hoikit.nn.encoding: NeRF positional encoding."""

import math

import pytest
import torch

from hoikit.nn.encoding import PositionalEncoding, encoding_dim, positional_encoding


def test_values_layout_and_width():
    x = torch.tensor([[0.25, -0.5]], dtype=torch.float64)
    e = positional_encoding(x, 3)
    assert e.shape == (1, encoding_dim(2, 3)) == (1, 14)
    expect = [0.25, -0.5]
    for k in range(3):
        f = math.pi * 2**k
        expect += [math.sin(f * 0.25), math.sin(-f * 0.5), math.cos(f * 0.25), math.cos(-f * 0.5)]
    torch.testing.assert_close(e[0], torch.tensor(expect, dtype=torch.float64))
    e2 = positional_encoding(x, 2, include_input=False, base=1.0)
    torch.testing.assert_close(e2[0, :2], torch.sin(x[0]))
    assert torch.equal(positional_encoding(x, 0), x)


def test_module_batch_dims_and_errors():
    pe = PositionalEncoding(3, 4)
    x = torch.randn(2, 5, 3)
    y = pe(x)
    assert y.shape == (2, 5, pe.out_dim) and pe.out_dim == 27
    torch.testing.assert_close(y[1, 2], positional_encoding(x[1, 2], 4))
    with pytest.raises(ValueError, match="expected"):
        pe(torch.randn(4, 2))
    with pytest.raises(ValueError, match="empty"):
        PositionalEncoding(3, 0, include_input=False)


def test_gradcheck():
    x = torch.randn(4, 3, dtype=torch.float64, requires_grad=True)
    torch.autograd.gradcheck(lambda t: positional_encoding(t, 3), (x,))
