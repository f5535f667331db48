"""Configuration of the ``da_pose`` pipeline (Baek et al., CVPR 2020) and its named presets.

Presets: ``cpu-tiny`` (64x64, a few channels: the 2-step test), ``cpu`` (128x128, a stacked-hourglass
g_FPE: the hand-only warm-up, which is also the paper's baseline estimator, about 70 minutes on two
cores), ``cpu-occlude`` (the warm-up continued with objects pasted onto half of the hand-only
images, branched from a ``cpu`` run with ``--resume CHECKPOINT --branch``), ``cpu-joint`` (the
joint phase of Sec. 3.4, branched from a ``cpu-occlude`` run), ``paper`` (256x256 and the sizes of Baek et al.'s Table 1 / Sec. 3.1:
features 128x32x32, heatmaps 21x32x32, a 3-stage CPM with 7x7 stage kernels; for a GPU).
"""

from __future__ import annotations

import math

import dataclasses
from dataclasses import dataclass

from ...nn.conv import NORMS

__all__ = ["DAPoseConfig", "MEAN_ORIENTATION"]

#: Axis-angle of the default mean global rotation: the built-in right hand (template: fingers +X,
#: back of the hand +Y, thumb -Z) turned to show its back to the camera with the fingers up the
#: image and the thumb to the left (2 pi / 3 about (-1, 1, -1) / sqrt 3).
MEAN_ORIENTATION = (-1.2091995761561452, 1.2091995761561452, -1.2091995761561452)


