"""The command line end to end at a tiny scale, and its bad-input errors (exit 2, one line)."""

import pytest

from pirlnav.cli import main
from pirlnav.sim.house import house_path
from pirlnav.task.dataset import read_dataset


def run_bad(argv, capsys, match):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err, err
    return err


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    main(
        [
            "episodes",
            "--data-dir",
            str(root),
            "--house-preset",
            "S",
            "--split",
            "val",
            "--houses",
            "2",
            "--per-house",
            "4",
        ]
    )
    return root


def test_houses_and_episodes(data, capsys):
    main(["houses", "--data-dir", str(data), "--preset", "S", "--split", "val", "--num", "2"])
    out = capsys.readouterr()
    assert "2 S houses of val" in out.out
    assert out.err.count("\n") == 1 and "note: --preset is now --house-preset" in out.err
    ds = read_dataset(data / "episodes" / "v2" / "S" / "val")
    assert len(ds.episodes) == 8 and len(ds.scenes) == 2


def test_show_writes_png(data, tmp_path):
    out = tmp_path / "ep.png"
    main(
        [
            "show",
            str(data / "episodes" / "v2" / "S" / "val"),
            "--data-dir",
            str(data),
            "--index",
            "1",
            "--resolution",
            "32",
            "--out",
            str(out),
        ]
    )
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_episode_categories_filter(data, tmp_path):
    main(
        [
            "episodes",
            "--data-dir",
            str(data),
            "--house-preset",
            "S",
            "--split",
            "val",
            "--houses",
            "2",
            "--per-house",
            "3",
            "--categories",
            "bed",
            "--out",
            str(tmp_path / "beds"),
        ]
    )
    assert {e.object_category for e in read_dataset(tmp_path / "beds").episodes} == {"bed"}


def test_bad_inputs(data, tmp_path, capsys):
    d = ["--data-dir", str(data)]
    run_bad(["houses", *d, "--house-preset", "XL"], capsys, "unknown house preset")
    run_bad(["houses", *d, "--num", "0"], capsys, "--num must be at least 1")
    run_bad(["houses", *d, "--split", "dev"], capsys, "unknown split")
    run_bad(["episodes", *d, "--categories", "bed,unicorn"], capsys, "unknown goal category")
    run_bad(["episodes", *d, "--goal-floor", "up"], capsys, "goal floor must be one of any")
    run_bad(
        [
            "episodes",
            *d,
            "--houses",
            "2",
            "--goal-floor",
            "other",
            "--out",
            str(tmp_path / "stairs"),
        ],
        capsys,
        "on another storey (one-storey houses have none)",
    )  # S houses: one storey
    assert not (tmp_path / "stairs").exists()
    run_bad(["show", str(tmp_path / "missing.json.gz"), *d], capsys, "no such episode file")
    run_bad(
        ["show", str(data / "episodes" / "v2" / "S" / "val"), *d, "--index", "99"],
        capsys,
        "--index",
    )
    run_bad(
        ["show", str(data / "episodes" / "v2" / "S" / "val"), *d, "--resolution", "0"],
        capsys,
        "--resolution",
    )


def test_corrupt_house_file_is_reported_and_left_alone(data, capsys):
    path = house_path(data / "houses", "S", 1_000_000)
    original = path.read_bytes()
    path.write_bytes(original[: len(original) // 3])
    truncated = path.read_bytes()
    try:
        err = run_bad(
            ["houses", "--data-dir", str(data), "--split", "val", "--num", "1"],
            capsys,
            str(path.name),
        )
        assert "not a readable house file" in err
        assert path.read_bytes() == truncated  # nothing overwritten behind the user's back
    finally:
        path.write_bytes(original)


def test_bc_and_finetune_take_several_folders(monkeypatch):
    import pirlnav.api as api

    seen = {}

    def fake_bc(demos, cfg, **kw):
        seen["bc"] = demos
        raise SystemExit(0)

    monkeypatch.setattr(api, "train_bc", fake_bc)
    with pytest.raises(SystemExit):
        main(["bc", "--demos", "a/S/train", "b/M/train", "--steps", "64"])
    assert seen["bc"] == ["a/S/train", "b/M/train"]

    def fake_finetune(cfg, **kw):
        seen["rl"] = kw["episodes"]
        raise SystemExit(0)

    monkeypatch.setattr(api, "finetune", fake_finetune)
    with pytest.raises(SystemExit):
        main(["ppo", "--episodes", "e/S/train", "e/M/train", "--steps", "64"])
    assert seen["rl"] == ["e/S/train", "e/M/train"]


@pytest.mark.parametrize("command", ["compare", "eval"])  # the help texts with a %
def test_help_shows_percent_signs_once(command, capsys):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and "%" in out and "%%" not in out


def test_every_help_page_prints(capsys):
    """`pirlnav --help` formats every command's one-line help: one bare % breaks them all."""
    from pirlnav.cli import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices
    for argv in [[], *([name] for name in commands)]:
        with pytest.raises(SystemExit) as e:
            main([*argv, "--help"])
        assert e.value.code == 0, argv
        assert "%%" not in capsys.readouterr().out, argv


def test_old_flag_spellings_still_work_with_one_line_naming_the_new(capsys):
    from pirlnav.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["dagger", "--init", "runs/bc"])
    assert args.init == "runs/bc"
    assert capsys.readouterr().err.strip() == "pirlnav dagger: note: --init is now --from"
    args = parser.parse_args(["episodes", "--preset", "M"])
    assert args.house_preset == "M"
    assert "note: --preset is now --house-preset" in capsys.readouterr().err
    assert parser.parse_args(["dagger", "--from", "runs/bc"]).init == "runs/bc"
    assert capsys.readouterr().err == ""  # the new spelling: no note
