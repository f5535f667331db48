"""Animated glTF / GLB of a mesh sequence: every frame recovered, the container valid."""

import json
import struct

import numpy as np
import pytest

from hoikit.export import GLTFFormatError, read_gltf_sequence, vertex_normals_np, write_gltf_sequence

F32 = np.finfo(np.float32).eps


def sphere_sequence(T=7, seed=0):
    """(T, V, 3) a deforming, moving UV sphere and its (F, 3) faces, outward."""
    n_lat, n_lon = 8, 12
    th = np.linspace(0.15, np.pi - 0.15, n_lat)
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    base = np.stack([np.outer(np.sin(th), np.cos(ph)), np.outer(np.sin(th), np.sin(ph)), np.outer(np.cos(th), np.ones(n_lon))], -1).reshape(-1, 3)
    faces = []
    for i in range(n_lat - 1):
        for j in range(n_lon):
            a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
            c, d = a + n_lon, b + n_lon
            faces += [[a, c, b], [b, c, d]]
    rng = np.random.default_rng(seed)
    seq = np.stack([base * (0.05 + 0.01 * k) + rng.normal(0, 0.002, base.shape) + [0.01 * k, 0, 0.3] for k in range(T)])
    return seq, np.array(faces)


def glb_chunks(data):
    magic, version, length = struct.unpack_from("<III", data, 0)
    chunks, off = [], 12
    while off < length:
        clen, ctype = struct.unpack_from("<II", data, off)
        chunks.append((off, clen, ctype, data[off + 8:off + 8 + clen]))
        off += 8 + clen
    return magic, version, length, chunks


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_every_frame_is_recovered(tmp_path, suffix):
    seq, faces = sphere_sequence()
    p = write_gltf_sequence(tmp_path / f"s{suffix}", seq, faces, fps=12)
    back = read_gltf_sequence(p)
    ref = seq.astype(np.float32)
    assert back.vertices.shape == seq.shape
    assert np.abs(back.vertices - ref).max() <= 2 * F32 * np.abs(ref).max()  # float32 precision
    assert np.array_equal(back.faces, faces)
    assert np.allclose(back.times, np.arange(7) / 12, atol=1e-7)
    assert back.interpolation == "STEP"
    # Normals: each frame's own, unit length, pointing outward from the sphere's centre.
    for k in range(7):
        assert np.allclose(back.normals[k], vertex_normals_np(ref[k], faces), atol=1e-6)
        assert (np.einsum("vc,vc->v", back.normals[k], seq[k] - seq[k].mean(0)) > 0).all()


def test_glb_container_and_accessors_follow_the_spec(tmp_path):
    seq, faces = sphere_sequence(T=5)
    p = write_gltf_sequence(tmp_path / "s.glb", seq, faces, fps=30)
    data = p.read_bytes()
    magic, version, length, chunks = glb_chunks(data)
    assert data[:4] == b"glTF" and version == 2 and length == len(data)
    assert [c[2] for c in chunks] == [0x4E4F534A, 0x004E4942]  # JSON then BIN
    assert all(off % 4 == 0 and clen % 4 == 0 for off, clen, _, _ in chunks)
    js = chunks[0][3]
    assert len(js.rstrip(b" ")) > len(js) - 4  # padded with at most 3 spaces
    g = json.loads(js)
    assert g["asset"]["version"] == "2.0"
    assert g["buffers"][0]["byteLength"] == chunks[1][1] and "uri" not in g["buffers"][0]
    assert all(v["byteOffset"] % 4 == 0 and v["byteOffset"] + v["byteLength"] <= chunks[1][1] for v in g["bufferViews"])
    prim = g["meshes"][0]["primitives"][0]
    assert len(prim["targets"]) == 4 and len(g["meshes"][0]["weights"]) == 4
    assert g["meshes"][0]["extras"]["targetNames"] == ["frame_0001", "frame_0002", "frame_0003", "frame_0004"]
    blob = chunks[1][3]

    def values(i):
        a = g["accessors"][i]
        v = g["bufferViews"][a["bufferView"]]
        n = {"SCALAR": 1, "VEC3": 3}[a["type"]]
        dt = np.float32 if a["componentType"] == 5126 else np.uint32
        return np.frombuffer(blob, dt, a["count"] * n, v["byteOffset"]).reshape(a["count"], n)

    # POSITION accessors (base and every target) carry min / max equal to their data's.
    for i in [prim["attributes"]["POSITION"]] + [t["POSITION"] for t in prim["targets"]]:
        a = g["accessors"][i]
        assert a["min"] == values(i).min(0).tolist() and a["max"] == values(i).max(0).tolist()
        assert g["bufferViews"][a["bufferView"]]["target"] == 34962
    assert g["accessors"][prim["indices"]]["componentType"] == 5125 and g["bufferViews"][g["accessors"][prim["indices"]]["bufferView"]]["target"] == 34963
    anim = g["animations"][0]
    s = anim["samplers"][0]
    assert anim["channels"] == [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]
    t_acc, w_acc = g["accessors"][s["input"]], g["accessors"][s["output"]]
    assert t_acc["min"] == [0.0] and t_acc["max"] == [values(s["input"]).max()] and t_acc["count"] == 5
    assert w_acc["count"] == 5 * 4  # keyframes x morph targets
    assert np.array_equal(values(s["output"]).reshape(5, 4), np.eye(5, 4, -1))  # frame k: one-hot target k - 1


