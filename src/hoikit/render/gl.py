"""Fast, non-differentiable OpenGL renderer: moderngl on a headless EGL context (Mesa llvmpipe on a CPU).

Implements the scene description and shading model of :mod:`hoikit.render.scene` exactly:
OpenCV camera frame, pinhole intrinsics ``K``, pixel (column i, row j) sampled at its centre
``(u, v) = (i, j)``, perspective-correct interpolation of per-vertex colours and area-weighted
vertex normals (re-normalised per pixel), :func:`hoikit.render.scene.shade` in GLSL.

Every output is written by one draw into an offscreen framebuffer: RGBA8 colour, R32F camera z
(exact metric depth, no depth-buffer linearisation), R32I instance id, optionally RGBA32F
normals, plus a 24-bit depth renderbuffer used only for the z-test.

Pixel mapping. GL rasterises window pixel (x, y) at ``(x + 0.5, y + 0.5)``. The projection maps
an OpenCV pixel position ``(u, v)`` to window position ``(u + 0.5, v + 0.5)``, so GL's sample of
window pixel (i, j) is the OpenCV pixel centre (i, j). The window's bottom row y = 0 holds image
row 0, so ``glReadPixels`` (which returns rows bottom-up) hands back the image top-down with no
flip; only the triangles' screen winding is mirrored, which does not matter (no culling).
"""

from __future__ import annotations

import ctypes.util
import glob
import os
from dataclasses import dataclass

import numpy as np
import torch

from .scene import DEFAULT_GREY, Lights, MeshInstance, texture_array

__all__ = ["GLRenderer", "GLRender", "projection_matrix", "APT_LINE", "DEFAULT_GREY", "MAX_LIGHTS"]

#: Debian/Ubuntu packages that provide headless EGL with Mesa's software (llvmpipe) driver.
APT_LINE = "apt-get install -y libegl1 libgl1-mesa-dri libegl-mesa0"
#: Largest number of directional lights the shader takes.
MAX_LIGHTS = 16

_VERTEX_SHADER = """
#version 330
uniform mat4 u_proj;
in vec3 in_pos;
in vec3 in_normal;
in vec3 in_color;
in vec2 in_uv;
in int in_id;
out vec3 v_normal;
out vec3 v_color;
out vec2 v_uv;
out float v_z;
flat out int v_id;
void main() {
    gl_Position = u_proj * vec4(in_pos, 1.0);
    v_normal = in_normal;
    v_color = in_color;
    v_uv = in_uv;
    v_z = in_pos.z;
    v_id = in_id;
}
"""

_FRAGMENT_SHADER = f"""
#version 330
uniform float u_ambient;
uniform int u_nlights;
uniform vec3 u_dirs[{MAX_LIGHTS}];
uniform float u_intens[{MAX_LIGHTS}];
uniform int u_textured;
uniform sampler2D u_tex;
in vec3 v_normal;
in vec3 v_color;
in vec2 v_uv;
in float v_z;
flat in int v_id;
layout(location = 0) out vec4 f_color;
layout(location = 1) out float f_z;
layout(location = 2) out int f_id;
layout(location = 3) out vec4 f_normal;
void main() {{
    float len = length(v_normal);
    vec3 n = len > 1e-20 ? v_normal / len : vec3(0.0);
    float lam = 0.0;
    for (int i = 0; i < u_nlights; ++i) lam += u_intens[i] * max(0.0, dot(n, u_dirs[i]));
    // Texture rows are uploaded top row first, so t = v (scene.py's UV convention) needs no flip.
    vec3 albedo = u_textured != 0 ? texture(u_tex, v_uv).rgb : v_color;
    f_color = vec4(clamp(albedo * (u_ambient + lam), 0.0, 1.0), 1.0);
    f_z = v_z;
    f_id = v_id;
    f_normal = vec4(n, 0.0);
}}
"""


