"""PPO, the finetune recipes, VPT's KL, DD-PPO and resume."""

import io
import json
from dataclasses import replace

import pytest
import torch

from pirlnav.cli import main
from pirlnav.layout import load_checkpoint
from pirlnav.learn.configs import PPOConfig
from pirlnav.learn.finetune import RECIPES, LRSchedule, learning_rates
from pirlnav.learn.ppo import PPOTrainer, kl_divergence
from pirlnav.learn.rollout import gae


def test_ppo_defaults_are_the_papers():
    c = PPOConfig()
    assert (c.rollout_length, c.ppo_epochs, c.num_minibatches, c.clip) == (64, 2, 2, 0.2)
    assert (c.gamma, c.gae_lambda, c.value_loss_coef, c.max_grad_norm, c.eps) == (
        0.99,
        0.95,
        0.5,
        0.2,
        1e-5,
    )
    assert c.normalize_advantage is False and c.sync_frac == 0.6
    assert (c.critic_lr, c.final_lr) == (2.5e-4, 1.5e-5)
    # the paper's 8M -> 12M of 300M steps, as fractions: the same schedule at any run length
    assert (c.critic_until * 300e6, c.warmup_until * 300e6) == pytest.approx((8e6, 12e6))
    assert c.resolved().critic_until == pytest.approx(8e6 / 300e6 * c.total_steps)
    c.validate()  # the defaults are a run as they are
    assert (c.kl_coef, c.kl_decay) == (0.2, 0.995)
    from pirlnav.policy.config import PRESETS, preset

    # Habitat's ObjectNav GPS is 2-D: the height above the start is an opt-in deviation
    assert c.elevation is False and not any(preset(name).elevation for name in PRESETS)


def test_gae_by_hand_with_an_episode_end_inside():
    g, lam = 0.9, 0.5
    r = torch.tensor([[1.0], [0.0], [2.0]])
    v = torch.tensor([[0.5], [1.0], [0.2]])
    done = torch.tensor([[False], [True], [False]])  # the episode ends with step 1
    nv = torch.tensor([3.0])
    d2 = 2.0 + g * 3.0 - 0.2
    d1 = 0.0 - 1.0  # no bootstrap across the end
    d0 = 1.0 + g * 1.0 - 0.5
    a2, a1 = d2, d1  # the trace is cut at the end too
    a0 = d0 + g * lam * a1
    adv, ret = gae(r, v, done, nv, g, lam)
    assert torch.allclose(adv[:, 0], torch.tensor([a0, a1, a2]))
    assert torch.allclose(ret, adv + v)


PAPER = dict(
    total_steps=300_000_000,
    critic_until=8e6,
    warmup_until=12e6,
    critic_lr=2.5e-4,
    final_lr=1.5e-5,
    scratch_lr=2.5e-4,
)


def rates(name, step, **kw):
    return learning_rates(LRSchedule.build(name, **{**PAPER, **kw}), step)


def test_schedule_from_the_config_resolves_fractions_once():
    s = LRSchedule.from_config(PPOConfig(total_steps=1000, critic_until=0.1, warmup_until=0.3))
    assert (s.recipe.name, s.critic_until, s.warmup_until) == ("pirlnav", 100, 300)
    assert (s.critic_lr, s.final_lr, s.scratch_lr) == (2.5e-4, 1.5e-5, 2.5e-4)
    absolute = PPOConfig(total_steps=10**7, critic_until=8e6, warmup_until=9e6)
    assert LRSchedule.from_config(absolute).critic_until == 8e6  # absolute stays absolute


def test_pirlnav_schedule_at_chosen_steps():
    r = rates("pirlnav", 4e6)
    assert (r["critic"], r["actor"], r["rnn"]) == (2.5e-4, 0.0, 0.0)
    r = rates("pirlnav", 10e6)  # half way through the window
    assert r["critic"] == pytest.approx((2.5e-4 + 1.5e-5) / 2)
    assert r["actor"] == pytest.approx(0.75e-5) and r["rnn"] == r["actor"]
    r = rates("pirlnav", 50e6)
    assert r["critic"] == r["actor"] == r["rnn"] == pytest.approx(1.5e-5)
    for name in RECIPES:
        if name not in ("scratch", "pirlnav-encoder"):
            assert rates(name, 10e6)["visual_encoder"] == rates(name, 10e6)["embeddings"] == 0
    # The frozen-encoder ablation: the encoder follows the actor, from 0 in the critic phase.
    for step in (4e6, 10e6, 50e6):
        r, base = rates("pirlnav-encoder", step), rates("pirlnav", step)
        assert r["visual_encoder"] == r["embeddings"] == base["actor"]
        assert {k: r[k] for k in ("actor", "critic", "rnn")} == {
            k: base[k] for k in ("actor", "critic", "rnn")
        }
    assert rates("pirlnav-encoder", 4e6)["visual_encoder"] == 0


