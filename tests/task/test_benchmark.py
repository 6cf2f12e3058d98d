"""Benchmark versions: v1 made again bit for bit, v2's episodes sampled by Habitat's rules with
balanced categories, RL's houses apart from the demos', and `episodes stats`."""

import gzip
import hashlib
import json
import math

import numpy as np
import pytest

from pirlnav.config import EpisodeConfig
from pirlnav.sim.generate import generate_house
from pirlnav.sim.house import _array_fields
from pirlnav.task.benchmark import BENCHMARKS, dataset_benchmark, get_benchmark
from pirlnav.task.dataset import dataset_from_house_seeds, read_dataset
from pirlnav.task.episodes import parse_scene, split_seeds, straightness_rate


def digest_house(house) -> str:
    h = hashlib.sha256()
    for name in _array_fields():
        h.update(np.ascontiguousarray(np.asarray(getattr(house, name))).tobytes())
    return h.hexdigest()[:16]


def test_v1_houses_and_episodes_are_made_again_bit_for_bit(tmp_path):
    # Digests of what the v1 generator and sampler made before v2 existed (commit 9fbc492).
    assert digest_house(generate_house("S", 1_000_000, version=1)) == "c22a5da339438ac4"
    assert digest_house(generate_house("M", 1_000_001, version=1)) == "3f9b76e6067eaf13"
    from pirlnav import api

    r = api.make_episodes(
        "val",
        house_preset="S",
        houses=2,
        per_house=20,
        out=tmp_path / "v1",
        data_dir=tmp_path,
        progress=False,
        benchmark="v1",
    )
    files = sorted((r.folder / "content").glob("*.json.gz"))
    digest = hashlib.sha256(b"".join(gzip.open(f).read() for f in files)).hexdigest()[:16]
    assert digest == "5a34878f62584e22"
    top = json.loads(gzip.open(r.path).read())
    assert "benchmark" not in top  # v1's files are as they always were
    assert dataset_benchmark(read_dataset(r.folder)) == "v1"  # known from the scene ids


def test_scene_ids_carry_the_house_generator_version():
    assert parse_scene("embedded/v1/S-000001") == ("S", 1, 1)
    assert parse_scene("data/scene_datasets/embedded/v2/M-000007.glb") == ("M", 7, 2)
    with pytest.raises(ValueError, match="known house generator"):
        parse_scene("embedded/v9/S-000001")
    assert generate_house("S", 1, version=2).version == 2
    with pytest.raises(ValueError, match="unknown house generator version"):
        generate_house("S", 1, version=3)


def test_habitat_straightness_rate():
    r = np.array([0.9, 0.98, 1.0, 1.05, 1.0999, 1.1, 2.0])
    rate = straightness_rate(r, 1.1)
    assert rate[0] == rate[1] == 0.0  # below 0.98 Habitat's formula would rise again
    assert rate[2] == pytest.approx(20 * 0.02**2) and rate[3] == pytest.approx(20 * 0.07**2)
    assert rate[4] == pytest.approx(20 * 0.1199**2) and rate[5] == rate[6] == 1.0


def test_habitat_numbers_are_the_episode_defaults():
    cfg, v2 = EpisodeConfig(), get_benchmark("v2")
    assert (cfg.min_distance, cfg.max_distance, cfg.straightness_ratio, cfg.island_radius) == (
        1.0,
        30.0,
        1.1,
        1.5,
    )
    assert cfg.sampler == v2.sampler == "habitat" and BENCHMARKS["v1"].sampler == "v1"
    assert v2.eval_houses >= 40 and v2.eval_houses * v2.eval_per_house >= 1000


@pytest.fixture(scope="module")
def v2_val(tmp_path_factory):
    cache = tmp_path_factory.mktemp("houses")  # v2's full S val split: 50 houses x 20
    return cache, dataset_from_house_seeds(cache, "S", split_seeds("val", 50), 20, workers=2)


def test_v2_episodes_follow_habitats_rules_and_balance_categories(v2_val):
    _, ds = v2_val
    assert len(ds.episodes) == 1000 and ds.header["benchmark"] == "v2"
    d = np.array([e.geodesic_distance for e in ds.episodes])
    ratio = d / np.array([e.euclidean_distance for e in ds.episodes])
    assert d.min() >= 1.0 and d.max() <= 30.0
    assert np.all(ratio >= 1.0 - 1e-6)  # to the view point the geodesic distance goes to
    assert np.mean(ratio < 1.1) < 0.2  # straight paths mostly rejected (v1: about half)
    counts = np.bincount(
        [
            ["chair", "bed", "plant", "toilet", "tv_monitor", "sofa"].index(e.object_category)
            for e in ds.episodes
        ],
        minlength=6,
    )
    assert counts.max() - counts.min() <= 2, counts  # equal by construction (the bar: 4 points)


def test_a_split_starts_with_the_episodes_of_its_smaller_self(v2_val):
    cache, ds = v2_val
    small = dataset_from_house_seeds(cache, "S", split_seeds("val", 5), 20, workers=1)
    key = lambda e: (e.episode_id, e.scene_id, e.object_category, tuple(e.start_position))  # noqa: E731
    assert [key(e) for e in small.episodes] == [key(e) for e in ds.episodes[: len(small.episodes)]]


