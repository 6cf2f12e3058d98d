"""`pirlnav compare`: statistics over seeds and the paired difference, by hand; bad input."""

import json

import numpy as np
import pytest
from scipy import stats

from pirlnav.cli import main
from pirlnav.evaluate.compare import compare, finding, to_markdown


def write(folder, successes, categories=("bed", "bed", "sofa", "sofa"), order=None, per_house=2):
    detail = [
        {
            "scene_id": f"embedded/v1/S-{i // per_house:06d}",
            "episode_id": str(i % per_house),
            "category": c,
            "success": float(s),
        }
        for i, (s, c) in enumerate(zip(successes, categories))
    ]
    if order:
        detail = [detail[i] for i in order]
    folder.mkdir(parents=True)
    (folder / "results.json").write_text(json.dumps({"episodes_detail": detail}))
    return folder


def clustered_half(d, per_house=2):
    """95% half-width of the mean of per-episode d over houses of `per_house` consecutive
    episodes, by hand: sqrt(G / (G - 1) * sum of squared per-house residual sums) / N, t."""
    d = np.asarray(d, float)
    sums = (d - d.mean()).reshape(-1, per_house).sum(axis=1)
    g = len(sums)
    return stats.t.ppf(0.975, g - 1) * np.sqrt(g / (g - 1) * np.sum(sums**2)) / len(d)


def test_seed_means_intervals_and_the_paired_difference_by_hand(tmp_path):
    a = [write(tmp_path / "a0", [1, 0, 0, 0]), write(tmp_path / "a1", [1, 1, 0, 0])]
    b = [
        write(tmp_path / "b0", [1, 1, 1, 0], order=(3, 2, 1, 0)),  # joined by key
        write(tmp_path / "b1", [0, 1, 1, 1]),
    ]
    r = compare({"a": a, "b": b})
    ra, rb = r["arms"]["a"], r["arms"]["b"]
    assert r["episodes"] == 4 and ra["success_per_seed"] == [0.25, 0.5]
    half = stats.t.ppf(0.975, 1) * np.std([0.25, 0.5], ddof=1) / np.sqrt(2)
    assert ra["success"] == pytest.approx(0.375) and ra["success_ci95"] == pytest.approx(half)
    assert ra["per_category"] == {"bed": 0.75, "sofa": 0.0}
    # episode means over seeds: a (1, .5, 0, 0), b (.5, 1, 1, .5); differences (-.5, .5, 1, .5)
    d = np.array([-0.5, 0.5, 1.0, 0.5])
    assert rb["paired_vs_first"]["mean"] == pytest.approx(d.mean())
    # two houses of two episodes: residual sums -0.75 and +0.75, SE = sqrt(2 * 1.125) / 4
    assert rb["paired_vs_first"]["ci95"] == pytest.approx(clustered_half(d))
    assert rb["paired_vs_first"]["ci95"] == pytest.approx(stats.t.ppf(0.975, 1) * 0.375)
    assert "paired_vs_first" not in ra
    md = to_markdown(r)
    assert f"| b | 2 | 75.0 / 75.0 | 75.0 ± 0.0 | +37.5 ± {100 * clustered_half(d):.1f} | " in md


def test_the_difference_over_seeds_counts_how_runs_vary_with_their_seed(tmp_path):
    """Two runs of arm a, one good everywhere and one bad everywhere: per episode, b beats a's
    seed mean clearly (paired interval above 0), but a's own seeds spread as far, so over
    seeds the difference is noise. Welch's interval is scipy's. One episode per house: the
    clustered interval is the ordinary one (at t with 7 df)."""
    cats = ("bed",) * 8
    w = lambda name, s: write(tmp_path / name, s, cats, per_house=1)  # noqa: E731
    a = [w("a0", [1, 1, 1, 0, 1, 1, 1, 0]), w("a1", [0] * 8), w("a2", [1, 1, 0, 0] * 2)]
    b = [w("b0", [1, 1, 1, 0] * 2), w("b1", [1] * 8)]
    r = compare({"a": a, "b": b})
    rb = r["arms"]["b"]
    assert r["houses"] == 8
    seeds = stats.ttest_ind([0.75, 1.0], [0.75, 0.0, 0.5], equal_var=False)
    low, high = seeds.confidence_interval(0.95)
    assert rb["seeds_vs_first"]["mean"] == pytest.approx((low + high) / 2)
    assert rb["seeds_vs_first"]["ci95"] == pytest.approx((high - low) / 2)
    assert rb["seeds_vs_first"]["ci95"] > rb["seeds_vs_first"]["mean"]  # over seeds: noise
    p = rb["paired_vs_first"]
    d = np.array([1, 1, 1, 0.5] * 2) - np.array([2, 2, 1, 0] * 2) / 3
    assert p["ci95"] == pytest.approx(stats.t.ppf(0.975, 7) * d.std(ddof=1) / np.sqrt(8))
    assert p["mean"] > p["ci95"]  # per episode: clear
    assert p["detectable"] == pytest.approx(
        (stats.t.ppf(0.975, 7) + stats.t.ppf(0.8, 7)) * d.std(ddof=1) / np.sqrt(8)
    )
    total = rb["total_vs_first"]
    assert total["ci95"] == pytest.approx(np.hypot(p["ci95"], rb["seeds_vs_first"]["ci95"]))
    assert total["detectable"] > p["detectable"]  # seeds add their own noise
    assert (
        f"| b | 2 | 75.0 / 100.0 | 87.5 ± {100 * rb['success_ci95_total']:.1f} | +45.8 ± "
        in to_markdown(r)
    )
    one = compare({"a": a[:1], "b": b})["arms"]["b"]
    assert "seeds_vs_first" not in one and "total_vs_first" not in one  # one seed of a


def test_gains_and_their_difference_are_paired_over_episodes(tmp_path):
    """Two BCs and an RL run from each: the gain is RL's per-episode success minus its own
    BC's, and a gain against the first gain is the per-episode difference in differences."""
    bc1, rl1 = write(tmp_path / "bc1", [0, 0, 1, 0]), write(tmp_path / "rl1", [1, 1, 1, 0])
    bc2 = write(tmp_path / "bc2", [1, 0, 1, 1])
    rl2 = [write(tmp_path / "rl2a", [1, 0, 1, 1]), write(tmp_path / "rl2b", [1, 1, 1, 1])]
    r = compare(
        {"bc1": [bc1], "rl1": [rl1], "bc2": [bc2], "rl2": rl2}, [("rl1", "bc1"), ("rl2", "bc2")]
    )
    g1, g2 = r["gains"]
    se = clustered_half  # 4 episodes in 2 houses
    assert (g1["to"], g1["from"]) == ("rl1", "bc1") and "vs_first" not in g1
    assert g1["mean"] == pytest.approx(0.5) and g1["ci95"] == pytest.approx(se([1, 1, 0, 0]))
    d2 = [0, 0.5, 0, 0]  # rl2's episode means (1, .5, 1, 1) minus bc2's
    assert g2["mean"] == pytest.approx(0.125) and g2["ci95"] == pytest.approx(se(d2))
    dd = np.subtract(d2, [1, 1, 0, 0])
    assert g2["vs_first"]["mean"] == pytest.approx(dd.mean())
    assert g2["vs_first"]["ci95"] == pytest.approx(se(dd))
    md = to_markdown(r)
    assert "| rl1 − bc1 | +50.0 ± " in md
    assert f"| rl2 − bc2 | +12.5 ± {100 * se(d2):.1f} | -37.5 ± " in md
    assert "gains" not in compare({"bc1": [bc1], "rl1": [rl1]})


def test_bad_inputs_are_one_line(tmp_path, bad):
    write(tmp_path / "a", [1, 0, 0, 0])
    write(tmp_path / "c", [1, 0, 0], categories=("bed", "bed", "sofa"))

    bad(
        ["compare", "--arm", f"a={tmp_path / 'a'}", "--arm", f"c={tmp_path / 'c'}"],
        "not the same episodes",
    )
    bad(["compare", "--arm", f"a={tmp_path / 'none'}"], "no results.json")
    bad(["compare", "--arm", "a"], "expected NAME=EVAL")
    bad(["compare", "--arm", f"a={tmp_path / 'a'}", "--gain", "a"], "expected ARM=FROM_ARM")
    bad(["compare", "--arm", f"a={tmp_path / 'a'}", "--gain", "a=bc"], "no arm named 'bc'")
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "results.json").write_text("{}")
    bad(["compare", "--arm", f"x={tmp_path / 'x'}"], "not a `pirlnav eval` results.json")
    main(["compare", "--arm", f"a={tmp_path / 'a'}", "--json", str(tmp_path / "out.json")])
    text = (tmp_path / "out.json").read_text()
    arm = json.loads(text)["arms"]["a"]
    assert arm["success"] == 0.25 and arm["success_ci95"] is None  # one seed: null, not NaN
    assert "NaN" not in text  # strict JSON readers refuse NaN


def test_an_over_seeds_difference_says_how_many_seeds_would_find_it(tmp_path):
    from pirlnav.evaluate.intervals import pooled_sd, seeds_to_detect

    cats = ("bed",) * 8
    w = lambda name, s: write(tmp_path / name, s, cats, per_house=1)  # noqa: E731
    a = [w("a0", [1, 0, 0, 0] * 2), w("a1", [1, 1, 0, 0] * 2)]
    b = [w("b0", [1, 1, 1, 0] * 2), w("b1", [1, 1, 0, 1] * 2)]
    r = compare({"a": a, "b": b})
    total = r["arms"]["b"]["total_vs_first"]
    sd, _ = pooled_sd([0.25, 0.5], [0.75, 0.75])
    assert total["seed_sd"] == pytest.approx(sd)
    p = r["arms"]["b"]["paired_vs_first"]
    assert total["seeds_needed"] == seeds_to_detect(0.375, sd, p["se"], 7)
    assert total["seeds_needed"] is not None and total["seeds_needed"] >= 2
    assert f"| {total['seeds_needed']} |" in to_markdown(r)


def test_a_finding_reads_holds_does_not_hold_or_the_resolution():
    assert finding({"mean": 0.10, "ci95": 0.06, "detectable": 0.09}) == "holds"
    assert finding({"mean": -0.10, "ci95": 0.06, "detectable": 0.09}) == "does not hold"
    assert finding({"mean": 0.02, "ci95": 0.06, "detectable": 0.087}) == "smaller than 8.7 points"
    assert finding({"mean": 0.06, "ci95": 0.06, "detectable": 0.09}).startswith("smaller")  # edge
    assert finding({"mean": 0.1, "ci95": None}) == "" and finding(None) == ""
