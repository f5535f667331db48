import pickle
import sys

import numpy as np
import pytest
import torch

from hoikit.hand import HandModel
from hoikit.hand.mano import MANOFormatError, detect_mano_side, load_mano_pickle
from hoikit.hand.model import load_builtin

from .mano_fixture import MIRROR_X, PARENTS, make_hand_mano_dict, make_mano_dict, mirror_to_left, write_mano_pickle


def rodrigues_np(r):
    t = np.linalg.norm(r)
    if t < 1e-12:
        return np.eye(3)
    k = r / t
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.cos(t) * np.eye(3) + (1 - np.cos(t)) * np.outer(k, k) + np.sin(t) * K


def mano_reference(d, pose, betas, trans, flat_hand_mean=True):
    """The MANO formula (Romero et al. 2017), one sample, float64 numpy, written from the paper."""
    v_t = d["v_template"]
    Jreg = d["J_regressor"].toarray()
    pose = pose.copy()
    if not flat_hand_mean:
        pose[3:] += d["hands_mean"]
    v_shaped = v_t + d["shapedirs"] @ betas
    J = Jreg @ v_shaped
    R = [rodrigues_np(pose[3 * i:3 * i + 3]) for i in range(16)]
    feat = np.concatenate([(R[i] - np.eye(3)).ravel() for i in range(1, 16)])
    v_posed = v_shaped + d["posedirs"] @ feat
    G = [None] * 16
    for i in range(16):
        local = np.eye(4)
        local[:3, :3] = R[i]
        local[:3, 3] = J[i] if PARENTS[i] < 0 else J[i] - J[PARENTS[i]]
        G[i] = local if PARENTS[i] < 0 else G[PARENTS[i]] @ local
    out = np.zeros_like(v_t)
    for n in range(len(v_t)):
        T = np.zeros((4, 4))
        for j in range(16):
            Gj = G[j].copy()
            Gj[:3, 3] -= Gj[:3, :3] @ J[j]
            T += d["weights"][n, j] * Gj
        out[n] = (T @ np.append(v_posed[n], 1.0))[:3]
    joints = np.stack([G[j][:3, 3] for j in range(16)])
    return out + trans, joints + trans


@pytest.fixture(scope="module")
def mano_file(tmp_path_factory):
    d = make_mano_dict(seed=1)
    path = tmp_path_factory.mktemp("mano") / "MANO_RIGHT.pkl"
    write_mano_pickle(path, d)
    return path, d


def test_pickle_really_needs_chumpy(mano_file):
    path, _ = mano_file
    assert "chumpy" not in sys.modules
    with pytest.raises(ModuleNotFoundError, match="chumpy"):
        with open(path, "rb") as fh:
            pickle.load(fh, encoding="latin1")


def test_loader_reads_the_official_schema(mano_file):
    path, d = mano_file
    a = load_mano_pickle(path)
    assert a["v_template"].shape == (778, 3) and a["faces"].shape == (1538, 3)
    assert np.array_equal(a["shapedirs"], d["shapedirs"])
    assert np.allclose(a["J_regressor"], d["J_regressor"].toarray())
    assert a["parents"].tolist() == PARENTS
    assert a["hands_components"].shape == (45, 45)


@pytest.mark.parametrize("flat", [True, False])
def test_lbs_matches_independent_reference(mano_file, flat):
    path, d = mano_file
    hand = HandModel(model=path, flat_hand_mean=flat, dtype=torch.float64)
    rng = np.random.default_rng(5)
    pose = rng.normal(0, 0.5, (2, 48))
    betas = rng.normal(0, 1.0, (2, 10))
    trans = rng.normal(0, 0.1, (2, 3))
    out = hand(torch.tensor(pose), torch.tensor(betas), torch.tensor(trans))
    for b in range(2):
        v_ref, j_ref = mano_reference(d, pose[b], betas[b], trans[b], flat_hand_mean=flat)
        assert np.allclose(out.vertices[b].numpy(), v_ref, atol=1e-12)
        assert np.allclose(out.transforms[b, :, :3, 3].numpy(), j_ref, atol=1e-12)
        kp = out.joints[b].numpy()
        assert np.allclose(kp[0], j_ref[0]) and np.allclose(kp[1], j_ref[13]) and np.allclose(kp[5], j_ref[1])
        assert np.allclose(kp[4], v_ref[744]) and np.allclose(kp[8], v_ref[320])  # fingertip vertices


