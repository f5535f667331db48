"""Animated glTF 2.0 of a mesh sequence: one morph target per frame, weights keyed per frame.

Written from the glTF 2.0 specification (Khronos Group, https://registry.khronos.org/glTF/specs/2.0/):

* the mesh's base ``POSITION`` is frame 0; frame ``k >= 1`` is the morph target ``k - 1`` whose
  ``POSITION`` holds the displacement ``v_k - v_0`` (and ``NORMAL`` the change of the normals);
* an animation samples the node's morph ``weights`` at ``t_k = k / fps``: the one-hot vector of
  frame ``k`` (all zero for frame 0), so ``base + sum_i w_i target_i = v_k`` at every key. With
  ``STEP`` interpolation each frame is held until the next; ``LINEAR`` blends neighbouring frames
  (vertices interpolated linearly in between);
* every accessor has its own buffer view, 4-byte aligned; ``POSITION`` accessors (base and
  targets) and the time accessor carry ``min`` / ``max`` as the specification requires; normals are
  area-weighted vertex normals, unit length;
* ``.glb`` writes the binary container (12-byte header ``glTF``, version 2, total length; a JSON
  chunk padded with spaces and a BIN chunk padded with zeros, both to 4 bytes); ``.gltf`` writes
  the JSON with the buffer embedded as a base64 data URI.

Blender (File > Import > glTF 2.0) imports the mesh with one shape key per frame and their
animation; the Timeline plays the sequence. The mesh's ``extras.targetNames`` name the shape keys
``frame_0001``, ...

Files grow as ``T x V x 24`` bytes (positions and normals per frame): about 5.6 MB for 300 frames
of a 778-vertex hand.
"""

from __future__ import annotations

import base64
import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..jobs.files import atomic_write_bytes

__all__ = ["write_gltf_sequence", "read_gltf_sequence", "GLTFSequence", "GLTFFormatError", "vertex_normals_np"]

_GLB_MAGIC = 0x46546C67  # b"glTF"
_CHUNK_JSON = 0x4E4F534A  # b"JSON"
_CHUNK_BIN = 0x004E4942  # b"BIN\0"
_FLOAT, _UINT32 = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_NUM = {"SCALAR": 1, "VEC3": 3}


class GLTFFormatError(ValueError):
    """A glTF / GLB file that this module cannot read back."""


