"""Teleop fixtures: a small episode split whose first episode the SP expert solves."""

import pytest

from pirlnav.config import SimConfig
from pirlnav.experts.collect import run_expert
from pirlnav.sim.agent import ACTION_NAMES
from pirlnav.sim.generate import load_or_generate
from pirlnav.task.dataset import EpisodeDataset, dataset_from_houses, write_dataset
from pirlnav.task.episodes import split_seeds


@pytest.fixture(scope="session")
def teleop_data(tmp_path_factory):
    """(data dir with houses/, episodes folder, SP action names of its first episode): six
    episodes of two S train houses, the shortest SP-solved one moved first."""
    data = tmp_path_factory.mktemp("teleop")
    houses = [load_or_generate(data / "houses", "S", s) for s in split_seeds("train", 2)]
    dataset, houses = dataset_from_houses(houses, 3)
    demos = run_expert("sp", dataset, houses, SimConfig(height=8, width=8), num_envs=6)
    ok = [i for i, d in enumerate(demos) if d.success]
    first = min(ok, key=lambda i: len(demos[i].actions))
    order = [first] + [i for i in range(len(demos)) if i != first]
    ordered = EpisodeDataset([dataset.episodes[i] for i in order], dataset.goals_by_category)
    folder = data / "episodes" / "S" / "train"
    write_dataset(ordered, folder, "train")
    actions = [ACTION_NAMES[a] for a in demos[first].actions]
    return data, folder, actions
