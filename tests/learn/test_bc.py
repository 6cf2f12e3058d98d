"""Behaviour cloning: the weighted loss by hand, learning, exact resume, runs and bad input."""

import io
import json

import numpy as np
import pytest
import torch

from pirlnav.cli import main
from pirlnav.experts.collect import collect_demos
from pirlnav.experts.demos import load_demos
from pirlnav.layout import load_checkpoint
from pirlnav.learn.bc import BCTrainer, weighted_cross_entropy
from pirlnav.learn.configs import BCConfig
from pirlnav.sim.agent import STOP
from pirlnav.task.env import load_houses


def test_weighted_cross_entropy_by_hand():
    logits = torch.log(torch.tensor([[[0.5, 0.5], [0.9, 0.1]], [[0.25, 0.75], [0.5, 0.5]]]))
    labels = torch.tensor([[0, 0], [1, 1]])
    weights = torch.tensor([[1.0, 2.0], [3.0, 1.0]])
    ce = -torch.log(torch.tensor([[0.5, 0.9], [0.75, 0.5]]))
    env0 = (1 * ce[0, 0] + 3 * ce[1, 0]) / 4
    env1 = (2 * ce[0, 1] + 1 * ce[1, 1]) / 3
    assert weighted_cross_entropy(logits, labels, weights).item() == pytest.approx(
        ((env0 + env1) / 2).item()
    )


def test_bc_defaults_are_the_papers():
    c = BCConfig()
    assert (c.rollout_length, c.num_minibatches, c.lr, c.eps, c.weight_decay) == (
        64,
        2,
        1e-3,
        1e-5,
        0.0,
    )
    assert c.max_grad_norm == 0.2 and c.optimizer == "adam"
    assert c.semantic_aux == 0.0  # the auxiliary loss is ours, off unless asked for
    c.validate()  # the defaults are a run as they are


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("bc")
    folder = collect_demos("sp", "train", "S", 12, root, per_house=6, progress=False)
    d = load_demos(folder)
    return root, folder, d, load_houses(d.episodes, root / "houses")


def small_cfg(**kw):
    return BCConfig(num_envs=4, rollout_length=16, total_steps=4 * 16 * 6, **kw)


def test_weights_follow_demo_inflections(demos):
    _, _, d, houses = demos
    tr = BCTrainer(small_cfg(inflection_coef=5.0), d, houses)
    first = int(tr.replayer.env.episode_index[0])
    batch = tr.collect()
    a, w, m = batch["labels"][:, 0], batch["weights"][:, 0], batch["masks"][:, 0]
    for t in range(len(a)):
        start = m[t] == 0
        assert w[t] == (5.0 if start or a[t] != a[t - 1] else 1.0)
    want = d.actions_of(first)
    assert np.array_equal(a[: len(want)], want[: len(a)])  # env 0 replays its demo's actions


def test_stop_weight_replaces_the_inflection_weight_of_stops_only(demos):
    _, _, d, houses = demos
    tr = BCTrainer(small_cfg(inflection_coef=5.0, stop_weight=0.25), d, houses)
    rollouts = [tr.collect() for _ in range(6)]  # consecutive: np.roll gives the previous action
    batch = {k: np.concatenate([r[k] for r in rollouts]) for k in ("labels", "weights", "masks")}
    a, w, m = batch["labels"], batch["weights"], batch["masks"]
    prev = np.roll(a, 1, axis=0)
    inflection = (m == 0) | (a != prev)
    stop = a == STOP
    assert stop.any() and (inflection & ~stop).any() and (~inflection).any()
    assert np.all(w[stop] == 0.25) and np.all(w[inflection & ~stop] == 5.0)
    assert np.all(w[~inflection & ~stop] == 1.0)
    with pytest.raises(ValueError, match="stop_weight"):
        BCConfig(stop_weight=0.0).validate()


