"""The quickstart end to end at the tiny scale, and its resume after an interruption."""

import functools
import json
from pathlib import Path

import pytest

import pirlnav.cli as cli
from pirlnav import api
from pirlnav.experiments.quickstart import SCALES
from pirlnav.experiments.stages import (
    PRIOR_S,
    Stage,
    kind_pace,
    pace,
    plan_stages,
    run_stages,
)


def test_default_scale_is_the_paper_recipe_shape():
    from pirlnav.learn.finetune import resolve_steps

    for sc in SCALES.values():  # critic phase, then the window, inside the run
        critic, window = (resolve_steps(x, sc.rl_steps) for x in (sc.critic_until, sc.warmup_until))
        assert 0 < critic < window < sc.rl_steps
    sc = SCALES["default"]
    assert sc.eval_episodes >= 200 and sc.rl_steps > 0 and sc.bc_steps > 0
    # a longer default run is the 2.5M-step run continued: its schedule in steps, not fractions
    assert (sc.rl_steps, sc.critic_until, sc.warmup_until) == (3_500_000, 250_000, 500_000)
    assert sc.eval_envs == 64 and SCALES["large"].eval_envs is None  # large: as measured
    with pytest.raises(AttributeError):
        sc.rl_steps = 1  # frozen: a scale is a fixed recipe


def test_stages_skip_what_is_done(capsys):
    ran = []
    stages = [
        Stage("a", 1, lambda: True, lambda: ran.append("a")),
        Stage("b", 1, lambda: False, lambda: ran.append("b")),
    ]
    seconds = run_stages(stages, "t")
    assert ran == ["b"] and seconds["a"] == 0.0
    out = capsys.readouterr().out
    assert "[t 1/2] a: done already, skipped" in out and "[t 2/2] b: took " in out


def test_a_copied_stage_does_not_count_in_the_pace(capsys):
    stages = [
        Stage("copied", 1000, lambda: False, lambda: True),
        Stage("next", 100, lambda: False, lambda: None),
    ]
    run_stages(stages, "t")
    out = capsys.readouterr().out
    assert "copied: took 0 s (copied)" in out
    assert "next (about 1.7 min;" in out  # 101 s as estimated, not scaled by the copy's 0 s


def test_stage_names_are_unique():
    stages = [Stage("evaluate it", 1, lambda: True, lambda: None)] * 2
    with pytest.raises(ValueError, match="evaluate it"):
        run_stages(stages, "t")


def test_pace_follows_the_stages_not_one_paused_stage():
    assert pace([]) == 1.0  # nothing finished: as estimated
    slow = [(2.0 * e, e) for e in (300.0, 500.0, 400.0)]
    assert pace(slow) == 2.0  # a machine twice as slow as the estimates
    paused = slow + [(10.0 * 600.0, 600.0)]  # one stage stopped for 90 min
    assert pace(paused) == 2.0
    assert pace([(30.0, 10.0)]) == 1.0  # one short stage barely weighs against the prior
    assert pace([(30.0, PRIOR_S * 2)]) == 30.0 / (PRIOR_S * 2)


def test_each_kind_of_stage_is_paced_by_its_own_kind(monkeypatch, capsys):
    """SP demos that take half their estimate rescale the SP demos after them, not a BC that
    ran as estimated (the whole-pipeline median would halve the BC's time left too); a kind
    that has not finished yet takes the pace of all finished stages."""
    clock = [0.0]
    monkeypatch.setattr("pirlnav.experiments.stages.time.perf_counter", lambda: clock[0])

    def taking(seconds):
        return lambda: clock.__setitem__(0, clock[0] + seconds)

    stages = [
        Stage("sp S", 600, lambda: False, taking(300), kind="demo-sp"),
        Stage("bc one", 300, lambda: False, taking(300), kind="bc"),
        Stage("sp M", 600, lambda: False, taking(300), kind="demo-sp"),
        Stage("bc two", 300, lambda: False, taking(300), kind="bc"),
    ]
    run_stages(stages, "t")
    out = capsys.readouterr().out
    assert "bc one (about 2.5 min;" in out  # no BC finished yet: all stages' pace, 0.5
    assert "sp M (about 5.0 min; about 10.0 min left in all)" in out  # 0.5 x 600 + 1.0 x 300
    assert "bc two (about 5.0 min;" in out  # BC's own pace, 1.0
    finished = {"demo-sp": [(300.0, 600.0)], "bc": [(300.0, 300.0)]}
    assert kind_pace(finished, "demo-sp") == 0.5 and kind_pace(finished, "bc") == 1.0
    assert kind_pace(finished, "rl") == pace([(300.0, 600.0), (300.0, 300.0)])
    assert kind_pace({}, "rl") == 1.0