@dataclass
class DAPoseConfig:
    """Model, loss, schedule, refinement and data settings of Baek et al.'s domain adaptation network.

    The defaults are the ``cpu-tiny`` sizes (a forward/backward in well under a second on a CPU).
    """

    # ------------------------------------------------------------------ input
    image_size: int = 64
    """Side of the square input crop x, pixels (Baek et al.: 256); divisible by 2 ** len(fpe_widths)."""

    # ------------------------------------------------------------------ g_FPE (Sec. 3.1)
    fpe_backbone: str = "cpm"
    """g_FPE's network: "cpm" (Baek et al., Sec. 3.1: the CPM of Wei et al. 2016, stride
    2 ** len(fpe_widths)) or "hourglass" (not in the paper: a stacked hourglass of Newell et al.
    2016, stride 4, ``hg_*`` sizes; every stack's heatmaps are a stage of L_Heat)."""
    hg_channels: int = 64
    """Feature channels of the hourglass backbone (Newell et al. 2016: 256)."""
    hg_stacks: int = 2
    """Hourglasses of the hourglass backbone (Newell et al. 2016: 8)."""
    hg_depth: int = 3
    """Poolings per hourglass (Newell et al. 2016: 4); image_size must be divisible by 4 * 2 ** hg_depth."""
    fpe_widths: tuple[int, ...] = (16, 24, 32)
    """Channels of the CPM feature extractor's levels; each level halves the resolution (3 levels: 8x)."""
    fpe_convs_per_level: int = 1
    """3x3 blocks per feature-extractor level."""
    feature_channels: int = 32
    """Channels of the feature maps f (Baek et al., Table 1: 128)."""
    cpm_stages: int = 3
    """CPM stages (Baek et al., Sec. 3.1: 3); L_Heat supervises every stage."""
    cpm_channels: int = 32
    """Width of each CPM stage network."""
    cpm_depth: int = 2
    """Large-kernel blocks per refinement stage (Wei et al. 2016: 5)."""
    cpm_kernel: int = 3
    """Kernel of the refinement stages' blocks (Wei et al. 2016: 7)."""
    norm: str = "group"
    """Normalisation of every conv block: group, batch, instance or none (group: independent of the
    batch's domain mix and identical in train and eval mode)."""

    # ------------------------------------------------------------------ g_HME (Sec. 3.2)
    hme_widths: tuple[int, ...] = (32, 32)
    """Channels of the stride-2 blocks of the mesh estimator's encoder over [f, h]."""
    hme_hidden: tuple[int, ...] = (128,)
    """Hidden widths of the MLP that regresses the parameter vector p."""
    articulation: str = "axis_angle"
    """Finger articulation in p: axis_angle (15 joints x 3 = 45 entries) or pca (pca_comps
    coefficients of the hand model's pose space)."""
    pca_comps: int = 45
    """Number of PCA coefficients when articulation = pca."""
    rotation: str = "axis_angle"
    """Global rotation in p: axis_angle (3 entries, MANO's form) or 6d (6 entries, the continuous
    representation of Zhou et al., CVPR 2019; axis-angle residuals are discontinuous near pi, and
    the data engine's hands face every way: median 126 degrees from the mean orientation)."""
    mean_pose: bool = True
    """Add the hand model's mean (relaxed) finger pose, so p = 0 is a relaxed hand."""
    num_betas: int = 10
    """Shape coefficients in p (MANO: 10)."""
    mean_orientation: tuple[float, float, float] = MEAN_ORIENTATION
    """Axis-angle of the global rotation at p = 0; p's rotation is applied on top of it."""
    hand_extent_m: float = 0.18
    """Camera prior: the hand size (metres) that, at zero depth offset, spans crop_fill of the crop."""
    crop_fill: float = 0.75
    """Camera prior: fraction of the crop the hand spans at zero depth offset."""
    depth_range: float = 1.0
    """The log-depth offset is bounded to +-depth_range (tanh), so the mesh stays in front of the camera."""

    # ------------------------------------------------------------------ g_Tex, g_NR (Sec. 3.2)
    tex_widths: tuple[int, ...] = (32, 32)
    """Channels of the texture estimator's encoder over [f, h]."""
    tex_hidden: tuple[int, ...] = (64,)
    """Hidden widths of the texture estimator's MLP (output: one RGB per face)."""
    render_sigma: float = 0.5
    """Soft rasteriser edge sharpness, pixels^2 (SoftRas sigma)."""
    render_gamma: float = 1e-4
    """Soft rasteriser depth-aggregation temperature (SoftRas gamma)."""
    render_shading: bool = True
    """Shade the per-face colours with hoikit's default lights (False: flat albedo)."""
    render_geometry_grad: bool = True
    """Let the losses on x' and x'' reach the mesh m's geometry (g_HME, g_FPE) through g_NR, as
    Eq. 2 trains g_HME with L_Img. False renders detached vertices: those losses then train the
    texture, the x' / x'' branches and the features behind them, but no longer bend the pose of m
    (with an untrained texture the L1 of x' rewards a small, curled render)."""

    w_silhouette: float = 0.0
    """Weight of a silhouette term on the mesh m of x in the joint phase (0: off, Baek et al.'s Eq. 2).
    Not one of the paper's losses: its weak supervision by segmentation masks made explicit on the
    geometry. Per sample, the soft IoU loss ``1 - sum(a t) / sum(a + t - a t)`` (Kato et al., CVPR
    2018) between m's soft silhouette a and the hand's full mask t (hand-only: s_Hand; paired: the
    twin's mask_hand_full, which the object does not cut), and for HOI samples, which have no hand
    mask, the share of a outside s_HOI. It bends the pose whatever ``render_geometry_grad`` says."""
    silhouette_downsample: int = 2
    """The silhouette term renders at image_size / this (the masks are area-averaged to match)."""
    w_twin: float = 0.0
    """Weight of the twin term in the joint phase (0: off). Not one of the paper's losses: a paired
    sample's HOI image x and its hand-only twin x_* show the same hand from the same camera, so the
    model's own prediction on x_* (g_FPE's heatmaps and g_MR's joints, no gradient) labels x:
    L_Heat of every CPM stage and L_Pos of the mesh of x against them, with their weights
    (``w_heat``, ``w_pos3d``, ``w_pos2d``), times this. No pose label of an HOI image is used; the
    twin is D_Paired's (Table 2), which the paper uses for L_Img only."""
    w_pose_prior: float = 0.0
    """Weight of an L2 prior on g_HME's finger articulation (0: off), on every sample a pass runs
    (the warm-up runs the labelled ones only) and on the meshes of x and x': the mean square of its
    entries (radians^2 about the mean pose for axis_angle; PCA coefficients for pca). Not one of the
    paper's losses; the usual regulariser of MANO-parameter regression (Boukhayma et al., CVPR 2019;
    Hasson et al., CVPR 2019). Eq. 4 labels only the 21 joints, so without a prior nothing keeps the
    articulation and shape near a hand: the ``cpu`` preset trained without them predicted
    articulations of 2.6 rad^2 mean square (the data's: 0.07) and shape coefficients of 26 (the
    data's: 1) (docs/experiments.md, 2026-12-24, "The meshes were not hands: a parameter prior")."""
    w_shape_prior: float = 0.0
    """Weight of an L2 prior on g_HME's shape coefficients beta in every pass (0: off): the mean of
    beta^2 (the data engine draws beta ~ N(0, 1)). See ``w_pose_prior``."""

    # ------------------------------------------------------------------ g_GAN, d1, d2 (Sec. 3.3-3.4)
    gan_base: int = 16
    """Channels after the generator's first block."""
    gan_down: int = 1
    """Stride-2 blocks of the generator's encoder (below the 1/8 input maps)."""
    gan_residual: int = 1
    """Residual blocks at the generator's bottleneck."""
    disc_base: int = 16
    """Channels of the discriminators' first layer."""
    disc_layers: int = 3
    """Stride-2 layers of the PatchGAN discriminators d1 and d2."""

    # ------------------------------------------------------------------ losses (Eq. 1-5)
    heatmap_sigma: float = 1.0
    """Standard deviation of the Gaussian target heatmaps h_GT, heatmap cells."""
    w_heat: float = 1.0
    """Weight of L_Heat (Eq. 1; per stage and image: mean over joints of the summed squared error)."""
    w_pos3d: float = 1.0
    """Weight of the 3D part of L_Pos (Eq. 4; squared joint error in cm^2, mean over joints)."""
    w_pos2d: float = 1.0
    """Weight of the 2D part of L_Pos (squared reprojection error in percent of the crop, mean over joints / 100)."""
    pos3d_root_relative: bool = False
    """Compare root-relative joints in the 3D term (Eq. 4 compares absolute camera-frame joints)."""
    w_pos3d_aligned: float = 0.0
    """Weight of a rigidly aligned 3D joint term (not in the paper; 0: off): the squared joint error
    in cm^2, mean over joints, after the rotation and translation that best map the predicted joints
    onto the label (Kabsch, solved without gradient), for the meshes of x and x' on labelled samples
    (:func:`~hoikit.pipelines.da_pose.losses.aligned_pose_loss`). Eq. 4 compares camera-frame
    joints, so while the global rotation is wrong its gradient bends the fingers to make up for it;
    this term asks only for the articulation. Measured on the hand-only estimator (cpu preset with
    the prior, 4000 steps; docs/experiments.md, 2026-12-24, "a rigidly aligned 3D term"): at 0.05
    the hand-only test images score 14.5 mm after Procrustes (29.2 without it) and 8 mm less
    root-relative error, but under severe occlusion the global rotation breaks (+27 mm
    root-relative). On the stacked-hourglass estimator, whose rotations are good, it is what makes
    the fingers informative: the ``cpu-occlude`` and ``cpu-joint`` presets use 0.05
    (docs/experiments.md, 2026-12-25, "Articulation from the aligned term")."""
    w_img_adv: float = 0.1
    """Weight of the adversarial terms of L_Img (Eq. 2) for the generator side."""
    w_img_l1: float = 5.0
    """Weight of the L1 terms of L_Img (Eq. 2; mean absolute pixel error)."""
    w_d: float = 1.0
    """Weight of L_d (Eq. 3) for the discriminators."""
    adv_loss: str = "nonsaturating"
    """Generator adversarial objective: nonsaturating (-log d(x''), Goodfellow et al. 2014's
    practical form) or minimax (log(1 - d(x'')), Eq. 2 as printed)."""
    d2_on_generated: bool = False
    """Also show x'' to d2 as a negative (Sec. 3.4's text says generated images are fakes "in both
    tasks"; Eq. 3 uses x'' for d1 only, the default)."""
    use_hoi_pose_labels: bool = False
    """The "+ HOI 3D annot." configuration (Table 3): use pose labels of HOI and paired samples too
    (by default only hand-only samples supervise L_Heat and L_Pos)."""

    # ------------------------------------------------------------------ schedule (Sec. 3.4)
    pretrain_steps: int = 1
    """Steps of the warm-up of g_FPE and g_HME on L_Heat + L_Pos (of x only) before joint training
    (the paper: 30 epochs); 0 skips it."""
    gen_lr: float = 0.0
    """Learning rate of the generator side (0: the trainer's lr)."""
    disc_lr: float = 0.0
    """Learning rate of the discriminators (0: the trainer's lr)."""

    # ------------------------------------------------------------------ test-time refinement (Eq. 6)
    refine_steps: int = 50
    """Steepest-descent iterations T of Eq. 6 (the paper: 50)."""
    refine_gamma: float = 0.01
    """Step size gamma of Eq. 6 (the paper: 0.01), on 2D joints in units of the crop side."""
    refine_depth: bool = True
    """Let Eq. 6 move every entry of p (True, the paper). False holds the camera's log-depth offset
    at p(0)'s: a 2D energy barely constrains depth, and with a wrong hand shape the descent trades
    depth for a better 2D fit (the weights of 2026-12-14, 300 severe-occlusion images: p(T) - p(0)
    +6.1 mm absolute error with it, +0.4 mm with it held; root-relative -0.7 mm either way;
    docs/experiments.md, 2026-12-15, "Eq. 6 with the camera depth held")."""
    refine_optimizer: str = "gd"
    """"gd": Eq. 6's steepest descent (the paper). "adam": Adam on the same energy, ``refine_gamma``
    its learning rate (not in the paper; the ``"adam"`` recipe of :data:`REFINEMENTS`, T = 100,
    gamma = 0.02, confidence weights, the depth held, lowers the shipped model's root-relative error
    on held-out HOI images by 10.5 mm, Eq. 6 by 1.6; docs/experiments.md, 2026-12-24, "A test-time
    refinement that reaches the heatmaps")."""
    refine_prox: float = 1e-3
    """Weight of ``|p - p(0)|^2`` added to the energy under ``refine_optimizer = "lm"`` (chosen on the
    96 + 96 validation images from 1e-3, 1e-2 and 0.1; docs/benchmarks.md, da_pose refinement)."""
    refine_prox_articulation: float | None = None
    """Weight of that proximal term on p's finger articulation and shape entries under ``"lm"``
    (None: ``refine_prox``; not in the paper). Heatmap peaks of occluded joints are coarse, and a
    2D fit of the fingers to them undoes what a network trained with ``w_pos3d_aligned`` learnt
    about articulation; a stronger pull towards p(0) there lets the refinement turn and place the
    hand and keep the network's fingers (the ``lm-fingers`` recipe of :data:`REFINEMENTS`)."""
    refine_confidence: bool = False
    """Weight each joint of Eq. 6's energy by its heatmap peak value, normalised to mean 1 per
    sample (:func:`~hoikit.pipelines.da_pose.refine.refine_weights`; not in the paper: Eq. 6 has
    unit weights)."""
    refine_starts: int = 1
    """Starts of the refinement (1: from p(0) alone, the paper). With n > 1, p(0)'s global rotation
    is also turned by the first n - 1 non-identity rotations of the cube
    (:func:`hoikit.geometry.cube_rotations`; camera frame, about the anchor joint), every start is
    refined alike and the one of least final energy is kept (not in the paper: a 2D energy cannot
    undo a wrong initial rotation, and the estimators' rotations are off by 40-100 degrees). Measured
    on the shipped model with the ``adam`` recipe (docs/experiments.md, 2026-12-24, ``adam24``), 24
    starts lower the Procrustes error on every test set (-1.5 to -3.4 mm) but not the root-relative
    error (held-out HOI -2.0, hand-only -2.7, both within their intervals; severe occlusion +5.9
    worse), at 2.8-3.3 times the evaluation time: not a preset's default."""
    eval_refine: bool = True
    """Evaluate with the refinement (the metrics without it are reported as well)."""

    # ------------------------------------------------------------------ data
    balanced_batches: bool = False
    """Pair every hand-only (labelled) training sample with one HOI or paired (weakly labelled) sample:
    a training item is the pair, so a batch of B items holds B labelled and B weak samples and the
    labelled stream is the one a hand-only estimator trained with batch B sees (the warm-up drops
    the weak half). False: the domains are concatenated and shuffled together, so a batch's share
    of labelled samples is D_Hand's share of the data. See :class:`~hoikit.pipelines.da_pose.data.BalancedDomains`."""
    train_data: str = "random:16"
    """Training set: a dataset folder read with hoikit.data.HOIDataset, or random:N for N synthetic
    samples rendered on the fly (smoke runs and tests)."""
    eval_data: str = ""
    """Evaluation set, same forms as train_data (empty: no evaluation)."""
    data_seed: int = 0
    """Seed of random:N data."""
    occluder_prob: float = 0.0
    """Share of the labelled hand-only training images that get an object pasted near the hand
    (:mod:`~hoikit.pipelines.da_pose.occluders`; not in the paper); 0: none."""
    occluder_data: str = ""
    """The folder the pasted objects are cut from: a ``hoi`` or ``paired`` folder, whose object
    masks (weak labels) are read, never its joints. Needed when ``occluder_prob > 0``."""
    occluder_scale: tuple[float, float] = (0.7, 1.3)
    """Range of the pasted objects' scale factor (1: the size they had in their HOI image)."""

    def __post_init__(self) -> None:
        if self.fpe_backbone not in FPE_BACKBONES:
            raise ValueError(f"fpe_backbone must be one of {FPE_BACKBONES} ('cpm': Baek et al.), got {self.fpe_backbone!r}")
        if self.fpe_backbone == "hourglass":
            if self.hg_channels < 8 or self.hg_stacks < 1 or self.hg_depth < 1:
                raise ValueError(f"need hg_channels >= 8, hg_stacks >= 1 and hg_depth >= 1, got "
                                 f"{self.hg_channels}, {self.hg_stacks}, {self.hg_depth}")
            m = 4 * 2 ** self.hg_depth
            if self.image_size < m or self.image_size % m:
                raise ValueError(f"image_size must be a positive multiple of 4 * 2 ** hg_depth = {m} for the hourglass "
                                 f"backbone, got {self.image_size}")
        else:
            ds = 2 ** len(self.fpe_widths)
            if not self.fpe_widths or self.image_size < ds or self.image_size % ds:
                raise ValueError(f"image_size must be a positive multiple of 2 ** len(fpe_widths) = {ds}, got {self.image_size}")
        if self.norm not in NORMS:
            raise ValueError(f"norm must be one of {NORMS}, got {self.norm!r}")
        if self.rotation not in ("axis_angle", "6d"):
            raise ValueError(f"rotation must be 'axis_angle' or '6d', got {self.rotation!r}")
        if self.articulation not in ("axis_angle", "pca"):
            raise ValueError(f"articulation must be 'axis_angle' or 'pca', got {self.articulation!r}")
        if not 1 <= self.pca_comps <= 45 or not 0 <= self.num_betas <= 10:
            raise ValueError(f"need 1 <= pca_comps <= 45 and 0 <= num_betas <= 10, got {self.pca_comps}, {self.num_betas}")
        if self.adv_loss not in ("nonsaturating", "minimax"):
            raise ValueError(f"adv_loss must be 'nonsaturating' or 'minimax', got {self.adv_loss!r}")
        if self.cpm_stages < 1 or self.cpm_kernel % 2 == 0:
            raise ValueError(f"need cpm_stages >= 1 and an odd cpm_kernel, got {self.cpm_stages}, {self.cpm_kernel}")
        if self.w_silhouette < 0 or self.silhouette_downsample < 1 or self.image_size % self.silhouette_downsample:
            raise ValueError(f"need w_silhouette >= 0 and a silhouette_downsample >= 1 that divides image_size "
                             f"{self.image_size}, got {self.w_silhouette}, {self.silhouette_downsample}")
        if self.w_twin < 0:
            raise ValueError(f"w_twin must be >= 0, got {self.w_twin}")
        for name in ("w_pose_prior", "w_shape_prior", "w_pos3d_aligned"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.refine_optimizer not in REFINE_OPTIMIZERS:
            raise ValueError(f"refine_optimizer must be one of {REFINE_OPTIMIZERS} ('gd': Eq. 6), got {self.refine_optimizer!r}")
        if not (math.isfinite(self.refine_prox) and self.refine_prox >= 0):
            raise ValueError(f"refine_prox must be a finite number >= 0, got {self.refine_prox!r}")
        pa = self.refine_prox_articulation
        if pa is not None and not (isinstance(pa, (int, float)) and math.isfinite(pa) and pa >= 0):
            raise ValueError(f"refine_prox_articulation must be None or a finite number >= 0, got {pa!r}")
        if not 1 <= self.refine_starts <= 24:
            raise ValueError(f"refine_starts must be in 1..24 (the rotations of the cube), got {self.refine_starts}")
        for name in ("pretrain_steps", "refine_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("heatmap_sigma", "hand_extent_m", "crop_fill", "render_sigma", "render_gamma", "depth_range"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.occluder_prob <= 1:
            raise ValueError(f"occluder_prob must be in [0, 1], got {self.occluder_prob}")
        if len(self.occluder_scale) != 2 or not 0 < self.occluder_scale[0] <= self.occluder_scale[1]:
            raise ValueError(f"occluder_scale must be (lo, hi) with 0 < lo <= hi, got {self.occluder_scale}")
        if len(self.mean_orientation) != 3:
            raise ValueError(f"mean_orientation must be 3 numbers (axis-angle), got {self.mean_orientation}")

    @property
    def downsample(self) -> int:
        """Stride of f and h relative to the image (Baek et al.: 8; the hourglass backbone: 4)."""
        return 4 if self.fpe_backbone == "hourglass" else 2 ** len(self.fpe_widths)

    @property
    def map_size(self) -> int:
        """Side of f and h (Baek et al.: 32)."""
        return self.image_size // self.downsample

    def replace(self, **changes) -> "DAPoseConfig":
        return dataclasses.replace(self, **changes)


#: L_Pos weights of the trained presets. Eq. 5 adds its terms with unit weights, but our L_Pos is in
#: cm^2 (3D) and percent^2 of the crop (2D), ~100x L_Heat: with unit weights its gradient swamps
#: the heatmaps' in the shared g_FPE trunk and L_Heat does not fall at all (measured on the cpu
#: preset, 300 warm-up steps on D_Hand: L_Heat 8.65 -> 8.4 with unit weights, -> 7.07 with these,
#: while the joint error falls 118 -> 85 mm; -> 6.71 with no L_Pos).
_POS_BALANCE = dict(w_pos3d=0.01, w_pos2d=0.1)
#: The parameter prior of the trained presets (``w_pose_prior``, ``w_shape_prior``). Measured on the
#: hand-only estimator (cpu preset, 4000 steps; docs/experiments.md, 2026-12-24): without it
#: p's articulation / shape mean squares are 2.5 / 28 (meshes that are no hands); with these 0.29 /
#: 0.94 (the data's: 0.07 / 1) and Procrustes-aligned error -1.4 mm, at +2.2 mm root-relative;
#: ten times these (0.02 / 0.1) nearly freezes the mean hand and loses 29 mm root-relative under
#: severe occlusion.
_PRIOR = dict(w_pose_prior=0.1, w_shape_prior=0.01)


#: The twin term of the ``cpu`` preset (docs/experiments.md, 2026-12-24, "The prior runs to step
#: 4000": at step 4000, against the same run without it, severe-occlusion root-relative error
#: -5.3 mm, mild -1.2, hand-only level; in three pairs of runs, two of them without the prior, its
#: gain under severe occlusion replicated).
_TWIN = dict(w_twin=1.0)

#: g_FPE networks: "cpm" is Baek et al.'s (Sec. 3.1), "hourglass" a stacked hourglass (Newell et al. 2016).
FPE_BACKBONES = ("cpm", "hourglass")

#: Optimisers of the test-time refinement: "gd" is Eq. 6's steepest descent, "adam" the same energy
#: under Adam, "lm" under Levenberg-Marquardt (``refine_steps`` iterations; ``refine_gamma`` unused).
REFINE_OPTIMIZERS = ("gd", "adam", "lm")

#: Named test-time refinements (``DAPoseConfig`` fields; ``hoikit eval|predict da-pose --refinement``):
#: "eq6" is the paper's (Sec. 3.5: steepest descent, T = 50, gamma = 0.01, unit weights, every entry
#: of p moves); "adam" is ours, the ``cpu`` preset's (not in the paper; chosen on 96 + 96 validation
#: images, never the test sets; on the held-out HOI test set it lowers the shipped model's
#: root-relative error by 10.5 mm where Eq. 6 lowers it by 1.6: docs/experiments.md, 2026-12-24);
#: "adam24" is "adam" from 24 starting rotations (``refine_starts``; docs/experiments.md,
#: 2026-12-24: better Procrustes error, worse root-relative error under severe occlusion; no preset
#: uses it). Every recipe sets the same fields, so one replaces another whole.
_PROX = dict(refine_prox=1e-3, refine_prox_articulation=None)
REFINEMENTS = {
    "eq6": dict(refine_optimizer="gd", refine_steps=50, refine_gamma=0.01, refine_confidence=False, refine_depth=True,
                refine_starts=1, **_PROX),
    "adam": dict(refine_optimizer="adam", refine_steps=100, refine_gamma=0.02, refine_confidence=True,
                 refine_depth=False, refine_starts=1, **_PROX),
}
REFINEMENTS["adam24"] = dict(REFINEMENTS["adam"], refine_starts=24)
#: "lm": the "adam" recipe's energy (confidence weights, the depth held) under Levenberg-Marquardt.
REFINEMENTS["lm"] = dict(REFINEMENTS["adam"], refine_optimizer="lm", refine_steps=8)
#: "lm-fingers": "lm" with the articulation and shape pulled towards p(0) a hundred times harder
#: (``refine_prox_articulation``), for networks trained with ``w_pos3d_aligned``: the ``cpu-occlude``
#: and ``cpu-joint`` presets' (0.1 chosen on the validation sets from 1e-3 (plain "lm"), 0.01, 0.03,
#: 0.1, 0.3, 1 and a full hold; docs/experiments.md, 2026-12-25, "Articulation from the aligned term").
REFINEMENTS["lm-fingers"] = dict(REFINEMENTS["lm"], refine_prox_articulation=0.1)


def _cpu_tiny() -> DAPoseConfig:
    # the trained presets' losses and refinement, so the 2-step test runs them all
    return DAPoseConfig(**_PRIOR, **_TWIN, **REFINEMENTS["adam"])


def _cpu() -> DAPoseConfig:
    # g_FPE a stacked hourglass at stride 4, trained first as the hand-only estimator on 30k
    # generated hand-only images (16000 steps of batch 16; docs/experiments.md, 2026-12-25): at the
    # same images seen it matches the CPM of 2026-12-24, and at 256k images it halves its errors;
    # then come the ``cpu-occlude`` and ``cpu-joint`` presets, each branched from the run before.
    # The CPM fields below are
    # unused with the hourglass (kept so ``fpe_backbone=cpm`` gives the 2026-12-24 network).
    # balanced batches in the joint phase: the labelled stream is the one a hand-only estimator of
    # the same batch sees; render_geometry_grad=False: better at equal steps on held-out HOI and
    # hand-only images (2026-12-14); the parameter prior keeps the meshes hands (2026-12-24); the
    # twin term (not in the paper, so not in the paper preset) is better under occlusion
    # (2026-12-24); the Adam refinement (not in the paper either) lowers root-relative errors (2026-12-24)
    return DAPoseConfig(
        image_size=128, fpe_backbone="hourglass", hg_channels=64, hg_stacks=2, hg_depth=3,
        fpe_widths=(24, 48, 64), fpe_convs_per_level=1, feature_channels=64, cpm_channels=48,
        cpm_depth=3, cpm_kernel=5, hme_widths=(64, 96), hme_hidden=(256,), tex_widths=(48, 64), tex_hidden=(128,),
        gan_base=32, gan_down=1, gan_residual=2, disc_base=24, disc_layers=3, heatmap_sigma=1.0,
        pretrain_steps=CPU_STEPS, disc_lr=2e-4, train_data="", eval_data="", balanced_batches=False,
        render_geometry_grad=False, **_POS_BALANCE, **_PRIOR, **_TWIN, **REFINEMENTS["adam"],
    )


#: Steps of the ``cpu`` preset (the hand-only warm-up) and the step the ``cpu-occlude`` preset,
#: branched from its end, stops at (still hand-only: the warm-up phase lasts until then).
CPU_STEPS, CPU_OCCLUDE_STEPS = 16000, 20000


def _cpu_occlude() -> DAPoseConfig:
    # the second stage of the cpu recipe: the warm-up continued on hand-only images with objects of
    # pipeline.occluder_data pasted onto half of them (docs/experiments.md, 2026-12-25, "Occluders
    # and grasp poses"), the warm-up phase extended to its end; with the rigidly aligned 3D term,
    # which makes the articulation informative, and the refinement that keeps it (2026-12-25,
    # "Articulation from the aligned term")
    return _cpu().replace(pretrain_steps=CPU_OCCLUDE_STEPS, occluder_prob=0.5, w_pos3d_aligned=0.05,
                          **REFINEMENTS["lm-fingers"])


def _cpu_joint() -> DAPoseConfig:
    # the joint phase of the cpu recipe (Sec. 3.4): every loss of Eq. 5 plus the twin term, on
    # balanced batches of hand-only and HOI / paired samples, after the cpu-occlude preset's steps;
    # the occluders stay on (an occluded hand-only image's L_Img target is its clean original)
    return _cpu_occlude().replace(balanced_batches=True)


def _paper() -> DAPoseConfig:
    return DAPoseConfig(
        image_size=256, fpe_widths=(64, 128, 256), fpe_convs_per_level=2, feature_channels=128, cpm_stages=3,
        cpm_channels=128, cpm_depth=5, cpm_kernel=7, hme_widths=(256, 256), hme_hidden=(1024, 512),
        tex_widths=(128, 256), tex_hidden=(512,), gan_base=64, gan_down=2, gan_residual=6, disc_base=64,
        disc_layers=3, heatmap_sigma=1.0, pretrain_steps=20000, train_data="", eval_data="", **_POS_BALANCE, **_PRIOR,
    )


# The model configs of the named presets; the one public table is :data:`hoikit.pipelines.da_pose.PRESETS`
# (the trainer fields, with this config as ``pipeline``).
_MODEL_PRESETS = {"cpu-tiny": _cpu_tiny, "cpu": _cpu, "cpu-occlude": _cpu_occlude, "cpu-joint": _cpu_joint, "paper": _paper}
