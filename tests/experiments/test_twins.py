"""A training stage copies a finished run of the same training instead of training it again
(`stages.adopt_twin`), and only then."""

import json
from dataclasses import dataclass

from pirlnav.experiments.stages import Call, adopt_twin, run_training, stage_key, train_done


@dataclass
class Cfg:
    total_steps: int = 100
    lr: float = 1e-3
    checkpoint_every: int = 10


def make_fake_train(calls: list):
    def fake_train(cfg: Cfg, name: str, data_dir: str, resume: bool = False):
        """Writes what a run folder holds: config.json, metrics.jsonl, checkpoints/last.pt."""
        from pathlib import Path

        calls.append(name)
        run = Path(data_dir) / "runs" / name
        (run / "checkpoints").mkdir(parents=True, exist_ok=True)
        (run / "config.json").write_text(json.dumps({"command": "bc", **cfg.__dict__}))
        (run / "metrics.jsonl").write_text(json.dumps({"step": cfg.total_steps}) + "\n")
        (run / "checkpoints" / "last.pt").write_bytes(f"weights of {name}".encode())

    return fake_train


def train(tmp_path, fn, name: str, cfg: Cfg) -> tuple:
    call = Call(fn, {"cfg": cfg, "name": name, "data_dir": str(tmp_path)})
    return tmp_path / "runs" / name, call


def test_the_same_training_is_copied_not_trained_again(tmp_path, capsys):
    calls = []
    fn = make_fake_train(calls)
    first, first_call = train(tmp_path, fn, "quickstart/bc", Cfg())
    run_training(first, first_call)
    second, call = train(tmp_path, fn, "reproduce/table2/bc", Cfg(checkpoint_every=97))
    assert not train_done(second, call, 100)
    assert adopt_twin(second, call, 100, tmp_path / "runs")
    assert calls == ["quickstart/bc"]  # trained once
    assert train_done(second, call, 100)  # stamped as its own call's
    assert json.loads((second / "stage.json").read_text()) == stage_key(call)
    assert (second / "checkpoints/last.pt").read_bytes() == b"weights of quickstart/bc"
    assert json.loads((second / "config.json").read_text())["checkpoint_every"] == 97
    assert json.loads((first / "config.json").read_text())["checkpoint_every"] == 10
    assert "copied, not trained again" in capsys.readouterr().out
    assert not adopt_twin(second, call, 100, tmp_path / "runs")  # its own progress now


def test_other_training_or_an_unfinished_twin_is_not_copied(tmp_path):
    calls = []
    fn = make_fake_train(calls)
    first, first_call = train(tmp_path, fn, "a", Cfg())
    run_training(first, first_call)
    other, call = train(tmp_path, fn, "b", Cfg(lr=3e-4))  # another learning rate
    assert not adopt_twin(other, call, 100, tmp_path / "runs")
    longer, call = train(tmp_path, fn, "c", Cfg(total_steps=200))
    assert not adopt_twin(longer, call, 200, tmp_path / "runs")
    same, call = train(tmp_path, fn, "d", Cfg())
    assert not adopt_twin(same, call, 150, tmp_path / "runs")  # the twin stopped at 100
    first.rename(first.with_name("a.stale-1"))  # a set-aside folder never counts
    assert not adopt_twin(same, call, 100, tmp_path / "runs")
    assert not (tmp_path / "runs" / "d").exists() and calls == ["a"]


