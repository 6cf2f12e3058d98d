"""`pirlnav quickstart`: from nothing to a BC -> RL policy and its report, on this machine.

Stages (each cached; see stages.py): S houses and train / val / test episodes of a benchmark
(v2 by default, docs/benchmark.md), FE demonstrations, BC pretraining, RL finetuning with the
`pirlnav` recipe on train episodes of other houses than the demos', evaluation of BC and of
BC -> RL on val and on test (the headline: test, with intervals clustered by house), and the
report: data/runs/quickstart/{report.md, results.json, curves.png, videos}.
Every stage is one call of `pirlnav.api` (the functions under the ordinary commands), so
what the quickstart does a user can redo step by step, in Python or on the command line.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from pirlnav.atomic import write_text_atomic
from pirlnav.experiments.pipeline import Pipeline, eval_name, overall
from pirlnav.experiments.stages import fmt_seconds


@dataclass(frozen=True)
class QuickstartScale:
    """Sizes of one quickstart; `default` fits the 30-minute budget on 2 CPU cores."""

    demos: int = 1500
    """FE demonstrations."""
    demos_per_house: int = 5
    """Episodes tried per train house, so about demos / demos_per_house houses (the first
    quickstart took 20: 75 houses; 5 gives 300, measured in docs/agent-v1.md)."""
    rl_houses: int = 400
    """Train houses of the RL episodes (20 each), from the benchmark's first RL house: in v2
    other houses than the demos' (Benchmark.rl_house_start), so RL never finetunes on a
    demo's episode (in v1 they overlapped the demos' houses)."""
    bc_steps: int = 3_000_000
    """BC env steps (1M underfits: training accuracy 0.63-0.68; 3M reached 0.75 and 20.5% val
    success, docs/agent-v1.md)."""
    semantic_aux: float = 5.0
    """Weight of BC's auxiliary semantic loss (`bc --semantic-aux`; not in the paper): from the
    3M-step BC's 20.5% val success to 36.0% at 5 (28.5% at 1), docs/agent-v1.md."""
    rl_steps: int = 3_500_000
    """RL env steps. From the paper's BC RL was the strongest lever (31.0% val at 3M, 47.0% at 6M,
    docs/agent-v1.md). On v2 from the BC with the semantic loss, RL still gains at 2.5M: on all
    1,000 v2 S val episodes, the same runs at 2.5M / 3.5M / 4M steps gave 47.4 / 53.6 / 57.6%
    (seed 0) and 41.4 / 46.7 / 46.0% (seed 1); 3.5M is what the 30-minute budget holds now that
    BC reads its frames from the cache (docs/results.md, "re-balanced")."""
    val_houses: int | None = None
    """Houses of the val split (None: the benchmark's full split, v2: 50)."""
    val_per_house: int | None = None
    """Episodes per house of the val split (None: the benchmark's, 20)."""
    test_houses: int | None = None
    """Houses of the test split (None: the benchmark's full split, v2: 50)."""
    test_per_house: int | None = None
    """Episodes per house of the test split (None: the benchmark's, 20)."""
    eval_episodes: int = 200
    """Val episodes of each evaluation, spread over every val house (a subset in v2)."""
    test_episodes: int = 500
    """Test episodes of each evaluation, spread over every test house (the headline)."""
    videos: int = 3
    envs: int = 16
    """Environments of demo collection (x2) and BC (and of evaluation when eval_envs is None)."""
    eval_envs: int | None = 64
    """Environments of each evaluation (None: envs): 1,000 episodes in 57 s at 64 against 81
    s at 16 (docs/performance.md); each env samples its own actions, so the count is part of
    what an evaluation's numbers are."""
    rl_envs: int = 64
    """Environments per RL update (64 x 64 = 4,096 steps, half the paper's 8,192 per update;
    with 16 the finetuned policy collapsed late in a 1.5M-step run)."""
    critic_until: float = 250_000
    """End of the critic phase: env steps, or a fraction of rl_steps when <= 1 (paper: 8M of
    300M). 250k steps is where the 2.5M-step quickstart ended it (0.1), so a longer run is
    that run continued."""
    warmup_until: float = 500_000
    """End of the transition window: env steps, or a fraction of rl_steps when <= 1 (paper:
    12M of 300M; the 2.5M-step quickstart's 0.2)."""
    critic_lr: float = 1e-3
    """Critic rate in phase 1 (paper: 2.5e-4 over 300M steps; larger for a run this short)."""
    final_lr: float = 2.5e-4
    """Actor / critic rate after the window (paper: 1.5e-5; at 1.5e-5 and 1e-4 the policy did
    not move measurably in 600k steps, docs/results-v1.md)."""
    entropy_coef: float = 0.001
    """Entropy bonus (public code: 0.01 raised the entropy 0.70 -> 1.06 and halved the
    training success in 270k steps; 0 let it fall to 0.2-0.4; docs/results-v1.md)."""
    presets: tuple[str, ...] = ("S",)
    """House presets: each gets `demos` FE demos, `rl_houses` RL houses and its own val
    episodes; BC and RL train on all of them together; results.json's `bc` / `pirlnav` are the
    first preset's, `presets` has every one's."""
    rates: dict[str, float] = field(
        default_factory=lambda: {
            "episodes": 70.0,
            "demo-fe": 0.13,
            "bc": 570 / 3e6,
            "rl": 590 / 2.5e6,
            "eval": 0.07,
        }
    )
    """Seconds per unit by stage kind (pipeline.RATES's units), for the time-left display:
    v2's run of 2026-12-20 divided by that day's 1.7x slowdown (docs/results.md); BC from the
    frame cache (the bench's 1.55x over replay, and about 40 s to make it); evaluation at 64
    envs (docs/performance.md)."""


