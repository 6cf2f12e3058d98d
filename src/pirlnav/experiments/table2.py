"""`pirlnav reproduce table2`: RL-finetuning ablations and VPT from one FE BC checkpoint (paper
Tables 1-2)."""

from __future__ import annotations

from pirlnav.experiments.pipeline import (
    TABLE2_RECIPES,
    Pipeline,
    overall,
)


def table2(p: Pipeline):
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
