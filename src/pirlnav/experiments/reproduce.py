"""`pirlnav reproduce EXPERIMENT`: one of the paper's experiments at a scale this machine runs.

    table2   RL-finetuning ablations and VPT from one FE BC checkpoint (paper Tables 1-2)
    sources  SP against FE demonstrations: BC, then BC -> RL, at equal BC steps and at equal
             BC train success (paper section 6)
    scaling  BC and BC -> RL against the number of FE demonstrations (the paper's teaser)
    failures the failure modes of the quickstart's policies (paper section 7; trains nothing)
    stairs   levers for the stairs against PIRLNav's finetuning, on M houses' episodes that
             need them (not the paper's; issue 34)

Each experiment is a file of its own (table2.py, sources.py, scaling.py, stairs.py,
failures.py) that adds its stages to a `pipeline.Pipeline`; this module checks the arguments,
runs the pipeline and writes the report (reproduce_report.py).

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

from dataclasses import asdict
from pathlib import Path

from pirlnav.experiments.failures import reproduce_failures
from pirlnav.experiments.pipeline import SCALES, TABLE2_RECIPES, Pipeline, other_presets
from pirlnav.experiments.scaling import scaling
from pirlnav.experiments.sources import sources
from pirlnav.experiments.stairs import stairs
from pirlnav.experiments.table2 import table2
from pirlnav.layout import (
    reproduce_dir,
)

EXPERIMENTS = ("table2", "sources", "scaling", "stairs", "failures")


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
    recipes: list[str] | None = None,
    demos: list[str] | None = None,
) -> dict:
    """Run (or finish) one experiment on a benchmark's houses and episodes; returns what its
    results.json holds. `evals`: more evaluation folders for `failures`; `seed`: which
    quickstart seed `failures` reads; `plan`: print the stages left and their estimate, run
    nothing, return {"plan_seconds": ...}; `recipes`: table2's recipes to run (default all;
    PIRLNav among them, since every other is paired against it), each "NAME" (`seeds` seeds)
    or "NAME:N" (N seeds, seeds 0 to N - 1), so a comparison that needs more seeds gets them
    without every recipe paying for them; `demos`: scaling's demo counts (default the
    scale's), so the comparison that needs seeds gets them without every count paying."""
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
    if recipes is not None:
        recipes = check_recipes(experiment, recipes)
    if scale not in SCALES:
        raise ValueError(f"unknown reproduce scale {scale!r}; expected one of {', '.join(SCALES)}")
    sc = SCALES[scale]
    demo_counts = check_demos(experiment, demos, sc.scaling_demos)
    n_seeds = sc.seeds if seeds is None else seeds
    if n_seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {n_seeds}")
    data = Path(data_dir)
    root = Path(out) if out else reproduce_dir(data, experiment)
    p = Pipeline.reproduce(experiment, scale, data, n_seeds, root, get_benchmark(benchmark).name)
    recipe_seeds = {r: n or n_seeds for r, n in (recipes or dict.fromkeys(TABLE2_RECIPES)).items()}
    p.episodes()
    build = {
        "table2": lambda pipeline: table2(pipeline, recipe_seeds),
        "sources": sources,
        "scaling": lambda pipeline: scaling(pipeline, demo_counts),
        "stairs": stairs,
    }
    finish = build[experiment](p)
    if plan:
        return {"plan_seconds": p.plan()}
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
    if recipes:
        meta["recipes"] = list(recipes)
    if experiment == "table2":
        meta["recipe_seeds"] = recipe_seeds
    if demo_counts:
        meta["demo_counts"] = demo_counts
    results = {**meta, **results, "presets": other_presets(p, arms, gains)}
    report.write(root, results)
    print(f"reproduce {experiment}: report in {root / 'report.md'}")
    return results


def check_recipes(experiment: str, recipes: list[str]) -> dict[str, int | None]:
    """table2's recipes in Table 2's order, each with its seed count ("NAME:N"; None: --seeds),
    or ValueError: another experiment, an unknown recipe, a count that is not a positive
    integer, a recipe named twice, or none of them PIRLNav (each recipe is paired against it)."""
    if experiment != "table2":
        raise ValueError("--recipes is for `reproduce table2` only")
    asked: dict[str, int | None] = {}
    for item in recipes:
        name, _, count = item.partition(":")
        if name not in TABLE2_RECIPES:
            raise ValueError(
                f"unknown recipe {name!r}; expected some of {', '.join(TABLE2_RECIPES)}"
            )
        if name in asked:
            raise ValueError(f"--recipes names {name!r} twice")
        if count and not (count.isdigit() and int(count) >= 1):
            raise ValueError(f"--recipes {item!r}: the seed count after ':' must be at least 1")
        asked[name] = int(count) if count else None
    if "pirlnav" not in asked:
        raise ValueError("--recipes must include pirlnav: every other recipe is paired against it")
    return {r: asked[r] for r in TABLE2_RECIPES if r in asked}


def check_demos(experiment: str, demos: list[str] | None, scale_demos) -> list[int] | None:
    """scaling's demo counts, sorted (None: the scale's), or ValueError: another experiment,
    a count that is not a positive integer, or one above the scale's largest (its demo
    dataset holds that many; a larger one would collect more and retrain the BC it shares)."""
    if demos is None:
        return None
    if experiment != "scaling":
        raise ValueError("--demos is for `reproduce scaling` only")
    most = max(scale_demos)
    counts = []
    for item in demos:
        if not (item.strip().isdigit() and int(item) >= 1):
            raise ValueError(f"--demos {item!r}: each demo count must be a positive integer")
        if int(item) > most:
            raise ValueError(
                f"--demos {item}: this scale's FE dataset holds {most} demos; "
                f"choose counts up to {most}"
            )
        counts.append(int(item))
    return sorted(set(counts))
