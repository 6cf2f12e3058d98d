"""`pirlnav quickstart`: from nothing to a BC -> RL policy and its report, on this machine.

Stages (each cached; see stages.py): S houses and train / val episodes, FE demonstrations,
BC pretraining, RL finetuning with the `pirlnav` recipe, evaluation of BC and of BC -> RL on
val, and the report: data/runs/quickstart/{report.md, results.json, curves.png, videos}.
Every stage is one call of `pirlnav.api` (the functions under the ordinary commands), so
what the quickstart does a user can redo step by step, in Python or on the command line.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from pirlnav.atomic import write_text_atomic
from pirlnav.experts.demos import demo_meta
from pirlnav.experiments.stages import (
    Call,
    Stage,
    demo_count,
    fmt_seconds,
    output_done,
    run_output_stage,
    run_stages,
    run_training,
    train_done,
)


@dataclass(frozen=True)
class QuickstartScale:
    """Sizes of one quickstart; `default` fits the 30-minute budget on 2 CPU cores."""

    demos: int = 1500
    """FE demonstrations."""
    demos_per_house: int = 5
    """Episodes tried per train house, so about demos / demos_per_house houses (the first
    quickstart took 20: 75 houses; 5 gives 300, measured in docs/agent.md)."""
    rl_houses: int = 400
    """Train houses of the RL episodes (20 each): beyond the demos', so RL does not finetune
    on the very episodes BC memorised (docs/agent.md)."""
    bc_steps: int = 3_000_000
    """BC env steps (1M underfits: training accuracy 0.63-0.68; 3M reached 0.75 and 20.5% val
    success, docs/agent.md)."""
    semantic_aux: float = 5.0
    """Weight of BC's auxiliary semantic loss (`bc --semantic-aux`; not in the paper): from the
    3M-step BC's 20.5% val success to 36.0% at 5 (28.5% at 1), docs/agent.md."""
    rl_steps: int = 2_500_000
    """RL env steps. From the paper's BC RL was the strongest lever (31.0% val at 3M, 47.0% at 6M,
    docs/agent.md); from the BC with the semantic loss, 2.5M steps gave 58.5% from an empty
    folder in 28.3 min (3M: 57.0% in 31.6 min, 5M: 57.5% in 38.9 min on slow days)."""
    val_houses: int = 10
    val_per_house: int = 20
    eval_episodes: int = 200
    videos: int = 3
    envs: int = 16
    """Environments of demo collection (x2), BC and evaluation."""
    rl_envs: int = 64
    """Environments per RL update (64 x 64 = 4,096 steps, half the paper's 8,192 per update;
    with 16 the finetuned policy collapsed late in a 1.5M-step run)."""
    critic_until: float = 0.1
    """End of the critic phase, as a fraction of rl_steps (paper: 8M of 300M)."""
    warmup_until: float = 0.2
    """End of the transition window, fraction of rl_steps (paper: 12M of 300M)."""
    critic_lr: float = 1e-3
    """Critic rate in phase 1 (paper: 2.5e-4 over 300M steps; larger for a run this short)."""
    final_lr: float = 2.5e-4
    """Actor / critic rate after the window (paper: 1.5e-5; at 1.5e-5 and 1e-4 the policy did
    not move measurably in 600k steps, docs/results.md)."""
    entropy_coef: float = 0.001
    """Entropy bonus (public code: 0.01 raised the entropy 0.70 -> 1.06 and halved the
    training success in 270k steps; 0 let it fall to 0.2-0.4; docs/results.md)."""
    estimates: tuple[float, ...] = (55, 190, 750, 520, 25, 25, 5)
    """Seconds per stage on the 2-core machine, for the time-left display."""


SCALES = {
    "default": QuickstartScale(),
    "tiny": QuickstartScale(demos=12, demos_per_house=6, rl_houses=3, bc_steps=4 * 64 * 3,
                            rl_steps=4 * 64 * 3, val_houses=2,
                            val_per_house=3, eval_episodes=6, videos=1, envs=4, rl_envs=4,
                            estimates=(5, 10, 10, 10, 5, 5, 1)),  # fmt: skip
}


