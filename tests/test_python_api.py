"""The Python API: the recipe in a few calls, exceptions instead of exits, and the CLI's flags."""

import ast
import json
import shutil
from pathlib import Path

import pytest
import torch

from pirlnav import api
from pirlnav.cli import main
from pirlnav.learn.configs import BCConfig, PPOConfig

SRC = Path(api.__file__).parent


@pytest.fixture(scope="module")
def recipe(tmp_path_factory):
    """The README's recipe at a toy size, through the API only."""
    data = tmp_path_factory.mktemp("api")
    d = {"data_dir": data}
    val = api.make_episodes("val", houses=1, per_house=3, progress=False, **d)
    train = api.make_episodes("train", houses=2, per_house=4, progress=False, **d)
    demos = api.collect_demos("sp", num=4, per_house=4, envs=4, progress=False, **d)
    bc = api.train_bc(demos.path, BCConfig(num_envs=4, total_steps=4 * 64), name="bc", **d)
    rl = api.finetune(
        PPOConfig(num_envs=4, total_steps=2 * 4 * 64, critic_until=0.25, warmup_until=0.5),
        init=bc.path,
        episodes=train.folder,
        name="rl",
        **d,
    )
    ev = api.evaluate(rl.path, episodes=val.folder, num_episodes=2, envs=2, sample=True, **d)
    return data, val, train, demos, bc, rl, ev


def test_a_trained_run_leaves_no_tensorboard_writer_open(recipe):
    """A run's writer is closed when it ends (a thread and a file each: a pipeline that trains
    many runs, or one in resumed pieces, in one process would keep them all); its events are
    on disk."""
    import threading

    data, val, train, demos, *_ = recipe

    def writers() -> int:
        return sum("AsyncWriter" in type(t).__name__ for t in threading.enumerate())

    before = writers()
    api.train_bc(
        demos.path,
        BCConfig(num_envs=4, total_steps=2 * 4 * 64),
        name="bc-closed",
        data_dir=data,
        max_updates=1,
    )
    api.train_bc(
        demos.path,
        BCConfig(num_envs=4, total_steps=2 * 4 * 64),
        name="bc-closed",
        data_dir=data,
        resume=True,
    )  # the second piece
    assert writers() == before
    assert len(list((data / "runs" / "bc-closed" / "tb").glob("events.out.tfevents.*"))) == 2


def test_the_recipe_returns_result_objects(recipe):
    data, val, train, demos, bc, rl, ev = recipe
    assert val.path == data / "episodes" / "v2" / "S" / "val" / "val.json.gz" and val.episodes == 3
    assert train.houses == 2 and train.folder.is_dir()
    assert demos.meta["demos"] == 4 and demos.path.is_dir()
    assert bc.path == data / "runs" / "bc" and bc.checkpoint.is_file() and bc.steps == 4 * 64
    assert "loss" in bc.metrics and "accuracy" in bc.metrics
    assert rl.steps == 2 * 4 * 64 and rl.checkpoint.is_file()
    saved = json.loads((rl.path / "config.json").read_text())
    assert saved["critic_until"] == 0.25 * rl.steps  # resolved to absolute steps and kept
    assert (ev.path / "results.json").is_file() and 0.0 <= ev.success <= 1.0
    assert ev.summary.episodes == 2 and (ev.house_preset, ev.split) == ("S", "val")


def test_evaluation_labels_come_from_the_episodes_not_the_flag_defaults(recipe):
    """`--episodes` of another split or preset: the results name what was evaluated, not the
    defaults of --split (val) and --preset (S)."""
    from types import SimpleNamespace

    data, _, train, _, _, rl, _ = recipe
    ev = api.evaluate(rl.path, episodes=train.folder, num_episodes=1, envs=1, data_dir=data)
    saved = json.loads((ev.path / "results.json").read_text())
    assert (ev.split, saved["split"], saved["preset"]) == ("train", "train", "S")
    assert ev.path.name == "rl-S-train"

    def scenes(*ids):
        return SimpleNamespace(episodes=[SimpleNamespace(scene_id=i) for i in ids])

    assert api.episodes_preset(scenes("embedded/v1/M-1000000"), "S") == "M"
    assert api.episodes_preset(scenes("embedded/v1/S-7", "embedded/v1/M-1"), "S") == "M+S"
    assert api.episodes_preset(scenes("hm3d/val/00800-TEEsavR23oF.basis.glb"), "S") == "S"


