"""DAgger: who drives, what labels, that it learns from its own states, the run and bad input."""

import json

import numpy as np
import pytest
import torch

from pirlnav.cli import main
from pirlnav.config import EnvConfig, SimConfig
from pirlnav.experts.collect import run_expert
from pirlnav.layout import load_checkpoint
from pirlnav.learn.configs import DaggerConfig
from pirlnav.learn.dagger import DaggerTrainer, ExpertRelabeller
from pirlnav.sim.agent import TURN_LEFT
from pirlnav.task.dataset import EpisodeDataset
from pirlnav.task.env import ObjectNavEnv

SIM = SimConfig(height=64, width=64)


def first_episodes(dataset, n):
    return EpisodeDataset(list(dataset.episodes[:n]), dict(dataset.goals_by_category))


def drive(rel, policy_actions, max_steps=600):
    """Step a relabeller with `policy_actions(t)` until every env ended one episode: the
    labels and actions taken of each env's first episode."""
    n = rel.env.num_envs
    labels, taken = [[] for _ in range(n)], [[] for _ in range(n)]
    ended = np.zeros(n, bool)
    for t in range(max_steps):
        lab = rel.labels()
        act, done, _ = rel.step(lab, policy_actions(t))
        for e in np.flatnonzero(~ended):
            labels[e].append(int(lab[e]))
            taken[e].append(int(act[e]))
        ended |= done
        if ended.all():
            break
    return labels, taken


def test_defaults_are_bcs_but_the_rate_and_who_drives():
    from pirlnav.learn.configs import BCConfig

    d, b = DaggerConfig(), BCConfig()
    assert (d.beta, d.lr, d.fe_style) == (0.5, 2.5e-4, "grid")  # measured in docs/agent-v1.md
    assert (d.rollout_length, d.num_minibatches, d.max_grad_norm) == (
        b.rollout_length,
        b.num_minibatches,
        b.max_grad_norm,
    )


def test_with_beta_one_the_expert_drives_exactly_as_when_it_made_demos(ppo_world):
    ds = first_episodes(ppo_world["dataset"], 2)
    env = ObjectNavEnv(ds, ppo_world["houses"], EnvConfig(sim=SIM, num_envs=2), shuffle=False)
    rel = ExpertRelabeller(env, beta=1.0, seed=0)
    rng = np.random.default_rng(0)
    labels, taken = drive(rel, lambda t: rng.integers(0, 4, 2))  # ignored at beta 1
    demos = run_expert("fe", ds, ppo_world["houses"], SIM, num_envs=2, seed=0)
    for e in range(2):
        assert taken[e] == labels[e] == demos[e].actions.tolist()


def test_with_beta_zero_the_policy_drives_and_the_expert_is_told(ppo_world):
    ds = first_episodes(ppo_world["dataset"], 2)
    env = ObjectNavEnv(ds, ppo_world["houses"], EnvConfig(sim=SIM, num_envs=2), shuffle=False)
    rel = ExpertRelabeller(env, beta=0.0, seed=0)
    spin = np.full(2, TURN_LEFT)
    for _ in range(30):  # a learner that only turns left: the expert would walk off
        lab = rel.labels()
        act, done, _ = rel.step(lab, spin)
        assert (act == TURN_LEFT).all() and not done.any()
        assert (rel.expert._last_action == TURN_LEFT).all()  # it knows what was taken
    labels, _ = drive(rel, lambda t: spin, max_steps=30)
    assert any(a != TURN_LEFT for seq in labels for a in seq)  # labels are its own proposals
    with pytest.raises(RuntimeError, match="before labels"):
        rel.step(np.zeros(2, np.int64), spin)


def test_beta_mixes_per_step(ppo_world):
    ds = ppo_world["dataset"]
    env = ObjectNavEnv(ds, ppo_world["houses"], EnvConfig(sim=SIM, num_envs=4), shuffle=False)
    rel = ExpertRelabeller(env, beta=0.5, seed=1)
    chosen = differ = 0
    for _ in range(150):
        lab = rel.labels()
        policy = (lab + 1) % 4  # never the label
        act, _, _ = rel.step(lab, policy)
        differ += len(lab)
        chosen += int((act == lab).sum())
    assert 0.4 < chosen / differ < 0.6