def vertex_normals_np(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (the sum of the adjacent faces' cross products, normalised).

    Args:
        vertices: (V, 3) float.
        faces: (F, 3) int, counter-clockwise seen from outside.

    Returns:
        (V, 3) float32 unit normals; a vertex in no face (or only degenerate ones) gets (0, 0, 1).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for c in range(3):
        np.add.at(n, f[:, c], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.where(norm > 1e-20, n / np.maximum(norm, 1e-300), np.array([0.0, 0.0, 1.0]))
    return out.astype(np.float32)


class _Builder:
    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, data: np.ndarray, kind: str, target: int | None = None, minmax: bool = False) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        raw = np.ascontiguousarray(data).tobytes()
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.blob += raw
        comp = _UINT32 if data.dtype == np.uint32 else _FLOAT
        acc = {"bufferView": len(self.views) - 1, "componentType": comp, "count": int(data.shape[0]), "type": kind}
        if minmax:
            flat = data.reshape(data.shape[0], -1)
            acc["min"] = [float(x) for x in flat.min(0)]
            acc["max"] = [float(x) for x in flat.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _check_inputs(vertices_seq, faces, fps) -> tuple[np.ndarray, np.ndarray]:
    if hasattr(vertices_seq, "detach"):
        vertices_seq = vertices_seq.detach().cpu().numpy()
    if hasattr(faces, "detach"):
        faces = faces.detach().cpu().numpy()
    v = np.asarray(vertices_seq, dtype=np.float64)
    if v.ndim != 3 or v.shape[2] != 3 or v.shape[0] < 1 or v.shape[1] < 3:
        raise ValueError(f"vertices_seq must be (T, V, 3) with T >= 1 and V >= 3, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError("vertices_seq contains NaN or inf")
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 1 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must be (F, 3) integer vertex indices with F >= 1, got shape {f.shape} dtype {f.dtype}")
    if f.min() < 0 or f.max() >= v.shape[1]:
        raise ValueError(f"faces index vertices in [{f.min()}, {f.max()}], the mesh has V = {v.shape[1]}")
    if not (isinstance(fps, (int, float, np.floating)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a frame rate > 0, got {fps!r}")
    return v, f.astype(np.uint32)


def write_gltf_sequence(
    path: str | Path, vertices_seq, faces, fps: float, normals: bool = True, interpolation: str = "STEP",
    name: str = "mesh",
) -> Path:
    """Write a mesh sequence as an animated glTF 2.0 (morph targets), atomically.

    Args:
        path: ``.glb`` (binary, one file) or ``.gltf`` (JSON, buffer embedded).
        vertices_seq: (T, V, 3) vertex positions per frame, metres (stored as float32).
        faces: (F, 3) vertex indices, the same for every frame.
        fps: frames per second (> 0): frame ``k`` is shown at ``k / fps`` seconds.
        normals: also store vertex normals (base and per-target deltas) so viewers shade every
            frame smoothly.
        interpolation: ``"STEP"`` (each frame held) or ``"LINEAR"`` (frames blended in between).
        name: the node's and mesh's name.

    Returns:
        ``path``.

    Raises:
        ValueError: a wrong shape, NaN, face indices out of range, ``fps <= 0``, an unknown
            interpolation or suffix.
    """
    path = Path(path)
    if path.suffix.lower() not in (".glb", ".gltf"):
        raise ValueError(f"path must end in .glb or .gltf, got {path.name!r}")
    if interpolation not in ("STEP", "LINEAR"):
        raise ValueError(f"interpolation must be 'STEP' or 'LINEAR', got {interpolation!r}")
    v, f = _check_inputs(vertices_seq, faces, fps)
    T, V = v.shape[:2]
    v32 = v.astype(np.float32)
    b = _Builder()
    attrs = {"POSITION": b.add(v32[0], "VEC3", _ARRAY_BUFFER, minmax=True)}
    n32 = [vertex_normals_np(x, f) for x in v32] if normals else None
    if normals:
        attrs["NORMAL"] = b.add(n32[0], "VEC3", _ARRAY_BUFFER)
    prim = {"attributes": attrs, "indices": b.add(f.reshape(-1), "SCALAR", _ELEMENT_ARRAY_BUFFER), "mode": 4}
    mesh = {"name": name, "primitives": [prim]}
    gltf = {"asset": {"version": "2.0", "generator": "hoikit.export.gltf"}, "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"name": name, "mesh": 0}], "meshes": [mesh]}
    if T > 1:
        targets = []
        for k in range(1, T):
            t = {"POSITION": b.add(v32[k] - v32[0], "VEC3", _ARRAY_BUFFER, minmax=True)}
            if normals:
                t["NORMAL"] = b.add(n32[k] - n32[0], "VEC3", _ARRAY_BUFFER)
            targets.append(t)
        prim["targets"] = targets
        mesh["weights"] = [0.0] * (T - 1)
        mesh["extras"] = {"targetNames": [f"frame_{k:04d}" for k in range(1, T)]}
        times = (np.arange(T, dtype=np.float64) / float(fps)).astype(np.float32)
        weights = np.zeros((T, T - 1), dtype=np.float32)
        weights[np.arange(1, T), np.arange(T - 1)] = 1.0
        sampler = {"input": b.add(times, "SCALAR", minmax=True), "output": b.add(weights.reshape(-1), "SCALAR"),
                   "interpolation": interpolation}
        gltf["animations"] = [{"name": "sequence", "samplers": [sampler],
                               "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]
    while len(b.blob) % 4:
        b.blob.append(0)
    blob = bytes(b.blob)
    gltf["buffers"] = [{"byteLength": len(blob)}]
    gltf["bufferViews"] = b.views
    gltf["accessors"] = b.accessors
    if path.suffix.lower() == ".gltf":
        gltf["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")
        return atomic_write_bytes(path, (json.dumps(gltf, indent=1) + "\n").encode("utf-8"))
    js = json.dumps(gltf, separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    data = struct.pack("<III", _GLB_MAGIC, 2, total) + struct.pack("<II", len(js), _CHUNK_JSON) + js
    data += struct.pack("<II", len(blob), _CHUNK_BIN) + blob
    return atomic_write_bytes(path, data)


# ----------------------------------------------------------------------------- reading back
@dataclass
class GLTFSequence:
    """A mesh sequence read from a glTF written by :func:`write_gltf_sequence`.

    Attributes:
        vertices: (T, V, 3) float32 vertices at each key time (``base + sum_i w_i target_i``).
        normals: (T, V, 3) float32 normals the same way, or None.
        faces: (F, 3) int64.
        times: (T,) float32 key times, seconds.
        interpolation: the animation sampler's interpolation.
        gltf: the parsed JSON.
    """

    vertices: np.ndarray
    normals: np.ndarray | None
    faces: np.ndarray
    times: np.ndarray
    interpolation: str
    gltf: dict


def _split_glb(data: bytes, src: str) -> tuple[dict, bytes]:
    if len(data) < 20:
        raise GLTFFormatError(f"{src}: {len(data)} bytes is too short for a GLB file")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != _GLB_MAGIC:
        raise GLTFFormatError(f"{src}: not a GLB file (magic {data[:4]!r}, expected b'glTF')")
    if version != 2:
        raise GLTFFormatError(f"{src}: GLB version {version}, expected 2")
    if length != len(data):
        raise GLTFFormatError(f"{src}: the header says {length} bytes, the file has {len(data)}")
    off, chunks = 12, []
    while off < length:
        if off + 8 > length:
            raise GLTFFormatError(f"{src}: a chunk header is cut at byte {off}")
        clen, ctype = struct.unpack_from("<II", data, off)
        if clen % 4 or off % 4:
            raise GLTFFormatError(f"{src}: chunk at byte {off} of length {clen} is not 4-byte aligned")
        if off + 8 + clen > length:
            raise GLTFFormatError(f"{src}: chunk at byte {off} runs past the end of the file")
        chunks.append((ctype, data[off + 8:off + 8 + clen]))
        off += 8 + clen
    if not chunks or chunks[0][0] != _CHUNK_JSON:
        raise GLTFFormatError(f"{src}: the first chunk must be JSON")
    gltf = json.loads(chunks[0][1].decode("utf-8"))
    blob = next((c for t, c in chunks[1:] if t == _CHUNK_BIN), b"")
    return gltf, blob


def read_gltf_sequence(path: str | Path) -> GLTFSequence:
    """Read back a file of :func:`write_gltf_sequence` (one mesh, morph targets, weights animation).

    Args:
        path: ``.glb`` or ``.gltf``.

    Returns:
        :class:`GLTFSequence`.

    Raises:
        FileNotFoundError: no such file.
        GLTFFormatError: not a valid GLB / glTF of that layout.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"glTF file not found: {path}")
    data = path.read_bytes()
    src = str(path)
    try:
        if data[:4] == b"glTF":
            gltf, blob = _split_glb(data, src)
        else:
            gltf = json.loads(data.decode("utf-8"))
            uri = gltf["buffers"][0]["uri"]
            blob = base64.b64decode(uri.split(",", 1)[1])
        if gltf["buffers"][0]["byteLength"] > len(blob):
            raise GLTFFormatError(f"{src}: buffer 0 declares {gltf['buffers'][0]['byteLength']} bytes, {len(blob)} present")

        def acc(i: int) -> np.ndarray:
            a = gltf["accessors"][i]
            view = gltf["bufferViews"][a["bufferView"]]
            dt = np.uint32 if a["componentType"] == _UINT32 else np.float32
            n = a["count"] * _NUM[a["type"]]
            start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
            if start % np.dtype(dt).itemsize or start + n * 4 > view.get("byteOffset", 0) + view["byteLength"]:
                raise GLTFFormatError(f"{src}: accessor {i} is misaligned or overruns its buffer view")
            out = np.frombuffer(blob, dtype=dt, count=n, offset=start)
            return out.reshape(a["count"], -1) if a["type"] != "SCALAR" else out

        prim = gltf["meshes"][0]["primitives"][0]
        base = acc(prim["attributes"]["POSITION"])
        nbase = acc(prim["attributes"]["NORMAL"]) if "NORMAL" in prim["attributes"] else None
        faces = acc(prim["indices"]).astype(np.int64).reshape(-1, 3)
        targets = prim.get("targets", [])
        if targets:
            anim = gltf["animations"][0]
            ch = anim["channels"][0]
            if ch["target"]["path"] != "weights":
                raise GLTFFormatError(f"{src}: the animation does not drive morph weights")
            sm = anim["samplers"][ch["sampler"]]
            times = acc(sm["input"])
            weights = acc(sm["output"]).reshape(len(times), len(targets))
            interp = sm.get("interpolation", "LINEAR")
        else:
            times, weights, interp = np.zeros(1, np.float32), np.zeros((1, 0), np.float32), "STEP"
        D = np.stack([acc(t["POSITION"]) for t in targets]) if targets else np.zeros((0,) + base.shape, np.float32)
        verts = base[None] + np.einsum("tk,kvc->tvc", weights, D).astype(np.float32)
        normals = None
        if nbase is not None:
            DN = np.stack([acc(t["NORMAL"]) for t in targets]) if targets else np.zeros((0,) + nbase.shape, np.float32)
            normals = nbase[None] + np.einsum("tk,kvc->tvc", weights, DN).astype(np.float32)
    except GLTFFormatError:
        raise
    except (KeyError, IndexError, TypeError, ValueError, UnicodeDecodeError) as e:
        raise GLTFFormatError(f"{src}: not a glTF mesh sequence this module reads ({type(e).__name__}: {e})") from e
    return GLTFSequence(vertices=verts, normals=normals, faces=faces, times=times, interpolation=interp, gltf=gltf)