def test_quickstart_tiny_interrupted_then_resumed(tmp_path, monkeypatch):
    real_main = cli.main

    @functools.wraps(api.finetune)  # the same name: the stage's key stays the same
    def failing_finetune(*args, **kwargs):
        raise KeyboardInterrupt  # the user presses ^C during RL

    monkeypatch.setattr(api, "finetune", failing_finetune)
    with pytest.raises(KeyboardInterrupt):
        cli.cmd_quickstart(
            type(
                "A",
                (),
                {
                    "data_dir": str(tmp_path),
                    "scale": "tiny",
                    "out": None,
                    "seed": 0,
                    "plan": False,
                    "benchmark": "v2",
                },
            )()
        )
    root = tmp_path / "runs" / "quickstart-tiny"
    bc_ckpt = root / "bc" / "checkpoints" / "last.pt"
    assert bc_ckpt.exists() and not (root / "report.md").exists()
    stamp = bc_ckpt.stat().st_mtime_ns
    monkeypatch.undo()
    real_main(["quickstart", "--data-dir", str(tmp_path), "--scale", "tiny"])
    assert bc_ckpt.stat().st_mtime_ns == stamp  # BC was not redone
    results = json.loads((root / "results.json").read_text())
    tiny = SCALES["tiny"]
    for name in ("bc", "pirlnav"):  # the headline: the test split, with clustered intervals
        arm = results[name]
        assert set(arm) >= {"success", "spl", "soft_spl", "success_ci95_clustered"}
        assert arm["split"] == "test" and arm["episodes"] == tiny.test_episodes
        assert 0.0 <= arm["success"] <= 1.0 and arm["success_ci95_clustered"] >= 0.0
        assert results["val"][name]["split"] == "val"
        assert results["val"][name]["episodes"] == tiny.eval_episodes
    assert results["seconds"] > 0 and results["benchmark"] == "v2"
    assert results["bc"]["houses"] == tiny.val_houses  # the subset spans every house
    test_eval = json.loads((root / "evals" / "pirlnav-test" / "results.json").read_text())
    assert test_eval["split"] == "test" and test_eval["benchmark"] == "v2"
    assert "clustered by house" in test_eval["interval"]
    report = (root / "report.md").read_text()
    assert "| BC |" in report and "| BC -> RL (pirlnav) |" in report
    bc_config = json.loads((root / "bc" / "config.json").read_text())
    assert bc_config["semantic_aux"] == SCALES["tiny"].semantic_aux == 5.0  # BC's aux loss
    assert results["sizes"]["semantic_aux"] == 5.0 and "auxiliary loss" in report
    assert (root / "curves.png").exists() and list((root / "videos").glob("*.gif"))
    check_stamps(tmp_path)


STAMPS = Path(__file__).with_name("quickstart_tiny_stamps.json")


def stage_stamps(data) -> dict:
    """Every stage.json the quickstart wrote under DATA, with DATA written as "DATA" and the
    inputs' sizes and times dropped (their paths kept): what a refactor must leave alone."""
    out = {}
    for path in sorted(Path(data).rglob("stage.json")):
        text = path.read_text().replace(str(data), "DATA")
        stamp = json.loads(text)
        stamp["inputs"] = sorted(stamp.get("inputs", {}))
        out[str(path.parent.relative_to(data))] = stamp
    return out


def check_stamps(data) -> None:
    """The tiny quickstart's stage keys are the recorded ones. A change that alters them
    makes every finished quickstart set its stages aside and redo them (hours at the large
    scale): keep the keys (stages.UNSTAMPED_DEFAULTS for a new config field), or, when old runs
    must be redone, write the new keys with `PIRLNAV_WRITE_STAMPS=1 pytest -k
    interrupted_then_resumed` and say so in the commit."""
    import os

    got = stage_stamps(data)
    if os.environ.get("PIRLNAV_WRITE_STAMPS"):
        STAMPS.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
    want = json.loads(STAMPS.read_text())
    assert got.keys() == want.keys()
    for folder in want:
        assert got[folder] == want[folder], folder


def test_unknown_scale_is_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["quickstart", "--data-dir", str(tmp_path), "--scale", "huge"])
    assert exc.value.code == 2 and "unknown quickstart scale" in capsys.readouterr().err


