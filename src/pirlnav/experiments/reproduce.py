"""`pirlnav reproduce EXPERIMENT`: one of the paper's experiments at a scale this machine runs.

    table2   RL-finetuning ablations and VPT from one FE BC checkpoint (paper Tables 1-2)
    sources  SP against FE demonstrations: BC, then BC -> RL, at equal BC steps and at equal
             BC train success (paper section 6)
    scaling  BC and BC -> RL against the number of FE demonstrations (the paper's teaser)

Every step is a cached `Stage` that makes one call of `pirlnav.api` (`make_episodes`,
`collect_demos`, `train_bc`, `finetune`, `evaluate`: the functions under the ordinary
commands), so a second run skips what is done and an interrupted one resumes. The report
(report.md beside the paper's numbers, results.json, PNGs) goes to DATA/reproduce/EXPERIMENT or
--out; runs and evaluations to DATA/runs/reproduce/EXPERIMENT/SCALE, episodes to
DATA/episodes/BENCHMARK/PRESET/reproduce-SCALE, so scales never mix and a new --out reuses
everything already computed. A scale of several house presets (`large`: S and M) trains every
run on all of them and evaluates every run on each preset's val.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

from pirlnav import api
from pirlnav.atomic import atomic_path, write_text_atomic
from pirlnav.experiments.quickstart import eval_name
from pirlnav.experiments.stages import (
    Call,
    FirstDemos,
    Stage,
    adopt_twin,
    copyable_twin,
    demo_count,
    last_step,
    one_or_all,
    output_done,
    plan_stages,
    run_output_stage,
    run_stages,
    run_training,
    stage_key,
    stamp_matches,
    train_done,
    trained_fraction,
)
from pirlnav.layout import (
    checkpoint_file,
    demos_dir,
    episodes_dir,
    kept_checkpoint,
    last_checkpoint,
    reproduce_dir,
    run_dir,
    runs_dir,
)

EXPERIMENTS = ("table2", "sources", "scaling", "failures")
TABLE2_RECIPES = ("naive", "critic-only", "critic-decay", "actor-warmup", "vpt", "pirlnav")
SOURCES = ("sp", "fe")


@dataclass(frozen=True)
class ReproduceScale:
    """Sizes of one reproduction. `default` is the paper's recipe at a few hours per experiment
    on 2 CPU cores, where BC stays near 10% val success; `strong` is the quickstart's agent (BC
    3M steps with the semantic loss, ~35%), where Table 2's recipes can be told apart."""

    demos: int = 1500
    """Demonstrations per source for table2 and sources (the paper: 20k HD, 240k SP, 70k FE)."""
    demos_per_house: int = 5
    """Episodes tried per train house for the demos (more houses, more varied demos)."""
    rl_houses: int = 400
    """Train houses of the RL episodes (20 each): beyond the demos' (docs/agent.md)."""
    scaling_demos: tuple[int, ...] = (250, 500, 1000, 1500)
    """FE demo counts of the scaling experiment (each BC uses the first n of one dataset)."""
    bc_steps: int = 1_000_000
    """BC env steps of every BC run (paper: 500M for Table 2, ~12M per source in section 6)."""
    semantic_aux: float = 0.0
    """Weight of BC's auxiliary semantic loss (`bc --semantic-aux`; not in the paper, 0: off)."""
    rl_steps: int = 600_000
    """RL env steps of every finetuning run (paper: 300M)."""
    seeds: int = 2
    """RL seeds per method (--seeds overrides)."""
    critic_until: float = 0.1
    """End of the critic phase, fraction of rl_steps (paper: 8M of 300M)."""
    warmup_until: float = 0.2
    """End of the transition window, fraction of rl_steps (paper: 12M of 300M)."""
    critic_lr: float = 1e-3
    """Critic rate in phase 1 (paper: 2.5e-4 over 300M steps; larger here for short runs)."""
    final_lr: float = 2.5e-4
    """Actor / critic rate after the window (paper: 1.5e-5; larger here for short runs: at 1.5e-5
    and 1e-4 the policy did not move measurably in 600k steps, docs/results.md)."""
    entropy_coef: float = 0.001
    """Entropy bonus (public code 0.01: with this sparse reward it dominated and halved the
    training success, docs/results.md)."""
    rl_envs: int = 64
    """Environments per RL update (64 x 64 = 4,096 steps; paper: 128 x 64)."""
    val_houses: int = 10
    val_per_house: int = 20
    eval_episodes: int = 200
    """Val episodes of every evaluation (unseen houses)."""
    train_eval_episodes: int = 100
    """Train-split episodes of each BC checkpoint's train-success evaluation (sources)."""
    bc_keeps: int = 5
    """BC checkpoints kept along each sources BC run (for the equal-train-success variant)."""
    envs: int = 16
    """Environments per BC / RL / eval run."""
    presets: tuple[str, ...] = ("S",)
    """House presets: each gets `demos` demos per source, `rl_houses` RL houses and its own val
    episodes; every BC and RL run trains on all of them together and every evaluation runs on
    each preset's val (the first preset's in EVAL, the others' in EVAL-PRESET). The report's
    tables are the first preset's; each other preset gets its paired table."""


