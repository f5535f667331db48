"""Shared reader of the fingertip-annotated RGB-D benchmarks of MPI's hand tracker group:
Dexter+Object (Sridhar et al., ECCV 2016) and EgoDexter (Mueller et al., ICCV 2017).

Both annotate only the five fingertips (thumb, index, middle, ring, little) in the depth camera,
one text line per frame: five ``x, y, z`` (or ``u, v``) groups separated by ``;``. hoikit puts the
tips into the fingertip slots (4, 8, 12, 16, 20) of its 21 keypoints; the other 16 slots hold 0
and ``joints_valid`` is True exactly at the annotated tips (the mask the ``do`` / ``ed``
protocols evaluate on).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..schema import HOISample
from ._common import AdapterDataset, DatasetFormatError, f32, project_points, read_rgb, require_dir, require_file, tips_to_21

__all__ = ["parse_tip_file", "FingertipDataset"]


def parse_tip_file(path: Path, dims: int) -> np.ndarray:
    """(N, 5, dims) float64 of a fingertip annotation file; empty entries are NaN."""
    path = require_file(Path(path), "fingertip annotation file")
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        groups = line.split(";")
        if len(groups) > 5 and all(not g.strip() for g in groups[5:]):
            groups = groups[:5]
        if len(groups) != 5:
            raise DatasetFormatError(f"{path}:{n}: expected 5 fingertips separated by ';', got {len(groups)} groups")
        row = []
        for g in groups:
            vals = [v.strip() for v in g.split(",")]
            if all(v == "" for v in vals):
                row.append([np.nan] * dims)
                continue
            if len(vals) != dims:
                raise DatasetFormatError(f"{path}:{n}: expected {dims} comma-separated values per fingertip, got {g!r}")
            try:
                row.append([float(v) for v in vals])
            except ValueError:
                raise DatasetFormatError(f"{path}:{n}: not a number in {g!r}") from None
        rows.append(row)
    return np.asarray(rows, dtype=np.float64).reshape(-1, 5, dims)


class FingertipDataset(AdapterDataset):
    """Base of the DO and ED adapters: colour frames with 3D fingertips in the colour camera.

    Subclasses set ``K`` (colour intrinsics), ``E`` ((3, 4) depth -> colour extrinsics, mm),
    ``_valid(tips_mm)`` and ``_to_opencv(tips_mm)`` and fill ``self._items`` with
    ``(sequence index, frame index in the sequence, image path, tips (5, 3) mm)``.
    """

    K: np.ndarray
    E: np.ndarray
    hand_side = "left"

    @staticmethod
    def _data_dir(root: Path, what: str, hint: str) -> Path:
        root = require_dir(root, f"{what} root", hint)
        return root / "data" if (root / "data").is_dir() else root

    def _color_frames(self, seq_dir: Path) -> list[Path]:
        cdir = require_dir(seq_dir / "color", f"{self.name} colour images of {seq_dir.name}")
        frames = sorted(p for p in cdir.iterdir() if p.suffix.lower() in (".png", ".jpg"))
        if not frames:
            raise DatasetFormatError(f"{cdir} holds no images")
        return frames

    def _valid(self, tips_mm: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _to_opencv(self, tips_mm: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def tips_in_color(self, tips_mm: np.ndarray) -> np.ndarray:
        """(5, 3) fingertips in the colour camera, metres (OpenCV)."""
        p = self._to_opencv(tips_mm)
        return (p @ self.E[:, :3].T + self.E[:, 3]) / 1000.0

    def _collect(self, data: Path, sequences, ann_3d) -> None:
        """Fill ``self._items`` from each sequence's colour frames and its 3D annotation file."""
        items = []
        for si, seq in enumerate(sequences):
            sdir = require_dir(data / seq, f"{self.name} sequence {seq}")
            frames = self._color_frames(sdir)
            tips = parse_tip_file(ann_3d(sdir), 3)
            if len(tips) != len(frames):
                raise DatasetFormatError(f"{ann_3d(sdir)} annotates {len(tips)} frames but {sdir / 'color'} holds "
                                         f"{len(frames)} images")
            for fi, (img, t) in enumerate(zip(frames, tips)):
                if self.options.get("annotated_only") and not self._valid(t).any():
                    continue
                items.append((si, fi, img, t))
        self._items = items

    def _load(self, item, index: int) -> HOISample:
        si, fi, img, tips = item
        valid = self._valid(tips)
        cam = self.tips_in_color(np.nan_to_num(tips))
        j3, ann = tips_to_21(cam, valid)
        uv = np.zeros((5, 2))
        uv[valid] = project_points(cam[valid], self.K) if valid.any() else uv[valid]
        j2, _ = tips_to_21(uv, valid)
        return HOISample(rgb=read_rgb(img), K=f32(self.K), cam_R=np.eye(3, dtype=np.float32),
                         cam_t=np.zeros(3, dtype=np.float32), joints_3d=j3, joints_2d=j2, joints_valid=ann,
                         hand_side=self.hand_side, sample_id=index, sequence_id=int(si),
                         frame_index=int(fi), source=self.source)
