"""The experiments' pipeline: the reproduce scales, the stage estimates by stage kind, and
`Pipeline`, which builds an experiment's cached stages (episodes, demos, BC, RL, evaluations),
each one call of `pirlnav.api`. The quickstart (quickstart.py) is one use of it, and each
reproduce experiment (table2.py, sources.py, scaling.py, stairs.py) another."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

from pirlnav import api
from pirlnav.atomic import atomic_path, write_text_atomic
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
from pirlnav.experts.demos import demo_meta
from pirlnav.layout import (
    checkpoint_file,
    demos_dir,
    episodes_dir,
    kept_checkpoint,
    last_checkpoint,
    run_dir,
    runs_dir,
)

TEST_SUFFIX = "-test"  # an evaluation on test: its val folder's name and this (split_name)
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
    """Train houses of the RL episodes (20 each): beyond the demos' (docs/agent-v1.md)."""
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
    and 1e-4 the policy did not move measurably in 600k steps, docs/results-v1.md)."""
    entropy_coef: float = 0.001
    """Entropy bonus (public code 0.01: with this sparse reward it dominated and halved the
    training success, docs/results-v1.md)."""
    rl_envs: int = 64
    """Environments per RL update (64 x 64 = 4,096 steps; paper: 128 x 64)."""
    val_houses: int = 10
    val_per_house: int = 20
    eval_episodes: int = 200
    """Val episodes of every evaluation (unseen houses)."""
    test_houses: int | None = None
    """Houses of the test split on benchmark v2 (None: the benchmark's full split, 50)."""
    test_per_house: int | None = None
    """Test episodes per house (None: the benchmark's, 20)."""
    test_episodes: int = 500
    """Test episodes of each v2 test evaluation, spread over every test house (the quickstart's
    count): what table2 reports; val stays for choosing. v1 reproductions evaluate val only,
    as their documented results did."""
    train_eval_episodes: int = 100
    """Train-split episodes of each BC checkpoint's train-success evaluation (sources)."""
    bc_keeps: int = 5
    """BC checkpoints kept along each sources BC run (for the equal-train-success variant)."""
    envs: int = 16
    """Environments per BC / RL / eval run."""
    eval_envs: int | None = None
    """Environments per evaluation (None: envs)."""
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
                           test_houses=2, test_per_house=2, test_episodes=2,
                           train_eval_episodes=2, bc_keeps=3, envs=4, rl_envs=4),
    # The quickstart's `large` agent on S and M houses (issue 10): its demos, BC and RL
    # sizes per preset, with 1M-step RL runs so that table2's 18 fit: 2.3 h measured with
    # the demos made (2026-12-16; sources and scaling take longer; the time-left line says).
    "large": ReproduceScale(presets=("S", "M"), demos=3000, bc_steps=10_000_000,
                            semantic_aux=5.0, rl_steps=1_000_000, seeds=3, test_episodes=1000,
                            scaling_demos=(750, 1500, 3000)),
}
# fmt: on
SCALES["tiny-sm"] = replace(SCALES["tiny"], presets=("S", "M"))
"""tiny on S and M houses: for the tests of experiments that need M's stairs (stairs)."""


RATES = {
    "episodes": 45.0,
    "demo-fe": 0.1,
    "demo-sp": 0.055,
    "bc": 1 / 3700,
    "rl": 1 / 3900,
    "eval": 0.07,
}
"""Seconds per unit of each stage kind on the 2-core machine, for the time-left display (which
rescales them by the pace of finished stages of the same kind): `episodes` per preset's houses
and episodes, `demo-*` per demo, `bc` and `rl` per env step, `eval` per episode and preset.
Demos and episodes in M houses cost more (PRESET_COST)."""


OVERHEAD_S = 1.0


PRESET_COST = {"S": 1.0, "M": 2.5}
"""Cost of a demo or an episode in a preset's houses against S's (FE demos on M took 2.5x S's
time per demo, 2026-12-16: 1,500 of each, and 3,000 of each in the large quickstart with its
pauses taken out); presets not measured count as M. Evaluation takes about as long on M as on
S (1,000 test episodes: 121-137 s on S, 144-152 s on M, 2026-12-21), so it is not weighted."""


