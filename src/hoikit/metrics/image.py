"""Image metrics of novel-view synthesis (Qu et al., ICCV 2023, Table A): PSNR, SSIM and LPIPS.

Images are float tensors ``(B, C, H, W)`` with values in [0, 1] (``C = 3`` for RGB; PSNR and SSIM
accept any ``C``); masks are ``(B, 1, H, W)`` in {0, 1} (bool or float). Every metric returns one
value per image, a ``(B,)`` tensor, so that the benchmark mean is ``metric(...).mean()``.

- :func:`psnr`: peak signal-to-noise ratio in dB.
- :func:`ssim`: structural similarity of Wang, Bovik, Sheikh and Simoncelli, "Image quality
  assessment: from error visibility to structural similarity", IEEE TIP 2004, computed exactly as
  ``skimage.metrics.structural_similarity(gaussian_weights=True, sigma=1.5,
  use_sample_covariance=False, data_range=1.0, channel_axis=...)``.
- :class:`LPIPS` / :func:`lpips`: the learned perceptual metric of Zhang, Isola, Efros, Shechtman
  and Wang, "The unreasonable effectiveness of deep features as a perceptual metric", CVPR 2018
  (version 0.1 of the ``lpips`` package), on user-provided weight files; nothing is downloaded.
"""

from __future__ import annotations

import os

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["psnr", "ssim", "LPIPS", "lpips"]

_RANGE_TOL = 1e-5  # tolerated float error outside [0, data_range], relative to data_range


