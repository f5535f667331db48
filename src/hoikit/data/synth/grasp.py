"""Grasp synthesis: physically plausible static grasps of the :class:`hoikit.hand.HandModel` on an object.

One attempt (:func:`synthesize_grasp` makes up to ``max_attempts``):

1. Pick a grasp type (:data:`GRASP_TYPES`: power wrap, precision pinch, tripod, lateral; Feix et
   al.'s taxonomy) and its pre-shape with a little noise; the hand shape is ``betas ~ N(0, s^2)``.
2. Approach: sample surface points with their normals ``n`` and hand rolls about ``n``; skip points
   whose normal ray runs back into the object (inside a mug, the hole of a torus) and prefer the
   (point, roll) whose local object width along the type's closing direction is near the type's
   preferred width (a wrap closes around a handle, a pinch across a thin part). The hand turns its
   approach axis (palm normal; for the lateral grip the radial side of the index) to ``-n`` and puts
   its reference point at the surface point: the palm centre, the point where the closing
   fingertips meet (sunk a fraction of the object's thickness below the surface, so the object lies
   on every closing finger's path), or the index middle phalanx; then it moves along ``n`` until
   its closest vertex is ``clearance`` from the surface (the palm touches; nothing penetrates).
3. Close: every closing finger moves from its pre-shape towards its closing target (flexion along
   the limits, the thumb along an opposition path) with all its joints together; when a segment
   touches the surface (closest vertex within ``contact_target``) the joints proximal to and at it
   stop and the distal joints go on, so the proximal phalanx settles first and the distal ones wrap
   after it (GraspIt's auto-grasp rule, Miller & Allen, IEEE RAM 2004). Each sweep evaluates the
   hand for all candidate angles at once (batched skinning of the moving segments only) and looks
   their vertices up in a coarse SDF grid of the object (:mod:`._grasp_sdf`, built once per
   object); a step is refined when a vertex comes closer than the target or moves farther than the
   free space certified by the SDF at its two ends (so a thin part cannot be stepped over).
4. Check the stored (float32) grasp with the object's exact SDF (:meth:`SynthObject.sdf`) at every
   hand vertex the grid puts within ``contact_tol + 4 mm`` of the surface (the others are far from
   it whatever the grid's error): reject when the deepest vertex is more than ``penetration_tol``
   inside, when fewer than ``min_fingers`` fingers (thumb counted) are within ``contact_tol``, or
   when a finger the type needs (the thumb; the index too for pinch and lateral) is not in contact.
   The non-closing fingers keep their pre-shape and are checked like the others.

The hand-only poses of :func:`random_hand_pose` (uniform in the limits, relaxed, gesture-like) feed
hand-only data. Units are metres and radians; points are row vectors, ``x @ R.T + t``; a left hand
(``HandModel(side="left")``) uses the same anatomical angles for the same grasp (:func:`mirror_grasp`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from ...hand.model import HandModel
from ...hand.poses import NAMED_POSES
from ._grasp_attempt import (
    EXACT_BAND, LIMITS_RAD, Attempt, angles, clip_local, default_hand, finger_contacts, finger_rows, grasp_vertices_np,
    hand_info, pose_vector, rng_of,
)
from ._grasp_sdf import object_field
from ._grasp_types import FINGER_ORDER, GRASP_TYPES, GraspType

__all__ = [
    "GraspConfig", "Grasp", "GraspStats", "GraspType", "GRASP_TYPES", "HAND_POSE_KINDS", "SCENE_HAND_POSE_KINDS",
    "synthesize_grasp", "random_hand_pose", "grasp_hand_vertices", "mirror_grasp",
]

#: Kinds of hand-only pose of :func:`random_hand_pose`.
HAND_POSE_KINDS: tuple[str, ...] = ("random", "relaxed", "gesture")
#: Kinds of the data engine's hand-only scenes (``DataConfig.hand_poses``): those of
#: :func:`random_hand_pose`, and "grasp", the pose of a grasp synthesised on an object of the pool
#: (:func:`synthesize_grasp`), rendered without the object.
SCENE_HAND_POSE_KINDS: tuple[str, ...] = HAND_POSE_KINDS + ("grasp",)

@dataclass
class GraspConfig:
    """Settings of :func:`synthesize_grasp` (defaults: the data engine's).

    Attributes:
        penetration_tol: largest accepted depth of a hand vertex inside the object, metres.
        contact_tol: a finger is in contact when its closest vertex is within this distance of the
            surface (or inside), metres.
        contact_target: a closing segment stops at the first step whose closest vertex is within
            this distance of the surface, metres (below ``contact_tol``, to absorb the grid error).
        min_fingers: fewest fingers (thumb counted) in contact.
        require_type_fingers: also require the fingers the grasp type needs (the thumb).
        max_attempts: attempts before :func:`synthesize_grasp` gives up and returns None.
        grasp_types: types to draw from when no type is given (names of :data:`GRASP_TYPES`).
        type_weights: relative probabilities of ``grasp_types`` (None: uniform).
        flexion_steps: coarse steps of a finger's closing sweep (pre-shape to closing target).
        refine_steps: steps of the refinement of the first coarse step that comes too close.
        shape_scale: standard deviation of the sampled shape coefficients (0: the mean hand).
        shape_clip: sampled coefficients are clipped to ``+-shape_clip * shape_scale``.
        preshape_noise_deg: standard deviation of the noise added to the pre-shape flexion (and
            half of it to abduction), degrees.
        clearance: (low, high) range of the distance kept between the hand and the surface at the
            end of the approach, metres.
        surface_candidates: surface points drawn per attempt.
        roll_candidates: hand rolls about the normal tried per surface point.
        max_retreat: an approach that must back off farther than this is rejected, metres.
        grid_cells: cells of the coarse SDF grid along the object's largest side.
        grid_cell_range: (min, max) grid spacing, metres.
    """

    penetration_tol: float = 0.002
    contact_tol: float = 0.002
    contact_target: float = 0.0006
    min_fingers: int = 2
    require_type_fingers: bool = True
    max_attempts: int = 24
    grasp_types: tuple[str, ...] = ("power", "pinch", "tripod", "lateral")
    type_weights: tuple[float, ...] | None = None
    flexion_steps: int = 14
    refine_steps: int = 6
    shape_scale: float = 1.0
    shape_clip: float = 2.5
    preshape_noise_deg: float = 4.0
    clearance: tuple[float, float] = (0.0003, 0.0012)
    surface_candidates: int = 8
    roll_candidates: int = 12
    max_retreat: float = 0.06
    grid_cells: int = 16
    grid_cell_range: tuple[float, float] = (0.004, 0.006)

    def validate(self) -> None:
        """Raise ValueError on an inconsistent setting."""
        if not 0 < self.contact_target <= self.contact_tol:
            raise ValueError(f"need 0 < contact_target <= contact_tol, got {self.contact_target}, {self.contact_tol}")
        if self.penetration_tol < 0:
            raise ValueError(f"penetration_tol must be >= 0, got {self.penetration_tol}")
        if not 1 <= self.min_fingers <= 5:
            raise ValueError(f"min_fingers must be in [1, 5], got {self.min_fingers}")
        if self.max_attempts < 1 or self.flexion_steps < 1 or self.refine_steps < 1:
            raise ValueError("max_attempts, flexion_steps and refine_steps must be >= 1")
        unknown = [t for t in self.grasp_types if t not in GRASP_TYPES]
        if not self.grasp_types or unknown:
            raise ValueError(f"grasp_types must name types of {sorted(GRASP_TYPES)}, got {self.grasp_types!r}")
        if self.type_weights is not None and (len(self.type_weights) != len(self.grasp_types) or min(self.type_weights) < 0
                                              or sum(self.type_weights) <= 0):
            raise ValueError(f"type_weights must be {len(self.grasp_types)} non-negative weights, got {self.type_weights!r}")
        if self.shape_scale < 0 or self.surface_candidates < 1 or self.roll_candidates < 1:
            raise ValueError("shape_scale must be >= 0, surface_candidates and roll_candidates >= 1")


@dataclass
class Grasp:
    """A static grasp; ``hand(pose, shape, trans)`` puts the hand's vertices in the object frame.

    Attributes:
        pose: (48,) float32 axis-angle pose (``flat_hand_mean=True``), global rotation first.
        shape: (num_betas,) float32 shape coefficients (10 for the built-in hand).
        trans: (3,) float32 translation, metres, object frame.
        grasp_type: name of the :data:`GRASP_TYPES` entry.
        side: "right" or "left".
        contact_fingers: fingers (hoikit order) whose closest vertex is within ``contact_tol``.
        penetration_mm: depth of the deepest hand vertex inside the object, mm (0 when none).
        attempts: attempts this grasp took (the last one succeeded).
        seconds: wall time of the call, including rejected attempts and the object's SDF grid.
    """

    pose: np.ndarray
    shape: np.ndarray
    trans: np.ndarray
    grasp_type: str
    side: str
    contact_fingers: tuple[str, ...]
    penetration_mm: float
    attempts: int
    seconds: float


@dataclass
class GraspStats:
    """Running acceptance and timing figures of :func:`synthesize_grasp` calls.

    Pass one to ``synthesize_grasp(..., stats=s)``; every call adds to it.
    """

    calls: int = 0
    grasps: int = 0
    attempts: int = 0
    seconds: list[float] = field(default_factory=list)
    type_attempts: dict[str, int] = field(default_factory=dict)
    type_accepted: dict[str, int] = field(default_factory=dict)
    rejections: dict[str, int] = field(default_factory=dict)

    @property
    def acceptance_rate(self) -> float:
        """Accepted attempts / attempts."""
        return self.grasps / self.attempts if self.attempts else 0.0

    @property
    def success_rate(self) -> float:
        """Calls that returned a grasp / calls."""
        return self.grasps / self.calls if self.calls else 0.0

    def type_acceptance(self) -> dict[str, float]:
        """Acceptance rate per grasp type."""
        return {t: self.type_accepted.get(t, 0) / n for t, n in self.type_attempts.items() if n}

    @property
    def mean_ms(self) -> float:
        """Mean wall time per call, ms."""
        return 1e3 * float(np.mean(self.seconds)) if self.seconds else 0.0

    @property
    def p90_ms(self) -> float:
        """90th percentile of the wall time per call, ms."""
        return 1e3 * float(np.percentile(self.seconds, 90)) if self.seconds else 0.0

    def summary(self) -> str:
        """One line of figures."""
        per = ", ".join(f"{t} {100 * r:.0f}%" for t, r in sorted(self.type_acceptance().items()))
        return (f"{self.grasps}/{self.calls} calls succeeded, acceptance {100 * self.acceptance_rate:.1f}% of "
                f"{self.attempts} attempts ({per}); {self.mean_ms:.1f} ms mean, {self.p90_ms:.1f} ms p90 per call")

    def _record(self, gt: str, reason: str | None) -> None:
        self.type_attempts[gt] = self.type_attempts.get(gt, 0) + 1
        if reason is not None:
            self.rejections[reason] = self.rejections.get(reason, 0) + 1


@torch.no_grad()
def grasp_hand_vertices(grasp: Grasp, hand: HandModel | None = None) -> np.ndarray:
    """(V, 3) float64 vertices of ``hand(grasp.pose, grasp.shape, grasp.trans)``, object frame, metres."""
    hand = default_hand(grasp.side) if hand is None else hand
    dt = hand.v_template.dtype
    out = hand(torch.as_tensor(grasp.pose, dtype=dt)[None], torch.as_tensor(grasp.shape, dtype=dt)[None],
               torch.as_tensor(grasp.trans, dtype=dt)[None])
    return out.vertices[0].double().numpy()


def mirror_grasp(grasp: Grasp) -> Grasp:
    """The other hand's grasp of the mirrored object: reflect ``z -> -z`` in the object frame.

    With the built-in hands (the left one is the right one reflected in its template frame) the
    mirrored grasp has the same shape and the same anatomical angles; the axis-angle vector of
    every joint ``w`` becomes ``-M w = (-wx, -wy, wz)`` and the translation ``(tx, ty, -tz)``, so
    ``left(mirrored) = right(grasp) @ M`` vertex for vertex, ``M = diag(1, 1, -1)``.

    Args:
        grasp: a grasp of either hand.

    Returns:
        the grasp of the other hand on the object whose vertices are ``obj.vertices @ M``.
    """
    flip = np.array([-1.0, -1.0, 1.0], dtype=np.float32)
    pose = (grasp.pose.reshape(16, 3) * flip).reshape(48).astype(np.float32)
    trans = (grasp.trans * np.array([1.0, 1.0, -1.0], dtype=np.float32)).astype(np.float32)
    side = "left" if grasp.side == "right" else "right"
    return replace(grasp, pose=pose, trans=trans, side=side, shape=grasp.shape.copy())


def _exact_sdf(obj, points: np.ndarray) -> np.ndarray:
    sd = np.asarray(obj.sdf(points), dtype=np.float64).reshape(-1)
    if sd.shape != (len(points),):
        raise ValueError(f"obj.sdf must return ({len(points)},) distances, got {sd.shape}")
    return sd


def synthesize_grasp(
    obj,
    seed: int | np.random.Generator,
    hand: HandModel | None = None,
    config: GraspConfig | None = None,
    *,
    grasp_type: str | None = None,
    stats: GraspStats | None = None,
) -> Grasp | None:
    """Synthesise one static grasp of ``hand`` on ``obj`` (see the module docstring).

    Args:
        obj: the object (a :class:`SynthObject` or anything with ``vertices (V, 3)``, ``faces (F, 3)``,
            watertight, metres, in the object frame, and an exact ``sdf(points (N, 3)) -> (N,)``,
            negative inside).
        seed: int seed or numpy Generator; the same seed gives the same grasp, bit for bit.
        hand: the hand model (axis-angle, ``flat_hand_mean=True``); default the built-in right hand.
        config: :class:`GraspConfig` (default settings when None).
        grasp_type: force one type of :data:`GRASP_TYPES`; None draws one per attempt from
            ``config.grasp_types``.
        stats: a :class:`GraspStats` to add this call's attempts, outcome and time to.

    Returns:
        the first accepted :class:`Grasp`, or None when ``config.max_attempts`` attempts failed.
    """
    t_start = time.perf_counter()
    cfg = GraspConfig() if config is None else config
    cfg.validate()
    if grasp_type is not None and grasp_type not in GRASP_TYPES:
        raise ValueError(f"unknown grasp_type {grasp_type!r}; choose one of {sorted(GRASP_TYPES)}")
    for name in ("vertices", "faces", "sdf"):
        if not hasattr(obj, name):
            raise ValueError(f"obj must have vertices, faces and sdf (a SynthObject); it has no {name!r}")
    rng = rng_of(seed)
    hand = default_hand() if hand is None else hand
    if not isinstance(hand, HandModel):
        raise ValueError(f"hand must be a HandModel, got {type(hand).__name__}")
    info = hand_info(hand)
    lo, hi = cfg.grid_cell_range
    fld = object_field(obj, cells=cfg.grid_cells, min_cell=lo, max_cell=hi)
    types = (grasp_type,) if grasp_type is not None else tuple(cfg.grasp_types)
    weights = None if grasp_type is not None or cfg.type_weights is None else np.asarray(cfg.type_weights, float)
    nb = info.rig.num_betas
    betas = np.clip(rng.standard_normal(nb) * cfg.shape_scale, -cfg.shape_clip * cfg.shape_scale, cfg.shape_clip * cfg.shape_scale)
    att = Attempt(info, fld, cfg, betas)
    result = None
    for attempt in range(1, cfg.max_attempts + 1):
        gt = GRASP_TYPES[types[rng.choice(len(types), p=None if weights is None else weights / weights.sum())]]
        local = np.zeros((15, 3))
        for f in FINGER_ORDER:
            local[finger_rows(f)] = angles(gt.preshape, f)
        noise = np.deg2rad(cfg.preshape_noise_deg) * rng.standard_normal((15, 2)) * [1.0, 0.5]
        local[:, :2] += noise
        local = clip_local(local)
        if not att.place(gt, local, rng):
            reason = "placement"
        else:
            att.close(gt)
            sd = fld.grid(att.hand_vertices())
            reason = _verdict(info, cfg, gt, sd, margin=0.0005)
            if reason is None:
                pose = pose_vector(info.rig, att.R, att.local)
                g = Grasp(pose=pose, shape=betas.astype(np.float32), trans=att.trans.astype(np.float32),
                          grasp_type=gt.name, side=hand.side, contact_fingers=(), penetration_mm=0.0,
                          attempts=attempt, seconds=0.0)
                # exact SDF of the stored (float32) grasp at every vertex the grid puts near the surface
                verts = grasp_vertices_np(info.rig, g)
                near = sd < cfg.contact_tol + EXACT_BAND
                sd = np.where(near, 0.0, sd)
                sd[near] = _exact_sdf(obj, verts[near])
                reason = _verdict(info, cfg, gt, sd)
                if reason is None:
                    g.contact_fingers = finger_contacts(info, sd, cfg.contact_tol)
                    g.penetration_mm = float(max(0.0, -sd.min()) * 1e3)
                    result = g
        if stats is not None:
            stats._record(gt.name, reason)
        if result is not None:
            break
    seconds = time.perf_counter() - t_start
    if stats is not None:
        stats.calls += 1
        stats.attempts += attempt
        stats.seconds.append(seconds)
        if result is not None:
            stats.grasps += 1
            stats.type_accepted[result.grasp_type] = stats.type_accepted.get(result.grasp_type, 0) + 1
    if result is not None:
        result.seconds = seconds
    return result


def _verdict(info, cfg: GraspConfig, gt: GraspType, sd: np.ndarray, margin: float = 0.0) -> str | None:
    """None when the hand's SDF ``sd`` (V,) passes the penetration and contact tests, else the reason."""
    if sd.min() < -(cfg.penetration_tol + margin):
        return "penetration"
    touching = finger_contacts(info, sd, cfg.contact_tol + margin)
    if len(touching) < cfg.min_fingers:
        return "contacts"
    if cfg.require_type_fingers and any(f not in touching for f in gt.required):
        return "required_finger"
    return None


# ----------------------------------------------------------------------------- hand-only poses
def random_hand_pose(seed: int | np.random.Generator, hand: HandModel | None = None, kind: str = "random") -> np.ndarray:
    """A hand-only pose inside the anatomical limits, global rotation zero.

    Args:
        seed: int seed or numpy Generator.
        hand: the model whose anatomical frames define the pose (default: the built-in right hand).
        kind: "random" (flexion uniform over each joint's range, abduction over the central 70 %,
            twist over the central 50 %), "relaxed" (the relaxed pose with 5 degree noise) or
            "gesture" (a named pose of :data:`hoikit.hand.NAMED_POSES` with 6 degree noise).

    Returns:
        (48,) float32 axis-angle pose (``flat_hand_mean=True``).
    """
    if kind not in HAND_POSE_KINDS:
        raise ValueError(f"kind must be one of {HAND_POSE_KINDS}, got {kind!r}")
    rng = rng_of(seed)
    hand = default_hand() if hand is None else hand
    frames = hand.joint_frames.detach().cpu().double().numpy()
    lo, hi = LIMITS_RAD[..., 0], LIMITS_RAD[..., 1]
    if kind == "random":
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        shrink = np.array([1.0, 0.7, 0.5])
        local = mid + half * shrink * rng.uniform(-1.0, 1.0, (15, 3))
    else:
        name = "relaxed" if kind == "relaxed" else sorted(NAMED_POSES)[rng.integers(len(NAMED_POSES))]
        sigma = np.deg2rad([5.0, 2.5, 1.5]) if kind == "relaxed" else np.deg2rad([6.0, 3.0, 2.0])
        local = np.deg2rad(np.asarray(NAMED_POSES[name], dtype=np.float64)) + sigma * rng.standard_normal((15, 3))
    local = clip_local(local)
    aa = np.einsum("jab,jb->ja", frames[1:], local).reshape(45)
    return np.concatenate([np.zeros(3), aa]).astype(np.float32)