def preset_cost(preset: str) -> float:
    return PRESET_COST.get(preset, PRESET_COST["M"])


class Pipeline:
    """The stages of one experiment and the API calls they make: its runs under `runs`, its
    episodes in DATA/episodes/BENCHMARK/PRESET/EPISODES_TAG/SPLIT, its estimates from `rates`
    (seconds per unit, by stage kind: RATES). `subset`: how an evaluation picks fewer episodes
    than its file has (api.evaluate's `subset`)."""

    def __init__(
        self,
        label: str,
        sc,
        data: Path,
        runs: Path,
        episodes_tag: str,
        *,
        seeds: int = 1,
        root: Path | None = None,
        benchmark: str = "v2",
        splits: tuple[str, ...] = ("train", "val"),
        rates: dict[str, float] = RATES,
        subset: str = "houses",
    ):
        self.label, self.data, self.sc, self.seeds = label, data, sc, seeds
        self.runs, self.root, self.benchmark = runs, root or runs, benchmark
        self.rates, self.subset = rates, subset
        self.evals = self.runs / "evals"
        self.presets = sc.presets
        self.episode_dirs = {
            (h, split): episodes_dir(data, h, f"{episodes_tag}/{split}", benchmark)
            for h in self.presets
            for split in splits
        }
        self.d = {"data_dir": str(data)}
        self.b = {"benchmark": benchmark}
        self.stages: list[Stage] = []
        self.train_houses = sc.rl_houses
        """Houses of the RL training episodes (20 each)."""

    @classmethod
    def reproduce(
        cls, experiment: str, scale: str, data: Path, seeds: int, root: Path, benchmark: str = "v2"
    ) -> Pipeline:
        """The pipeline of `pirlnav reproduce EXPERIMENT`. Runs, evaluations and episodes are per
        scale and benchmark, so they never mix in one data folder (the default benchmark's runs
        in SCALE, another's in SCALE-BENCHMARK); v1 evaluates a file's first episodes, as its
        documented results did."""
        tag = scale if benchmark == "v2" else f"{scale}-{benchmark}"
        return cls(
            f"reproduce {experiment}",
            SCALES[scale],
            data,
            run_dir(data, "reproduce") / experiment / tag,
            f"reproduce-{scale}",
            seeds=seeds,
            root=root,
            benchmark=benchmark,
            splits=("train", "val") if benchmark == "v1" else ("train", "val", "test"),
            subset="first" if benchmark == "v1" else "houses",
        )

    def estimate(self, kind: str, units: float) -> float:
        """Seconds of `units` of a stage kind's work (RATES)."""
        return self.rates[kind] * units

    def add(
        self, name: str, estimate: float, done, run, twin=None, progress=None, kind: str = ""
    ) -> None:
        self.stages.append(Stage(name, OVERHEAD_S + estimate, done, run, twin, progress, kind))

    @property
    def eval_envs(self) -> int:
        """Environments of each evaluation: the scale's eval_envs, else its envs."""
        return self.sc.eval_envs or self.sc.envs

    def rel(self, run: Path) -> str:
        """A run's name for the API: its path under DATA/runs, or its absolute path when it is
        elsewhere (`quickstart --out`; DATA/runs / an absolute name is that name)."""
        try:
            return str(run.relative_to(runs_dir(self.data)))
        except ValueError:
            return str(run.resolve())

    # -- data ------------------------------------------------------------------------------
    def where(self, h: str) -> str:
        """' in M houses' in a stage's name when there are several presets."""
        return f" in {h} houses" if len(self.presets) > 1 else ""

    def episodes(self) -> None:
        """One stage making every preset's episodes of every split: val and test with the
        scale's sizes (None: the benchmark's full split), train of `train_houses` houses."""
        ep, sc = self.episode_dirs, self.sc

        def size(split: str) -> tuple:
            if split == "train":
                return self.train_houses, 20
            if split == "test":
                return sc.test_houses, sc.test_per_house
            return sc.val_houses, sc.val_per_house

        calls = {
            (h, split): Call(
                api.make_episodes,
                {
                    "split": split,
                    "house_preset": h,
                    "houses": size(split)[0],
                    "per_house": size(split)[1],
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

        self.add(
            "houses and episodes",
            self.estimate("episodes", sum(map(preset_cost, self.presets))),
            lambda: all(map(done, ep)),
            run,
            kind="episodes",
        )

    def demos(self, source: str, n: int) -> None:
        """Make the source's dataset of every preset hold at least `n` demos."""
        per_house = self.sc.demos_per_house

        def done(folder: Path) -> bool:  # collect_demos refuses a folder of another per_house
            return (
                demo_count(folder) >= n and demo_meta(folder).get("episodes_per_house") == per_house
            )

        for h in self.presets:
            folder = demos_dir(self.data, source, h, "train", self.benchmark)
            self.add(
                f"{n} {source.upper()} demonstrations{self.where(h)}",
                self.estimate(f"demo-{source}", n * preset_cost(h)),
                lambda folder=folder: done(folder),
                Call(
                    api.collect_demos,
                    {
                        "source": source,
                        "house_preset": h,
                        "num": n,
                        "per_house": per_house,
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
    def bc(self, run: Path, demos, keeps: int = 1, seed: int = 0) -> None:
        """BC for bc_steps; with keeps > 1 it runs in `keeps` resumed pieces of one schedule
        (the hidden --max-updates) and keeps the checkpoint after each as ckpt-STEP.pt."""
        from pirlnav.learn.configs import BCConfig

        sc = self.sc
        spu = sc.envs * 64
        _, chunk = bc_pieces(sc, keeps)
        # last.pt must land on every piece's end (one piece: the usual every 10 updates)
        every = 10 if keeps == 1 or chunk % 10 == 0 else chunk

        def keep(step: int) -> None:  # the last piece keeps its own ckpt-STEP.pt
            kept = kept_checkpoint(run, step)
            if 0 < step < sc.bc_steps and (step // spu) % chunk == 0 and not kept.exists():
                with atomic_path(kept) as tmp:
                    shutil.copyfile(last_checkpoint(run), tmp)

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
                    seed=seed,
                ),
            },
        )

        call.kwargs["cfg"].validate()  # a bad setting fails now, not after the demos' stages

        def go():
            if keeps == 1:  # the same BC finished elsewhere (the quickstart's, another one's)
                return adopt_twin(run, call, sc.bc_steps, runs_dir(self.data)) or run_training(
                    run, call
                )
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
            self.estimate("bc", sc.bc_steps),
            lambda: train_done(run, call, sc.bc_steps),
            go,
            twin,
            lambda: trained_fraction(run, call, sc.bc_steps),
            kind="bc",
        )

    def finetune_call(
        self,
        run: Path,
        init,
        recipe: str,
        seed: int,
        overrides: dict | None = None,
        extra_episodes: tuple = (),
    ) -> Call:
        """`api.finetune` of a BC run folder or checkpoint into `run`; `overrides`: PPOConfig
        fields set otherwise than the scale's, `extra_episodes`: episode folders joined to the
        training episodes (without either, the call every experiment made before)."""
        from pirlnav.learn.configs import PPOConfig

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
            **(overrides or {}),
        )
        train = [str(self.episode_dirs[h, "train"]) for h in self.presets]
        episodes = one_or_all([*train, *map(str, extra_episodes)])
        return Call(
            api.finetune,
            {"cfg": cfg, "init": str(init), "name": self.rel(run), "episodes": episodes, **self.d},
        )

    def finetune_done(self, run: Path, init, recipe: str, seed: int, **change) -> bool:
        """The run exists, made by this call, and reached rl_steps (`change`: finetune_call's
        overrides and extra_episodes)."""
        call = self.finetune_call(run, init, recipe, seed, **change)
        return train_done(run, call, self.sc.rl_steps)

    def run_finetune(self, run: Path, init, recipe: str, seed: int, **change) -> bool:
        """Finetune into `run` (resumed if begun with the same call), or copy the same
        finetuning from the same policy when it finished elsewhere (True: copied)."""
        call = self.finetune_call(run, init, recipe, seed, **change)
        if adopt_twin(run, call, self.sc.rl_steps, runs_dir(self.data)):
            return True
        run_training(run, call)
        return False

    def finetune_twin(self, run: Path, init, recipe: str, seed: int, **change) -> Path | None:
        """The finished run that `run_finetune` would copy (None: it trains)."""
        call = self.finetune_call(run, init, recipe, seed, **change)
        return copyable_twin(run, call, self.sc.rl_steps, runs_dir(self.data))

    def finetune(self, run: Path, init, recipe: str, seed: int, **change) -> None:
        """A stage: RL finetuning of `init` with a recipe (`change`: finetune_call's
        overrides and extra_episodes)."""
        sc = self.sc
        self.finetune_call(run, init, recipe, seed, **change).kwargs["cfg"].validate()
        self.add(
            f"RL {self.rel(run)} ({recipe}, seed {seed}), {sc.rl_steps:,} steps",
            self.estimate("rl", sc.rl_steps),
            lambda: self.finetune_done(run, init, recipe, seed, **change),
            lambda: self.run_finetune(run, init, recipe, seed, **change),
            lambda: self.finetune_twin(run, init, recipe, seed, **change),
            lambda: trained_fraction(
                run, self.finetune_call(run, init, recipe, seed, **change), sc.rl_steps
            ),
            kind="rl",
        )

    def at(self, out: Path, h: str) -> Path:
        """An evaluation folder on preset h's episodes: `out` itself for the first preset,
        OUT-H for the others, with a -test suffix kept last (OUT-H-test; `eval_name`)."""
        out = Path(out)
        test = out.name.endswith(TEST_SUFFIX)
        base = out.name.removesuffix(TEST_SUFFIX)
        return out.with_name(eval_name(base, h, self.presets, "test" if test else "val"))

    def eval_call(
        self, out: Path, target, split: str, episodes: int | None, h: str, video: int = 0
    ) -> Call:
        """`api.evaluate` of a run folder or checkpoint into `out` on preset h's episodes of
        `split` (the episodes file names the split), `video` GIFs on the first preset."""
        subset = {} if self.subset == "first" else {"subset": self.subset}
        return Call(
            api.evaluate,
            {
                "target": str(target),
                "episodes": str(self.episode_dirs[h, split]),
                "num_episodes": episodes or self.sc.eval_episodes,
                "envs": self.eval_envs,
                "sample": True,
                "video": video if h == self.presets[0] else 0,
                "out": str(self.at(out, h)),
                **self.d,
                **subset,
            },
        )

    def eval_outputs(
        self, out: Path, target, split: str, episodes: int | None, video: int = 0
    ) -> list:
        """(folder, call, inputs) of the evaluation on each preset."""
        inputs = (checkpoint_file(target),)
        return [
            (self.at(out, h), self.eval_call(out, target, split, episodes, h, video), inputs)
            for h in self.presets
        ]

    def eval_done(
        self, out: Path, target, split: str = "val", episodes: int | None = None, video: int = 0
    ) -> bool:
        """results.json exists on every preset, made by this call from the checkpoint as it
        is now."""
        outputs = self.eval_outputs(out, target, split, episodes, video)
        return all(output_done(*o) for o in outputs)

    def run_eval(
        self, out: Path, target, split: str = "val", episodes: int | None = None, video: int = 0
    ) -> None:
        """Evaluate into `out` (and OUT-H), each stamped with the call and the checkpoint."""
        for o in self.eval_outputs(out, target, split, episodes, video):
            if not output_done(*o):
                run_output_stage(*o)

    def evaluate(
        self,
        out: Path,
        target,
        split: str = "val",
        episodes: int | None = None,
        video: int = 0,
        label: str | None = None,
    ) -> None:
        """A stage: evaluation of a run folder or checkpoint into `out` (a name ending in -test
        for test), on every preset; `label` names it in the stage's line (default: `out`)."""
        n = episodes or self.sc.eval_episodes
        where = f" of {', '.join(self.presets)}" if len(self.presets) > 1 else ""
        self.add(
            f"evaluate {label or out.relative_to(self.evals)} on {n} {split} episodes{where}",
            self.eval_estimate(n),
            lambda: self.eval_done(out, target, split, n, video),
            lambda: self.run_eval(out, target, split, n, video),
            kind="eval",
        )

    @property
    def has_test(self) -> bool:
        """Whether the pipeline has test episodes (v2 reproductions; v1's report val only)."""
        return any(split == "test" for _, split in self.episode_dirs)

    def evaluate_test(self, out: Path, target) -> None:
        """A stage: evaluation of a run on the scale's test_episodes into OUT-test (none
        without a test split): for reporting, where `evaluate`'s val is for choosing."""
        if self.has_test:
            test = out.with_name(split_name(out.name, "test"))
            self.evaluate(test, target, "test", self.sc.test_episodes)

    def eval_estimate(self, episodes: int) -> float:
        """Seconds of an evaluation of `episodes` on every preset."""
        return self.estimate("eval", episodes * len(self.presets))

    def plan(self) -> float:
        """Print the stages left and their estimate; run nothing (`stages.plan_stages`)."""
        return plan_stages(self.stages, self.label)

    def execute(self) -> dict[str, float]:
        """Run the stages; seconds per stage, an earlier run's where cached."""
        times_path = self.runs / "stage_seconds.json"
        previous = json.loads(times_path.read_text()) if times_path.exists() else {}
        seconds = run_stages(self.stages, self.label)
        seconds = {k: v or previous.get(k, 0.0) for k, v in seconds.items()}  # cached: earlier
        write_text_atomic(times_path, json.dumps(seconds, indent=1))
        return seconds


def eval_name(policy: str, preset: str, presets: tuple[str, ...], split: str = "val") -> str:
    """The evaluation folder of a policy (bc, pirlnav, a run's name) on a preset's val or test
    episodes: the first preset's val is the policy's name, as when the quickstart had one
    preset and one split; other presets add -PRESET, test adds -test."""
    return split_name(policy if preset == presets[0] else f"{policy}-{preset}", split)


def split_name(name: str, split: str) -> str:
    """An evaluation folder's name on `split`: NAME on val (as when val was the only split),
    NAME-test on test. Every experiment names its folders through this."""
    if split not in ("val", "test"):
        raise ValueError(f"split must be 'val' or 'test', got {split!r}")
    return name if split == "val" else name + TEST_SUFFIX


def overall(path: Path) -> dict:
    """success / SPL / soft SPL means and 95% intervals of one evaluation's results.json, its
    episodes and houses."""
    r = json.loads(path.read_text())
    o = r["overall"]
    return (
        {k: o[k]["mean"] for k in ("success", "spl", "soft_spl")}
        | {f"{k}_ci95": o[k]["ci95"] for k in ("success", "spl", "soft_spl")}
        | {"episodes": r["episodes"], "houses": r.get("houses")}
    )


def other_presets(p: Pipeline, arms: dict[str, list[Path]], gains=()) -> dict[str, dict]:
    """The experiment's arms (name: the first preset's evaluation folders) on each other
    preset's val episodes: over seeds and paired against the first arm, with the `gains`
    (pairs of arm names) paired (`evaluate.compare`)."""
    from pirlnav.evaluate.compare import compare

    return {
        h: compare({name: [p.at(f, h) for f in folders] for name, folders in arms.items()}, gains)
        for h in p.presets[1:]
    }


def bc_pieces(sc: ReproduceScale, keeps: int) -> tuple[int, int]:
    """(BC updates, updates per piece) of a BC run kept at `keeps` points; pieces are whole
    tens of updates when long enough, so the usual checkpoint every 10 updates lands on them."""
    updates = math.ceil(sc.bc_steps / (sc.envs * 64))  # the CLI's BC rollouts are 64 steps
    chunk = max(1, math.ceil(updates / keeps))
    return updates, (math.ceil(chunk / 10) * 10 if updates >= 10 * keeps else chunk)


def chunk_steps(sc: ReproduceScale) -> list[int]:
    """Env steps of the checkpoints kept along a sources BC run (see Pipeline.bc)."""
    updates, chunk = bc_pieces(sc, sc.bc_keeps)
    return [min(u, updates) * sc.envs * 64 for u in range(chunk, updates + chunk, chunk)]
