"""Figures and reports (matplotlib now; HTML reports later)."""

from .curves import pck_figure
from .mesh_figure import draw_mesh, turntable_figure

__all__ = ["draw_mesh", "pck_figure", "turntable_figure"]