SCALES = {
    "default": QuickstartScale(),
    # S and M houses for >= 70% on S val and >= 45% on M val in <= 3 h (issue 10): from an
    # empty folder on 2 cores, 1.75 h, BC 60.0 -> BC -> RL 74.5% on S, 35.5 -> 47.5% on M; seed
    # 1: 49.5 -> 77.5% and 30.0 -> 54.5% (2026-12-16, docs/results-v1.md). Rates: seed 0's
    # stage times.
    "large": QuickstartScale(
        presets=("S", "M"),
        demos=3000,
        bc_steps=10_000_000,
        rl_steps=6_000_000,
        test_episodes=1000,
        critic_until=0.1,
        warmup_until=0.2,
        eval_envs=None,
        rates={"episodes": 57.0, "demo-fe": 0.15, "bc": 2.96e-4, "rl": 2.98e-4, "eval": 0.15},
    ),
    "tiny": QuickstartScale(
        demos=12,
        demos_per_house=6,
        rl_houses=3,
        bc_steps=4 * 64 * 3,
        rl_steps=4 * 64 * 3,
        val_houses=2,
        val_per_house=3,
        test_houses=2,
        test_per_house=3,
        eval_episodes=6,
        test_episodes=4,
        videos=1,
        envs=4,
        rl_envs=4,
        critic_until=0.1,
        warmup_until=0.2,
        eval_envs=None,
        rates={"episodes": 5.0, "demo-fe": 0.8, "bc": 0.013, "rl": 0.013, "eval": 0.8},
    ),
}
EVAL_SPLITS = ("val", "test")
"""Splits every policy is evaluated on: val (for choosing) and test (for reporting)."""


def quickstart_pipeline(
    data_dir: str = "data",
    scale: str = "default",
    out: str | None = None,
    seed: int = 0,
    benchmark: str = "v2",
) -> Pipeline:
    """The quickstart's stages: houses and episodes, FE demos, BC, RL with the pirlnav
    recipe, and the evaluations of BC and BC -> RL on every preset's val and test."""
    from pirlnav.layout import runs_dir
    from pirlnav.task.benchmark import get_benchmark

    if scale not in SCALES:
        raise ValueError(f"unknown quickstart scale {scale!r}; expected one of {', '.join(SCALES)}")
    sc = SCALES[scale]
    bench = get_benchmark(benchmark).name
    data = Path(data_dir)
    root = Path(out) if out else runs_dir(data) / run_folder(scale, seed, bench)
    p = Pipeline(
        "quickstart",
        sc,
        data,
        root,
        f"quickstart-{scale}",
        benchmark=bench,
        splits=("train", *EVAL_SPLITS),
        rates=sc.rates,
    )
    bc_run, rl_run = root / "bc", root / "pirlnav"
    p.episodes()
    p.demos("fe", sc.demos)
    # BC sees exactly the first sc.demos of each dataset, should a larger scale have added more
    p.bc(bc_run, p.first_demos("fe", sc.demos), seed=seed)
    p.finetune(rl_run, bc_run, "pirlnav", seed)
    for split in EVAL_SPLITS:
        n = sc.eval_episodes if split == "val" else sc.test_episodes
        for name, run, label in (("bc", bc_run, "BC"), ("pirlnav", rl_run, "BC -> RL")):
            out_dir = p.evals / eval_name(name, sc.presets[0], sc.presets, split)
            video = sc.videos if split == "test" else 0
            p.evaluate(out_dir, run, split, n, video, label=label)
    return p


