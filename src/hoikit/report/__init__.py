"""Figures and reports: matplotlib figures and self-contained HTML reports (plotly 3D, images, tables),
their machine-readable ``.parts.json`` bundles and combined pages."""

from .ablation import ablation_figure
from .curves import pck_figure
from .html import PARTS_FORMAT, PARTS_VERSION, Image, Mesh3D, Row, Section, Table, Text, png_data_uri, render_report, write_report
from .parts import combine_reports, read_parts
from .mesh_figure import FIGURE_SUFFIXES, draw_mesh, gl_turntable_figure, save_figure, turntable_figure

__all__ = [
    "FIGURE_SUFFIXES", "ablation_figure", "draw_mesh", "gl_turntable_figure", "pck_figure", "save_figure", "turntable_figure",
    "Image", "Mesh3D", "Row", "Section", "Table", "Text", "png_data_uri", "render_report", "write_report",
    "read_parts", "combine_reports", "PARTS_FORMAT", "PARTS_VERSION",
]
