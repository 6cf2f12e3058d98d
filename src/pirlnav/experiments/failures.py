"""`pirlnav reproduce failures`: the failure modes of the quickstart's policies (paper section 7),
from its evaluations; it trains nothing."""

from __future__ import annotations

from pathlib import Path

from pirlnav.layout import (
    reproduce_dir,
    run_dir,
)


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
    from pirlnav.experiments.pipeline import eval_name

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
            folders[label + suffix] = quick / eval_name(policy, h, presets)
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
