"""The shipped rgbd_recon weights: they load through ``--ckpt shipped``, carry how they were made,
and reconstruct held-out synthetic frames far better than the same network untrained."""

import numpy as np
import torch

from hoikit.pipelines.rgbd_recon import check_inputs, load_net, prepare_inputs
from hoikit.data import HOIDataset
from hoikit.pipelines.rgbd_recon import RGBDReconNet
from hoikit.pipelines.rgbd_recon.evaluate import ground_truth_from_sample
from hoikit.pipelines.rgbd_recon.weights import SHIPPED, read_weights


def _joint_errors_cm(net, ds) -> np.ndarray:
    errs = []
    for i in range(len(ds)):
        s = ds[i]
        depth = np.asarray(s.depth, np.float32)
        x, d, K = prepare_inputs(s.rgb, depth, check_inputs(s.rgb, depth, s.K), net.cfg.image_size)
        with torch.no_grad():
            out = net(x, d, K)
        errs.append(np.linalg.norm(out.joints[0].double().numpy() - ground_truth_from_sample(s).joints, axis=1).mean() * 100)
    return np.array(errs)


def test_shipped_weights_load_and_beat_the_untrained_network(synth_dataset):
    assert SHIPPED.is_file() and SHIPPED.stat().st_size < 40e6
    meta = read_weights(SHIPPED)["meta"]
    assert "hoikit train rgbd-recon --preset cpu" in meta["command"] and meta["seed"] == 0 and meta["steps"] == 14000
    torch.manual_seed(0)
    net, step = load_net("shipped")
    assert step == 14000 and net.cfg.image_size == 128 and net.scm is not None
    ds = HOIDataset(synth_dataset("rgbd", num=6))  # 64x64 frames, resized to the model's 128 like any input
    trained = _joint_errors_cm(net, ds)
    untrained = _joint_errors_cm(RGBDReconNet(net.cfg).eval(), ds)
    # measured: 1.54 cm vs 5.84 cm mean joint error (camera frame, no alignment; six tiny 64x64 frames
    # upsampled to the model's 128)
    assert trained.mean() < 3.0 and trained.mean() < 0.5 * untrained.mean()
