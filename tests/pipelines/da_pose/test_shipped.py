"""The shipped da_pose weights: they load through ``--ckpt shipped``, carry how they were made, and
estimate the joints of synthetic HOI crops they never saw far better than the same network untrained,
with meshes that are hands."""

import numpy as np
import torch

from hoikit.pipelines.da_pose.api import PLAUSIBLE_ARTICULATION_MS, PLAUSIBLE_SHAPE_MS, load_net
from hoikit.pipelines.da_pose import DAPoseNet
from hoikit.pipelines.da_pose.evaluate import EvalDataset, run_evaluation
from hoikit.pipelines.da_pose.weights import SHIPPED, read_weights


def _x_path(net, ds) -> dict[str, float]:
    return run_evaluation(net, ds, batch_size=4, refine=False).evaluation.metrics["init_mesh"]


def test_shipped_weights_load_and_beat_the_untrained_network(synth_dataset):
    assert SHIPPED.is_file() and SHIPPED.stat().st_size < 30e6
    meta = read_weights(SHIPPED)["meta"]
    # the cpu recipe: the hand-only warm-up (cpu preset), the occluder stage (cpu-occlude) branched
    # from it, then the joint phase (cpu-joint) branched from that
    from hoikit.pipelines.da_pose import CPU_JOINT_STEPS, PRESETS

    runs = meta["command"].split(" && ")
    assert [r.split(" --out-dir")[0] for r in runs] == [f"hoikit train da-pose --preset {p}" for p in ("cpu", "cpu-occlude", "cpu-joint")]
    assert meta["seed"] == 0 and meta["steps"] == CPU_JOINT_STEPS
    net, step = load_net("shipped")
    assert step == CPU_JOINT_STEPS and net.cfg.image_size == 128
    assert net.cfg.replace(train_data="", eval_data="", occluder_data="") == PRESETS["cpu-joint"]["pipeline"]
    # predict / eval / demo refine with the cpu-joint preset's recipe (docs/experiments.md, 2026-12-25), not Eq. 6
    from hoikit.pipelines.da_pose import REFINEMENTS

    assert "'lm-fingers'" in meta["notes"] and all(getattr(net.cfg, k) == v for k, v in REFINEMENTS["lm-fingers"].items())
    # 128x128 paired scenes of another seed than the training data's (seed 2), so unseen crops
    ds = EvalDataset(str(synth_dataset("paired", num=6, seed=7, image_size=128)), 128)
    trained = _x_path(net, ds)
    torch.manual_seed(0)
    untrained = _x_path(DAPoseNet(net.cfg), ds)
    # measured (x path, six crops): 61.5 vs 169.0 mm mean joint error, 54.8 vs 101.0 root-relative,
    # 16.5 vs 32.7 px in 2D; articulation 0.03, shape 0.34 (the 2026-12-24 CPM weights: 66.2 mm, 20.5 px)
    assert np.isfinite(trained["mpjpe_mm"]) and trained["mpjpe_mm"] < 0.4 * untrained["mpjpe_mm"]
    assert trained["mpjpe_root_mm"] < 0.8 * untrained["mpjpe_root_mm"]
    assert trained["err2d_px"] < 0.8 * untrained["err2d_px"]
    # the meshes are hands (docs/experiments.md, 2026-12-24): p's articulation and shape within the
    # CLI's plausible range (the 2026-12-14 weights, trained without the parameter prior: 2.6 rad^2 and 26)
    assert trained["param_articulation_ms"] < PLAUSIBLE_ARTICULATION_MS and trained["param_shape_ms"] < PLAUSIBLE_SHAPE_MS
