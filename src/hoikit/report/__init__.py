"""Figures and reports (matplotlib now; HTML reports later)."""

from .mesh_figure import draw_mesh, turntable_figure

__all__ = ["draw_mesh", "turntable_figure"]
