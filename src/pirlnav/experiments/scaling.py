"""`pirlnav reproduce scaling`: BC and BC -> RL against the number of FE demonstrations (the
paper's teaser)."""

from __future__ import annotations

from pirlnav.experiments.pipeline import (
    Pipeline,
    overall,
    split_name,
)


def scaling(p: Pipeline, demos: list[int] | None = None):
    """BC on the first n FE demos for every n (`demos`, default the scale's
    `scaling_demos`), BC -> RL (pirlnav) of each; on v2 each also on test, for reporting."""
    from pirlnav.evaluate.compare import compare
    from pirlnav.experiments import reproduce_report as report

    ev = p.evals
    ns = sorted(set(demos or p.sc.scaling_demos))
    p.demos("fe", ns[-1])
    for n in ns:
        bc = p.runs / f"bc-n{n}"
        p.bc(bc, p.first_demos("fe", n))
        p.evaluate(ev / bc.name, bc)
        p.evaluate_test(ev / bc.name, bc)
        for s in range(p.seeds):
            run = p.runs / f"pirlnav-n{n}-s{s}"
            p.finetune(run, bc, "pirlnav", s)
            p.evaluate(ev / run.name, run)
            p.evaluate_test(ev / run.name, run)

    def arms(split: str) -> dict[str, list]:
        """BC's and BC -> RL's evaluation folders per demo count on `split` (val or test)."""
        out = {}
        for n in ns:
            out[f"BC, {n} demos"] = [ev / split_name(f"bc-n{n}", split)]
            out[f"BC → RL, {n} demos"] = [
                ev / split_name(f"pirlnav-n{n}-s{s}", split) for s in range(p.seeds)
            ]
        return out

    # RL's gain over its own BC at each n, and its change from the fewest demos' gain
    pairs = [(f"BC → RL, {n} demos", f"BC, {n} demos") for n in ns]

    def test_table() -> dict:
        """On test (v2): BC and BC -> RL per demo count over seeds, and RL's paired gains."""
        test = arms("test")
        rows = [
            {
                "demos": n,
                "bc": overall(test[f"BC, {n} demos"][0] / "results.json"),
                "rl": report.seed_stats(
                    [overall(r / "results.json") for r in test[f"BC → RL, {n} demos"]]
                ),
            }
            for n in ns
        ]
        return {"rows": rows, "gains": compare(test, pairs)["gains"]}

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
        out = {
            "rows": rows,
            "paper": report.PAPER_SCALING,
            "figures": ["scaling.png"],
            "arms": arms("val"),
            "gain_pairs": pairs,
        }
        return out | ({"test": test_table()} if p.has_test else {})

    return finish
