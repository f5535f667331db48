"""Renderers: a fast OpenGL renderer (moderngl + EGL) and a differentiable soft rasteriser
(PyTorch), drawing the same scene model (:mod:`hoikit.render.scene`)."""

from .gl import GLRender, GLRenderer, projection_matrix
from .scene import Lights, MeshInstance, shade
from .soft import SoftRasterSettings, SoftRender, combine_meshes, soft_render

__all__ = [
    "GLRender", "GLRenderer", "projection_matrix",
    "Lights", "MeshInstance", "shade",
    "SoftRasterSettings", "SoftRender", "combine_meshes", "soft_render",
]
