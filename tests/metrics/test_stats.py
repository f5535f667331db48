"""Paired bootstrap differences: analytic limits, coverage of a known mean, NaN handling, errors; ablation tables."""

import numpy as np
import pytest

from hoikit.metrics import ablation_table, check_bootstrap, compare_per_sample, paired_difference, per_sample_scores


def test_constant_difference_has_a_zero_width_interval():
    a = np.arange(10.0)
    r = paired_difference(a + 2.5, a)
    assert r.mean == pytest.approx(2.5) and r.lo == pytest.approx(2.5) and r.hi == pytest.approx(2.5)
    assert r.significant and r.n == 10 and str(r) == "**+2.50** [+2.50, +2.50]"


def test_interval_matches_the_normal_approximation_and_is_deterministic():
    rng = np.random.default_rng(1)
    d = rng.normal(0.3, 2.0, 2000)
    r = paired_difference(d, np.zeros_like(d), resamples=4000)
    se = d.std(ddof=1) / np.sqrt(len(d))
    assert r.mean == pytest.approx(d.mean())
    assert r.lo == pytest.approx(d.mean() - 1.96 * se, abs=0.25 * se)
    assert r.hi == pytest.approx(d.mean() + 1.96 * se, abs=0.25 * se)
    assert paired_difference(d, np.zeros_like(d), resamples=4000) == r


def test_coverage_of_a_known_mean():
    """Over 200 draws of 60 pairs with true mean difference 1, the 90 % interval holds 1 about 90 % of the time."""
    rng = np.random.default_rng(2)
    hits = 0
    for k in range(200):
        x = rng.normal(1.0, 3.0, 60)
        r = paired_difference(x, np.zeros(60), level=0.9, resamples=1000, seed=k)
        hits += r.lo <= 1.0 <= r.hi
    assert 0.82 <= hits / 200 <= 0.96