# fmt: off
SCALES = {
    "default": ReproduceScale(),
    "strong": ReproduceScale(bc_steps=3_000_000, semantic_aux=5.0, rl_steps=1_000_000, seeds=3,
                             scaling_demos=(250, 500, 1000, 1500)),
    "small": ReproduceScale(demos=500, scaling_demos=(100, 250, 500), bc_steps=200_000,
                            rl_steps=150_000, rl_houses=150, seeds=1, val_houses=5,
                            val_per_house=20, eval_episodes=100, train_eval_episodes=50,
                            bc_keeps=4, rl_envs=32),
    "tiny": ReproduceScale(demos=8, demos_per_house=6, rl_houses=2, scaling_demos=(4, 8),
                           bc_steps=4 * 64 * 3, rl_steps=4 * 64 * 3, seeds=1,
                           critic_until=0.34, warmup_until=0.67,
                           val_houses=2, val_per_house=2, eval_episodes=2,
                           train_eval_episodes=2, bc_keeps=3, envs=4, rl_envs=4),
    # The quickstart's `large` agent on S and M houses (issue 10): its demos, BC and RL
    # sizes per preset, with 1M-step RL runs so that table2's 18 fit: 2.3 h measured with
    # the demos made (2026-12-16; sources and scaling take longer; the time-left line says).
    "large": ReproduceScale(presets=("S", "M"), demos=3000, bc_steps=10_000_000,
                            semantic_aux=5.0, rl_steps=1_000_000, seeds=3,
                            scaling_demos=(750, 1500, 3000)),
}
# fmt: on

# Seconds per unit on the 2-core reference machine, for the time left (table2 --scale strong
# on 2026-12-16: BC 3,720 samples/s with the semantic loss, RL 3,870 env steps/s, 200 val
# episodes in 9-15 s without videos; sources --scale large on 2026-12-17: 3,000 SP demos in
# 168 s on S, 348 s on M, so about half of FE's 0.1 s per S demo).
RATES = {"demo-fe": 0.1, "demo-sp": 0.055, "bc": 1 / 3700, "rl": 1 / 3900, "eval": 0.07}
OVERHEAD_S = 1.0
PRESET_COST = {"S": 1.0, "M": 2.5}
"""Cost of a demo or an episode in a preset's houses against S's (FE demos on M took 2.5x S's
time per demo, 2026-12-16: 1,500 of each, and 3,000 of each in the large quickstart with its
pauses taken out); presets not measured count as M."""


def preset_cost(preset: str) -> float:
    return PRESET_COST.get(preset, PRESET_COST["M"])