def test_rl_from_a_copy_of_the_same_policy_is_the_same_training(tmp_path):
    """RL twins: the same finetuning from a bit-identical copy of the BC checkpoint is copied;
    from other weights, or from a checkpoint rewritten after the twin began, it is trained."""
    import os

    import torch

    calls = []

    def fake_finetune(cfg: Cfg, init: str, name: str, data_dir: str, resume: bool = False):
        calls.append(name)
        run = tmp_path / "runs" / name
        (run / "checkpoints").mkdir(parents=True, exist_ok=True)
        (run / "config.json").write_text(
            json.dumps({"command": "finetune", "from": init, **cfg.__dict__})
        )
        (run / "metrics.jsonl").write_text(json.dumps({"step": cfg.total_steps}) + "\n")
        (run / "checkpoints" / "last.pt").write_bytes(f"rl of {name}".encode())

    def bc(name: str, weights: torch.Tensor):
        path = tmp_path / "runs" / name / "checkpoints" / "last.pt"
        path.parent.mkdir(parents=True)
        torch.save({"policy": {"w": weights}, "policy_config": {"preset": "tiny"}}, path)
        return str(path.parent.parent)

    table2_bc, scaling_bc = bc("table2/bc", torch.arange(4.0)), bc("scaling/bc", torch.arange(4.0))
    other_bc = bc("other/bc", torch.arange(4.0) + 1)

    def rl(name: str, init: str):
        return tmp_path / "runs" / name, Call(
            fake_finetune, {"cfg": Cfg(), "init": init, "name": name, "data_dir": str(tmp_path)}
        )

    first, call = rl("table2/pirlnav-s0", table2_bc)
    run_training(first, call)
    copy, call = rl("scaling/pirlnav-s0", scaling_bc)
    assert adopt_twin(copy, call, 100, tmp_path / "runs") and calls == ["table2/pirlnav-s0"]
    saved = json.loads((copy / "config.json").read_text())
    assert saved["from"] == scaling_bc and saved["copied_from"] == str(first.resolve())
    assert (copy / "checkpoints/last.pt").read_bytes() == b"rl of table2/pirlnav-s0"
    other, call = rl("other/pirlnav-s0", other_bc)
    assert not adopt_twin(other, call, 100, tmp_path / "runs")  # other weights: trained
    again = rl("scaling2/pirlnav-s0", scaling_bc)
    later = (first / "stage.json").stat().st_mtime_ns + 10**9
    for ckpt in (tmp_path / "runs").glob("*/bc/checkpoints/last.pt"):
        os.utime(ckpt, ns=(later, later))  # every BC rewritten after its RL began
    assert not adopt_twin(*again, 100, tmp_path / "runs")


def test_a_field_added_at_its_default_leaves_old_stamps_and_digests_matching(tmp_path):
    """A config field added after runs were stamped (`elevation`) is left out of keys at its
    default, so finished runs made before it existed are still done; a checkpoint saved
    without it has the digest of one saved with its default."""
    from dataclasses import asdict

    import torch

    from pirlnav.learn.configs import PPOConfig
    from pirlnav.learn.runs import policy_digest
    from pirlnav.policy.config import preset

    key = Call(make_fake_train([]), {"cfg": PPOConfig()}).key()
    assert "elevation" not in key["args"]["cfg"] and "gamma" in key["args"]["cfg"]
    wide = Call(make_fake_train([]), {"cfg": PPOConfig(elevation=True)}).key()
    assert wide["args"]["cfg"]["elevation"] is True
    config = asdict(preset("tiny"))
    old = {k: v for k, v in config.items() if k != "elevation"}
    paths = []
    for name, cfg in (("old", old), ("new", config), ("wide", {**config, "elevation": True})):
        paths.append(tmp_path / f"{name}.pt")
        torch.save({"policy": {"w": torch.arange(3.0)}, "policy_config": cfg}, paths[-1])
    old_d, new_d, wide_d = (policy_digest(p) for p in paths)
    assert old_d == new_d != wide_d


KEYED_FIELDS = {
    "BCConfig": "amp checkpoint_every encoder eps inflection_coef keep_every lr max_grad_norm "
    "num_envs num_minibatches optimizer policy policy_preset rollout_length seed semantic_aux "
    "shuffle_demos stop_weight total_steps weight_decay",
    "PPOConfig": "amp bc_envs bc_loss_coef bc_loss_decay checkpoint_every clip critic_lr "
    "critic_until demos distance_reward entropy_coef eps final_lr gae_lambda gamma keep_every "
    "kl_coef kl_decay max_grad_norm normalize_advantage num_envs num_minibatches policy_preset "
    "ppo_epochs recipe rollout_length scratch_lr seed slack_reward success_window sync_frac "
    "total_steps value_loss_coef warmup_until",
    "PolicyConfig": "augment base_planes cnn_channels cnn_norm cnn_stem compressed_size "
    "embed_size encoder groups hidden_size image_size jitter num_actions num_goals rnn_layers "
    "shift_pad use_depth visual_size",
}


def test_default_configs_key_the_fields_finished_runs_were_stamped_with():
    """The fields a default config puts in a stage's key are those of the stamps on disk. A
    field added to BCConfig, PPOConfig or PolicyConfig changes every key, and every finished run
    (hours of BC) would be set aside and retrained: give the new field's default in
    stages.UNSTAMPED_DEFAULTS, a renamed one its old name in learn.configs.RENAMED_FIELDS (old
    stamps are read with the new name), or change this list on purpose when old runs must be
    redone."""
    from pirlnav.experiments.stages import jsonable
    from pirlnav.learn.configs import BCConfig, PPOConfig
    from pirlnav.policy.config import preset

    for cfg in (BCConfig(), PPOConfig(), preset("tiny")):
        assert sorted(jsonable(cfg)) == KEYED_FIELDS[type(cfg).__name__].split(), type(cfg)