def test_ablation_schedules():
    assert rates("naive", 0) == rates("vpt", 0) == rates("naive", 50e6)
    assert rates("naive", 0)["critic"] == rates("naive", 0)["actor"] == 1.5e-5
    for name in ("critic-only", "critic-decay", "actor-warmup"):
        assert rates(name, 1e6)["actor"] == 0 and rates(name, 1e6)["critic"] == 2.5e-4
    mid = {n: rates(n, 10e6) for n in ("critic-only", "critic-decay", "actor-warmup")}
    assert mid["critic-only"]["actor"] == mid["critic-only"]["critic"] == 1.5e-5
    assert mid["critic-decay"]["actor"] == 1.5e-5 and mid["critic-decay"]["critic"] > 1e-4
    assert mid["actor-warmup"]["critic"] == 1.5e-5 and mid["actor-warmup"]["actor"] < 1e-5
    assert set(rates("scratch", 0).values()) == {2.5e-4}
    # fractions of the run for short runs: the same shape at 1/1000 of the length
    short = rates("pirlnav", 10e3, total_steps=100_000, critic_until=0.08, warmup_until=0.12)
    assert short["critic"] == pytest.approx(rates("pirlnav", 10e6)["critic"])


def test_kl_to_bc_has_a_gradient():
    bc = torch.tensor([[2.0, 0.0, -1.0]])
    logits = torch.tensor([[0.0, 1.0, 0.0]], requires_grad=True)
    kl = kl_divergence(bc, logits).sum()
    (grad,) = torch.autograd.grad(kl, logits)
    # d KL(p_bc || softmax(z)) / dz = softmax(z) - p_bc
    assert torch.allclose(grad, torch.softmax(logits, -1) - torch.softmax(bc, -1))
    assert kl_divergence(bc, bc.clone()).abs().max() < 1e-6


@pytest.fixture(scope="module")
def world(ppo_world):
    w = ppo_world
    return w["root"], w["folder"], w["dataset"], w["houses"], w["bc"]


def small(**kw):
    base = dict(
        num_envs=4, rollout_length=8, total_steps=4 * 8 * 10, critic_until=0.3, warmup_until=0.6
    )
    return PPOConfig(**{**base, **kw})


def snapshot(policy):
    return {
        g: torch.cat([p.detach().flatten().clone() for p in ps])
        for g, ps in policy.parameter_groups().items()
    }


def test_phase1_trains_only_the_critic_then_phase2_the_actor(world):
    _, _, dataset, houses, bc = world
    tr = PPOTrainer(small(), dataset, houses, bc)
    assert tr.policy.critic.weight.abs().max() < 0.01  # near zero
    before = snapshot(tr.policy)
    tr.train_update()  # step 0: phase 1
    after = snapshot(tr.policy)
    for g in ("visual_encoder", "embeddings", "rnn", "actor"):
        assert torch.equal(before[g], after[g]), g
    assert not torch.equal(before["critic"], after["critic"])
    while tr.steps < 0.6 * tr.cfg.total_steps:
        tr.train_update()
    mid = snapshot(tr.policy)
    tr.train_update()
    end = snapshot(tr.policy)
    for g in ("visual_encoder", "embeddings"):
        assert torch.equal(mid[g], end[g]) and torch.equal(before[g], end[g]), g
    for g in ("rnn", "actor", "critic"):
        assert not torch.equal(mid[g], end[g]), g


