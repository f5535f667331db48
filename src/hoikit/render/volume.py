"""Volume rendering of several neural (or analytic) fields along camera rays, with empty-space skipping.

SDF fields follow NeuS (Wang, Liu, Liu, Theobalt, Komura and Wang, "NeuS: Learning Neural Implicit
Surfaces by Volume Rendering for Multi-view Reconstruction", NeurIPS 2021): along a ray with sorted
sample points ``p_1..p_P`` the section ``[p_i, p_i+1]`` of field ``f`` has the discrete opacity
(NeuS Eq. 13)

    alpha_f,i = max((Phi_s(f(p_i)) - Phi_s(f(p_i+1))) / Phi_s(f(p_i)), 0),

``Phi_s(x) = sigmoid(s x)`` the logistic CDF with inverse standard deviation ``s`` (``inv_s``, per
metre). ``n_importance`` extra points are added in ``up_steps`` rounds of hierarchical up-sampling
(NeuS Sec. 3.4): each round computes the weights with a fixed ``s = up_inv_s * 2^k`` from the SDF
at the current points and draws ``n_importance / up_steps`` points from them by inverse-CDF
sampling. Density fields (NeRF: Mildenhall et al., ECCV 2020, Eq. 3) get ``alpha = 1 - exp(-sigma
delta)`` with the trapezoid density of the section instead (:func:`render_density_fields`).

Several fields (hand, object) are composited section by section: the section's opacity is
``alpha_i = 1 - prod_f (1 - alpha_f,i)`` (the probability that some field stops the ray there), its
colour the alpha-weighted mean ``sum_f alpha_f,i c_f,i / sum_f alpha_f,i``, and the transmittance
``T_i = prod_{j<i} (1 - alpha_j)`` runs over all fields, so the surface met first along the ray
hides the ones behind it whatever the order of ``fields``. Per-field weights
``w_f,i = T_i alpha_i alpha_f,i / sum_g alpha_g,i`` sum to ``w_i``; their sums over the ray are the
per-field soft masks. A section's colour is the mean of the colours at its two end points.

Empty-space skipping: with ``bounds`` (an axis-aligned box per field that contains its surface with
some margin), samples are spread only over the union of the ray's box intervals, each field is
evaluated only at the samples inside its own box (a section with an end outside the box gets
``alpha_f = 0``), and rays that miss every box are not rendered at all (background).

Conventions: rays are world-frame rows ``(N, 3)`` with unit directions, so the ray parameter ``t``
is the distance from the origin in metres; ``camera_rays`` uses OpenCV cameras with pixel centres
at integer ``(u, v)`` (as :func:`hoikit.geometry.camera.project`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import torch
from torch import Tensor

__all__ = [
    "VolumeRenderOutput", "SDFFieldFn", "DensityFieldFn", "render_sdf_fields", "render_density_fields",
    "neus_alpha", "density_alpha", "composite", "ray_aabb", "camera_rays", "sample_pdf",
]


@dataclass
class VolumeRenderOutput:
    """Result of :func:`render_sdf_fields` / :func:`render_density_fields` for ``N`` rays.

    ``S = n_samples + n_importance - 1`` sections per ray.

    Attributes:
        rgb: (N, 3) composited colour in [0, 1], background included.
        opacity: (N,) accumulated weight ``sum_i w_i`` (soft mask).
        depth: (N,) expected distance along the ray of the surface, ``sum_i w_i t_i / opacity``
            (metres; 0 where opacity is 0). Camera z is ``depth * (ray_dir . camera z axis)``.
        weights: (N, S) section weights ``w_i`` (0 for rays that hit no box).
        t: (N, S) section mid points along the ray, metres.
        field_opacity: (N, F) per-field soft masks ``sum_i w_f,i``.
        num_evaluations: number of field point evaluations spent (up-sampling and final pass).
    """

    rgb: Tensor
    opacity: Tensor
    depth: Tensor
    weights: Tensor
    t: Tensor
    field_opacity: Tensor
    num_evaluations: int = 0


class SDFFieldFn(Protocol):
    """A field: ``(x (M, 3), d (M, 3)) -> (sdf (M,) metres, rgb (M, 3) in [0, 1])``. An optional
    ``sdf(x) -> (M,)`` method is used (without autograd) for up-sampling when present."""

    def __call__(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]: ...


class DensityFieldFn(Protocol):
    """A density field: ``(x (M, 3), d (M, 3)) -> (sigma (M,) >= 0 per metre, rgb (M, 3))``."""

    def __call__(self, x: Tensor, d: Tensor) -> tuple[Tensor, Tensor]: ...


# ----------------------------------------------------------------------------- rays
def camera_rays(K: Tensor, cam_to_world: Tensor, H: int, W: int) -> tuple[Tensor, Tensor]:
    """World-frame rays through every pixel centre of an OpenCV pinhole camera, row-major.

    Args:
        K: (3, 3) intrinsics.
        cam_to_world: (4, 4) camera -> world transform (``x_w = x_c @ R.T + t``).
        H, W: image size in pixels.

    Returns:
        ``rays_o (H*W, 3)``, ``rays_d (H*W, 3)`` unit directions; ray ``j * W + i`` passes through
        pixel (column i, row j) at ``(u, v) = (i, j)``.
    """
    if K.shape != (3, 3) or cam_to_world.shape != (4, 4):
        raise ValueError(f"expected K (3, 3) and cam_to_world (4, 4), got {tuple(K.shape)} and {tuple(cam_to_world.shape)}")
    v, u = torch.meshgrid(torch.arange(H, dtype=K.dtype, device=K.device), torch.arange(W, dtype=K.dtype, device=K.device), indexing="ij")
    pix = torch.stack([u, v, torch.ones_like(u)], -1).reshape(-1, 3)
    d = pix @ torch.linalg.inv(K).T
    d = d / d.norm(dim=-1, keepdim=True)
    R, t = cam_to_world[:3, :3], cam_to_world[:3, 3]
    return t.expand(H * W, 3).clone(), d @ R.T


def ray_aabb(rays_o: Tensor, rays_d: Tensor, aabb: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Slab test (Kay and Kajiya, SIGGRAPH 1986) of rays against one axis-aligned box.

    Args:
        rays_o, rays_d: (N, 3) origins and directions.
        aabb: (2, 3) box ``[min corner, max corner]``.

    Returns:
        ``t_near (N,)`` (clamped at 0: a ray starting inside enters at 0), ``t_far (N,)``,
        ``hit (N,) bool`` (the ray meets the box at some ``t >= 0``).
    """
    if rays_o.dim() != 2 or rays_o.shape[-1] != 3 or rays_d.shape != rays_o.shape:
        raise ValueError(f"expected rays_o and rays_d (N, 3), got {tuple(rays_o.shape)} and {tuple(rays_d.shape)}")
    if aabb.shape != (2, 3):
        raise ValueError(f"aabb must have shape (2, 3) as [min, max], got {tuple(aabb.shape)}")
    tiny = 1e-12
    d = torch.where(rays_d.abs() < tiny, torch.where(rays_d < 0, -tiny, tiny), rays_d)
    t0 = (aabb[0] - rays_o) / d
    t1 = (aabb[1] - rays_o) / d
    tn = torch.minimum(t0, t1).amax(-1).clamp_min(0.0)
    tf = torch.maximum(t0, t1).amin(-1)
    return tn, tf, tf > tn


