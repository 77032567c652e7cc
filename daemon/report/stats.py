"""Paired significance tests between two methods across subjects (Fig. 12–13 "*").

:func:`paired_tests` pairs the per-subject values of method ``a`` with those of method ``b``:

- rows are per-run metric dicts (from :func:`daemon.report.metrics.run_metrics`) with
  ``subject`` and ``method``; several rows of one (subject, method) — repeated runs — are
  averaged (mean of the finite values) first;
- a subject enters a metric's test when it has a finite value for both methods (a run that did
  not finish has ``time_s`` NaN and drops that subject from the time test; it is listed in
  ``dropped``); ``exclude_subjects`` removes subjects up front (the paper treats subject G as an
  outlier); booleans count as 0/1;
- differences are ``d = a - b``; "equal" means exactly equal;
- Wilcoxon signed-rank: ``scipy.stats.wilcoxon(d)`` with scipy's defaults (two-sided,
  ``zero_method="wilcox"``: zero differences are dropped, method chosen by scipy);
  paired t-test: ``scipy.stats.ttest_rel(a, b)`` (two-sided);
- degenerate cases: n < 2 → both p-values NaN (note "n < 2"); all differences zero (n >= 2) →
  both p-values 1.0 by convention, no test run (note says so); constant non-zero differences
  (sd 0) → the t-test's p is what scipy returns (0.0) with a note;
- ``p`` = the Wilcoxon p-value (the primary test: the metrics are counts and skewed times);
  ``significant`` = ``p < alpha``;
- ``ci_low``/``ci_high``: percentile bootstrap 95 % interval of the mean paired difference
  (``BOOTSTRAP_N`` resamples of the subjects with replacement, seeded: the same data give the
  same interval); NaN for n < 2;
- effect sizes: ``dz`` = mean(d)/sd(d) (Cohen's d for paired data; NaN when sd = 0) and
  ``rank_biserial`` = (Σ ranks of positive d − Σ ranks of negative d)/Σ ranks, zeros dropped
  (the matched-pairs rank-biserial correlation that goes with the Wilcoxon test, −1..1);
- :func:`power_note`: the smallest standardised paired effect |dz| that a two-sided paired test
  at ``alpha`` detects with 80 % power for this n (normal approximation,
  ``(z_{1-α/2} + z_{0.8})/√n``): a statement of what the population size can show.
"""

from __future__ import annotations

import math
import warnings
from typing import Iterable, Mapping

import numpy as np
from scipy import stats as _st

from .metrics import HIGHER_IS_BETTER

BOOTSTRAP_N = 4000
BOOTSTRAP_SEED = 15


