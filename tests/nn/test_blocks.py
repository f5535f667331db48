import pytest
import torch

from hoikit.nn import (
    MLP, ConvBlock, ConvEncoder, ConvolutionalPoseMachine, EncoderDecoder, PatchDiscriminator, ResidualBlock,
    gaussian_heatmaps, heatmap_argmax, heatmap_to_image, image_to_heatmap, norm_layer,
)


@pytest.mark.parametrize("size", [64, 128, 256])
def test_cpm_shapes_8x(size):
    cpm = ConvolutionalPoseMachine(widths=(8, 8, 16), convs_per_level=1, feature_channels=128, stages=3,
                                   stage_channels=16, stage_depth=1, stage_kernel=3)
    out = cpm(torch.rand(2, 3, size, size))
    s = size // 8
    assert out.features.shape == (2, 128, s, s)
    assert out.heatmaps.shape == (2, 21, s, s)
    assert len(out.stages) == 3 and out.stages[-1] is out.heatmaps


def test_cpm_paper_sizes_at_256():
    """Baek et al. (CVPR 2020), Sec. 3.1 / Table 1: at 256x256, f is 128x32x32 and h is 21x32x32 (3 stages, 7x7)."""
    cpm = ConvolutionalPoseMachine()  # defaults are the paper's sizes
    with torch.no_grad():
        out = cpm(torch.rand(1, 3, 256, 256))
    assert out.features.shape == (1, 128, 32, 32) and out.heatmaps.shape == (1, 21, 32, 32)
    assert cpm.downsample == 8 and len(out.stages) == 3


def test_cpm_rejects_bad_input():
    cpm = ConvolutionalPoseMachine(widths=(4, 4, 4), feature_channels=8, stage_channels=8, stage_depth=1, stage_kernel=3)
    with pytest.raises(ValueError, match="divisible by 8"):
        cpm(torch.rand(1, 3, 60, 64))
    with pytest.raises(ValueError, match="odd stage_kernel"):
        ConvolutionalPoseMachine(stage_kernel=4)


def test_blocks_shapes():
    assert ConvBlock(3, 8, 3, 2)(torch.rand(2, 3, 16, 16)).shape == (2, 8, 8, 8)
    assert ResidualBlock(8)(torch.rand(2, 8, 5, 5)).shape == (2, 8, 5, 5)
    enc = ConvEncoder(5, (8, 16), pool=4)
    for s in (8, 32):  # the flattened size does not depend on the resolution
        assert enc(torch.rand(2, 5, s, s)).shape == (2, enc.out_features) == (2, 16 * 16)
    g = EncoderDecoder(10, 3, base=8, down=1, residual=1, upsample=3)
    y = g(torch.rand(2, 10, 4, 4))
    assert y.shape == (2, 3, 32, 32) and y.min() >= 0 and y.max() <= 1
    d = PatchDiscriminator(3, base=8, layers=3)
    assert d(torch.rand(2, 3, 64, 64)).shape == (2, 1, 8, 8)
    assert d.score(torch.rand(2, 3, 64, 64)).shape == (2,)


def test_mlp_last_scale_and_errors():
    m = MLP(4, (8,), 3, last_scale=0.0)
    assert torch.equal(m(torch.rand(5, 4)), torch.zeros(5, 3))
    with pytest.raises(ValueError, match=r"\(B, features\)"):
        m(torch.rand(4))
    with pytest.raises(ValueError, match="norm must be one of"):
        norm_layer("layer", 8)
    assert isinstance(norm_layer("group", 12), torch.nn.GroupNorm) and norm_layer("group", 12).num_groups == 6


@pytest.mark.parametrize("stride", [1, 4, 8])
def test_heatmap_round_trip_is_exact(stride):
    """A sampled Gaussian's log is quadratic along each axis: the sub-pixel read-out is exact."""
    g = torch.Generator().manual_seed(0)
    h = w = 16
    cells = 2.0 + 11.0 * torch.rand(3, 21, 2, generator=g, dtype=torch.float64)  # away from the border
    pts = heatmap_to_image(cells, stride)
    hm = gaussian_heatmaps(pts, (h, w), stride, sigma=1.3)
    assert hm.shape == (3, 21, h, w)
    assert torch.allclose(hm.amax((2, 3)), torch.exp(-((cells - cells.round()) ** 2).sum(-1) / (2 * 1.3**2)))
    peaks = heatmap_argmax(hm, stride)
    assert torch.allclose(peaks.points, pts, atol=1e-8 * stride)
    assert torch.allclose(image_to_heatmap(peaks.points, stride), cells, atol=1e-8)


def test_heatmap_pixel_convention():
    # Image pixel (s - 1) / 2 is the centre of heatmap cell 0; a peak on the border keeps its integer cell.
    hm = gaussian_heatmaps(torch.tensor([[[3.5, 3.5 + 8.0]]]), (4, 4), 8, 1.0)
    assert hm[0, 0].argmax() == 1 * 4 + 0 and torch.isclose(hm.max(), torch.tensor(1.0))
    pk = heatmap_argmax(hm, 8)
    assert torch.allclose(pk.points, torch.tensor([[[3.5, 11.5]]]))
    with pytest.raises(ValueError):
        gaussian_heatmaps(torch.zeros(1, 21, 3), (4, 4), 8)
    with pytest.raises(ValueError):
        heatmap_argmax(torch.zeros(21, 4, 4))