def test_pca_pose_space_uses_the_files_components(mano_file):
    path, d = mano_file
    hand = HandModel(model=path, use_pca=True, ncomps=12, flat_hand_mean=False, dtype=torch.float64)
    coeffs = np.random.default_rng(2).normal(0, 1, (1, 15))
    full = np.concatenate([coeffs[0, :3], coeffs[0, 3:] @ d["hands_components"][:12]])
    v_ref, _ = mano_reference(d, full, np.zeros(10), np.zeros(3), flat_hand_mean=False)
    out = hand(torch.tensor(coeffs))
    assert np.allclose(out.vertices[0].numpy(), v_ref, atol=1e-12)


def test_missing_key_is_named(tmp_path):
    d = make_mano_dict()
    del d["posedirs"]
    p = tmp_path / "MANO_RIGHT.pkl"
    write_mano_pickle(p, d)
    with pytest.raises(MANOFormatError, match=r"posedirs.*mano\.is\.tue\.mpg\.de"):
        load_mano_pickle(p)


def test_wrong_shape_is_named(tmp_path):
    d = make_mano_dict()
    d["weights"] = d["weights"][:, :15]
    p = tmp_path / "MANO_RIGHT.pkl"
    write_mano_pickle(p, d)
    with pytest.raises(MANOFormatError, match=r"'weights' has shape \(778, 15\), expected \(778, 16\)"):
        load_mano_pickle(p)


def test_corrupt_and_foreign_files(tmp_path):
    p = tmp_path / "MANO_RIGHT.pkl"
    p.write_bytes(b"\x80\x02not a pickle at all")
    with pytest.raises(MANOFormatError, match="not a readable MANO pickle"):
        load_mano_pickle(p)
    # A pickle that tries to call os.system is refused, not executed.
    p.write_bytes(b"cos\nsystem\n(S'echo pwned'\ntR.")
    with pytest.raises(MANOFormatError, match="refusing"):
        load_mano_pickle(p)
    with pytest.raises(FileNotFoundError, match="registration"):
        load_mano_pickle(tmp_path / "missing.pkl")


# ----------------------------------------------------------------------------- left hands
@pytest.fixture(scope="module")
def hand_pair(tmp_path_factory):
    """A right hand in the official schema and its left twin built like the official MANO_LEFT.pkl
    (shape directions unmirrored). The left file is saved as MANO_RIGHT.pkl: the name is not used."""
    root = tmp_path_factory.mktemp("mano_lr")
    right = make_hand_mano_dict(seed=3)
    (root / "r").mkdir()
    (root / "l").mkdir()
    (root / "fixed").mkdir()
    write_mano_pickle(root / "r" / "MANO_RIGHT.pkl", right)
    write_mano_pickle(root / "l" / "MANO_RIGHT.pkl", mirror_to_left(right, official_bug=True))
    write_mano_pickle(root / "fixed" / "MANO_LEFT.pkl", mirror_to_left(right, official_bug=False))
    return root / "r" / "MANO_RIGHT.pkl", root / "l" / "MANO_RIGHT.pkl", root / "fixed" / "MANO_LEFT.pkl"


def test_side_is_detected_from_the_geometry(hand_pair, mano_file):
    right, left, _ = hand_pair
    a, b = load_mano_pickle(right), load_mano_pickle(left)
    assert a["side"] == "right" and not a["shapedirs_corrected"]
    assert b["side"] == "left" and b["shapedirs_corrected"]
    assert "curl" in b["side_reason"] and "thumb" in b["side_reason"]
    for side in ("right", "left"):
        d = load_builtin(side)
        assert detect_mano_side(d["J_regressor"] @ d["v_template"], d["parents"], d["hands_mean"])[0] == side
    # Random contents (not a hand): undetermined, nothing corrected.
    c = load_mano_pickle(mano_file[0])
    assert c["side"] is None and not c["shapedirs_corrected"] and "not a hand-shaped skeleton" in c["side_reason"]
    assert np.array_equal(c["shapedirs"], mano_file[1]["shapedirs"])


