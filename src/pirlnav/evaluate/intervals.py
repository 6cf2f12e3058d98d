"""95% intervals that respect how ObjectNav results are grouped: episodes by house, runs by seed.

Episodes of one house share its layout, so they are not independent draws: a policy that does
well in a house does well on most of its episodes. Every interval here treats the house as the
unit of sampling with the cluster-robust (sandwich) standard error of a mean,

    SE^2 = G / (G - 1) * sum_g (sum_{i in g} (y_i - ybar))^2 / N^2,

G houses, N episodes, and Student's t with G - 1 degrees of freedom. With one episode per house
it is the ordinary standard error; when a house's episodes move together it is wider. It is
closed-form and exact to compute (a test checks it by hand), where a house-level bootstrap
would be random and slower for the same answer at G >= 40; with few houses the t's G - 1
degrees of freedom widen it as they should.

Seeds add their own variation: a seed that is better everywhere shifts every house alike,
which no pairing over episodes can see. An interval over seeds and houses adds the two
half-widths in quadrature (each at its own t), a slightly conservative sum since the
episode-level noise enters both.

`detectable` is the smallest true difference a comparison of this precision finds with 80%
power at the 5% level, (t_0.975 + t_0.8) * SE: what "inside the noise" means in points.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

POWER = 0.8
"""Power of the detectable difference."""
ALPHA = 0.05
"""Two-sided level of every interval and test."""


def t_critical(df: float, q: float = 1 - ALPHA / 2) -> float:
    """Student's t quantile (normal for infinite degrees of freedom); NaN for df < 1."""
    if not df >= 1:
        return float("nan")
    return float(stats.norm.ppf(q) if math.isinf(df) else stats.t.ppf(q, df))


def clustered_se(values: np.ndarray, clusters: np.ndarray) -> tuple[float, float, int]:
    """(mean, cluster-robust standard error, number of clusters) of per-episode `values`
    grouped by `clusters` (any hashable labels: the houses' scene ids). One cluster gives a
    NaN standard error: nothing says how houses vary."""
    v = np.asarray(values, np.float64)
    if len(v) == 0:
        return float("nan"), float("nan"), 0
    _, g = np.unique(np.asarray(clusters), return_inverse=True)
    n_groups = int(g.max()) + 1
    mean = float(v.mean())
    if n_groups < 2:
        return mean, float("nan"), n_groups
    sums = np.bincount(g, weights=v - mean, minlength=n_groups)
    se2 = n_groups / (n_groups - 1) * float(np.sum(sums**2)) / len(v) ** 2
    return mean, math.sqrt(se2), n_groups


def clustered_ci(values: np.ndarray, clusters: np.ndarray) -> tuple[float, float]:
    """Mean and 95% half-width over houses (clustered_se, t with G - 1 df)."""
    mean, se, groups = clustered_se(values, clusters)
    return mean, t_critical(groups - 1) * se


def seed_ci(values: np.ndarray) -> tuple[float, float]:
    """Mean and 95% half-width over seeds (t with seeds - 1 df; NaN for one seed)."""
    v = np.asarray(values, np.float64)
    if len(v) < 2:
        return float(v.mean()) if len(v) else float("nan"), float("nan")
    return float(v.mean()), t_critical(len(v) - 1) * float(v.std(ddof=1)) / math.sqrt(len(v))


def combined(*half_widths: float) -> float:
    """Half-widths of independent sources of variation added in quadrature (NaN ones left
    out; NaN when none is known)."""
    known = [h for h in half_widths if h == h]
    return math.sqrt(sum(h * h for h in known)) if known else float("nan")


def detectable(se: float, df: float) -> float:
    """Smallest difference found with 80% power by a two-sided 5% test of standard error
    `se` and `df` degrees of freedom: (t_0.975 + t_0.8) * se."""
    return (t_critical(df) + t_critical(df, POWER)) * se


def pooled_sd(*groups) -> tuple[float, int]:
    """(pooled standard deviation, its degrees of freedom) of several groups of values (e.g.
    each arm's success per seed), each group about its own mean; NaN with no degree of
    freedom."""
    groups = [np.asarray(g, np.float64) for g in groups]
    df = sum(len(g) - 1 for g in groups if len(g) > 1)
    if df < 1:
        return float("nan"), 0
    ss = sum(float(((g - g.mean()) ** 2).sum()) for g in groups if len(g) > 1)
    return math.sqrt(ss / df), df


def seeds_to_detect(
    effect: float,
    seed_sd: float,
    fixed_se: float = 0.0,
    fixed_df: float = math.inf,
    max_seeds: int = 100,
) -> int | None:
    """Seeds per arm at which a comparison of two arms over seeds finds a true difference of
    `effect` with 80% power at 5%: the difference of two means of n seeds each, standard
    deviation `seed_sd` per run (standard error seed_sd * sqrt(2 / n), 2n - 2 degrees of
    freedom), plus a part that more seeds do not shrink, `fixed_se` with `fixed_df` (the
    houses' part of the paired difference). None when `max_seeds` are not enough, or the
    fixed part alone hides the effect."""
    effect = abs(effect)
    if not (effect > 0 and seed_sd == seed_sd and fixed_se == fixed_se):
        return None
    for n in range(2, max_seeds + 1):
        se = math.sqrt(fixed_se**2 + 2 * seed_sd**2 / n)
        if detectable(se, min(fixed_df, 2 * n - 2)) <= effect:
            return n
    return None


def json_safe(obj):
    """`obj` with every NaN float replaced by None (JSON null: strict readers refuse NaN),
    through dicts, lists and tuples."""
    if isinstance(obj, float):
        return None if obj != obj else obj
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj
