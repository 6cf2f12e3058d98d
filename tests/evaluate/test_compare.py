"""`pirlnav compare`: statistics over seeds and the paired difference, by hand; bad input."""

import json

import numpy as np
import pytest
from scipy import stats

from pirlnav.cli import main
from pirlnav.evaluate.compare import compare, to_markdown


def write(folder, successes, categories=("bed", "bed", "sofa", "sofa"), order=None):
    detail = [{"scene_id": f"embedded/v1/S-00000{i // 2}", "episode_id": str(i % 2),
               "category": c, "success": float(s)}
              for i, (s, c) in enumerate(zip(successes, categories))]  # fmt: skip
    if order:
        detail = [detail[i] for i in order]
    folder.mkdir(parents=True)
    (folder / "results.json").write_text(json.dumps({"episodes_detail": detail}))
    return folder


def test_seed_means_intervals_and_the_paired_difference_by_hand(tmp_path):
    a = [write(tmp_path / "a0", [1, 0, 0, 0]), write(tmp_path / "a1", [1, 1, 0, 0])]
    b = [write(tmp_path / "b0", [1, 1, 1, 0], order=(3, 2, 1, 0)),  # joined by key
         write(tmp_path / "b1", [0, 1, 1, 1])]
    r = compare({"a": a, "b": b})
    ra, rb = r["arms"]["a"], r["arms"]["b"]
    assert r["episodes"] == 4 and ra["success_per_seed"] == [0.25, 0.5]
    half = stats.t.ppf(0.975, 1) * np.std([0.25, 0.5], ddof=1) / np.sqrt(2)
    assert ra["success"] == pytest.approx(0.375) and ra["success_ci95"] == pytest.approx(half)
    assert ra["per_category"] == {"bed": 0.75, "sofa": 0.0}
    # episode means over seeds: a (1, .5, 0, 0), b (.5, 1, 1, .5); differences (-.5, .5, 1, .5)
    d = np.array([-0.5, 0.5, 1.0, 0.5])
    assert rb["paired_vs_first"]["mean"] == pytest.approx(d.mean())
    assert rb["paired_vs_first"]["ci95"] == pytest.approx(1.96 * d.std(ddof=1) / 2)
    assert "paired_vs_first" not in ra
    md = to_markdown(r)
    assert "| b | 2 | 75.0 / 75.0 | 75.0 ± 0.0 | +37.5 ± " in md


def test_the_difference_over_seeds_counts_how_runs_vary_with_their_seed(tmp_path):
    """Two runs of arm a, one good everywhere and one bad everywhere: per episode, b beats a's
    seed mean clearly (paired interval above 0), but a's own seeds spread as far, so over
    seeds the difference is noise. Welch's interval is scipy's."""
    a = [write(tmp_path / "a0", [1, 1, 1, 0]), write(tmp_path / "a1", [0, 0, 0, 0]),
         write(tmp_path / "a2", [1, 1, 0, 0])]
    b = [write(tmp_path / "b0", [1, 1, 1, 0]), write(tmp_path / "b1", [1, 1, 1, 1])]
    r = compare({"a": a, "b": b})
    rb = r["arms"]["b"]
    seeds = stats.ttest_ind([0.75, 1.0], [0.75, 0.0, 0.5], equal_var=False)
    low, high = seeds.confidence_interval(0.95)
    assert rb["seeds_vs_first"]["mean"] == pytest.approx((low + high) / 2)
    assert rb["seeds_vs_first"]["ci95"] == pytest.approx((high - low) / 2)
    assert rb["seeds_vs_first"]["ci95"] > rb["seeds_vs_first"]["mean"]  # over seeds: noise
    assert rb["paired_vs_first"]["mean"] > rb["paired_vs_first"]["ci95"]  # per episode: clear
    assert "| b | 2 | 75.0 / 100.0 | 87.5 ± 158.8 | +45.8 ± " in to_markdown(r)
    one = compare({"a": a[:1], "b": b})["arms"]["b"]
    assert "seeds_vs_first" not in one  # one seed of a: no interval over seeds


def test_gains_and_their_difference_are_paired_over_episodes(tmp_path):
    """Two BCs and an RL run from each: the gain is RL's per-episode success minus its own
    BC's, and a gain against the first gain is the per-episode difference in differences."""
    bc1, rl1 = write(tmp_path / "bc1", [0, 0, 1, 0]), write(tmp_path / "rl1", [1, 1, 1, 0])
    bc2 = write(tmp_path / "bc2", [1, 0, 1, 1])
    rl2 = [write(tmp_path / "rl2a", [1, 0, 1, 1]), write(tmp_path / "rl2b", [1, 1, 1, 1])]
    r = compare({"bc1": [bc1], "rl1": [rl1], "bc2": [bc2], "rl2": rl2},
                [("rl1", "bc1"), ("rl2", "bc2")])
    g1, g2 = r["gains"]
    se = lambda d: 1.96 * np.std(d, ddof=1) / 2  # noqa: E731 -- 4 episodes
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


def test_bad_inputs_are_one_line(tmp_path, capsys):
    write(tmp_path / "a", [1, 0, 0, 0])
    write(tmp_path / "c", [1, 0, 0], categories=("bed", "bed", "sofa"))

    def bad(argv, match):
        with pytest.raises(SystemExit) as exc:
            main(["compare", *argv])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and match in err and len(err.strip().splitlines()) == 1, err

    bad(["--arm", f"a={tmp_path / 'a'}", "--arm", f"c={tmp_path / 'c'}"], "not the same episodes")
    bad(["--arm", f"a={tmp_path / 'none'}"], "no results.json")
    bad(["--arm", "a"], "expected NAME=EVAL")
    bad(["--arm", f"a={tmp_path / 'a'}", "--gain", "a"], "expected ARM=FROM_ARM")
    bad(["--arm", f"a={tmp_path / 'a'}", "--gain", "a=bc"], "no arm named 'bc'")
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "results.json").write_text("{}")
    bad(["--arm", f"x={tmp_path / 'x'}"], "not a `pirlnav eval` results.json")
    main(["compare", "--arm", f"a={tmp_path / 'a'}", "--json", str(tmp_path / "out.json")])
    text = (tmp_path / "out.json").read_text()
    arm = json.loads(text)["arms"]["a"]
    assert arm["success"] == 0.25 and arm["success_ci95"] is None  # one seed: null, not NaN
    assert "NaN" not in text  # strict JSON readers refuse NaN
