"""`pirlnav reproduce` end to end at the tiny scale (one data folder shared by the three
experiments), its cache, and its bad input."""

import functools
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import pirlnav.cli as cli
from pirlnav.evaluate.compare import finding
from pirlnav.experiments.pipeline import SCALES
from pirlnav.experiments.quickstart import SCALES as QUICKSTART_SCALES
from pirlnav.experiments.reproduce import reproduce
from pirlnav.experiments.reproduce_report import PAPER_TABLE2, TABLE2_NAMES, TABLE2_STEPS
from pirlnav.experiments.sources import pick_equal_train_success
from pirlnav.experts.demos import load_demos


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return tmp_path_factory.mktemp("reproduce")


@pytest.fixture(scope="module")
def table2(data):
    return reproduce("table2", str(data), "tiny", out=str(data / "out" / "table2"))


@pytest.fixture(scope="module")
def sources(data):
    return reproduce("sources", str(data), "tiny", out=str(data / "out" / "sources"))


@pytest.fixture(scope="module")
def scaling(data):
    return reproduce("scaling", str(data), "tiny", out=str(data / "out" / "scaling"))


def numbers_ok(stats: dict) -> None:
    """An evaluation's summary is a possible one: rates in [0, 1], intervals finite and not
    negative, and SPL at most the success rate (an episode's SPL is 0 unless it succeeds, and
    at most 1)."""
    for k in ("success", "spl", "soft_spl"):
        assert 0.0 <= stats[k] <= 1.0 and math.isfinite(stats[f"{k}_ci95"])
        assert stats[f"{k}_ci95"] >= 0.0
    assert stats["spl"] <= stats["success"] + 1e-9, stats


def test_scales_are_frozen_and_shaped_like_the_paper():
    for sc in SCALES.values():
        assert 0 < sc.critic_until < sc.warmup_until < 1 and sc.final_lr > 0
        assert sc.envs % 2 == 0  # BC splits the envs into 2 mini-batches
    d = SCALES["default"]
    assert d.demos == 1500 and d.bc_steps == 1_000_000 and d.rl_steps == 600_000
    assert d.eval_episodes == 200 and d.seeds == 2 and d.final_lr == 2.5e-4
    assert d.critic_lr == 1e-3 and d.entropy_coef == 0.001 and d.rl_envs == 64
    with pytest.raises(AttributeError):
        d.seeds = 3  # frozen
    assert d.semantic_aux == 0.0  # the paper's BC; `strong` is the quickstart's agent
    s, q = SCALES["strong"], QUICKSTART_SCALES["default"]
    assert (s.bc_steps, s.semantic_aux, s.demos, s.demos_per_house, s.rl_houses) == (
        q.bc_steps,
        q.semantic_aux,
        q.demos,
        q.demos_per_house,
        q.rl_houses,
    )
    assert s.rl_steps == 1_000_000 and s.seeds == 3
    big, qbig = SCALES["large"], QUICKSTART_SCALES["large"]  # the quickstart's large agent
    assert (big.presets, big.demos, big.bc_steps, big.semantic_aux, big.rl_houses) == (
        qbig.presets,
        qbig.demos,
        qbig.bc_steps,
        qbig.semantic_aux,
        qbig.rl_houses,
    )
    assert big.rl_steps == 1_000_000 and big.seeds == 3


