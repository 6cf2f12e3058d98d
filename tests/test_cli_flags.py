"""Flags made from config dataclasses: every default written once, on the field."""

import dataclasses
import json

import pytest

from pirlnav.cli import build_parser, main
from pirlnav.cli_flags import FLAG_NAMES, config_from_args, field_docs, flag_of
from pirlnav.learn.configs import BCConfig, DaggerConfig, PPOConfig, PretrainConfig

BARE = {  # each training command with only its required arguments, and the config it must make
    "bc": (["bc", "--demos", "d"], BCConfig()),
    "dagger": (["dagger", "--from", "b.pt"], DaggerConfig(init="b.pt")),
    "finetune": (["finetune", "--from", "b.pt"], PPOConfig()),
    "ppo": (["ppo"], PPOConfig(recipe="scratch")),
    "pretrain-encoder": (["pretrain-encoder"], PretrainConfig()),
}


@pytest.mark.parametrize("command", list(BARE))
def test_a_bare_command_makes_its_configs_defaults(command):
    argv, expected = BARE[command]
    assert config_from_args(build_parser().parse_args(argv)) == expected


@pytest.mark.parametrize("cls", [BCConfig, DaggerConfig, PPOConfig, PretrainConfig])
def test_every_config_field_has_a_docstring_for_its_help(cls):
    docs = field_docs(cls)
    missing = [f.name for f in dataclasses.fields(cls) if not docs.get(f.name)]
    assert not missing, f"{cls.__name__} fields without a docstring: {missing}"


def test_flags_set_their_fields_and_renamed_flags_are_real_fields():
    argv = ["finetune", "--from", "b.pt", "--steps", "640", "--envs", "4", "--rollout-length"]
    argv += ["16", "--minibatches", "1", "--gae-lambda", "0.9", "--normalize-advantage"]
    argv += ["--recipe", "vpt", "--kl-coef", "0.1"]
    cfg = config_from_args(build_parser().parse_args(argv))
    assert (cfg.total_steps, cfg.num_envs, cfg.rollout_length, cfg.num_minibatches) == (
        640,
        4,
        16,
        1,
    )
    assert (cfg.gae_lambda, cfg.normalize_advantage, cfg.recipe, cfg.kl_coef) == (
        0.9,
        True,
        "vpt",
        0.1,
    )
    cfg = config_from_args(build_parser().parse_args(["bc", "--demos", "d", "--no-frame-cache"]))
    assert cfg.frame_cache is False and cfg.amp is False
    all_fields = {
        f.name for c in (BCConfig, DaggerConfig, PPOConfig) for f in dataclasses.fields(c)
    }
    assert set(FLAG_NAMES) <= all_fields
    assert flag_of("total_steps") == "--steps" and flag_of("gae_lambda") == "--gae-lambda"


def test_a_config_file_comes_before_the_flags_and_a_runs_config_json_is_one(tmp_path):
    path = tmp_path / "ppo.json"
    path.write_text(json.dumps({"gamma": 0.999, "num_envs": 8, "critic_until": 512}))
    argv = ["finetune", "--from", "b.pt", "--config", str(path), "--envs", "4"]
    cfg = config_from_args(build_parser().parse_args(argv))
    assert (cfg.gamma, cfg.num_envs, cfg.critic_until) == (0.999, 4, 512)  # the flag wins
    record = tmp_path / "config.json"  # a run's: it names its command and where it started
    record.write_text(json.dumps({"command": "finetune", "from": "b.pt", "gamma": 0.95}))
    args = build_parser().parse_args(["finetune", "--from", "b.pt", "--config", str(record)])
    assert config_from_args(args).gamma == 0.95


@pytest.mark.parametrize(
    "content, match",
    [
        ({"gama": 0.9}, "'gama' is not a PPOConfig field"),
        ({"num_envs": "8"}, "num_envs must be a int, got '8'"),
        ({"num_envs": True}, "num_envs must be a int"),
        ({"command": "bc", "lr": 1e-3}, "the config of a `bc` run, not of `finetune`"),
        ([1, 2], "expected a JSON object of PPOConfig fields"),
    ],
)
def test_a_bad_config_file_is_one_line_naming_it(tmp_path, capsys, content, match):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content))
    before = path.read_bytes()
    with pytest.raises(SystemExit) as exc:
        main(["finetune", "--from", "b.pt", "--config", str(path)])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1, err
    assert str(path) in err and match in err, err
    assert path.read_bytes() == before