def test_demo_order_is_a_new_permutation_every_epoch(demos):
    from pirlnav.config import EnvConfig
    from pirlnav.experts.replay import DemoReplayer

    _, _, d, houses = demos
    rep = DemoReplayer(d, houses, EnvConfig(num_envs=1, seed=3), shuffle=True)
    order = [int(rep.env.episode_index[0])]
    while len(order) < 2 * len(d):
        _, _, done, _ = rep.step()
        if done[0]:
            order.append(int(rep.env.episode_index[0]))
    first, second = order[: len(d)], order[len(d) :]
    assert sorted(first) == sorted(second) == list(range(len(d)))  # each demo once per epoch
    assert first != second and first != sorted(first)
    fixed = DemoReplayer(d, houses, EnvConfig(num_envs=1), shuffle=False)
    assert int(fixed.env.episode_index[0]) == 0  # shuffle=False keeps the dataset order


def test_bc_lowers_loss_on_a_fixed_batch(demos):
    _, _, d, houses = demos
    tr = BCTrainer(small_cfg(), d, houses)
    batch = tr.collect()
    first = tr.learn(batch)["loss"]
    for _ in range(15):
        last = tr.learn(batch)["loss"]
    assert last < 0.7 * first


def params(trainer):
    return torch.cat([p.detach().flatten() for p in trainer.policy.parameters()])


def test_resume_gives_the_same_next_updates(demos):
    _, _, d, houses = demos
    a = BCTrainer(small_cfg(), d, houses)
    for _ in range(2):
        a.learn(a.collect())
    blob = io.BytesIO()
    torch.save(a.state_dict(), blob)  # as a checkpoint file would hold it
    for _ in range(2):
        a.learn(a.collect())
    blob.seek(0)
    b = BCTrainer(small_cfg(), d, houses)
    b.load_state_dict(torch.load(blob, weights_only=False))
    for _ in range(2):
        b.learn(b.collect())
    assert torch.equal(params(a), params(b))
    assert a.scheduler.get_last_lr() == b.scheduler.get_last_lr()


def test_cli_bc_killed_then_resumed(demos, kill_after_checkpoint):
    root, folder, _, _ = demos
    run = root / "runs" / "killed"
    kill_after_checkpoint(
        [
            "bc",
            "--data-dir",
            str(root),
            "--demos",
            str(folder),
            "--steps",
            str(4 * 64 * 40),
            "--envs",
            "4",
            "--name",
            "killed",
            "--checkpoint-every",
            "1",
        ],
        run / "checkpoints" / "last.pt",
    )
    killed_at = load_checkpoint(run / "checkpoints" / "last.pt")["update"]
    assert 1 <= killed_at < 40
    main(
        [
            "bc",
            "--data-dir",
            str(root),
            "--demos",
            str(folder),
            "--steps",
            str(4 * 64 * 40),
            "--envs",
            "4",
            "--name",
            "killed",
            "--resume",
            "--max-updates",
            "2",
        ]
    )
    assert load_checkpoint(run / "checkpoints" / "last.pt")["update"] == killed_at + 2
    steps = [
        int(json.loads(line)["step"]) for line in (run / "metrics.jsonl").read_text().splitlines()
    ]
    assert steps == sorted(set(steps))  # no duplicate lines from before the kill


def test_cli_bc_policy_overrides_reach_the_network_and_survive_resume(demos):
    root, folder, _, _ = demos
    argv = [
        "bc",
        "--data-dir",
        str(root),
        "--demos",
        str(folder),
        "--envs",
        "4",
        "--name",
        "wide",
        "--policy-set",
        "image_size=96",
        "cnn_stem=6",
        "cnn_channels=(8,16,32)",
    ]
    main([*argv, "--steps", str(4 * 64)])
    state = load_checkpoint(root / "runs" / "wide" / "checkpoints" / "last.pt")
    assert state["policy_config"]["image_size"] == 96
    assert tuple(state["policy_config"]["cnn_channels"]) == (8, 16, 32)
    main([*argv[:-4], "--resume", "--steps", str(2 * 4 * 64)])  # overrides come from config.json
    state = load_checkpoint(root / "runs" / "wide" / "checkpoints" / "last.pt")
    assert state["update"] == 2 and state["policy_config"]["cnn_stem"] == 6


