"""The shipped weights files: one format and one metadata schema (pipelines/_weights.py)."""

from pathlib import Path

import pytest
import torch

from hoikit.pipelines._weights import META_FIELDS, REQUIRED_META, check_meta
from hoikit.pipelines.da_pose import weights as da_weights
from hoikit.pipelines.rgbd_recon import weights as rgbd_weights
from hoikit.pipelines.sparse_view import weights as sv_weights
from hoikit.pipelines.sparse_view.pipeline import SHIPPED as SV_SHIPPED

SV_DIR = Path(sv_weights.__file__).with_name("shipped")
SHIPPED = [(da_weights.SHIPPED, da_weights.WEIGHTS_FORMAT), (rgbd_weights.SHIPPED, rgbd_weights.WEIGHTS_FORMAT)] + [
    (SV_DIR / f, sv_weights.WEIGHTS_FORMAT) for f in SV_SHIPPED.values()]


@pytest.mark.parametrize("path,fmt", SHIPPED, ids=lambda x: getattr(x, "name", ""))
def test_shipped_weights_carry_the_one_metadata_schema(path, fmt):
    doc = torch.load(path, map_location="cpu", weights_only=True)  # plain tensors and JSON-able facts
    assert doc["format"] == fmt and set(doc) == {"format", "config", "step", "modules", "meta"}
    meta = check_meta(doc["meta"], REQUIRED_META)
    assert meta["steps"] == doc["step"] > 0 and isinstance(meta["seed"], int)
    assert meta["command"].startswith("hoikit train ") and isinstance(meta["evaluation"], str) and meta["evaluation"]
    assert all(cmd.startswith("hoikit data generate ") for cmd in meta["data"].values())
    assert meta["metrics"] and all(isinstance(v, dict) and v for v in meta["metrics"].values())


def test_the_slim_sparse_view_files_load_and_render_as_scenes():
    from hoikit.pipelines.sparse_view import load_models, read_pose, render_views, turntable_cameras  # noqa: F401
    from hoikit.pipelines.sparse_view.pipeline import load_scene

    scene, cfg, extra = load_scene("shipped:hand")
    assert extra["content"] == "hand" and scene.hand is not None and not scene.training
    doc = sv_weights.read_weights(SV_DIR / SV_SHIPPED["hand"])
    assert set(doc["modules"]) == {"scene"}  # no optimiser state, no per-sample pose offsets
    assert all(torch.equal(v, doc["modules"]["scene"][k]) for k, v in scene.state_dict().items())


def test_check_meta_names_unknown_and_missing_fields():
    assert check_meta({"seed": 0}) == {"seed": 0} and set(REQUIRED_META) <= set(META_FIELDS)
    with pytest.raises(ValueError, match=r"unknown fields \['step'\]"):
        check_meta({"step": 3})
    with pytest.raises(ValueError, match=r"missing \['metrics'\]"):
        check_meta({"command": "c"}, ("command", "metrics"))
