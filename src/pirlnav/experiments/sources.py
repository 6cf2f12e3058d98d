"""`pirlnav reproduce sources`: SP against FE (and HD, where recorded) demonstrations: BC, then
BC -> RL, at equal BC steps and at equal BC train success (paper section 6)."""

from __future__ import annotations

from pathlib import Path

from pirlnav.experiments.pipeline import (
    SOURCES,
    Pipeline,
    chunk_steps,
    overall,
    split_name,
)
from pirlnav.experiments.stages import (
    demo_count,
)
from pirlnav.layout import (
    demos_dir,
    kept_checkpoint,
)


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


def sources(p: Pipeline):
    """BC on SP and on FE demos (checkpoints kept along the way), BC -> RL at equal BC steps
    and from the checkpoints of closest-to-equal BC train success; on v2 every BC and RL run
    also on test, for reporting (val is for choosing)."""
    from pirlnav.evaluate.compare import compare
    from pirlnav.experiments import reproduce_report as report

    sc, ev = p.sc, p.evals
    sources, hd_note = with_hd(p)
    print(f"reproduce sources: {hd_note}")
    bcs = {src: p.runs / f"bc-{src}" for src in sources}
    steps = chunk_steps(sc)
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
        p.evaluate_test(ev / f"bc-{src}", bcs[src])
    # BC train success of every kept checkpoint: the paper compares sources after BC to equal
    # train success (~48%), REFERENCE.md "Demonstration sources".
    for src in sources:
        for st in steps:
            p.evaluate(train_eval(src, st), ckpt_at(src, st), "train", sc.train_eval_episodes)
    for s in range(p.seeds):  # equal BC steps: the final checkpoints, seed by seed
        for src in sources:
            run = rl_run(src, final, s)
            p.finetune(run, ckpt_at(src, final), "pirlnav", s)
            p.evaluate(ev / run.name, run)
            p.evaluate_test(ev / run.name, run)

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

    def evaluate_picked(src: str, s: int, split: str, n: int) -> None:
        """A stage: evaluation of the source's equal-train-success run of seed `s` on `n`
        episodes of `split` (into RUN, or RUN-test), once the pick is known."""

        def done() -> bool:
            run = picked(src, s)
            return run is not None and p.eval_done(ev / split_name(run.name, split), run, split, n)

        def go() -> None:
            run = picked(src, s)
            p.run_eval(ev / split_name(run.name, split), run, split, n)

        p.add(
            f"evaluate that {src.upper()} run (seed {s}) on {n} {split} episodes",
            p.eval_estimate(n),
            done,
            go,
            kind="eval",
        )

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

            p.add(
                f"RL (pirlnav, seed {s}) from the {src.upper()} BC checkpoint nearest the "
                "common train success",
                p.estimate("rl", sc.rl_steps),
                rl_done,
                rl_go,
                kind="rl",
            )
            evaluate_picked(src, s, "val", sc.eval_episodes)
            if p.has_test:
                evaluate_picked(src, s, "test", sc.test_episodes)

    def finish() -> dict:
        sel, ts = selection(), train_success()
        at = {
            "equal BC steps": {src: final for src in sources},
            "equal BC train success": {src: sel["picked"][src]["step"] for src in sources},
        }
        order = ["fe", *(src for src in sources if src != "fe")]  # paired against FE

        def on_split(split: str) -> dict:
            """BC's and BC -> RL's evaluations on `split` (val or test): per
            source the BC and each variant's RL over seeds; per stage every source paired
            against FE (the paper's main source) on the same episodes, per category; the arms
            of RL's gain over its own BC at equal steps."""
            bc = {src: ev / split_name(f"bc-{src}", split) for src in sources}

            def rl(src: str, step: int) -> list[Path]:
                return [ev / split_name(rl_run(src, step, s).name, split) for s in range(p.seeds)]

            def stats(src: str, step: int) -> dict:
                return report.seed_stats([overall(f / "results.json") for f in rl(src, step)])

            paired = {"BC": compare({f"BC {src.upper()}": [bc[src]] for src in order})}
            for what, steps_of in at.items():
                paired[f"BC → RL, {what}"] = compare(
                    {f"BC → RL {src.upper()}": rl(src, steps_of[src]) for src in order}
                )
            return {
                "bc": {src: overall(bc[src] / "results.json") for src in sources},
                "rl": {w: {src: stats(src, st[src]) for src in sources} for w, st in at.items()},
                "paired": paired,
                "arms": {f"BC {src.upper()}": [bc[src]] for src in sources}
                | {f"BC → RL {src.upper()}": rl(src, final) for src in sources},
            }

        val = on_split("val")
        rows = [
            {
                "source": src,
                "bc_steps": final,
                "bc": val["bc"][src],
                "bc_train_success": dict(ts[src])[final],
                "rl_equal_steps": val["rl"]["equal BC steps"][src],
                "equal_train_success": {
                    "bc_step": at["equal BC train success"][src],
                    "bc_train_success": sel["picked"][src]["train_success"],
                    "rl": val["rl"]["equal BC train success"][src],
                },
                "train_success_along_bc": [{"step": a, "success": b} for a, b in ts[src]],
                **report.PAPER_SOURCES[src],
            }
            for src in sources
        ]
        # RL's gain over its own BC at equal steps, per source, and each against FE's
        pairs = [(f"BC → RL {src.upper()}", f"BC {src.upper()}") for src in order]
        report.plot_sources(rows, sel["target"], tuple(p.presets), p.root / "sources.png")
        out = {
            "rows": rows,
            "train_success_target": sel["target"],
            "figures": ["sources.png"],
            "hd": hd_note,
            "paired": val["paired"],
            "arms": val["arms"],
            "gain_pairs": pairs,
        }
        if p.has_test:  # v2: the same policies on test, for reporting
            test = on_split("test")
            out["test"] = {
                "rows": [
                    {
                        "source": src,
                        "bc": test["bc"][src],
                        "rl_equal_steps": test["rl"]["equal BC steps"][src],
                        "rl_equal_train_success": test["rl"]["equal BC train success"][src],
                    }
                    for src in sources
                ],
                "paired": test["paired"],
                "gains": compare(test["arms"], pairs)["gains"],
            }
        return out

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