def quickstart(data_dir: str = "data", scale: str = "default", out: str | None = None) -> dict:
    """Run (or finish) the quickstart; returns what results.json holds."""
    from pirlnav import api
    from pirlnav.experts.collect import demos_dir
    from pirlnav.learn.bc import BCConfig
    from pirlnav.learn.ppo import PPOConfig
    from pirlnav.learn.runs import checkpoint_file

    if scale not in SCALES:
        raise ValueError(f"unknown quickstart scale {scale!r}; expected one of {', '.join(SCALES)}")
    sc = SCALES[scale]
    data = Path(data_dir)
    root = Path(out) if out else data / "runs" / "quickstart"
    d = {"data_dir": str(data)}
    demos = demos_dir(data, "fe", "S", "train")
    bc_run, rl_run = root / "bc", root / "pirlnav"
    runs_rel = lambda p: str(p.relative_to(data / "runs"))  # noqa: E731 -- run names
    ep = {split: data / "episodes" / "S" / f"quickstart-{scale}" / split
          for split in ("train", "val")}  # fmt: skip
    ep_call = {
        "val": Call(api.make_episodes, {"split": "val", "houses": sc.val_houses,
                                        "per_house": sc.val_per_house, "out": str(ep["val"]), **d}),
        "train": Call(api.make_episodes, {"split": "train", "houses": sc.rl_houses,
                                          "per_house": 20, "out": str(ep["train"]), **d}),
    }  # fmt: skip
    demo_call = Call(api.collect_demos, {"source": "fe", "num": sc.demos,
                                         "per_house": sc.demos_per_house, "envs": 2 * sc.envs,
                                         **d})  # fmt: skip
    bc_call = Call(api.train_bc, {"demos": str(demos), "name": runs_rel(bc_run), **d,
                                  "cfg": BCConfig(total_steps=sc.bc_steps, num_envs=sc.envs,
                                                  semantic_aux=sc.semantic_aux)})
    rl_cfg = PPOConfig(recipe="pirlnav", total_steps=sc.rl_steps, critic_until=sc.critic_until,
                       warmup_until=sc.warmup_until, critic_lr=sc.critic_lr,
                       final_lr=sc.final_lr, entropy_coef=sc.entropy_coef,
                       num_envs=sc.rl_envs)  # fmt: skip
    rl_call = Call(api.finetune, {"cfg": rl_cfg, "init": str(bc_run), "episodes": str(ep["train"]),
                                  "name": runs_rel(rl_run), **d})  # fmt: skip

    def episodes_done() -> bool:
        return all(output_done(ep[s], ep_call[s], made=f"{s}.json.gz") for s in ep)

    def episodes():
        for s in ep:
            if not output_done(ep[s], ep_call[s], made=f"{s}.json.gz"):
                run_output_stage(ep[s], ep_call[s])

    def eval_stage(name: str, run: Path) -> Stage:
        out = root / "evals" / name
        call = Call(api.evaluate, {"target": str(run), "episodes": str(ep["val"]),
                                   "num_episodes": sc.eval_episodes, "envs": sc.envs,
                                   "sample": True, "video": sc.videos, "out": str(out), **d})
        return Stage(f"evaluate {'BC' if name == 'bc' else 'BC -> RL'} on val",
                     sc.estimates[4 if name == "bc" else 5],
                     lambda: output_done(out, call, (checkpoint_file(run),)),
                     lambda: run_output_stage(out, call, (checkpoint_file(run),)))

    def demos_done() -> bool:  # collect_demos refuses a folder of another --per-house
        return demo_count(demos) >= sc.demos and demo_meta(demos).get(
            "episodes_per_house") == sc.demos_per_house

    stages = [
        Stage("houses and episodes", sc.estimates[0], episodes_done, episodes),
        Stage(f"{sc.demos} FE demonstrations", sc.estimates[1], demos_done, demo_call),
        Stage(f"BC, {sc.bc_steps:,} steps", sc.estimates[2],
              lambda: train_done(bc_run, bc_call, sc.bc_steps),
              lambda: run_training(bc_run, bc_call)),
        Stage(f"RL finetuning (pirlnav), {sc.rl_steps:,} steps", sc.estimates[3],
              lambda: train_done(rl_run, rl_call, sc.rl_steps),
              lambda: run_training(rl_run, rl_call)),
        eval_stage("bc", bc_run),
        eval_stage("pirlnav", rl_run),
    ]  # fmt: skip
    times_path = root / "stage_seconds.json"
    previous = json.loads(times_path.read_text()) if times_path.exists() else {}
    seconds = run_stages(stages, "quickstart")
    seconds = {k: v or previous.get(k, 0.0) for k, v in seconds.items()}  # cached: earlier time
    write_text_atomic(times_path, json.dumps(seconds, indent=1))
    results = write_report(root, bc_run, rl_run, seconds, scale)
    print(f"quickstart: BC success {100 * results['bc']['success']:.1f}%, BC -> RL "
          f"{100 * results['pirlnav']['success']:.1f}% on {results['pirlnav']['episodes']} val "
          f"episodes; report in {root / 'report.md'}")  # fmt: skip
    return results