def test_phase1_actions_are_sampled_from_the_bc_policy(world):
    _, _, dataset, houses, bc = world
    tr = PPOTrainer(replace(small(), rollout_length=32), dataset, houses, bc)
    tr._apply_rates()
    tr.collect()
    st = tr.storage
    with torch.no_grad():
        logits, _ = tr.updater.evaluate_actions(st, torch.arange(st.n), st.t)
    logp = torch.log_softmax(logits, -1)
    assert torch.allclose(st.logprobs, logp.gather(-1, st.actions[..., None])[..., 0], atol=1e-5)
    assert (st.actions != logits.argmax(-1)).any()  # not argmax
    # the BC network itself chose them: its weights are the checkpoint's
    assert torch.equal(tr.policy.actor.weight, bc["policy"]["actor.weight"])


def test_vpt_starts_with_a_zero_critic_and_decays_rho(world):
    _, _, dataset, houses, bc = world
    tr = PPOTrainer(small(recipe="vpt"), dataset, houses, bc)
    assert tr.policy.critic.weight.abs().max() == 0
    m0 = tr.train_update()
    m1 = tr.train_update()
    assert m0["rho"] == pytest.approx(0.2) and m1["rho"] == pytest.approx(0.2 * 0.995)


def test_vpt_kl_term_holds_the_policy_near_bc(world):
    """The KL term has a gradient that pulls towards BC: with a large rho the policy ends
    nearer the BC policy than the same run with rho = 0."""
    _, _, dataset, houses, bc = world
    kl = {}
    for rho in (0.0, 20.0):
        # a per-step penalty gives every step an advantage, so PPO moves the actor
        tr = PPOTrainer(
            small(recipe="vpt", final_lr=2e-3, kl_coef=rho, kl_decay=1.0, slack_reward=-0.1),
            dataset,
            houses,
            bc,
        )
        for _ in range(4):
            m = tr.train_update()
        kl[rho] = m["kl_bc"]
    assert kl[0.0] > 1e-4, kl  # free to move, it moves away from BC
    assert kl[20.0] < 0.5 * kl[0.0], kl


def test_scratch_trains_every_group(world):
    _, _, dataset, houses, _ = world
    tr = PPOTrainer(small(recipe="scratch"), dataset, houses, None)
    before = snapshot(tr.policy)
    tr.train_update()
    after = snapshot(tr.policy)
    for g in before:
        assert not torch.equal(before[g], after[g]), g
    with pytest.raises(ValueError, match="BC policy"):
        PPOTrainer(small(), dataset, houses, None)


def test_the_encoder_ablation_trains_the_encoder_after_the_critic_phase(world):
    _, _, dataset, houses, bc = world
    frozen = PPOTrainer(small(critic_until=0.0, warmup_until=0.0), dataset, houses, bc)
    tr = PPOTrainer(
        small(recipe="pirlnav-encoder", critic_until=0.0, warmup_until=0.0), dataset, houses, bc
    )
    for t in (frozen, tr):
        before = snapshot(t.policy)
        t.train_update()
        after = snapshot(t.policy)
        moved = {g for g in before if not torch.equal(before[g], after[g])}
        want = {"actor", "critic", "rnn"} | ({"visual_encoder", "embeddings"} if t is tr else set())
        assert moved == want, (t.cfg.recipe, moved)


def params(trainer):
    return torch.cat([p.detach().flatten() for p in trainer.policy.parameters()])


def test_resume_gives_the_same_next_updates(world):
    _, _, dataset, houses, bc = world
    a = PPOTrainer(small(), dataset, houses, bc)
    for _ in range(3):
        a.train_update()
    blob = io.BytesIO()
    torch.save(a.state_dict(), blob)
    ma = [a.train_update() for _ in range(3)]
    blob.seek(0)
    b = PPOTrainer(small(), dataset, houses, bc)
    b.load_state_dict(torch.load(blob, weights_only=False))
    mb = [b.train_update() for _ in range(3)]
    assert torch.equal(params(a), params(b))
    assert [m["value_loss"] for m in ma] == [m["value_loss"] for m in mb]


