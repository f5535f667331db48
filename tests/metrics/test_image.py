import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from skimage.metrics import structural_similarity

from hoikit.metrics.image import LPIPS, lpips, psnr, ssim


def rand_images(shape, seed, dtype=torch.float64):
    return torch.rand(shape, generator=torch.Generator().manual_seed(seed), dtype=dtype)


def smooth_images(B, C, H, W, seed, dtype=torch.float64):
    """Sums of random low-frequency sinusoids, scaled into [0, 1]."""
    g = torch.Generator().manual_seed(seed)
    y, x = torch.meshgrid(torch.arange(H, dtype=dtype), torch.arange(W, dtype=dtype), indexing="ij")
    out = torch.zeros(B, C, H, W, dtype=dtype)
    for _ in range(4):
        fy, fx, ph = torch.rand(3, B, C, 1, 1, generator=g, dtype=dtype)
        out += torch.sin(0.3 * fy * y + 0.3 * fx * x + 6.28 * ph)
    return (out - out.amin((2, 3), keepdim=True)) / (out.amax((2, 3), keepdim=True) - out.amin((2, 3), keepdim=True))


def skimage_ssim(pred, gt, channel=True):
    """structural_similarity per batch item with Wang et al.'s settings."""
    vals = []
    for p, g in zip(pred.numpy(), gt.numpy()):
        if channel:
            vals.append(structural_similarity(p, g, gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
                                              data_range=1.0, channel_axis=0))
        else:
            vals.append(structural_similarity(p[0], g[0], gaussian_weights=True, sigma=1.5,
                                              use_sample_covariance=False, data_range=1.0))
    return np.array(vals)


# ----------------------------------------------------------------------------- PSNR
def test_psnr_constant_offset_is_analytic():
    gt = torch.full((2, 3, 8, 9), 0.5, dtype=torch.float64)
    pred = gt + torch.tensor([0.1, 0.01], dtype=torch.float64).view(2, 1, 1, 1)
    assert torch.allclose(psnr(pred, gt), torch.tensor([20.0, 40.0], dtype=torch.float64), atol=1e-9)
    out32 = psnr(pred.float(), gt.float())
    assert out32.dtype == torch.float32 and out32.shape == (2,)
    assert torch.allclose(out32, torch.tensor([20.0, 40.0]), atol=1e-3)
    # data_range 255: an offset of 25.5 is again 20 dB
    assert psnr(pred[:1] * 255, gt[:1] * 255, data_range=255.0).item() == pytest.approx(20.0, abs=1e-9)


def test_psnr_identical_is_inf():
    x = rand_images((2, 3, 5, 5), 0)
    assert torch.isinf(psnr(x, x)).all()


def test_psnr_mask_ignores_outside_pixels():
    gt = rand_images((2, 3, 10, 12), 1) * 0.8
    mask = torch.zeros(2, 1, 10, 12)
    mask[0, :, 2:6, 3:9] = 1
    mask[1, :, 7:, :4] = 1
    pred = torch.where(mask.bool(), gt + 0.1, rand_images((2, 3, 10, 12), 2))  # garbage outside
    assert torch.allclose(psnr(pred, gt, mask), torch.full((2,), 20.0, dtype=torch.float64), atol=1e-9)
    assert torch.allclose(psnr(pred, gt, mask.bool()), psnr(pred, gt, mask))
    # a non-uniform error: the MSE over masked pixels and channels
    pred2 = rand_images((2, 3, 10, 12), 3)
    m = mask.bool().expand(-1, 3, -1, -1)
    mse = torch.stack([((pred2[b] - gt[b])[m[b]] ** 2).mean() for b in range(2)])
    assert torch.allclose(psnr(pred2, gt, mask), 10 * torch.log10(1 / mse))
    assert torch.allclose(psnr(pred2, gt, torch.ones(2, 1, 10, 12)), psnr(pred2, gt))