def test_a_resumed_run_keeps_its_network_when_the_preset_changes(demos, monkeypatch):
    from dataclasses import replace
    from types import MappingProxyType

    import pirlnav.policy.config as policy_config

    root, folder, _, _ = demos
    argv = [
        "bc",
        "--data-dir",
        str(root),
        "--demos",
        str(folder),
        "--envs",
        "4",
        "--name",
        "old-tiny",
    ]
    main([*argv, "--steps", str(4 * 64)])
    before = load_checkpoint(root / "runs" / "old-tiny" / "checkpoints" / "last.pt")
    tiny = policy_config.PRESETS["tiny"]
    changed = lambda: replace(tiny(), cnn_norm=not tiny().cnn_norm)  # noqa: E731
    monkeypatch.setattr(
        policy_config, "PRESETS", MappingProxyType({**policy_config.PRESETS, "tiny": changed})
    )
    main([*argv, "--resume", "--steps", str(2 * 4 * 64)])
    after = load_checkpoint(root / "runs" / "old-tiny" / "checkpoints" / "last.pt")
    assert after["update"] == 2 and after["policy_config"] == before["policy_config"]
    assert after["policy"].keys() == before["policy"].keys()


def test_semantic_targets_by_hand():
    from pirlnav.learn.semantic_aux import NUM_OBJECT_CATEGORIES as K
    from pirlnav.learn.semantic_aux import semantic_targets

    counts = np.zeros((2, K), np.int64)
    counts[0, 17] = 900  # of 4096 px: in sight and close
    counts[0, 5] = 19  # under 0.5%
    counts[1, 3] = 21  # in sight, not close
    want = np.zeros((2, 2 * K), np.float32)
    want[0, [17, K + 17]] = 1
    want[1, 3] = 1
    assert np.array_equal(semantic_targets(counts, 64 * 64), want)


def category_counts(categories: np.ndarray) -> np.ndarray:
    """Pixels per object category of category images (N, H, W), by numpy (the oracle)."""
    from pirlnav.learn.semantic_aux import NUM_OBJECT_CATEGORIES as K

    return np.stack([np.bincount(c[(c >= 0) & (c < K)], minlength=K) for c in categories])


def test_replayed_semantic_targets_are_of_each_frame_and_its_house(demos):
    from pirlnav.experts.replay import DemoReplayer
    from pirlnav.learn.bc import replay_rollout
    from pirlnav.learn.semantic_aux import object_pixel_counts, semantic_targets

    _, _, d, houses = demos
    tr = BCTrainer(small_cfg(semantic_aux=1.0), d, houses)
    batch = np.concatenate([tr.collect()["semantic_targets"] for _ in range(4)])
    ref = DemoReplayer(d, houses, tr.env_config(), shuffle=True)
    env, want, starts = ref.env, [], 0
    for _ in range(len(batch)):
        obs, _, done, info = ref.step()
        cats = [
            env.instance_category[env.episodes.house[i]][obs["semantic"][e]]
            for e, i in enumerate(info["episode_index"])
        ]  # the house the frame is of
        want.append(semantic_targets(category_counts(np.stack(cats)), obs["semantic"][0].size))
        starts += int(done.sum())
    assert starts > 0 and batch.any()  # demos end (and the envs change house) within the batch
    assert np.array_equal(batch, np.stack(want))
    with pytest.raises(IndexError, match="not one of its house"):  # ids beyond its table
        object_pixel_counts(env, np.full_like(obs["semantic"], env.category_offset[-1]))
    plain = BCTrainer(small_cfg(), d, houses)
    kept = set(plain.collect())  # only what the RGB-only policy reads, and the labels
    assert kept == {*plain.policy.obs_keys, "labels", "prev_actions", "masks", "weights"}
    assert "depth" not in kept and "elevation" not in kept
    assert "semantic_targets" not in replay_rollout(ref, 2, 1.0)