def quickstart(
    data_dir: str = "data",
    scale: str = "default",
    out: str | None = None,
    seed: int = 0,
    plan: bool = False,
    benchmark: str = "v2",
) -> dict:
    """Run (or finish) the quickstart on a benchmark's houses and episodes; returns what
    results.json holds. `seed` seeds BC and RL (their initialisation, demo order, augmentation
    and RL's sampling); the houses, episodes, demos and the evaluations' sampling stay the
    same, so two seeds pair over the same val and test episodes with `pirlnav compare`.
    `plan`: print what is left to do and its estimate, run nothing, and return
    {"plan_seconds": ...}."""
    p = quickstart_pipeline(data_dir, scale, out, seed, benchmark)
    if plan:
        return {"plan_seconds": p.plan()}
    seconds = p.execute()
    root = p.root
    results = write_report(
        root, root / "bc", root / "pirlnav", seconds, scale, p.presets, p.benchmark
    )
    for h, r in results["presets"].items():
        t, v = r["test"], r["val"]
        print(
            f"quickstart: BC success {100 * t['bc']['success']:.1f}%, BC -> RL "
            f"{100 * t['pirlnav']['success']:.1f}% on {t['pirlnav']['episodes']} {h} test "
            f"episodes of {t['pirlnav']['houses']} houses (val: {100 * v['bc']['success']:.1f}"
            f"% and {100 * v['pirlnav']['success']:.1f}%)"
        )
    print(f"quickstart: report in {root / 'report.md'}")
    return results


def run_folder(scale: str, seed: int = 0, benchmark: str = "v2") -> str:
    """The quickstart's folder under DATA/runs: `quickstart`, or `quickstart-SCALE` for a
    scale other than the default, with `-v1` for benchmark v1 and `-seedN` for a seed other
    than 0 (so scales, benchmarks and seeds never set each other's runs aside)."""
    name = "quickstart" if scale == "default" else f"quickstart-{scale}"
    name += "" if benchmark == "v2" else f"-{benchmark}"
    return name if seed == 0 else f"{name}-seed{seed}"


def arm_numbers(path: Path, split: str) -> dict:
    """One policy's numbers on one split from its evaluation's results.json: success, SPL and
    soft SPL, their 95% intervals clustered by house (`*_ci95_clustered`), episodes, houses."""
    numbers = {k.replace("_ci95", "_ci95_clustered"): v for k, v in overall(path).items()}
    return {"split": split} | numbers


def paired_difference(bc_path: Path, rl_path: Path) -> tuple[float, float, int, int]:
    """Success of RL minus BC over the same episodes: mean, 95% half-width clustered by house,
    episodes only RL solved, episodes only BC solved (pairing removes the episodes' own
    difficulty)."""
    import numpy as np

    from pirlnav.evaluate.compare import episode_successes, paired

    a, b = (episode_successes(p)[0] for p in (bc_path, rl_path))
    if a.keys() != b.keys():  # joined on (scene_id, episode_id): habitat renumbers per scene
        raise ValueError(f"{bc_path} and {rl_path} evaluated different episodes")
    keys = sorted(a)
    d = np.array([b[k] - a[k] for k in keys])
    p = paired(d, np.array([k[0] for k in keys]))
    return p["mean"], p["ci95"], int((d > 0).sum()), int((d < 0).sum())


