import numpy as np

from hoikit.hand.template.build import ASSET_PATH, build_template, save_npz


def test_generator_reproduces_the_committed_asset(tmp_path):
    built = build_template(verbose=False)
    with np.load(ASSET_PATH) as z:
        committed = {k: z[k] for k in z.files}
    assert set(built) == set(committed)
    for k, v in built.items():
        c = committed[k]
        assert v.shape == c.shape, k
        if v.dtype.kind in "iuU":
            assert np.array_equal(v, c), f"{k} differs: rebuild the asset with `make template`"
        else:
            assert np.allclose(v, c, atol=1e-10, rtol=0), f"{k} differs: rebuild the asset with `make template`"
    # Same arrays, same bytes (fixed zip timestamps, sorted keys).
    save_npz(built, tmp_path / "a.npz")
    save_npz(built, tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
