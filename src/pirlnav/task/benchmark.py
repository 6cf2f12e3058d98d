"""Benchmark versions: what fixes a set of ObjectNav episodes (docs/benchmark.md).

A version names the house generator, the episode sampler and the sizes of its full val and
test splits. Its name travels with every episode file it makes (`benchmark` in the split's
`{split}.json.gz`) and with every evaluation of them (results.json), and results of two
versions are never compared as if equal. Each version stays reproducible bit for bit: a change
to houses or sampling is a new version, never an edit of an old one.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

from pirlnav.config import EpisodeConfig


@dataclass(frozen=True)
class Benchmark:
    """One benchmark version."""

    name: str
    generator: int
    """House generator version (sim.house.GENERATOR_VERSIONS)."""
    sampler: str
    """Episode sampler (EpisodeConfig.sampler)."""
    eval_houses: int
    """Houses of a full val or test split, per house preset."""
    eval_per_house: int
    """Episodes per house of a full val or test split."""
    rl_house_start: int
    """Index in the train split of the first house of RL's episodes. Demonstrations use the
    train houses from 0 on, so with a start past every demo house RL never trains on a demo's
    episode (v2: 500,000, half the split; v1: 0, where RL's episodes overlapped the demos')."""
    fe_style: str
    """The frontier expert's style for its demos (experts/frontier.FE_STYLES): v2's `stairs`
    crosses flights of stairs (98% of v2's cross-storey episodes against `grid`'s 68%)."""

    def episode_config(self, per_house: int = 20, goal_floor: str = "any") -> EpisodeConfig:
        """The sampler's settings (Habitat's numbers, EpisodeConfig's defaults)."""
        return EpisodeConfig(
            episodes_per_house=per_house, sampler=self.sampler, goal_floor=goal_floor
        )

    def split_size(self, split: str) -> tuple[int, int]:
        """(houses, episodes per house) of a split made with no size given: the full val or
        test split; a train split's default (400 houses x 20) otherwise."""
        return (self.eval_houses, self.eval_per_house) if split in ("val", "test") else (400, 20)

    def start(self, split: str, start: int | None) -> int:
        """The first house of a split's episodes: `start` when given; else for train the first
        of RL's houses (rl_house_start), for val and test 0."""
        if start is not None:
            return start
        return self.rl_house_start if split == "train" else 0


# fmt: off
BENCHMARKS = MappingProxyType({
    "v1": Benchmark("v1", generator=1, sampler="v1", eval_houses=10, eval_per_house=20,
                    rl_house_start=0, fe_style="grid"),
    "v2": Benchmark("v2", generator=2, sampler="habitat", eval_houses=50, eval_per_house=20,
                    rl_house_start=500_000, fe_style="stairs"),
})
# fmt: on
"""The versions, by name."""
DEFAULT_BENCHMARK = "v2"
"""The version new data is made for."""


def get_benchmark(name: str) -> Benchmark:
    """The version of a name; ValueError naming the known ones."""
    if name not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {name!r}; known: {', '.join(BENCHMARKS)}")
    return BENCHMARKS[name]


def benchmark_of_generator(version: int) -> str:
    """The benchmark whose houses a generator version makes."""
    for b in BENCHMARKS.values():
        if b.generator == version:
            return b.name
    raise ValueError(f"no benchmark uses house generator v{version}")


def dataset_benchmark(dataset) -> str | None:
    """The benchmark of an episode dataset: its file's `benchmark` key, else that of its
    embedded houses' generator (v1 files have no key); None for other scenes (HM3D) or when
    houses of several versions are mixed."""
    from pirlnav.task.episodes import parse_scene

    named = (dataset.header or {}).get("benchmark")
    if named in BENCHMARKS:
        return named
    versions = set()
    for scene in dataset.scenes:
        try:
            versions.add(parse_scene(scene)[2])
        except ValueError:
            return None
    return benchmark_of_generator(versions.pop()) if len(versions) == 1 else None


# fmt: off
HM3D_REFERENCE = MappingProxyType({
    "HM3D ObjectNav v1 val (published)": {"episodes": 2000, "houses": 20},
})
# fmt: on
"""Published numbers of HM3D ObjectNav v1 (objectnav_hm3d_v1, the 2022 challenge's) for the
stats table: 20 val scenes of 120 (80 train / 20 val / 20 test, aihabitat.org/challenge/2022),
2,000 val episodes (as reported by papers evaluating on it). Its distance distributions,
category shares and cross-floor share are not published; docs/benchmark.md measures them on
the 30 episodes of its public val_mini with `episodes stats`."""