def test_non_finite_pairs_are_left_out_and_bad_input_is_named():
    r = paired_difference([1.0, np.nan, 3.0, 5.0], [0.0, 0.0, np.inf, 1.0])
    assert r.n == 2 and r.mean == pytest.approx(2.5)
    with pytest.raises(ValueError, match="same length"):
        paired_difference([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="at least 2 pairs"):
        paired_difference([1.0, np.nan], [1.0, 2.0])
    with pytest.raises(ValueError, match="level"):
        paired_difference([1.0, 2.0], [0.0, 0.0], level=95)


def test_bootstrap_settings_are_bounded_before_any_work():
    d = np.arange(4.0)
    for r in (1, 99, -1):
        with pytest.raises(ValueError, match=f"--resamples {r}: too few bootstrap resamples .*; fix: use at least 100"):
            paired_difference(d, np.zeros(4), resamples=r)
    assert paired_difference(d, np.zeros(4), resamples=100).n == 4
    # 10^9 resamples of 4 pairs: 64 GB of indices and values; refused with the estimate and the largest that fits
    with pytest.raises(ValueError, match=r"--resamples 1000000000: the bootstrap of 4 pairs would need about 59.6 GiB "
                                         r"of memory .*; fix: use at most 67108864 here"):
        paired_difference(d, np.zeros(4), resamples=10**9)
    check_bootstrap(0.95, 67108864, 4)
    for level in (2.0, 0.0, 1.0, float("nan")):
        with pytest.raises(ValueError, match=r"--level .*: the interval's coverage must lie in \(0, 1\)"):
            check_bootstrap(level, 4000)
    # checked before the table: documents whose scores are all equal (no row to bootstrap) still fail
    doc = _doc({"x": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match="--level 2"):
        compare_per_sample(doc, doc, level=2.0)
    with pytest.raises(ValueError, match="--resamples 1:"):
        ablation_table(doc, [("v", doc)], resamples=1)


def _doc(per_sample, data="data/x", samples=None):
    """A metrics.json of the rgbd_recon shape: metrics -> mesher -> per_sample -> score -> [N]."""
    n = len(next(iter(per_sample.values())))
    return {"data": data, "samples": n if samples is None else samples,
            "metrics": {"gcn": {"table": {"CDh": 1.0}, "cd_hand_cm2": 1.0, "per_sample": per_sample}}}


def test_per_sample_scores_finds_score_lists_at_any_depth_by_name():
    da_pose = {"data": "d", "mpjpe_mm": 70.0, "per_sample": {"init_mesh": {"mpjpe_mm": [1.0, None, 3]},
                                                             "occlusion": [0.1, 0.2, 0.3]}}
    assert per_sample_scores(da_pose) == {"init_mesh/mpjpe_mm": [1.0, None, 3], "occlusion": [0.1, 0.2, 0.3]}
    rgbd = _doc({"cd_hand_cm2": [1.0, 2.0], "flags": [True, False], "names": ["a", "b"]})
    # Summary numbers outside per_sample and non-numeric lists are no scores.
    assert per_sample_scores(rgbd) == {"gcn/cd_hand_cm2": [1.0, 2.0]}


def test_compare_per_sample_gives_the_paired_difference_of_each_shared_score():
    rng = np.random.default_rng(3)
    x = rng.normal(5, 1, 40)
    a = _doc({"cd_hand_cm2": list(x), "eh": list(x + rng.normal(0, 1, 40)), "occ": [0.5] * 40, "only_a": [1.0] * 40})
    b = _doc({"cd_hand_cm2": list(x + 1.0), "eh": list(x), "occ": [0.5] * 40, "only_b": [1.0] * 40})
    c = compare_per_sample(a, b)
    rows = {r.name: r for r in c.rows}
    assert set(rows) == {"gcn/cd_hand_cm2", "gcn/eh"}
    r = rows["gcn/cd_hand_cm2"]
    assert r.diff.mean == pytest.approx(-1.0) and r.diff.lo == pytest.approx(-1.0) and r.diff.hi == pytest.approx(-1.0)
    assert r.mean_a == pytest.approx(x.mean()) and r.mean_b == pytest.approx(x.mean() + 1)
    assert rows["gcn/eh"].diff == paired_difference(a["metrics"]["gcn"]["per_sample"]["eh"], x)
    assert c.identical == ["gcn/occ"] and c.only_a == ["gcn/only_a"] and c.only_b == ["gcn/only_b"]
    assert [r.name for r in compare_per_sample(a, b, keys=["eh"]).rows] == ["gcn/eh"]


def test_compare_per_sample_means_are_over_the_pairs_both_have():
    a = _doc({"s": [1.0, 2.0, None, 4.0]})
    b = _doc({"s": [0.0, None, 10.0, 2.0]})
    r = compare_per_sample(a, b).rows[0]
    assert (r.mean_a, r.mean_b, r.diff.n) == (2.5, 1.0, 2) and r.diff.mean == pytest.approx(1.5)


def test_compare_per_sample_errors_are_clear():
    with pytest.raises(ValueError, match="3 samples in A and 2 in B"):
        compare_per_sample(_doc({"s": [1.0, 2.0, 3.0]}), _doc({"s": [1.0, 2.0]}))
    with pytest.raises(ValueError, match="share no per-sample score"):
        compare_per_sample(_doc({"s": [1.0, 2.0]}), _doc({"t": [1.0, 2.0]}))
    with pytest.raises(ValueError, match=r"matching \['zz'\]"):
        compare_per_sample(_doc({"s": [1.0, 2.0]}), _doc({"s": [1.0, 3.0]}), keys=["zz"])


def test_decimals_follow_the_interval_width():
    from hoikit.metrics import PairedDifference

    assert PairedDifference(-1.0, -3.45, 0.5, 50, 0.95).decimals() == 2
    assert PairedDifference(0.049, 0.010, 0.088, 50, 0.95).decimals() == 3
    assert PairedDifference(0.0, -0.0048, 0.0039, 50, 0.95).decimals() == 4
    assert PairedDifference(1.0, 1.0, 1.0, 5, 0.95).decimals() == 2
    assert PairedDifference(0.049, 0.010, 0.088, 50, 0.95).format(3) == "**+0.049** [+0.010, +0.088]"


def test_where_compares_only_the_samples_that_satisfy_it():
    from hoikit.metrics import sample_mask

    occ = [0.1, 0.7, 0.9, None, 0.6]
    a = _doc({"s": [1.0, 2.0, 3.0, 4.0, 5.0], "occ": occ})
    b = _doc({"s": [0.0, 0.0, 0.0, 0.0, 0.0], "occ": occ})
    assert sample_mask(a, "gcn/occ>=0.6").tolist() == [False, True, True, False, True]
    assert sample_mask(a, "gcn/occ < 0.6").tolist() == [True, False, False, False, False]
    c = compare_per_sample(a, b, where=["gcn/occ>=0.6"])
    assert len(c.rows) == 1 and c.rows[0].diff.n == 3 and c.rows[0].diff.mean == pytest.approx(10 / 3)
    assert c.identical == ["gcn/occ"]
    c2 = compare_per_sample(a, b, where=["gcn/occ>=0.6", "gcn/occ<0.8"])
    assert c2.rows[0].diff.n == 2 and c2.rows[0].diff.mean == pytest.approx(3.5)
    with pytest.raises(ValueError, match="no per-sample list 'occ'"):
        sample_mask(a, "occ>=0.6")
    with pytest.raises(ValueError, match="NAME OP VALUE"):
        sample_mask(a, "gcn/occ~0.6")
    with pytest.raises(ValueError, match="not a number"):
        sample_mask(a, "gcn/occ>=high")
    with pytest.raises(ValueError, match="only 1 sample"):
        compare_per_sample(a, b, where=["gcn/occ>0.8"])


def test_prefixes_pair_one_documents_meshes_with_anothers():
    a = {"data": "d", "metrics": {"gcn": {"per_sample": {"pd": [3.0, 3.0, 3.0]}}, "sdf": {"per_sample": {"pd": [1.0, 2.0, 3.0]}}}}
    b = {"data": "d", "metrics": {"gcn": {"per_sample": {"pd": [2.0, 3.0, 4.0], "iv": [1.0, 1.0, 2.0]}}}}
    c = compare_per_sample(a, b, a_prefix="sdf", b_prefix="gcn")
    assert [r.name for r in c.rows] == ["pd"] and c.rows[0].diff.mean == pytest.approx(-1.0) and c.only_b == ["iv"]
    assert compare_per_sample(a, b, a_prefix="gcn/", b_prefix="gcn").rows[0].diff.mean == pytest.approx(0.0)
    with pytest.raises(ValueError, match="share no per-sample score"):
        compare_per_sample(a, b, a_prefix="sdf", b_prefix="sdf")


def test_ablation_table_cells_are_each_variants_paired_difference_to_the_base():
    rng = np.random.default_rng(5)
    x = rng.normal(5, 1, 30)
    occ = list(np.linspace(0, 1, 30))
    base = _doc({"cd_hand_cm2": list(x), "eh": list(x / 2), "occ": occ})
    v1 = _doc({"cd_hand_cm2": list(x + 2.0), "eh": list(x / 2 + rng.normal(0, 0.1, 30)), "occ": occ})
    v2 = _doc({"cd_hand_cm2": list(x), "occ": occ, "extra": [1.0] * 30})  # the hand Chamfer equal to the base's, no eh
    t = ablation_table(base, [("v1", v1), ("v2", v2)], base_name="full")
    # occ is a property of the samples (equal everywhere), extra a score the base lacks: no columns.
    assert t.scores == ["gcn/cd_hand_cm2", "gcn/eh"] and [r.name for r in t.rows] == ["v1", "v2"]
    assert t.base_means == pytest.approx({"gcn/cd_hand_cm2": x.mean(), "gcn/eh": x.mean() / 2})
    c1 = {r.name: r.diff for r in compare_per_sample(v1, base).rows}
    assert t.rows[0].cells == c1
    d = t.rows[0].cells["gcn/cd_hand_cm2"]
    assert (d.mean, d.lo, d.hi, d.n) == (pytest.approx(2.0), pytest.approx(2.0), pytest.approx(2.0), 30) and d.significant
    same = t.rows[1].cells["gcn/cd_hand_cm2"]  # equal in every sample: a zero difference, not a missing cell
    assert (same.mean, same.lo, same.hi, same.n, same.significant) == (0.0, 0.0, 0.0, 30, False)
    assert t.rows[1].cells["gcn/eh"] is None
    md = t.markdown().splitlines()
    assert md[0] == "| variant | gcn/cd_hand_cm2 | gcn/eh |"
    assert md[2].startswith(f"| full (means) | {x.mean():.3f} | ")
    assert md[3].startswith("| v1 | **+2.00** [+2.00, +2.00] | ") and md[4].endswith(" | – |")
    assert md[4].startswith("| v2 | +0.00 [+0.00, +0.00] | ")


def test_ablation_table_keys_order_the_columns_and_where_selects_samples():
    x = np.arange(20, dtype=float)
    occ = list(np.linspace(0, 1, 20))
    base = _doc({"a_cm": list(x), "b_cm": list(x), "occ": occ})
    var = _doc({"a_cm": list(x + np.where(x >= 10, 1.0, 0.0)), "b_cm": list(x + 3.0), "occ": occ})
    assert ablation_table(base, [("v", var)], keys=["b_", "a_"]).scores == ["gcn/b_cm", "gcn/a_cm"]
    t = ablation_table(base, [("v", var)], keys=["a_"], where=["gcn/occ>=0.5"])
    assert t.base_means["gcn/a_cm"] == pytest.approx(x[10:].mean())
    assert t.rows[0].cells["gcn/a_cm"].mean == pytest.approx(1.0) and t.rows[0].cells["gcn/a_cm"].n == 10


def test_ablation_table_errors_are_clear():
    base = _doc({"s": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match="at least one variant"):
        ablation_table(base, [])
    with pytest.raises(ValueError, match="variant 'v' against the base .* 2 samples in A and 3 in B"):
        ablation_table(base, [("v", _doc({"s": [1.0, 2.0]}))])
    with pytest.raises(ValueError, match="nothing to tabulate"):
        ablation_table(base, [("v", _doc({"s": [1.0, 2.0, 3.0]}))])