def test_table2(data, table2):
    root = data / "out" / "table2"
    rows = table2["rows"]
    assert [r["key"] for r in rows] == [
        "bc",
        "naive",
        "critic-only",
        "critic-decay",
        "actor-warmup",
        "vpt",
        "pirlnav",
    ]
    for r in rows:
        numbers_ok(r)
        assert r["runs"] == 1 and r["success_std"] == 0.0
        assert (r["paper_success"], r["paper_spl"]) == PAPER_TABLE2[r["key"]]
    assert set(rows[-1]["training_success"]) == {"start", "min_first_half", "end"}
    for r in rows[1:]:  # every recipe's seeds: the first update and the first 10% of steps
        e = r["early_training_success"]
        assert len(e["early_per_seed"]) == len(e["start_per_seed"]) == r["runs"]
        assert e["start"] == e["start_per_seed"][0] and 0.0 <= e["early"] <= 1.0
        assert e["start_episodes_per_seed"][0] >= 0
        ref = rows[-1]["early_training_success"]["early_per_seed"]  # PIRLNav: actor frozen
        assert e["vs_frozen_per_seed"] == [a - b for a, b in zip(e["early_per_seed"], ref)]
        if r["key"] in ("critic-only", "critic-decay", "actor-warmup", "pirlnav"):
            assert e["vs_frozen"] == 0.0  # the same frozen actor and seed: the same rollouts
    # paired against PIRLNav over the same val episodes, each recipe and BC an arm
    arms = table2["paired"]["arms"]
    assert list(arms) == [
        TABLE2_NAMES["pirlnav"],
        *(TABLE2_NAMES[k] for k in TABLE2_NAMES if k != "pirlnav"),
        "BC",
    ]
    assert "paired_vs_first" not in arms[TABLE2_NAMES["pirlnav"]]
    by_key = {r["method"]: r for r in rows}
    for name, arm in arms.items():
        assert arm["success"] == pytest.approx(by_key[name]["success"])
        if name != TABLE2_NAMES["pirlnav"]:
            want = arm["success"] - arms[TABLE2_NAMES["pirlnav"]]["success"]
            assert arm["paired_vs_first"]["mean"] == pytest.approx(want)
    saved = json.loads((root / "results.json").read_text())
    assert saved["rows"] == rows and saved["sizes"]["final_lr"] == SCALES["tiny"].final_lr
    report = (root / "report.md").read_text()
    for key, name in TABLE2_NAMES.items():
        assert f"| {name} |" in report
        assert f"| {PAPER_TABLE2[key][0]} | {PAPER_TABLE2[key][1]} |" in report
    assert "| BC | 1 |" in report and "1.5e-5" in report and "(curves.png)" in report
    assert "tiny policy preset, S houses (" in report  # the setup line, filled in
    assert "paired against PIRLNav" in report and "first 10% of RL steps" in report
    assert "against PIRLNav's frozen actor (points) |" in report
    assert (root / "curves.png").stat().st_size > 0
    # the paper's steps, each recipe against the one it adds to, on val and on test
    for steps in (table2["steps"], table2["test"]["steps"]):
        assert [(st["to"], st["from"]) for st in steps] == list(TABLE2_STEPS)
        for st in steps:
            paper = PAPER_TABLE2[st["to"]][0] - PAPER_TABLE2[st["from"]][0]
            assert st["paper"] == pytest.approx(paper, abs=0.05)
            assert st["total"] is None  # one seed each: the paired test alone
            assert st["finding"] == finding(st["paired"])
    by_key_test = {r["key"]: r["success"] for r in table2["test"]["rows"]}
    first = table2["test"]["steps"][0]["paired"]["mean"]
    assert first == pytest.approx(by_key_test["critic-only"] - by_key_test["naive"])
    assert "| + critic learning − BC → RL-FT (naive) | +3.1 |" in report
    assert "| PIRLNav − BC → RL-FT with VPT | +2.2 |" in report
    assert report.index("The paper's steps on test") < report.index("The paper's steps on val")
    # v2: every run also on the test split, for reporting; val above is for choosing
    test = table2["test"]
    assert [r["key"] for r in test["rows"]] == [r["key"] for r in rows]
    assert list(test["paired"]["arms"]) == list(arms)
    runs = Path(table2["runs"])
    for r in test["rows"]:
        assert r["episodes"] == SCALES["tiny"].test_episodes
        name = "bc" if r["key"] == "bc" else f"{r['key']}-s0"
        evaluated = json.loads((runs / "evals" / f"{name}-test" / "results.json").read_text())
        assert evaluated["split"] == "test", evaluated["split"]
        assert r["success"] == pytest.approx(evaluated["overall"]["success"]["mean"])
    assert "test (for reporting)" in report and "val (for choosing)" in report
    assert report.index("test (for reporting)") < report.index("val (for choosing)")


def test_table2_runs_the_recipes_asked_for(data, table2):
    root = data / "out" / "table2-some"
    res = reproduce("table2", str(data), "tiny", out=str(root), recipes=["pirlnav", "naive:2"])
    assert res["recipes"] == ["naive", "pirlnav"]  # Table 2's order
    assert res["recipe_seeds"] == {"naive": 2, "pirlnav": SCALES["tiny"].seeds}
    for rows in (res["rows"], res["test"]["rows"]):
        assert [r["key"] for r in rows] == ["bc", "naive", "pirlnav"]
        assert [r["runs"] for r in rows] == [1, 2, SCALES["tiny"].seeds]  # naive's own count
    naive = res["test"]["paired"]["arms"][TABLE2_NAMES["naive"]]
    assert naive["seeds"] == 2
    assert list(res["paired"]["arms"]) == [TABLE2_NAMES["pirlnav"], TABLE2_NAMES["naive"], "BC"]
    same = {r["key"]: r["success"] for r in table2["test"]["rows"]}  # the same runs, cached
    assert {r["key"]: r["success"] for r in res["test"]["rows"]} == {
        k: same[k] for k in ("bc", "naive", "pirlnav")
    }
    text = (root / "report.md").read_text()
    assert f"| {TABLE2_NAMES['vpt']} |" not in text
    assert f"RL seeds per method {TABLE2_NAMES['naive']} 2, " in text
    (step,) = res["test"]["steps"]  # the one step among these two recipes
    assert (step["to"], step["from"]) == ("pirlnav", "naive")