def test_left_x_row_negated_on_load_and_flag_turns_it_off(hand_pair):
    _, left, _ = hand_pair
    raw = load_mano_pickle(left, fix_left_shapedirs=False)
    fixed = load_mano_pickle(left)
    assert np.array_equal(fixed["shapedirs"][:, 0], -raw["shapedirs"][:, 0])
    assert np.array_equal(fixed["shapedirs"][:, 1:], raw["shapedirs"][:, 1:])
    assert not raw["shapedirs_corrected"] and raw["side"] == "left"


def _shape_offsets(model, betas):
    z = torch.zeros(len(betas), 48, dtype=torch.float64)
    shaped, rest = model(z, torch.as_tensor(betas)), model(z)
    return (shaped.vertices - rest.vertices).numpy(), (shaped.joints - rest.joints).numpy()


def test_left_shape_blend_shapes_mirror_the_right(hand_pair):
    """After the fix the left model's shape offsets are the right's under x -> -x; without it the
    x components have the wrong sign (the official file's defect)."""
    right, left, _ = hand_pair
    betas = np.random.default_rng(0).normal(0, 1.0, (3, 10))
    vr, jr = _shape_offsets(HandModel("right", model=right, dtype=torch.float64), betas)
    vl, jl = _shape_offsets(HandModel("left", model=left, dtype=torch.float64), betas)
    assert np.allclose(vl, vr * MIRROR_X, rtol=0, atol=1e-14)
    assert np.allclose(jl, jr * MIRROR_X, rtol=0, atol=1e-14)
    vb, _ = _shape_offsets(HandModel("left", model=left, dtype=torch.float64, fix_left_shapedirs=False), betas)
    assert np.abs(vb - vr * MIRROR_X).max() > 1e-3  # metres
    assert np.allclose(vb, vr, rtol=0, atol=1e-14)  # the bug: the right hand's offsets, unmirrored


@pytest.mark.parametrize("flat", [True, False])
def test_left_model_is_the_mirrored_right(hand_pair, flat):
    right, left, _ = hand_pair
    rng = np.random.default_rng(4)
    pose = torch.as_tensor(rng.normal(0, 0.4, (2, 48)))
    betas = torch.as_tensor(rng.normal(0, 1.0, (2, 10)))
    trans = torch.as_tensor(rng.normal(0, 0.1, (2, 3)))
    mirror_aa = torch.as_tensor(np.tile(-MIRROR_X, 16))
    m = torch.as_tensor(MIRROR_X)
    r = HandModel("right", model=right, flat_hand_mean=flat, dtype=torch.float64)(pose, betas, trans)
    lm = HandModel("left", model=left, flat_hand_mean=flat, dtype=torch.float64)
    l = lm(pose * mirror_aa, betas, trans * m)
    assert torch.allclose(l.vertices, r.vertices * m, rtol=0, atol=1e-12)
    assert torch.allclose(l.joints, r.joints * m, rtol=0, atol=1e-12)
    bug = HandModel("left", model=left, flat_hand_mean=flat, dtype=torch.float64, fix_left_shapedirs=False)
    assert (bug(pose * mirror_aa, betas, trans * m).vertices - r.vertices * m).abs().max() > 1e-3


def test_already_corrected_left_file_loads_with_the_flag_off(hand_pair):
    right, left, fixed = hand_pair
    a = load_mano_pickle(fixed, fix_left_shapedirs=False)
    b = load_mano_pickle(left)
    assert a["side"] == "left" and np.array_equal(a["shapedirs"], b["shapedirs"])


def test_side_argument(hand_pair, mano_file):
    right, left, _ = hand_pair
    with pytest.raises(ValueError, match=r"is a left hand model .*pass side='left'"):
        HandModel(side="right", model=left)
    with pytest.raises(ValueError, match=r"is a right hand model"):
        load_mano_pickle(right, side="left")
    with pytest.raises(ValueError, match="side must be"):
        load_mano_pickle(right, side="up")
    # Where the geometry says nothing, the caller's side decides.
    c = load_mano_pickle(mano_file[0], side="left")
    assert c["side"] == "left" and c["shapedirs_corrected"] and "given as side='left'" in c["side_reason"]
    assert np.array_equal(c["shapedirs"][:, 0], -mano_file[1]["shapedirs"][:, 0])