# ----------------------------------------------------------------------------- input checks
def _check_image(x: Tensor, name: str, data_range: float = 1.0) -> None:
    if not isinstance(x, Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() != 4 or min(x.shape) == 0:
        raise ValueError(f"{name} must have shape (B, C, H, W) with no empty dimension, got {tuple(x.shape)}")
    if not x.is_floating_point():
        raise ValueError(f"{name} must be a float tensor with values in [0, {data_range}], got dtype {x.dtype}")
    if torch.isnan(x).any():
        raise ValueError(f"{name} contains NaN")
    lo, hi = x.min().item(), x.max().item()
    tol = _RANGE_TOL * data_range
    if lo < -tol or hi > data_range + tol:
        raise ValueError(f"{name} values must lie in [0, {data_range}], got min {lo:.6g} and max {hi:.6g}")


def _check_pair(pred: Tensor, gt: Tensor, data_range: float = 1.0) -> None:
    _check_image(pred, "pred", data_range)
    _check_image(gt, "gt", data_range)
    if pred.shape != gt.shape:
        raise ValueError(f"pred and gt must have the same shape, got {tuple(pred.shape)} and {tuple(gt.shape)}")
    if pred.dtype != gt.dtype or pred.device != gt.device:
        raise ValueError(f"pred and gt must share dtype and device, got {pred.dtype}/{pred.device} "
                         f"and {gt.dtype}/{gt.device}")


def _check_mask(mask: Tensor, like: Tensor) -> Tensor:
    """Validate a (B, 1, H, W) {0, 1} mask for images ``like``; return it in ``like``'s dtype."""
    B, _, H, W = like.shape
    if not isinstance(mask, Tensor) or mask.shape != (B, 1, H, W):
        shape = tuple(mask.shape) if isinstance(mask, Tensor) else type(mask).__name__
        raise ValueError(f"mask must have shape (B, 1, H, W) = {(B, 1, H, W)}, got {shape}")
    if mask.device != like.device:
        raise ValueError(f"mask is on {mask.device}, the images on {like.device}")
    if mask.dtype != torch.bool:
        if mask.is_floating_point() and torch.isnan(mask).any():
            raise ValueError("mask contains NaN")
        if not ((mask == 0) | (mask == 1)).all():
            raise ValueError("mask values must be 0 or 1")
    return mask.to(like.dtype)


def _check_not_empty(count: Tensor, what: str) -> None:
    empty = (count == 0).nonzero().flatten().tolist()
    if empty:
        raise ValueError(f"mask selects no pixel{what} for batch item(s) {empty}")


# ----------------------------------------------------------------------------- PSNR
def psnr(pred: Tensor, gt: Tensor, mask: Tensor | None = None, data_range: float = 1.0) -> Tensor:
    """Peak signal-to-noise ratio ``10 log10(data_range^2 / MSE)`` per image, in dB.

    The MSE of an image is the mean of the squared differences over its channels and pixels; with a
    mask, over the channels of the masked pixels only (pixels outside the mask do not count).
    Identical images (MSE 0) give ``+inf``: average finite values only, or report the count of
    perfect images separately.

    Args:
        pred: (B, C, H, W) float tensor, values in [0, data_range].
        gt: (B, C, H, W) float tensor, same shape, dtype and device as ``pred``.
        mask: optional (B, 1, H, W) {0, 1} (or bool) tensor of the pixels to evaluate; every batch
            item must select at least one pixel.
        data_range: the peak value (1.0 for hoikit's [0, 1] images).

    Returns:
        (B,) tensor in dB, in the input's dtype; ``+inf`` where pred equals gt.
    """
    if not data_range > 0:
        raise ValueError(f"data_range must be positive, got {data_range}")
    _check_pair(pred, gt, data_range)
    sq = (pred - gt) ** 2
    C = pred.shape[1]
    if mask is None:
        mse = sq.flatten(1).mean(1)
    else:
        m = _check_mask(mask, pred)
        count = m.flatten(1).sum(1)
        _check_not_empty(count, "")
        mse = (sq * m).flatten(1).sum(1) / (count * C)
    return 10.0 * torch.log10(data_range**2 / mse)


# ----------------------------------------------------------------------------- SSIM
_SSIM_SIGMA = 1.5
_SSIM_RADIUS = 5  # int(3.5 * sigma + 0.5) with skimage's truncate=3.5 -> an 11-tap window
_SSIM_K1, _SSIM_K2 = 0.01, 0.03


def _gaussian_taps(dtype: torch.dtype, device: torch.device) -> Tensor:
    """(11,) normalised Gaussian taps, sigma 1.5 (as ``scipy.ndimage.gaussian_filter``)."""
    x = torch.arange(-_SSIM_RADIUS, _SSIM_RADIUS + 1, dtype=torch.float64)
    w = torch.exp(-0.5 * x**2 / _SSIM_SIGMA**2)
    return (w / w.sum()).to(dtype=dtype, device=device)


def _gaussian_valid(x: Tensor) -> Tensor:
    """Separable Gaussian filter of every channel, 'valid' part only: (N, K, H, W) -> (N, K, H-10, W-10)."""
    K = x.shape[1]
    w = _gaussian_taps(x.dtype, x.device)
    x = F.conv2d(x, w.view(1, 1, -1, 1).expand(K, 1, -1, 1), groups=K)
    return F.conv2d(x, w.view(1, 1, 1, -1).expand(K, 1, 1, -1), groups=K)


def ssim(pred: Tensor, gt: Tensor, mask: Tensor | None = None) -> Tensor:
    """Mean structural similarity per image (Wang et al. 2004, Eq. 13 with the Gaussian window).

    Local means, variances and the covariance come from an 11x11 Gaussian window (sigma 1.5,
    normalised, population statistics), with ``C1 = (0.01 L)^2``, ``C2 = (0.03 L)^2`` and
    ``L = 1``. Like scikit-image's ``structural_similarity`` (which filters with reflected borders
    and then crops 5 pixels off every side), the SSIM map is kept only where the window lies fully
    inside the image, i.e. the ``(H - 10, W - 10)`` 'valid' region, so border handling never enters
    the value. The map is averaged per channel, then over channels. Differentiable.

    With a mask, each channel's map is averaged over the valid-region pixels whose window centre is
    in the mask (the windows themselves still see the unmasked neighbours).

    Args:
        pred: (B, C, H, W) float tensor in [0, 1], H and W at least 11.
        gt: (B, C, H, W) float tensor, same shape, dtype and device.
        mask: optional (B, 1, H, W) {0, 1} (or bool) tensor; each batch item must select at least
            one pixel at least 5 pixels away from the image border.

    Returns:
        (B,) tensor, SSIM in [-1, 1] (1 for identical images), in the input's dtype.
    """
    _check_pair(pred, gt)
    B, C, H, W = pred.shape
    win = 2 * _SSIM_RADIUS + 1
    if H < win or W < win:
        raise ValueError(f"ssim needs images of at least {win}x{win} pixels, got {H}x{W}")
    stats = _gaussian_valid(torch.cat([pred, gt, pred * pred, gt * gt, pred * gt], 1))
    mx, my, mxx, myy, mxy = stats.split(C, 1)
    vx, vy, vxy = mxx - mx * mx, myy - my * my, mxy - mx * my
    c1, c2 = _SSIM_K1**2, _SSIM_K2**2
    smap = ((2 * mx * my + c1) * (2 * vxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))
    if mask is None:
        return smap.flatten(2).mean(2).mean(1)
    r = _SSIM_RADIUS
    m = _check_mask(mask, pred)[:, :, r:H - r, r:W - r]
    count = m.flatten(1).sum(1)
    _check_not_empty(count, " inside the 5-pixel border SSIM ignores")
    return ((smap * m).flatten(2).sum(2) / count[:, None]).mean(1)


# ----------------------------------------------------------------------------- LPIPS
# Layer specs of torchvision's ``features`` stacks: ("conv", in, out, kernel, stride, padding),
# ("relu",), ("pool", kernel, stride). Indices in these lists are the state-dict indices.
_ALEX_LAYERS = [
    ("conv", 3, 64, 11, 4, 2), ("relu",), ("pool", 3, 2),
    ("conv", 64, 192, 5, 1, 2), ("relu",), ("pool", 3, 2),
    ("conv", 192, 384, 3, 1, 1), ("relu",),
    ("conv", 384, 256, 3, 1, 1), ("relu",),
    ("conv", 256, 256, 3, 1, 1), ("relu",),
]  # torchvision's features.12 (a max-pool) follows; LPIPS does not use it


def _vgg16_layers() -> list[tuple]:
    layers: list[tuple] = []
    c_in = 3
    for block, (c_out, n) in enumerate([(64, 2), (128, 2), (256, 3), (512, 3), (512, 3)]):
        if block:
            layers.append(("pool", 2, 2))
        for _ in range(n):
            layers += [("conv", c_in, c_out, 3, 1, 1), ("relu",)]
            c_in = c_out
    return layers  # features.30 (the last max-pool) is not used


_BACKBONES = {
    # name: (layers, tapped ReLU indices, classifier keys of the torchvision file, file, weights enum)
    "alex": (_ALEX_LAYERS, (1, 4, 7, 9, 11), (1, 4, 6), "alexnet-owt-7be5be79.pth", "AlexNet_Weights.IMAGENET1K_V1"),
    "vgg": (_vgg16_layers(), (3, 8, 15, 22, 29), (0, 3, 6), "vgg16-397923af.pth", "VGG16_Weights.IMAGENET1K_V1"),
}
_SHIFT = (-0.030, -0.088, -0.188)  # LPIPS ScalingLayer, on inputs in [-1, 1]
_SCALE = (0.458, 0.448, 0.450)
_NORM_EPS = 1e-10


def _files_hint(backbone: str) -> str:
    b = _BACKBONES[backbone]
    return (f"LPIPS({backbone!r}) needs two weight files: backbone_weights=<path to torchvision's ImageNet "
            f"weights {b[3]}> (the file torchvision.models.{b[4]} loads) and "
            f"linear_weights=<path to the lpips package's weights/v0.1/{backbone}.pth> (shipped inside the pip "
            f"package 'lpips', Zhang et al. 2018). No weights are downloaded and no random "
            f"network is ever used")


def _min_size(layers: list[tuple]) -> int:
    def ok(n: int) -> bool:
        for layer in layers:
            if layer[0] == "conv":
                n = (n + 2 * layer[5] - layer[3]) // layer[4] + 1
            elif layer[0] == "pool":
                n = (n - layer[1]) // layer[2] + 1
            if n < 1:
                return False
        return True
    return next(n for n in range(1, 1024) if ok(n))


class _Features(nn.Module):
    """A torchvision-compatible ``features`` stack returning the tapped ReLU outputs."""

    def __init__(self, layers: list[tuple], taps: tuple[int, ...]):
        super().__init__()
        mods: list[nn.Module] = []
        for layer in layers:
            if layer[0] == "conv":
                mods.append(nn.Conv2d(layer[1], layer[2], layer[3], stride=layer[4], padding=layer[5]))
            elif layer[0] == "relu":
                mods.append(nn.ReLU())
            else:
                mods.append(nn.MaxPool2d(layer[1], stride=layer[2]))
        self.features = nn.Sequential(*mods)
        self.taps = taps

    def forward(self, x: Tensor) -> list[Tensor]:
        outs = []
        for i, mod in enumerate(self.features):
            x = mod(x)
            if i in self.taps:
                outs.append(x)
        return outs


class _Linear(nn.Module):
    """LPIPS ``NetLinLayer``: 1x1 conv to one channel, no bias; ``model.0`` is the (inactive) dropout slot."""

    def __init__(self, channels: int):
        super().__init__()
        self.model = nn.Sequential(nn.Identity(), nn.Conv2d(channels, 1, 1, bias=False))


class _LinearHeads(nn.Module):
    """The five heads, named ``lin0`` ... ``lin4`` as in the lpips package's weight files."""

    def __init__(self, channels: list[int]):
        super().__init__()
        for i, c in enumerate(channels):
            self.add_module(f"lin{i}", _Linear(c))
        self.n = len(channels)

    def __getitem__(self, i: int) -> _Linear:
        return getattr(self, f"lin{i}")


def _read_state_dict(path: str | os.PathLike, what: str, backbone: str) -> dict[str, Tensor]:
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file gets the same clear message
        raise ValueError(f"could not read {what} file {str(path)!r} as a PyTorch state dict ({e}). "
                         f"{_files_hint(backbone)}") from e
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise ValueError(f"{what} file {str(path)!r} is not a state dict of tensors. {_files_hint(backbone)}")
    return state


def _load_strict(module: nn.Module, state: dict[str, Tensor], ignorable: set[str], what: str, path,
                 backbone: str) -> None:
    expected = module.state_dict()
    got = {k: v for k, v in state.items() if k not in ignorable}
    missing = sorted(set(expected) - set(got))
    unexpected = sorted(set(got) - set(expected))
    if missing or unexpected:
        raise ValueError(f"{what} file {str(path)!r} does not match LPIPS({backbone!r}): missing keys {missing[:6]}"
                         f"{' ...' if len(missing) > 6 else ''}, unexpected keys {unexpected[:6]}"
                         f"{' ...' if len(unexpected) > 6 else ''}. {_files_hint(backbone)}")
    for k, v in expected.items():
        if got[k].shape != v.shape:
            raise ValueError(f"{what} file {str(path)!r}: {k} has shape {tuple(got[k].shape)}, LPIPS({backbone!r}) "
                             f"expects {tuple(v.shape)}. {_files_hint(backbone)}")
    module.load_state_dict(got, strict=True)


class LPIPS(nn.Module):
    """Learned Perceptual Image Patch Similarity, v0.1 (Zhang et al. 2018, Eq. 1), on local weight files.

    ``d(x, y) = sum_l mean_hw || w_l * (f_l(x) - f_l(y)) ||^2`` where ``f_l`` are the backbone's
    activations at five ReLUs (AlexNet: after conv1..conv5; VGG16: relu1_2, relu2_2, relu3_3,
    relu4_3, relu5_3), each unit-normalised over channels (``f / (||f|| + 1e-10)``), and ``w_l`` the
    learned non-negative per-channel weights (a 1x1 conv without bias). Inputs in [0, 1] are mapped
    to [-1, 1] and then through LPIPS's scaling layer ``(x - shift) / scale``; this matches
    ``lpips.LPIPS(net=backbone)(pred, gt, normalize=True)`` except that the result is ``(B,)``
    instead of ``(B, 1, 1, 1)``. The parameters are frozen (``requires_grad=False``) and there is no
    dropout, so the value is deterministic in any mode; gradients flow to the inputs.

    The two files are plain state dicts: the backbone is torchvision's ImageNet file
    (``alexnet-owt-7be5be79.pth`` or ``vgg16-397923af.pth``, keys ``features.<i>.weight/bias``;
    its six ``classifier.<i>.weight/bias`` keys are ignored, every other key must match exactly), the linear layers
    the ``lpips`` package's ``weights/v0.1/{alex,vgg}.pth`` (keys ``lin0.model.1.weight`` ...
    ``lin4.model.1.weight``, shapes ``(1, C_l, 1, 1)``).

    Args:
        backbone: "alex" (AlexNet, Krizhevsky 2014 "one weird trick" variant as in torchvision) or
            "vgg" (VGG16, Simonyan & Zisserman 2015).
        backbone_weights: path to the torchvision backbone state dict.
        linear_weights: path to the lpips linear-layer state dict.

    Raises:
        FileNotFoundError: a path is None or does not exist (the message names both files).
        ValueError: unknown backbone, unreadable file, wrong or missing keys, wrong shapes, or
            negative linear weights.
    """

    def __init__(self, backbone: str = "alex", backbone_weights: str | os.PathLike | None = None,
                 linear_weights: str | os.PathLike | None = None):
        super().__init__()
        if backbone not in _BACKBONES:
            raise ValueError(f"backbone must be one of {sorted(_BACKBONES)}, got {backbone!r}")
        for what, path in (("backbone_weights", backbone_weights), ("linear_weights", linear_weights)):
            if path is None or not os.path.isfile(path):
                got = "None" if path is None else f"{str(path)!r}, which does not exist"
                raise FileNotFoundError(f"{what} is {got}. {_files_hint(backbone)}")
        layers, taps, cls_idx, _, _ = _BACKBONES[backbone]
        self.backbone = backbone
        self.net = _Features(layers, taps)
        channels = [layers[t - 1][2] for t in taps]
        self.heads = _LinearHeads(channels)
        self.min_size = _min_size(layers)
        self.register_buffer("shift", torch.tensor(_SHIFT).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("scale", torch.tensor(_SCALE).view(1, 3, 1, 1), persistent=False)

        ignorable = {f"classifier.{i}.{p}" for i in cls_idx for p in ("weight", "bias")}
        state = _read_state_dict(backbone_weights, "backbone_weights", backbone)
        _load_strict(self.net, state, ignorable, "backbone_weights", backbone_weights, backbone)
        lin_state = _read_state_dict(linear_weights, "linear_weights", backbone)
        _load_strict(self.heads, lin_state, set(), "linear_weights", linear_weights, backbone)
        for i in range(self.heads.n):
            if (self.heads[i].model[1].weight < 0).any():
                raise ValueError(f"linear_weights file {str(linear_weights)!r}: lin{i}.model.1.weight has negative "
                                 f"entries; LPIPS linear weights are non-negative. {_files_hint(backbone)}")
        self.requires_grad_(False)
        self.eval()

    def forward(self, pred: Tensor, gt: Tensor) -> Tensor:
        """LPIPS distance per image pair.

        Args:
            pred: (B, 3, H, W) float tensor in [0, 1], H and W at least ``self.min_size``
                (31 for AlexNet, 16 for VGG16); dtype and device of the module's parameters.
            gt: (B, 3, H, W) float tensor, same shape.

        Returns:
            (B,) tensor, >= 0 (0 for identical images), in the module's dtype.
        """
        _check_pair(pred, gt)
        B, C, H, W = pred.shape
        if C != 3:
            raise ValueError(f"LPIPS needs RGB images (B, 3, H, W), got {tuple(pred.shape)}")
        if min(H, W) < self.min_size:
            raise ValueError(f"LPIPS({self.backbone!r}) needs images of at least {self.min_size}x{self.min_size} "
                             f"pixels, got {H}x{W}")
        p = self.shift
        if pred.dtype != p.dtype or pred.device != p.device:
            raise ValueError(f"images are {pred.dtype} on {pred.device}, the LPIPS module is {p.dtype} on {p.device}; "
                             f"call model.to(...) or cast the images")
        x = (torch.cat([pred, gt]) * 2 - 1 - self.shift) / self.scale  # both images in one backbone pass
        total = pred.new_zeros(B)
        for i, f in enumerate(self.net(x)):
            f = f / (f.pow(2).sum(1, keepdim=True).sqrt() + _NORM_EPS)
            diff = (f[:B] - f[B:]) ** 2
            total = total + self.heads[i].model(diff).mean((1, 2, 3))
        return total

    def extra_repr(self) -> str:
        return f"backbone={self.backbone!r}"


def lpips(pred: Tensor, gt: Tensor, model: LPIPS) -> Tensor:
    """Functional LPIPS: ``model(pred, gt)``.

    Args:
        pred: (B, 3, H, W) float tensor in [0, 1].
        gt: (B, 3, H, W) float tensor in [0, 1].
        model: an :class:`LPIPS` module built from the weight files.

    Returns:
        (B,) LPIPS distances (lower is more similar).
    """
    if not isinstance(model, LPIPS):
        raise ValueError(f"model must be a hoikit.metrics.image.LPIPS built from the weight files, got "
                         f"{type(model).__name__}")
    return model(pred, gt)
