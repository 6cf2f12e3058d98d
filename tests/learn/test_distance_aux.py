"""The goal-distance head (learn/distance_aux.py): it leaves the rest of the policy as it was,
BC with its loss learns the distance, and `agreement` reports the head's error."""

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from test_learning import hand_demos

from pirlnav.learn.bc import BCTrainer
from pirlnav.learn.configs import BCConfig
from pirlnav.learn.diagnose import demo_agreement
from pirlnav.learn.distance_aux import DISTANCE_BINS, distance_errors, distance_loss
from pirlnav.policy.config import preset
from pirlnav.policy.net import ObjectNavPolicy, load_policy_weights


def test_distance_loss_and_errors_by_hand():
    d = torch.tensor([1.0, 3.0, math.inf])
    loss, err = distance_loss(torch.log1p(torch.tensor([1.0, 3.0, 5.0])), d)
    assert float(loss) == pytest.approx(0.0, abs=1e-7)
    assert float(err) == pytest.approx(0.0, abs=1e-6)
    loss, err = distance_loss(torch.log1p(torch.tensor([2.0, 3.0, 0.0])), d)
    # log(3) - log(2) = 0.405 < 1: smooth L1 is half its square, averaged over 2 finite steps
    assert float(loss) == pytest.approx(0.5 * math.log(1.5) ** 2 / 2, rel=1e-5)
    assert float(err) == pytest.approx(0.5, rel=1e-5)  # |2 - 1| and 0, over the finite two
    rows = distance_errors(np.array([0.5, 1.5, 9.0, 2.0]), np.array([0.0, 1.0, 10.0, np.inf]))
    assert [r["steps"] for r in rows] == [1, 1, 0, 0, 1] and len(rows) == len(DISTANCE_BINS) - 1
    assert rows[0]["mae"] == pytest.approx(0.5) and rows[4]["mae"] == pytest.approx(1.0)
    assert rows[2]["mae"] is None


def test_the_head_leaves_the_rest_of_the_policy_as_it_was():
    plain = ObjectNavPolicy(preset("tiny"), torch.Generator().manual_seed(4))
    headed = ObjectNavPolicy(
        replace(preset("tiny"), distance_head=True), torch.Generator().manual_seed(4)
    )
    a, b = plain.state_dict(), headed.state_dict()
    assert set(b) - set(a) == {"distance_head.weight", "distance_head.bias"}
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="no distance head"):
        plain.goal_distance(torch.zeros(1, plain.cfg.hidden_size))
    # A BC without the head loads into one with it (DAgger with the loss); the head stays fresh.
    load_policy_weights(headed, a)
    assert torch.equal(headed.state_dict()["distance_head.weight"], b["distance_head.weight"])
    with pytest.raises(ValueError, match="do not match"):
        load_policy_weights(headed, {k: v for k, v in a.items() if k != "critic.bias"})


def test_bc_learns_the_distance_and_agreement_reports_it(room, room_dataset):
    demos = hand_demos(room_dataset, 4)
    cfg = BCConfig(
        num_envs=4,
        rollout_length=9,
        num_minibatches=1,
        total_steps=4 * 9 * 150,
        lr=3e-3,
        seed=0,
        distance_aux=1.0,
    )
    tr = BCTrainer(cfg, demos, [room])
    assert tr.policy.cfg.distance_head
    first = tr.learn(tr.collect())
    for _ in range(tr.num_updates - 1):
        m = tr.learn(tr.collect())
    assert m["distance_error_m"] < 0.3 * first["distance_error_m"], (first, m)
    assert m["accuracy"] > 0.95  # and it still imitates
    r = demo_agreement(tr.policy.eval(), demos, [room], num_envs=2)
    rows = r["distance_head"]
    assert sum(x["steps"] for x in rows) == r["steps"] == 4 * 9
    worst = max(x["mae"] for x in rows if x["steps"])
    assert worst < 0.5 * first["distance_error_m"] + 0.05
    # Without the loss there is no head and no distance metric: the paper's BC.
    plain = BCTrainer(replace(cfg, distance_aux=0.0), demos, [room])
    assert plain.policy.distance_head is None
    assert "distance_error_m" not in plain.learn(plain.collect())


def test_rl_finetunes_a_policy_with_the_head_and_leaves_the_head_alone(room, room_dataset):
    from dataclasses import asdict

    from pirlnav.learn.configs import PPOConfig
    from pirlnav.learn.ppo import PPOTrainer

    bc = ObjectNavPolicy(
        replace(preset("tiny"), distance_head=True), torch.Generator().manual_seed(1)
    )
    state = {"policy": bc.state_dict(), "policy_config": asdict(bc.cfg)}
    cfg = PPOConfig(
        recipe="naive",
        num_envs=2,
        rollout_length=4,
        total_steps=10**5,
        critic_until=0.0,
        warmup_until=0.0,
        seed=0,
    )
    tr = PPOTrainer(cfg, room_dataset, [room], state)
    before = {k: v.clone() for k, v in tr.policy.state_dict().items()}
    tr.train_update()
    after = tr.policy.state_dict()
    assert torch.equal(after["distance_head.weight"], before["distance_head.weight"])
    assert not torch.equal(after["actor.weight"], before["actor.weight"])  # RL did update
