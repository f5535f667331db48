"""The training data of Baek et al. (CVPR 2020, Table 2) from hoikit dataset folders.

A data spec names one folder per domain: ``"hand=DIR_A,hoi=DIR_B,paired=DIR_C"`` (any subset;
a bare ``DIR`` is one domain inferred from its preset). Each folder is an ``hoikit.data`` store,
e.g. made by ``hoikit data generate --preset hand-only|hoi|paired``:

* ``hand`` — D_Hand: (x, s_Hand, y): the image, the hand mask, 2D/3D joints (pose labels used);
* ``hoi`` — D_HOI: (x, s_HOI): the image and the hand + object masks; its joints are loaded
  (for evaluation and the "+ HOI 3D labels" configuration) but the losses ignore them unless
  ``use_hoi_pose_labels``;
* ``paired`` — D_Paired: (x, x_*, s_Hand, s_HOI): the HOI image, its hand-only twin and the
  masks; no pose labels are used.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch

from .batch import HAND, HOI, PAIRED

__all__ = [
    "DomainDataset", "BalancedDomains", "parse_data_spec", "mixed_dataset", "balanced_dataset", "DOMAIN_FIELDS",
    "implied_hand_extent", "fit_hand_extent", "evenly_spaced",
]

_BASE = ("rgb", "K", "mask_hand", "joints_2d", "joints_3d")
#: The fields each domain loads.
DOMAIN_FIELDS: dict[str, tuple[str, ...]] = {
    "hand": _BASE,
    "hoi": _BASE + ("mask_object",),
    "paired": _BASE + ("mask_object", "rgb_hand_only", "mask_hand_full"),
}
_CODES = {"hand": HAND, "hoi": HOI, "paired": PAIRED}
_PRESET_DOMAIN = {"hand-only": "hand", "hoi": "hoi", "paired": "paired", "rgbd": "hoi"}
#: Domain of a converted real dataset (``hoikit data convert``'s ``source``): hands alone or with objects.
_SOURCE_DOMAIN = {"freihand": "hand", "rhd": "hand", "stb": "hand", "obman": "hoi", "dexycb": "hoi", "ho3d": "hoi",
                  "dexter_object": "hoi", "ego_dexter": "hoi"}


class DomainDataset(torch.utils.data.Dataset):
    """One domain of the training data: an ``hoikit.data.HOIDataset`` read with the domain's fields,
    each sample a dict with its ``domain`` code and ``has_pose`` (joints present).

    Args:
        root: dataset folder.
        domain: 'hand', 'hoi' or 'paired' (None: from the folder's preset).
        image_size: the model's input size. Synthetic folders must have been made at it; samples of
            converted real datasets at other sizes are cropped to the square around their labelled
            2D joints (the whole image's centred square without labels) and resized
            (:mod:`hoikit.data.transforms`).

    Raises:
        ValueError: unknown domain, a synthetic folder whose images are not ``image_size`` square, or
            one lacking a field the domain needs (with the generate command that makes the right one).
    """

    def __init__(self, root: str | Path, domain: str | None, image_size: int):
        from ...data import HOIDataset, read_manifest

        m = read_manifest(root)
        if domain is None:
            preset, source = m.get("preset"), m.get("source")
            if preset not in _PRESET_DOMAIN and source not in _SOURCE_DOMAIN:
                raise ValueError(f"cannot tell the domain of {root} (preset {preset!r}, source {source!r}); name it: "
                                 "hand=DIR, hoi=DIR or paired=DIR")
            domain = _PRESET_DOMAIN[preset] if preset in _PRESET_DOMAIN else _SOURCE_DOMAIN[source]
        if domain not in DOMAIN_FIELDS:
            raise ValueError(f"unknown domain {domain!r}; expected one of {list(DOMAIN_FIELDS)}")
        size = (m.get("config") or {}).get("image_size")
        if m.get("preset") is not None and size is not None and size != image_size:
            raise ValueError(f"{root} holds {size}x{size} images but the model takes {image_size}x{image_size}; "
                             f"generate it with --set image_size={image_size}")
        have = m.get("fields")
        need = DOMAIN_FIELDS[domain]
        if have is not None:
            lacking = [f for f in need if f not in have and f not in ("joints_2d", "joints_3d")]
            if lacking:
                preset = {"hand": "hand-only", "hoi": "hoi", "paired": "paired"}[domain]
                raise ValueError(f"{root} lacks {lacking} for the {domain!r} domain; make it with "
                                 f"`hoikit data generate --preset {preset} --set image_size={image_size} ...`")
            need = tuple(f for f in need if f in have)
        self.root, self.domain, self.image_size = Path(root), domain, int(image_size)
        if "joints_2d" in need and have is not None and "joints_valid" in have:
            need = need + ("joints_valid",)
        self.ds = HOIDataset(root, fields=need)

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int) -> dict[str, Any]:
        d = self.ds[i].to_dict()
        S = self.image_size
        if d["rgb"].shape[:2] != (S, S):  # a real dataset's frame: the crop the model was trained on
            from ...data.transforms import crop_sample, joints_box, square_box

            if "K" not in d:
                raise ValueError(f"sample {i} of {self.root} is {d['rgb'].shape[1]}x{d['rgb'].shape[0]}, not the model's "
                                 f"{S}x{S}, and has no intrinsics K to crop it with")
            box = joints_box(d["joints_2d"], d.get("joints_valid")) if "joints_2d" in d else square_box(d["rgb"].shape[:2])
            d = crop_sample(d, box, S)
            d = {k: v for k, v in d.items() if not k.endswith("_full") or k == "mask_hand_full"}
        d["domain"] = _CODES[self.domain]
        d["has_pose"] = "joints_2d" in d
        return d


def implied_hand_extent(anchor_depth: Any, focal: Any, image_size: int, crop_fill: float) -> torch.Tensor:
    """The ``hand_extent_m`` that makes g_HME's camera prior exact for each sample.

    At a zero log-depth offset the camera part of p puts the anchor joint at
    ``z_ref = f_x * hand_extent / (crop_fill * S)`` (:mod:`.model`), so a sample whose anchor lies
    at depth ``z`` is matched by ``hand_extent = z * crop_fill * S / f_x``.

    Args:
        anchor_depth: (N,) camera-frame depth of the anchor joint (middle-finger MCP), metres.
        focal: (N,) the crop's f_x, pixels.
        image_size: crop side S.
        crop_fill: the config's ``crop_fill``.

    Returns:
        (N,) float64 extents, metres.
    """
    z = torch.as_tensor(anchor_depth, dtype=torch.float64).reshape(-1)
    f = torch.as_tensor(focal, dtype=torch.float64).reshape(-1)
    if z.shape != f.shape:
        raise ValueError(f"anchor_depth and focal must have the same length, got {tuple(z.shape)} and {tuple(f.shape)}")
    if not (torch.isfinite(z).all() and torch.isfinite(f).all()) or (z <= 0).any() or (f <= 0).any():
        raise ValueError("anchor depths and focal lengths must be finite and > 0 (a joint behind the camera, or a "
                         "broken K?)")
    return z * crop_fill * float(image_size) / f


def evenly_spaced(n: int, k: int) -> list[int]:
    """Up to ``k`` distinct, sorted, evenly spaced indices into ``range(n)`` (first and last included)."""
    return sorted({int(i) for i in torch.linspace(0, n - 1, min(n, k)).round().tolist()}) if n else []


def fit_hand_extent(dataset: torch.utils.data.Dataset, crop_fill: float, image_size: int,
                    max_samples: int = 1000) -> float:
    """Fit the camera prior to labelled training crops: the median of :func:`implied_hand_extent`
    over up to ``max_samples`` evenly spaced items of ``dataset`` that carry 3D joints.

    Use it on D_Hand (the labelled domain), never on HOI images, whose 3D labels Baek et al. do not
    use. The median, not the mean: a log-normal spread of depths at fixed crop fill would bias a
    mean upwards. (Measured on the ``cpu`` preset: the fit gives 0.169 for the default 0.18, and a
    hand-only estimator trained with it is level with the default one; the network learns the depth
    offset either way: docs/experiments.md, 2026-12-14, "Depth errors and the camera prior".)

    Args:
        dataset: items as :class:`DomainDataset` gives them (``joints_3d`` (21, 3), ``K`` (3, 3),
            ``has_pose``), already cropped to ``image_size``.
        crop_fill, image_size: the model config's values.
        max_samples: how many items to read.

    Returns:
        hand_extent_m, metres.
    """
    from .model import ANCHOR_JOINT

    n = len(dataset)
    if n == 0:
        raise ValueError("fit_hand_extent needs a non-empty dataset")
    idx = evenly_spaced(n, max_samples)
    z, f = [], []
    for i in idx:
        d = dataset[i]
        if not d.get("has_pose", "joints_3d" in d) or "joints_3d" not in d:
            continue
        z.append(float(torch.as_tensor(d["joints_3d"])[ANCHOR_JOINT, 2]))
        f.append(float(torch.as_tensor(d["K"]).reshape(3, 3)[0, 0]))
    if not z:
        raise ValueError("no item of the dataset has 3D joints: fit the camera prior on D_Hand (a hand= folder)")
    return float(implied_hand_extent(torch.tensor(z), torch.tensor(f), image_size, crop_fill).median())


def parse_data_spec(spec: str) -> list[tuple[str | None, str]]:
    """``"hand=A,hoi=B"`` -> ``[("hand", "A"), ("hoi", "B")]``; a bare path has domain None."""
    out = []
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        if "=" in part:
            dom, path = (x.strip() for x in part.split("=", 1))
            if dom not in DOMAIN_FIELDS:
                raise ValueError(f"unknown domain {dom!r} in data spec {spec!r}; expected {list(DOMAIN_FIELDS)}")
            out.append((dom, path))
        else:
            out.append((None, part))
    if not out:
        raise ValueError(f"empty data spec {spec!r}")
    return out


def mixed_dataset(spec: str, image_size: int) -> torch.utils.data.Dataset:
    """The concatenation of the spec's domain datasets (the training loop shuffles across them)."""
    parts = [DomainDataset(path, dom, image_size) for dom, path in parse_data_spec(spec)]
    return parts[0] if len(parts) == 1 else torch.utils.data.ConcatDataset(parts)


class BalancedDomains(torch.utils.data.Dataset):
    """Training items that pair a labelled sample with a weakly labelled one: item ``i`` is
    ``[labelled[i % L], weak[i % W]]``, which :func:`~hoikit.pipelines.da_pose.batch.collate` flattens.

    With ``len = lcm(L, W)`` every labelled sample appears ``len / L`` times and every weak one
    ``len / W`` times per epoch, and (Chinese remainder theorem) no two items repeat a pair, so a
    labelled sample meets a different weak partner each time; the trainer's shuffle of the items
    decides which pairs share a batch. When ``lcm(L, W)`` exceeds ``max_repeat * max(L, W)`` (sizes
    with few common factors) the length is ``max(L, W)`` and the shorter set's first samples
    appear once more per epoch than the rest.

    Args:
        labelled: the samples that carry pose labels (Baek et al.'s D_Hand).
        weak: the samples without (D_HOI and D_Paired).
        max_repeat: the cap on ``lcm(L, W) / max(L, W)``.

    Raises:
        ValueError: an empty set.
    """

    def __init__(self, labelled: torch.utils.data.Dataset, weak: torch.utils.data.Dataset, max_repeat: int = 8):
        self.labelled, self.weak = labelled, weak
        L, W = len(labelled), len(weak)
        if not L or not W:
            raise ValueError(f"balanced batches need labelled and weak samples, got {L} labelled and {W} weak; "
                             "give a hand= folder and a hoi= or paired= folder, or set pipeline.balanced_batches=false")
        lcm = L * W // math.gcd(L, W)
        self._len = lcm if lcm <= max_repeat * max(L, W) else max(L, W)

    def __len__(self) -> int:
        return self._len

    def __getitem__(self, i: int) -> list[Any]:
        if not -self._len <= i < self._len:
            raise IndexError(f"item {i} of a {self._len}-item BalancedDomains")
        i %= self._len
        return [self.labelled[i % len(self.labelled)], self.weak[i % len(self.weak)]]


def balanced_dataset(spec: str, image_size: int) -> BalancedDomains:
    """The spec's ``hand`` folders as the labelled stream and its ``hoi`` / ``paired`` folders as the
    weak stream of a :class:`BalancedDomains` (a bare folder goes by its preset).

    Raises:
        ValueError: no hand-only folder, or no HOI / paired folder, in the spec.
    """
    parts = [DomainDataset(path, dom, image_size) for dom, path in parse_data_spec(spec)]
    lab = [p for p in parts if p.domain == "hand"]
    weak = [p for p in parts if p.domain != "hand"]
    if not lab or not weak:
        raise ValueError(f"balanced batches need a hand-only folder and an HOI or paired folder; {spec!r} has "
                         f"{[p.domain for p in parts]}. Add the missing domain or set pipeline.balanced_batches=false")
    cat = lambda ds: ds[0] if len(ds) == 1 else torch.utils.data.ConcatDataset(ds)  # noqa: E731
    return BalancedDomains(cat(lab), cat(weak))