def test_paired_difference_by_hand(tmp_path):
    from pirlnav.experiments.quickstart import paired_difference

    def write(name, successes, order=(0, 1, 2, 3)):
        # two scenes, each numbering its episodes from 0 (as habitat does per content file)
        detail = [
            {
                "scene_id": f"embedded/v1/S-00000{i // 2}",
                "episode_id": str(i % 2),
                "success": float(s),
            }
            for i, s in enumerate(successes)
        ]
        detail = [detail[i] for i in order]
        (tmp_path / name).write_text(json.dumps({"episodes_detail": detail}))
        return tmp_path / name

    bc = write("bc.json", [1, 0, 0, 0])
    rl = write("rl.json", [1, 1, 1, 0], order=(3, 2, 1, 0))  # joined by key, not by position
    mean, half, only_rl, only_bc = paired_difference(bc, rl)
    assert (mean, only_rl, only_bc) == (0.5, 2, 0)
    # differences (0, 1 | 1, 0) in two houses: residual sums 0 and 0, so no spread over houses
    assert half == 0.0
    rl2 = write("rl2.json", [1, 1, 0, 0])  # differences (0, 1 | 0, 0): sums +0.5, -0.5
    mean, half, _, _ = paired_difference(bc, rl2)
    from scipy import stats

    assert mean == 0.25 and half == pytest.approx(stats.t.ppf(0.975, 1) * (2 * 0.5) ** 0.5 / 4)
    other = write("other.json", [1, 1, 1], order=(0, 1, 2))
    with pytest.raises(ValueError, match="different episodes"):
        paired_difference(bc, other)


def test_changed_settings_rerun_what_they_touch_and_the_report_follows_the_runs(
    tmp_path, monkeypatch
):
    from dataclasses import replace

    import pirlnav.experiments.quickstart as qs

    cli.main(["quickstart", "--data-dir", str(tmp_path), "--scale", "tiny"])
    root = tmp_path / "runs" / "quickstart-tiny"
    bc_ckpt = root / "bc" / "checkpoints" / "last.pt"
    bc_eval, rl_eval = (root / "evals" / n / "results.json" for n in ("bc", "pirlnav"))
    before = {p: p.stat().st_mtime_ns for p in (bc_ckpt, bc_eval, rl_eval)}
    longer = replace(qs.SCALES["tiny"], rl_steps=2 * qs.SCALES["tiny"].rl_steps)
    monkeypatch.setitem(qs.SCALES, "tiny", longer)
    cli.main(["quickstart", "--data-dir", str(tmp_path), "--scale", "tiny"])
    assert bc_ckpt.stat().st_mtime_ns == before[bc_ckpt]  # BC untouched
    assert bc_eval.stat().st_mtime_ns == before[bc_eval]  # so is its evaluation
    assert rl_eval.stat().st_mtime_ns > before[rl_eval]  # the new RL run is evaluated again
    assert (root / "pirlnav.stale-1" / "checkpoints" / "last.pt").exists()  # set aside
    results = json.loads((root / "results.json").read_text())
    assert results["sizes"]["rl_steps"] == longer.rl_steps  # from the run's own config
    assert f"for {longer.rl_steps:,} steps" in (root / "report.md").read_text()


def test_two_presets_train_together_and_report_each(tmp_path, monkeypatch, capsys):
    from dataclasses import replace

    import pirlnav.experiments.quickstart as qs

    tiny = qs.SCALES["tiny"]
    monkeypatch.setitem(qs.SCALES, "tiny-sm", replace(tiny, presets=("S", "M")))
    # more S demos than the scale's (a larger scale collected them): BC sees the first ones
    api.collect_demos(
        "fe",
        house_preset="S",
        num=tiny.demos + 6,
        per_house=tiny.demos_per_house,
        envs=4,
        data_dir=tmp_path,
        progress=False,
    )
    cli.main(["quickstart", "--data-dir", str(tmp_path), "--scale", "tiny-sm"])
    root = tmp_path / "runs" / "quickstart-tiny-sm"
    results = json.loads((root / "results.json").read_text())
    assert list(results["presets"]) == ["S", "M"]
    assert results["bc"] == results["presets"]["S"]["test"]["bc"]  # the first preset's
    assert results["val"] == results["presets"]["S"]["val"]
    for h in ("S", "M"):
        r = results["presets"][h]
        assert r["val"]["pirlnav"]["episodes"] == tiny.eval_episodes
        assert r["test"]["pirlnav"]["episodes"] == tiny.test_episodes
        assert {"mean", "ci95"} <= set(r["test"]["paired_success_difference"])
    bc_config = json.loads((root / "bc" / "config.json").read_text())
    s_demos, m_demos = bc_config["demos"]
    assert s_demos.endswith(f"S/train-first{tiny.demos}") and m_demos.endswith("M/train")
    assert (
        json.loads(
            (
                tmp_path / "demos" / "v2" / "fe" / "S" / f"train-first{tiny.demos}" / "meta.json"
            ).read_text()
        )["demos"]
        == tiny.demos
    )
    rl_config = json.loads((root / "pirlnav" / "config.json").read_text())
    assert [p.split("/")[-3] for p in rl_config["episodes"]] == ["S", "M"]  # EPISODES/PRESET/..
    assert (root / "evals" / "pirlnav-M" / "results.json").exists()
    assert (root / "evals" / "pirlnav-M-test" / "results.json").exists()
    assert not list((root / "evals" / "pirlnav-M-test").glob("videos/*.gif"))  # videos: S only
    assert list((root / "evals" / "pirlnav-test").glob("videos/*.gif"))
    report = (root / "report.md").read_text()
    assert "| BC | M |" in report and "| BC -> RL (pirlnav) | S |" in report
    assert "Cite as: pirlnav-objectnav v2, S test, " in report
    assert results["sizes"]["demos"] == 2 * tiny.demos
    out = capsys.readouterr().out
    assert "test episodes of S, M" in out and "first 12 FE demos in S houses" in out