def test_trimesh_reads_the_base_mesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    seq, faces = sphere_sequence()
    p = write_gltf_sequence(tmp_path / "s.glb", seq, faces, fps=12)
    scene = trimesh.load(p, force="scene", process=False)
    (mesh,) = scene.geometry.values()
    assert np.allclose(mesh.vertices, seq[0].astype(np.float32), atol=0)
    assert np.array_equal(mesh.faces, faces)


def test_static_mesh_linear_and_determinism(tmp_path):
    seq, faces = sphere_sequence(T=1)
    g = json.loads(glb_chunks(write_gltf_sequence(tmp_path / "one.glb", seq, faces, 30).read_bytes())[3][0][3])
    assert "animations" not in g and "targets" not in g["meshes"][0]["primitives"][0]
    assert np.array_equal(read_gltf_sequence(tmp_path / "one.glb").vertices, seq.astype(np.float32))
    seq, faces = sphere_sequence(T=3)
    write_gltf_sequence(tmp_path / "a.glb", seq, faces, 30, interpolation="LINEAR", normals=False)
    back = read_gltf_sequence(tmp_path / "a.glb")
    assert back.interpolation == "LINEAR" and back.normals is None
    write_gltf_sequence(tmp_path / "b.glb", seq, faces, 30, interpolation="LINEAR", normals=False)
    assert (tmp_path / "a.glb").read_bytes() == (tmp_path / "b.glb").read_bytes()
    assert not any(q.name.startswith(".") for q in tmp_path.iterdir())


def test_bad_input(tmp_path):
    seq, faces = sphere_sequence(T=2)
    p = tmp_path / "x.glb"
    with pytest.raises(ValueError, match=r"vertices_seq must be \(T, V, 3\)"):
        write_gltf_sequence(p, seq[0], faces, 30)
    bad = seq.copy()
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="vertices_seq contains NaN"):
        write_gltf_sequence(p, bad, faces, 30)
    with pytest.raises(ValueError, match=r"faces index vertices in \[0, 96\], the mesh has V = 96"):
        write_gltf_sequence(p, seq, np.r_[faces, [[0, 1, 96]]], 30)
    with pytest.raises(ValueError, match=r"faces must be \(F, 3\) integer"):
        write_gltf_sequence(p, seq, faces.astype(float), 30)
    with pytest.raises(ValueError, match="fps must be a frame rate > 0"):
        write_gltf_sequence(p, seq, faces, 0)
    with pytest.raises(ValueError, match="interpolation must be"):
        write_gltf_sequence(p, seq, faces, 30, interpolation="CUBIC")
    with pytest.raises(ValueError, match=r"must end in \.glb or \.gltf"):
        write_gltf_sequence(tmp_path / "x.obj", seq, faces, 30)
    assert not p.exists()


def test_corrupt_glb_is_reported(tmp_path):
    seq, faces = sphere_sequence(T=3)
    data = write_gltf_sequence(tmp_path / "s.glb", seq, faces, 30).read_bytes()
    p = tmp_path / "bad.glb"
    p.write_bytes(data[:-8])
    with pytest.raises(GLTFFormatError, match=r"the header says \d+ bytes, the file has"):
        read_gltf_sequence(p)
    p.write_bytes(b"glTF" + struct.pack("<II", 1, 20) + bytes(8))
    with pytest.raises(GLTFFormatError, match="GLB version 1, expected 2"):
        read_gltf_sequence(p)
    p.write_bytes(b"not json at all")
    with pytest.raises(GLTFFormatError, match="not a glTF mesh sequence"):
        read_gltf_sequence(p)