def bootstrap_ci(d: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of mean(d) over resampled subjects (seeded)."""
    if d.size < 2:
        return math.nan, math.nan
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    means = d[rng.integers(0, d.size, size=(BOOTSTRAP_N, d.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def rank_biserial(d: np.ndarray) -> float:
    """Matched-pairs rank-biserial correlation of the differences (zeros dropped)."""
    nz = d[d != 0]
    if nz.size == 0:
        return math.nan
    ranks = _st.rankdata(np.abs(nz))
    return float((ranks[nz > 0].sum() - ranks[nz < 0].sum()) / ranks.sum())


def power_note(n: int, alpha: float = 0.05, power: float = 0.8) -> str:
    """What a paired test on n subjects can detect (see the module doc)."""
    if n < 2:
        return f"n = {n}: no test"
    dz = (_st.norm.ppf(1 - alpha / 2) + _st.norm.ppf(power)) / math.sqrt(n)
    return (
        f"with n = {n} paired subjects a two-sided test at alpha = {alpha:g} has {power:.0%} power "
        f"only for standardised effects |dz| >= {dz:.2f}"
    )


def _value(v) -> float:
    if v is None:
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def per_subject_values(
    rows: Iterable[Mapping], metric: str, method: str, exclude_subjects: Iterable[str] = ()
) -> dict[str, float]:
    """``{subject: mean of the finite values of metric}`` for one method (NaN if none finite)."""
    excl = set(map(str, exclude_subjects))
    acc: dict[str, list[float]] = {}
    for r in rows:
        if str(r.get("method")) != method or str(r.get("subject")) in excl:
            continue
        acc.setdefault(str(r.get("subject")), []).append(_value(r.get(metric)))
    out = {}
    for s, vals in acc.items():
        f = [v for v in vals if math.isfinite(v)]
        out[s] = float(np.mean(f)) if f else math.nan
    return out


def _mean_sd(x: np.ndarray) -> tuple[float, float]:
    if x.size == 0:
        return math.nan, math.nan
    return float(np.mean(x)), (float(np.std(x, ddof=1)) if x.size > 1 else math.nan)


def _call(fn, *args):
    """Run a scipy test; return (statistic, p, warning messages)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = fn(*args)
    msgs = sorted({str(w.message).split("\n")[0] for w in caught})
    return float(res.statistic), float(res.pvalue), msgs


def paired_test(
    a_vals: Mapping[str, float],
    b_vals: Mapping[str, float],
    *,
    metric: str = "",
    a: str = "proposed",
    b: str = "conventional",
    alpha: float = 0.05,
) -> dict:
    """The paired comparison of one metric given ``{subject: value}`` for each method."""
    both = sorted(set(a_vals) & set(b_vals))
    subjects = [s for s in both if math.isfinite(a_vals[s]) and math.isfinite(b_vals[s])]
    dropped = [s for s in both if s not in subjects]
    xa = np.array([a_vals[s] for s in subjects], dtype=float)
    xb = np.array([b_vals[s] for s in subjects], dtype=float)
    d = xa - xb
    n = int(d.size)
    notes: list[str] = []
    mean_a, sd_a = _mean_sd(xa)
    mean_b, sd_b = _mean_sd(xb)
    mean_d, sd_d = _mean_sd(d)
    w_stat = w_p = t_stat = t_p = math.nan
    if n < 2:
        notes.append(f"n = {n} < 2: no test (p = NaN)")
    elif np.all(d == 0):
        w_p = t_p = 1.0
        notes.append("all differences zero: p = 1.0 by convention (no test run)")
    else:
        w_stat, w_p, w_msgs = _call(_st.wilcoxon, d)
        t_stat, t_p, t_msgs = _call(_st.ttest_rel, xa, xb)
        if np.all(d == d[0]):
            notes.append("constant non-zero differences (sd = 0): t-test degenerate")
            t_msgs = [m for m in t_msgs if "Precision loss" not in m]
        n_zero = int(np.sum(d == 0))
        if n_zero:
            notes.append(f"Wilcoxon dropped {n_zero} zero difference(s)")
        notes += [f"wilcoxon: {m}" for m in w_msgs] + [f"t-test: {m}" for m in t_msgs]
    higher = metric in HIGHER_IS_BETTER
    ci = bootstrap_ci(d)
    lt, eq, gt = int(np.sum(d < 0)), int(np.sum(d == 0)), int(np.sum(d > 0))
    return {
        "metric": metric,
        "a": a,
        "b": b,
        "n": n,
        "subjects": subjects,
        "dropped": dropped,
        "a_values": xa.tolist(),
        "b_values": xb.tolist(),
        "diffs": d.tolist(),
        "mean_a": mean_a,
        "sd_a": sd_a,
        "mean_b": mean_b,
        "sd_b": sd_b,
        "mean_diff": mean_d,
        "sd_diff": sd_d,
        "a_lt_b": lt,
        "a_eq_b": eq,
        "a_gt_b": gt,
        "higher_is_better": higher,
        "a_better": gt if higher else lt,
        "a_worse": lt if higher else gt,
        "wilcoxon_stat": w_stat,
        "wilcoxon_p": w_p,
        "ttest_stat": t_stat,
        "ttest_p": t_p,
        "p": w_p,
        "alpha": alpha,
        "ci_low": ci[0],
        "ci_high": ci[1],
        "dz": mean_d / sd_d if n >= 2 and sd_d > 0 else math.nan,
        "rank_biserial": rank_biserial(d),
        "significant": bool(math.isfinite(w_p) and w_p < alpha),
        "notes": notes,
    }


def paired_tests(
    rows: Iterable[Mapping],
    metric_names: Iterable[str],
    a: str = "proposed",
    b: str = "conventional",
    *,
    alpha: float = 0.05,
    exclude_subjects: Iterable[str] = (),
) -> dict[str, dict]:
    """``{metric: paired_test(...)}`` for each metric (see the module doc for the rules)."""
    rows = list(rows)
    excl = tuple(exclude_subjects)
    out = {}
    for m in metric_names:
        out[m] = paired_test(
            per_subject_values(rows, m, a, excl), per_subject_values(rows, m, b, excl), metric=m, a=a, b=b, alpha=alpha
        )
    return out
