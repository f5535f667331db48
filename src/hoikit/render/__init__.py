"""Renderers: a differentiable soft rasteriser (PyTorch) and a fast OpenGL renderer, one scene model."""

from .scene import Lights, MeshInstance, shade
from .soft import SoftRasterSettings, SoftRender, combine_meshes, soft_render

__all__ = ["Lights", "MeshInstance", "shade", "SoftRasterSettings", "SoftRender", "combine_meshes", "soft_render"]