class Pipeline:
    """The stages of one experiment and the API calls they make."""

    def __init__(
        self, experiment: str, scale: str, data: Path, seeds: int, root: Path, benchmark: str = "v2"
    ):
        self.experiment, self.data, self.sc, self.seeds = experiment, data, SCALES[scale], seeds
        self.root, self.benchmark = root, benchmark
        # Runs, evaluations and episodes are per scale and benchmark, so they never mix in one
        # data folder (the default benchmark's runs in SCALE, another's in SCALE-BENCHMARK).
        self.runs = (
            run_dir(data, "reproduce")
            / experiment
            / (scale if benchmark == "v2" else f"{scale}-{benchmark}")
        )
        self.evals = self.runs / "evals"
        self.presets = self.sc.presets
        self.episode_dirs = {
            (h, split): episodes_dir(data, h, f"reproduce-{scale}/{split}", benchmark)
            for h in self.presets
            for split in ("train", "val")
        }
        sc = self.sc
        self.d = {"data_dir": str(data)}
        self.b = {"benchmark": benchmark}
        self.stages: list[Stage] = []
        self.train_houses = sc.rl_houses
        """Houses of the RL training episodes (20 each)."""

    def add(
        self, name: str, estimate: float, done, run, twin=None, progress=None, kind: str = ""
    ) -> None:
        self.stages.append(Stage(name, OVERHEAD_S + estimate, done, run, twin, progress, kind))

    def rel(self, run: Path) -> str:
        return str(run.relative_to(runs_dir(self.data)))

    # -- data ------------------------------------------------------------------------------
    def where(self, h: str) -> str:
        """' in M houses' in a stage's name when there are several presets."""
        return f" in {h} houses" if len(self.presets) > 1 else ""

    def episodes(self) -> None:
        ep, sc = self.episode_dirs, self.sc
        houses = {"val": sc.val_houses, "train": self.train_houses}
        per_house = {"val": sc.val_per_house, "train": 20}
        calls = {
            (h, split): Call(
                api.make_episodes,
                {
                    "split": split,
                    "preset": h,
                    "houses": houses[split],
                    "per_house": per_house[split],
                    "out": str(ep[h, split]),
                    **self.d,
                    **self.b,
                },
            )
            for h, split in ep
        }

        def done(k) -> bool:
            return output_done(ep[k], calls[k], made=f"{k[1]}.json.gz")

        def run():
            for k in ep:
                if not done(k):
                    run_output_stage(ep[k], calls[k])

        # the quickstart's same episodes: 55 s for S, 150 s for S and M (2026-12-16)
        self.add(
            "houses and episodes",
            45 * sum(map(preset_cost, self.presets)),
            lambda: all(map(done, ep)),
            run,
        )

    def demos(self, source: str, n: int) -> None:
        """Make the source's dataset of every preset hold at least `n` demos."""
        for h in self.presets:
            folder = demos_dir(self.data, source, h, "train", self.benchmark)
            self.add(
                f"{n} {source.upper()} demonstrations{self.where(h)}",
                RATES[f"demo-{source}"] * n * preset_cost(h),
                lambda folder=folder: demo_count(folder) >= n,
                Call(
                    api.collect_demos,
                    {
                        "source": source,
                        "preset": h,
                        "num": n,
                        "per_house": self.sc.demos_per_house,
                        "envs": 2 * self.sc.envs,
                        **self.d,
                        **self.b,
                    },
                ),
                kind=f"demo-{source}",
            )

    def first_demos(self, source: str, n: int):
        """The folder holding exactly the first `n` demos of the source (a stage writes a
        subset folder when the dataset has more): one FirstDemos, or one per preset."""
        firsts = []
        for h in self.presets:
            first = FirstDemos(demos_dir(self.data, source, h, "train", self.benchmark), n)
            self.stages.append(first.stage(f"first {n} {source.upper()} demos{self.where(h)}"))
            firsts.append(first)
        return one_or_all(firsts)

    # -- training --------------------------------------------------------------------------
    def bc(self, run: Path, demos, keeps: int = 1) -> None:
        """BC for bc_steps; with keeps > 1 it runs in `keeps` resumed pieces of one schedule
        (the hidden --max-updates) and keeps the checkpoint after each as ckpt-STEP.pt."""
        sc = self.sc
        spu = sc.envs * 64
        _, chunk = _bc_pieces(sc, keeps)
        every = 10 if chunk % 10 == 0 else chunk  # last.pt must land on every piece's end

        def keep(step: int) -> None:  # the last piece keeps its own ckpt-STEP.pt
            kept = kept_checkpoint(run, step)
            if 0 < step < sc.bc_steps and (step // spu) % chunk == 0 and not kept.exists():
                with atomic_path(kept) as tmp:
                    shutil.copyfile(last_checkpoint(run), tmp)

        from pirlnav.learn.bc import BCConfig

        # the demo folder (a FirstDemos) is resolved when the call's key is taken or it runs
        call = Call(
            api.train_bc,
            {
                "demos": demos,
                "name": self.rel(run),
                **self.d,
                "cfg": BCConfig(
                    total_steps=sc.bc_steps,
                    num_envs=sc.envs,
                    checkpoint_every=every,
                    semantic_aux=sc.semantic_aux,
                ),
            },
        )

        def go():
            if keeps == 1 and adopt_twin(run, call, sc.bc_steps, runs_dir(self.data)):
                return True  # the same BC finished elsewhere (the quickstart's, another one's)
            # a run made otherwise is set aside by the first run_training: nothing of it kept;
            # steps are the checkpoint's, which a resume goes on from (`last_step`)
            step = last_step(run) if stamp_matches(run, stage_key(call)) else 0
            keep(step)  # an interrupted earlier call may have stopped before keeping it
            while not train_done(run, call, sc.bc_steps):
                to_next = chunk - (step // spu) % chunk  # back onto the grid after a kill
                run_training(run, call, max_updates=to_next)
                before, step = step, last_step(run)
                if step <= before:
                    raise RuntimeError(f"{run}: BC made no progress past step {step}")
                keep(step)

        def twin():  # a BC kept in pieces has checkpoints a twin may lack: it trains
            return None if keeps > 1 else copyable_twin(run, call, sc.bc_steps, runs_dir(self.data))

        self.add(
            f"BC {self.rel(run)}, {sc.bc_steps:,} steps",
            RATES["bc"] * sc.bc_steps,
            lambda: train_done(run, call, sc.bc_steps),
            go,
            twin,
            lambda: trained_fraction(run, call, sc.bc_steps),
            kind="bc",
        )

    def finetune_call(self, run: Path, init, recipe: str, seed: int) -> Call:
        """`api.finetune` of a BC run folder or checkpoint into `run`."""
        from pirlnav.learn.ppo import PPOConfig

        sc = self.sc
        cfg = PPOConfig(
            recipe=recipe,
            total_steps=sc.rl_steps,
            critic_until=sc.critic_until,
            warmup_until=sc.warmup_until,
            critic_lr=sc.critic_lr,
            final_lr=sc.final_lr,
            entropy_coef=sc.entropy_coef,
            seed=seed,
            num_envs=sc.rl_envs,
        )
        episodes = one_or_all([str(self.episode_dirs[h, "train"]) for h in self.presets])
        return Call(
            api.finetune,
            {"cfg": cfg, "init": str(init), "name": self.rel(run), "episodes": episodes, **self.d},
        )

    def finetune_done(self, run: Path, init, recipe: str, seed: int) -> bool:
        """The run exists, made by this call, and reached rl_steps."""
        return train_done(run, self.finetune_call(run, init, recipe, seed), self.sc.rl_steps)

    def run_finetune(self, run: Path, init, recipe: str, seed: int) -> bool:
        """Finetune into `run` (resumed if begun with the same call), or copy the same
        finetuning from the same policy when it finished elsewhere (True: copied)."""
        call = self.finetune_call(run, init, recipe, seed)
        if adopt_twin(run, call, self.sc.rl_steps, runs_dir(self.data)):
            return True
        run_training(run, call)
        return False

    def finetune_twin(self, run: Path, init, recipe: str, seed: int) -> Path | None:
        """The finished run that `run_finetune` would copy (None: it trains)."""
        return copyable_twin(
            run, self.finetune_call(run, init, recipe, seed), self.sc.rl_steps, runs_dir(self.data)
        )

    def finetune(self, run: Path, init, recipe: str, seed: int) -> None:
        """A stage: RL finetuning of `init` with a recipe."""
        sc = self.sc
        self.add(
            f"RL {self.rel(run)} ({recipe}, seed {seed}), {sc.rl_steps:,} steps",
            RATES["rl"] * sc.rl_steps,
            lambda: self.finetune_done(run, init, recipe, seed),
            lambda: self.run_finetune(run, init, recipe, seed),
            lambda: self.finetune_twin(run, init, recipe, seed),
            lambda: trained_fraction(run, self.finetune_call(run, init, recipe, seed), sc.rl_steps),
            kind="rl",
        )

    def at(self, out: Path, h: str) -> Path:
        """An evaluation folder on preset h's episodes: `out` itself for the first preset,
        OUT-H for the others (the quickstart's rule, `eval_name`)."""
        return Path(out).with_name(eval_name(Path(out).name, h, self.presets))

    def eval_call(self, out: Path, target, split: str, episodes: int | None, h: str) -> Call:
        """`api.evaluate` of a run folder or checkpoint into `out` on preset h's episodes."""
        n = episodes or self.sc.eval_episodes
        # v2 evaluates subsets spread over every house (v1 took the file's first episodes)
        subset = {} if self.benchmark == "v1" else {"subset": "houses"}
        return Call(
            api.evaluate,
            {
                "target": str(target),
                "split": split,
                "episodes": str(self.episode_dirs[h, split]),
                "num_episodes": n,
                "envs": self.sc.envs,
                "sample": True,
                "out": str(self.at(out, h)),
                **self.d,
                **subset,
            },
        )

    def eval_outputs(self, out: Path, target, split: str, episodes: int | None) -> list:
        """(folder, call, inputs) of the evaluation on each preset."""
        inputs = (checkpoint_file(target),)
        return [
            (self.at(out, h), self.eval_call(out, target, split, episodes, h), inputs)
            for h in self.presets
        ]

    def eval_done(self, out: Path, target, split: str = "val", episodes: int | None = None):
        """results.json exists on every preset, made by this call from the checkpoint as it
        is now."""
        return all(output_done(*o) for o in self.eval_outputs(out, target, split, episodes))

    def run_eval(self, out: Path, target, split: str = "val", episodes: int | None = None) -> None:
        """Evaluate into `out` (and OUT-H), each stamped with the call and the checkpoint."""
        for o in self.eval_outputs(out, target, split, episodes):
            if not output_done(*o):
                run_output_stage(*o)

    def evaluate(self, out: Path, target, split: str = "val", episodes: int | None = None) -> None:
        """A stage: evaluation of a run folder or checkpoint into `out`, on every preset."""
        n = episodes or self.sc.eval_episodes
        where = f" of {', '.join(self.presets)}" if len(self.presets) > 1 else ""
        self.add(
            f"evaluate {out.relative_to(self.evals)} on {n} {split} episodes{where}",
            self.eval_estimate(n),
            lambda: self.eval_done(out, target, split, n),
            lambda: self.run_eval(out, target, split, n),
            kind="eval",
        )

    def eval_estimate(self, episodes: int) -> float:
        """Seconds of an evaluation of `episodes` on every preset."""
        return RATES["eval"] * episodes * sum(map(preset_cost, self.presets))

    def execute(self) -> dict[str, float]:
        """Run the stages; seconds per stage, an earlier run's where cached."""
        times_path = self.runs / "stage_seconds.json"
        previous = json.loads(times_path.read_text()) if times_path.exists() else {}
        seconds = run_stages(self.stages, f"reproduce {self.experiment}")
        seconds = {k: v or previous.get(k, 0.0) for k, v in seconds.items()}
        write_text_atomic(times_path, json.dumps(seconds, indent=1))
        return seconds


def overall(path: Path) -> dict:
    """success / SPL / soft SPL means and 95% intervals of one results.json."""
    r = json.loads(path.read_text())
    o = r["overall"]
    return (
        {k: o[k]["mean"] for k in ("success", "spl", "soft_spl")}
        | {f"{k}_ci95": o[k]["ci95"] for k in ("success", "spl", "soft_spl")}
        | {"episodes": r["episodes"]}
    )


def reproduce(
    experiment: str,
    data_dir: str = "data",
    scale: str = "default",
    seeds: int | None = None,
    out: str | None = None,
    evals: list[str] | None = None,
    seed: int | None = None,
    plan: bool = False,
    benchmark: str = "v2",
) -> dict:
    """Run (or finish) one experiment on a benchmark's houses and episodes; returns what its
    results.json holds. `evals`: more evaluation folders for `failures`; `seed`: which
    quickstart seed `failures` reads; `plan`: print the stages left and their estimate, run
    nothing, return {"plan_seconds": ...}."""
    from pirlnav.experiments import reproduce_report as report
    from pirlnav.task.benchmark import get_benchmark

    if experiment not in EXPERIMENTS:
        raise ValueError(
            f"unknown experiment {experiment!r}; expected one of {', '.join(EXPERIMENTS)}"
        )
    if experiment == "failures":
        if plan:
            raise ValueError(
                "--plan is for the experiments that train (table2, sources, "
                "scaling); `reproduce failures` only reads evaluations"
            )
        return reproduce_failures(data_dir, out, evals, scale, seed or 0, benchmark)
    if evals:
        raise ValueError("--evals is for `reproduce failures` only")
    if seed is not None:
        raise ValueError("--seed is for `reproduce failures` only (the experiments take --seeds)")
    if scale not in SCALES:
        raise ValueError(f"unknown reproduce scale {scale!r}; expected one of {', '.join(SCALES)}")
    sc = SCALES[scale]
    n_seeds = sc.seeds if seeds is None else seeds
    if n_seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {n_seeds}")
    data = Path(data_dir)
    root = Path(out) if out else reproduce_dir(data, experiment)
    p = Pipeline(experiment, scale, data, n_seeds, root, get_benchmark(benchmark).name)
    p.episodes()
    build = {"table2": _table2, "sources": _sources, "scaling": _scaling}[experiment]
    finish = build(p)
    if plan:
        return {"plan_seconds": plan_stages(p.stages, f"reproduce {experiment}")}
    seconds = p.execute()
    results = finish()
    arms, gains = results.pop("arms"), results.pop("gain_pairs", ())
    if gains:  # RL's gain over its own BC, paired, on the first preset (the others': below)
        from pirlnav.evaluate.compare import compare

        results["gains"] = compare(arms, gains)["gains"]
    first = p.presets[0]
    meta = {
        "experiment": experiment,
        "scale": scale,
        "seeds": n_seeds,
        "sizes": asdict(sc),
        "seconds": float(sum(seconds.values())),
        "stage_seconds": seconds,
        "train_episodes": sum(report.count_episodes(p.episode_dirs[h, "train"]) for h in p.presets),
        "val_episodes": report.count_episodes(p.episode_dirs[first, "val"]),
        "runs": str(p.runs),
        "data_dir": str(data),
    }
    results = {**meta, **results, "presets": other_presets(p, arms, gains)}
    report.write(root, results)
    print(f"reproduce {experiment}: report in {root / 'report.md'}")
    return results


def other_presets(p: Pipeline, arms: dict[str, list[Path]], gains=()) -> dict[str, dict]:
    """The experiment's arms (name: the first preset's evaluation folders) on each other
    preset's val episodes: over seeds and paired against the first arm, with the `gains`
    (pairs of arm names) paired (`evaluate.compare`)."""
    from pirlnav.evaluate.compare import compare

    return {
        h: compare({name: [p.at(f, h) for f in folders] for name, folders in arms.items()}, gains)
        for h in p.presets[1:]
    }


def _table2(p: Pipeline):
    """One FE BC checkpoint, every Table 2 recipe for `seeds` seeds, all evaluated on val."""
    from pirlnav.evaluate.compare import compare
    from pirlnav.experiments import reproduce_report as report

    sc, ev = p.sc, p.evals
    p.demos("fe", sc.demos)
    demos = p.first_demos("fe", sc.demos)
    bc = p.runs / "bc"
    p.bc(bc, demos)
    p.evaluate(ev / "bc", bc)
    runs = {r: [p.runs / f"{r}-s{s}" for s in range(p.seeds)] for r in TABLE2_RECIPES}
    for r, seed_runs in runs.items():
        for s, run in enumerate(seed_runs):
            p.finetune(run, bc, r, s)
            p.evaluate(ev / run.name, run)
    curves = p.root / "curves.png"

    def curves_done() -> bool:  # the report folder may hold another scale's picture
        metrics = [v[0] / "metrics.jsonl" for v in runs.values()]
        return curves.exists() and all(
            m.exists() and m.stat().st_mtime <= curves.stat().st_mtime for m in metrics
        )

    def plot() -> None:
        from pirlnav.learn.plot import plot_runs

        plot_runs([v[0] for v in runs.values()], curves, labels=list(runs))

    p.add("curves of seed 0 of every recipe", 3, curves_done, plot)

    def finish() -> dict:
        rows = [report.row("BC", "bc", [overall(ev / "bc" / "results.json")])]
        for r, seed_runs in runs.items():
            row = report.row(
                report.TABLE2_NAMES[r],
                r,
                [overall(ev / run.name / "results.json") for run in seed_runs],
            )
            row["training_success"] = report.early_late(seed_runs[0])
            row["early_training_success"] = report.early_over_seeds(seed_runs, sc.rl_steps)
            rows.append(row)
        report.against_frozen_actor(rows, "pirlnav", sc.critic_until)
        for row in rows:
            row["paper_success"], row["paper_spl"] = report.PAPER_TABLE2[row["key"]]
        order = ["pirlnav", *(r for r in runs if r != "pirlnav")]  # paired against PIRLNav
        arms = {report.TABLE2_NAMES[r]: [ev / run.name for run in runs[r]] for r in order}
        arms |= {"BC": [ev / "bc"]}
        return {"rows": rows, "paired": compare(arms), "figures": ["curves.png"], "arms": arms}

    return finish


def with_hd(p: Pipeline) -> tuple[tuple[str, ...], str]:
    """The sources compared, and a sentence on HD: human demos join SP and FE when
    DATA/demos/hd/PRESET/train holds at least the scale's `demos` for every preset (every
    source gets that many); the sentence names the preset's folder with the fewest."""
    folders = [demos_dir(p.data, "hd", h, "train", p.benchmark) for h in p.presets]
    folder = min(folders, key=demo_count)
    n, want = demo_count(folder), p.sc.demos
    if n >= want:
        return (*SOURCES, "hd"), (
            f"HD included: the first {want} of the {n} human demos in "
            f"{folder} (as recorded, failed ones too)"
        )
    if n == 0:
        return SOURCES, f"HD left out: no HD dataset in {folder} (record one: `pirlnav teleop`)"
    return SOURCES, (
        f"HD left out: {folder} has {n} human demos, fewer than the {want} each "
        "source gets at this scale"
    )


def _sources(p: Pipeline):
    """BC on SP and on FE demos (checkpoints kept along the way), BC -> RL at equal BC steps
    and from the checkpoints of closest-to-equal BC train success."""
    from pirlnav.evaluate.compare import compare
    from pirlnav.experiments import reproduce_report as report

    sc, ev = p.sc, p.evals
    sources, hd_note = with_hd(p)
    print(f"reproduce sources: {hd_note}")
    bcs = {src: p.runs / f"bc-{src}" for src in sources}
    steps = _chunk_steps(sc)
    final = steps[-1]

    def ckpt_at(src: str, step: int) -> Path:
        return kept_checkpoint(bcs[src], step)

    def rl_run(src: str, step: int, seed: int) -> Path:
        return p.runs / f"rl-{src}-{step:010d}-s{seed}"

    def train_eval(src: str, step: int) -> Path:
        return ev / "train" / f"{src}-{step:010d}"

    for src in SOURCES:  # HD cannot be generated: people record it (`pirlnav teleop`)
        p.demos(src, sc.demos)
    for src in sources:
        p.bc(bcs[src], p.first_demos(src, sc.demos), keeps=sc.bc_keeps)
        p.evaluate(ev / f"bc-{src}", bcs[src])
    # BC train success of every kept checkpoint: the paper compares sources after BC to equal
    # train success (~48%), REFERENCE.md "Demonstration sources".
    for src in sources:
        for st in steps:
            p.evaluate(train_eval(src, st), ckpt_at(src, st), "train", sc.train_eval_episodes)
    for src in sources:  # equal BC steps: the final checkpoints
        for s in range(p.seeds):
            p.finetune(rl_run(src, final, s), ckpt_at(src, final), "pirlnav", s)
            p.evaluate(ev / rl_run(src, final, s).name, rl_run(src, final, s))

    def train_success() -> dict[str, list[tuple[int, float]]]:
        """Per source, (BC step, train success): the mean over the presets' train episodes."""
        return {
            src: [
                (
                    st,
                    sum(
                        overall(p.at(train_eval(src, st), h) / "results.json")["success"]
                        for h in p.presets
                    )
                    / len(p.presets),
                )
                for st in steps
            ]
            for src in sources
        }

    def selection() -> dict | None:
        """The common target (the highest train success every source reaches) and, per
        source, the kept checkpoint closest to it (the later one on ties); None until the
        train evaluations exist."""
        if not all(
            (p.at(train_eval(src, st), h) / "results.json").exists()
            for src in sources
            for st in steps
            for h in p.presets
        ):
            return None
        return pick_equal_train_success(train_success())

    def picked(src: str, seed: int) -> Path | None:
        sel = selection()
        return None if sel is None else rl_run(src, sel["picked"][src]["step"], seed)

    for src in sources:  # equal train success: runs named by their BC step, so a pick of the
        for s in range(p.seeds):  # final checkpoint reuses the equal-steps run

            def rl_done(src=src, s=s) -> bool:
                sel = selection()
                if sel is None:
                    return False
                step = sel["picked"][src]["step"]
                return p.finetune_done(rl_run(src, step, s), ckpt_at(src, step), "pirlnav", s)

            def rl_go(src=src, s=s) -> bool:
                step = selection()["picked"][src]["step"]
                return p.run_finetune(rl_run(src, step, s), ckpt_at(src, step), "pirlnav", s)

            def ev_done(src=src, s=s) -> bool:
                run = picked(src, s)
                return run is not None and p.eval_done(ev / run.name, run)

            def ev_go(src=src, s=s) -> None:
                p.run_eval(ev / picked(src, s).name, picked(src, s))

            p.add(
                f"RL (pirlnav, seed {s}) from the {src.upper()} BC checkpoint nearest the "
                "common train success",
                RATES["rl"] * sc.rl_steps,
                rl_done,
                rl_go,
                kind="rl",
            )
            p.add(
                f"evaluate that {src.upper()} run (seed {s}) on {sc.eval_episodes} val episodes",
                p.eval_estimate(sc.eval_episodes),
                ev_done,
                ev_go,
                kind="eval",
            )

    def finish() -> dict:
        sel, ts = selection(), train_success()
        at = {
            "equal BC steps": {src: final for src in sources},
            "equal BC train success": {src: sel["picked"][src]["step"] for src in sources},
        }

        def rl_evals(src: str, step: int) -> list[Path]:
            """The val evaluations of the source's RL seeds from its BC checkpoint at `step`."""
            return [ev / rl_run(src, step, s).name for s in range(p.seeds)]

        def stats(src: str, step: int) -> dict:
            return report.seed_stats([overall(f / "results.json") for f in rl_evals(src, step)])

        rows = []
        for src in sources:
            st = at["equal BC train success"][src]
            rows.append(
                {
                    "source": src,
                    "bc_steps": final,
                    "bc": overall(ev / f"bc-{src}" / "results.json"),
                    "bc_train_success": dict(ts[src])[final],
                    "rl_equal_steps": stats(src, final),
                    "equal_train_success": {
                        "bc_step": st,
                        "bc_train_success": sel["picked"][src]["train_success"],
                        "rl": stats(src, st),
                    },
                    "train_success_along_bc": [{"step": a, "success": b} for a, b in ts[src]],
                    **report.PAPER_SOURCES[src],
                }
            )
        arms = {f"BC {src.upper()}": [ev / f"bc-{src}"] for src in sources} | {
            f"BC → RL {src.upper()}": rl_evals(src, final) for src in sources
        }
        # per stage, every source paired against FE (the paper's main source) on the same
        # val episodes, with per-category success
        order = ["fe", *(src for src in sources if src != "fe")]
        paired = {"BC": compare({f"BC {src.upper()}": [ev / f"bc-{src}"] for src in order})}
        for what, steps_of in at.items():
            paired[f"BC → RL, {what}"] = compare(
                {f"BC → RL {src.upper()}": rl_evals(src, steps_of[src]) for src in order}
            )
        # RL's gain over its own BC at equal steps, per source, and each against FE's
        pairs = [(f"BC → RL {src.upper()}", f"BC {src.upper()}") for src in order]
        report.plot_sources(rows, sel["target"], tuple(p.presets), p.root / "sources.png")
        return {
            "rows": rows,
            "train_success_target": sel["target"],
            "figures": ["sources.png"],
            "hd": hd_note,
            "paired": paired,
            "arms": arms,
            "gain_pairs": pairs,
        }

    return finish


def pick_equal_train_success(train_success: dict[str, list[tuple[int, float]]]) -> dict:
    """Given each source's (BC step, train success) of its kept checkpoints: the common
    target, the highest train success that every source reaches, and per source the
    checkpoint closest to it (the later one on ties)."""
    target = min(max(v for _, v in rows) for rows in train_success.values())
    pick = {
        src: min(rows, key=lambda x: (abs(x[1] - target), -x[0]))
        for src, rows in train_success.items()
    }
    return {
        "target": target,
        "picked": {src: {"step": st, "train_success": v} for src, (st, v) in pick.items()},
    }


def _bc_pieces(sc: ReproduceScale, keeps: int) -> tuple[int, int]:
    """(BC updates, updates per piece) of a BC run kept at `keeps` points; pieces are whole
    tens of updates when long enough, so the usual checkpoint every 10 updates lands on them."""
    updates = math.ceil(sc.bc_steps / (sc.envs * 64))  # the CLI's BC rollouts are 64 steps
    chunk = max(1, math.ceil(updates / keeps))
    return updates, (math.ceil(chunk / 10) * 10 if updates >= 10 * keeps else chunk)


def _chunk_steps(sc: ReproduceScale) -> list[int]:
    """Env steps of the checkpoints kept along a sources BC run (see Pipeline.bc)."""
    updates, chunk = _bc_pieces(sc, sc.bc_keeps)
    return [min(u, updates) * sc.envs * 64 for u in range(chunk, updates + chunk, chunk)]


def _scaling(p: Pipeline):
    """BC on the first n FE demos for every n, BC -> RL (pirlnav) of each."""
    from pirlnav.evaluate.compare import compare
    from pirlnav.experiments import reproduce_report as report

    sc, ev = p.sc, p.evals
    ns = sorted(set(sc.scaling_demos))
    p.demos("fe", ns[-1])
    for n in ns:
        bc = p.runs / f"bc-n{n}"
        p.bc(bc, p.first_demos("fe", n))
        p.evaluate(ev / bc.name, bc)
        for s in range(p.seeds):
            run = p.runs / f"pirlnav-n{n}-s{s}"
            p.finetune(run, bc, "pirlnav", s)
            p.evaluate(ev / run.name, run)

    def finish() -> dict:
        rows = []
        for n in ns:
            bc = overall(ev / f"bc-n{n}" / "results.json")
            rl = report.seed_stats(
                [overall(ev / f"pirlnav-n{n}-s{s}" / "results.json") for s in range(p.seeds)]
            )
            # over seeds and paired against BC on the same episodes, per category
            paired = compare(
                {
                    "BC": [ev / f"bc-n{n}"],
                    "BC → RL": [ev / f"pirlnav-n{n}-s{s}" for s in range(p.seeds)],
                }
            )
            rows.append(
                {
                    "demos": n,
                    "bc": bc,
                    "rl": rl,
                    "gain": rl["success"] - bc["success"],
                    "paired": paired,
                }
            )
        report.plot_scaling(rows, p.root / "scaling.png")
        arms = {}
        for n in ns:
            arms[f"BC, {n} demos"] = [ev / f"bc-n{n}"]
            arms[f"BC → RL, {n} demos"] = [ev / f"pirlnav-n{n}-s{s}" for s in range(p.seeds)]
        # RL's gain over its own BC at each n, and its change from the fewest demos' gain
        pairs = [(f"BC → RL, {n} demos", f"BC, {n} demos") for n in ns]
        return {
            "rows": rows,
            "paper": report.PAPER_SCALING,
            "figures": ["scaling.png"],
            "arms": arms,
            "gain_pairs": pairs,
        }

    return finish


def reproduce_failures(
    data_dir: str = "data",
    out: str | None = None,
    evals: list[str] | None = None,
    scale: str = "default",
    seed: int = 0,
    benchmark: str = "v2",
) -> dict:
    """Failure modes (paper section 7) of a quickstart's BC and BC -> RL evaluations (the
    quickstart of `scale` and `seed`: every preset's val evaluations) and of any other
    evaluation folders, beside the paper's figure: DATA/reproduce/failures (failures-SCALE,
    with -seedN for a seed other than 0)."""
    from pirlnav.evaluate.failures_report import failures_report
    from pirlnav.experiments import quickstart as qs
    from pirlnav.experiments import reproduce_report as report

    if scale not in qs.SCALES:
        raise ValueError(
            f"unknown quickstart scale {scale!r} for `reproduce failures`; "
            f"expected one of {', '.join(qs.SCALES)}"
        )
    data = Path(data_dir)
    quick = run_dir(data, qs.run_folder(scale, seed, benchmark)) / "evals"
    presets = qs.SCALES[scale].presets
    folders = {}
    for h in presets:
        suffix = f" ({h})" if len(presets) > 1 else ""
        for label, policy in (("BC", "bc"), ("BC -> RL", "pirlnav")):
            folders[label + suffix] = quick / qs.eval_name(policy, h, presets)
    command = (
        f"pirlnav quickstart --data-dir {data}"
        + (f" --scale {scale}" if scale != "default" else "")
        + (f" --seed {seed}" if seed else "")
        + (f" --benchmark {benchmark}" if benchmark != "v2" else "")
    )
    for name, folder in folders.items():
        if not (folder / "results.json").is_file():
            raise ValueError(f"{folder}: no quickstart evaluation of {name}; run `{command}` first")
        if not (folder / "trajectories.npz").is_file():
            raise ValueError(
                f"{folder}: evaluated before trajectories were recorded; delete "
                f"the folder and run `{command}` again (it re-evaluates)"
            )
    extra = [Path(e) for e in evals or []]
    names = list(folders) + [e.name for e in extra]
    if len(set(names)) != len(names):
        names = list(folders) + [str(e) for e in extra]
    name = ("failures" if scale == "default" else f"failures-{scale}") + (
        f"-seed{seed}" if seed else ""
    )
    root = Path(out) if out else reproduce_dir(data, name)
    bodies = failures_report([*folders.values(), *extra], root, data, names=names)
    results = {
        "experiment": "failures",
        "scale": scale,
        "seed": seed,
        "houses": " and ".join(presets),
        "data_dir": str(data),
        "evaluations": {n: str(f) for n, f in zip(names, [*folders.values(), *extra])},
        "failures": {
            n: {k: b[k] for k in ("episodes", "failed", "modes")} for n, b in bodies.items()
        },
        "paper": report.PAPER_FAILURES,
    }
    report.write_failures(root, results)
    print(f"reproduce failures: report in {root / 'report.md'}")
    return results
