"""Matplotlib figures of meshes (a software fallback until the OpenGL renderer is used).

Faces are shaded with a Lambert term and drawn back to front (painter's algorithm), which is
exact enough for a single closed mesh seen from outside.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["FIGURE_SUFFIXES", "draw_mesh", "gl_turntable_figure", "save_figure", "turntable_figure"]

_SKIN = np.array([0.93, 0.72, 0.60])


def _view_matrix(elev_deg: float, azim_deg: float) -> np.ndarray:
    """Rotation (3, 3) taking world points into a view frame (x right, y up, z towards the viewer).

    The world is hoikit's hand template frame; the default view (0, 0) looks at the back of the hand
    from +Y with the fingers pointing right.
    """
    e, a = np.deg2rad(elev_deg), np.deg2rad(azim_deg)
    # Base: view from +Y: screen x = world x, screen y = world -z, towards viewer = world y.
    base = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    Ra = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])  # about screen z... see below
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])  # turn about screen y
    Rx = np.array([[1, 0, 0], [0, np.cos(e), -np.sin(e)], [0, np.sin(e), np.cos(e)]])  # tilt about screen x
    del Ra
    return Rx @ Ry @ base


def draw_mesh(ax, vertices: np.ndarray, faces: np.ndarray, elev: float = 0.0, azim: float = 0.0,
              colors: np.ndarray | None = None, center: np.ndarray | None = None, radius: float | None = None,
              edges: bool = True) -> None:
    """Draw a shaded mesh on a 2D matplotlib axis.

    Args:
        ax: matplotlib Axes.
        vertices: (V, 3) metres.
        faces: (F, 3).
        elev, azim: view angles in degrees (0, 0 = looking at the back of the hand).
        colors: optional (F, 3) face colours in [0, 1]; skin tone otherwise.
        center, radius: framing (default: the mesh's bounding sphere).
    """
    from matplotlib.collections import PolyCollection

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    c = v.mean(0) if center is None else center
    R = _view_matrix(elev, azim)
    p = (v - c) @ R.T
    tri = p[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)
    front = n[:, 2] > 0
    light = np.array([0.35, 0.55, 0.75])
    light /= np.linalg.norm(light)
    shade = 0.30 + 0.70 * np.clip(n @ light, 0, 1)
    col = np.tile(_SKIN, (len(f), 1)) if colors is None else np.asarray(colors)[:, :3]
    col = np.clip(col * shade[:, None], 0, 1)
    order = np.argsort(tri[:, :, 2].mean(1))
    order = order[front[order]]
    pc = PolyCollection(tri[order, :, :2], facecolors=col[order],
                        edgecolors=(0, 0, 0, 0.12) if edges else "none", linewidths=0.3)
    ax.add_collection(pc)
    r = np.abs(p).max() * 1.05 if radius is None else radius
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal")
    ax.axis("off")


def turntable_figure(meshes: list[tuple[str, np.ndarray]], faces: np.ndarray, path: str | Path,
                     azims=(0, 60, 120, 180, 240, 300), elev: float = 20.0, colors=None) -> Path:
    """Grid PNG: one row per named mesh, one column per azimuth. Returns the path written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, cols = len(meshes), len(azims)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.6 * rows), squeeze=False)
    for i, (name, v) in enumerate(meshes):
        c = v.mean(0)
        r = np.linalg.norm(v - c, axis=1).max() * 1.02
        for k, az in enumerate(azims):
            draw_mesh(axes[i, k], v, faces, elev=elev, azim=az, center=c, radius=r, colors=colors)
        axes[i, 0].set_title(name, loc="left", fontsize=10)
    return save_figure(fig, path, dpi=90)


#: File suffixes :func:`save_figure` writes, each in its own format.
FIGURE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".pdf", ".svg")


def save_figure(fig, path: str | Path, dpi: int = 100) -> Path:
    """Save a matplotlib figure atomically (temporary file, then rename) in the format its suffix
    names (:data:`FIGURE_SUFFIXES`) and close it.

    Raises:
        ValueError: another suffix (nothing is written).
    """
    import matplotlib.pyplot as plt

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FIGURE_SUFFIXES:
        plt.close(fig)
        raise ValueError(f"{path}: cannot write a {path.suffix or 'suffix-less'} figure; end the name in "
                         f"{', '.join(FIGURE_SUFFIXES)}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    try:
        fig.savefig(tmp, dpi=dpi, format=suffix[1:].replace("jpg", "jpeg"))
        tmp.replace(path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return path


#: Template frame -> camera frame for the default view: the back of the hand faces the camera,
#: fingers to the right, thumb up (as :func:`draw_mesh`'s default view).
_TEMPLATE_TO_CAMERA = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def gl_turntable_figure(meshes: list[tuple[str, np.ndarray]], faces: np.ndarray, path: str | Path,
                        azims=(0, 60, 120, 180, 240, 300), elev: float = 20.0, size: int = 256,
                        color=(0.93, 0.72, 0.60)) -> Path:
    """Grid PNG rendered with the OpenGL renderer: one row per named mesh, one column per azimuth.

    Raises:
        RuntimeError: when OpenGL (EGL) cannot start; callers fall back to :func:`turntable_figure`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..render import GLRenderer, Lights, MeshInstance

    gl = GLRenderer(size, size)
    K = np.array([[size * 1.9, 0.0, (size - 1) / 2], [0.0, size * 1.9, (size - 1) / 2], [0.0, 0.0, 1.0]])
    lights = Lights(ambient=0.35, directions=((0.3, -0.5, -1.0), (-0.6, 0.2, -0.4)), intensities=(0.6, 0.25))
    rows, cols = len(meshes), len(azims)
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 2.4 * rows), squeeze=False)
    for i, (name, v) in enumerate(meshes):
        c = v.mean(0)
        r = np.linalg.norm(v - c, axis=1).max()
        for k, az in enumerate(azims):
            a, e = np.deg2rad(az), np.deg2rad(elev)
            Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
            Rx = np.array([[1, 0, 0], [0, np.cos(e), -np.sin(e)], [0, np.sin(e), np.cos(e)]])
            R = Rx @ Ry @ _TEMPLATE_TO_CAMERA
            cam = (v - c) @ R.T + np.array([0.0, 0.0, 3.4 * r])  # the hand fills most of the frame
            img = gl.render([MeshInstance(cam, faces, np.tile(color, (len(v), 1)))], K, lights=lights,
                            background=(1.0, 1.0, 1.0), depth=False, mask=False).rgb
            axes[i, k].imshow(img)
            axes[i, k].axis("off")
        axes[i, 0].set_title(name, loc="left", fontsize=10)
    gl.close()
    return save_figure(fig, path, dpi=90)
