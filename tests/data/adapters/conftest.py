"""Shared helpers of the adapter tests: fake MANO models, image writers, plausible hand joints,
and a store round-trip check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ...hand.mano_fixture import make_mano_dict, write_mano_pickle

F_GL = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="session")
def mano_dir(tmp_path_factory) -> Path:
    """A folder with fake MANO_RIGHT.pkl / MANO_LEFT.pkl in the official key schema (random contents)."""
    d = tmp_path_factory.mktemp("mano")
    write_mano_pickle(d / "MANO_RIGHT.pkl", make_mano_dict(seed=0))
    write_mano_pickle(d / "MANO_LEFT.pkl", make_mano_dict(seed=1))
    return d


def mano_model(mano_dir: Path, side: str = "right", **kw):
    from hoikit.hand import HandModel

    return HandModel(side=side, model=mano_dir / f"MANO_{side.upper()}.pkl", dtype=torch.float64, **kw)


def mano_forward(model, pose, betas, trans):
    """(vertices (778, 3), joints (21, 3)) float64 numpy of one MANO parameter set; with (B, ...)
    inputs, (B, 778, 3) and (B, 21, 3)."""
    batched = np.ndim(pose) == 2
    B = np.shape(pose)[0] if batched else 1
    t = lambda x: None if x is None else torch.as_tensor(np.asarray(x, dtype=np.float64)).reshape(B, -1)  # noqa: E731
    b = None if betas is None else np.tile(np.asarray(betas, dtype=np.float64).reshape(1, -1), (B, 1))
    with torch.no_grad():
        out = model(t(pose), t(b), t(trans))
    v, j = out.vertices.numpy(), out.joints.numpy()
    return (v, j) if batched else (v[0], j[0])


def save_image(path: Path, arr: np.ndarray) -> None:
    """Write uint8 (H, W[, 3]) or uint16 (H, W) pixels with Pillow (JPG/PNG by the suffix)."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.asarray(arr)
    im = Image.fromarray(arr if arr.dtype == np.uint16 else arr.astype(np.uint8))
    im.save(path, **({"quality": 95} if path.suffix == ".jpg" else {"compress_level": 1}))


def read_image(path: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


def smooth_image(h: int, w: int, seed: int) -> np.ndarray:
    """A smooth (well-compressing) random colour image."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w] / max(h, w)
    c = rng.random((3, 3))
    img = np.stack([255 * (c[k, 0] * x + c[k, 1] * y + 0.3 * c[k, 2]) % 256 for k in range(3)], -1)
    return img.astype(np.uint8)


def hand_joints(rng, center=(0.0, 0.0, 0.5), spread=0.04) -> np.ndarray:
    """(21, 3) distinct points around ``center`` (metres, OpenCV frame)."""
    return np.asarray(center) + rng.normal(0.0, spread, (21, 3))


def project(points, K) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64) @ np.asarray(K, dtype=np.float64).T
    return p[:, :2] / p[:, 2:3]


def assert_round_trip(name: str, root, split: str, tmp_path: Path, options: dict | None = None, shard_size: int = 2,
                      workers: int = 1):
    """Convert through ``hoikit data convert``'s function into the store and compare every field."""
    from hoikit.data.adapters import convert
    from hoikit.data import HOIDataset
    from hoikit.data.adapters import open_dataset

    out = tmp_path / f"store_{name}"
    convert(name, root, split, out, shard_size=shard_size, options=options or {}, progress=False, workers=workers)
    ds = open_dataset(name, root, split, **(options or {}))
    st = HOIDataset(out)
    assert len(st) == len(ds) > 0
    assert st.manifest["source"] == name and st.manifest["split"] == split
    for i in range(len(ds)):
        a, b = ds[i].to_dict(), st[i].to_dict()
        assert sorted(a) == sorted(b), f"sample {i}: fields differ"
        for k, v in a.items():
            if isinstance(v, np.ndarray):
                assert b[k].dtype == v.dtype and np.array_equal(b[k], v), f"sample {i} field {k}"
            else:
                assert b[k] == v, f"sample {i} field {k}"
    return out
