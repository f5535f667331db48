"""Dataset presets of the synthetic data engine (a light module: the CLI lists them without importing the engine)."""

__all__ = ["PRESETS"]

#: Dataset presets: the three data types of Baek et al. (CVPR 2020: hand-only, hoi, paired), the
#: RGB-D data with SDF samples of the Sensors 2026 RGB-D paper, and the multi-view rigs and
#: sequences of Qu et al. (ICCV 2023).
PRESETS: dict[str, dict] = {
    "hand-only": dict(content="hand", paired=False, sdf=False),
    "hoi": dict(content="hoi", paired=False, sdf=False),
    "paired": dict(content="hoi", paired=True, sdf=True),
    "rgbd": dict(content="hoi", paired=False, depth_noise=True, sdf=True),
    "multiview": dict(content="hoi", paired=False, sdf=False, num_views=8, image_size=128),
    "sequence": dict(content="hoi", paired=False, sdf=False, num_views=8, image_size=128, sequence_length=16),
}
