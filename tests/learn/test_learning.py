"""Learning works: PPO solves a tiny task, BC fits a handful of demos.

Each test would fail under a sign error in the surrogate, the advantage or the cross-entropy
(the policy would move away from what it should learn), unlike tests that only check that
weights moved.
"""

from dataclasses import asdict, replace

import numpy as np
import pytest
import torch

from pirlnav.experts.demos import DemoDataset
from pirlnav.learn.bc import BCTrainer
from pirlnav.learn.configs import BCConfig, PPOConfig
from pirlnav.learn.diagnose import demo_agreement
from pirlnav.learn.ppo import PPOTrainer
from pirlnav.policy.config import preset
from pirlnav.policy.net import ObjectNavPolicy
from pirlnav.sim.agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pirlnav.task.dataset import EpisodeDataset


@pytest.fixture(scope="module")
def stop_task(room, room_dataset):
    """Episodes that start on a view point of their goal: STOP at once is the best action
    (a per-step penalty makes every later STOP worth less, moving away can fail)."""
    eps = []
    for i, ep in enumerate(room_dataset.episodes):
        vp = room_dataset.goals_of(ep)[0].view_points
        eps.append(
            replace(
                ep, episode_id=f"s{i}", start_position=vp[i % len(vp)].copy(), geodesic_distance=0.0
            )
        )
    return EpisodeDataset(eps, dict(room_dataset.goals_by_category)), [room]


def random_bc_state(seed=0):
    policy = ObjectNavPolicy(preset("tiny"), torch.Generator().manual_seed(seed))
    return {"policy": policy.state_dict(), "policy_config": asdict(policy.cfg)}


def stats(metrics):
    return metrics["update_steps"] / max(metrics["episodes"], 1), metrics["rollout_success"]


def test_ppo_learns_to_stop_on_the_goal(stop_task):
    dataset, houses = stop_task
    cfg = PPOConfig(
        recipe="naive",
        num_envs=8,
        rollout_length=16,
        total_steps=10**6,
        final_lr=3e-3,
        entropy_coef=0.0,
        slack_reward=-0.1,
        seed=1,
    )
    tr = PPOTrainer(cfg, dataset, houses, random_bc_state())
    length0, _ = stats(tr.train_update())
    assert length0 > 2.5  # a random policy stops after about 6 steps
    for _ in range(40):
        m = tr.train_update()
    length, success = stats(m)
    assert length < 1.5 and success > 0.9, (length0, length, success)


def test_ppo_with_the_surrogate_sign_flipped_does_not_learn(stop_task, monkeypatch):
    """The learning test above can fail: with a reversed advantage it must."""
    import pirlnav.learn.updater as ppo

    dataset, houses = stop_task
    real = ppo.gae
    monkeypatch.setattr(
        ppo, "gae", lambda *a, **k: tuple(-x if i == 0 else x for i, x in enumerate(real(*a, **k)))
    )
    cfg = PPOConfig(
        recipe="naive",
        num_envs=8,
        rollout_length=16,
        total_steps=10**6,
        final_lr=3e-3,
        entropy_coef=0.0,
        slack_reward=-0.1,
        seed=1,
    )
    tr = PPOTrainer(cfg, dataset, houses, random_bc_state())
    for _ in range(41):
        m = tr.train_update()
    length, _ = stats(m)
    assert length > 2.5


def hand_demos(dataset: EpisodeDataset, n: int) -> DemoDataset:
    """n demos of a fixed, action-rich script (turns, forwards, stop), replayable anywhere
    in the open room (a blocked forward step simply does not move)."""
    script = np.array(
        [
            TURN_LEFT,
            MOVE_FORWARD,
            MOVE_FORWARD,
            TURN_RIGHT,
            TURN_RIGHT,
            MOVE_FORWARD,
            TURN_LEFT,
            MOVE_FORWARD,
            STOP,
        ],
        np.uint8,
    )
    eps = dataset.episodes[:n]
    offsets = np.arange(n + 1) * len(script)
    T = len(script)
    return DemoDataset(
        EpisodeDataset(list(eps), dict(dataset.goals_by_category)),
        np.tile(script, n),
        offsets,
        np.zeros(((T + 1) * n, 3), np.float32),
        np.zeros((T + 1) * n, np.float32),
        np.zeros(n, bool),
        {"inflection_coefficient": 1.0},
    )


