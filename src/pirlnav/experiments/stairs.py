"""`pirlnav reproduce stairs`: levers for the stairs against the scale's PIRLNav finetuning
(issue 34), judged on M houses' episodes that need the stairs.

BC → RL solves none of v2 M test's cross-storey episodes: RL gives the stairs up, and its
critic values the flight far below the storeys around it (docs/benchmark.md, "Stairs"). Each
lever changes what RL experiences of climbs; from the scale's FE BC (the large quickstart's
when the demos and settings match), `seeds` RL runs per lever:

    pirlnav    the scale's PIRLNav finetuning: the baseline
    mix        the same, with M train episodes that need the stairs (`episodes --goal-floor
               other`, half as many houses as M's own) joined to its episodes from the first
               update: the paper's oversampling as a mix, same-storey episodes kept
    dapg       PIRLNav's schedule plus a decaying BC loss on the M FE demos that change storey
               (`demos stairs`; the `dapg` recipe)
    distance   + the decrease of the geodesic distance to the goal as a reward (weight 1; v2's
               distances are 3-D, so a climb towards an upstairs goal earns it)
    encoder    the visual encoder trains too (`pirlnav-encoder`, an ablation of the paper's
               frozen encoder)

Every run is evaluated on each preset's val episodes and on cross-storey val episodes of M
(`goal_floor` other, in up to 50 val houses); the report has success on both, what the agent
did on the flight (approached, stepped on, reached the goal's storey) and each lever paired
against the baseline. Val is for choosing: the chosen lever is then run on test.
"""

from __future__ import annotations

from pirlnav import api
from pirlnav.experiments.pipeline import Pipeline, overall
from pirlnav.experiments.stages import Call, Stage, output_done, run_output_stage
from pirlnav.layout import checkpoint_file, demos_dir, episodes_dir

LEVERS = ("pirlnav", "mix", "dapg", "distance", "encoder")
"""The arms, the baseline first."""
DISTANCE_REWARD = 1.0
"""Weight of the distance lever's shaping (docs/agent-v1.md measured it with PPO from scratch)."""


def lever_change(lever: str, stairs_demos: str, stairs_episodes: str) -> tuple[str, dict]:
    """(recipe, Pipeline.finetune's changes) of a lever."""
    return {
        "pirlnav": ("pirlnav", {}),
        "mix": ("pirlnav", {"extra_episodes": (stairs_episodes,)}),
        "dapg": ("dapg", {"overrides": {"demos": stairs_demos}}),
        "distance": ("pirlnav", {"overrides": {"distance_reward": DISTANCE_REWARD}}),
        "encoder": ("pirlnav-encoder", {}),
    }[lever]