def test_sources(data, sources, table2):
    root = data / "out" / "sources"
    rows = sources["rows"]
    assert [r["source"] for r in rows] == ["sp", "fe"]
    steps = [t["step"] for t in rows[0]["train_success_along_bc"]]
    assert steps == [256, 512, 768]  # bc_keeps = 3 checkpoints along one schedule
    for r in rows:
        numbers_ok(r["bc"])
        numbers_ok(r["rl_equal_steps"])
        numbers_ok(r["equal_train_success"]["rl"])
        assert r["equal_train_success"]["bc_step"] in steps
        assert 0.0 <= r["bc_train_success"] <= 1.0
    assert (rows[0]["paper_bc_success"], rows[1]["paper_rl_success"]) == (6.4, 51.3)
    report = (root / "report.md").read_text()
    assert "## Equal BC steps" in report and "## Equal BC train success" in report
    assert "| SP |" in report and "| FE |" in report and "| 6.4 | 43.6 |" in report
    assert sources["hd"].startswith("HD left out: no HD dataset") and "| HD |" not in report
    assert sources["hd"] in report and "SP against FE" in report
    # SP paired against FE on the same val episodes, at each stage, from the right folders
    paired = sources["paired"]
    assert list(paired) == ["BC", "BC → RL, equal BC steps", "BC → RL, equal BC train success"]
    bc_sp, bc_fe = paired["BC"]["arms"]["BC SP"], paired["BC"]["arms"]["BC FE"]
    assert bc_fe["evals"][0].endswith("evals/bc-fe/results.json")
    assert bc_sp["paired_vs_first"]["mean"] == pytest.approx(bc_sp["success"] - bc_fe["success"])
    assert bc_sp["success"] == pytest.approx(rows[0]["bc"]["success"])
    picked = rows[0]["equal_train_success"]["bc_step"]
    assert paired["BC → RL, equal BC train success"]["arms"]["BC → RL SP"]["evals"][0].endswith(
        f"rl-sp-{picked:010d}-s0/results.json"
    )
    assert "## Paired against FE, per category" in report and "### BC → RL, equal BC" in report
    # each source's RL gain over its own BC at equal steps, SP's against FE's
    g_fe, g_sp = sources["gains"]
    assert (g_fe["to"], g_fe["from"], g_sp["to"]) == ("BC → RL FE", "BC FE", "BC → RL SP")
    rl_sp = paired["BC → RL, equal BC steps"]["arms"]["BC → RL SP"]
    assert g_sp["mean"] == pytest.approx(rl_sp["success"] - bc_sp["success"])
    assert g_sp["vs_first"]["mean"] == pytest.approx(g_sp["mean"] - g_fe["mean"])
    assert "## RL's gain over its own BC, equal BC steps, paired" in report
    assert (root / "sources.png").stat().st_size > 0 and "](sources.png)" in report
    # every stage's time is kept, and ± over the RL seeds is their t interval (one seed: none)
    times = sources["stage_seconds"]
    evals = {f"evaluate that {src} run (seed 0) on 2 val episodes" for src in ("SP", "FE")}
    assert evals <= set(times)
    # val and test: both BCs, both sources' RL at equal steps and at equal train success;
    # train: 3 kept checkpoints each
    assert sum(k.startswith("evaluate") for k in times) == 2 * (2 + 2 + 2) + 2 * 3
    # v2: every policy also on test, each stage paired against FE there, RL's gains too
    test = sources["test"]
    assert [r["source"] for r in test["rows"]] == ["sp", "fe"]
    assert list(test["paired"]) == list(paired)
    runs = Path(sources["runs"])
    for r in test["rows"]:
        src = r["source"]
        assert r["bc"]["episodes"] == SCALES["tiny"].test_episodes
        for key, folder in (("bc", f"bc-{src}"), ("rl_equal_steps", f"rl-{src}-0000000768-s0")):
            evaluated = json.loads((runs / "evals" / f"{folder}-test" / "results.json").read_text())
            assert evaluated["split"] == "test", evaluated["split"]
            assert r[key]["success"] == pytest.approx(evaluated["overall"]["success"]["mean"])
    t_fe, t_sp = test["gains"]
    bc_sp_test = test["paired"]["BC"]["arms"]["BC SP"]
    rl_sp_test = test["paired"]["BC → RL, equal BC steps"]["arms"]["BC → RL SP"]
    assert t_sp["mean"] == pytest.approx(rl_sp_test["success"] - bc_sp_test["success"])
    assert t_sp["vs_first"]["mean"] == pytest.approx(t_sp["mean"] - t_fe["mean"])
    assert "### BC → RL, equal BC train success, test" in report
    assert report.index("test (for reporting)") < report.index("val (for choosing)")
    assert report.index("val (for choosing)") < report.index("## Equal BC steps")
    assert rows[0]["rl_equal_steps"]["success_seeds_ci95"] is None
    for src in ("sp", "fe"):
        ckpts = sorted(
            p.name
            for p in (data / "runs/reproduce/sources/tiny" / f"bc-{src}" / "checkpoints").glob(
                "ckpt-*.pt"
            )
        )
        assert ckpts == [f"ckpt-{s:010d}.pt" for s in steps]
    # BC in resumed pieces is the same run as BC in one go (table2's: same demos, steps, seed).
    pieces = (data / "runs/reproduce/sources/tiny/bc-fe/metrics.jsonl").read_text().splitlines()
    whole = (data / "runs/reproduce/table2/tiny/bc/metrics.jsonl").read_text().splitlines()
    assert _without_speed(pieces) == _without_speed(whole)


def test_sources_take_hd_once_enough_is_recorded(tmp_path):
    from types import SimpleNamespace

    from pirlnav.experiments.sources import with_hd

    p = SimpleNamespace(data=tmp_path, sc=SCALES["tiny"], presets=("S",), benchmark="v2")
    hd = tmp_path / "demos" / "v2" / "hd" / "S" / "train"
    hd.mkdir(parents=True)
    for n, want in (
        (SCALES["tiny"].demos - 1, ("sp", "fe")),
        (SCALES["tiny"].demos, ("sp", "fe", "hd")),
    ):
        (hd / "meta.json").write_text(json.dumps({"demos": n}))
        sources, note = with_hd(p)
        assert sources == want, note
        assert note.startswith("HD included" if "hd" in want else f"HD left out: {hd} has {n}")


