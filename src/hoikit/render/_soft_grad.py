"""Fast core of the soft rasteriser: live-element search and an autograd Function with SoftRas'
analytic gradients (Liu et al., ICCV 2019, Sec. 3.2-3.3).

The maths is the one :mod:`hoikit.render.soft` states (coverage ``D = sigmoid(+-d^2 / sigma)``,
silhouette ``1 - prod(1 - D)``, softmax-like depth aggregation); this module evaluates it on flat
lists of (pixel, face) *elements* with face data in row tables ``(k, B*F)``, so every per-element
tensor is a contiguous 1-D row (strided column views are ~10x slower on the CPU).

* :func:`face_constants` — per-face values of the projected mesh (no autograd).
* :func:`find_live` — pass 1, without autograd: every (face, tile) pair's 16 pixels are first
  screened with a cheap lower bound of their distance to the face (the three edge-line distances,
  affine in the pixel, all 48 values of a pair from one small matrix product), then the ~1.1x as
  many survivors as live elements get the exact geometry; those whose coverage exceeds the cutoff
  are the live elements, and the per-pixel maximum of their normalised inverse depth (the
  aggregation's stabiliser) is updated.
* :class:`SoftAggregate` — pass 2: coverage, colour (per-vertex or per-face, Lambert + ambient
  shading of interpolated normals), depth and the per-pixel sums
  ``[sum log(1 - D), sum w * rgb, sum w * z, sum w]`` (``w = D exp((zn - zmax) / gamma)``); its
  backward is written out by hand (chain rule through the shading, the perspective-correct
  barycentrics, the edge functions and the nearest edge's distance) and sums the per-face
  gradients in one segmented reduction (elements are sorted by face), instead of autograd's graph
  of ~150 broadcast ops and its scatter-backward of every gather.

``soft_render(..., SoftRasterSettings(analytic_backward=False))`` runs the same pass 2 through
autograd (the previous implementation, also used for textured meshes); the tests check that both
agree and gradcheck this one in float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

TILE = 4


@dataclass
class FaceConstants:
    """Per-face values of the projected mesh, rows of ``(k, B*F)`` tensors (no autograd)."""

    geo: Tensor  # (13, BF): ax ay bx by cx cy inv iz0 iz1 iz2 il2_ab il2_bc il2_ca
    screen: Tensor  # (9, BF): ax ay bx by cx cy hs0 hs1 hs2 (stage-A edge scales)
    slot_xy: Tensor  # (2, BF*3): projected vertex k of face f at column 3 f + k
    slot_il2: Tensor  # (BF*3,): 1 / |edge|^2 of the edge from vertex k to vertex k + 1
    nondeg: Tensor  # (BF,) 1.0 where the face is not degenerate
    any_degenerate: bool


def face_constants(p6: Tensor, z3: Tensor) -> FaceConstants:
    """p6 (6, BF) rows ax ay bx by cx cy (pixels); z3 (3, BF) camera z of the three vertices."""
    with torch.no_grad():
        ax, ay, bx, by, cx, cy = p6.unbind(0)
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        degenerate = area.abs() < 1e-12
        inv = 1.0 / torch.where(degenerate, torch.full_like(area, 1e-12), area)

        def il2(x0, y0, x1, y1):
            ex, ey = x1 - x0, y1 - y0
            return 1.0 / (ex * ex + ey * ey).clamp_min(1e-20)

        def hs(x0, y0, x1, y1):  # sign(area) / |edge|: edge function -> signed distance
            return torch.where(degenerate, torch.zeros_like(area), torch.sign(area) / torch.hypot(x1 - x0, y1 - y0).clamp_min(1e-6))

        i_ab, i_bc, i_ca = il2(ax, ay, bx, by), il2(bx, by, cx, cy), il2(cx, cy, ax, ay)
        geo = torch.stack([ax, ay, bx, by, cx, cy, inv, *(1.0 / z3).unbind(0), i_ab, i_bc, i_ca])
        screen = torch.stack([ax, ay, bx, by, cx, cy, hs(bx, by, cx, cy), hs(cx, cy, ax, ay), hs(ax, ay, bx, by)])
        slot_xy = p6.detach().reshape(3, 2, -1).permute(1, 2, 0).reshape(2, -1)
        slot_il2 = torch.stack([i_ab, i_bc, i_ca], 1).reshape(-1)
        return FaceConstants(geo, screen, slot_xy, slot_il2, (~degenerate).to(p6.dtype), bool(degenerate.any()))


_SCREEN_MAPS: dict = {}


def _screen_map(dt, dev) -> Tensor:
    """(9, 48) block-diagonal map: rows (1, kx, ky) of edge i -> its 16 pixels at columns 16 i + k,
    pixel k = 4 ky + kx of the tile."""
    key = (dt, str(dev))
    if key not in _SCREEN_MAPS:
        k = torch.arange(TILE * TILE)
        block = torch.stack([torch.ones(TILE * TILE), (k % TILE).float(), (k // TILE).float()])
        _SCREEN_MAPS[key] = torch.block_diag(block, block, block).to(dtype=dt, device=dev)
    return _SCREEN_MAPS[key]


@dataclass
class LiveElements:
    """Live (pixel, face) elements of one chunk (sorted by face)."""

    face: Tensor  # (N,) int64 flat face index b * F + f
    pix: Tensor  # (N,) int64 flat pixel index b * H * W + y * W + x
    slots: Tensor  # (2, N) int64 columns 3 f + k, 3 f + (k + 1) % 3 of the nearest edge's vertices
    geo: Tensor  # (7, N) rows qx qy D l0 l1 l2 zp (pixel centre, coverage, barycentrics, depth)


def find_live(fc: FaceConstants, flat: Tensor, tx: Tensor, ty: Tensor, F: int, H: int, W: int,
              sigma: float, cutoff: float, margin: float, zfar: float, znear: float, zmax: Tensor) -> LiveElements:
    """Pass 1 on the (face, tile) pairs ``flat`` (P,) = b * F + f, (tx, ty) (P,): the elements whose
    coverage exceeds ``cutoff``; updates ``zmax`` (B*H*W,) in place with their max normalised
    inverse depth."""
    dt, dev = fc.geo.dtype, fc.geo.device
    ox, oy = (tx * TILE).to(dt), (ty * TILE).to(dt)
    # Stage A: for a pixel outside the face, its distance to the face is at least its distance to
    # each edge's line on the far side, h_i = -e_i(q) sign(area) / |edge_i| (e_i: edge function).
    # h_i is affine in q: evaluate it at the tile's first pixel and step along x and y. Elements
    # whose bound exceeds the binning margin are dead (coverage < cutoff) and skip stage B.
    ax, ay, bx, by, cx, cy, h0, h1, h2 = fc.screen.index_select(1, flat).unbind(0)
    thr = margin * (1.0 + 1e-3) + 1e-3  # rounding slack: the screen must never drop a live element
    coef = torch.empty(9, len(flat), dtype=dt, device=dev)  # per edge: h at the tile origin, dh/dx, dh/dy
    for i, ((x0, y0, x1, y1), hs) in enumerate((((bx, by, cx, cy), h0), ((cx, cy, ax, ay), h1), ((ax, ay, bx, by), h2))):
        # Edge p0 -> p1: e(q) = (x0 - qx)(y1 - qy) - (y0 - qy)(x1 - qx), de/dqx = y0 - y1, de/dqy = x1 - x0.
        e_o = (x0 - ox) * (y1 - oy) - (y0 - oy) * (x1 - ox)
        torch.mul(e_o, -hs, out=coef[3 * i])
        torch.mul(y1 - y0, hs, out=coef[3 * i + 1])
        torch.mul(x0 - x1, hs, out=coef[3 * i + 2])
    # h at the 16 pixels (kx, ky) of each tile for the 3 edges: one (P, 9) x (9, 48) product with
    # the block-diagonal [1; kx; ky] map (broadcast adds over 4-wide axes vectorise poorly).
    hq = coef.T @ _screen_map(dt, dev)  # (P, 3 edges x 16 pixels)
    m = torch.maximum(torch.maximum(hq[:, 0:16], hq[:, 16:32]), hq[:, 32:48])
    cand = m < thr
    if W % TILE or H % TILE:
        kx16, ky16 = _screen_map(dt, dev)[1, 0:16], _screen_map(dt, dev)[2, 0:16]
        cand &= ((ox[:, None] + kx16) < W) & ((oy[:, None] + ky16) < H)
    ci = cand.reshape(-1).nonzero().squeeze(1)
    pi, ki = ci >> 4, ci & 15  # TILE = 4: 16 pixels per pair, row-major
    kx, ky = ki & 3, ki >> 2
    face = flat.index_select(0, pi)
    qx = ox.index_select(0, pi) + kx.to(dt)
    qy = oy.index_select(0, pi) + ky.to(dt)
    base = (flat // F) * (H * W) + ty * (TILE * W) + tx * TILE
    pix = base.index_select(0, pi) + ky * W + kx

    # Stage B: exact geometry of the survivors (same formulas as the autograd path).
    ax, ay, bx, by, cx, cy, inv, iz0, iz1, iz2, i_ab, i_bc, i_ca = fc.geo.index_select(1, face).unbind(0)
    # The autograd path's arithmetic, operation for operation: with gamma = 1e-4 the aggregation
    # weights amplify float32 rounding of z by ~1e4, so any other (equivalent) formula differs.
    l0 = ((bx - qx) * (cy - qy) - (by - qy) * (cx - qx)) * inv
    l1 = ((cx - qx) * (ay - qy) - (cy - qy) * (ax - qx)) * inv
    l2 = 1.0 - l0 - l1
    inside = torch.minimum(torch.minimum(l0, l1), l2) > 0
    if fc.any_degenerate:
        inside &= fc.nondeg.index_select(0, face) > 0

    def seg_d2(rx_, ry_, ex, ey, il2):
        t = ((rx_ * ex + ry_ * ey) * il2).clamp(0, 1)
        dx, dy = rx_ - t * ex, ry_ - t * ey
        return dx * dx + dy * dy

    d_ab = seg_d2(qx - ax, qy - ay, bx - ax, by - ay, i_ab)
    d_bc = seg_d2(qx - bx, qy - by, cx - bx, cy - by, i_bc)
    d_ca = seg_d2(qx - cx, qy - cy, ax - cx, ay - cy, i_ca)
    edge = (d_bc < d_ab).to(torch.uint8)
    d2 = torch.minimum(d_ab, d_bc)
    edge = torch.where(d_ca < d2, torch.full_like(edge, 2), edge)
    d2 = torch.minimum(d2, d_ca)
    D = torch.sigmoid(torch.where(inside, d2, -d2) / sigma)
    live = D > cutoff
    c0, c1, c2 = l0.clamp_min(0), l1.clamp_min(0), l2.clamp_min(0)
    inv_ws = 1.0 / (c0 * iz0 + c1 * iz1 + c2 * iz2).clamp_min(1e-20)
    zp = (c0 + c1 + c2).clamp_min(1e-12) * inv_ws
    zn = (zfar - zp) / (zfar - znear)
    li = live.nonzero().squeeze(1)
    pix_l = pix.index_select(0, li)
    zmax.scatter_reduce_(0, pix_l, zn.index_select(0, li), "amax")
    geo = torch.empty(7, len(li), dtype=dt, device=dev)
    for k, x in enumerate((qx, qy, D, l0, l1, l2, zp)):
        torch.index_select(x, 0, li, out=geo[k])
    face_l = face.index_select(0, li)
    # Columns of the nearest edge's two vertices in FaceConstants.slot_xy: 3 f + k, 3 f + (k + 1) % 3.
    slots = torch.empty(2, len(li), dtype=torch.int64, device=dev)
    k0 = edge.index_select(0, li).to(torch.int64)
    torch.add(face_l * 3, k0, out=slots[0])
    torch.add(slots[0], torch.where(k0 == 2, -2, 1), out=slots[1])
    return LiveElements(face_l, pix_l, slots, geo)


@dataclass(frozen=True)
class AggregateConfig:
    """Non-tensor settings of :class:`SoftAggregate`."""

    sigma: float
    gamma: float
    znear: float
    zfar: float
    n_pixels: int  # B * H * W
    per_face: bool  # colours per face (3 rows) instead of per vertex (9 rows)
    ambient: float = 0.0


def _interp(b0: Tensor, b1: Tensor, b2: Tensor, rows: Tensor) -> Tensor:
    """rows (9, N) = three vertices x three channels -> (3, N) barycentric interpolation."""
    return b0 * rows[0:3] + b1 * rows[3:6] + b2 * rows[6:9]


def _sum3(x: Tensor) -> Tensor:
    """(3, N) -> (N,) as two row additions: a reduction over the short leading axis is strided
    (measured ~40x slower on the CPU)."""
    return x[0] + x[1] + x[2]


def _face_sums(src: Tensor, face: Tensor, n_faces: int) -> Tensor:
    """(k, N) per-element rows -> (k, n_faces) per-face sums; ``face`` (N,) is sorted, so this is
    a segmented sum (2x faster than ``scatter_add_`` on one CPU thread), with ``scatter_add_`` as
    the fallback."""
    k = src.shape[0]
    if k == 0 or len(face) == 0:
        return torch.zeros(k, n_faces, dtype=src.dtype, device=src.device)
    lengths = torch.bincount(face, minlength=n_faces)
    try:
        return torch.segment_reduce(src, "sum", lengths=lengths.expand(k, -1).contiguous(), axis=1, unsafe=True)
    except (RuntimeError, NotImplementedError):  # a build or device without the kernel
        return torch.zeros(k, n_faces, dtype=src.dtype, device=src.device).scatter_add_(1, face[None].expand(k, -1), src)


class SoftAggregate(torch.autograd.Function):
    """Per-pixel sums of the live elements with an analytic backward.

    forward(geo_t, col_t, nrm_t, fc, live, zmax, light_dirs, light_int, cfg) -> (6, B*H*W) rows
    ``[sum log(1 - D), sum w r, sum w g, sum w b, sum w z, sum w]``.

    Differentiable inputs (row tables over the B*F faces): ``geo_t`` (9, BF) projected vertices
    ax ay bx by cx cy (pixels) and camera z of the three vertices; ``col_t`` (9, BF) per-vertex
    colours (vertex-major: row 3 k + channel) or (3, BF) per-face colours; ``nrm_t`` (9, BF) unit
    vertex normals or None (no shading). ``fc``, ``live``, ``zmax`` come from pass 1 (constants).
    Not twice differentiable.
    """

    @staticmethod
    def forward(ctx, geo_t, col_t, nrm_t, fc: FaceConstants, live: LiveElements, zmax, light_dirs, light_int, cfg: AggregateConfig):
        face, pix = live.face, live.pix
        qx, qy, D, l0, l1, l2, zp = live.geo.unbind(0)
        iz = fc.geo[7:10].index_select(1, face)
        c = torch.stack([l0, l1, l2]).clamp_min_(0)
        w = c * iz
        inv_ws = 1.0 / (w[0] + w[1] + w[2]).clamp_min(1e-20)
        S = (c[0] + c[1] + c[2]).clamp_min(1e-12)
        b = w * inv_ws
        b0, b1, b2 = b.unbind(0)
        col = col_t.index_select(1, face)
        alb = col if cfg.per_face else _interp(b0, b1, b2, col)
        saved_shade = ()
        if nrm_t is not None:
            nrm = nrm_t.index_select(1, face)
            n = _interp(b0, b1, b2, nrm)
            nn_raw = _sum3(n * n).sqrt_()
            nn = nn_raw.clamp_min(1e-12)
            nh = n / nn
            dots = light_dirs @ nh  # (L, N)
            lam = None
            for k in range(len(light_int)):
                t = dots[k].clamp_min(0) * light_int[k]
                lam = t if lam is None else lam + t
            fac = cfg.ambient + lam if lam is not None else torch.full_like(D, cfg.ambient)
            pre = alb * fac
            shaded = pre.clamp(0.0, 1.0)
            saved_shade = (nrm, nh, nn, nn_raw, dots, fac, pre)
        else:
            nrm, shaded = None, alb
        zn = (cfg.zfar - zp) / (cfg.zfar - cfg.znear)
        E = torch.exp((zn - zmax.index_select(0, pix)) / cfg.gamma)  # zn <= zmax: no overflow
        ex = D * E
        vals = torch.empty(6, len(face), dtype=D.dtype, device=D.device)
        torch.log1p(-D.clamp(max=1 - 1e-7), out=vals[0])
        torch.mul(shaded, ex, out=vals[1:4])
        torch.mul(zp, ex, out=vals[4])
        vals[5] = ex
        out = torch.zeros(6, cfg.n_pixels, dtype=D.dtype, device=D.device)
        out.scatter_add_(1, pix[None].expand(6, -1), vals)
        ctx.cfg, ctx.fc, ctx.live = cfg, fc, live
        ctx.has_nrm, ctx.n_faces = nrm_t is not None, geo_t.shape[1]
        ctx.save_for_backward(light_dirs, light_int, col, alb, shaded, c, iz, b, inv_ws, S, zp, E, *saved_shade)
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, G):
        cfg, fc, live = ctx.cfg, ctx.fc, ctx.live
        light_dirs, light_int, col, alb, shaded, c, iz, b, inv_ws, S, zp, E, *sh = ctx.saved_tensors
        need_geo, need_col, need_nrm = ctx.needs_input_grad[:3]
        need_nrm = need_nrm and ctx.has_nrm
        face, pix, BF = live.face, live.pix, ctx.n_faces
        N, dt, dev = len(face), zp.dtype, zp.device
        qx, qy, D, l0, l1, l2, _ = live.geo.unbind(0)
        g = G.contiguous().index_select(1, pix)  # (6, N)
        g_le, g_r, g_z, g_d = g[0], g[1:4], g[4], g[5]
        ex = D * E
        g_sh = g_r * ex  # (3, N)
        if ctx.has_nrm:
            nrm, nh, nn, nn_raw, dots, fac, pre = sh
            g_pre = g_sh * ((pre >= 0) & (pre <= 1))
            g_alb = g_pre * fac
            g_fac = _sum3(g_pre * alb)
            g_nh = (light_dirs.T @ ((dots >= 0) * light_int[:, None])) * g_fac  # (3, N)
            g_n = torch.where(nn_raw >= 1e-12, g_nh - nh * _sum3(nh * g_nh), g_nh) / nn
        else:
            g_alb = g_sh
        # One buffer of per-element rows, summed per face by a single segmented sum:
        # [colours (9 | 3)] [normals (9)] [edge-function terms (7)] [z (3)].
        nc = (3 if cfg.per_face else 9) if need_col else 0
        nk = nc + (9 if need_nrm else 0) + (10 if need_geo else 0)
        src = torch.empty(nk, N, dtype=dt, device=dev)
        if need_col:
            if cfg.per_face:
                src[0:3] = g_alb
            else:
                torch.mul(b[:, None, :], g_alb[None], out=src[0:9].view(3, 3, N))
        if need_nrm:
            torch.mul(b[:, None, :], g_n[None], out=src[nc:nc + 9].view(3, 3, N))
        if need_geo:
            o = nk - 10
            # Colour and normal interpolation -> barycentrics.
            if cfg.per_face:
                g_b = torch.zeros_like(b)
            else:
                g_b = torch.stack([_sum3(g_alb * col[3 * i:3 * i + 3]) for i in range(3)])
            if ctx.has_nrm:
                g_b += torch.stack([_sum3(g_n * nrm[3 * i:3 * i + 3]) for i in range(3)])
            # Aggregation: vals = [log1p(-D), ex * shaded, ex * zp, ex], ex = D exp((zn - zmax) / gamma).
            g_ex = _sum3(g_r * shaded) + g_z * zp + g_d
            g_zp = g_z * ex - g_ex * ex / (cfg.gamma * (cfg.zfar - cfg.znear))
            g_D = g_ex * E - torch.where(D <= 1 - 1e-7, g_le / (1 - D), torch.zeros_like(D))
            # Coverage: D = sigmoid(+-d2 / sigma), + inside.
            inside = torch.minimum(torch.minimum(l0, l1), l2) > 0
            if fc.any_degenerate:
                inside &= fc.nondeg.index_select(0, face) > 0
            g_d2 = g_D * D * (1 - D) * torch.where(inside, 1.0 / cfg.sigma, -1.0 / cfg.sigma)
            # Perspective-correct barycentrics: w_i = c_i / z_i, b_i = w_i / sum w, zp = sum c / sum w.
            g_inv_ws = g_zp * S + _sum3(g_b * c * iz)
            g_w = g_b * inv_ws - g_inv_ws * inv_ws * inv_ws
            g_c = g_w * iz + g_zp * inv_ws
            torch.mul(-(g_w * c) * iz, iz, out=src[o + 7:o + 10])  # d / d z_i
            g_l = g_c * (torch.stack([l0, l1, l2]) >= 0)
            # Edge functions: l1 = e1 / A, l2 = e2 / A, l0 = 1 - l1 - l2, with r = q - a,
            # e1 = rx cya - ry cxa, e2 = bxa ry - bya rx, A = bxa cya - bya cxa. The per-face
            # factors (cya, bxa, ...) are applied after the per-face sums.
            inv = fc.geo[6].index_select(0, face)
            g_l1 = g_l[1] - g_l[0]
            g_l2 = g_l[2] - g_l[0]
            g_e1 = torch.mul(g_l1, inv, out=src[o])
            g_e2 = torch.mul(g_l2, inv, out=src[o + 1])
            torch.mul(g_l1 * l1 + g_l2 * l2, -inv, out=src[o + 2])
            rx = qx - fc.geo[0].index_select(0, face)
            ry = qy - fc.geo[1].index_select(0, face)
            torch.mul(g_e1, rx, out=src[o + 3])
            torch.mul(g_e1, ry, out=src[o + 4])
            torch.mul(g_e2, rx, out=src[o + 5])
            torch.mul(g_e2, ry, out=src[o + 6])
            # Nearest edge (x0, y0) -> (x1, y1): d2 = |r - t e|^2 at the optimal t (envelope
            # theorem: no term through t), so d d2 / d p0 = -2 (1 - t) d and d d2 / d p1 = -2 t d.
            s01 = live.slots
            p0 = fc.slot_xy.index_select(1, s01[0])
            ex_, ey_ = (fc.slot_xy.index_select(1, s01[1]) - p0).unbind(0)
            rx0, ry0 = qx - p0[0], qy - p0[1]
            t = ((rx0 * ex_ + ry0 * ey_) * fc.slot_il2.index_select(0, s01[0])).clamp(0, 1)
            k2 = -2.0 * g_d2
            dd = torch.empty(2, 2, N, dtype=dt, device=dev)  # (end, coordinate, N)
            torch.mul(rx0 - t * ex_, k2, out=dd[0, 0])
            torch.mul(ry0 - t * ey_, k2, out=dd[0, 1])
            torch.mul(dd[0], t, out=dd[1])
            dd[0] -= dd[1]
            g_slot = torch.zeros(2, BF * 3, dtype=dt, device=dev)
            g_slot.index_add_(1, s01.view(-1), dd.permute(1, 0, 2).reshape(2, 2 * N))
        acc = _face_sums(src, face, BF)
        g_col_t = acc[0:nc] if need_col else None
        g_nrm_t = acc[nc:nc + 9] if need_nrm else None
        g_geo_t = None
        if need_geo:
            o = nk - 10
            S1, S2, SA, R1x, R1y, R2x, R2y = acc[o:o + 7]
            ax, ay, bx, by, cx, cy = fc.geo[0:6]
            bxa, bya, cxa, cya = bx - ax, by - ay, cx - ax, cy - ay
            SA = SA * fc.nondeg  # the degenerate faces' clamped area carries no gradient
            g_bxa = R2y + SA * cya
            g_bya = -R2x - SA * cxa
            g_cxa = -R1y - SA * bya
            g_cya = R1x + SA * bxa
            g_rx = S1 * cya - S2 * bya
            g_ry = S2 * bxa - S1 * cxa
            g_p = g_slot.view(2, BF, 3).permute(2, 0, 1).reshape(6, BF)
            g_p = g_p + torch.stack([-g_rx - g_bxa - g_cxa, -g_ry - g_bya - g_cya, g_bxa, g_bya, g_cxa, g_cya])
            g_geo_t = torch.cat([g_p, acc[o + 7:o + 10]])
        return g_geo_t, g_col_t, g_nrm_t, None, None, None, None, None, None