def stairs(p: Pipeline):
    """The levers' stages; returns the function that reads their evaluations."""
    from pirlnav.evaluate.compare import compare

    if "M" not in p.presets:
        raise ValueError(
            "reproduce stairs needs M houses (their stairs): use --scale large (or tiny-sm)"
        )
    sc, ev, d, b = p.sc, p.evals, p.d, p.b
    p.demos("fe", sc.demos)
    bc = p.runs / "bc"
    p.bc(bc, p.first_demos("fe", sc.demos))
    p.evaluate(ev / "bc", bc)

    # the M FE demos that change storey, for dapg's BC loss
    m_demos = demos_dir(p.data, "fe", "M", "train", p.benchmark)
    stairs_demos = demos_dir(p.data, "fe", "M", "train-stairs", p.benchmark)
    demos_call = Call(
        api.storey_changing_demos, {"demos": str(m_demos), "out": str(stairs_demos), **d}
    )
    made_from = (m_demos / "index.npz",)  # more demos collected later: made again
    p.stages.append(
        Stage(
            "the M FE demos that change storey",
            20,
            lambda: output_done(stairs_demos, demos_call, made_from, made="index.npz"),
            lambda: run_output_stage(stairs_demos, demos_call, made_from),
        )
    )

    # episodes that need the stairs: more M train episodes (mix), and the M val ones judged on
    scale_dir = p.episode_dirs["M", "train"].parent.name  # reproduce-SCALE
    cross = {
        split: episodes_dir(p.data, "M", f"{scale_dir}/{split}-other", p.benchmark)
        for split in ("train", "val")
    }
    sizes = {
        "train": (max(1, sc.rl_houses // 2), 20),
        "val": (min(50, 5 * sc.val_houses), max(1, sc.val_per_house // 2)),
    }
    cross_calls = {
        split: Call(
            api.make_episodes,
            {
                "split": split,
                "house_preset": "M",
                "houses": sizes[split][0],
                "per_house": sizes[split][1],
                "goal_floor": "other",
                "out": str(folder),
                **d,
                **b,
            },
        )
        for split, folder in cross.items()
    }
    for split, folder in cross.items():
        made = f"{split}.json.gz"
        p.stages.append(
            Stage(
                f"M {split} episodes that need the stairs",
                30,
                lambda f=folder, c=cross_calls[split], m=made: output_done(f, c, made=m),
                lambda f=folder, c=cross_calls[split]: run_output_stage(f, c),
            )
        )

    def cross_eval(out, target) -> None:
        call = Call(
            api.evaluate,
            {
                "target": str(target),
                "split": "val",
                "episodes": str(cross["val"]),
                "envs": p.eval_envs,
                "sample": True,
                "out": str(out),
                **d,
            },
        )
        inputs = (checkpoint_file(target),)
        p.stages.append(
            Stage(
                f"evaluate {out.relative_to(ev)} on M val episodes that need the stairs",
                p.eval_estimate(sizes["val"][0] * sizes["val"][1]),
                lambda: output_done(out, call, inputs),
                lambda: run_output_stage(out, call, inputs),
                kind="eval",
            )
        )

    cross_eval(ev / "bc-M-cross", bc)
    runs = {lever: [p.runs / f"{lever}-s{s}" for s in range(p.seeds)] for lever in LEVERS}
    for lever, seed_runs in runs.items():
        recipe, change = lever_change(lever, str(stairs_demos), str(cross["train"]))
        for s, run in enumerate(seed_runs):
            p.finetune(run, bc, recipe, s, **change)
            p.evaluate(ev / run.name, run)
            cross_eval(ev / f"{run.name}-M-cross", run)

    def finish() -> dict:
        from pirlnav.evaluate.failures_report import episode_houses, load_eval
        from pirlnav.evaluate.stairs import stair_episodes, summarise_stairs
        from pirlnav.experiments import reproduce_report as report

        def on_stairs(folder) -> dict:
            _, traj = load_eval(folder)
            idx = list(range(traj.num_episodes))
            summary = summarise_stairs(stair_episodes(traj, episode_houses(traj, p.data, idx)))
            return summary["all"]

        def row(name: str, key: str, seed_runs: list) -> dict:
            folders = [ev / f"{r.name}-M-cross" for r in seed_runs]
            evals = [overall(ev / r.name / "results.json") for r in seed_runs]
            return {
                **report.row(name, key, evals),
                "cross": report.seed_stats([overall(f / "results.json") for f in folders]),
                "stairs": [on_stairs(f) for f in folders],
            }

        names = {lever: f"lever: {lever}" for lever in LEVERS} | {"pirlnav": "BC → RL (pirlnav)"}
        rows = [row("BC", "bc", [bc])] + [row(names[k], k, v) for k, v in runs.items()]
        # the baseline first (LEVERS' order): every lever is paired against it
        arms = {names[k]: [ev / r.name for r in v] for k, v in runs.items()}
        cross_arms = {names[k]: [ev / f"{r.name}-M-cross" for r in v] for k, v in runs.items()}
        return {
            "rows": rows,
            "cross_paired": compare(cross_arms),
            "cross_episodes": report.count_episodes(cross["val"]),
            "arms": arms,
        }

    return finish