def test_api_raises_instead_of_exiting(recipe, tmp_path):
    data = recipe[0]
    with pytest.raises(ValueError, match="not an agent"):
        api.evaluate("teleporter", data_dir=data)
    with pytest.raises(ValueError, match="unknown house preset 'XL'"):
        api.make_episodes("val", house_preset="XL", data_dir=tmp_path)
    with pytest.raises(ValueError, match="needs a BC checkpoint"):
        api.finetune(
            PPOConfig(total_steps=4096, critic_until=0.1, warmup_until=0.2), data_dir=tmp_path
        )
    with pytest.raises(ValueError, match="missing|no such|not a demo"):
        api.train_bc(tmp_path / "none", data_dir=tmp_path)
    assert not (tmp_path / "runs").exists()  # nothing made before the check


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_where_there_is_none_is_one_line_and_makes_nothing(recipe, tmp_path, capsys):
    data, val, _, demos, bc, _, _ = recipe
    runs = sorted(p.name for p in (data / "runs").iterdir())
    for argv in (
        ["bc", "--demos", str(demos.path), "--name", "gpu"],
        ["finetune", "--from", str(bc.path), "--name", "gpu"],
        ["eval", str(bc.path), "--episodes", str(val.folder)],
    ):
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--data-dir", str(data), "--device", "cuda"])
        err = capsys.readouterr().err.strip()
        assert exc.value.code == 2 and len(err.splitlines()) == 1, err
        assert "CUDA is not available" in err
    assert sorted(p.name for p in (data / "runs").iterdir()) == runs


def test_default_bc_name_comes_from_the_dataset_not_the_path(recipe, tmp_path, monkeypatch):
    data, _, _, demos, _, _, _ = recipe
    shutil.copytree(demos.path, tmp_path / "tr")  # a path of fewer than three parts
    shutil.copytree(data / "houses", tmp_path / "houses")
    monkeypatch.chdir(tmp_path)
    main(["bc", "--demos", "tr", "--data-dir", ".", "--steps", "256", "--envs", "4"])
    assert (tmp_path / "runs" / "bc-sp-tiny" / "checkpoints" / "last.pt").is_file()


def test_flags_mean_one_thing_everywhere(recipe, capsys, bad):
    data, val, _, _, bc, _, _ = recipe
    d = ["--data-dir", str(data)]
    check = bad

    def bad(argv, match):  # the fixture's check, with the data dir
        check([*argv, *d], match)

    bad(["eval", str(bc.path), "--episodes", "5"], "give a count with --num-episodes 5")
    bad(["pretrain-encoder", "--preset", "tiny"], "--preset is now --policy-preset")
    bad(["finetune", "--from", str(bc.path), "--policy", "tiny"], "--policy is now --policy-preset")
    # old spellings that kept their meaning are aliases
    for flag in ("--episodes", "--episodes-file"):
        main(
            [
                "eval",
                "oracle",
                "--resolution",
                "16",
                "--envs",
                "2",
                "--num-episodes",
                "1",
                flag,
                str(val.folder),
                "--house-preset",
                "S",
                "--out",
                str(data / "o"),
                *d,
            ]
        )
        assert json.loads((data / "o" / "results.json").read_text())["episodes"] == 1
    capsys.readouterr()


def test_only_the_cli_imports_the_cli():
    offenders = []
    for path in SRC.rglob("*.py"):
        if path.name == "cli.py" and path.parent == SRC:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            if any(n == "pirlnav.cli" or n.startswith("pirlnav.cli.") for n in names):
                offenders.append(str(path.relative_to(SRC)))
    assert offenders == []


def test_readme_recipe_uses_only_the_api():
    readme = (SRC.parents[1] / "README.md").read_text()
    block = readme.split("```python\nfrom pirlnav import api", 1)[1].split("```", 1)[0]
    calls = {
        n.func.attr
        for n in ast.walk(ast.parse("from pirlnav import api" + block))
        if isinstance(n, ast.Call)
        and isinstance(n.func, ast.Attribute)
        and isinstance(n.func.value, ast.Name)
        and n.func.value.id == "api"
    }
    assert calls <= set(dir(api)) and {"train_bc", "finetune", "evaluate"} <= calls
    assert len(block.strip().splitlines()) <= 20