def run_settings(bc_run: Path, rl_run: Path) -> dict:
    """What the two runs were trained with, from their own config.json files and the demo
    dataset's meta.json (never from the code's current defaults)."""
    bc = json.loads((bc_run / "config.json").read_text())
    rl = json.loads((rl_run / "config.json").read_text())
    as_list = lambda v: [v] if isinstance(v, str) else v or []  # noqa: E731 -- one or several
    folders = as_list(bc["demos"])
    metas = [json.loads((Path(f) / "meta.json").read_text()) for f in folders]
    return {
        "demos": sum(m["demos"] for m in metas),
        "demo_houses": sum(len(m["houses"]) for m in metas),
        "demo_presets": [Path(f).parent.name for f in folders],  # DATA/demos/fe/PRESET/train
        "bc_steps": bc["total_steps"],
        "bc_envs": bc["num_envs"],
        "shuffle_demos": bc.get("shuffle_demos", False),
        "semantic_aux": bc.get("semantic_aux", 0.0),
        "rl_steps": rl["total_steps"],
        "rl_envs": rl["num_envs"],
        "rl_episodes": as_list(rl.get("episodes")),
        "critic_until": rl["critic_until"],
        "warmup_until": rl["warmup_until"],
        "critic_lr": rl["critic_lr"],
        "final_lr": rl["final_lr"],
        "entropy_coef": rl["entropy_coef"],
        "bc_seed": bc.get("seed", 0),
        "rl_seed": rl.get("seed", 0),
    }


def _split_results(root: Path, h: str, presets: tuple[str, ...], split: str) -> dict:
    """BC's and BC -> RL's overall numbers on one preset's split, and their paired difference."""
    paths = {
        n: root / "evals" / eval_name(n, h, presets, split) / "results.json"
        for n in ("bc", "pirlnav")
    }
    diff, half, only_rl, only_bc = paired_difference(paths["bc"], paths["pirlnav"])
    return {n: arm_numbers(path, split) for n, path in paths.items()} | {
        "paired_success_difference": {
            "mean": diff,
            "ci95": half,
            "only_rl": only_rl,
            "only_bc": only_bc,
        }
    }


