"""A small in-memory synthetic training set in the pipeline's batch schema (smoke runs and tests).

Not the data engine: hands of random pose and shape rendered with the hard z-buffer of
``hoikit.render.soft_render`` over smooth random backgrounds; HOI samples get a random elliptical
2D occluder as the "object". Every sample carries exact labels (its ``has_pose`` is True in every
domain; the pipeline ignores HOI labels unless ``use_hoi_pose_labels``).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ...geometry.camera import intrinsics_from_fov, project, unproject
from ...geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from ...hand.model import HandModel
from ...render.scene import Lights
from ...render.soft import SoftRasterSettings, soft_render
from .config import MEAN_ORIENTATION

__all__ = ["RandomHOIDataset", "DOMAINS", "random_hand_params"]

#: Domain codes of the batch schema.
DOMAINS = {"hand": 0, "hoi": 1, "paired": 2}


def random_hand_params(model: HandModel, n: int, g: torch.Generator, rot_deg: float = 35.0,
                       finger_std: float = 0.15, shape_std: float = 0.5) -> tuple[Tensor, Tensor]:
    """Random (pose (n, 48) axis-angle with the model's flat mean convention, shape (n, 10)): the
    default mean orientation turned by up to ``rot_deg`` about a random axis, fingers at the
    model's mean pose plus Gaussian noise clamped to the anatomical limits."""
    axis = torch.randn(n, 3, generator=g)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    ang = torch.rand(n, 1, generator=g) * math.radians(rot_deg)
    R = axis_angle_to_matrix(axis * ang) @ axis_angle_to_matrix(torch.tensor(MEAN_ORIENTATION))
    fingers = model.hands_mean[None] + finger_std * torch.randn(n, 45, generator=g)
    pose = torch.cat([matrix_to_axis_angle(R), fingers], 1)
    pose = model.clamp_to_limits(pose)
    shape = shape_std * torch.randn(n, model.num_betas, generator=g)
    return pose, shape


def _backgrounds(n: int, S: int, g: torch.Generator) -> Tensor:
    low = torch.rand(n, 3, 3, 3, generator=g)
    bg = torch.nn.functional.interpolate(low, size=(S, S), mode="bilinear", align_corners=True)
    return (bg + 0.05 * torch.randn(n, 3, S, S, generator=g)).clamp(0, 1)


class RandomHOIDataset(torch.utils.data.Dataset):
    """``n`` synthetic samples at ``image_size``, domains cycling hand, hoi, paired (or as given).

    Each sample is a dict: ``rgb (3, S, S)``, ``rgb_hand_only (3, S, S)``, ``mask_hand (1, S, S)``,
    ``mask_object (1, S, S)``, ``mask_hand_full (1, S, S)`` (float {0, 1}), ``joints_2d (21, 2)`` px,
    ``joints_3d (21, 3)`` m (camera frame), ``K (3, 3)``, ``domain`` () long, ``has_pose`` () bool,
    plus the ground-truth ``hand_pose (48,)``, ``hand_shape (10,)``, ``hand_trans (3,)``.

    Args:
        n: number of samples.
        image_size: crop side S, pixels.
        seed: same seed, same samples.
        domains: domain codes to cycle through (0 hand, 1 hoi, 2 paired).
        fill: fraction of the crop the hand spans (about).
    """

    def __init__(self, n: int, image_size: int = 64, seed: int = 0, domains: tuple[int, ...] = (0, 1, 2), fill: float = 0.75):
        if n < 1 or image_size < 8:
            raise ValueError(f"need n >= 1 and image_size >= 8, got {n}, {image_size}")
        if not domains or any(d not in (0, 1, 2) for d in domains):
            raise ValueError(f"domains must be codes in (0, 1, 2), got {domains}")
        g = torch.Generator().manual_seed(seed)
        S = image_size
        model = HandModel()
        pose, shape = random_hand_params(model, n, g)
        fov = 35.0 + 10.0 * torch.rand(n, generator=g)
        K = torch.cat([intrinsics_from_fov(float(a), (S, S)) for a in fov])
        with torch.no_grad():
            rest = model(pose, shape)
        z = K[:, 0, 0] * 0.18 / (fill * S) * torch.exp(0.3 * (torch.rand(n, generator=g) - 0.5))
        uv = (S - 1) / 2 + 0.1 * S * (torch.rand(n, 2, generator=g) - 0.5)
        anchor = unproject(uv[:, None], z[:, None], K)[:, 0]
        trans = anchor - rest.joints[:, 9]
        with torch.no_grad():
            out = model(pose, shape, trans)
            skin = torch.tensor([0.85, 0.62, 0.5]) * (0.7 + 0.3 * torch.rand(n, 1, 1, generator=g))
            colors = skin.expand(n, out.vertices.shape[1], 3)
            r = soft_render([(out.vertices, model.faces, colors)], K, (S, S), SoftRasterSettings(hard=True), Lights())
        sil = r.silhouette
        bg = _backgrounds(n, S, g)
        hand_only = r.rgb * sil + bg * (1 - sil)
        dom = torch.tensor([domains[i % len(domains)] for i in range(n)], dtype=torch.long)
        # A random elliptical occluder near a random joint, for HOI and paired samples.
        j2d = project(out.joints, K)
        pick = torch.randint(0, 21, (n,), generator=g)
        centre = j2d[torch.arange(n), pick] + 0.05 * S * torch.randn(n, 2, generator=g)
        radii = S * (0.12 + 0.12 * torch.rand(n, 2, generator=g))
        ys, xs = torch.meshgrid(torch.arange(S, dtype=torch.float32), torch.arange(S, dtype=torch.float32), indexing="ij")
        ell = (((xs - centre[:, 0, None, None]) / radii[:, 0, None, None]) ** 2
               + ((ys - centre[:, 1, None, None]) / radii[:, 1, None, None]) ** 2) <= 1.0
        obj = (ell & (dom > 0)[:, None, None]).float()[:, None]
        obj_rgb = torch.rand(n, 3, 1, 1, generator=g)
        rgb = hand_only * (1 - obj) + obj_rgb * obj
        self.data = {
            "rgb": rgb, "rgb_hand_only": torch.where((dom == 2)[:, None, None, None], hand_only, torch.zeros_like(hand_only)),
            "mask_hand": sil * (1 - obj), "mask_object": obj, "mask_hand_full": sil,
            "joints_2d": j2d, "joints_3d": out.joints, "K": K, "domain": dom,
            "has_pose": torch.ones(n, dtype=torch.bool), "hand_pose": pose, "hand_shape": shape, "hand_trans": trans,
        }
        self.n = n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        if not -self.n <= i < self.n:
            raise IndexError(f"index {i} out of range for {self.n} samples")
        return {k: v[i] for k, v in self.data.items()}