@dataclass
class GLRender:
    """Result of :meth:`GLRenderer.render` (numpy arrays; an output not asked for is None).

    Attributes:
        rgb: (H, W, 3) uint8 shaded colour, ``background`` where empty.
        depth: (H, W) float32 camera-frame z of the nearest surface, metres, 0 where empty.
        mask: (H, W) int32 instance id of the nearest surface, 0 where empty.
        normals: (H, W, 3) float32 unit shading normal, camera frame, 0 where empty.
    """

    rgb: np.ndarray | None
    depth: np.ndarray | None
    mask: np.ndarray | None
    normals: np.ndarray | None = None


def projection_matrix(K: np.ndarray, width: int, height: int, znear: float, zfar: float) -> np.ndarray:
    """GL clip-space matrix of an OpenCV pinhole camera (see the module docstring for the mapping).

    ``P @ (x, y, z, 1)`` has ``w = z``; after the divide, ``x_ndc = 2 (u + 0.5) / W - 1`` and
    ``y_ndc = 2 (v + 0.5) / H - 1`` with ``u = (fx x + s y) / z + cx``, ``v = fy y / z + cy``;
    ``z_ndc`` runs from -1 at ``znear`` to 1 at ``zfar``.

    Args:
        K: (3, 3) intrinsics ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
        width, height: image size, pixels.
        znear, zfar: clip distances along z, metres.

    Returns:
        (4, 4) float64 matrix acting on column vectors.
    """
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    return np.array([
        [2.0 * fx / width, 2.0 * s / width, 2.0 * (cx + 0.5) / width - 1.0, 0.0],
        [0.0, 2.0 * fy / height, 2.0 * (cy + 0.5) / height - 1.0, 0.0],
        [0.0, 0.0, (zfar + znear) / (zfar - znear), -2.0 * zfar * znear / (zfar - znear)],
        [0.0, 0.0, 1.0, 0.0],
    ])


def _to_numpy(x, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x)
    except Exception as e:  # noqa: BLE001 - report any conversion failure as a ValueError
        raise ValueError(f"{name} must be array-like, got {type(x).__name__}") from e


def _check_K(K) -> np.ndarray:
    K = _to_numpy(K, "K").astype(np.float64)
    if K.shape == (1, 3, 3):
        K = K[0]
    if K.shape != (3, 3):
        raise ValueError(f"K must have shape (3, 3) (or (1, 3, 3)), got {K.shape}")
    if not np.isfinite(K).all():
        raise ValueError("K contains NaN or inf")
    if K[1, 0] != 0 or tuple(K[2]) != (0.0, 0.0, 1.0) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {K.tolist()}")
    return K


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """:func:`hoikit.geometry.mesh.vertex_normals` in numpy (float64; no torch dispatch per draw)."""
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = np.zeros_like(v)
    for i in range(3):
        np.add.at(out, f[:, i], n)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-20)