def _without_speed(lines: list[str]) -> list[dict]:
    return [{k: v for k, v in json.loads(x).items() if k != "steps_per_s"} for x in lines]


def test_scaling(data, scaling):
    root = data / "out" / "scaling"
    rows = scaling["rows"]
    assert [r["demos"] for r in rows] == [4, 8]
    for r in rows:
        numbers_ok(r["bc"])
        numbers_ok(r["rl"])
        assert r["gain"] == pytest.approx(r["rl"]["success"] - r["bc"]["success"])
        arms = r["paired"]["arms"]  # paired against the BC of the same n, on the same episodes
        assert list(arms) == ["BC", "BC → RL"] and arms["BC"]["success"] == r["bc"]["success"]
        assert arms["BC → RL"]["paired_vs_first"]["mean"] == pytest.approx(r["gain"])
    report = (root / "report.md").read_text()
    assert "| 4 |" in report and "| 8 |" in report and "+10.1 points at 20k" in report
    assert "### 4 demos" in report and "| BC → RL | 1 |" in report
    # the paper's claim, paired: each n's gain over its own BC, and its change from n = 4's
    g4, g8 = scaling["gains"]
    assert (g4["to"], g4["from"]) == ("BC → RL, 4 demos", "BC, 4 demos") and "vs_first" not in g4
    for g, r in zip((g4, g8), rows):
        assert g["mean"] == pytest.approx(r["paired"]["arms"]["BC → RL"]["paired_vs_first"]["mean"])
    assert g8["vs_first"]["mean"] == pytest.approx(g8["mean"] - g4["mean"])
    assert "## Does the RL gain shrink as the demos grow? Paired" in report
    assert "the per-episode difference from `BC → RL, 4 demos` − `BC, 4 demos`'s gain" in report
    assert "| BC → RL, 8 demos − BC, 8 demos | " in report
    assert (root / "scaling.png").stat().st_size > 0
    # v2: every policy also on test, RL's gains paired there too
    test = scaling["test"]
    assert [r["demos"] for r in test["rows"]] == [4, 8]
    for r, g in zip(test["rows"], test["gains"]):
        assert r["bc"]["episodes"] == SCALES["tiny"].test_episodes
        assert g["mean"] == pytest.approx(r["rl"]["success"] - r["bc"]["success"])
    assert report.index("test (for reporting)") < report.index("val (for choosing)")
    # the BC on all 8 demos is table2's and sources' FE BC: copied from one, not trained again
    runs = data / "runs" / "reproduce"
    mine = (runs / "scaling/tiny/bc-n8/metrics.jsonl").read_text()
    assert mine in (
        (runs / "sources/tiny/bc-fe/metrics.jsonl").read_text(),
        (runs / "table2/tiny/bc/metrics.jsonl").read_text(),
    )
    assert (runs / "scaling/tiny/bc-n4/metrics.jsonl").read_text() != mine
    # and so is the RL from it: the same finetuning from the same weights, copied too
    rl = json.loads((runs / "scaling/tiny/pirlnav-n8-s0/config.json").read_text())
    assert rl["from"].endswith("scaling/tiny/bc-n8")
    assert Path(rl["copied_from"]).name in ("pirlnav-s0", "rl-fe-0000000768-s0")  # table2's or
    # sources' equal-steps FE run: its BC, trained in pieces, holds the very same weights
    assert "copied_from" not in json.loads(
        (runs / "scaling/tiny/pirlnav-n4-s0/config.json").read_text()
    )
    assert json.loads((runs / "scaling/tiny/bc-n8/stage.json").read_text())["args"]["name"] == (
        "reproduce/scaling/tiny/bc-n8"
    )
    full = load_demos(data / "demos/v2/fe/S/train")
    first = load_demos(data / "demos/v2/fe/S/train-first4")
    assert len(full) == 8 and len(first) == 4
    assert np.array_equal(first.actions, full.actions[: first.offsets[-1]])
    assert [e.episode_id for e in first.episodes.episodes] == [
        e.episode_id for e in full.episodes.episodes[:4]
    ]


def test_scaling_runs_the_demo_counts_asked_for(data, scaling):
    """--demos 8 runs (here: finds cached) only the 8-demo arms, and says so in results.json."""
    res = reproduce("scaling", str(data), "tiny", out=str(data / "out" / "scaling-8"), demos=["8"])
    assert res["demo_counts"] == [8] and [r["demos"] for r in res["rows"]] == [8]
    assert res["rows"][0] == scaling["rows"][1]  # the same runs and evaluations as all counts'
    assert [g["to"] for g in res["test"]["gains"]] == ["BC → RL, 8 demos"]
    report = (data / "out" / "scaling-8" / "report.md").read_text()
    assert "### 8 demos" in report and "### 4 demos" not in report
    assert "demo_counts" not in scaling  # the scale's counts: nothing to say


