"""Scenes and renders of the synthetic data engine: one :class:`HOISample` per index.

A sample is built from ``(seed, index)`` only (``numpy.random.default_rng([seed, index])``), so
any shard of a dataset can be generated anywhere, in any order, with the same bytes:

1. content: an object from a seeded pool with a synthesised grasp (:mod:`.grasp`), a hand alone
   in a random / relaxed / gesture pose, or both moving along an approach-grasp-move sequence;
2. camera(s): a hand-centred crop camera looking at the hand from a random direction (distance,
   roll, fill and centre jitter as benchmark crops have), or a calibrated ring rig;
3. appearance: skin tone, object colour or texture, lights, a procedural clutter background or a
   crop of a user image;
4. renders (:class:`hoikit.render.GLRenderer`): the HOI image, depth and instance masks, and the
   same camera with the object removed (the paired hand-only twin of Baek et al., CVPR 2020, whose silhouette also
   gives the occlusion ratio); optional depth-sensor noise (the Sensors 2026 RGB-D paper);
5. labels: 3D/2D joints, visibility (occluded when the rendered depth at the joint's pixel is
   closer than the joint by more than 30 mm, the Sensors 2026 RGB-D paper), hand/object parameters, box corners, the
   1,000-vertex object, SDF samples (:mod:`.sdf`).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np
import torch

from ...hand import HandModel
from ...hand.limits import local_to_pose, pose_to_local
from ...render.gl import GLRenderer
from ...render.scene import MeshInstance
from ..schema import HOISample
from .appearance import BackgroundFolder, depth_sensor_noise, procedural_background, random_lights, skin_colors
from .camera import crop_intrinsics_for, ring_rig, sample_view
from .config_checks import check_data_config
from .grasp import GraspConfig, random_hand_pose, synthesize_grasp
from .objects import FAMILIES, random_object
from .presets import PRESETS
from .sdf import SDFSampleConfig, sdf_samples

__all__ = ["DataConfig", "PRESETS", "preset_config", "preset_fields", "SynthSampleMaker", "transform_hand"]


@dataclass
class DataConfig:
    """Everything that decides a synthetic dataset (stored in its manifest).

    Defaults are the ``paired`` preset at the benchmarks' 256x256 crops; see :data:`PRESETS`.
    """

    preset: str = "paired"
    """Name of the preset these settings come from (recorded, not interpreted)."""
    content: str = "hoi"
    """What a scene holds: 'hoi' (a grasped object), 'hand' (a hand alone), 'object' (an object alone)."""
    image_size: int = 256
    """Square image side, pixels."""
    paired: bool = True
    """Store the hand-only twin render (rgb_hand_only, depth_hand_only, mask_hand_full)."""
    depth_noise: bool = False
    """Apply the depth-sensor model to ``depth`` (and keep ``depth_clean``)."""
    sdf: bool = True
    """Store SDF samples (sdf_points, sdf_hand, sdf_object)."""
    sdf_inside: int = 500
    """SDF points inside each surface."""
    sdf_outside: int = 500
    """SDF points outside each surface."""
    sdf_uniform: int = 500
    """SDF points uniform in the unit cube."""
    num_views: int = 1
    """Cameras per sample: 1 = a hand-centred crop camera; > 1 = a calibrated ring rig."""
    rig_radius: float = 0.55
    """Distance of the rig's cameras from the scene centre, metres."""
    world_lights: bool = True
    """Rigs (``num_views > 1``): keep the lights fixed in the world (drawn in view 0's camera frame,
    turned into every other camera's), so a surface point has the same shading from every view,
    as in a real capture. False lights every view from the same camera-frame directions, so the
    shading turns with the camera and no view-independent colour model can fit it
    (docs/experiments.md, 2026-12-14, world-fixed lights)."""
    sequence_length: int = 0
    """Frames per sequence (0: independent samples); sample i is frame i % T of sequence i // T."""
    num_objects: int = 64
    """Size of the object pool (objects repeat across samples, each with its object_id)."""
    object_seed: int = 0
    """Seed of the object pool (a held-out benchmark uses another one)."""
    families: tuple[str, ...] = FAMILIES
    """Object families the pool draws from (one name: that family alone)."""
    left_prob: float = 0.0
    """Probability of a left hand (the mirrored model)."""
    hand_poses: tuple[str, ...] = ("random", "relaxed", "gesture")
    """Kinds of hand-only poses, drawn uniformly (one name: that kind alone): "random", "relaxed",
    "gesture" (:func:`~hoikit.data.synth.grasp.random_hand_pose`) or "grasp" (the hand of a grasp
    synthesised on an object of the pool, which the scene leaves out; the poses of HOI images)."""
    distance: tuple[float, float] = (0.35, 0.7)
    """Camera-to-hand distance range of crop cameras, metres."""
    fill: tuple[float, float] = (0.55, 0.85)
    """Fraction of the crop the hand's box spans."""
    crop_shift: float = 0.05
    """Maximal shift of the hand's box centre from the crop centre, fraction of the size."""
    background_dir: str | None = None
    """Folder of background images (default: procedural clutter)."""
    occlusion_mm: float = 30.0
    """A joint is occluded when the rendered depth at its pixel is closer by more than this."""
    penetration_tol: float = 0.002
    """Largest accepted hand-object penetration of a grasp, metres."""
    max_object_tries: int = 8
    """Objects tried per sample when grasps fail before giving up."""
    max_occlusion: float = 0.85
    """Largest hidden fraction of the hand's silhouette; a crop camera that sees less of the hand is
    drawn again (up to ``view_tries`` draws in all)."""
    min_occlusion: float = 0.0
    """Smallest hidden fraction of the hand's silhouette (HOI crop cameras); a camera that sees more
    of the hand is drawn again. Raise it for a severe-occlusion benchmark (with more ``view_tries``:
    the object hides over 30 % of the hand in under one view in ten); a sample whose every draw
    misses the range keeps its last view (counted as ``occlusion_out_of_range`` in the stats)."""
    view_tries: int = 4
    """Crop-camera draws per sample for the occlusion range [min_occlusion, max_occlusion]."""

    def __post_init__(self) -> None:
        for name in ("families", "hand_poses"):  # one name: a one-element list
            if isinstance(getattr(self, name), str):
                setattr(self, name, (getattr(self, name),))
        check_data_config(self)
        self.families = tuple(self.families)
        self.hand_poses = tuple(self.hand_poses)
        self.distance, self.fill = tuple(self.distance), tuple(self.fill)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> DataConfig:
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown data config fields {unknown}; known: {sorted(names)}")
        return cls(**d)


