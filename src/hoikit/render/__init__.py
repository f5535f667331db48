"""Renderers: a fast OpenGL renderer (moderngl + EGL) and a differentiable soft rasteriser
(PyTorch), drawing the same scene model (:mod:`hoikit.render.scene`); and volume rendering of SDF
and density fields along rays (:mod:`hoikit.render.volume`, NeuS / NeRF); 2D hand skeletons over
images (:mod:`hoikit.render.skeleton`)."""

from .gl import GLRender, GLRenderer, projection_matrix
from .scene import Lights, MeshInstance, shade
from .skeleton import BONES, FINGER_COLORS, draw_skeleton, draw_skeleton_on, to_uint8
from .soft import SoftRasterSettings, SoftRender, combine_meshes, soft_render
from .volume import (
    VolumeRenderOutput, camera_rays, composite, density_alpha, neus_alpha, ray_aabb, render_density_fields,
    render_sdf_fields, sample_pdf,
)

__all__ = [
    "GLRender", "GLRenderer", "projection_matrix",
    "Lights", "MeshInstance", "shade",
    "BONES", "FINGER_COLORS", "draw_skeleton", "draw_skeleton_on", "to_uint8",
    "SoftRasterSettings", "SoftRender", "combine_meshes", "soft_render",
    "VolumeRenderOutput", "camera_rays", "composite", "density_alpha", "neus_alpha", "ray_aabb", "render_density_fields",
    "render_sdf_fields", "sample_pdf",
]