def test_psnr_bad_inputs():
    x = rand_images((1, 3, 6, 6), 4)
    with pytest.raises(ValueError, match="same shape"):
        psnr(x, x[..., :5])
    with pytest.raises(ValueError, match=r"\(B, C, H, W\)"):
        psnr(x[0], x[0])
    bad = x.clone()
    bad[0, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        psnr(bad, x)
    with pytest.raises(ValueError, match=r"\[0, 1"):
        psnr(x + 0.5, x)
    assert torch.isfinite(psnr((x + 1e-7).clamp_min(1e-7) * (1 + 1e-7), x)).all()  # tiny float error is fine
    with pytest.raises(ValueError, match="no pixel"):
        psnr(x, x * 0.5, torch.zeros(1, 1, 6, 6))
    with pytest.raises(ValueError, match="mask must have shape"):
        psnr(x, x * 0.5, torch.ones(1, 3, 6, 6))
    with pytest.raises(ValueError, match="0 or 1"):
        psnr(x, x * 0.5, torch.full((1, 1, 6, 6), 0.5))
    with pytest.raises(ValueError, match="float"):
        psnr((x * 255).to(torch.uint8), (x * 255).to(torch.uint8), data_range=255)


# ----------------------------------------------------------------------------- SSIM
def test_ssim_identical_is_one():
    x = rand_images((2, 3, 16, 20), 5)
    assert torch.allclose(ssim(x, x), torch.ones(2, dtype=torch.float64), atol=1e-12)
    assert ssim(x.float(), x.float()).dtype == torch.float32


@pytest.mark.parametrize("kind", ["random", "smooth"])
def test_ssim_matches_skimage(kind):
    if kind == "random":
        gt = rand_images((3, 3, 24, 31), 6)
        pred = (gt + 0.2 * (rand_images((3, 3, 24, 31), 7) - 0.5)).clamp(0, 1)
        pred[2] = rand_images((3, 24, 31), 8)  # unrelated image, SSIM near 0
    else:
        gt = smooth_images(3, 3, 33, 27, 9)
        pred = (0.9 * gt + 0.1 * smooth_images(3, 3, 33, 27, 10)).clamp(0, 1)
    ref = skimage_ssim(pred, gt)
    assert np.abs(ssim(pred, gt).numpy() - ref).max() < 1e-10  # float64: the same computation
    assert np.abs(ssim(pred.float(), gt.float()).double().numpy() - ref).max() < 1e-4
    # per channel: each channel alone is skimage's grayscale SSIM; the RGB value is their mean
    per = [ssim(pred[:, c:c + 1], gt[:, c:c + 1]).numpy() for c in range(3)]
    for c in range(3):
        assert np.abs(per[c] - skimage_ssim(pred[:, c:c + 1], gt[:, c:c + 1], channel=False)).max() < 1e-10
    assert np.allclose(np.mean(per, 0), ref, atol=1e-12)


def test_ssim_mask_averages_the_map_over_masked_centres():
    gt = smooth_images(1, 3, 20, 22, 11)
    pred = (gt + 0.1 * (rand_images((1, 3, 20, 22), 12) - 0.5)).clamp(0, 1)
    mask = torch.zeros(1, 1, 20, 22)
    mask[..., 3:12, 6:20] = 1
    maps = [structural_similarity(pred[0, c].numpy(), gt[0, c].numpy(), gaussian_weights=True, sigma=1.5,
                                  use_sample_covariance=False, data_range=1.0, full=True)[1] for c in range(3)]
    m = mask[0, 0].numpy().astype(bool)[5:-5, 5:-5]
    ref = np.mean([s[5:-5, 5:-5][m].mean() for s in maps])
    assert ssim(pred, gt, mask).item() == pytest.approx(ref, abs=1e-10)
    assert torch.allclose(ssim(pred, gt, torch.ones(1, 1, 20, 22)), ssim(pred, gt))
    border_only = torch.zeros(1, 1, 20, 22)
    border_only[..., :5, :] = 1
    with pytest.raises(ValueError, match="no pixel"):
        ssim(pred, gt, border_only)


def test_ssim_gradcheck():
    pred = (0.1 + 0.8 * rand_images((1, 2, 12, 13), 13)).requires_grad_()
    gt = (0.1 + 0.8 * rand_images((1, 2, 12, 13), 14)).requires_grad_()
    mask = torch.zeros(1, 1, 12, 13, dtype=torch.float64)
    mask[..., 4:9, 5:8] = 1
    assert torch.autograd.gradcheck(ssim, (pred, gt))
    assert torch.autograd.gradcheck(lambda p, g: ssim(p, g, mask), (pred, gt))


def test_ssim_bad_inputs():
    x = rand_images((1, 3, 10, 16), 15)
    with pytest.raises(ValueError, match="at least 11x11"):
        ssim(x, x)
    y = rand_images((1, 3, 12, 12), 16)
    with pytest.raises(ValueError, match="same shape"):
        ssim(y, y[:, :2])
    with pytest.raises(ValueError, match=r"\[0, 1"):
        ssim(y, -y)
    with pytest.raises(ValueError, match="same shape|share dtype"):
        ssim(y, y.float())


# ----------------------------------------------------------------------------- LPIPS
ALEX_CONVS = {0: (64, 3, 11), 3: (192, 64, 5), 6: (384, 192, 3), 8: (256, 384, 3), 10: (256, 256, 3)}
VGG_BLOCKS = [[0, 2], [5, 7], [10, 12, 14], [17, 19, 21], [24, 26, 28]]
VGG_CHANNELS = [64, 128, 256, 512, 512]
LIN_CHANNELS = {"alex": [64, 192, 384, 256, 256], "vgg": VGG_CHANNELS}


def vgg_convs():
    convs, c_in = {}, 3
    for block, c_out in zip(VGG_BLOCKS, VGG_CHANNELS):
        for i in block:
            convs[i] = (c_out, c_in, 3)
            c_in = c_out
    return convs


def random_backbone(kind, seed):
    """A state dict with torchvision's key names and shapes, He-initialised random values."""
    g = torch.Generator().manual_seed(seed)
    sd = {}
    for i, (o, c, k) in (ALEX_CONVS if kind == "alex" else vgg_convs()).items():
        sd[f"features.{i}.weight"] = torch.randn(o, c, k, k, generator=g) * math.sqrt(2.0 / (c * k * k))
        sd[f"features.{i}.bias"] = 0.1 * torch.randn(o, generator=g)
    return sd


def random_linear(kind, seed):
    g = torch.Generator().manual_seed(seed)
    return {f"lin{i}.model.1.weight": torch.rand(1, c, 1, 1, generator=g) for i, c in enumerate(LIN_CHANNELS[kind])}


@pytest.fixture(scope="module")
def weight_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("lpips")
    files = {}
    for j, kind in enumerate(["alex", "vgg"]):
        bsd, lsd = random_backbone(kind, 100 + j), random_linear(kind, 200 + j)
        if kind == "alex":  # torchvision's file also holds the classifier; it must be ignored
            for i in (1, 4, 6):
                bsd[f"classifier.{i}.weight"], bsd[f"classifier.{i}.bias"] = torch.zeros(3, 2), torch.zeros(3)
        bp, lp = d / f"{kind}_backbone.pth", d / f"{kind}_lin.pth"
        torch.save(bsd, bp)
        torch.save(lsd, lp)
        files[kind] = (bp, lp, bsd, lsd)
    return files


def reference_features(kind, x, sd):
    """The five tapped activations, written out layer by layer."""
    w = lambda i: (sd[f"features.{i}.weight"].to(x.dtype), sd[f"features.{i}.bias"].to(x.dtype))  # noqa: E731
    feats = []
    if kind == "alex":
        h = F.relu(F.conv2d(x, *w(0), stride=4, padding=2))
        feats.append(h)
        h = F.relu(F.conv2d(F.max_pool2d(h, kernel_size=3, stride=2), *w(3), padding=2))
        feats.append(h)
        h = F.relu(F.conv2d(F.max_pool2d(h, kernel_size=3, stride=2), *w(6), padding=1))
        feats.append(h)
        h = F.relu(F.conv2d(h, *w(8), padding=1))
        feats.append(h)
        h = F.relu(F.conv2d(h, *w(10), padding=1))
        feats.append(h)
        return feats
    h = x
    for b, block in enumerate(VGG_BLOCKS):
        if b:
            h = F.max_pool2d(h, kernel_size=2, stride=2)
        for i in block:
            h = F.relu(F.conv2d(h, *w(i), padding=1))
        feats.append(h)
    return feats


def reference_lpips(kind, pred, gt, bsd, lsd):
    shift = torch.tensor([-0.030, -0.088, -0.188], dtype=pred.dtype).view(1, 3, 1, 1)
    scale = torch.tensor([0.458, 0.448, 0.450], dtype=pred.dtype).view(1, 3, 1, 1)
    f0 = reference_features(kind, ((2 * pred - 1) - shift) / scale, bsd)
    f1 = reference_features(kind, ((2 * gt - 1) - shift) / scale, bsd)
    total = torch.zeros(pred.shape[0], dtype=pred.dtype)
    for i, (a, b) in enumerate(zip(f0, f1)):
        a = a / (torch.sqrt((a**2).sum(1, keepdim=True)) + 1e-10)
        b = b / (torch.sqrt((b**2).sum(1, keepdim=True)) + 1e-10)
        weighted = ((a - b) ** 2 * lsd[f"lin{i}.model.1.weight"].to(pred.dtype)).sum(1)  # (B, h, w)
        total += weighted.mean((1, 2))
    return total


@pytest.mark.parametrize("kind", ["alex", "vgg"])
def test_lpips_matches_reference(kind, weight_files):
    bp, lp, bsd, lsd = weight_files[kind]
    model = LPIPS(kind, backbone_weights=bp, linear_weights=lp)
    assert not any(p.requires_grad for p in model.parameters())
    gt = smooth_images(2, 3, 40, 36, 20)
    pred = (gt + 0.3 * (rand_images((2, 3, 40, 36), 21) - 0.5)).clamp(0, 1)
    ref = reference_lpips(kind, pred, gt, bsd, lsd)
    assert (ref > 1e-3).all()
    out32 = model(pred.float(), gt.float())
    assert out32.shape == (2,) and out32.dtype == torch.float32
    assert torch.allclose(out32.double(), ref, atol=1e-5, rtol=1e-5)
    model64 = model.double()
    assert torch.allclose(model64(pred, gt), ref, atol=1e-10)
    assert torch.equal(lpips(pred, gt, model64), model64(pred, gt))
    model64.train()  # no dropout: train mode gives the same value
    assert torch.equal(model64(pred, gt), lpips(pred, gt, model64))
    assert torch.allclose(model64(gt, gt), torch.zeros(2, dtype=torch.float64), atol=1e-12)
    p = pred.clone().requires_grad_()
    model64(p, gt).sum().backward()
    assert torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0


def test_lpips_missing_files_name_both(weight_files, tmp_path):
    bp, lp, _, _ = weight_files["alex"]
    for kwargs in ({}, {"backbone_weights": bp}, {"linear_weights": lp},
                   {"backbone_weights": tmp_path / "nope.pth", "linear_weights": lp}):
        with pytest.raises(FileNotFoundError) as e:
            LPIPS("alex", **kwargs)
        msg = str(e.value)
        assert "alexnet-owt-7be5be79.pth" in msg and "weights/v0.1/alex.pth" in msg
    with pytest.raises(FileNotFoundError, match="vgg16-397923af.pth.*weights/v0.1/vgg.pth"):
        LPIPS("vgg")
    with pytest.raises(ValueError, match="backbone must be one of"):
        LPIPS("squeeze", backbone_weights=bp, linear_weights=lp)


def test_lpips_wrong_files_raise_clear_errors(weight_files, tmp_path):
    bp, lp, bsd, lsd = weight_files["alex"]
    renamed = dict(bsd)
    renamed["features.4.weight"] = renamed.pop("features.3.weight")
    torch.save(renamed, tmp_path / "renamed.pth")
    expected = r"missing keys \['features.3.weight'\].*unexpected keys \['features.4.weight'\]"
    with pytest.raises(ValueError, match=expected):
        LPIPS("alex", backbone_weights=tmp_path / "renamed.pth", linear_weights=lp)
    with pytest.raises(ValueError, match="missing keys"):  # the AlexNet file given for VGG16
        LPIPS("vgg", backbone_weights=bp, linear_weights=lp)
    with pytest.raises(ValueError, match=r"lin1.model.1.weight has shape \(1, 128, 1, 1\)"):  # VGG's heads for AlexNet
        LPIPS("alex", backbone_weights=bp, linear_weights=weight_files["vgg"][1])
    extra = dict(lsd, **{"lin5.model.1.weight": torch.rand(1, 8, 1, 1)})
    torch.save(extra, tmp_path / "extra.pth")
    with pytest.raises(ValueError, match=r"unexpected keys \['lin5.model.1.weight'\]"):
        LPIPS("alex", backbone_weights=bp, linear_weights=tmp_path / "extra.pth")
    negative = dict(lsd, **{"lin2.model.1.weight": -lsd["lin2.model.1.weight"]})
    torch.save(negative, tmp_path / "negative.pth")
    with pytest.raises(ValueError, match="lin2.model.1.weight has negative"):
        LPIPS("alex", backbone_weights=bp, linear_weights=tmp_path / "negative.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="could not read"):
        LPIPS("alex", backbone_weights=tmp_path / "junk.pth", linear_weights=lp)


def test_lpips_bad_inputs(weight_files):
    bp, lp, _, _ = weight_files["alex"]
    model = LPIPS("alex", backbone_weights=bp, linear_weights=lp)
    x = torch.rand(1, 3, 32, 32)
    with pytest.raises(ValueError, match="at least 31x31"):
        model(x[..., :30, :30], x[..., :30, :30])
    with pytest.raises(ValueError, match="RGB"):
        model(x[:, :1], x[:, :1])
    with pytest.raises(ValueError, match=r"\[0, 1"):
        model(x * 2, x)
    with pytest.raises(ValueError, match="model.to"):
        model(x.double(), x.double())
    with pytest.raises(ValueError, match="LPIPS built from the weight files"):
        lpips(x, x, torch.nn.Identity())
