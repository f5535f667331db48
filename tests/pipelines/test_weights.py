"""The shipped weights files: one format and one metadata schema (pipelines/_weights.py)."""

import pytest
import torch

from hoikit.pipelines._weights import META_FIELDS, REQUIRED_META, check_meta
from hoikit.pipelines.da_pose import weights as da_weights
from hoikit.pipelines.rgbd_recon import weights as rgbd_weights

SHIPPED = [(da_weights.SHIPPED, da_weights.WEIGHTS_FORMAT), (rgbd_weights.SHIPPED, rgbd_weights.WEIGHTS_FORMAT)]


@pytest.mark.parametrize("path,fmt", SHIPPED, ids=lambda x: getattr(x, "name", ""))
def test_shipped_weights_carry_the_one_metadata_schema(path, fmt):
    doc = torch.load(path, map_location="cpu", weights_only=True)  # plain tensors and JSON-able facts
    assert doc["format"] == fmt and set(doc) == {"format", "config", "step", "modules", "meta"}
    meta = check_meta(doc["meta"], REQUIRED_META)
    assert meta["steps"] == doc["step"] > 0 and isinstance(meta["seed"], int)
    assert meta["command"].startswith("hoikit train ") and meta["evaluation"].startswith("hoikit eval ")
    assert all(cmd.startswith("hoikit data generate ") for cmd in meta["data"].values())
    assert meta["metrics"] and all(isinstance(v, dict) and v for v in meta["metrics"].values())


def test_check_meta_names_unknown_and_missing_fields():
    assert check_meta({"seed": 0}) == {"seed": 0} and set(REQUIRED_META) <= set(META_FIELDS)
    with pytest.raises(ValueError, match=r"unknown fields \['step'\]"):
        check_meta({"step": 3})
    with pytest.raises(ValueError, match=r"missing \['metrics'\]"):
        check_meta({"command": "c"}, ("command", "metrics"))