def test_bc_overfits_a_handful_of_demos(room, room_dataset):
    demos = hand_demos(room_dataset, 4)
    cfg = BCConfig(
        num_envs=4, rollout_length=9, num_minibatches=1, total_steps=4 * 9 * 150, lr=3e-3, seed=0
    )
    tr = BCTrainer(cfg, demos, [room])
    first = tr.learn(tr.collect())
    for _ in range(tr.num_updates - 1):
        m = tr.learn(tr.collect())
    assert first["accuracy"] < 0.6
    assert m["accuracy"] > 0.97 and m["loss"] < 0.2, m
    # the agreement tool sees the same: the fitted policy agrees with its demos at every step
    agree = demo_agreement(tr.policy.eval(), demos, [room], num_envs=2)
    assert agree["accuracy"] > 0.95 and agree["per_action"]["STOP"]["accuracy"] == 1.0
    # and it STOPs where the expert does, nowhere else along the way
    assert agree["stop_probability_at_goal"] > 0.5 and agree["stop_probability_walking"] < 0.05
    assert agree["no_early_stop"] > 0.8


def test_agreement_scores_every_demo_step_once(room, room_dataset):
    demos = hand_demos(room_dataset, 5)
    policy = ObjectNavPolicy(preset("tiny"), torch.Generator().manual_seed(0)).eval()
    r = demo_agreement(policy, demos, [room], num_envs=3)  # 5 demos on 3 envs: some wrap
    assert (r["demos"], r["steps"]) == (5, 5 * 9)
    rows = np.array(r["confusion"]).sum(1)
    assert rows[STOP] == 5 and rows[MOVE_FORWARD] == 5 * 4 and rows[TURN_LEFT] == 5 * 2
    assert r["inflection_accuracy"] <= 1 and len(r["along_demo"]) == 4
    # an untrained policy STOPs anywhere: 8 walking steps per demo, each a chance to stop early
    p = r["stop_probability_walking"]
    assert 0.05 < p < 0.5 and r["no_early_stop"] == pytest.approx((1 - p) ** 8, rel=0.2)


def test_dapg_bc_term_fits_the_demos_during_rl(room, room_dataset):
    demos = hand_demos(room_dataset, 4)
    cfg = PPOConfig(
        recipe="dapg",
        num_envs=4,
        rollout_length=9,
        total_steps=10**6,
        critic_until=0.0,
        warmup_until=0.0,
        final_lr=3e-3,
        bc_envs=4,
        bc_loss_coef=5.0,
        bc_loss_decay=1.0,
        seed=0,
    )
    tr = PPOTrainer(cfg, room_dataset, [room], random_bc_state(), demos=demos)
    first = tr.train_update()
    for _ in range(60):
        m = tr.train_update()
    assert first["bc_loss"] > 1.0 and m["bc_loss"] < 0.3 * first["bc_loss"], (first, m)
    assert m["bc_loss_coef"] == 5.0
    with pytest.raises(ValueError, match="give --demos"):
        PPOTrainer(cfg, room_dataset, [room], random_bc_state())


def test_dapg_from_the_frame_cache_trains_the_same_weights(room, room_dataset, tmp_path):
    from pirlnav.learn.demo_frames import CachedReplayer

    demos = hand_demos(room_dataset, 4)
    cfg = PPOConfig(
        recipe="dapg",
        num_envs=4,
        rollout_length=9,
        total_steps=10**6,
        critic_until=0.0,
        warmup_until=0.0,
        bc_envs=4,
        seed=0,
    )
    state = random_bc_state()
    cached = PPOTrainer(cfg, room_dataset, [room], state, demos=demos, frames_root=tmp_path)
    replayed = PPOTrainer(cfg, room_dataset, [room], state, demos=demos)
    assert isinstance(cached.demo_replay, CachedReplayer) and any(tmp_path.iterdir())
    assert not isinstance(replayed.demo_replay, CachedReplayer)
    for _ in range(3):
        a, b = cached.train_update(), replayed.train_update()
        assert a["bc_loss"] == b["bc_loss"] > 0
    for (name, p), q in zip(
        cached.policy.state_dict().items(), replayed.policy.state_dict().values(), strict=True
    ):
        assert torch.equal(p, q), name
