"""Intervals clustered by house, by hand: one where clustering widens the interval, one where
it cannot (one episode per house), and the smallest detectable difference."""

import math

import numpy as np
import pytest
from scipy import stats

from pirlnav.evaluate.intervals import (
    clustered_ci,
    clustered_se,
    combined,
    detectable,
    json_safe,
    seed_ci,
)


def test_clustering_widens_the_interval_when_a_house_decides_its_episodes():
    # House A solves all 4, house B none, house C half: 12 episodes, mean 0.5.
    y = [1, 1, 1, 1, 0, 0, 0, 0, 1, 0, 1, 0]
    houses = ["A"] * 4 + ["B"] * 4 + ["C"] * 4
    mean, se, groups = clustered_se(y, houses)
    # Residual sums per house: A +2, B -2, C 0; SE^2 = G/(G-1) * 8 / 12^2 = 1.5 * 8 / 144.
    assert (mean, groups) == (0.5, 3)
    assert se == pytest.approx(math.sqrt(1.5 * 8 / 144))
    iid = np.std(y, ddof=1) / math.sqrt(len(y))  # 0.151: what the episodes alone would say
    assert se > 1.9 * iid
    _, half = clustered_ci(y, houses)
    assert half == pytest.approx(stats.t.ppf(0.975, 2) * math.sqrt(1.5 * 8 / 144))


def test_with_one_episode_per_house_clustering_cannot_widen_it():
    y = np.array([1, 0, 1, 1, 0, 1, 0, 1.0])
    mean, se, groups = clustered_se(y, np.arange(len(y)))
    assert groups == 8 and mean == y.mean()
    assert se == pytest.approx(np.std(y, ddof=1) / math.sqrt(len(y)))  # the ordinary SE
    # Episodes that vary inside every house alike (each house half solved) cluster to less.
    same = np.array([1, 0] * 4)
    assert clustered_se(same, np.repeat(np.arange(4), 2))[1] == 0.0


def test_one_house_or_one_seed_has_no_interval():
    assert math.isnan(clustered_se([1, 0, 1], ["A", "A", "A"])[1])
    assert math.isnan(seed_ci([0.5])[1])
    assert seed_ci([0.25, 0.5])[1] == pytest.approx(
        stats.t.ppf(0.975, 1) * np.std([0.25, 0.5], ddof=1) / math.sqrt(2)
    )


def test_detectable_difference_is_about_2_8_standard_errors():
    assert detectable(0.01, float("inf")) == pytest.approx((1.959964 + 0.841621) * 0.01, rel=1e-5)
    assert detectable(0.01, 9) == pytest.approx(
        (stats.t.ppf(0.975, 9) + stats.t.ppf(0.8, 9)) * 0.01
    )


def test_combined_half_widths_and_json_safe():
    assert combined(3.0, 4.0) == 5.0 and combined(3.0, float("nan")) == 3.0
    assert math.isnan(combined(float("nan")))
    assert json_safe({"a": [float("nan"), 1.0], "b": (2, float("nan"))}) == {
        "a": [None, 1.0],
        "b": [2, None],
    }


def test_pooled_sd_is_each_group_about_its_own_mean():
    from pirlnav.evaluate.intervals import pooled_sd

    sd, df = pooled_sd([0.1, 0.3], [0.5, 0.6, 0.7])
    assert df == 3 and sd == pytest.approx(np.sqrt((0.02 + 0.02) / 3))
    assert pooled_sd([0.4], [0.5])[1] == 0  # one seed each: no spread known


def test_seeds_to_detect_is_the_first_count_whose_detectable_difference_is_small_enough():
    from pirlnav.evaluate.intervals import detectable, seeds_to_detect

    n = seeds_to_detect(0.10, 0.05)
    assert detectable(0.05 * np.sqrt(2 / n), 2 * n - 2) <= 0.10
    assert detectable(0.05 * np.sqrt(2 / (n - 1)), 2 * n - 4) > 0.10  # one fewer is not enough
    # a larger spread or a smaller effect needs more seeds (half the effect: about 4x as many
    # once t is near normal; 6 -> 17 here, t at 10 df being wider than at 32)
    assert seeds_to_detect(0.10, 0.08) > n and seeds_to_detect(0.05, 0.05) > 2 * n
    # the houses' part does not shrink with seeds: an effect below its own floor never shows
    assert seeds_to_detect(0.05, 0.05, fixed_se=0.03) is None
    assert seeds_to_detect(0.10, 0.05, fixed_se=0.02, fixed_df=49) > n
    assert seeds_to_detect(0.0, 0.05) is None and seeds_to_detect(0.1, float("nan")) is None