# ----------------------------------------------------------------------------- alphas and compositing
def neus_alpha(sdf_prev: Tensor, sdf_next: Tensor, inv_s: Tensor | float) -> Tensor:
    """NeuS discrete opacity of sections (Eq. 13), ``clamp((Phi(s f_i) - Phi(s f_i+1)) /
    (Phi(s f_i) + 1e-5), 0, 1)`` (the 1e-5 keeps the division finite deep inside a surface, as in
    the NeuS code; unlike there, none is added to the numerator, so empty space has zero opacity).
    Any matching shapes."""
    cp = torch.sigmoid(sdf_prev * inv_s)
    cn = torch.sigmoid(sdf_next * inv_s)
    return ((cp - cn) / (cp + 1e-5)).clamp(0.0, 1.0)


def density_alpha(sigma_prev: Tensor, sigma_next: Tensor, delta: Tensor) -> Tensor:
    """NeRF section opacity ``1 - exp(-delta (sigma_i + sigma_i+1) / 2)`` (Eq. 3, trapezoid density)."""
    return 1.0 - torch.exp(-0.5 * (sigma_prev + sigma_next).clamp_min(0.0) * delta)


def composite(alpha: Tensor, rgb: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Front-to-back compositing of ``F`` fields (rule of the module docstring).

    Args:
        alpha: (N, S, F) per-field section opacities in [0, 1].
        rgb: (N, S, F, 3) per-field section colours.

    Returns:
        ``weights (N, S)``, ``field_weights (N, S, F)``, ``rgb (N, 3)`` (no background).
    """
    a = 1.0 - torch.prod(1.0 - alpha, dim=-1)
    share = alpha / alpha.sum(-1, keepdim=True).clamp_min(1e-10)
    trans = torch.cumprod(torch.cat([torch.ones_like(a[:, :1]), 1.0 - a[:, :-1] + 1e-10], 1), 1)
    w = trans * a
    fw = w[..., None] * share
    return w, fw, (fw[..., None] * rgb).sum((1, 2))


def sample_pdf(bins: Tensor, weights: Tensor, n: int, generator: torch.Generator | None = None) -> Tensor:
    """Inverse-CDF samples of the piecewise-constant density ``weights`` on ``bins`` (NeRF Sec. 5.2).

    Args:
        bins: (N, P) sorted bin edges; weights: (N, P-1) >= 0; n: samples per ray.
        generator: random ``u`` when given, else the stratum centres ``(k + 0.5) / n``.

    Returns:
        (N, n) sorted samples.
    """
    w = weights + 1e-5
    pdf = w / w.sum(-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[:, :1]), torch.cumsum(pdf, -1)], -1)
    if generator is None:
        u = ((torch.arange(n, dtype=bins.dtype, device=bins.device) + 0.5) / n).expand(bins.shape[0], n)
    else:
        u = torch.rand(bins.shape[0], n, dtype=bins.dtype, device=bins.device, generator=generator).sort(-1).values
    u = u.contiguous()
    idx = torch.searchsorted(cdf.contiguous(), u, right=True)
    lo = (idx - 1).clamp(0, bins.shape[1] - 1)
    hi = idx.clamp(0, bins.shape[1] - 1)
    c0, c1 = cdf.gather(1, lo), cdf.gather(1, hi)
    b0, b1 = bins.gather(1, lo), bins.gather(1, hi)
    frac = ((u - c0) / (c1 - c0).clamp_min(1e-10)).clamp(0.0, 1.0)
    return b0 + frac * (b1 - b0)


# ----------------------------------------------------------------------------- sampling in the union of intervals
def _union_samples(a: Tensor, b: Tensor, valid: Tensor, n: int, generator) -> Tensor:
    """(N, n) sorted samples spread evenly (stratified) over the union of intervals ``[a_f, b_f]``
    (N, F) that are ``valid``; every ray has at least one valid interval."""
    first = torch.where(valid, a, torch.full_like(a, float("inf"))).amin(-1, keepdim=True)
    a = torch.where(valid, a, first)
    b = torch.where(valid, b, first)
    order = a.argsort(-1)
    a, b = a.gather(1, order), b.gather(1, order)
    # make the sorted intervals disjoint: start after every earlier end
    prev_end = torch.cat([torch.full_like(b[:, :1], -float("inf")), torch.cummax(b, -1).values[:, :-1]], -1)
    a2 = torch.maximum(a, prev_end)
    b2 = torch.maximum(a2, b)
    length = b2 - a2
    cum = torch.cumsum(length, -1)
    if generator is None:
        u = (torch.arange(n, dtype=a.dtype, device=a.device) + 0.5) / n
        u = u.expand(a.shape[0], n)
    else:
        u = (torch.arange(n, dtype=a.dtype, device=a.device) + torch.rand(a.shape[0], n, dtype=a.dtype, device=a.device, generator=generator)) / n
    u = (u * cum[:, -1:]).contiguous()
    k = torch.searchsorted(cum.contiguous(), u, right=True).clamp(max=a.shape[1] - 1)
    return a2.gather(1, k) + u - (cum - length).gather(1, k)


# ----------------------------------------------------------------------------- the renderer
def _as_list(v, F: int, name: str) -> list:
    if isinstance(v, Tensor) and v.dim() == 1 and v.numel() == F and F > 1:
        return [v[i] for i in range(F)]
    if isinstance(v, (list, tuple)):
        if len(v) != F:
            raise ValueError(f"{name} must have one entry per field ({F}), got {len(v)}")
        return list(v)
    return [v] * F


def _render(rays_o, rays_d, fields, alpha_fn: Callable, up_alpha_fns, *, near, far, n_samples, n_importance, up_steps,
            bounds, background, generator, sdf_fns) -> VolumeRenderOutput:
    if rays_o.dim() != 2 or rays_o.shape[-1] != 3 or rays_d.shape != rays_o.shape:
        raise ValueError(f"expected rays_o and rays_d (N, 3), got {tuple(rays_o.shape)} and {tuple(rays_d.shape)}")
    F = len(fields)
    if F < 1:
        raise ValueError("at least one field is needed")
    if n_samples < 2 or n_importance < 0 or (n_importance > 0 and up_steps < 1):
        raise ValueError(f"need n_samples >= 2, n_importance >= 0, up_steps >= 1; got {n_samples}, {n_importance}, {up_steps}")
    if bounds is not None and len(bounds) != F:
        raise ValueError(f"bounds must hold one (2, 3) box or None per field ({F}), got {len(bounds)}")
    N, dt, dev = rays_o.shape[0], rays_o.dtype, rays_o.device
    near_t = torch.as_tensor(near, dtype=dt, device=dev).expand(N)
    far_t = torch.as_tensor(far, dtype=dt, device=dev).expand(N)
    # per-field ray intervals
    a = near_t[:, None].expand(N, F).clone()
    b = far_t[:, None].expand(N, F).clone()
    valid = torch.ones(N, F, dtype=torch.bool, device=dev)
    if bounds is not None:
        for f, box in enumerate(bounds):
            if box is None:
                continue
            box = torch.as_tensor(box, dtype=dt, device=dev)
            tn, tf, hit = ray_aabb(rays_o, rays_d, box)
            a[:, f], b[:, f] = torch.maximum(tn, near_t), torch.minimum(tf, far_t)
            valid[:, f] = hit & (b[:, f] > a[:, f])
    active = valid.any(-1)
    idx = active.nonzero()[:, 0]
    o, d, a, b, valid = rays_o[idx], rays_d[idx], a[idx], b[idx], valid[idx]
    M = o.shape[0]
    evals = 0

    def inside(t):  # (M, P, F): sample t inside field f's interval
        return valid[:, None] & (t[..., None] >= a[:, None] - 1e-9) & (t[..., None] <= b[:, None] + 1e-9)

    def eval_sdf(t):  # (M, P, F) values without autograd, for up-sampling
        nonlocal evals
        ins = inside(t)
        x = o[:, None] + t[..., None] * d[:, None]
        out = torch.ones(*t.shape, F, dtype=dt, device=dev)
        for f in range(F):
            m = ins[..., f]
            if m.any():
                out[..., f][m] = sdf_fns[f](x[m], d[:, None].expand_as(x)[m]).to(dt)
                evals += int(m.sum())
        return out, ins

    t = _union_samples(a, b, valid, n_samples, generator) if M else torch.zeros(0, n_samples + n_importance, dtype=dt, device=dev)
    if M and n_importance > 0:
        with torch.no_grad():
            vals, ins = eval_sdf(t)
            per = [n_importance // up_steps + (1 if k < n_importance % up_steps else 0) for k in range(up_steps)]
            for k, n_new in enumerate(per):
                ok = ins[:, :-1] & ins[:, 1:]
                al = torch.where(ok, up_alpha_fns(k, vals[:, :-1], vals[:, 1:], (t[:, 1:] - t[:, :-1])[..., None]), 0.0)
                w, _, _ = composite(al, torch.zeros(*al.shape, 3, dtype=dt, device=dev))
                t_new = sample_pdf(t, w, n_new, generator)
                t, order = torch.cat([t, t_new], -1).sort(-1)
                if k < up_steps - 1:
                    v_new, i_new = eval_sdf(t_new)
                    vals = torch.cat([vals, v_new], 1).gather(1, order[..., None].expand(-1, -1, F))
                    ins = torch.cat([ins, i_new], 1).gather(1, order[..., None].expand(-1, -1, F))
    # final differentiable pass
    P = t.shape[1]
    x = o[:, None] + t[..., None] * d[:, None]
    ins = inside(t)
    vals_l, cols_l = [], []
    for f in range(F):
        m = ins[..., f]
        vf = torch.ones(M, P, dtype=dt, device=dev)
        cf = torch.zeros(M, P, 3, dtype=dt, device=dev)
        if m.any():
            s, c = fields[f](x[m], d[:, None].expand_as(x)[m])
            vf = vf.masked_scatter(m, s.to(dt))
            cf = cf.masked_scatter(m[..., None].expand(-1, -1, 3), c.to(dt))
            evals += int(m.sum())
        vals_l.append(vf)
        cols_l.append(cf)
    vals, cols = torch.stack(vals_l, -1), torch.stack(cols_l, -2)
    ok = ins[:, :-1] & ins[:, 1:]
    alpha = torch.where(ok, alpha_fn(vals[:, :-1], vals[:, 1:], (t[:, 1:] - t[:, :-1])[..., None]), 0.0)
    w, fw, rgb_a = composite(alpha, 0.5 * (cols[:, :-1] + cols[:, 1:]))
    tm = 0.5 * (t[:, 1:] + t[:, :-1])
    # scatter back to all rays
    S = P - 1
    weights = torch.zeros(N, S, dtype=dt, device=dev).index_put((idx,), w)
    t_out = torch.zeros(N, S, dtype=dt, device=dev).index_put((idx,), tm)
    rgb = torch.zeros(N, 3, dtype=dt, device=dev).index_put((idx,), rgb_a)
    fop = torch.zeros(N, F, dtype=dt, device=dev).index_put((idx,), fw.sum(1))
    opacity = weights.sum(-1)
    depth = (weights * t_out).sum(-1) / (opacity + 1e-6)
    if background is not None:
        rgb = rgb + (1.0 - opacity)[:, None] * torch.as_tensor(background, dtype=dt, device=dev).expand(N, 3)
    return VolumeRenderOutput(rgb=rgb, opacity=opacity, depth=depth, weights=weights, t=t_out, field_opacity=fop, num_evaluations=evals)


def _sdf_only(field):
    fn = getattr(field, "sdf", None)
    return (lambda x, d: fn(x)) if callable(fn) else (lambda x, d: field(x, d)[0])


def render_sdf_fields(rays_o: Tensor, rays_d: Tensor, fields: Sequence[SDFFieldFn], inv_s: Tensor | float | Sequence, *,
                      near: float | Tensor, far: float | Tensor, n_samples: int = 64, n_importance: int = 64, up_steps: int = 4,
                      bounds: Sequence[Tensor | None] | None = None, background: Tensor | None = None,
                      generator: torch.Generator | None = None, up_inv_s: float = 640.0,
                      kinds: Sequence[str] | None = None) -> VolumeRenderOutput:
    """NeuS volume rendering of one or several SDF fields (module docstring for the maths).

    Args:
        rays_o, rays_d: (N, 3) world-frame origins and unit directions.
        fields: ``F`` callables ``(x (M, 3), d (M, 3)) -> (sdf (M,), rgb (M, 3))``, metres.
        inv_s: NeuS ``s`` per metre (a float, a () tensor — learnable — or one per field).
        near, far: ray interval, metres (floats or (N,) tensors).
        n_samples: coarse samples per ray (stratified; jittered when ``generator`` is given).
        n_importance: up-sampled points per ray, drawn in ``up_steps`` rounds.
        up_steps: NeuS up-sampling rounds; round ``k`` uses ``s = up_inv_s * 2**k``.
        bounds: per field a (2, 3) box holding its surface, or None (the field is everywhere);
            ``None``: no skipping (every field at every sample over ``[near, far]``).
        background: (3,) or (N, 3) colour behind the fields.
        generator: random jitter of the samples (training); None: deterministic samples.
        up_inv_s: ``s`` of the first up-sampling round, per metre (NeuS uses 64 on a unit-sphere
            scene; 640 / m matches it for a scene of 0.1 m radius).
        kinds: per field ``"sdf"`` (default) or ``"density"`` (a field returning ``sigma`` per
            metre, composited with the NeRF opacity of :func:`density_alpha`), to mix a density
            hand with an SDF object; ``inv_s`` entries of density fields are ignored.

    Returns:
        :class:`VolumeRenderOutput`; ``S = n_samples + n_importance - 1``.
    """
    F = len(fields)
    s_list = _as_list(inv_s, F, "inv_s")
    kinds = ["sdf"] * F if kinds is None else list(kinds)
    if len(kinds) != F or any(k not in ("sdf", "density") for k in kinds):
        raise ValueError(f"kinds must name 'sdf' or 'density' for each of the {F} fields, got {kinds}")
    sdf_fns = [_sdf_only(f) for f in fields]  # a density field's "sdf" method returns its density

    def alpha_with(ss):
        def alpha(vp, vn, dlt):
            return torch.stack([neus_alpha(vp[..., f], vn[..., f], ss[f]) if kinds[f] == "sdf"
                                else density_alpha(vp[..., f], vn[..., f], dlt[..., 0]) for f in range(F)], -1)
        return alpha

    def up_alpha(k, vp, vn, dlt):
        return alpha_with([up_inv_s * 2.0 ** k] * F)(vp, vn, dlt)

    return _render(rays_o, rays_d, list(fields), alpha_with(s_list), up_alpha, near=near, far=far, n_samples=n_samples,
                   n_importance=n_importance, up_steps=up_steps, bounds=bounds, background=background,
                   generator=generator, sdf_fns=sdf_fns)


def render_density_fields(rays_o: Tensor, rays_d: Tensor, fields: Sequence[DensityFieldFn], *, near: float | Tensor,
                          far: float | Tensor, n_samples: int = 64, n_importance: int = 64, up_steps: int = 1,
                          bounds: Sequence[Tensor | None] | None = None, background: Tensor | None = None,
                          generator: torch.Generator | None = None) -> VolumeRenderOutput:
    """NeRF quadrature (Mildenhall et al. 2020, Eq. 3) of density fields ``(x, d) -> (sigma (M,) per
    metre, rgb (M, 3))`` with the same sampling, skipping and compositing as
    :func:`render_sdf_fields` (the A-NeRF-style baseline); up-sampling uses the fields' own
    densities (one network for coarse and fine, no separate coarse model)."""
    return render_sdf_fields(rays_o, rays_d, fields, 0.0, near=near, far=far, n_samples=n_samples,
                             n_importance=n_importance, up_steps=up_steps, bounds=bounds, background=background,
                             generator=generator, kinds=["density"] * len(fields))
