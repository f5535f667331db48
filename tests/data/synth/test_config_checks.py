"""DataConfig values checked by type and range when a config is made (hoikit.data.synth.config_checks)."""

import pytest

from hoikit.data.synth.config_checks import MAX_IMAGE_SIZE
from hoikit.data.synth.scene import preset_config


def test_presets_and_their_defaults_pass():
    for name in ("hand-only", "hoi", "paired", "rgbd", "multiview", "sequence"):
        preset_config(name)
    preset_config("paired", image_size=MAX_IMAGE_SIZE, distance=[0.5, 0.5], fill=(0.5, 1.0), crop_shift=0.0)


def test_one_family_or_pose_kind_is_a_one_element_list():
    cfg = preset_config("paired", families="mug", hand_poses="relaxed")
    assert cfg.families == ("mug",) and cfg.hand_poses == ("relaxed",)
    assert preset_config("paired", families=["mug", "box"]).families == ("mug", "box")


@pytest.mark.parametrize("field,value,message", [
    ("image_size", "abc", r"image_size='abc': expected an integer number of pixels"),
    ("image_size", 64.5, r"image_size=64.5: expected an integer"),
    ("image_size", True, r"image_size=True: expected an integer"),
    ("image_size", 8, r"image_size must be >= 16"),
    ("crop_shift", "nan", r"crop_shift='nan': expected a finite number in \[0, 0.5\]"),
    ("crop_shift", float("nan"), r"crop_shift=nan: expected a finite number"),
    ("sdf_inside", -1, r"sdf_inside=-1: expected an integer >= 1"),
    ("sdf_uniform", 0, r"sdf_uniform=0: expected an integer >= 1"),
    ("distance", [0.7, 0.35], r"distance=\[0.7, 0.35\]: the range is reversed \(low > high\); fix: distance=\[0.35,0.7\]"),
    ("distance", [0.0, 0.5], r"distance=\[0.0, 0.5\]: expected 0 < low <= high"),
    ("distance", 0.5, r"distance=0.5: expected two finite numbers \[low, high\]"),
    ("fill", [0.5, 1.5], r"fill=\[0.5, 1.5\]: expected 0 < low <= high <= 1"),
    ("families", "mugg", r"families=\['mugg'\]: unknown object families \['mugg'\]"),
    ("families", [], r"families=\[\]: expected a name or a non-empty list"),
    ("hand_poses", ["wave"], r"hand_poses=\['wave'\]: unknown kind"),
    ("left_prob", 2, r"left_prob=2: expected a finite number in \[0, 1\]"),
    ("paired", 1, r"paired=1: expected true or false"),
    ("num_objects", 0, r"num_objects=0: expected an integer >= 1"),
    ("rig_radius", 0.0, r"rig_radius=0.0: expected a finite number in \(0, inf\)"),
    ("object_seed", -1, r"object_seed=-1: expected an integer >= 0"),
])
def test_bad_values_name_the_field_and_the_fix(field, value, message):
    with pytest.raises(ValueError, match=message):
        preset_config("paired", **{field: value})


def test_a_huge_image_size_says_what_it_would_take():
    with pytest.raises(ValueError, match=r"image_size=100000: too large, one sample of 1 view\(s\) would need about "
                                         r"792 GiB of memory and 158 GiB of disk; fix: use 16\.\.4096"):
        preset_config("paired", image_size=100000)
    with pytest.raises(ValueError, match=r"of 8 view\(s\) would need about 15.8 GiB"):
        preset_config("multiview", image_size=5000)
