"""Depth-consistent refinement of a reconstruction (hoikit's addition; not in the Sensors 2026 paper).

After the network, the hand model is fitted to what the sensor saw, in the way
:func:`hoikit.hand.fit_to_keypoints` fits keypoints, and then the object mesh's shape to its
depth points (optionally, first, its rigid pose):

1. **Start.** :class:`~hoikit.hand.HandModel` (pose, shape, translation) is fitted to the network's
   21 joints (:func:`~hoikit.hand.fit_to_keypoints`, Levenberg-Marquardt) and then to its 778
   vertices (the GCN hand shares the model's topology).
2. **Which depth belongs to what.** Every measured pixel is back-projected; a point within
   ``hand_radius_m`` of the current hand mesh, and nearer to it than to the object mesh, is the
   hand's; one within ``object_radius_m`` of the object mesh, and nearer to it, is the object's.
   The split is redone every ``reassign_every`` steps as the meshes move.
3. **Object** (``object_steps > 0``; off in the ``depth`` recipe, where it moved the validation
   objects' centres away from the truth). Trimmed rigid ICP (Kabsch 1976 on closest camera-facing
   vertices) of the network's object mesh to its depth points moves the mesh, its box and its centre.
4. **Hand.** Adam on the energy (all distances in centimetres)

   ``w_depth * E_depth + w_free * E_free + w_joints2d * E_2d + w_penetration * E_pen
   + w_net * E_net + w_limits * limits + w_shape * |beta|^2``

   * ``E_depth``: robust point-to-plane distance of each hand depth point to its closest
     camera-facing model vertex (ICP in the manner of Chen and Medioni 1992; Geman-McClure with
     scale ``robust_scale_m``);
   * ``E_free``: a free-space term, as in articulated-ICP hand trackers (e.g. Tagliasacchi et al.,
     SGP 2015), robust with the same scale: a vertex that projects onto a
     measured pixel but lies more than ``free_margin_m`` in front of the measured depth would
     have been seen there, so it is pulled back (occlusion by the object cannot trigger it: an
     occluder only makes the measured depth smaller);
   * ``E_2d``: the squared distance, pixels, of the projected joints to the network's 2D joints;
   * ``E_pen``: the squared depth of hand vertices inside the (moved) object mesh, from the
     closest object vertex and its normal;
   * ``E_net``: the mean squared distance to the network's own vertices (a prior that keeps
     what depth does not see, such as fingers behind the object).

5. **Object shape** (``object_deform_steps > 0``). With the hand in place, the depth points within
   ``object_radius_m`` of the object mesh and nearer to it than to the fitted hand are the object's;
   Adam moves the mesh's vertices on the same robust point-to-plane and free-space terms, plus the
   change of its uniform Laplacian (:func:`~hoikit.geometry.uniform_laplacian`: the network's
   local shape is kept, as in Laplacian mesh editing, Sorkine et al. SGP 2004) and a weak pull
   to where they started. The side the camera sees moves onto the measurement; the hidden side
   follows only as far as the Laplacian term carries it (a local reshaping, not a registration),
   and the reshaped mesh is not checked against the hand. The mean vertex offset moves the
   object's box and centre.

Everything runs on one frame at the network's input resolution, in float32. The ``depth`` recipe
(:data:`DEPTH_REFINEMENTS`, the defaults of :class:`DepthRefineConfig`) was chosen on validation
frames; docs/experiments.md records the sweep.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields

import torch
from torch import Tensor

from ...geometry.alignment import kabsch_umeyama
from ...geometry.camera import project
from ...geometry.mesh import mesh_edges, uniform_laplacian, vertex_normals
from ...geometry.rotations import axis_angle_to_matrix

__all__ = ["DepthRefineConfig", "DepthRefinement", "refine_to_depth", "refine_reconstruction", "backproject_depth",
           "split_depth_points", "DEPTH_REFINEMENTS", "resolve_depth_refinement"]


#: Most start poses of :attr:`DepthRefineConfig.hypotheses`: the start fit and 11 turns of it.
MAX_HYPOTHESES = 12


@dataclass
class DepthRefineConfig:
    """Settings of :func:`refine_to_depth`; distances in metres, energies in centimetres."""

    steps: int = 100
    """Adam steps of the hand fit (0: the start fit only)."""
    lr: float = 0.02
    """Adam learning rate on the pose (radians) and the shape; the translation moves in centimetres."""
    lr_decay: float = 0.1
    """The learning rate decays exponentially to ``lr * lr_decay`` over the steps."""
    init_vertex_steps: int = 10
    """Levenberg-Marquardt steps of the start fit to the network's vertices and joints."""
    reassign_every: int = 10
    """Steps between re-splits of the depth points and new closest-vertex correspondences."""
    hand_radius_m: float = 0.015
    """Depth points within this distance of the hand mesh (and nearer to it than to the object) are the hand's."""
    object_radius_m: float = 0.025
    """Depth points within this distance of the object mesh (and nearer to it than to the hand) are the object's."""
    robust_scale_m: float = 0.02
    """Scale of the Geman-McClure robust depth term."""
    free_margin_m: float = 0.005
    """A vertex more than this in front of the measured depth of its pixel violates free space."""
    w_depth: float = 1.0
    """Weight of the point-to-plane depth term (cm^2)."""
    w_free: float = 1.0
    """Weight of the free-space term (cm^2)."""
    w_joints2d: float = 0.0
    """Weight of the 2D joint term (pixels^2 at the network's input size)."""
    w_penetration: float = 1.0
    """Weight of the hand-in-object penetration term (cm^2)."""
    w_net: float = 0.05
    """Weight of the prior towards the network's vertices (cm^2)."""
    w_limits: float = 10.0
    """Weight of the anatomical limit penalty (radians^2)."""
    w_shape: float = 1e-3
    """Weight of the shape prior."""
    object_steps: int = 0
    """Rigid ICP iterations of the object (0: the object is not moved; on the validation frames the
    ICP of a partial view moved the network's object centres away: Eo +0.2 cm at 10 iterations)."""
    object_trim: float = 0.2
    """Fraction of the object's worst correspondences left out of each ICP step."""
    object_deform_steps: int = 60
    """Adam steps of the object mesh's non-rigid fit to its depth points, after the hand (0: off)."""
    object_deform_lr: float = 0.05
    """Adam learning rate of the object's vertex offsets, centimetres (decaying as ``lr_decay``)."""
    w_object_smooth: float = 3.0
    """Weight of the change of the object mesh's uniform Laplacian (cm^2): keeps the network's shape."""
    w_object_pull: float = 0.01
    """Weight of the squared vertex offsets of the object fit (cm^2)."""
    hypotheses: int = 1
    """Start poses fitted in parallel: the start fit and turns of it about the wrist (see
    :func:`_start_rotations`); the lowest final data energy (everything but ``w_net``) wins."""
    min_points: int = 30
    """Fewer depth points than this on a part leave that part as the start fit / the network gave it."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or v < 0:
                raise ValueError(f"DepthRefineConfig.{f.name}: expected a non-negative number, got {v!r}")
        for name in ("hand_radius_m", "object_radius_m", "robust_scale_m", "lr", "lr_decay", "reassign_every"):
            if getattr(self, name) <= 0:
                raise ValueError(f"DepthRefineConfig.{name}: expected a positive number, got {getattr(self, name)!r}")
        for name in ("steps", "init_vertex_steps", "reassign_every", "object_steps", "object_deform_steps", "hypotheses",
                     "min_points"):
            if not isinstance(getattr(self, name), int):
                raise ValueError(f"DepthRefineConfig.{name}: expected an integer, got {getattr(self, name)!r}")
        if not 1 <= self.hypotheses <= MAX_HYPOTHESES:
            raise ValueError(f"DepthRefineConfig.hypotheses: expected 1..{MAX_HYPOTHESES} start poses, got {self.hypotheses}")
        if self.object_trim >= 1:
            raise ValueError(f"DepthRefineConfig.object_trim: expected a fraction in [0, 1), got {self.object_trim!r}")


#: Named settings of ``--refine NAME``: ``"depth"``, the recipe chosen on the validation frames.
DEPTH_REFINEMENTS: dict[str, DepthRefineConfig] = {"depth": DepthRefineConfig()}


def resolve_depth_refinement(spec) -> DepthRefineConfig | None:
    """A :class:`DepthRefineConfig` from a name of :data:`DEPTH_REFINEMENTS`, a config, or None / ``"none"`` (off).

    Raises:
        ValueError: an unknown name.
    """
    if spec is None or (isinstance(spec, str) and spec == "none"):
        return None
    if isinstance(spec, DepthRefineConfig):
        return spec
    if isinstance(spec, str) and spec in DEPTH_REFINEMENTS:
        return DEPTH_REFINEMENTS[spec]
    raise ValueError(f"refine: expected none, one of {sorted(DEPTH_REFINEMENTS)} or a DepthRefineConfig, got {spec!r}")


@dataclass
class DepthRefinement:
    """Result of :func:`refine_to_depth`, camera frame, metres.

    Attributes:
        hand_vertices: (778, 3) the fitted hand model's vertices. joints: (21, 3) its joints.
        pose: (48,) axis-angle, shape: (S,), trans: (3,) of the fitted :class:`~hoikit.hand.HandModel`.
        object_vertices: (Vo, 3) the object mesh, moved and (``object_deform_steps``) reshaped.
            object_rotation: (3, 3), object_translation: (3,): the rigid motion of its box and centre
            (``x @ R.T + t``): the ICP's, plus the reshaping's mean vertex offset.
        hand_points, object_points: depth points assigned to each part at the end.
        energy: the chosen start's hand energy at each Adam step.
        hypothesis: which start won (0: the network's own pose). scores: (M,) each start's final data energy.
        seconds: wall time of the refinement.
    """

    hand_vertices: Tensor
    joints: Tensor
    pose: Tensor
    shape: Tensor
    trans: Tensor
    object_vertices: Tensor
    object_rotation: Tensor
    object_translation: Tensor
    hand_points: int
    object_points: int
    energy: list
    hypothesis: int
    scores: Tensor
    seconds: float

    def move_object(self, points: Tensor) -> Tensor:
        """(..., 3) points of the object (box corners, centre, an SDF mesh) under the object's rigid motion."""
        return points @ self.object_rotation.T.to(points) + self.object_translation.to(points)


def backproject_depth(depth: Tensor, K: Tensor) -> tuple[Tensor, Tensor]:
    """The measured pixels of a depth map as camera-frame points.

    Args:
        depth: (H, W) z in metres, 0 = no measurement.
        K: (3, 3) intrinsics of that map, pixels.

    Returns:
        ``(points (N, 3), pixels (N, 2) as (u, v))``.
    """
    if depth.dim() != 2:
        raise ValueError(f"depth: expected an (H, W) map, got shape {tuple(depth.shape)}")
    v, u = torch.nonzero(depth > 0, as_tuple=True)
    z = depth[v, u]
    u, v = u.to(depth.dtype), v.to(depth.dtype)
    x = (u - K[0, 2] - K[0, 1] * (v - K[1, 2]) / K[1, 1]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return torch.stack([x, y, z], -1), torch.stack([u, v], -1)


def split_depth_points(points: Tensor, hand_vertices: Tensor, object_vertices: Tensor, hand_radius: float,
                       object_radius: float) -> tuple[Tensor, Tensor]:
    """Boolean masks (N,) of the depth points that are the hand's and the object's.

    A point is the hand's when its closest hand vertex is within ``hand_radius`` and nearer than
    its closest object vertex; the object's likewise; everything else (the arm, the table, the
    background) is neither.

    Args:
        points: (N, 3); hand_vertices: (V, 3); object_vertices: (Vo, 3); metres.
    """
    return (_part_points(points, hand_vertices, object_vertices, hand_radius, ties=True),
            _part_points(points, object_vertices, hand_vertices, object_radius, ties=False))


def _part_points(points: Tensor, part: Tensor, other: Tensor, radius: float, ties: bool) -> Tensor:
    """(N,) points within ``radius`` of ``part`` and nearer to it than to ``other`` (or as near, with ``ties``)."""
    lo, hi = part.min(0).values - radius, part.max(0).values + radius
    near = torch.nonzero(((points >= lo) & (points <= hi)).all(-1), as_tuple=True)[0]  # only these can be the part's
    d_part = _closest(points[near], part)[0]
    d_other = _closest(points[near], other)[0]
    out = torch.zeros(len(points), dtype=torch.bool, device=points.device)
    out[near] = (d_part < radius) & ((d_part <= d_other) if ties else (d_part < d_other))
    return out


def _closest(a: Tensor, b: Tensor, chunk: int = 8192) -> tuple[Tensor, Tensor]:
    """Distance (N,) and index (N,) of the closest row of b (M, 3) to each row of a (N, 3)."""
    if len(b) == 0 or len(a) == 0:
        return torch.full((len(a),), float("inf"), dtype=a.dtype), torch.zeros(len(a), dtype=torch.long)
    ds, ids = [], []
    for i in range(0, len(a), chunk):
        d, j = torch.cdist(a[i:i + chunk], b).min(1)
        ds.append(d)
        ids.append(j)
    return torch.cat(ds), torch.cat(ids)


def _facing(vertices: Tensor, normals: Tensor) -> Tensor:
    """(V,) vertices whose normal faces the camera at the origin."""
    return (normals * vertices).sum(-1) < 0


def _icp_object(verts: Tensor, faces: Tensor, pts: Tensor, steps: int, trim: float) -> tuple[Tensor, Tensor]:
    """Rigid motion (R, t) of a mesh onto points by trimmed point-to-point ICP on its camera-facing vertices."""
    R = torch.eye(3, dtype=verts.dtype)
    t = torch.zeros(3, dtype=verts.dtype)
    for _ in range(steps):
        cur = verts @ R.T + t
        front = _facing(cur, vertex_normals(cur, faces))
        cand = cur[front] if int(front.sum()) >= 3 else cur
        d, j = _closest(pts, cand)
        keep = d <= torch.quantile(d, 1.0 - trim) if trim > 0 else torch.ones_like(d, dtype=torch.bool)
        a = kabsch_umeyama(cand[j[keep]][None], pts[keep][None])
        R, t = a.rotation[0] @ R, a.rotation[0] @ t + a.translation[0]
    return R, t


def _signed_to_mesh(x: Tensor, verts: Tensor, normals: Tensor, j: Tensor | None = None) -> Tensor:
    """(N,) signed distance of points to a closed mesh, from the closest vertex (or the given ones, j (N,))
    and its outward normal."""
    if j is None:
        _, j = _closest(x.detach(), verts)
    return ((x - verts[j]) * normals[j]).sum(-1)


@torch.no_grad()
def _start_fit(model, net_vertices: Tensor, net_joints: Tensor, steps: int, w_limits: float):
    """HandModel (pose, shape, trans) of the network's joints (:func:`~hoikit.hand.fit_to_keypoints`), then of
    its vertices and joints: Levenberg-Marquardt in float64 on centimetre residuals, the anatomical
    limits as in the keypoint fit."""
    import copy

    from ...geometry.optim import levenberg_marquardt
    from ...hand import KeypointFitConfig, fit_to_keypoints
    from ...hand.limits import joint_limits, pose_to_local

    dt = model.v_template.dtype
    fit = fit_to_keypoints(model, keypoints_3d=net_joints[None], config=KeypointFitConfig(steps=30))
    if steps == 0:
        return fit.pose, fit.shape, fit.trans
    m64 = copy.deepcopy(model).to(torch.float64)
    S = m64.num_betas
    tv, tj = net_vertices.double(), net_joints.double()
    lim = joint_limits(torch.float64)
    frames = m64.joint_frames
    norm = 1.0 / (tv.shape[0] + tj.shape[0]) ** 0.5

    def residual(x: Tensor) -> Tensor:
        out = m64(x[:, :48], x[:, 48:48 + S], x[:, 48 + S:])
        rv = (out.vertices - tv).flatten(1) * (100.0 * norm)
        rj = (out.joints - tj).flatten(1) * (100.0 * norm)
        loc = pose_to_local(x[:, :48], frames)
        viol = (torch.relu(lim[..., 0] - loc) + torch.relu(loc - lim[..., 1])).flatten(1) * w_limits ** 0.5
        return torch.cat([rv, rj, viol, 0.03 * x[:, 48:48 + S]], 1)

    x0 = torch.cat([fit.pose, fit.shape, fit.trans], 1).double()
    x = levenberg_marquardt(residual, x0, steps, h=1e-6, up=5.0, ridge=1e-6).to(dt)
    return x[:, :48].clone(), x[:, 48:48 + S].clone(), x[:, 48 + S:].clone()


def refine_to_depth(
    hand_vertices: Tensor,
    joints: Tensor,
    object_vertices: Tensor,
    object_faces: Tensor,
    depth: Tensor,
    K: Tensor,
    joints_2d: Tensor | None = None,
    config: DepthRefineConfig | None = None,
    model=None,
) -> DepthRefinement:
    """Fit the hand model and the object's pose of one frame to its depth (see the module docstring).

    Args:
        hand_vertices: (778, 3) the network's hand mesh (HandModel topology), camera frame, metres.
        joints: (21, 3) the network's joints.
        object_vertices: (Vo, 3) the network's object mesh; object_faces: (Fo, 3) int.
        depth: (H, W) the frame's depth at the network's input size, metres, 0 = no measurement.
        K: (3, 3) the intrinsics of that depth map.
        joints_2d: (21, 2) the network's 2D joints, pixels of that map (needed when ``w_joints2d > 0``).
        config: :class:`DepthRefineConfig`.
        model: the :class:`~hoikit.hand.HandModel` to fit (float32, right hand by default).

    Returns:
        :class:`DepthRefinement`.

    Raises:
        ValueError: wrong shapes, non-finite inputs, or a hand mesh that is not the model's topology.
    """
    from ...hand import HandModel

    cfg = config or DepthRefineConfig()
    t_start = time.perf_counter()
    model = model if model is not None else HandModel()
    dt = model.v_template.dtype
    V = model.num_vertices
    checks = [("hand_vertices", hand_vertices, (V, 3)), ("joints", joints, (21, 3)),
              ("object_vertices", object_vertices, (None, 3)), ("depth", depth, (None, None)), ("K", K, (3, 3))]
    if joints_2d is not None:
        checks.append(("joints_2d", joints_2d, (21, 2)))
    for name, x, shape in checks:
        if not isinstance(x, Tensor) or x.dim() != len(shape) or any(s is not None and s != d for s, d in zip(shape, x.shape)):
            got = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
            raise ValueError(f"refine_to_depth: {name} must be a tensor of shape {shape} (None: any), got {got}")
        if not torch.isfinite(x).all():
            raise ValueError(f"refine_to_depth: {name} contains NaN or inf")
    if len(object_vertices) < 4:
        raise ValueError(f"refine_to_depth: object_vertices holds {len(object_vertices)} vertices; the refinement needs "
                         "the object mesh (for the depth split and the penetration term): pass the GCN object mesh")
    if cfg.w_joints2d > 0 and joints_2d is None:
        raise ValueError("refine_to_depth: w_joints2d > 0 needs joints_2d (21, 2)")
    hv, jn, ov = hand_vertices.detach().to(dt), joints.detach().to(dt), object_vertices.detach().to(dt)
    of = object_faces.long()
    depth, K = depth.detach().to(dt), K.detach().to(dt)
    H, W = depth.shape
    points, _ = backproject_depth(depth, K)

    # 1-3: start fit, split, object
    pose, shape, trans = _start_fit(model, hv, jn, cfg.init_vertex_steps, cfg.w_limits)
    with torch.no_grad():
        cur = model(pose, shape, trans).vertices[0]
    h_mask, o_mask = split_depth_points(points, cur, ov, cfg.hand_radius_m, cfg.object_radius_m)
    R_o, t_o = torch.eye(3, dtype=dt), torch.zeros(3, dtype=dt)
    if cfg.object_steps > 0 and int(o_mask.sum()) >= cfg.min_points:
        R_o, t_o = _icp_object(ov, of, points[o_mask], cfg.object_steps, cfg.object_trim)
    ov_m = ov @ R_o.T + t_o
    on_m = vertex_normals(ov_m, of)

    # 4: the hand, from each start hypothesis; the lowest data energy wins
    starts = _start_rotations(pose, model(pose, shape, trans).joints[0].detach(), cfg.hypotheses)
    M = len(starts)
    pose_m, shape_m, trans_m, score, energy = _fit_hand(
        model, starts, shape.expand(M, -1), trans.expand(M, -1), points, ov_m, on_m, depth, K, hv,
        joints_2d, cfg)
    best = int(score.argmin())
    with torch.no_grad():
        out = model(pose_m[best:best + 1], shape_m[best:best + 1], trans_m[best:best + 1])
        h_mask, o_mask = split_depth_points(points, out.vertices[0], ov_m, cfg.hand_radius_m, cfg.object_radius_m)

    # 5: the object's shape, with the hand in place
    if cfg.object_deform_steps > 0 and int(o_mask.sum()) >= cfg.min_points:
        ov_d = _deform_object(ov_m, of, points[o_mask], depth, K, cfg)
        t_o = t_o + (ov_d - ov_m).mean(0)
        ov_m = ov_d
        with torch.no_grad():
            h_mask, o_mask = split_depth_points(points, out.vertices[0], ov_m, cfg.hand_radius_m, cfg.object_radius_m)
    return DepthRefinement(
        hand_vertices=out.vertices[0], joints=out.joints[0], pose=pose_m[best], shape=shape_m[best],
        trans=trans_m[best], object_vertices=ov_m, object_rotation=R_o, object_translation=t_o,
        hand_points=int(h_mask.sum()), object_points=int(o_mask.sum()), energy=energy[best], hypothesis=best,
        scores=score, seconds=time.perf_counter() - t_start)


def _free_space(v: Tensor, depth: Tensor, K: Tensor, margin: float, s2: float) -> Tensor:
    """(M,) the robust free-space term of vertices v (M, V, 3) against the depth map (H, W), K (M, 3, 3):
    a vertex more than ``margin`` in front of the measured depth of its pixel (centimetres, Geman-McClure
    with squared scale ``s2``), averaged over the vertices."""
    H, W = depth.shape
    uv = project(v, K)
    ui, vi = uv[..., 0].round().long(), uv[..., 1].round().long()
    inside = (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H)
    d_obs = torch.where(inside, depth[vi.clamp(0, H - 1), ui.clamp(0, W - 1)], torch.zeros_like(v[..., 2]))
    viol = torch.relu(d_obs - margin - v[..., 2]) * (d_obs > 0) * 100.0
    return (s2 * viol * viol / (viol * viol + s2)).mean(-1)


def _deform_object(verts: Tensor, faces: Tensor, pts: Tensor, depth: Tensor, K: Tensor, cfg: DepthRefineConfig) -> Tensor:
    """(V, 3) the object mesh moved vertex by vertex onto its depth points (step 5 of the module docstring)."""
    delta = torch.zeros_like(verts, requires_grad=True)  # centimetres
    edges = mesh_edges(faces)
    lap0 = uniform_laplacian(verts, faces, edges)
    steps = cfg.object_deform_steps
    opt = _Adam([delta], [cfg.object_deform_lr], cfg.lr_decay ** (1.0 / steps))
    s2 = (cfg.robust_scale_m * 100.0) ** 2
    idx = n_fix = None
    for step in range(steps):
        cur = verts + 0.01 * delta
        if step % cfg.reassign_every == 0:
            with torch.no_grad():
                c = cur.detach()
                nrm = vertex_normals(c, faces)
                front = torch.nonzero(_facing(c, nrm), as_tuple=True)[0]
                if len(front) == 0:
                    front = torch.arange(len(c))
                _, j = _closest(pts, c[front])
                idx, n_fix = front[j], nrm[front[j]]
        r = ((pts - cur[idx]) * n_fix).sum(-1) * 100.0
        e = cfg.w_depth * (s2 * r * r / (r * r + s2)).mean()
        if cfg.w_free > 0:
            e = e + cfg.w_free * _free_space(cur[None], depth, K[None], cfg.free_margin_m, s2)[0]
        e = e + cfg.w_object_smooth * (((uniform_laplacian(cur, faces, edges) - lap0) * 100.0) ** 2).sum(-1).mean()
        e = e + cfg.w_object_pull * (delta ** 2).sum(-1).mean()
        e.backward()
        opt.step()
    return (verts + 0.01 * delta).detach()


class _Adam:
    """Adam (Kingma and Ba 2015; beta 0.9 / 0.999, eps 1e-8) with the learning rate decaying by ``gamma`` per
    step. Written out because ``torch.optim``'s first step in a process imports ``torch._dynamo`` (about
    1 s), which would dominate the refinement of a single frame."""

    def __init__(self, params: list[Tensor], lrs: list[float], gamma: float):
        self.params, self.lrs, self.gamma, self.t = params, list(lrs), gamma, 0
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]

    @torch.no_grad()
    def step(self) -> None:
        """Update every parameter from its ``.grad`` (then cleared) and decay the learning rates."""
        self.t += 1
        c1, c2 = 1.0 - 0.9 ** self.t, 1.0 - 0.999 ** self.t
        for i, p in enumerate(self.params):
            if p.grad is None:
                continue
            g = p.grad
            self.m[i].mul_(0.9).add_(g, alpha=0.1)
            self.v[i].mul_(0.999).addcmul_(g, g, value=0.001)
            p.sub_(self.lrs[i] * (self.m[i] / c1) / ((self.v[i] / c2).sqrt() + 1e-8))
            p.grad = None
            self.lrs[i] *= self.gamma


def _start_rotations(pose: Tensor, joints: Tensor, n: int) -> Tensor:
    """(n, 48) start poses: ``pose`` and ``n - 1`` turns of the whole hand about its wrist: twists about the
    wrist-to-middle-MCP axis (the palm/back ambiguity of a depth view) and tilts about the palm normal."""
    from ...geometry.rotations import matrix_to_axis_angle

    if n <= 1:
        return pose
    w = joints[0]
    axis = joints[9] - w
    axis = axis / axis.norm().clamp_min(1e-9)
    normal = torch.linalg.cross(joints[5] - w, joints[17] - w)
    normal = normal - (normal @ axis) * axis
    normal = normal / normal.norm().clamp_min(1e-9)
    turns = [(axis, 180.0), (axis, 90.0), (axis, -90.0), (normal, 30.0), (normal, -30.0), (axis, 45.0), (axis, -45.0),
             (normal, 60.0), (normal, -60.0), (axis, 135.0), (axis, -135.0)]
    R_g = axis_angle_to_matrix(pose[:, :3])[0]
    out = [pose]
    for ax, deg in turns[: n - 1]:
        R = axis_angle_to_matrix((ax * torch.deg2rad(torch.tensor(deg, dtype=pose.dtype)))[None])[0]
        p = pose.clone()
        p[:, :3] = matrix_to_axis_angle((R @ R_g)[None])
        out.append(p)
    return torch.cat(out, 0)


def _fit_hand(model, pose0, shape0, trans0, points, ov, on, depth, K, net_vertices, joints_2d, cfg):
    """Adam on the hand energy of every start at once (M independent problems).

    Returns:
        ``(pose (M, 48), shape (M, S), trans (M, 3), data energy (M,), energy per step [M lists])``.
    """
    dt = pose0.dtype
    M, V = pose0.shape[0], model.num_vertices
    pose = pose0.detach().clone().requires_grad_(True)
    shape = shape0.detach().clone().requires_grad_(True)
    dtr = torch.zeros(M, 3, dtype=dt, requires_grad=True)  # centimetres
    opt = _Adam([pose, shape, dtr], [cfg.lr, cfg.lr, 10 * cfg.lr], cfg.lr_decay ** (1.0 / max(cfg.steps, 1)))
    faces = model.faces
    s2 = (cfg.robust_scale_m * 100.0) ** 2
    Kb = K[None].expand(M, 3, 3)
    corr = [None] * M
    history: list[list[float]] = [[] for _ in range(M)]
    data = torch.zeros(M, dtype=dt)

    def energies(vt, jt, step):
        """(M,) data energy and (M,) total energy."""
        if step is not None and step % cfg.reassign_every == 0:
            with torch.no_grad():
                vd = vt.detach()
                for m in range(M):
                    hp = points[_part_points(points, vd[m], ov, cfg.hand_radius_m, ties=True)]
                    nrm = vertex_normals(vd[m], faces)
                    front = torch.nonzero(_facing(vd[m], nrm), as_tuple=True)[0]
                    if len(front) == 0:
                        front = torch.arange(V)
                    _, j = _closest(hp, vd[m][front])
                    corr[m] = (hp, front[j], nrm[front[j]], _closest(vd[m], ov)[1] if cfg.w_penetration > 0 else None)
        e = vt.new_zeros(M)
        if cfg.w_depth > 0:
            terms = []
            for m in range(M):
                hp, idx, n_fix, _ = corr[m]
                if len(hp) >= cfg.min_points:
                    r = ((hp - vt[m, idx]) * n_fix).sum(-1) * 100.0
                    terms.append((s2 * r * r / (r * r + s2)).mean())
                else:
                    terms.append(vt.new_zeros(()))
            e = e + cfg.w_depth * torch.stack(terms)
        if cfg.w_free > 0:
            e = e + cfg.w_free * _free_space(vt, depth, Kb, cfg.free_margin_m, s2)
        if cfg.w_joints2d > 0:
            e = e + cfg.w_joints2d * ((project(jt, Kb) - joints_2d.to(dt)) ** 2).sum(-1).mean(-1)
        if cfg.w_penetration > 0:
            sd = torch.stack([_signed_to_mesh(vt[m], ov, on, corr[m][3]) for m in range(M)])
            e = e + cfg.w_penetration * ((torch.relu(-sd) * 100.0) ** 2).mean(-1)
        if cfg.w_limits > 0:
            e = e + cfg.w_limits * model.limit_penalty(pose)
        e = e + cfg.w_shape * (shape ** 2).sum(-1)
        total = e + cfg.w_net * (((vt - net_vertices) * 100.0) ** 2).sum(-1).mean(-1) if cfg.w_net > 0 else e
        return e, total

    for step in range(cfg.steps):
        out = model(pose, shape, trans0 + 0.01 * dtr)
        _, total = energies(out.vertices, out.joints, step)
        total.sum().backward()
        opt.step()
        for m in range(M):
            history[m].append(float(total[m].detach()))
    with torch.no_grad():
        out = model(pose, shape, trans0 + 0.01 * dtr)
        data, _ = energies(out.vertices, out.joints, 0)
    return pose.detach(), shape.detach(), (trans0 + 0.01 * dtr).detach(), data, history


def refine_reconstruction(rec, depth, K, joints_2d=None, config: DepthRefineConfig | None = None, model=None):
    """:func:`refine_to_depth` of a GCN :class:`~hoikit.pipelines.rgbd_recon.Reconstruction`.

    Args:
        rec: the network's reconstruction (778-vertex hand, its joints, the object mesh, box and centre).
        depth: (H, W) depth at the network's input size, metres (array or tensor).
        K: (3, 3) its intrinsics. joints_2d: (21, 2) the network's 2D joints, pixels (optional).
        config, model: as :func:`refine_to_depth`.

    Returns:
        ``(Reconstruction, DepthRefinement)``: the fitted hand model's mesh (its faces) and joints,
        the object mesh, box corners and centre moved by the object's rigid motion.
    """
    import numpy as np

    from ...hand import HandModel
    from .evaluate import Reconstruction

    model = model if model is not None else HandModel()
    t = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float32))  # noqa: E731
    r = refine_to_depth(t(rec.hand_vertices), t(rec.joints), t(rec.object_vertices), torch.as_tensor(rec.object_faces),
                        t(depth), t(K), None if joints_2d is None else t(joints_2d), config, model)
    d = lambda x: x.detach().double().numpy()  # noqa: E731
    move = lambda x: None if x is None else d(r.move_object(torch.as_tensor(x, dtype=torch.float64)))  # noqa: E731
    out = Reconstruction(d(r.hand_vertices), model.faces.numpy(), d(r.object_vertices), rec.object_faces, d(r.joints),
                         move(rec.corners), None if rec.object_center is None else move(rec.object_center[None])[0])
    return out, r