def test_semantic_aux_trains_its_head_resumes_and_stays_out_of_the_policy(demos):
    from pirlnav.policy.net import obs_to_tensors, policy_from_state

    _, _, d, houses = demos
    cfg = dict(num_envs=4, rollout_length=16, total_steps=4 * 16 * 100, semantic_aux=1.0)
    a = BCTrainer(BCConfig(**cfg), d, houses)
    fixed = a.collect()
    first = a.learn(fixed)["semantic_loss"]
    for _ in range(40):
        last = a.learn(fixed)["semantic_loss"]
    assert last < 0.5 * first
    with torch.no_grad():  # it reads the frames: in-sight categories score above absent ones
        frames = obs_to_tensors(
            {k: fixed[k].reshape(-1, *fixed[k].shape[2:]) for k in a.policy.obs_keys}
        )
        logits = a.semantic_head(a.policy.visual_features(frames)).numpy()
    targets = fixed["semantic_targets"].reshape(len(logits), -1)
    aucs = []
    for k in np.flatnonzero((targets.mean(0) > 0.05) & (targets.mean(0) < 0.95)):
        pos, neg = logits[targets[:, k] == 1, k], logits[targets[:, k] == 0, k]
        aucs.append((pos[:, None] > neg[None, :]).mean())
    assert len(aucs) >= 5 and np.mean(aucs) > 0.8, aucs
    blob = io.BytesIO()
    torch.save(a.state_dict(), blob)
    for _ in range(2):
        a.learn(a.collect())
    blob.seek(0)
    state = torch.load(blob, weights_only=False)
    policy_from_state(state)  # strict: the head is not a policy weight
    b = BCTrainer(BCConfig(**cfg), d, houses)
    b.load_state_dict(state)
    for _ in range(2):
        b.learn(b.collect())
    assert torch.equal(params(a), params(b))
    assert torch.equal(a.semantic_head.fc.weight, b.semantic_head.fc.weight)
    assert "semantic_loss" not in BCTrainer(small_cfg(), d, houses).learn(fixed)
    with pytest.raises(ValueError, match="semantic_aux"):
        BCConfig(semantic_aux=-1.0).validate()


def test_bad_inputs(demos, tmp_path, bad):
    root, folder, _, _ = demos

    d = ["--data-dir", str(root)]
    bad(["bc", *d, "--demos", str(tmp_path / "none")], "missing")
    bad(["bc", *d, "--demos", str(folder), "--policy-preset", "huge"], "unknown policy preset")
    bad(["bc", *d, "--demos", str(folder), "--preset", "tiny"], "--preset is now --policy-preset")
    bad(["bc", *d, "--demos", str(folder), "--envs", "3"], "multiple of num_minibatches")
    bad(["bc", *d, "--demos", str(folder), "--semantic-aux", "-1"], "semantic_aux must be")
    bad(["bc", *d, "--demos", str(folder), "--seed", "-1"], "seed must be >= 0, got -1")
    bad(
        ["bc", *d, "--demos", str(folder), "--policy-set", "width=3"],
        "unknown policy field 'width'",
    )
    bad(["bc", *d, "--demos", str(folder), "--policy-set", "image_size"], "expected FIELD=VALUE")
    bad(["bc", *d, "--demos", str(folder), "--policy-set", "image_size=97"], "multiple of cnn_stem")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a checkpoint")
    bad(["eval", str(corrupt), *d], "corrupt.pt: not a readable checkpoint")


def test_cli_dapg_finetunes_with_the_demos_bc_loss(demos):
    root, folder, _, _ = demos
    d = ["--data-dir", str(root)]
    main(
        [
            "bc",
            *d,
            "--demos",
            str(folder),
            "--steps",
            str(4 * 64),
            "--envs",
            "4",
            "--name",
            "bc-for-dapg",
        ]
    )
    main(
        [
            "finetune",
            *d,
            "--from",
            str(root / "runs" / "bc-for-dapg"),
            "--recipe",
            "dapg",
            "--demos",
            str(folder),
            "--episodes-file",
            str(folder / "train.json.gz"),
            "--steps",
            str(4 * 64 * 4),
            "--envs",
            "4",
            "--critic-until",
            "0",
            "--warmup-until",
            "0",
            "--name",
            "dapg",
            "--max-updates",
            "1",
        ]
    )
    line = json.loads((root / "runs" / "dapg" / "metrics.jsonl").read_text().splitlines()[-1])
    assert line["bc_loss"] > 0 and line["bc_loss_coef"] == 0.1


