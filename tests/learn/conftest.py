"""Fixtures of the learning tests: a small generated world with a random BC checkpoint."""

from dataclasses import asdict

import pytest
import torch

from pirlnav.layout import load_checkpoint, save_atomic
from pirlnav.task.dataset import read_dataset
from pirlnav.task.env import load_houses


@pytest.fixture(scope="session")
def ppo_world(tmp_path_factory):
    """Three generated houses with 18 training episodes and a random tiny BC checkpoint."""
    from pirlnav.cli import main
    from pirlnav.policy.config import preset
    from pirlnav.policy.net import ObjectNavPolicy

    root = tmp_path_factory.mktemp("ddppo")
    main(
        [
            "episodes",
            "--data-dir",
            str(root),
            "--split",
            "train",
            "--houses",
            "3",
            "--per-house",
            "6",
        ]
    )
    folder = root / "episodes" / "v2" / "S" / "train"
    dataset = read_dataset(folder)
    policy = ObjectNavPolicy(preset("tiny"), torch.Generator().manual_seed(3))
    save_atomic(
        {"policy": policy.state_dict(), "policy_config": asdict(policy.cfg)}, root / "bc.pt"
    )
    return {
        "root": root,
        "folder": folder,
        "dataset": dataset,
        "houses": load_houses(dataset, root / "houses"),
        "bc": load_checkpoint(root / "bc.pt"),
    }
