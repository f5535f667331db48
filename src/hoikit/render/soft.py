"""Differentiable soft rasteriser in pure PyTorch (CPU and GPU).

Soft Rasterizer (Liu et al., ICCV 2019): each face f contributes to pixel p with the probability
``D_f(p) = sigmoid(delta * d^2(p, f) / sigma)``, ``d`` the distance (pixels) from the pixel centre to
the face's projected edges and ``delta = +1`` inside, ``-1`` outside (Eq. 1). The silhouette is
``1 - prod_f (1 - D_f)`` (Eq. 4) and colours and depths are aggregated with
``w_f = D_f exp(zn_f / gamma) / (sum_k D_k exp(zn_k / gamma) + exp(eps / gamma))`` (Eq. 5-6), where
``zn = (zfar - z) / (zfar - znear)`` is the normalised inverse depth at the pixel (closer -> larger)
and the background takes the remaining weight. ``hard=True`` is the limit sigma, gamma -> 0: a
z-buffer that picks the nearest face whose projection contains the pixel centre — for checks and as
a CPU data-generation fallback when OpenGL is missing; it carries no useful gradient.

What the renderer draws and how it shades is shared with the OpenGL renderer
(:mod:`hoikit.render.scene`): OpenCV camera frame, pixel centres at integer (u, v), perspective-
correct interpolation, Lambert + ambient shading of interpolated vertex normals.

Work is organised as (face, tile) pairs: every face is binned into the 4x4-pixel tiles its
screen-space box (grown by the sigmoid's reach) touches. A first pass without autograd evaluates
every pair's 16 pixels, keeps the (pixel, face) elements whose coverage exceeds ``cutoff`` (about a
fifth of them) and takes the per-pixel stabiliser of the depth aggregation; the differentiable
pass then runs on the kept elements only and scatters per-pixel sums. By default
(``analytic_backward=True``) both passes run in :mod:`hoikit.render._soft_grad`: pass 1 screens
the pairs' pixels with a cheap edge-line distance bound before the exact geometry, and pass 2 is
an autograd Function with SoftRas' gradients written out by hand (forward + backward ~2.6x
faster than autograd through the same maths on a 2-core CPU, with ~2.4x less memory). Textured meshes, and
``analytic_backward=False``, take the autograd path (the previous implementation: large scenes
run in chunks under activation checkpointing). There is no Python loop over pixels or faces
(only over chunks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.utils.checkpoint import checkpoint

from ..geometry.camera import project
from ..geometry.mesh import vertex_normals
from . import _soft_grad
from .scene import DEFAULT_GREY, Lights, MeshInstance, shade, texture_array

__all__ = ["SoftRasterSettings", "SoftRender", "soft_render", "combine_meshes"]

_TILE = _soft_grad.TILE


@dataclass
class SoftRasterSettings:
    """Settings of :func:`soft_render`."""

    sigma: float = 0.25
    """Sharpness of the coverage sigmoid, pixels^2 (SoftRas' sigma; smaller = sharper edges). Pixel
    centres within ~sqrt(sigma) of an edge shared by two faces see both faces at about 0.5, so the
    silhouette dips to ~0.75 along interior edges in that thin band (a property of Eq. 4)."""
    gamma: float = 1e-4
    """Temperature of the depth aggregation (SoftRas' gamma; smaller = closer to a z-buffer)."""
    eps: float = 1e-3
    """Background's normalised inverse depth in the aggregation."""
    znear: float = 0.01
    """Near plane, metres: faces with a vertex closer than this are dropped."""
    zfar: float = 10.0
    """Far plane, metres (normalises depth for the aggregation)."""
    hard: bool = False
    """z-buffer rasterisation instead of soft aggregation."""
    cutoff: float = 1e-3
    """Coverage below which a face is ignored at a pixel: sets the binning margin, and such (pixel,
    face) elements are dropped before the differentiable pass (each would change the silhouette by
    less than the cutoff and colour / depth by nothing). 1e-3 is 1.2x faster than 1e-4."""
    chunk_pairs: int = 65536
    """(face, tile) pairs per chunk: bounds memory (each pair holds 16 pixels; on the autograd path
    ~0.5 GB of autograd state per chunk, recomputed in backward when there is more than one chunk)."""
    analytic_backward: bool = True
    """Differentiate the soft pass with the hand-written SoftRas gradients
    (:mod:`hoikit.render._soft_grad`, faster, not twice differentiable). False: autograd through the
    same maths (the previous implementation, twice differentiable). Textured meshes always use
    autograd."""


@dataclass
class SoftRender:
    """Result of :func:`soft_render` (B images).

    Attributes:
        silhouette: (B, 1, H, W) soft coverage in [0, 1] (hard: {0, 1}).
        rgb: (B, 3, H, W) colour in [0, 1] over ``background``.
        depth: (B, 1, H, W) camera z in metres, 0 where empty (soft: the aggregated depth).
        mask: (B, 1, H, W) int64 instance id of the nearest face (hard mode only, else None).
        face_index: (B, 1, H, W) int64 index of the nearest face, -1 where empty (hard only).
    """

    silhouette: Tensor
    rgb: Tensor
    depth: Tensor
    mask: Tensor | None = None
    face_index: Tensor | None = None


@dataclass
class _Scene:
    vertices: Tensor  # (B, V, 3)
    faces: Tensor  # (F, 3)
    colors: Tensor  # (B, V | F, 3)
    face_instance: Tensor  # (F,)
    per_face: bool
    face_mesh: Tensor  # (F,) index of the mesh each face comes from
    uv: Tensor | None  # (B, V, 2) when any mesh is textured
    textures: list  # per mesh: (1, 3, Ht, Wt) tensor or None


def _unpack(m, k):
    if isinstance(m, MeshInstance):
        return m.vertices, m.faces, m.colors, m.instance_id, m.uv, m.texture
    m = list(m) + [None] * 6
    return tuple(m[:6])


def combine_meshes(meshes) -> _Scene:
    """Concatenate the meshes of one scene into one (batched) mesh.

    Args:
        meshes: sequence of :class:`hoikit.render.scene.MeshInstance` or tuples ``(vertices
            (B, V_k, 3) | (V_k, 3), faces (F_k, 3), colors | None, instance_id | None, uv | None,
            texture | None)``; colours per vertex (V_k, 3) or per face (F_k, 3), optionally batched.

    Returns:
        the combined scene (vertices (B, V, 3), faces (F, 3), colours, per-face instance ids, ...).
    """
    items = [_unpack(m, k) for k, m in enumerate(meshes)]
    if not items:
        raise ValueError("no meshes to render")
    kinds = set()
    for k, (v, f, c, _, _, tex) in enumerate(items):
        if c is not None and tex is None:
            nv, nf, n = torch.as_tensor(v).shape[-2], len(f), torch.as_tensor(c).shape[-2]
            kinds.add(n == nf and n != nv)  # V == F counts as per vertex, as in the GL renderer
    if len(kinds) > 1:
        raise ValueError("all meshes of a scene must use the same colour kind (per vertex or per face)")
    per_face = kinds.pop() if kinds else False
    vs, fs, cs, ids, fm, uvs, texs = [], [], [], [], [], [], []
    offset, B, any_tex = 0, None, any(t[5] is not None for t in items)
    for k, (v, f, c, iid, uv, tex) in enumerate(items):
        v = torch.as_tensor(v)
        v = v[None] if v.dim() == 2 else v
        f = torch.as_tensor(f, dtype=torch.int64, device=v.device)
        if v.dim() != 3 or v.shape[-1] != 3 or f.dim() != 2 or f.shape[-1] != 3:
            raise ValueError(f"mesh {k}: expected vertices (B, V, 3) or (V, 3) and faces (F, 3), got {tuple(v.shape)} and {tuple(f.shape)}")
        if len(f) and (f.min() < 0 or f.max() >= v.shape[1]):
            raise ValueError(f"mesh {k}: face indices must lie in [0, {v.shape[1]})")
        if not torch.isfinite(v).all():
            raise ValueError(f"mesh {k}: vertices contain NaN or inf")
        B = v.shape[0] if B is None else max(B, v.shape[0])
        n = f.shape[0] if per_face else v.shape[1]
        if c is None or tex is not None:
            c = torch.full((n, 3), DEFAULT_GREY, dtype=v.dtype, device=v.device)
        c = torch.as_tensor(c, dtype=v.dtype, device=v.device)
        c = c[None] if c.dim() == 2 else c
        if c.shape[1] != n:
            raise ValueError(f"mesh {k}: colors must be per vertex ({v.shape[1]}, 3) or per face ({f.shape[0]}, 3), got {tuple(c.shape)}")
        if tex is not None:
            if uv is None:
                raise ValueError(f"mesh {k} has a texture but no uv (V, 2)")
            uvt = torch.as_tensor(uv, dtype=v.dtype, device=v.device)
            if uvt.shape[-2:] != (v.shape[1], 2) or not torch.isfinite(uvt).all():
                raise ValueError(f"mesh {k}: uv must be finite with shape ({v.shape[1]}, 2), got {tuple(uvt.shape)}")
            t = tex if isinstance(tex, Tensor) and tex.dtype.is_floating_point else torch.as_tensor(texture_array(tex, f"mesh {k} texture"))
            if t.dim() != 3 or t.shape[-1] != 3:
                raise ValueError(f"mesh {k}: texture must be (Ht, Wt, 3), got {tuple(t.shape)}")
            texs.append(t.to(dtype=v.dtype, device=v.device).permute(2, 0, 1)[None])
        else:
            uvt = torch.zeros(v.shape[1], 2, dtype=v.dtype, device=v.device)
            texs.append(None)
        vs.append(v)
        fs.append(f + offset)
        cs.append(c)
        uvs.append(uvt[None] if uvt.dim() == 2 else uvt)
        ids.append(torch.full((len(f),), k + 1 if iid is None else int(iid), dtype=torch.int64, device=v.device))
        fm.append(torch.full((len(f),), k, dtype=torch.int64, device=v.device))
        offset += v.shape[1]
    return _Scene(
        vertices=torch.cat([v.expand(B, -1, -1) for v in vs], 1), faces=torch.cat(fs, 0),
        colors=torch.cat([c.expand(B, -1, -1) for c in cs], 1), face_instance=torch.cat(ids, 0),
        per_face=bool(per_face), face_mesh=torch.cat(fm, 0),
        uv=torch.cat([u.expand(B, -1, -1) for u in uvs], 1) if any_tex else None, textures=texs,
    )


def _sample_textures(albedo: Tensor, uvp: Tensor, mesh_of: Tensor, textures: list) -> Tensor:
    """Replace the albedo of textured meshes by bilinear texture samples at the interpolated uv.

    albedo (N, ..., 3), uvp (N, ..., 2), mesh_of (N,) mesh index of each row.
    """
    import torch.nn.functional as Fn

    for m, tex in enumerate(textures):
        if tex is None:
            continue
        rows = (mesh_of == m).nonzero()[:, 0]
        if len(rows) == 0:
            continue
        g = uvp[rows] * 2.0 - 1.0  # [0, 1] over the image -> grid_sample's [-1, 1], corners aligned
        smp = Fn.grid_sample(tex, g.reshape(1, -1, 1, 2), mode="bilinear", padding_mode="border", align_corners=False)
        albedo = albedo.index_put((rows,), smp[0, :, :, 0].T.reshape(g.shape[:-1] + (3,)))
    return albedo


def _pairs(p2: Tensor, zf: Tensor, H: int, W: int, margin: float, znear: float) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """(batch, face, tile x, tile y) of every face-tile overlap; p2 (B, F, 3, 2), zf (B, F, 3)."""
    B, F = p2.shape[:2]
    lo = p2.min(2).values - margin
    hi = p2.max(2).values + margin
    ok = (zf.min(-1).values > znear) & (hi[..., 0] >= -0.5) & (hi[..., 1] >= -0.5) & (lo[..., 0] <= W - 0.5) & (lo[..., 1] <= H - 0.5)
    nx_t, ny_t = math.ceil(W / _TILE), math.ceil(H / _TILE)
    # Pixel i covers [i - 0.5, i + 0.5); tile t holds pixels t*T .. t*T + T - 1.
    tx0 = ((lo[..., 0] + 0.5) / _TILE).floor().clamp(0, nx_t - 1).long()
    tx1 = ((hi[..., 0] + 0.5) / _TILE).floor().clamp(0, nx_t - 1).long()
    ty0 = ((lo[..., 1] + 0.5) / _TILE).floor().clamp(0, ny_t - 1).long()
    ty1 = ((hi[..., 1] + 0.5) / _TILE).floor().clamp(0, ny_t - 1).long()
    nx, ny = tx1 - tx0 + 1, ty1 - ty0 + 1
    count = torch.where(ok, nx * ny, torch.zeros_like(nx)).reshape(-1)
    total = int(count.sum())
    flat = torch.arange(B * F, device=p2.device).repeat_interleave(count)
    start = torch.cumsum(count, 0) - count
    k = torch.arange(total, device=p2.device) - start.repeat_interleave(count)
    nxf = nx.reshape(-1)[flat]
    tx = tx0.reshape(-1)[flat] + k % nxf
    ty = ty0.reshape(-1)[flat] + k // nxf
    return flat // F, flat % F, tx, ty


def _pair_geometry(p2, zf, b, f, tx, ty, H, W, need_distance: bool = True):
    """Per (pair, pixel): pixel index, valid flag, inside flag, squared distance to the edges,
    perspective-correct barycentrics (clamped to the face) and the interpolated z.

    Shapes: (P, 64); the barycentrics are a tuple of three. Coordinates are kept as separate x / y
    tensors: elementwise arithmetic on (P, 64) beats reductions over small trailing axes and
    batched 3x3 products (measured: 1.6x on forward + backward).
    """
    dev = p2.device
    off = torch.arange(_TILE, device=dev)
    px = (tx[:, None, None] * _TILE + off[None, None, :]).expand(-1, _TILE, -1).reshape(-1, _TILE * _TILE)
    py = (ty[:, None, None] * _TILE + off[None, :, None]).expand(-1, -1, _TILE).reshape(-1, _TILE * _TILE)
    valid = (px < W) & (py < H)
    inside, d2, bary, zp = _geometry(p2, zf, b, f, px.to(p2.dtype), py.to(p2.dtype), need_distance)
    pix = b[:, None] * (H * W) + py * W + px
    return pix, valid, inside, d2, bary, zp


def _geometry(p2, zf, b, f, qx, qy, need_distance: bool = True):
    """Inside flag, squared edge distance, clamped perspective-correct barycentrics and z of pixel
    centres (qx, qy) (P, K) against faces (b, f) (P,) of the projected mesh p2 (B, F, 3, 2)."""
    tri = p2[b, f]  # (P, 3, 2)
    z = zf[b, f]  # (P, 3)
    ax, ay = tri[:, 0, 0:1], tri[:, 0, 1:2]
    bx, by = tri[:, 1, 0:1], tri[:, 1, 1:2]
    cx, cy = tri[:, 2, 0:1], tri[:, 2, 1:2]
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)  # (P, 1)
    degenerate = area.abs() < 1e-12
    inv = 1.0 / torch.where(degenerate, torch.full_like(area, 1e-12), area)
    l0 = ((bx - qx) * (cy - qy) - (by - qy) * (cx - qx)) * inv
    l1 = ((cx - qx) * (ay - qy) - (cy - qy) * (ax - qx)) * inv
    l2 = 1.0 - l0 - l1
    inside = (l0 > 0) & (l1 > 0) & (l2 > 0) & ~degenerate
    d2 = None
    if need_distance:
        def seg_d2(x0, y0, x1, y1):
            ex, ey = x1 - x0, y1 - y0  # (P, 1): per-face work stays out of the (P, 64) tensors
            inv_len2 = 1.0 / (ex * ex + ey * ey).clamp_min(1e-20)
            rx, ry = qx - x0, qy - y0
            t = ((rx * ex + ry * ey) * inv_len2).clamp(0, 1)
            dx, dy = rx - t * ex, ry - t * ey
            return dx * dx + dy * dy

        d2 = torch.minimum(torch.minimum(seg_d2(ax, ay, bx, by), seg_d2(bx, by, cx, cy)), seg_d2(cx, cy, ax, ay))
    # Clamp to the face, then perspective-correct: w_i = l_i / z_i, z = 1 / sum w_i.
    c0, c1, c2 = l0.clamp_min(0), l1.clamp_min(0), l2.clamp_min(0)
    iz = 1.0 / z  # (P, 3)
    w0, w1, w2 = c0 * iz[:, 0:1], c1 * iz[:, 1:2], c2 * iz[:, 2:3]
    inv_ws = 1.0 / (w0 + w1 + w2).clamp_min(1e-20)
    zp = (c0 + c1 + c2).clamp_min(1e-12) * inv_ws
    bary = (w0 * inv_ws, w1 * inv_ws, w2 * inv_ws)  # three (P, K) tensors
    return inside, d2, bary, zp


def soft_render(
    meshes,
    K: Tensor,
    image_size: tuple[int, int],
    settings: SoftRasterSettings | None = None,
    lights: Lights | None = Lights(),
    background: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> SoftRender:
    """Render meshes (camera frame) into silhouettes, colours and depth, differentiably.

    Args:
        meshes: sequence of :class:`hoikit.render.scene.MeshInstance` (the OpenGL renderer's input)
            or tuples ``(vertices (B, V, 3) | (V, 3), faces (F, 3), colors | None, instance_id |
            None, uv | None, texture | None)``; colours per vertex (V, 3) or per face (F, 3) in
            [0, 1] (the texture estimator of Baek et al., CVPR 2020, predicts one colour per face),
            optionally batched; a texture (Ht, Wt, 3) with per-vertex uv replaces the colours
            (differentiable in both).
        K: (B, 3, 3) or (3, 3) intrinsics.
        image_size: ``(H, W)``.
        settings: :class:`SoftRasterSettings`.
        lights: shading (:class:`hoikit.render.scene.Lights`); None renders the unshaded albedo.
        background: background colour.

    Returns:
        :class:`SoftRender`.
    """
    st = settings or SoftRasterSettings()
    sc = combine_meshes(meshes)
    V, Fc, C, fid, per_face = sc.vertices, sc.faces, sc.colors, sc.face_instance, sc.per_face
    B = V.shape[0]
    H, W = int(image_size[0]), int(image_size[1])
    K = torch.as_tensor(K, dtype=V.dtype, device=V.device)
    K = K[None] if K.dim() == 2 else K
    if K.shape[1:] != (3, 3) or K.shape[0] not in (1, B):
        raise ValueError(f"K must be (3, 3) or (B, 3, 3) with B={B}, got {tuple(K.shape)}")
    K = K.expand(B, 3, 3)
    p2 = project(V, K)[:, Fc]  # (B, F, 3, 2)
    zf = V[..., 2][:, Fc]  # (B, F, 3)
    if lights is not None:
        normals = vertex_normals(V, Fc)
    else:
        normals = None
    margin = 0.0 if st.hard else math.sqrt(st.sigma * math.log(1.0 / st.cutoff))
    b, f, tx, ty = _pairs(p2, zf, H, W, margin, st.znear)
    bg = torch.as_tensor(background, dtype=V.dtype, device=V.device)
    HW = B * H * W
    if st.hard:
        return _hard(p2, zf, b, f, tx, ty, H, W, B, V, Fc, C, fid, per_face, normals, lights, bg, st, sc)
    if st.analytic_backward and sc.uv is None:
        return _soft_analytic(p2, zf, b, f, tx, ty, H, W, Fc, C, per_face, normals, lights, bg, st, margin)

    def interp(A_, b_, f_, bary):
        a = A_[b_[:, None], Fc[f_]]  # (P, 3 vertices, 3 channels)
        return bary[0][..., None] * a[:, None, 0] + bary[1][..., None] * a[:, None, 1] + bary[2][..., None] * a[:, None, 2]

    def colour(C_, N_, b_, f_, bary):
        if per_face:
            albedo = C_[b_, f_][:, None, :].expand(-1, bary[0].shape[1], -1)
        else:
            albedo = interp(C_, b_, f_, bary)
        if sc.uv is not None:
            albedo = _sample_textures(albedo, interp(sc.uv, b_, f_, bary), sc.face_mesh[f_], sc.textures)
        if N_ is not None:
            n = interp(N_, b_, f_, bary)
            albedo = shade(albedo, n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12), lights)
        return albedo

    # Pass 1 (no autograd): which (pair, pixel) elements a face covers above the cutoff, and the
    # per-pixel stabiliser of the exponentials (the largest zn among them). Elements below the
    # cutoff contribute < cutoff to the silhouette and nothing to colour or depth; they are dropped.
    zmax = torch.full((HW,), st.eps, dtype=V.dtype, device=V.device)
    live_b, live_f, live_x, live_y = [], [], [], []
    with torch.no_grad():
        for s, e in [(s, min(s + st.chunk_pairs, len(b))) for s in range(0, len(b), st.chunk_pairs)]:
            pix, valid, inside, d2, _, zp = _pair_geometry(p2, zf, b[s:e], f[s:e], tx[s:e], ty[s:e], H, W)
            D = torch.sigmoid(torch.where(inside, d2, -d2) / st.sigma) * valid
            live = D > st.cutoff
            zn = (st.zfar - zp) / (st.zfar - st.znear)
            zmax.scatter_reduce_(0, pix[live], zn[live], "amax")
            pi, ki = live.nonzero(as_tuple=True)
            live_b.append(b[s:e][pi])
            live_f.append(f[s:e][pi])
            live_x.append((tx[s:e][pi] * _TILE + ki % _TILE))
            live_y.append((ty[s:e][pi] * _TILE + ki // _TILE))
    lb, lf = torch.cat(live_b), torch.cat(live_f)
    lx, ly = torch.cat(live_x), torch.cat(live_y)
    n_live = len(lb)
    step = st.chunk_pairs * _TILE * _TILE  # elements per chunk of pass 2
    need_grad = torch.is_grad_enabled() and any(t is not None and t.requires_grad for t in (p2, zf, C, normals))

    def part(p2_, zf_, C_, N_, lb_, lf_, lx_, ly_):
        inside, d2, bary, zp = _geometry(p2_, zf_, lb_, lf_, lx_[:, None].to(p2_.dtype), ly_[:, None].to(p2_.dtype))
        D = torch.sigmoid(torch.where(inside, d2, -d2) / st.sigma)  # (N, 1)
        zn = (st.zfar - zp) / (st.zfar - st.znear)
        pix = lb_[:, None] * (H * W) + ly_[:, None] * W + lx_[:, None]
        ex = D * torch.exp((zn - zmax[pix]) / st.gamma)  # zn <= zmax for live elements: no overflow
        albedo = colour(C_, N_, lb_, lf_, bary)
        return (torch.log1p(-D.clamp(max=1 - 1e-7)).reshape(-1), (ex[..., None] * albedo).reshape(-1, 3),
                (ex * zp).reshape(-1), ex.reshape(-1), pix.reshape(-1))

    log_empty = torch.zeros(HW, dtype=V.dtype, device=V.device)
    num_rgb = torch.zeros(HW, 3, dtype=V.dtype, device=V.device)
    num_z = torch.zeros(HW, dtype=V.dtype, device=V.device)
    den = torch.zeros(HW, dtype=V.dtype, device=V.device)
    chunks = [(s, min(s + step, n_live)) for s in range(0, n_live, step)]
    for s, e in chunks:
        args = (lb[s:e], lf[s:e], lx[s:e], ly[s:e])
        if need_grad and len(chunks) > 1:  # recompute in backward: memory bounded by one chunk
            le, nr, nz, dn, pix = checkpoint(part, p2, zf, C, normals, *args, use_reentrant=False)
        else:
            le, nr, nz, dn, pix = part(p2, zf, C, normals, *args)
        log_empty = log_empty.index_add(0, pix, le)
        num_rgb = num_rgb.index_add(0, pix, nr)
        num_z = num_z.index_add(0, pix, nz)
        den = den.index_add(0, pix, dn)
    bgw = torch.exp((st.eps - zmax) / st.gamma)
    total = den + bgw
    rgb = (num_rgb + bgw[:, None] * bg) / total[:, None]
    depth = num_z / total
    sil = 1.0 - torch.exp(log_empty)
    return SoftRender(
        silhouette=sil.view(B, 1, H, W),
        rgb=rgb.view(B, H, W, 3).permute(0, 3, 1, 2),
        depth=depth.view(B, 1, H, W),
    )


def _soft_analytic(p2, zf, b, f, tx, ty, H, W, Fc, C, per_face, normals, lights, bg, st, margin) -> SoftRender:
    """The soft pass through :mod:`hoikit.render._soft_grad` (same maths as the autograd path)."""
    B, F = p2.shape[:2]
    BF, HW = B * F, B * H * W
    dt, dev = p2.dtype, p2.device
    # Row tables over the faces (autograd tracks these; the Function returns their gradients).
    geo_t = torch.cat([p2.reshape(BF, 6), zf.reshape(BF, 3)], 1).T.contiguous()  # (9, BF)
    col_t = (C.reshape(BF, 3) if per_face else C[:, Fc].reshape(BF, 9)).T.contiguous()
    nrm_t = None if normals is None else normals[:, Fc].reshape(BF, 9).T.contiguous()
    if lights is not None:
        dirs = torch.as_tensor(lights.direction_array(), dtype=dt, device=dev)
        inten = torch.as_tensor(lights.intensities, dtype=dt, device=dev)
        ambient = float(lights.ambient)
    else:
        dirs = inten = torch.zeros(0, dtype=dt, device=dev)
        ambient = 0.0
    fc = _soft_grad.face_constants(geo_t[:6], geo_t[6:9])
    zmax = torch.full((HW,), st.eps, dtype=dt, device=dev)
    flat = b * F + f
    lives = [
        _soft_grad.find_live(fc, flat[s:e], tx[s:e], ty[s:e], F, H, W, st.sigma, st.cutoff, margin, st.zfar, st.znear, zmax)
        for s, e in [(s, min(s + st.chunk_pairs, len(b))) for s in range(0, len(b), st.chunk_pairs)] or [(0, 0)]
    ]  # an empty scene still runs one (empty) chunk: the outputs stay connected to the inputs
    cfg = _soft_grad.AggregateConfig(st.sigma, st.gamma, st.znear, st.zfar, HW, per_face, ambient)
    acc = None
    for live in lives:  # zmax is complete: pass 2, chunk by chunk
        out = _soft_grad.SoftAggregate.apply(geo_t, col_t, nrm_t, fc, live, zmax, dirs, inten, cfg)
        acc = out if acc is None else acc + out
    bgw = torch.exp((st.eps - zmax) / st.gamma)
    total = acc[5] + bgw
    rgb = (acc[1:4] + bgw * bg[:, None]) / total
    depth = acc[4] / total
    sil = 1.0 - torch.exp(acc[0])
    return SoftRender(
        silhouette=sil.view(B, 1, H, W),
        rgb=rgb.view(3, B, H, W).permute(1, 0, 2, 3),
        depth=depth.view(B, 1, H, W),
    )


def _hard(p2, zf, b, f, tx, ty, H, W, B, V, Fc, C, fid, per_face, normals, lights, bg, st, sc) -> SoftRender:
    HW = B * H * W
    dev, dt = V.device, V.dtype
    zbest = torch.full((HW,), float("inf"), dtype=dt, device=dev)
    chunks = [(s, min(s + st.chunk_pairs, len(b))) for s in range(0, len(b), st.chunk_pairs)]
    with torch.no_grad():
        for s, e in chunks:
            pix, valid, inside, _, _, zp = _pair_geometry(p2, zf, b[s:e], f[s:e], tx[s:e], ty[s:e], H, W, need_distance=False)
            hit = valid & inside & (zp > st.znear)
            zbest.scatter_reduce_(0, pix[hit], zp[hit], "amin")
        fbest = torch.full((HW,), torch.iinfo(torch.int64).max, dtype=torch.int64, device=dev)
        for s, e in chunks:
            pix, valid, inside, _, _, zp = _pair_geometry(p2, zf, b[s:e], f[s:e], tx[s:e], ty[s:e], H, W, need_distance=False)
            hit = valid & inside & (zp > st.znear) & (zp == zbest[pix])
            fbest.scatter_reduce_(0, pix[hit], f[s:e][:, None].expand_as(pix)[hit], "amin")
    covered = fbest != torch.iinfo(torch.int64).max
    face = torch.where(covered, fbest, torch.full_like(fbest, -1))
    # Attributes of the winning face at each covered pixel, recomputed exactly (differentiable in
    # the face's vertices, but not across face changes).
    idx = covered.nonzero()[:, 0]
    bi = idx // (H * W)
    fi = face[idx]
    rem = idx % (H * W)
    py, px = rem // W, rem % W
    q = torch.stack([px, py], -1).to(dt)
    tri = p2[bi, fi]
    z = zf[bi, fi]

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    a, bb, c = tri[:, 0], tri[:, 1], tri[:, 2]
    area = cross(bb - a, c - a)
    lam = torch.stack([cross(bb - q, c - q) / area, cross(c - q, a - q) / area], -1)
    lam = torch.cat([lam, 1 - lam.sum(-1, keepdim=True)], -1)
    w = lam / z
    zp = 1.0 / w.sum(-1)
    bary = w * zp[:, None]
    if per_face:
        albedo = C[bi, fi]
    else:
        albedo = (bary[..., None] * C[bi[:, None], Fc[fi]]).sum(1)
    if sc.uv is not None:
        uvp = (bary[..., None] * sc.uv[bi[:, None], Fc[fi]]).sum(1)
        albedo = _sample_textures(albedo, uvp, sc.face_mesh[fi], sc.textures)
    if normals is not None:
        n = (bary[..., None] * normals[bi[:, None], Fc[fi]]).sum(1)
        albedo = shade(albedo, n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12), lights)
    rgb = bg.expand(HW, 3).clone().index_put((idx,), albedo)
    depth = torch.zeros(HW, dtype=dt, device=dev).index_put((idx,), zp)
    sil = covered.to(dt)
    mask = torch.zeros(HW, dtype=torch.int64, device=dev).index_put((idx,), fid[fi])
    return SoftRender(
        silhouette=sil.view(B, 1, H, W),
        rgb=rgb.view(B, H, W, 3).permute(0, 3, 1, 2),
        depth=depth.view(B, 1, H, W),
        mask=mask.view(B, 1, H, W),
        face_index=face.view(B, 1, H, W),
    )