def test_a_config_file_that_is_not_json_is_one_line(tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text("{gamma: 0.9")
    with pytest.raises(SystemExit) as exc:
        main(["ppo", "--config", str(path)])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and "not JSON" in err and str(path) in err


def test_dagger_keeps_its_own_defaults_where_they_differ_from_bcs():
    d, b = DaggerConfig(), BCConfig()
    assert (d.total_steps, b.total_steps) == (1_000_000, 200_000)
    assert "--shuffle-demos" not in build_parser().format_help()
    dagger = build_parser()._subparsers._group_actions[0].choices["dagger"]
    flags = {o for a in dagger._actions for o in a.option_strings}
    assert "--frame-cache" not in flags and "--policy-preset" not in flags and "--beta" in flags


def test_a_bc_config_file_keeps_its_policy_fields_unless_policy_set_is_given(tmp_path, monkeypatch):
    import pirlnav.api as api

    path = tmp_path / "config.json"
    path.write_text(json.dumps({"command": "bc", "demos": ["d"], "policy": {"image_size": 96}}))
    argv = ["bc", "--demos", "d", "--config", str(path)]
    seen = []

    def fake_bc(demos, cfg, **kw):
        seen.append(cfg.policy)
        raise SystemExit(0)

    monkeypatch.setattr(api, "train_bc", fake_bc)
    for extra in ([], ["--policy-set", "gru_hidden=128"]):
        with pytest.raises(SystemExit):
            main([*argv, *extra])
    assert seen == [{"image_size": 96}, {"gru_hidden": 128}]


def test_the_parser_is_built_without_importing_torch():
    """The configs and the device names are plain Python: `pirlnav --help` loads no torch."""
    import subprocess
    import sys

    code = "import sys; from pirlnav.cli import build_parser; build_parser(); print(sorted("
    code += "m for m in ('torch', 'numpy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "torch" not in out.stdout, out.stdout


def test_an_old_spelling_sets_its_field_only_when_given(tmp_path):
    """dagger's deprecated --init shares --from's field: absent, it must not overwrite the
    config's default or a --config file's value with None."""
    assert config_from_args(build_parser().parse_args(["dagger", "--resume"])).init == ""
    path = tmp_path / "config.json"
    path.write_text(json.dumps({"command": "dagger", "init": "/runs/bc", "beta": 0.25}))
    args = build_parser().parse_args(["dagger", "--resume", "--config", str(path)])
    cfg = config_from_args(args)
    assert (cfg.init, cfg.beta) == ("/runs/bc", 0.25)


def test_a_toml_config_sets_the_same_fields(tmp_path, capsys):
    path = tmp_path / "rl.toml"
    path.write_text('recipe = "vpt"\ngamma = 0.995\nnum_envs = 8\nnormalize_advantage = true\n')
    cfg = config_from_args(
        build_parser().parse_args(["finetune", "--from", "b.pt", "--config", str(path)])
    )
    assert (cfg.recipe, cfg.gamma, cfg.num_envs, cfg.normalize_advantage) == ("vpt", 0.995, 8, True)
    path.write_text("gamma = \n")
    with pytest.raises(SystemExit) as exc:
        main(["ppo", "--config", str(path)])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and "not TOML" in err and str(path) in err


def test_a_run_saved_before_the_preset_rename_keeps_its_policy_preset(tmp_path, capsys):
    """Runs saved `preset` for what is now `policy_preset`: --config of their config.json and
    a resume read it as the new field (a dropped key would silently train `tiny`)."""
    from pirlnav.learn.runs import resumed_config

    record = tmp_path / "config.json"
    record.write_text(json.dumps({"command": "bc", "demos": "d", "preset": "small", "lr": 3e-4}))
    args = build_parser().parse_args(["bc", "--demos", "d", "--config", str(record)])
    cfg = config_from_args(args)
    assert (cfg.policy_preset, cfg.lr) == ("small", 3e-4)
    assert "'preset' is now 'policy_preset'" in capsys.readouterr().err
    resumed = resumed_config(tmp_path, dataclasses.asdict(BCConfig(total_steps=7)))
    assert (resumed["policy_preset"], resumed["total_steps"]) == ("small", 7)
    assert "preset" not in resumed
    assert not hasattr(BCConfig(), "preset") and not hasattr(PPOConfig(), "preset")