def _mesh_arrays(mesh: MeshInstance, k: int) -> np.ndarray:
    """Validate one mesh and expand it to (3F, 12) float32 rows: position, normal, albedo, uv, id bits."""
    if not isinstance(mesh, MeshInstance):
        raise ValueError(f"meshes[{k}] must be a MeshInstance, got {type(mesh).__name__}")
    v = _to_numpy(mesh.vertices, f"meshes[{k}].vertices").astype(np.float64)
    f = _to_numpy(mesh.faces, f"meshes[{k}].faces")
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"meshes[{k}].vertices must have shape (V, 3), got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"meshes[{k}].vertices contain NaN or inf")
    if f.ndim != 2 or f.shape[1] != 3 or (f.size and not np.issubdtype(f.dtype, np.integer)):
        raise ValueError(f"meshes[{k}].faces must be an integer array of shape (F, 3), got {f.shape} {f.dtype}")
    f = f.astype(np.int64)
    V, F = len(v), len(f)
    if F and (f.min() < 0 or f.max() >= V):
        raise ValueError(f"meshes[{k}].faces index vertices in [{f.min()}, {f.max()}], expected [0, {V})")
    iid = k + 1 if mesh.instance_id is None else mesh.instance_id
    if not isinstance(iid, (int, np.integer)) or not 0 <= int(iid) < 2**31:
        raise ValueError(f"meshes[{k}].instance_id must be an int in [0, 2^31), got {iid!r}")
    out = np.zeros((3 * F, 12), np.float32)
    corners = f.reshape(-1)
    out[:, 0:3] = v[corners]
    if F:
        out[:, 3:6] = _vertex_normals(v, f)[corners]
    if mesh.colors is None:
        out[:, 6:9] = DEFAULT_GREY
    else:
        c = _to_numpy(mesh.colors, f"meshes[{k}].colors").astype(np.float32)
        if c.ndim != 2 or c.shape[1] != 3 or len(c) not in (V, F):
            raise ValueError(f"meshes[{k}].colors must be (V, 3) = ({V}, 3) or (F, 3) = ({F}, 3), got {c.shape}")
        if not np.isfinite(c).all():
            raise ValueError(f"meshes[{k}].colors contain NaN or inf")
        out[:, 6:9] = c[corners] if len(c) == V else np.repeat(c, 3, axis=0)  # V == F: per-vertex
    if mesh.texture is not None:
        if mesh.uv is None:
            raise ValueError(f"meshes[{k}] has a texture but no uv (V, 2)")
        uv = _to_numpy(mesh.uv, f"meshes[{k}].uv").astype(np.float32)
        if uv.shape != (V, 2) or not np.isfinite(uv).all():
            raise ValueError(f"meshes[{k}].uv must be finite with shape ({V}, 2), got {uv.shape}")
        out[:, 9:11] = uv[corners]
    out.view(np.int32)[:, 11] = int(iid)
    return out


def _egl_error(exc: Exception) -> RuntimeError:
    """A RuntimeError naming the EGL pieces that seem missing, with the apt line that installs them."""
    missing = []
    if ctypes.util.find_library("EGL") is None:
        missing.append("libEGL.so.1 (the EGL loader, Debian package libegl1)")
    vendor_json = glob.glob("/usr/share/glvnd/egl_vendor.d/*mesa*.json") + glob.glob("/etc/glvnd/egl_vendor.d/*mesa*.json")
    if ctypes.util.find_library("EGL_mesa") is None and not vendor_json:
        missing.append("libEGL_mesa.so.0 (Mesa's EGL vendor library, package libegl-mesa0)")
    dri_dirs = [p for p in os.environ.get("LIBGL_DRIVERS_PATH", "").split(":") if p]
    dri_dirs += ["/usr/lib/x86_64-linux-gnu/dri", "/usr/lib/aarch64-linux-gnu/dri", "/usr/lib64/dri", "/usr/lib/dri"]
    if not any(glob.glob(os.path.join(d, "*swrast_dri.so")) for d in dri_dirs):
        missing.append("swrast_dri.so (Mesa's DRI driver with llvmpipe, package libgl1-mesa-dri)")
    what = "missing: " + "; ".join(missing) if missing else "the EGL libraries were found but no context could be made"
    return RuntimeError(
        f"hoikit.render.gl: could not create a headless EGL OpenGL 3.3 context ({type(exc).__name__}: {exc}); "
        f"{what}. Install them with: {APT_LINE}"
    )