def test_cli_finetune_killed_then_resumed_and_plotted(world, kill_after_checkpoint):
    root = world[0]
    run = root / "runs" / "killed"
    args = [
        "finetune",
        "--data-dir",
        str(root),
        "--from",
        str(root / "bc.pt"),
        "--steps",
        str(4 * 64 * 60),
        "--envs",
        "4",
        "--name",
        "killed",
        "--checkpoint-every",
        "1",
        "--critic-until",
        "0.1",
        "--warmup-until",
        "0.2",
    ]
    kill_after_checkpoint(args, run / "checkpoints" / "last.pt")
    killed_at = load_checkpoint(run / "checkpoints" / "last.pt")["update"]
    assert 1 <= killed_at < 60
    again = [a for a in args if a not in ("--from", str(root / "bc.pt"))]
    main([*again, "--resume", "--max-updates", "2"])  # its BC start from its config.json
    assert load_checkpoint(run / "checkpoints" / "last.pt")["update"] == killed_at + 2
    assert json.loads((run / "config.json").read_text())["from"] == str(root / "bc.pt")
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    steps = [int(m["step"]) for m in lines]
    assert steps == sorted(set(steps))
    assert {"success", "value_loss", "lr_actor", "lr_critic", "lr_rnn"} <= set(lines[-1])
    main(["plot", str(run), "--out", str(root / "curves.png")])
    assert (root / "curves.png").stat().st_size > 10_000


def test_bad_inputs(world, tmp_path, bad):
    root, _, _, _, _ = world

    d = ["--data-dir", str(root)]
    bad(["finetune", *d], "needs a BC checkpoint to start from (init; on the command line --from)")
    bad(["finetune", *d, "--from", str(tmp_path / "none.pt")], "no such checkpoint")
    bad(["finetune", *d, "--from", str(root / "bc.pt"), "--recipe", "magic"], "unknown recipe")
    bad(["finetune", *d, "--from", str(root / "bc.pt"), "--seed", "-1"], "seed must be >= 0")
    bad(["finetune", *d, "--from", str(root / "bc.pt"), "--recipe", "dapg"], "give --demos")
    bad(
        [
            "finetune",
            *d,
            "--from",
            str(root / "bc.pt"),
            "--recipe",
            "dapg",
            "--demos",
            str(tmp_path / "none"),
        ],
        "none",
    )
    bad(["ppo", *d, "--policy-preset", "huge"], "unknown policy preset")
    bad(["ppo", *d, "--policy", "tiny"], "--policy is now --policy-preset")
    bad(
        [
            "finetune",
            *d,
            "--from",
            str(root / "bc.pt"),
            "--steps",
            "1000000",
            "--critic-until",
            "2e6",
        ],
        "critic_until (--critic-until) is at step 2,000,000, at or past the end",
    )
    bad(
        [
            "finetune",
            *d,
            "--from",
            str(root / "bc.pt"),
            "--steps",
            "1000000",
            "--warmup-until",
            "1.0",
        ],
        "warmup_until (--warmup-until) is at step 1,000,000",
    )
    bad(
        ["finetune", *d, "--from", str(root / "bc.pt"), "--gamma", "1.5"],
        "gamma must be in [0, 1], got 1.5",
    )
    bad(["plot", str(tmp_path)], "no metrics.jsonl")


def test_window_boundaries_are_saved_absolute_and_kept_on_resume(world):
    root = world[0]
    run = root / "runs" / "window"
    args = [
        "finetune",
        "--data-dir",
        str(root),
        "--from",
        str(root / "bc.pt"),
        "--envs",
        "4",
        "--name",
        "window",
        "--critic-until",
        "0.5",
        "--warmup-until",
        "0.75",
        "--max-updates",
        "1",
    ]
    main([*args, "--steps", str(4 * 64 * 4)])
    saved = json.loads((run / "config.json").read_text())
    assert (saved["critic_until"], saved["warmup_until"]) == (512, 768)
    main([*args, "--steps", str(4 * 64 * 8), "--resume"])  # longer: the window stays put
    saved = json.loads((run / "config.json").read_text())
    assert (saved["critic_until"], saved["warmup_until"], saved["total_steps"]) == (512, 768, 2048)
    cfg = PPOConfig(**{k: v for k, v in saved.items() if k in PPOConfig.__dataclass_fields__})
    r = learning_rates(LRSchedule.from_config(cfg), 600)
    assert r["actor"] > 0  # in the window at 600 (a window moved to 1024 would still be off)