def test_dagger_batches_hold_the_experts_labels_and_training_fits_them(room, room_dataset):
    """The learner (random weights) drives the room; the batch's labels are the expert's
    proposals, its previous actions the actions taken; training fits the labels."""
    cfg = DaggerConfig(num_envs=4, rollout_length=16, num_minibatches=1, lr=3e-3, beta=0.0, seed=0)
    tr = DaggerTrainer(cfg, room_dataset, [room])
    rel, seen = tr.relabeller, {"labels": [], "taken": [], "first": []}
    labels_of, step_of = rel.labels, rel.step

    def labels():
        seen["first"].append(rel.first.copy())
        seen["labels"].append(labels_of())
        return seen["labels"][-1]

    def step(lab, act):
        out = step_of(lab, act)
        seen["taken"].append(out[0])
        return out

    rel.labels, rel.step = labels, step
    batch = tr.collect()
    lab, taken = np.stack(seen["labels"]), np.stack(seen["taken"])
    assert np.array_equal(batch["labels"], lab)
    assert np.array_equal(batch["masks"], (~np.stack(seen["first"])).astype(np.float32))
    cont = batch["masks"][1:] == 1
    assert np.array_equal(batch["prev_actions"][1:][cont], taken[:-1][cont])
    assert (lab != taken).mean() > 0.3  # the learner went its own way
    hidden0 = tr.hidden.clone()
    for _ in range(100):
        tr.hidden = hidden0.clone()
        m = tr.learn(batch)
    assert m["accuracy"] > 0.9, m  # it fits the expert's labels, not what the learner did


def test_cli_dagger_runs_resumes_and_starts_from_its_bc_checkpoint(ppo_world, capsys):
    root = ppo_world["root"]
    args = [
        "dagger",
        "--data-dir",
        str(root),
        "--from",
        str(root / "bc.pt"),
        "--episodes",
        str(ppo_world["folder"]),
        "--envs",
        "2",
        "--name",
        "dg",
        "--checkpoint-every",
        "1",
    ]
    main([*args, "--steps", str(2 * 64 * 2)])
    ck = load_checkpoint(root / "runs" / "dg" / "checkpoints" / "last.pt")
    assert ck["steps"] == 2 * 64 * 2 and ck["policy_config"] == ppo_world["bc"]["policy_config"]
    main([*args, "--steps", str(2 * 64 * 3), "--resume"])
    ck2 = load_checkpoint(root / "runs" / "dg" / "checkpoints" / "last.pt")
    assert ck2["steps"] == 2 * 64 * 3 and ck2["bc_config"]["beta"] == 0.5  # the default
    # a DAgger run is a policy run: evaluation and finetuning read it as they read BC's
    from pirlnav.api import make_agent

    make_agent(root / "runs" / "dg")
    moved = [not torch.equal(ck2["policy"][k], ppo_world["bc"]["policy"][k]) for k in ck2["policy"]]
    assert any(moved)
    # the auxiliary semantic loss of `bc --semantic-aux`, on the frames the learner drives to
    main([*args[:-4], "--name", "dg-aux", "--semantic-aux", "2", "--steps", str(2 * 64)])
    run = root / "runs" / "dg-aux"
    ck3 = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ck3["bc_config"]["semantic_aux"] == 2.0 and "semantic_head" in ck3
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert all(r["semantic_loss"] > 0 for r in rows if "loss" in r)
    assert "semantic_head" not in ck2 and ck2["bc_config"]["semantic_aux"] == 0.0


def test_bad_inputs(ppo_world, tmp_path, bad):
    root = ppo_world["root"]

    d = ["dagger", "--data-dir", str(root), "--episodes", str(ppo_world["folder"])]
    bad(d, "give --from")
    bad([*d, "--from", str(tmp_path / "none.pt")], "none.pt")
    bad([*d, "--from", str(root / "bc.pt"), "--beta", "1.5"], "beta must be in [0, 1]")
    bad([*d, "--from", str(root / "bc.pt"), "--envs", "3"], "multiple of num_minibatches")
    bad([*d, "--from", str(root / "bc.pt"), "--semantic-aux", "-1"], "semantic_aux must be")
    assert not (root / "runs" / "dagger-none").exists()
