"""`pirlnav reproduce table2`: RL-finetuning ablations and VPT from one FE BC checkpoint (paper
Tables 1-2)."""

from __future__ import annotations

from pirlnav.experiments.pipeline import (
    TABLE2_RECIPES,
    Pipeline,
    overall,
    split_name,
)


def table2(p: Pipeline, recipes: dict[str, int] | None = None):
    """One FE BC checkpoint, the Table 2 recipes (all, or a subset with PIRLNav), each for its
    number of seeds (default `p.seeds`), all evaluated on val and, on v2, on test (what the
    report leads with)."""
    from pirlnav.evaluate.compare import compare, finding
    from pirlnav.experiments import reproduce_report as report

    sc, ev = p.sc, p.evals
    p.demos("fe", sc.demos)
    demos = p.first_demos("fe", sc.demos)
    bc = p.runs / "bc"
    p.bc(bc, demos)
    p.evaluate(ev / "bc", bc)
    p.evaluate_test(ev / "bc", bc)
    recipes = recipes or dict.fromkeys(TABLE2_RECIPES, p.seeds)
    runs = {r: [p.runs / f"{r}-s{s}" for s in range(n)] for r, n in recipes.items()}
    for s in range(max(recipes.values())):  # seed by seed: a stopped run has each recipe's
        for r, seed_runs in runs.items():  # first seeds
            if s < len(seed_runs):
                p.finetune(seed_runs[s], bc, r, s)
                p.evaluate(ev / seed_runs[s].name, seed_runs[s])
                p.evaluate_test(ev / seed_runs[s].name, seed_runs[s])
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

    def on(name: str, split: str):
        """The evaluation folder of a run (or "bc") on `split` (val or test)."""
        return ev / split_name(name, split)

    def steps(split: str) -> list[dict]:
        """The paper's steps among the recipes run, each against the one it adds to: over
        seeds and houses when both have two seeds or more, paired always."""
        out = []
        for to, frm in report.TABLE2_STEPS:
            if to in runs and frm in runs:
                arms = {r: [on(run.name, split) for run in runs[r]] for r in (frm, to)}
                arm = compare(arms)["arms"][to]
                total, pair = arm.get("total_vs_first"), arm["paired_vs_first"]
                paper = report.PAPER_TABLE2[to][0] - report.PAPER_TABLE2[frm][0]
                out.append(
                    {
                        "to": to,
                        "from": frm,
                        "paper": round(paper, 1),
                        "total": total,
                        "paired": pair,
                        "finding": finding(total or pair),
                    }
                )
        return out

    def table(split: str) -> tuple[list[dict], dict]:
        """(rows, arms) of the evaluations on `split` (val or test)."""
        rows = [report.row("BC", "bc", [overall(on("bc", split) / "results.json")])]
        for r, seed_runs in runs.items():
            evals = [overall(on(run.name, split) / "results.json") for run in seed_runs]
            rows.append(report.row(report.TABLE2_NAMES[r], r, evals))
        for row in rows:
            row["paper_success"], row["paper_spl"] = report.PAPER_TABLE2[row["key"]]
        order = ["pirlnav", *(r for r in runs if r != "pirlnav")]  # paired against PIRLNav
        arms = {report.TABLE2_NAMES[r]: [on(run.name, split) for run in runs[r]] for r in order}
        return rows, arms | {"BC": [on("bc", split)]}

    def finish() -> dict:
        rows, arms = table("val")
        for row, seed_runs in zip(rows[1:], runs.values()):
            row["training_success"] = report.early_late(seed_runs[0])
            row["early_training_success"] = report.early_over_seeds(seed_runs, sc.rl_steps)
        report.against_frozen_actor(rows, "pirlnav", sc.critic_until)
        out = {
            "rows": rows,
            "paired": compare(arms),
            "steps": steps("val"),
            "figures": ["curves.png"],
            "arms": arms,
        }
        if p.has_test:
            test_rows, test_arms = table("test")
            out["test"] = {"rows": test_rows, "paired": compare(test_arms), "steps": steps("test")}
        return out

    return finish