def preset_config(name: str, **overrides) -> DataConfig:
    """The :class:`DataConfig` of a preset, with field overrides."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {list(PRESETS)}")
    return DataConfig.from_dict({"preset": name, **PRESETS[name], **overrides})


def preset_fields(cfg: DataConfig) -> list[str]:
    """Names of the fields every sample of ``cfg`` carries."""
    f = ["rgb", "depth", "K", "cam_R", "cam_t", "sample_id", "source"]
    if cfg.content != "object":
        f += ["mask_hand", "joints_2d", "joint_visible", "joints_3d", "hand_vertices", "hand_pose", "hand_shape",
              "hand_trans", "hand_side"]
    if cfg.content != "hand":
        f += ["mask_object", "object_id", "object_family", "object_R", "object_t", "object_corners", "object_vertices",
              "object_faces"]
    if cfg.paired and cfg.content == "hoi":
        f += ["rgb_hand_only", "depth_hand_only", "mask_hand_full"]
    if cfg.depth_noise:
        f += ["depth_clean"]
    if cfg.sdf and cfg.content != "object":
        f += ["sdf_points", "sdf_hand", "sdf_offset", "sdf_scale"] + (["sdf_object"] if cfg.content == "hoi" else [])
    if cfg.sequence_length:
        f += ["sequence_id", "frame_index"]
    from ..schema import FIELDS

    return [k for k in FIELDS if k in f]


def transform_hand(hand: HandModel, pose: np.ndarray, shape: np.ndarray, trans: np.ndarray, R: np.ndarray, t: np.ndarray):
    """HandModel parameters of the hand moved by the rigid motion ``x -> x @ R.T + t``.

    The model rotates about its root joint ``J0(shape)``: ``v = R_g (v0 - J0) + J0 + trans``.
    After the motion: ``R_g' = R R_g`` and ``trans' = R (J0 + trans) + t - J0``.

    Returns:
        ``(pose (48,), trans (3,))`` float64.
    """
    from ...geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle

    pose = np.asarray(pose, np.float64).copy()
    sh = torch.as_tensor(np.asarray(shape, np.float32))[None]
    with torch.no_grad():
        j0 = hand(torch.zeros(1, 48), sh).joints[0, 0].double().numpy()
    Rg = axis_angle_to_matrix(torch.as_tensor(pose[:3]))
    Rn = torch.as_tensor(R, dtype=torch.float64) @ Rg
    pose[:3] = matrix_to_axis_angle(Rn).numpy()
    return pose, R @ (j0 + np.asarray(trans, np.float64)) + t - j0


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


@dataclass
class _Content:
    """A scene in its world frame (metres)."""

    side: str | None = None
    pose: np.ndarray | None = None
    shape: np.ndarray | None = None
    trans: np.ndarray | None = None
    obj: object | None = None
    obj_R: np.ndarray = field(default_factory=lambda: np.eye(3))
    obj_t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rig_centre: np.ndarray | None = None  # fixed rig target of a sequence (else the hand's box centre)
    rig_margin: float = 0.0  # extra scene radius a sequence's motion needs, metres


class SynthSampleMaker:
    """``index -> HOISample`` for one dataset config and seed (picklable; GL opens lazily per process).

    Args:
        config: the dataset's :class:`DataConfig`.
        seed: the dataset's seed.
    """

    def __init__(self, config: DataConfig, seed: int = 0):
        self.config, self.seed = config, int(seed)
        self._gl = None
        self._hands: dict[str, HandModel] = {}
        self._objects: dict[int, object] = {}
        self._seq_cache: tuple[int, object] | None = None
        self._bg = BackgroundFolder(config.background_dir) if config.background_dir else None
        self._grasp_cfg = replace(GraspConfig(), penetration_tol=config.penetration_tol)
        self._sdf_cfg = SDFSampleConfig(config.sdf_inside, config.sdf_outside, config.sdf_uniform)
        self._stats: dict[str, float] = {}

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_gl"], d["_hands"], d["_objects"], d["_seq_cache"] = None, {}, {}, None
        return d

    # ------------------------------------------------------------------ resources
    def hand(self, side: str) -> HandModel:
        if side not in self._hands:
            self._hands[side] = HandModel(side=side)
        return self._hands[side]

    def object(self, object_id: int):
        if object_id not in self._objects:
            c = self.config
            rng = np.random.default_rng([c.object_seed, object_id, 7])
            self._objects[object_id] = random_object(rng, object_id=object_id, families=c.families)
        return self._objects[object_id]

    @property
    def gl(self) -> GLRenderer:
        if self._gl is None:
            s = self.config.image_size
            self._gl = GLRenderer(s, s)
        return self._gl

    def _stat(self, key: str, value: float) -> None:
        self._stats[key] = self._stats.get(key, 0.0) + value

    def pop_stats(self) -> dict:
        s, self._stats = self._stats, {}
        return s

    # ------------------------------------------------------------------ content
    def _grasped(self, rng: np.random.Generator) -> _Content:
        c = self.config
        side = "left" if rng.random() < c.left_prob else "right"
        t0 = time.perf_counter()
        for _ in range(c.max_object_tries):
            oid = int(rng.integers(c.num_objects))
            obj = self.object(oid)
            g = synthesize_grasp(obj, rng, hand=self.hand(side), config=self._grasp_cfg)
            self._stat("grasp_attempts", g.attempts if g is not None else self._grasp_cfg.max_attempts)
            if g is not None:
                self._stat("grasps", 1)
                self._stat("grasp_s", time.perf_counter() - t0)
                return _Content(side, g.pose.astype(np.float64), g.shape.astype(np.float64), g.trans.astype(np.float64), obj)
        raise RuntimeError(f"no acceptable grasp on {c.max_object_tries} objects; loosen penetration_tol "
                           f"({c.penetration_tol} m) or check the object families {c.families}")

    def _content(self, rng: np.random.Generator) -> _Content:
        c = self.config
        if c.content == "hoi":
            return self._grasped(rng)
        if c.content == "object":
            oid = int(rng.integers(c.num_objects))
            return _Content(obj=self.object(oid))
        # the order of the draws fixes every dataset's bytes: side, then kind; with the "grasp" kind
        # among the choices the kind comes first, and a grasp draws its own side
        grasps = "grasp" in c.hand_poses
        side = None if grasps else ("left" if rng.random() < c.left_prob else "right")
        kind = c.hand_poses[int(rng.integers(len(c.hand_poses)))]
        if kind == "grasp":  # a grasp's hand, the object left out of the scene
            g = self._grasped(rng)
            return _Content(g.side, g.pose, g.shape, g.trans)
        if side is None:
            side = "left" if rng.random() < c.left_prob else "right"
        pose = random_hand_pose(rng, self.hand(side), kind=kind).astype(np.float64)
        shape = rng.normal(0, 0.8, 10).clip(-2.5, 2.5)
        return _Content(side, pose, shape, np.zeros(3))

    def _sequence_frame(self, seq: int, frame: int) -> _Content:
        """Frame ``frame`` of sequence ``seq``: approach (40%), hold (15%), move together (45%)."""
        c = self.config
        if self._seq_cache is None or self._seq_cache[0] != seq:
            rng = np.random.default_rng([self.seed, seq, 1])
            base = self._content(rng)
            axis = rng.standard_normal(3)
            motion = dict(axis=axis / np.linalg.norm(axis), angle=rng.uniform(0.2, 0.6),
                          shift=rng.normal(0, 0.03, 3) + np.array([0, 0, 0.06]), back=rng.uniform(0.06, 0.12))
            self._seq_cache = (seq, (base, motion))
        base, m = self._seq_cache[1]
        T = max(c.sequence_length, 2)
        s = frame / (T - 1)
        centre0 = (base.obj.vertices.min(0) + base.obj.vertices.max(0)) / 2 if base.obj is not None else np.zeros(3)
        out = replace(base, rig_centre=centre0 + m["shift"] / 2, rig_margin=0.5 * float(np.linalg.norm(m["shift"])) + 0.05)
        if base.pose is None:
            return out
        hand = self.hand(base.side)
        a = _smoothstep(s / 0.4)  # approach: 0 -> 1
        if a < 1.0:
            frames = hand.joint_frames.double()
            local = pose_to_local(torch.as_tensor(base.pose)[None], frames)
            opened = local * (0.25 + 0.75 * a)
            pose = local_to_pose(opened, frames, torch.as_tensor(base.pose[:3])[None])[0].numpy()
            with torch.no_grad():
                wrist = hand(torch.as_tensor(base.pose, dtype=torch.float32)[None], torch.as_tensor(base.shape, dtype=torch.float32)[None],
                             torch.as_tensor(base.trans, dtype=torch.float32)[None]).joints[0, 0].double().numpy()
            d = wrist - (0 if base.obj is None else base.obj.vertices.mean(0))
            d = d / max(np.linalg.norm(d), 1e-9)
            out.pose, out.trans = pose, base.trans + d * m["back"] * (1 - a)
        b = _smoothstep((s - 0.55) / 0.45)  # move hand and object together
        if b > 0:
            from ...geometry.rotations import axis_angle_to_matrix

            R = axis_angle_to_matrix(torch.as_tensor(m["axis"] * m["angle"] * b)).numpy()
            centre = np.zeros(3)
            t = centre - R @ centre + m["shift"] * b
            out.pose, out.trans = transform_hand(hand, out.pose, out.shape, out.trans, R, t)
            out.obj_R, out.obj_t = R, t
        return out

    # ------------------------------------------------------------------ sample
    def __call__(self, index: int) -> HOISample:
        c = self.config
        rng = np.random.default_rng([self.seed, int(index)])
        if c.sequence_length:
            seq, frame = divmod(int(index), c.sequence_length)
            content = self._sequence_frame(seq, frame)
            scene_rng = np.random.default_rng([self.seed, seq, 2])  # appearance and rig fixed per sequence
        else:
            content = self._content(rng)
            scene_rng = rng
        return self._render(index, content, rng, scene_rng)

    def _render(self, index: int, ct: _Content, rng: np.random.Generator, scene_rng: np.random.Generator,
                tries: int | None = None) -> HOISample:
        c = self.config
        tries = c.view_tries if tries is None else tries
        S = c.image_size
        t0 = time.perf_counter()
        # geometry in the world frame
        hv = hj = None
        if ct.pose is not None:
            hand = self.hand(ct.side)
            with torch.no_grad():
                o = hand(torch.as_tensor(ct.pose, dtype=torch.float32)[None], torch.as_tensor(ct.shape, dtype=torch.float32)[None],
                         torch.as_tensor(ct.trans, dtype=torch.float32)[None])
            hv, hj = o.vertices[0].double().numpy(), o.joints[0].double().numpy()
            hf = hand.faces.numpy()
        ov = of = None
        if ct.obj is not None:
            ov = ct.obj.vertices @ ct.obj_R.T + ct.obj_t
            of = ct.obj.faces
        focus = hv if hv is not None else ov
        centre = (focus.min(0) + focus.max(0)) / 2
        # cameras
        if c.num_views == 1:
            # world = camera for single-view samples: the scene moves into the crop camera's frame
            world_R, world_t, _ = sample_view(scene_rng, centre, c.distance)
            Rs, ts = np.eye(3)[None], np.zeros((1, 3))
            fill = scene_rng.uniform(*c.fill)
            shift = scene_rng.uniform(-c.crop_shift, c.crop_shift, 2)
            Ks = crop_intrinsics_for(focus @ world_R.T + world_t, (S, S), fill, shift)[None]
        else:
            world_R, world_t = np.eye(3), np.zeros(3)
            up = scene_rng.standard_normal(3)
            target = centre if ct.rig_centre is None else ct.rig_centre
            Rs, ts = ring_rig(c.num_views, target, c.rig_radius, up=up / np.linalg.norm(up), phase=scene_rng.uniform(0, 2 * np.pi))
            extent = 0.0 if ct.obj is None else 0.5 * float(np.linalg.norm(ct.obj.vertices.max(0) - ct.obj.vertices.min(0)))
            radius = max(0.16, extent + 0.06) + ct.rig_margin
            f = 0.5 * S * c.rig_radius / radius * 0.9
            Ks = np.tile(np.array([[f, 0, (S - 1) / 2], [0, f, (S - 1) / 2], [0, 0, 1.0]]), (c.num_views, 1, 1))
        # move the world (single view: into the camera)
        pose, trans, obj_R, obj_t = ct.pose, ct.trans, ct.obj_R, ct.obj_t
        if c.num_views == 1:
            if hv is not None:
                hv, hj = hv @ world_R.T + world_t, hj @ world_R.T + world_t
                pose, trans = transform_hand(self.hand(ct.side), pose, ct.shape, trans, world_R, world_t)
            if ov is not None:
                ov = ov @ world_R.T + world_t
                obj_R, obj_t = world_R @ obj_R, world_R @ obj_t + world_t
        # appearance
        lights = random_lights(scene_rng)
        skin = skin_colors(scene_rng, hv) if hv is not None else None
        meshes, hand_mesh = [], None
        if hv is not None:
            hand_mesh = MeshInstance(hv, hf, skin, instance_id=1)
            meshes.append(hand_mesh)
        if ov is not None:
            o = ct.obj
            meshes.append(MeshInstance(ov, of, o.colors, instance_id=2, uv=o.uv, texture=o.texture))
        self._stat("scene_s", time.perf_counter() - t0)

        t1 = time.perf_counter()
        views = []
        for v in range(c.num_views):
            Rv, tv = Rs[v], ts[v]
            cam = [MeshInstance(m.vertices @ Rv.T + tv, m.faces, m.colors, m.instance_id, m.uv, m.texture) for m in meshes]
            bg = self._bg.sample(scene_rng, (S, S)) if self._bg else procedural_background(scene_rng, (S, S))
            if c.world_lights and c.num_views > 1:  # view 0's light directions, fixed in the world
                lights_v = replace(lights, directions=tuple(tuple(float(x) for x in Rv @ Rs[0].T @ np.asarray(d))
                                                            for d in lights.directions))
            else:
                lights_v = lights
            r = self.gl.render(cam, Ks[v], lights_v)
            fg = r.mask > 0
            rgb = np.where(fg[..., None], r.rgb, bg)
            view = {"rgb": rgb, "depth_clean": r.depth, "mask": r.mask, "bg": bg}
            if hand_mesh is not None and ov is not None:
                rh = self.gl.render(cam[:1], Ks[v], lights_v, rgb=c.paired)
                view["hand_full"] = rh
            views.append(view)
        self._stat("render_s", time.perf_counter() - t1)

        t2 = time.perf_counter()
        d: dict = {}

        def put(name, arrs):
            d[name] = arrs[0] if c.num_views == 1 else np.stack(arrs)

        put("rgb", [w["rgb"] for w in views])
        if c.depth_noise:
            put("depth", [depth_sensor_noise(w["depth_clean"], rng) for w in views])
            put("depth_clean", [w["depth_clean"] for w in views])
        else:
            put("depth", [w["depth_clean"] for w in views])
        put("K", [K.astype(np.float32) for K in Ks])
        put("cam_R", [R.astype(np.float32) for R in Rs])
        put("cam_t", [t.astype(np.float32) for t in ts])
        if hv is not None:
            put("mask_hand", [(w["mask"] == 1).astype(np.uint8) for w in views])
            j2, vis = [], []
            for v, w in enumerate(views):
                jc = hj @ Rs[v].T + ts[v]
                uv = jc[:, :2] / jc[:, 2:3] * Ks[v][[0, 1], [0, 1]] + Ks[v][:2, 2]
                px = np.round(uv).astype(np.int64)
                inside = (px[:, 0] >= 0) & (px[:, 0] < S) & (px[:, 1] >= 0) & (px[:, 1] < S)
                zr = np.where(inside, w["depth_clean"][px[:, 1].clip(0, S - 1), px[:, 0].clip(0, S - 1)], 0.0)
                occluded = (zr > 0) & (zr < jc[:, 2] - c.occlusion_mm / 1000.0)
                j2.append(uv.astype(np.float32))
                vis.append(inside & ~occluded)
            put("joints_2d", j2)
            put("joint_visible", vis)
            d.update(joints_3d=hj.astype(np.float32), hand_vertices=hv.astype(np.float32),
                     hand_pose=np.asarray(pose, np.float32), hand_shape=np.asarray(ct.shape, np.float32),
                     hand_trans=np.asarray(trans, np.float32), hand_side=ct.side)
        if ov is not None:
            o = ct.obj
            put("mask_object", [(w["mask"] == 2).astype(np.uint8) for w in views])
            d.update(object_id=int(o.object_id), object_family=str(o.family), object_R=obj_R.astype(np.float32),
                     object_t=np.asarray(obj_t, np.float32), object_corners=(o.corners @ obj_R.T + obj_t).astype(np.float32),
                     object_vertices=(o.vertices_1000 @ obj_R.T + obj_t).astype(np.float32),
                     object_faces=np.asarray(o.faces_1000, np.int64))
        if "hand_full" in views[0]:
            full = [(w["hand_full"].mask == 1) for w in views]
            vis_px = sum(int((w["mask"] == 1).sum()) for w in views)
            full_px = sum(int(m.sum()) for m in full)
            occlusion = 1.0 - vis_px / max(full_px, 1)
            outside = not c.min_occlusion <= occlusion <= c.max_occlusion
            if c.num_views == 1 and outside and tries > 1:
                self._stat("redrawn_views", 1)
                return self._render(index, ct, rng, scene_rng, tries - 1)
            if outside and c.num_views == 1:
                self._stat("occlusion_out_of_range", 1)
            self._stat("occlusion", occlusion)
            self._stat("occlusion_n", 1)
            if c.paired:
                put("rgb_hand_only", [np.where(m[..., None], w["hand_full"].rgb, w["bg"]) for m, w in zip(full, views)])
                put("depth_hand_only", [w["hand_full"].depth for w in views])
                put("mask_hand_full", [m.astype(np.uint8) for m in full])
        self._stat("labels_s", time.perf_counter() - t2)
        if c.sdf and hv is not None:
            t3 = time.perf_counter()
            obj_sdf = None
            if ov is not None:  # the object's cached distance tree, through its pose
                o, oR, ot = ct.obj, np.asarray(obj_R, np.float64), np.asarray(obj_t, np.float64)
                obj_sdf = lambda x: o.sdf((x - ot) @ oR)  # noqa: E731
            s = sdf_samples(rng, hv, hf, hj[0], ov, of, self._sdf_cfg, obj_sdf=obj_sdf)
            d.update(sdf_points=s.points, sdf_hand=s.sdf_hand, sdf_offset=s.offset, sdf_scale=np.array(s.scale, np.float32))
            if s.sdf_object is not None:
                d["sdf_object"] = s.sdf_object
            self._stat("sdf_s", time.perf_counter() - t3)
        d.update(sample_id=int(index), source=f"synth:{c.preset}")
        if c.sequence_length:
            d.update(sequence_id=int(index) // c.sequence_length, frame_index=int(index) % c.sequence_length)
        self._stat("samples", 1)
        return HOISample.from_dict(d)