class GLRenderer:
    """Offscreen OpenGL renderer of :class:`hoikit.render.scene.MeshInstance` scenes.

    The context, shaders, framebuffer and vertex buffer are made on the first :meth:`render` and
    reused by every later call (the vertex buffer grows when a scene needs more room); only the
    vertex data is uploaded per frame, and only the requested outputs are read back.

    Args:
        width, height: image size, pixels.
        backend: moderngl/glcontext backend; "egl" is headless (no display). None: moderngl's
            platform default.
        znear, zfar: clip distances along z, metres; geometry outside [znear, zfar] is clipped.

    Raises:
        RuntimeError: on the first render, when no EGL context can be created; the message says
            which library is missing and gives :data:`APT_LINE`.
    """

    def __init__(self, width: int, height: int, backend: str | None = "egl", znear: float = 0.01, zfar: float = 100.0):
        if not all(isinstance(s, (int, np.integer)) and s > 0 for s in (width, height)):
            raise ValueError(f"width and height must be positive ints, got {width!r} x {height!r}")
        if not 0 < znear < zfar:
            raise ValueError(f"need 0 < znear < zfar, got znear={znear}, zfar={zfar}")
        self.width, self.height = int(width), int(height)
        self.backend, self.znear, self.zfar = backend, float(znear), float(zfar)
        self._ctx = None
        self._vbo = self._vao = None

    # ------------------------------------------------------------------ GL state
    @property
    def context(self):
        """The moderngl context (created on first use)."""
        if self._ctx is None:
            self._init_gl()
        return self._ctx

    def _init_gl(self) -> None:
        import moderngl

        try:
            kw = {} if self.backend is None else {"backend": self.backend}
            ctx = moderngl.create_standalone_context(require=330, **kw)
        except Exception as e:  # noqa: BLE001 - every failure to start becomes the diagnosed error
            raise _egl_error(e) from e
        limit = ctx.info["GL_MAX_RENDERBUFFER_SIZE"]
        if max(self.width, self.height) > limit:
            ctx.release()
            raise ValueError(f"image size {self.width}x{self.height} exceeds GL_MAX_RENDERBUFFER_SIZE {limit}")
        with ctx:
            size = (self.width, self.height)
            self._prog = ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_FRAGMENT_SHADER)
            self._u = {n: self._prog[n] for n in ("u_proj", "u_ambient", "u_nlights", "u_dirs", "u_intens", "u_textured")}
            self._prog["u_tex"].value = 0
            color = ctx.renderbuffer(size, 4)
            zbuf = ctx.renderbuffer(size, 1, dtype="f4")
            ids = ctx.renderbuffer(size, 1, dtype="i4")
            nrm = ctx.renderbuffer(size, 4, dtype="f4")
            depth = ctx.depth_renderbuffer(size)
            self._fbo = ctx.framebuffer([color, zbuf, ids], depth)
            self._fbo_n = ctx.framebuffer([color, zbuf, ids, nrm], depth)
            self._clear_color = ctx.framebuffer([color])
            self._clear_data = ctx.framebuffer([zbuf, ids], depth)
            self._clear_data_n = ctx.framebuffer([zbuf, ids, nrm], depth)
            self._gl_objects = [self._prog, color, zbuf, ids, nrm, depth, self._fbo, self._fbo_n,
                                self._clear_color, self._clear_data, self._clear_data_n]
        self._ctx = ctx

    def _upload(self, data: np.ndarray) -> None:
        need = data.nbytes
        if self._vbo is None or self._vbo.size < need:
            old = 0
            if self._vbo is not None:
                old = self._vbo.size
                self._vao.release()
                self._vbo.release()
            self._vbo = self._ctx.buffer(reserve=max(need, 2 * old, 1 << 16))
            self._vao = self._ctx.vertex_array(
                self._prog, [(self._vbo, "3f 3f 3f 2f 1i", "in_pos", "in_normal", "in_color", "in_uv", "in_id")])
        self._vbo.write(data)

    def close(self) -> None:
        """Release every GL object and the context (the renderer can be used again afterwards)."""
        if self._ctx is None:
            return
        with self._ctx:
            for o in [self._vao, self._vbo] + self._gl_objects:
                if o is not None:
                    o.release()
        self._ctx.release()
        self._ctx = self._vbo = self._vao = None

    def __enter__(self) -> GLRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ rendering
    def render(
        self,
        meshes: list[MeshInstance],
        K,
        lights: Lights | None = None,
        background: tuple[float, float, float] = (0.0, 0.0, 0.0),
        normals: bool = False,
        rgb: bool = True,
        depth: bool = True,
        mask: bool = True,
    ) -> GLRender:
        """Render meshes given in the camera frame through intrinsics ``K``.

        Args:
            meshes: the scene; mesh k writes ``instance_id`` (default k + 1) into the mask.
            K: (3, 3) (or (1, 3, 3)) intrinsics, numpy or torch, pixels, OpenCV convention.
            lights: ambient + directional lights in the camera frame (default ``Lights()``).
            background: RGB in [0, 1] of empty pixels.
            normals, rgb, depth, mask: which outputs to read back.

        Returns:
            :class:`GLRender` with the requested outputs, (H, W, ...) numpy arrays.
        """
        K = _check_K(K)
        lights = Lights() if lights is None else lights
        dirs = lights.direction_array()
        if len(dirs) > MAX_LIGHTS:
            raise ValueError(f"at most {MAX_LIGHTS} lights, got {len(dirs)}")
        bg = np.asarray(background, dtype=np.float64).reshape(-1)
        if bg.shape != (3,) or not np.isfinite(bg).all():
            raise ValueError(f"background must be 3 finite floats, got {background!r}")
        if not isinstance(meshes, (list, tuple)):
            raise ValueError(f"meshes must be a list of MeshInstance, got {type(meshes).__name__}")
        parts = [_mesh_arrays(m, k) for k, m in enumerate(meshes)]
        textures = [None if m.texture is None else texture_array(m.texture, f"meshes[{k}].texture") for k, m in enumerate(meshes)]
        data = np.concatenate(parts) if parts else np.empty((0, 12), np.float32)

        ctx = self.context
        with ctx:
            P = projection_matrix(K, self.width, self.height, self.znear, self.zfar)
            self._u["u_proj"].write(P.T.astype(np.float32).tobytes())  # GLSL matrices are column-major
            d = np.zeros((MAX_LIGHTS, 3), np.float32)
            d[: len(dirs)] = dirs
            inten = np.zeros(MAX_LIGHTS, np.float32)
            inten[: len(dirs)] = np.asarray(lights.intensities, dtype=np.float32).reshape(-1)
            self._u["u_dirs"].write(d.tobytes())
            self._u["u_intens"].write(inten.tobytes())
            self._u["u_ambient"].value = float(lights.ambient)
            self._u["u_nlights"].value = len(dirs)

            # Each attachment group is cleared through its own framebuffer: colour to the background,
            # z / id / normals to 0, the z-test buffer to the far plane.
            self._clear_color.clear(*bg, 0.0)
            (self._clear_data_n if normals else self._clear_data).clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            fbo = self._fbo_n if normals else self._fbo
            fbo.use()
            ctx.disable(ctx.CULL_FACE | ctx.BLEND)
            ctx.enable(ctx.DEPTH_TEST)
            if len(data):
                self._upload(data)
                if not any(t is not None for t in textures):
                    self._u["u_textured"].value = 0
                    self._vao.render(mode=ctx.TRIANGLES, vertices=len(data))
                else:  # one draw per mesh, each with its own texture bound
                    first = 0
                    for part, tex in zip(parts, textures):
                        gl_tex = None
                        if tex is not None:
                            gl_tex = ctx.texture((tex.shape[1], tex.shape[0]), 3, data=np.ascontiguousarray(tex).tobytes(), dtype="f4")
                            gl_tex.filter = (ctx.LINEAR, ctx.LINEAR)
                            gl_tex.repeat_x = gl_tex.repeat_y = False  # clamp to edge
                            gl_tex.use(location=0)
                        self._u["u_textured"].value = int(tex is not None)
                        if len(part):
                            self._vao.render(mode=ctx.TRIANGLES, vertices=len(part), first=first)
                        first += len(part)
                        if gl_tex is not None:
                            gl_tex.release()
            H, W = self.height, self.width
            out = GLRender(None, None, None, None)
            if rgb:
                out.rgb = np.empty((H, W, 3), np.uint8)
                fbo.read_into(out.rgb, components=3, attachment=0)
            if depth:
                out.depth = np.empty((H, W), np.float32)
                fbo.read_into(out.depth, components=1, attachment=1, dtype="f4")
            if mask:
                out.mask = np.empty((H, W), np.int32)
                fbo.read_into(out.mask, components=1, attachment=2, dtype="i4")
            if normals:
                out.normals = np.empty((H, W, 3), np.float32)
                fbo.read_into(out.normals, components=3, attachment=3, dtype="f4")
        return out