def _overall(path: Path) -> dict:
    r = json.loads(path.read_text())
    o = r["overall"]
    return {k: o[k]["mean"] for k in ("success", "spl", "soft_spl")} | {
        f"{k}_ci95": o[k]["ci95"] for k in ("success", "spl", "soft_spl")
    } | {"episodes": r["episodes"]}


def paired_difference(bc_path: Path, rl_path: Path) -> tuple[float, float, int, int]:
    """Success of RL minus BC over the same episodes: mean, 95% half-width, episodes only RL
    solved, episodes only BC solved (pairing removes the episodes' own difficulty)."""
    import numpy as np

    from pirlnav.evaluate.compare import episode_successes

    a, b = (episode_successes(p)[0] for p in (bc_path, rl_path))
    if a.keys() != b.keys():  # joined on (scene_id, episode_id): habitat renumbers per scene
        raise ValueError(f"{bc_path} and {rl_path} evaluated different episodes")
    d = np.array([b[k] - a[k] for k in a])
    half = 1.96 * d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else 0.0
    return float(d.mean()), float(half), int((d > 0).sum()), int((d < 0).sum())


def run_settings(bc_run: Path, rl_run: Path) -> dict:
    """What the two runs were trained with, from their own config.json files and the demo
    dataset's meta.json (never from the code's current defaults)."""
    bc = json.loads((bc_run / "config.json").read_text())
    rl = json.loads((rl_run / "config.json").read_text())
    meta = json.loads((Path(bc["demos"]) / "meta.json").read_text())
    return {
        "demos": meta["demos"], "demo_houses": len(meta["houses"]), "bc_steps": bc["total_steps"],
        "bc_envs": bc["num_envs"], "shuffle_demos": bc.get("shuffle_demos", False),
        "semantic_aux": bc.get("semantic_aux", 0.0),
        "rl_steps": rl["total_steps"], "rl_envs": rl["num_envs"],
        "rl_episodes": rl.get("episodes"), "critic_until": rl["critic_until"],
        "warmup_until": rl["warmup_until"], "critic_lr": rl["critic_lr"],
        "final_lr": rl["final_lr"], "entropy_coef": rl["entropy_coef"],
    }  # fmt: skip


