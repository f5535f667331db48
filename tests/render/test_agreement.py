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


def test_textures_agree_and_sample_bilinearly():
    # A textured quad facing the camera plus a textured sphere, both renderers.
    tex = np.zeros((8, 8, 3), np.float32)
    tex[::2, ::2] = [1.0, 0.2, 0.1]
    tex[1::2, 1::2] = [0.1, 0.3, 1.0]
    tex[..., 1] += np.linspace(0, 0.5, 8)[None, :]
    quad_v = np.array([[-0.05, -0.04, 0.3], [0.05, -0.04, 0.3], [0.05, 0.04, 0.3], [-0.05, 0.04, 0.3]])
    quad_uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])  # u right, v down the image
    quad_f = np.array([[0, 2, 1], [0, 3, 2]])
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    sv = np.asarray(s.vertices) + [0.0, 0.0, 0.25]
    suv = np.stack([np.arctan2(s.vertices[:, 0], s.vertices[:, 2]) / (2 * np.pi) + 0.5, np.arccos(np.clip(s.vertices[:, 1] / 0.02, -1, 1)) / np.pi], 1)
    K = np.array([[400.0, 0.0, 63.5], [0.0, 400.0, 47.5], [0.0, 0.0, 1.0]])
    lights = Lights(ambient=1.0, directions=((0.0, 0.0, -1.0),), intensities=(0.0,))
    inst = [MeshInstance(quad_v, quad_f, uv=quad_uv, texture=tex), MeshInstance(sv, np.asarray(s.faces), uv=suv, texture=(tex * 255).astype(np.uint8))]
    gl = GLRenderer(128, 96).render(inst, K, lights=lights)
    t = soft_render(inst, torch.tensor(K), (96, 128), SoftRasterSettings(hard=True), lights=lights)
    trgb = np.round(t.rgb[0].permute(1, 2, 0).numpy() * 255)
    tm = t.mask[0, 0].numpy()
    shared = (gl.mask > 0) & (tm == gl.mask)
    assert (gl.mask == 1).sum() > 2000 and (gl.mask == 2).sum() > 300
    assert np.abs(gl.rgb[shared].astype(float) - trgb[shared]).mean() < 2.0
    # Analytic check on the quad: pixel (u, v) -> texture coordinate, bilinear with clamped edges.
    j, i = 20, 110  # on the quad, clear of the sphere
    x = (i - K[0, 2]) * 0.3 / K[0, 0]
    y = (j - K[1, 2]) * 0.3 / K[1, 1]
    tu, tv = (x + 0.05) / 0.1 * 8 - 0.5, (y + 0.04) / 0.08 * 8 - 0.5
    i0, j0 = int(np.floor(tu)), int(np.floor(tv))
    a, b = tu - i0, tv - j0
    c = lambda jj, ii: tex[np.clip(jj, 0, 7), np.clip(ii, 0, 7)]  # noqa: E731
    ref = (1 - a) * (1 - b) * c(j0, i0) + a * (1 - b) * c(j0, i0 + 1) + (1 - a) * b * c(j0 + 1, i0) + a * b * c(j0 + 1, i0 + 1)
    assert gl.mask[j, i] == 1 and tm[j, i] == 1
    assert np.allclose(t.rgb[0, :, j, i].numpy(), ref, atol=1e-4)
    assert np.abs(gl.rgb[j, i] / 255.0 - ref).max() < 2.5 / 255
    # Gradients reach the texture through the soft rasteriser.
    tt = torch.tensor(tex, requires_grad=True)
    r = soft_render([(torch.tensor(quad_v), torch.tensor(quad_f), None, 1, torch.tensor(quad_uv), tt)], torch.tensor(K), (96, 128), lights=lights)
    r.rgb.sum().backward()
    assert tt.grad.abs().sum() > 0 and torch.isfinite(tt.grad).all()
