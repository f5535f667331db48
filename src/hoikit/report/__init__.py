"""Figures and reports (matplotlib now; HTML reports later)."""

from .curves import pck_figure
from .mesh_figure import draw_mesh, gl_turntable_figure, save_figure, turntable_figure

__all__ = ["draw_mesh", "gl_turntable_figure", "pck_figure", "save_figure", "turntable_figure"]