def test_second_call_is_cached(data, table2, sources, scaling, capsys):
    stamps = {p: p.stat().st_mtime_ns for p in (data / "runs").rglob("*.pt")}
    stamps |= {p: p.stat().st_mtime_ns for p in (data / "runs").rglob("results.json")}
    assert len(stamps) > 40
    capsys.readouterr()
    for name, first in (("table2", table2), ("sources", sources), ("scaling", scaling)):
        again = cli.main(
            [
                "reproduce",
                name,
                "--scale",
                "tiny",
                "--data-dir",
                str(data),
                "--out",
                str(data / "out" / name),
            ]
        )
        assert again is None
        out = capsys.readouterr().out
        stage_lines = [x for x in out.splitlines() if x.startswith(f"[reproduce {name} ")]
        assert stage_lines and all("done already, skipped" in x for x in stage_lines), out
        saved = json.loads((data / "out" / name / "results.json").read_text())
        assert saved["rows"] == first["rows"]
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def test_equal_train_success_finetunes_the_picked_checkpoint(data, sources, monkeypatch):
    """Tiny BC never succeeds, so every pick is the final checkpoint; force an earlier one to
    check that the variant finetunes and evaluates the checkpoint it picked."""
    import pirlnav.experiments.sources as rp

    def first(ts):
        return {
            "target": 0.5,
            "picked": {s: {"step": v[0][0], "train_success": v[0][1]} for s, v in ts.items()},
        }

    monkeypatch.setattr(rp, "pick_equal_train_success", first)
    res = reproduce("sources", str(data), "tiny", out=str(data / "out" / "sources-early"))
    runs = data / "runs/reproduce/sources/tiny"
    for row in res["rows"]:
        assert row["equal_train_success"]["bc_step"] == 256 and row["bc_steps"] == 768
        numbers_ok(row["equal_train_success"]["rl"])
        cfg = json.loads((runs / f"rl-{row['source']}-0000000256-s0/config.json").read_text())
        assert cfg["from"].endswith(f"bc-{row['source']}/checkpoints/ckpt-0000000256.pt")
        assert (runs / f"evals/rl-{row['source']}-0000000256-s0/results.json").exists()
    assert "| 256 |" in (data / "out/sources-early/report.md").read_text()


def test_bc_pieces_keep_checkpoints_on_the_save_grid():
    from pirlnav.experiments.pipeline import chunk_steps as _chunk_steps

    d = SCALES["default"]  # 977 updates of 1024 steps, 5 kept checkpoints
    assert _chunk_steps(d) == [u * 1024 for u in (200, 400, 600, 800, 977)]
    assert _chunk_steps(SCALES["tiny"]) == [256, 512, 768]


def test_pick_equal_train_success():
    ts = {
        "sp": [(100, 0.05), (200, 0.20), (300, 0.30)],
        "fe": [(100, 0.10), (200, 0.40), (300, 0.60)],
    }
    sel = pick_equal_train_success(ts)
    assert sel["target"] == 0.30  # the highest level both reach
    assert sel["picked"]["sp"] == {"step": 300, "train_success": 0.30}
    assert sel["picked"]["fe"]["step"] == 200  # |0.40 - 0.30| < |0.10 - 0.30|
    tie = pick_equal_train_success({"a": [(1, 0.0), (2, 0.0)], "b": [(1, 0.0), (2, 0.0)]})
    assert tie["picked"]["a"]["step"] == 2  # the later checkpoint on ties


