"""paired_tests against scipy directly, and the degenerate cases."""

import math

import numpy as np
import pytest
from scipy import stats

from daemon.report.stats import paired_tests, per_subject_values

SUBJ = list("ABCDEFGHIJ")


def rows_from(metric, a_vals, b_vals, subjects=SUBJ, a="proposed", b="conventional"):
    rows = []
    for s, va, vb in zip(subjects, a_vals, b_vals):
        rows.append({"subject": s, "method": a, metric: va})
        rows.append({"subject": s, "method": b, metric: vb})
    return rows


def test_matches_scipy():
    rng = np.random.default_rng(42)
    conv = rng.uniform(60, 90, 10)
    prop = conv - rng.uniform(-3, 10, 10)
    rows = rows_from("time_s", prop, conv)
    res = paired_tests(rows, ["time_s"])["time_s"]
    d = prop - conv
    assert res["n"] == 10 and res["subjects"] == SUBJ
    assert res["wilcoxon_p"] == pytest.approx(stats.wilcoxon(d).pvalue, rel=1e-12)
    assert res["wilcoxon_stat"] == pytest.approx(stats.wilcoxon(d).statistic)
    assert res["ttest_p"] == pytest.approx(stats.ttest_rel(prop, conv).pvalue, rel=1e-12)
    assert res["ttest_stat"] == pytest.approx(stats.ttest_rel(prop, conv).statistic, rel=1e-12)
    assert res["p"] == res["wilcoxon_p"] and res["significant"] == (res["wilcoxon_p"] < 0.05)
    assert res["a_lt_b"] == int(np.sum(d < 0)) and res["a_gt_b"] == int(np.sum(d > 0))
    assert res["a_better"] == res["a_lt_b"]  # lower time is better
    assert res["mean_a"] == pytest.approx(prop.mean()) and res["sd_a"] == pytest.approx(prop.std(ddof=1))
    assert res["mean_b"] == pytest.approx(conv.mean()) and res["sd_b"] == pytest.approx(conv.std(ddof=1))
    np.testing.assert_allclose(res["diffs"], d)


def test_paper_like_counts_with_ties():
    # Fig. 12: 7 of 10 subjects reduced, 3 equal
    conv = [3, 2, 4, 1, 2, 3, 0, 1, 2, 5]
    prop = [1, 0, 1, 1, 0, 1, 0, 0, 2, 2]
    res = paired_tests(rows_from("reversals_cmd", prop, conv), ["reversals_cmd"])["reversals_cmd"]
    d = np.array(prop, float) - np.array(conv, float)
    assert (res["a_better"], res["a_eq_b"], res["a_worse"]) == (7, 3, 0)
    assert res["wilcoxon_p"] == pytest.approx(stats.wilcoxon(d).pvalue, rel=1e-12)
    assert res["ttest_p"] == pytest.approx(stats.ttest_rel(prop, conv).pvalue, rel=1e-12)
    assert any("dropped 3 zero" in n for n in res["notes"])
    assert res["significant"]


def test_all_equal_gives_p_one():
    res = paired_tests(rows_from("collisions", [1, 0, 2], [1, 0, 2]), ["collisions"])["collisions"]
    assert res["n"] == 3 and res["wilcoxon_p"] == 1.0 and res["ttest_p"] == 1.0
    assert not res["significant"] and "all differences zero" in res["notes"][0]
    assert (res["a_lt_b"], res["a_eq_b"], res["a_gt_b"]) == (0, 3, 0)


def test_small_n():
    res = paired_tests(rows_from("time_s", [50.0], [60.0]), ["time_s"])["time_s"]
    assert res["n"] == 1 and math.isnan(res["wilcoxon_p"]) and math.isnan(res["ttest_p"])
    assert math.isnan(res["sd_a"]) and res["mean_a"] == 50.0 and not res["significant"]
    assert "n = 1 < 2" in res["notes"][0]
    res = paired_tests([{"subject": "A", "method": "proposed", "time_s": 1.0}], ["time_s"])["time_s"]
    assert res["n"] == 0 and math.isnan(res["p"]) and math.isnan(res["mean_a"])


def test_constant_difference():
    res = paired_tests(rows_from("x", [1, 2, 3, 4], [2, 3, 4, 5]), ["x"])["x"]
    assert res["wilcoxon_p"] == pytest.approx(stats.wilcoxon([-1, -1, -1, -1]).pvalue)
    assert any("constant" in n for n in res["notes"])


def test_nan_repeats_exclusion_and_direction():
    rows = rows_from("time_s", [50, np.nan, 40, 45], [55, 60, 50, 44], subjects="ABCD")
    rows += [
        {"subject": "A", "method": "proposed", "time_s": 52.0},  # repeat: averaged
        {"subject": "E", "method": "proposed", "time_s": 30.0},  # unpaired
        {"subject": "A", "method": "none", "time_s": 1.0},
    ]  # other method
    assert per_subject_values(rows, "time_s", "proposed")["A"] == 51.0
    res = paired_tests(rows, ["time_s"])["time_s"]
    assert res["subjects"] == ["A", "C", "D"] and res["dropped"] == ["B"]
    assert res["a_values"] == [51.0, 40.0, 45.0]
    res = paired_tests(rows, ["time_s"], exclude_subjects=["D"])["time_s"]
    assert res["subjects"] == ["A", "C"]
    # higher is better for completion: a > b counts as better
    r2 = rows_from("completed", [True, True, False], [False, True, True], subjects="ABC")
    res = paired_tests(r2, ["completed"])["completed"]
    assert res["higher_is_better"] and (res["a_better"], res["a_eq_b"], res["a_worse"]) == (1, 1, 1)
    # other method names
    res = paired_tests(rows, ["time_s"], a="none", b="proposed")["time_s"]
    assert res["subjects"] == ["A"] and res["a"] == "none"


def test_bootstrap_interval_effect_sizes_and_power():
    from daemon.report.stats import bootstrap_ci, power_note, rank_biserial

    rng = np.random.default_rng(3)
    d = rng.normal(1.0, 1.0, 40)
    lo, hi = bootstrap_ci(d)
    assert lo < d.mean() < hi and (lo, hi) == bootstrap_ci(d)  # seeded: the same interval
    se = d.std(ddof=1) / math.sqrt(d.size)
    assert hi - lo == pytest.approx(2 * 1.96 * se, rel=0.15)  # close to the normal interval
    assert math.isnan(bootstrap_ci(np.array([1.0]))[0])
    assert rank_biserial(np.array([1.0, 2.0, 3.0])) == 1.0
    assert rank_biserial(np.array([-1.0, 2.0, 0.0])) == pytest.approx((2 - 1) / 3)
    rows = rows_from("time_s", [10, 12, 9, 11, 13], [11, 14, 10, 12, 16], subjects=list("ABCDE"))
    r = paired_tests(rows, ["time_s"])["time_s"]
    diffs = np.array([-1, -2, -1, -1, -3], float)
    assert r["dz"] == pytest.approx(diffs.mean() / diffs.std(ddof=1))
    assert r["rank_biserial"] == -1.0 and r["ci_high"] < 0
    assert "|dz| >= 0.89" in power_note(10) and "|dz| >= 0.28" in power_note(100)
