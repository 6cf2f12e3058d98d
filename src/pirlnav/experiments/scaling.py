"""`pirlnav reproduce scaling`: BC and BC -> RL against the number of FE demonstrations (the
paper's teaser)."""

from __future__ import annotations

from pirlnav.experiments.pipeline import (
    Pipeline,
    overall,
)


def scaling(p: Pipeline):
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