@pytest.mark.parametrize(
    "argv, match",
    [
        (["reproduce", "table3"], "unknown experiment 'table3'"),
        (["reproduce", "table2", "--scale", "huge"], "unknown reproduce scale 'huge'"),
        (["reproduce", "scaling", "--seeds", "0"], "--seeds must be at least 1"),
        (["reproduce", "table2", "--recipes", "naive,vpt"], "--recipes must include pirlnav"),
        (["reproduce", "table2", "--recipes", "dagger,pirlnav"], "unknown recipe 'dagger'"),
        (["reproduce", "table2", "--recipes", "naive:0,pirlnav"], "must be at least 1"),
        (["reproduce", "table2", "--recipes", "naive:x,pirlnav"], "must be at least 1"),
        (["reproduce", "table2", "--recipes", "naive,naive:3,pirlnav"], "names 'naive' twice"),
        (["reproduce", "sources", "--recipes", "pirlnav"], "--recipes is for `reproduce table2`"),
        (["reproduce", "scaling", "--demos", "0,500"], "'0': each demo count must be a positive"),
        (["reproduce", "scaling", "--demos", "500,x"], "'x': each demo count must be a positive"),
        (["reproduce", "scaling", "--demos", "2000"], "holds 1500 demos; choose counts up to 1500"),
        (["reproduce", "table2", "--demos", "500"], "--demos is for `reproduce scaling` only"),
    ],
)
def test_bad_input_exits_2(tmp_path, capsys, argv, match):
    with pytest.raises(SystemExit) as exc:
        cli.main([*argv, "--data-dir", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and match in err, err
    assert not any(tmp_path.iterdir())  # nothing made before the check


def bc_in_pieces(data, scale: str):
    """(run folder, stage) of a BC of the scale kept at 3 points, in a fresh Pipeline (what a
    new invocation builds)."""
    from pirlnav.experiments.pipeline import Pipeline

    p = Pipeline.reproduce("killed", scale, data, 1, data / "out" / f"killed-{scale}")
    p.bc(p.runs / "bc", data / "demos/v2/fe/S/train", keeps=3)
    return p.runs / "bc", p.stages[0]


def test_bc_pieces_resume_after_a_kill(data, table2, monkeypatch):
    """Killed right after its second piece (before keeping it), BC in pieces resumes, keeps
    every piece's checkpoint and is still the one-go run."""
    from pirlnav import api

    real, calls = api.train_bc, []

    @functools.wraps(real)  # the same name: the stage's key stays the same
    def killed(*args, **kwargs):
        out = real(*args, **kwargs)
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return out

    monkeypatch.setattr(api, "train_bc", killed)
    run, stage = bc_in_pieces(data, "tiny")
    with pytest.raises(KeyboardInterrupt):
        stage.run()
    assert sorted(x.name for x in (run / "checkpoints").glob("ckpt-*.pt")) == ["ckpt-0000000256.pt"]
    monkeypatch.undo()
    run, stage = bc_in_pieces(data, "tiny")  # a new invocation builds its stages again
    stage.run()
    assert sorted(x.name for x in (run / "checkpoints").glob("ckpt-*.pt")) == [
        f"ckpt-{s:010d}.pt" for s in (256, 512, 768)
    ]
    whole = data / "runs/reproduce/table2/tiny/bc/metrics.jsonl"
    assert _without_speed((run / "metrics.jsonl").read_text().splitlines()) == _without_speed(
        whole.read_text().splitlines()
    )


def test_bc_pieces_resume_after_a_kill_between_checkpoints(data, table2, monkeypatch):
    """Killed 5 updates past a checkpoint, a BC's metrics run ahead of its last.pt. The piece
    grid is counted from the checkpoint, which the resume goes on from, so the run still keeps
    a checkpoint at each piece's end (counted from the metrics, it stopped short of the grid,
    kept none and failed with "made no progress")."""
    from dataclasses import replace

    from pirlnav import api
    from pirlnav.experiments import pipeline as rp
    from pirlnav.experiments.stages import last_step

    spu = 4 * 64  # the tiny scale's envs x 64 samples per update
    monkeypatch.setitem(rp.SCALES, "tiny-long", replace(SCALES["tiny"], bc_steps=60 * spu))
    real = api.train_bc

    @functools.wraps(real)  # the same name: the stage's key stays the same
    def killed(*args, **kwargs):
        real(*args, **{**kwargs, "max_updates": 15})  # 20 updates a piece; checkpoints every 10
        raise KeyboardInterrupt

    monkeypatch.setattr(api, "train_bc", killed)
    run, stage = bc_in_pieces(data, "tiny-long")
    with pytest.raises(KeyboardInterrupt):
        stage.run()
    lines = (run / "metrics.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["step"] == 15 * spu and last_step(run) == 10 * spu
    monkeypatch.setattr(api, "train_bc", real)
    run, stage = bc_in_pieces(data, "tiny-long")
    stage.run()
    assert sorted(x.name for x in (run / "checkpoints").glob("ckpt-*.pt")) == [
        f"ckpt-{s * spu:010d}.pt" for s in (20, 40, 60)
    ]  # the last: BC's own
    assert last_step(run) == 60 * spu
    steps = [json.loads(x)["step"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == [s * spu for s in range(1, 61)]  # the lines past the checkpoint dropped


def test_curves_older_than_their_runs_are_redrawn(data, table2):
    import os

    out = data / "out" / "table2"
    curves = out / "curves.png"
    os.utime(curves, (1_000_000, 1_000_000))  # as if left by another scale long ago
    reproduce("table2", str(data), "tiny", out=str(out))
    assert curves.stat().st_mtime > 1_000_000


def test_a_scales_semantic_loss_reaches_its_bc_run(data, table2, monkeypatch):
    from dataclasses import replace

    from pirlnav.experiments import pipeline as rp

    monkeypatch.setitem(rp.SCALES, "tiny-aux", replace(SCALES["tiny"], semantic_aux=2.0))
    p = rp.Pipeline.reproduce("table2", "tiny-aux", data, 1, data / "out" / "aux")
    p.bc(p.runs / "bc", data / "demos/v2/fe/S/train")
    assert not p.stages[0].done()
    p.stages[0].run()
    cfg = json.loads((p.runs / "bc" / "config.json").read_text())
    assert cfg["semantic_aux"] == 2.0 and p.stages[0].done()
    assert (
        json.loads((data / "runs/reproduce/table2/tiny/bc/config.json").read_text())["semantic_aux"]
        == 0.0
    )


def test_two_presets_train_together_and_evaluate_on_each(tmp_path):
    """A scale of S and M houses: demos and episodes per preset, every BC and RL run on both,
    every evaluation on each preset's val, and a paired table per preset after the first."""
    assert SCALES["tiny-sm"] == replace(SCALES["tiny"], presets=("S", "M"))
    res = reproduce("scaling", str(tmp_path), "tiny-sm", out=str(tmp_path / "out"))
    runs = tmp_path / "runs/reproduce/scaling/tiny-sm"
    bc = json.loads((runs / "bc-n8/config.json").read_text())
    assert [Path(d).parent.name for d in bc["demos"]] == ["S", "M"]
    rl = json.loads((runs / "pirlnav-n4-s0/config.json").read_text())
    assert rl["episodes"] == [
        str(tmp_path / f"episodes/v2/{h}/reproduce-tiny-sm/train") for h in ("S", "M")
    ]
    assert list(res["presets"]) == ["M"]
    arms = res["presets"]["M"]["arms"]
    assert list(arms) == ["BC, 4 demos", "BC → RL, 4 demos", "BC, 8 demos", "BC → RL, 8 demos"]
    assert [g["to"] for g in res["presets"]["M"]["gains"]] == [
        "BC → RL, 4 demos",
        "BC → RL, 8 demos",
    ]
    m_eval = runs / "evals/bc-n4-M/results.json"
    assert arms["BC, 4 demos"]["evals"] == [str(m_eval)]
    scenes = {e["scene_id"] for e in json.loads(m_eval.read_text())["episodes_detail"]}
    assert scenes and all("M-" in s for s in scenes), scenes
    s_eval = json.loads((runs / "evals/bc-n4/results.json").read_text())
    assert all("S-" in e["scene_id"] for e in s_eval["episodes_detail"])
    assert res["rows"][0]["bc"]["success"] == s_eval["overall"]["success"]["mean"]  # S's rows
    report = (tmp_path / "out/report.md").read_text()
    assert "embedded S and M houses" in report and "## On M val houses" in report


def test_seed_stats_interval_is_the_t_interval_over_seeds():
    from scipy import stats

    from pirlnav.experiments.reproduce_report import _pm, seed_stats

    metrics = ("success", "spl", "soft_spl")
    evals = [
        {"episodes": 200, **{k: v for k in metrics}, **{f"{k}_ci95": 0.07 for k in metrics}}
        for v in (0.27, 0.315, 0.315)
    ]
    st = seed_stats(evals)
    half = stats.t.ppf(0.975, 2) * np.std([0.27, 0.315, 0.315], ddof=1) / np.sqrt(3)
    assert st["success_seeds_ci95"] == pytest.approx(half) and st["success_ci95"] == 0.07
    assert _pm({**st, "runs": 3}, "success") == f"30.0 ± {100 * half:.1f}" == "30.0 ± 6.5"
    assert _pm(seed_stats(evals[:1]), "success") == "27.0"


def test_the_early_drop_is_measured_against_the_frozen_actor_seed_by_seed():
    from scipy import stats

    from pirlnav.experiments.reproduce_report import _ci, against_frozen_actor

    def recipe(key, early):
        return {
            "key": key,
            "method": TABLE2_NAMES[key],
            "early_training_success": {
                "fraction": 0.1,
                "early_per_seed": early,
                "start_per_seed": [0.3, 0.5],
                "start": 0.4,
                "start_ci95": 1.0,
                "early": float(np.mean(early)),
                "early_ci95": 0.1,
                "start_episodes_per_seed": [14, 9],
            },
        }

    rows = [
        {"key": "bc", "method": "BC"},
        recipe("naive", [0.40, 0.50]),
        recipe("pirlnav", [0.50, 0.55]),
    ]
    against_frozen_actor(rows, "pirlnav", critic_until=0.1)
    naive = rows[1]["early_training_success"]
    assert naive["vs_frozen_per_seed"] == pytest.approx([-0.10, -0.05])
    assert naive["vs_frozen"] == pytest.approx(-0.075)
    half = stats.t.ppf(0.975, 1) * np.std([-0.10, -0.05], ddof=1) / np.sqrt(2)
    assert naive["vs_frozen_ci95"] == pytest.approx(half)
    assert rows[2]["early_training_success"]["vs_frozen"] == 0.0
    assert _ci(naive, "vs_frozen", sign=True) == "-7.5 ± 31.8"
    assert _ci(rows[2]["early_training_success"], "vs_frozen", sign=True) == "+0.0 ± 0.0"
    # a span longer than the critic phase is not the frozen actor's: no difference is made
    later = [
        {"key": "bc", "method": "BC"},
        recipe("naive", [0.4, 0.5]),
        recipe("pirlnav", [0.5, 0.5]),
    ]
    against_frozen_actor(later, "pirlnav", critic_until=0.05)
    assert "vs_frozen" not in later[1]["early_training_success"]


def test_the_lowest_training_success_waits_for_a_full_window(tmp_path):
    from pirlnav.experiments.reproduce_report import early_late

    # 14 episodes in the first update (2 of them successes), 100 by the fourth update
    lines = [
        (4096, 2 / 14, 14),
        (8192, 0.40, 30),
        (12288, 0.45, 30),
        (16384, 0.35, 30),
        (20480, 0.38, 30),
        (24576, 0.50, 30),
        (28672, 0.60, 30),
        (32768, 0.62, 30),
    ]
    (tmp_path / "metrics.jsonl").write_text(
        "".join(json.dumps({"step": s, "success": y, "episodes": n}) + "\n" for s, y, n in lines)
    )
    got = early_late(tmp_path)
    assert got == {"start": 2 / 14, "min_first_half": 0.35, "end": 0.62}


def test_a_plan_runs_nothing_and_names_the_bc_it_would_copy(
    data, table2, scaling, tmp_path, capsys
):
    """Scaling's BC on all the demos is table2's BC: with scaling's copy of it set aside, a
    plan of scaling says it would copy it again, trains nothing and writes nothing."""
    mine = data / "runs/reproduce/scaling/tiny/bc-n8"
    mine.rename(tmp_path / "bc-n8")
    try:
        before = sorted(data.rglob("*"))
        capsys.readouterr()
        assert (
            cli.main(["reproduce", "scaling", "--scale", "tiny", "--data-dir", str(data), "--plan"])
            is None
        )
        out = capsys.readouterr().out
        assert sorted(data.rglob("*")) == before
    finally:
        (tmp_path / "bc-n8").rename(mine)
    lines = {x.split("] ", 1)[1].split(":")[0]: x for x in out.splitlines() if "] " in x}
    assert "copied from" in lines["BC reproduce/scaling/tiny/bc-n8, 768 steps"]
    assert lines["BC reproduce/scaling/tiny/bc-n4, 768 steps"].endswith(": done")
    assert "to run, about" in lines["evaluate bc-n8 on 2 val episodes"]  # its stamp's gone
    assert "left in all" in out and "nothing was run" in out
    # with it back, nothing is left
    assert (
        cli.main(["reproduce", "scaling", "--scale", "tiny", "--data-dir", str(data), "--plan"])
        is None
    )
    assert "nothing left to run" in capsys.readouterr().out


def test_a_plan_of_failures_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["reproduce", "failures", "--plan", "--data-dir", str(tmp_path)])
    assert exc.value.code == 2 and "--plan is for the experiments that train" in (
        capsys.readouterr().err
    )


def test_stairs_levers_change_one_thing_each_and_are_judged_on_cross_storey_episodes(tmp_path):
    from pirlnav.evaluate.failures_report import load_eval
    from pirlnav.experiments.stairs import DISTANCE_REWARD, LEVERS

    res = reproduce("stairs", str(tmp_path), "tiny-sm", out=str(tmp_path / "out"))
    runs = tmp_path / "runs/reproduce/stairs/tiny-sm"
    cfg = {lever: json.loads((runs / f"{lever}-s0/config.json").read_text()) for lever in LEVERS}
    base = cfg["pirlnav"]
    changed = {
        lever: {k for k in base if k not in ("name",) and c.get(k) != base[k]}
        for lever, c in cfg.items()
    }
    assert changed == {
        "pirlnav": set(),
        "mix": {"episodes"},
        "dapg": {"recipe", "demos"},
        "distance": {"distance_reward"},
        "encoder": {"recipe"},
    }
    extra = str(tmp_path / "episodes/v2/M/reproduce-tiny-sm/train-other")
    assert cfg["mix"]["episodes"] == [*base["episodes"], extra]
    assert cfg["dapg"]["demos"] == str(tmp_path / "demos/v2/fe/M/train-stairs")
    assert cfg["distance"]["distance_reward"] == DISTANCE_REWARD
    assert cfg["encoder"]["recipe"] == "pirlnav-encoder" and cfg["dapg"]["recipe"] == "dapg"
    # the stairs demos change storey, the judged episodes all need the stairs
    stairs_demos = load_demos(tmp_path / "demos/v2/fe/M/train-stairs")
    assert 0 < len(stairs_demos) < len(load_demos(tmp_path / "demos/v2/fe/M/train"))
    _, traj = load_eval(runs / "evals/pirlnav-s0-M-cross")
    assert traj.num_episodes == res["cross_episodes"] > 0
    assert np.all(traj["goal_floor"] != traj["start_floor"])
    assert [r["key"] for r in res["rows"]] == ["bc", *LEVERS]
    for r in res["rows"]:
        numbers_ok(r["cross"])
        assert set(r["stairs"][0]) >= {"approached", "attempted", "reached", "success"}
    assert list(res["cross_paired"]["arms"]) == ["BC → RL (pirlnav)"] + [
        f"lever: {lever}" for lever in LEVERS[1:]
    ]
    report = (tmp_path / "out/report.md").read_text()
    assert "# Levers for the stairs" in report and "cross-storey val episodes, paired" in report
    assert "## On M val houses" in report  # every arm on M's whole val split too


def test_stairs_needs_m_houses(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["reproduce", "stairs", "--scale", "tiny", "--data-dir", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and "needs M houses" in err


def test_evaluation_folders_are_named_per_split_and_preset(tmp_path):
    from pirlnav.experiments.pipeline import Pipeline, eval_name, split_name

    assert (split_name("bc", "val"), split_name("bc", "test")) == ("bc", "bc-test")
    assert eval_name("bc", "M", ("S", "M"), "test") == "bc-M-test"  # the split's suffix last
    with pytest.raises(ValueError, match="split must be 'val' or 'test'"):
        split_name("bc", "")  # the old suffix spelling: not a split
    p = Pipeline.reproduce("names", "tiny-sm", tmp_path, 1, tmp_path / "out")
    assert p.presets == ("S", "M")
    ev = p.evals
    assert [p.at(ev / "bc", h) for h in p.presets] == [ev / "bc", ev / "bc-M"]
    assert [p.at(ev / "bc-test", h) for h in p.presets] == [ev / "bc-test", ev / "bc-M-test"]
    assert not any(tmp_path.iterdir())  # naming touches nothing