def write_report(root: Path, bc_run: Path, rl_run: Path, seconds: dict, scale: str) -> dict:
    """report.md, results.json and curves.png from the runs and evaluations under `root`."""
    from pirlnav.learn.plot import plot_runs

    bc, rl = _overall(root / "evals" / "bc" / "results.json"), _overall(
        root / "evals" / "pirlnav" / "results.json")
    total = float(sum(seconds.values()))
    st = run_settings(bc_run, rl_run)
    results = {"bc": bc, "pirlnav": rl, "seconds": total, "scale": scale, "sizes": st}
    plot_runs([rl_run], root / "curves.png", labels=["BC -> RL (pirlnav)"])
    plot_runs([bc_run], root / "bc_curve.png", labels=["BC"])
    videos = []
    for name in ("bc", "pirlnav"):
        src = root / "evals" / name / "videos"
        for gif in sorted(src.glob("*.gif")) if src.exists() else []:
            dst = root / "videos" / f"{name}-{gif.name}"
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(gif, dst)
            videos.append(dst.relative_to(root))
    diff, half, only_rl, only_bc = paired_difference(root / "evals" / "bc" / "results.json",
                                                     root / "evals" / "pirlnav" / "results.json")
    results["paired_success_difference"] = {"mean": diff, "ci95": half, "only_rl": only_rl,
                                            "only_bc": only_bc}  # fmt: skip
    verdict = ("BC -> RL is above BC" if diff - half > 0 else
               "BC -> RL is not clearly above BC at this scale (the paired interval includes 0)")
    row = lambda n, r: (f"| {n} | {100 * r['success']:.1f} ± {100 * r['success_ci95']:.1f} | "  # noqa: E731
                        f"{100 * r['spl']:.1f} ± {100 * r['spl_ci95']:.1f} | "
                        f"{100 * r['soft_spl']:.1f} ± {100 * r['soft_spl_ci95']:.1f} |")
    frac = lambda x: f"{x / st['rl_steps']:.0%}"  # noqa: E731
    lines = [
        "# Quickstart: BC -> RL on embedded S houses", "",
        f"{st['demos']} frontier-exploration demos from {st['demo_houses']} train houses, BC "
        f"for {st['bc_steps']:,} steps ({st['bc_envs']} envs, demos "
        f"{'shuffled every epoch' if st['shuffle_demos'] else 'in dataset order'}"
        + (f"; plus {st['semantic_aux']:g} x an auxiliary loss predicting from the visual "
           "features which objects each frame shows, not in the paper"
           if st["semantic_aux"] else "") + "), RL "
        f"finetuning with the PIRLNav recipe for {st['rl_steps']:,} steps on the episodes of "
        f"`{st['rl_episodes']}` (critic only for the first {frac(st['critic_until'])}, "
        f"transition window to {frac(st['warmup_until'])}; {st['rl_envs']} envs x 64 steps "
        f"per update; critic rate {st['critic_lr']:g} then {st['final_lr']:g} for both, "
        f"entropy bonus {st['entropy_coef']:g}; the paper's rates are 2.5e-4 and 1.5e-5 over "
        f"300M steps), evaluated on {rl['episodes']} val episodes in unseen houses, actions "
        "sampled from each policy as in RL training (95% intervals). Settings are read from "
        "the runs' own config.json.", "",
        "| policy | success (%) | SPL (%) | soft SPL (%) |", "| --- | --- | --- | --- |",
        row("BC", bc), row("BC -> RL (pirlnav)", rl), "",
        f"Success {100 * diff:+.1f} ± {100 * half:.1f} points over the same episodes (RL "
        f"solved {only_rl} that BC did not, BC {only_bc} that RL did not): {verdict}. Total "
        f"time {fmt_seconds(total)} (scale `{scale}`).", "",
        "## Stages", "", "| stage | seconds |", "| --- | ---: |",
        *[f"| {k} | {v:.0f} |" for k, v in seconds.items()], "",
        "## Learning curves", "", "RL finetuning: training success, critic loss and learning "
        "rates (actor solid, critic dashed).", "", "![RL curves](curves.png)", "",
        "BC:", "", "![BC curve](bc_curve.png)", "",
        "## Episodes", "", *[f"![{v.stem}]({v.as_posix()})" for v in videos], "",
    ]  # fmt: skip
    write_text_atomic(root / "report.md", "\n".join(lines))
    write_text_atomic(root / "results.json", json.dumps(results, indent=1))
    return results