def test_a_second_seed_trains_beside_the_first_on_the_same_data(tmp_path, capsys):
    import torch

    cli.main(["quickstart", "--data-dir", str(tmp_path), "--scale", "tiny"])
    first = tmp_path / "runs" / "quickstart-tiny"
    demos = sorted(p for p in (tmp_path / "demos").rglob("*") if p.is_file())
    episodes = sorted((tmp_path / "episodes").rglob("*.json.gz"))
    made = {p: p.stat().st_mtime_ns for p in [*demos, *episodes, first / "results.json"]}
    cli.main(["quickstart", "--data-dir", str(tmp_path), "--scale", "tiny", "--seed", "1"])
    second = tmp_path / "runs" / "quickstart-tiny-seed1"
    assert demos and episodes and {p: p.stat().st_mtime_ns for p in made} == made  # shared
    for run in ("bc", "pirlnav"):
        assert json.loads((second / run / "config.json").read_text())["seed"] == 1
    results = json.loads((second / "results.json").read_text())
    assert (results["sizes"]["bc_seed"], results["sizes"]["rl_seed"]) == (1, 1)
    assert "BC seed 1, RL seed 1" in (second / "report.md").read_text()
    weights = [
        torch.load(r / "bc" / "checkpoints" / "last.pt", weights_only=False)
        for r in (first, second)
    ]
    assert weights[0].keys() == weights[1].keys()
    a, b = (w["policy"] for w in weights)
    assert any(not torch.equal(a[k], b[k]) for k in a)  # another initialisation and order
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        cli.main(["quickstart", "--data-dir", str(tmp_path), "--scale", "tiny", "--seed", "-1"])
    assert exc.value.code == 2 and "seed must be >= 0" in capsys.readouterr().err


def test_a_plan_names_each_stages_work_and_runs_nothing(capsys, tmp_path):
    ran = []
    stages = [
        Stage("made", 50, lambda: True, lambda: ran.append("made")),
        Stage(
            "twin",
            3000,
            lambda: False,
            lambda: ran.append("twin"),
            twin=lambda: tmp_path / "other-run",
        ),
        Stage("left", 600, lambda: False, lambda: ran.append("left"), twin=lambda: None),
    ]
    assert plan_stages(stages, "t") == 600  # only the stage with work to do counts
    out = capsys.readouterr().out
    assert ran == []
    assert "[t 1/3] made: done\n" in out
    assert f"[t 2/3] twin: copied from {tmp_path / 'other-run'}" in out
    assert "[t 3/3] left: to run, about 10.0 min" in out
    assert "about 10.0 min left in all" in out and "nothing was run" in out
    # running them, the time left leaves out the copy too
    stages[1] = Stage("twin", 3000, lambda: False, lambda: True, twin=lambda: tmp_path)
    run_stages(stages, "t")
    assert "twin (a copy of the same finished run; about 10.0 min left in all)" in (
        capsys.readouterr().out
    )
    assert plan_stages(stages[:1], "t") == 0 and "nothing left to run" in capsys.readouterr().out


def test_quickstart_plan_writes_nothing(tmp_path, capsys):
    assert (
        cli.main(["quickstart", "--scale", "tiny", "--data-dir", str(tmp_path / "d"), "--plan"])
        is None
    )
    out = capsys.readouterr().out
    assert "[quickstart 1/" in out and "to run" in out and "nothing was run" in out
    assert not any(tmp_path.iterdir())


def test_a_report_folder_outside_the_runs_folder_names_its_runs_by_their_path(tmp_path):
    from pirlnav.experiments.quickstart import quickstart_pipeline
    from pirlnav.layout import run_dir

    data, out = tmp_path / "data", tmp_path / "elsewhere" / "qs"
    p = quickstart_pipeline(str(data), "tiny", out=str(out))
    assert p.rel(out / "bc") == str((out / "bc").resolve())
    assert run_dir(data, p.rel(out / "bc")) == (out / "bc").resolve()  # the API's run folder
    assert p.rel(data / "runs" / "quickstart" / "bc") == "quickstart/bc"
