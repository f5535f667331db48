"""The OpenGL renderer and the hard torch rasteriser draw the same scene alike."""

import numpy as np
import pytest
import torch
import trimesh

from hoikit.hand import HandModel, named_pose
from hoikit.render import GLRenderer, Lights, MeshInstance, SoftRasterSettings, soft_render


@pytest.fixture(scope="module")
def scene():
    hand = HandModel()
    pose = named_pose("pinch", hand.joint_frames, global_orient=torch.tensor([[-np.pi / 2, 0.3, 0.2]]))
    hv = hand(pose, trans=torch.tensor([[-0.07, 0.01, 0.42]])).vertices[0].detach().double()
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.025)
    ov = torch.tensor(s.vertices) + torch.tensor([0.0, 0.02, 0.40])
    of = torch.tensor(s.faces, dtype=torch.int64)
    hc = torch.tensor([0.92, 0.71, 0.6], dtype=torch.float64).expand(778, 3).clone()
    hc[:, 1] += 0.2 * torch.sin(hv[:, 0] * 200)  # some colour variation to interpolate
    oc = torch.rand(len(ov), 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    K = np.array([[520.0, 0.0, 96.3], [0.0, 515.0, 80.7], [0.0, 0.0, 1.0]])
    return [(hv, hand.faces, hc, 1), (ov, of, oc, 2)], K


def test_gl_and_hard_torch_agree(scene):
    meshes, K = scene
    lights = Lights(ambient=0.3, directions=((0.2, -0.4, -1.0), (-1.0, 0.0, -0.5)), intensities=(0.6, 0.3))
    H, W = 160, 192
    gl = GLRenderer(W, H).render([MeshInstance(v.numpy(), f.numpy(), c.numpy(), i) for v, f, c, i in meshes], K, lights=lights)
    t = soft_render(meshes, torch.tensor(K), (H, W), SoftRasterSettings(hard=True), lights=lights)
    tmask = t.mask[0, 0].numpy()
    for inst in (1, 2):
        a, b = gl.mask == inst, tmask == inst
        assert a.sum() > 500
        assert (a & b).sum() / (a | b).sum() >= 0.99, f"instance {inst} IoU"
    shared = (gl.mask > 0) & (tmask == gl.mask)
    dz = np.abs(gl.depth[shared] - t.depth[0, 0].numpy()[shared])
    assert dz.max() < 1e-3  # 1 mm
    trgb = np.round(t.rgb[0].permute(1, 2, 0).numpy() * 255)
    mad = np.abs(gl.rgb[shared].astype(float) - trgb[shared]).mean()
    assert mad < 2.0, f"RGB mean absolute difference {mad:.2f}/255"
    assert np.array_equal(gl.rgb[gl.mask == 0], np.zeros(((gl.mask == 0).sum(), 3), np.uint8))
