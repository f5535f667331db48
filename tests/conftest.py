import pytest
import torch


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


#: Tiny settings of each synthetic preset for tests: 64x64 images, few SDF points, short sequences.
TINY = dict(image_size=64, sdf_inside=40, sdf_outside=40, sdf_uniform=40, num_objects=4)
TINY_NUM = {"hand-only": 3, "hoi": 3, "paired": 3, "rgbd": 3, "multiview": 2, "sequence": 8}


@pytest.fixture(scope="session")
def synth_dataset(tmp_path_factory):
    """Factory: ``synth_dataset(preset, **overrides) -> Path`` of a tiny dataset generated once per
    session (cached by preset and overrides); pipelines' tests read their data from it."""
    from hoikit.data.synth.generate import generate

    cache = {}

    def make(preset: str, num: int | None = None, seed: int = 0, **overrides):
        key = (preset, num, seed, tuple(sorted(overrides.items())))
        if key not in cache:
            extra = {"num_views": 3, "sequence_length": 4} if preset in ("multiview", "sequence") else {}
            if preset != "sequence":
                extra.pop("sequence_length", None)
            out = tmp_path_factory.mktemp(f"synth_{preset}")
            generate(out, num or TINY_NUM[preset], preset=preset, seed=seed, progress=False, **{**TINY, **extra, **overrides})
            cache[key] = out
        return cache[key]

    return make