def write_report(
    root: Path,
    bc_run: Path,
    rl_run: Path,
    seconds: dict,
    scale: str,
    presets: tuple[str, ...] = ("S",),
    benchmark: str = "v2",
) -> dict:
    """report.md, results.json and curves.png from the runs and evaluations under `root`.
    results.json's `bc` / `pirlnav` (with their paired difference) are the first preset's test
    numbers, the ones to report; `val` holds its val numbers (for choosing); `presets` has
    every preset's `test` and `val`."""
    from pirlnav.evaluate.evaluator import INTERVAL
    from pirlnav.learn.plot import plot_runs

    by_preset = {h: {s: _split_results(root, h, presets, s) for s in EVAL_SPLITS} for h in presets}
    first = by_preset[presets[0]]
    total = float(sum(seconds.values()))
    st = run_settings(bc_run, rl_run)
    results = {
        "bc": first["test"]["bc"],
        "pirlnav": first["test"]["pirlnav"],
        "paired_success_difference": first["test"]["paired_success_difference"],
        "val": first["val"],
        "benchmark": benchmark,
        "seconds": total,
        "scale": scale,
        "sizes": st,
        "presets": by_preset,
    }
    plot_runs([rl_run], root / "curves.png", labels=["BC -> RL (pirlnav)"])
    plot_runs([bc_run], root / "bc_curve.png", labels=["BC"])
    videos = []
    for name in ("bc", "pirlnav"):
        src = root / "evals" / eval_name(name, presets[0], presets, "test") / "videos"
        for gif in sorted(src.glob("*.gif")) if src.exists() else []:
            dst = root / "videos" / f"{name}-{gif.name}"
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(gif, dst)
            videos.append(dst.relative_to(root))

    def pct(r: dict, k: str) -> str:
        half = r[k + "_ci95_clustered"]
        return f"{100 * r[k]:.1f} ± " + ("—" if half is None else f"{100 * half:.1f}")

    table, verdicts = [], []
    for h, r in by_preset.items():
        for label, key in (("BC", "bc"), ("BC -> RL (pirlnav)", "pirlnav")):
            t, v = r["test"][key], r["val"][key]
            table.append(
                f"| {label} | {h} | {t['episodes']} in {t['houses']} | "
                f"**{pct(t, 'success')}** | {pct(t, 'spl')} | {pct(t, 'soft_spl')} | "
                f"{v['episodes']} in {v['houses']} | {pct(v, 'success')} | "
                f"{pct(v, 'spl')} |"
            )
        p = r["test"]["paired_success_difference"]
        verdict = (
            "BC -> RL is above BC"
            if p["ci95"] == p["ci95"] and p["mean"] - p["ci95"] > 0
            else "BC -> RL is not clearly above BC at this scale (the paired interval includes 0)"
        )
        verdicts.append(
            f"{h} test: success {100 * p['mean']:+.1f} ± {100 * p['ci95']:.1f} "
            f"points over the same episodes, clustered by house (RL solved "
            f"{p['only_rl']} that BC did not, BC {p['only_bc']} that RL did not): "
            f"{verdict}."
        )
    frac = lambda x: f"{x / st['rl_steps']:.0%}"  # noqa: E731
    houses = " and ".join(presets)
    cite = ", ".join(
        f"pirlnav-objectnav {benchmark}, {h} test, "
        f"{by_preset[h]['test']['pirlnav']['episodes']} episodes"
        for h in presets
    )
    lines = [
        f"# Quickstart: BC -> RL on embedded {houses} houses (benchmark {benchmark})",
        "",
        f"{st['demos']} frontier-exploration demos from {st['demo_houses']} train houses "
        f"({', '.join(st['demo_presets'])}), BC "
        f"for {st['bc_steps']:,} steps ({st['bc_envs']} envs, demos "
        f"{'shuffled every epoch' if st['shuffle_demos'] else 'in dataset order'}"
        + (
            f"; plus {st['semantic_aux']:g} x an auxiliary loss predicting from the visual "
            "features which objects each frame shows, not in the paper"
            if st["semantic_aux"]
            else ""
        )
        + "), RL "
        f"finetuning with the PIRLNav recipe for {st['rl_steps']:,} steps on the episodes of "
        f"{', '.join(f'`{e}`' for e in st['rl_episodes'])} (critic only for the first "
        f"{frac(st['critic_until'])}, transition window to {frac(st['warmup_until'])}; "
        f"{st['rl_envs']} envs x 64 steps "
        f"per update; critic rate {st['critic_lr']:g} then {st['final_lr']:g} for both, "
        f"entropy bonus {st['entropy_coef']:g}; the paper's rates are 2.5e-4 and 1.5e-5 over "
        f"300M steps), evaluated on test episodes (for reporting) and val episodes (for "
        "choosing) of unseen houses, each a subset spread over every house of its split, "
        f"actions sampled from each policy as in RL training. ± is the {INTERVAL}. Settings "
        "are read from the runs' own config.json.",
        "",
        "| policy | houses | test episodes | **test success (%)** | test SPL (%) | "
        "test soft SPL (%) | val episodes | val success (%) | val SPL (%) |",
        "| --- | --- | ---: | --- | --- | --- | ---: | --- | --- |",
        *table,
        "",
        *verdicts,
        "",
        f"Cite as: {cite}.",
        "",
        f"Total time {fmt_seconds(total)} (scale "
        f"`{scale}`, BC seed {st['bc_seed']}, RL seed {st['rl_seed']}).",
        "",
        "## Stages",
        "",
        "| stage | seconds |",
        "| --- | ---: |",
        *[f"| {k} | {v:.0f} |" for k, v in seconds.items()],
        "",
        "## Learning curves",
        "",
        "RL finetuning: training success, critic loss and learning "
        "rates (actor solid, critic dashed).",
        "",
        "![RL curves](curves.png)",
        "",
        "BC:",
        "",
        "![BC curve](bc_curve.png)",
        "",
        "## Episodes (test)",
        "",
        *[f"![{v.stem}]({v.as_posix()})" for v in videos],
        "",
    ]
    write_text_atomic(root / "report.md", "\n".join(lines))
    from pirlnav.evaluate.intervals import json_safe

    results = json_safe(results)
    write_text_atomic(root / "results.json", json.dumps(results, indent=1))
    return results
