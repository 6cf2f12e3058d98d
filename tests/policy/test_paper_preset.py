"""The paper's policy (ResNet-50-GN, 32 base planes, GRU 2x2048) really trains: one BC update
through BCTrainer and one PPO update through PPOTrainer, at a tiny batch on the CPU.

REFERENCE.md "Policy": about 49M parameters. The batches are 2 envs x 2 steps of 256x256 RGB:
what is checked is that the full-size network goes through the trainers' update paths (the
encoder's backward in BC, the frozen-encoder GRU path of the pirlnav recipe in PPO), not speed.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from pirlnav.experts.demos import DemoDataset
from pirlnav.learn.bc import BCTrainer
from pirlnav.learn.configs import BCConfig, PPOConfig
from pirlnav.learn.ppo import PPOTrainer
from pirlnav.sim.agent import MOVE_FORWARD, STOP, TURN_LEFT
from pirlnav.task.dataset import EpisodeDataset

PAPER_PARAMETERS = 49e6
"""REFERENCE.md "Policy": about 49 M parameters in total."""


def two_demos(dataset: EpisodeDataset) -> DemoDataset:
    """Two 3-step scripted demos (turn, forward, stop) in the open test room."""
    script = np.array([TURN_LEFT, MOVE_FORWARD, STOP], np.uint8)
    n, t = 2, len(script)
    return DemoDataset(
        EpisodeDataset(list(dataset.episodes[:n]), dict(dataset.goals_by_category)),
        np.tile(script, n),
        np.arange(n + 1) * t,
        np.zeros(((t + 1) * n, 3), np.float32),
        np.zeros((t + 1) * n, np.float32),
        np.zeros(n, bool),
        {"inflection_coefficient": 1.0},
    )


def flat(policy) -> torch.Tensor:
    """All weights in one vector (a copy)."""
    return torch.cat([p.detach().flatten() for p in policy.parameters()]).clone()


@pytest.fixture(scope="module")
def bc_trainer(room, room_dataset):
    """A BC trainer of the paper's policy: 2 envs x 2 steps per update, one minibatch."""
    cfg = BCConfig(
        policy_preset="paper",
        num_envs=2,
        rollout_length=2,
        num_minibatches=1,
        total_steps=40,
        device="cpu",
    )
    t0 = time.perf_counter()
    tr = BCTrainer(cfg, two_demos(room_dataset), [room])
    print(f"paper BCTrainer built in {time.perf_counter() - t0:.1f} s")
    return tr


def test_paper_preset_has_about_49m_parameters(bc_trainer):
    n = sum(p.numel() for p in bc_trainer.policy.parameters())
    assert abs(n - PAPER_PARAMETERS) < 0.05 * PAPER_PARAMETERS, n  # within 5%
    cfg = bc_trainer.policy_cfg
    assert (cfg.encoder, cfg.base_planes, cfg.groups, cfg.image_size) == (
        "resnet50_gn",
        32,
        16,
        256,
    )
    assert (cfg.rnn_layers, cfg.hidden_size) == (2, 2048)


def test_paper_preset_one_bc_update(bc_trainer):
    before = flat(bc_trainer.policy)
    t0 = time.perf_counter()
    m = bc_trainer.learn(bc_trainer.collect())
    print(f"paper BC update (2 envs x 2 steps) in {time.perf_counter() - t0:.1f} s")
    after = flat(bc_trainer.policy)
    assert np.isfinite(m["loss"]) and torch.isfinite(after).all()
    assert not torch.equal(before, after)
    enc = torch.cat([p.detach().flatten() for p in bc_trainer.policy.visual_encoder.parameters()])
    assert not torch.equal(enc, before[: enc.numel()])  # BC trains the ResNet too


def test_paper_preset_one_ppo_update_from_the_bc_weights(bc_trainer, room, room_dataset):
    cfg = PPOConfig(
        recipe="pirlnav",
        policy_preset="paper",
        num_envs=2,
        rollout_length=2,
        num_minibatches=1,
        ppo_epochs=1,
        total_steps=40,
        critic_until=0.0,
        warmup_until=0.0,
    )
    t0 = time.perf_counter()
    tr = PPOTrainer(cfg, room_dataset, [room], bc_trainer.state_dict())
    t1 = time.perf_counter()
    groups = {
        g: torch.cat([p.detach().flatten() for p in ps]).clone()
        for g, ps in tr.policy.parameter_groups().items()
    }
    m = tr.train_update()
    print(f"paper PPOTrainer built in {t1 - t0:.1f} s, update in {time.perf_counter() - t1:.1f} s")
    after = {
        g: torch.cat([p.detach().flatten() for p in ps])
        for g, ps in tr.policy.parameter_groups().items()
    }
    assert all(torch.isfinite(v).all() for v in after.values()) and np.isfinite(m["value_loss"])
    for g in ("rnn", "actor", "critic"):  # phase 2 of the pirlnav recipe: these train
        assert not torch.equal(groups[g], after[g]), g
    for g in ("visual_encoder", "embeddings"):  # frozen throughout (REFERENCE.md)
        assert torch.equal(groups[g], after[g]), g