def test_default_window_is_the_papers_fraction():
    from pirlnav.cli import build_parser
    from pirlnav.cli_flags import config_from_args

    args = build_parser().parse_args(["finetune", "--from", "x.pt", "--steps", "300000000"])
    cfg = config_from_args(args).resolved()
    assert (cfg.critic_until, cfg.warmup_until) == pytest.approx((8e6, 12e6))


def test_update_shape_flags_reach_the_run(world):
    root = world[0]
    run = root / "runs" / "shape"
    main(
        [
            "finetune",
            "--data-dir",
            str(root),
            "--from",
            str(root / "bc.pt"),
            "--envs",
            "4",
            "--name",
            "shape",
            "--steps",
            str(4 * 16 * 8),
            "--ppo-epochs",
            "3",
            "--minibatches",
            "4",
            "--rollout-length",
            "16",
            "--normalize-advantage",
            "--gamma",
            "0.999",
            "--max-updates",
            "1",
        ]
    )
    saved = json.loads((run / "config.json").read_text())
    assert (saved["ppo_epochs"], saved["num_minibatches"], saved["rollout_length"]) == (3, 4, 16)
    assert saved["normalize_advantage"] is True and saved["gamma"] == 0.999
    first = json.loads((run / "metrics.jsonl").read_text().splitlines()[0])
    assert int(first["step"]) == 4 * 16  # one update of 4 envs x 16 steps


def test_finetune_elevation_widens_the_bc_policy(world):
    """`finetune --elevation` from a BC that does not read the height: the run's policy reads
    it, through a new GRU input column that starts at zero, beside the BC's weights."""
    root = world[0]
    run = root / "runs" / "elevation"
    main(
        [
            "finetune",
            "--data-dir",
            str(root),
            "--from",
            str(root / "bc.pt"),
            "--envs",
            "4",
            "--name",
            "elevation",
            "--steps",
            str(4 * 16),
            "--rollout-length",
            "16",
            "--critic-until",
            "0.5",
            "--warmup-until",
            "0.75",
            "--elevation",
        ]
    )
    assert json.loads((run / "config.json").read_text())["elevation"] is True
    bc, rl = load_checkpoint(root / "bc.pt"), load_checkpoint(run / "checkpoints" / "last.pt")
    assert not bc["policy_config"].get("elevation") and rl["policy_config"]["elevation"]
    w_bc, w_rl = bc["policy"]["rnn.weight_ih_l0"], rl["policy"]["rnn.weight_ih_l0"]
    assert w_rl.shape == (w_bc.shape[0], w_bc.shape[1] + 1)
    # phase 1 trains only the critic: the GRU is the BC's, the new column still zero
    assert torch.equal(w_rl[:, :-1], w_bc) and not w_rl[:, -1].any()
    out = root / "evals" / "elevation"  # the evaluator feeds it the height too
    main(
        [
            "eval",
            str(run),
            "--data-dir",
            str(root),
            "--episodes",
            str(root / "episodes" / "v2" / "S" / "train"),
            "--num-episodes",
            "2",
            "--envs",
            "2",
            "--resolution",
            "64",
            "--out",
            str(out),
        ]
    )
    assert json.loads((out / "results.json").read_text())["episodes"] == 2


def test_clipped_surrogate_zeroes_the_gradient_outside_the_clip_by_hand():
    from pirlnav.learn.updater import clipped_surrogate

    old = torch.zeros(4)
    # ratios 1.5 and 0.5 with A = +1 and -1: clipped where the move already went too far
    logp = torch.log(torch.tensor([1.5, 0.5, 1.5, 0.5])).requires_grad_(True)
    adv = torch.tensor([1.0, 1.0, -1.0, -1.0])
    loss, ratio = clipped_surrogate(logp, old, adv, 0.2)
    (grad,) = torch.autograd.grad(loss, logp)
    # loss = -mean(min(r A, clip(r) A)): unclipped terms give d/dlogp = -r A / 4
    assert loss.item() == pytest.approx(-(1.2 + 0.5 - 1.5 - 0.8) / 4)
    assert torch.allclose(grad, torch.tensor([0.0, -0.5 / 4, 1.5 / 4, 0.0]))
    assert torch.allclose(ratio, torch.tensor([1.5, 0.5, 1.5, 0.5]))