def test_explicit_cpu_device_gives_the_default_weights(demos):
    _, _, d, houses = demos
    runs = []
    kws = ({"device": "cpu"}, {"device": "cpu", "amp": True})  # amp: bf16 on CUDA only
    for kw in ({}, *kws) if not torch.cuda.is_available() else kws:
        tr = BCTrainer(small_cfg(**kw), d, houses)
        tr.learn(tr.collect())
        runs.append(params(tr))
    assert all(torch.equal(runs[0], r) for r in runs[1:])  # "auto" is the CPU without CUDA


def test_bad_device_is_one_clear_error():
    from pirlnav.devices import DeviceError

    with pytest.raises(DeviceError, match="'gpu0': expected auto, cpu, cuda or cuda:N"):
        BCConfig(device="gpu0").validate()
    if not torch.cuda.is_available():
        with pytest.raises(DeviceError, match="CUDA is not available"):
            BCConfig(device="cuda").validate()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_checkpoint_moves_cpu_to_cuda_and_back(demos):
    _, _, d, houses = demos

    def handover(src, device):
        blob = io.BytesIO()
        torch.save(src.state_dict(), blob)
        blob.seek(0)
        dst = BCTrainer(small_cfg(device=device), d, houses)
        dst.load_state_dict(torch.load(blob, map_location="cpu", weights_only=False))
        return dst

    ref = BCTrainer(small_cfg(device="cpu"), d, houses)
    cpu = BCTrainer(small_cfg(device="cpu"), d, houses)
    for _ in range(2):
        ref.learn(ref.collect())
    cpu.learn(cpu.collect())
    gpu = handover(cpu, "cuda")
    moments = [v for st in gpu.optimizer.state.values() for k, v in st.items() if k != "step"]
    assert moments and all(v.device.type == "cuda" for v in moments)
    assert gpu.hidden.device.type == "cuda" and gpu.policy.device.type == "cuda"
    gpu.learn(gpu.collect())  # the same demo steps as ref's second update
    back = handover(gpu, "cpu")
    assert back.update == ref.update == 2 and back.policy.device.type == "cpu"
    # cuDNN's (TF32) convolutions differ from the CPU's in the low bits, not more.
    torch.testing.assert_close(params(back), params(ref), rtol=1e-2, atol=1e-3)
    for _ in range(2):
        ref.learn(ref.collect())
        back.learn(back.collect())
    torch.testing.assert_close(params(back), params(ref), rtol=1e-2, atol=1e-3)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_bf16_autocast_update_on_cuda(demos):
    _, _, d, houses = demos
    tr = BCTrainer(small_cfg(device="cuda", amp=True), d, houses)
    before = params(tr).clone()
    m = tr.learn(tr.collect())
    after = params(tr)
    assert np.isfinite(m["loss"]) and torch.isfinite(after).all() and not torch.equal(before, after)
    assert after.dtype == torch.float32  # autocast runs in bf16; the weights stay fp32


def test_a_closed_run_writer_reopens_when_logging_again(tmp_path):
    from pirlnav.learn.runs import RunDir

    run = RunDir(tmp_path / "r", {}, False)
    run.log(1, {"loss": 1.0})
    first = run.tensorboard()
    run.close()
    run.close()  # twice: nothing left to close
    run.log(2, {"loss": 0.5})
    assert run.tensorboard() is not first
    run.close()
    lines = (tmp_path / "r" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["step"] for x in lines] == [1, 2]


def test_resumed_run_takes_device_and_length_from_the_new_invocation(tmp_path):
    from pirlnav.learn.runs import RunDir

    RunDir(tmp_path / "r", {"lr": 1e-3, "device": "cuda", "amp": True, "total_steps": 10}, False)
    run = RunDir(
        tmp_path / "r", {"lr": 5.0, "device": "cpu", "amp": False, "total_steps": 20}, resume=True
    )
    assert run.config == {"lr": 1e-3, "device": "cpu", "amp": False, "total_steps": 20}
    assert json.loads((tmp_path / "r" / "config.json").read_text()) == run.config