def test_rl_houses_are_apart_from_the_demo_houses(tmp_path):
    from pirlnav import api
    from pirlnav.task.episodes import parse_scene_id

    v2 = get_benchmark("v2")
    r = api.make_episodes(
        "train",
        house_preset="S",
        houses=2,
        per_house=3,
        out=tmp_path / "rl",
        data_dir=tmp_path,
        progress=False,
    )
    seeds = {parse_scene_id(s)[1] for s in read_dataset(r.folder).scenes}
    assert min(seeds) == v2.rl_house_start
    demos = api.collect_demos(
        "sp", house_preset="S", num=4, per_house=2, envs=4, data_dir=tmp_path, progress=False
    )
    demo_seeds = set(demos.meta["houses"])
    assert max(demo_seeds) < v2.rl_house_start and demos.meta["benchmark"] == "v2"
    assert get_benchmark("v1").start("train", None) == 0  # v1's RL episodes overlapped the demos'


def test_episode_stats_json_and_table(tmp_path, capsys):
    from pirlnav.cli import main

    main(
        [
            "episodes",
            "--house-preset",
            "S",
            "--split",
            "val",
            "--houses",
            "6",
            "--out",
            str(tmp_path / "val"),
            "--data-dir",
            str(tmp_path),
        ]
    )
    capsys.readouterr()
    main(["episodes", "stats", str(tmp_path / "val"), "--json", "--data-dir", str(tmp_path)])
    s = json.loads(capsys.readouterr().out)
    assert s["episodes"] == 120 and s["houses"] == 6 and s["benchmark"] == "v2"
    assert sum(s["categories"].values()) == 120
    assert max(s["categories"].values()) - min(s["categories"].values()) <= 2
    for key in ("geodesic_distance", "geodesic_euclidean_ratio"):
        assert set(s[key]) >= {"min", "median", "p90", "max"}
    assert 1.0 <= s["geodesic_distance"]["min"] <= s["geodesic_distance"]["max"] <= 30.0
    assert s["cross_storey"] == 0.0  # S houses have one storey
    assert 0.0 <= s["goal_visible_at_start"] <= 1.0 and 0.0 <= s["share_ratio_below_1_1"] < 0.2
    main(
        [
            "episodes",
            "--house-preset",
            "S",
            "--split",
            "val",
            "--houses",
            "2",
            "--benchmark",
            "v1",
            "--out",
            str(tmp_path / "v1"),
            "--data-dir",
            str(tmp_path),
        ]
    )
    capsys.readouterr()
    main(
        [
            "episodes",
            "stats",
            str(tmp_path / "val"),
            "--against",
            str(tmp_path / "v1"),
            "--data-dir",
            str(tmp_path),
        ]
    )
    table = capsys.readouterr().out
    assert "| episodes | 120 | 40 | 2,000 |" in table and "ratio below 1.1" in table
    with pytest.raises(SystemExit) as exc:
        main(["episodes", "stats", "--data-dir", str(tmp_path)])
    assert exc.value.code == 2


def test_v2_stairs_risers_are_half_the_climb():
    from pirlnav.sim.categories import CATEGORY_ID
    from pirlnav.sim.navmesh import build_navgrid

    for seed in range(40):
        house = generate_house("M", seed)
        if house.num_storeys == 2:
            break
    nav = build_navgrid(house)
    box = house.instance_bbox[np.flatnonzero(house.instance_category == CATEGORY_ID["stairs"])[0]]
    inside = (
        ((np.arange(nav.shape[1]) + 0.5) * house.voxel_size + house.origin[0])[:, None]
        > box[0] + 0.05
    ) & (
        ((np.arange(nav.shape[1]) + 0.5) * house.voxel_size + house.origin[0])[:, None]
        < box[3] - 0.05
    )
    z = (np.arange(nav.shape[2]) + 0.5) * house.voxel_size + house.origin[2]
    inside = inside & (z[None] > box[2] + 0.05) & (z[None] < box[5] - 0.05)
    heights = np.unique(nav.height[:, inside][nav.navigable[:, inside]])
    rise = np.diff(heights) * house.voxel_size
    assert len(heights) >= 26 and np.allclose(rise, 0.1)  # 26 treads of 0.1 m
    assert nav.vertical and not build_navgrid(generate_house("M", seed, version=1)).vertical
    assert math.isclose(heights.max() * house.voxel_size + house.origin[1], house.floor_height(1))


def test_a_subset_spread_over_houses_keeps_every_house_and_balances_categories():
    from pirlnav.task.dataset import EpisodeDataset, spread_over_houses
    from pirlnav.task.episodes import Episode

    # 6 houses x 6 episodes; every house's first three are chairs, so "each house's first
    # episodes" (the old rule) would give 18 chairs of 18
    cats = ["chair", "chair", "chair", "bed", "sofa", "plant"]
    eps = [
        Episode(f"{h}-{j}", f"house{h}", np.zeros(3), 0.0, cats[j], 2.0)
        for h in range(6)
        for j in range(6)
    ]
    sub = spread_over_houses(EpisodeDataset(episodes=eps), 18)
    per_house = [sum(e.scene_id == f"house{h}" for e in sub.episodes) for h in range(6)]
    per_cat = {c: sum(e.object_category == c for e in sub.episodes) for c in set(cats)}
    assert per_house == [3] * 6
    assert sum(per_cat.values()) == 18 and max(per_cat.values()) - min(per_cat.values()) <= 1
    assert [e.episode_id for e in sub.episodes] == sorted(
        (e.episode_id for e in sub.episodes), key=lambda i: [int(x) for x in i.split("-")]
    )
    assert len(spread_over_houses(EpisodeDataset(episodes=eps), 100).episodes) == 36
