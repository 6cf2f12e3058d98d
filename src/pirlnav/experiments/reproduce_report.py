"""Reports of `pirlnav reproduce`: the paper's numbers, per-seed statistics, report.md,
results.json and the scaling figure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pirlnav.atomic import write_text_atomic
from pirlnav.experiments.stages import fmt_seconds

# REFERENCE.md "Baselines and ablations" (paper Tables 1-2, 20k human demos, HM3D val).
PAPER_TABLE2 = {
    "bc": (52.0, 20.6),
    "naive": (53.6, 28.6),
    "critic-only": (56.7, 27.7),
    "critic-decay": (59.4, 26.9),
    "actor-warmup": (58.2, 26.7),
    "vpt": (59.7, 28.6),
    "pirlnav": (61.9, 27.9),
}
# Table 2's comparisons as the paper reads them: each recipe against the one it adds to
TABLE2_STEPS = (
    ("critic-only", "naive"),
    ("critic-decay", "critic-only"),
    ("actor-warmup", "critic-only"),
    ("pirlnav", "critic-only"),
    ("pirlnav", "naive"),
    ("pirlnav", "vpt"),
)
TABLE2_NAMES = {
    "naive": "BC → RL-FT (naive)",
    "critic-only": "+ critic learning",
    "critic-decay": "+ critic learning, critic decay",
    "actor-warmup": "+ critic learning, actor warm-up",
    "vpt": "BC → RL-FT with VPT",
    "pirlnav": "PIRLNav",
}
# REFERENCE.md "Demonstration sources" (paper section 6). The RL-FT column starts from BC
# checkpoints of equal BC *train* success (~48%), not from equal BC steps.
PAPER_SOURCES = {
    "sp": {"paper_demos": 240_000, "paper_bc_success": 6.4, "paper_rl_success": 43.6},
    "fe": {"paper_demos": 70_000, "paper_bc_success": 44.9, "paper_rl_success": 51.3},
    "hd": {"paper_demos": 77_000, "paper_bc_success": 64.1, "paper_rl_success": 66.1},
}
# The paper's teaser (human demos): the RL-FT gain over BC shrinks as the BC data grows.
PAPER_SCALING = [{"demos": 20_000, "gain": 10.1}, {"demos": 77_000, "gain": 6.3}]

METRICS = ("success", "spl", "soft_spl")
# Paper section 7, "Failure Modes": 592 failed HM3D val episodes of the best BC -> RL agent,
# annotated by hand (percent), and the modes of evaluate.failures each corresponds to.
PAPER_FAILURES = {
    "missing annotations": 27,
    "inter-floor navigation": 21,
    "recognition failure": 20,
    "last-mile navigation": 12,
    "navmesh failure": 9,
    "semantic confusion": 5,
    "looping": 4,
    "exploration failure": 2,
}
PAPER_FAILURE_MODES = {
    "missing annotations": (),
    "inter-floor navigation": ("inter_floor",),
    "recognition failure": ("recognition",),
    "last-mile navigation": ("last_mile",),
    "navmesh failure": (),
    "semantic confusion": ("semantic_confusion",),
    "looping": ("looping",),
    "exploration failure": ("exploration", "early_stop"),  # a catch-all with early stops
}


def seed_stats(evals: list[dict]) -> dict:
    """Per metric: the mean over seeds, their standard deviation (ddof 1; 0 for one seed), the
    95% interval over seeds (`_seeds_ci95`: t with n - 1 degrees of freedom, as
    `evaluate.compare`; None for one seed), the mean 95% interval of one evaluation (over its
    episodes) and the per-seed values."""
    from pirlnav.evaluate.compare import mean_ci

    out: dict = {"runs": len(evals)}
    for k in METRICS:
        v = np.array([e[k] for e in evals], float)
        out[k] = float(v.mean())
        out[f"{k}_std"] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
        out[f"{k}_seeds_ci95"] = mean_ci(v)[1] if len(v) > 1 else None
        known = [e[f"{k}_ci95"] for e in evals if e[f"{k}_ci95"] is not None]
        out[f"{k}_ci95"] = float(np.mean(known)) if known else None  # None: one house
        out[f"{k}_per_seed"] = v.tolist()
    out["episodes"] = int(evals[0]["episodes"])
    return out


def row(method: str, key: str, evals: list[dict]) -> dict:
    """One Table 2 row: a method and its statistics over seeds."""
    return {"method": method, "key": key, **seed_stats(evals)}


def early_late(run: Path, window: int = 100) -> dict:
    """Training success (last `window` episodes) of a run: at its first update, lowest in
    the first half (naive's drop, paper section 5) once the window is full (before, a value
    is over the handful of episodes finished so far), and at its end."""
    from pirlnav.learn.plot import read_metrics, series

    metrics = read_metrics(run)
    xs, ys = series(metrics, "success")
    if not ys:
        return {"start": float("nan"), "min_first_half": float("nan"), "end": float("nan")}
    seen = dict(
        zip([r["step"] for r in metrics], np.cumsum([r.get("episodes", window) for r in metrics]))
    )
    half = max(1, len(ys) // 2)
    full = [y for x, y in zip(xs[:half], ys[:half]) if seen[x] >= window] or ys[:half]
    return {"start": ys[0], "min_first_half": min(full), "end": ys[-1]}


def early_over_seeds(runs: list[Path], rl_steps: int, frac: float = 0.1) -> dict:
    """Training success of each seed's run at its first update and averaged over the updates
    in the first `frac` of its steps (naive's early drop against BC's level, the first update
    being BC's own rollouts), with means and 95% intervals over seeds (t)."""
    from pirlnav.evaluate.compare import mean_ci_or_none
    from pirlnav.learn.plot import read_metrics, series

    start, early, start_episodes = [], [], []
    for run in runs:
        metrics = read_metrics(run)
        xs, ys = series(metrics, "success")
        first = [y for x, y in zip(xs, ys) if x <= frac * rl_steps] or ys[:1]
        start.append(ys[0] if ys else float("nan"))
        early.append(float(np.mean(first)) if first else float("nan"))
        start_episodes.append(int(metrics[0].get("episodes", 0)) if metrics else 0)
    out = {
        "fraction": frac,
        "start_per_seed": start,
        "early_per_seed": early,
        "start_episodes_per_seed": start_episodes,
    }
    for k, v in (("start", start), ("early", early)):
        out[k], out[f"{k}_ci95"] = mean_ci_or_none(v)
    return out


def against_frozen_actor(rows: list[dict], frozen: str, critic_until: float) -> None:
    """Add to each recipe row's early training success its difference, seed by seed, from
    the `frozen` recipe's over the same span, when that recipe's actor is frozen over all of
    it (its critic phase reaches the span's end): over that span the frozen recipe's rollouts
    are BC's own, on the episodes of the same seed, so this is the drop against BC's level
    from hundreds of episodes, where the first update alone holds a handful."""
    from pirlnav.evaluate.compare import mean_ci_or_none

    recipes = [r for r in rows if "early_training_success" in r]
    base = next((r for r in recipes if r["key"] == frozen), None)
    if base is None or base["early_training_success"]["fraction"] > critic_until:
        return
    ref = base["early_training_success"]["early_per_seed"]
    for r in recipes:
        e = r["early_training_success"]
        diff = [a - b for a, b in zip(e["early_per_seed"], ref)]  # seeds in common
        e["vs_frozen_per_seed"] = diff
        e["vs_frozen"], e["vs_frozen_ci95"] = mean_ci_or_none(diff)


def count_episodes(folder: Path) -> int:
    """Episodes of a split folder (0 when missing)."""
    from pirlnav.task.dataset import read_dataset

    return len(read_dataset(folder).episodes) if folder.exists() else 0


def plot_scaling(rows: list[dict], out: Path) -> None:
    """Val success against the number of demos, BC and BC -> RL (95% interval over RL seeds;
    none for one seed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pirlnav.task.show import save_figure_atomic

    n = [r["demos"] for r in rows]
    bc = [r["bc"]["success"] for r in rows]
    bc_err = [r["bc"]["success_ci95"] or 0.0 for r in rows]  # one house: no interval
    rl, rl_err = zip(*(_seed_mean(r["rl"]) for r in rows))  # no interval for one seed: 0
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.errorbar(
        n,
        [100 * v for v in bc],
        yerr=[100 * v for v in bc_err],
        marker="o",
        capsize=3,
        label="BC (95% CI of the evaluation)",
    )
    ax.errorbar(
        n,
        [100 * v for v in rl],
        yerr=[100 * v for v in rl_err],
        marker="s",
        capsize=3,
        label="BC → RL, PIRLNav (95% interval over seeds)",
    )
    ax.set_xscale("log")
    ax.minorticks_off()
    ax.set_xticks(n, [str(v) for v in n])
    top = max(np.add(bc, bc_err).max(), np.add(rl, rl_err).max())
    ax.set_ylim(0, max(10.0, 100 * top + 5))
    ax.set_xlabel("FE demonstrations")
    ax.set_ylabel("val success (%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure_atomic(fig, out)
    plt.close(fig)


def plot_sources(rows: list[dict], target: float, presets: tuple[str, ...], out: Path) -> None:
    """Left: each source's val success on the first preset, BC and BC -> RL from equal BC
    steps and from equal train success (95% interval over RL seeds), the paper's BC and RL-FT
    as markers. Right: train success along each BC (the mean over the presets), the common
    target and each source's picked checkpoint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pirlnav.task.show import save_figure_atomic

    fig, (bars, along) = plt.subplots(1, 2, figsize=(9, 4.2))
    x = np.arange(len(rows))
    arms = [
        ("BC", lambda r: (r["bc"]["success"], 0.0)),
        ("BC → RL, equal BC steps", lambda r: _seed_mean(r["rl_equal_steps"])),
        ("BC → RL, equal train success", lambda r: _seed_mean(r["equal_train_success"]["rl"])),
    ]
    width = 0.8 / len(arms)
    for i, (label, value) in enumerate(arms):
        mean, half = np.array([value(r) for r in rows]).T
        bars.bar(
            x + (i - 1) * width,
            100 * mean,
            width,
            label=label,
            yerr=100 * half if half.any() else None,
            capsize=3,
        )
    # the paper's BC on the BC bar, its RL-FT (from equal train success) on that arm's bar
    for key, dx, marker, label in (
        ("paper_bc_success", -width, "x", "paper BC"),
        ("paper_rl_success", width, "*", "paper RL-FT"),
    ):
        bars.scatter(
            x + dx, [r[key] for r in rows], marker=marker, s=60, color="k", zorder=3, label=label
        )
    bars.set_xticks(x, [r["source"].upper() for r in rows])
    bars.set_ylabel(f"val success, {presets[0]} houses (%)")
    bars.set_ylim(0, 100)
    bars.grid(axis="y", alpha=0.3)
    bars.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2)
    for r in rows:
        steps = [t["step"] / 1e6 for t in r["train_success_along_bc"]]
        (line,) = along.plot(
            steps,
            [100 * t["success"] for t in r["train_success_along_bc"]],
            marker="o",
            label=r["source"].upper(),
        )
        pick = r["equal_train_success"]
        along.scatter(
            [pick["bc_step"] / 1e6],
            [100 * pick["bc_train_success"]],
            s=150,
            facecolors="none",
            edgecolors=line.get_color(),
            zorder=3,
        )
    along.axhline(100 * target, ls="--", color="gray", label="common target (picks circled)")
    along.set_xlabel("BC steps (millions)")
    along.set_ylabel(f"train success, {' and '.join(presets)} houses (%)")
    along.set_ylim(0, 100)
    along.grid(alpha=0.3)
    along.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=3)
    fig.tight_layout()
    save_figure_atomic(fig, out)
    plt.close(fig)


def _seed_mean(stats: dict) -> tuple[float, float]:
    """Success's mean over seeds and its 95% interval over them (0 for one seed)."""
    return stats["success"], stats["success_seeds_ci95"] or 0.0


def _pm(r: dict, k: str) -> str:
    """'mean ± 95% interval over seeds' in percent (just the mean for one seed)."""
    half = r.get(f"{k}_seeds_ci95")
    return f"{100 * r[k]:.1f}" + (f" ± {100 * half:.1f}" if half is not None else "")


def house_presets(res: dict) -> list[str]:
    """The house presets of a reproduction (earlier results.json had only S)."""
    return list(res["sizes"].get("presets", ("S",)))


def houses(res: dict) -> str:
    """'S', or 'S and M'."""
    return " and ".join(house_presets(res))


def _seeds_per_method(res: dict) -> str:
    """'3 RL seed(s) per method', or each table2 recipe's count when they differ."""
    counts = res.get("recipe_seeds") or {}
    if len(set(counts.values())) > 1:
        return "RL seeds per method " + ", ".join(
            f"{TABLE2_NAMES[r]} {n}" for r, n in counts.items()
        )
    return f"{res['seeds']} RL seed(s) per method"


def _setup(res: dict) -> list[str]:
    sz = res["sizes"]
    several = len(house_presets(res)) > 1
    return [
        f"Scale `{res['scale']}`: every BC run trains for {sz['bc_steps']:,} env steps, every RL "
        f"run for {sz['rl_steps']:,} (critic phase to {sz['critic_until']:.0%} of the run, "
        f"transition window to {sz['warmup_until']:.0%}), {_seeds_per_method(res)}, tiny "
        f"policy preset, {houses(res)} houses ({res['train_episodes']} RL training "
        f"episodes from the first {sz['rl_houses']} train houses"
        f"{' of each preset' if several else ''}, the demos' houses among them); each "
        "evaluation uses "
        f"{min(sz['eval_episodes'], res['val_episodes'])} val episodes in unseen houses "
        f"(actions sampled from the policy, as in RL training)"
        + (
            f"; the tables are on {house_presets(res)[0]} val, each other preset's at the end"
            if several
            else ""
        )
        + f". Runs and evaluations: `{res['runs']}`.",
        "",
        f"**Learning rates {sz.get('critic_lr', 2.5e-4):g} (critic, phase 1) and "
        f"{sz['final_lr']:g} (both, after the window); entropy bonus "
        f"{sz.get('entropy_coef', 0.01):g}.** The paper's rates are 2.5e-4 and 1.5e-5 "
        "over 300M steps"
        + (
            "; our runs are hundreds of times shorter, so this scale uses the larger value "
            "above (chosen for run length, not tuned). It is a parameter of the scale "
            "(`ReproduceScale.final_lr`), not the paper's setting."
            if sz["final_lr"] != 1.5e-5
            else ", as here."
        ),
        "",
        "The paper's numbers come from HM3D with 20k-240k demos, a ResNet-50 policy and "
        "hundreds of millions of steps; ours from procedurally generated houses at a tiny "
        "fraction of that, so only the direction of the differences is comparable, and "
        "differences smaller than the evaluation's 95% interval are noise.",
        "",
    ]


def _footer(res: dict) -> list[str]:
    lines = ["## Scale", "", "| field | value |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in res["sizes"].items()]
    lines += ["", "## Stages", "", "| stage | seconds |", "| --- | ---: |"]
    lines += [f"| {k} | {v:.0f} |" for k, v in res["stage_seconds"].items()]
    lines += ["", f"Total {fmt_seconds(res['seconds'])} of stage time.", ""]
    return lines


def _table2(res: dict) -> list[str]:
    rows = res["rows"]
    lines = [
        f"# Table 2: RL-finetuning ablations and VPT (embedded {houses(res)} houses)",
        "",
        f"One BC checkpoint on {res['sizes']['demos']} FE demonstrations, then every "
        "finetuning recipe from it; success and SPL on val, mean ± 95% interval over seeds (t).",
        "",
        *_setup(res),
        *_table2_test(res),
        *_val_heading(res),
        *_table2_rows(rows),
        "",
        *_table2_steps(res.get("steps", []), "val"),
        "## Training success along RL (seed 0)",
        "",
        "The paper's naive finetuning drops sharply early (its critic is untrained) and then "
        "recovers; PIRLNav's critic phase avoids the drop.",
        "",
        "| method | first update | lowest in the first half (window full) | last update |",
        "| --- | ---: | ---: | ---: |",
        *[
            f"| {r['method']} | {100 * r['training_success']['start']:.1f} | "
            f"{100 * r['training_success']['min_first_half']:.1f} | "
            f"{100 * r['training_success']['end']:.1f} |"
            for r in rows
            if "training_success" in r
        ],
        "",
        "![RL curves of seed 0 of every recipe](curves.png)",
        "",
    ]
    from pirlnav.evaluate.compare import to_markdown

    early = [r for r in rows if "early_training_success" in r]
    frac = early[0]["early_training_success"]["fraction"]  # the recipes' rows
    frozen = "vs_frozen" in early[0]["early_training_success"]
    lines += [
        "## Over seeds, paired against PIRLNav, per category",
        "",
        "Every evaluation is of the same val episodes, so each recipe's per-episode "
        "success (mean over its seeds) is compared with PIRLNav's on the same episodes; "
        "per-category columns are success (%) over those episodes.",
        "",
        to_markdown(res["paired"]),
        "",
        f"## Training success over the first {frac:.0%} of RL steps, per seed",
        "",
        "Mean training success (last 100 episodes, each update) over the updates in the "
        f"first {frac:.0%} of the run, beside the first update's (BC's own rollouts, before "
        "any update, over the episodes that update finished: "
        + " / ".join(map(str, early[0]["early_training_success"]["start_episodes_per_seed"]))
        + " per seed here): naive's early drop in the paper is the first below the second."
        + (
            f" PIRLNav's actor is frozen over the first {frac:.0%} (its critic phase), so its "
            "column there is BC's own level on the same seed's training episodes, from many "
            "more episodes; the last column is each recipe's difference from it, seed by seed."
            if frozen
            else ""
        ),
        "",
        f"| method | first update (%) | first {frac:.0%} (%) | first {frac:.0%}, per seed "
        "(%) |" + (" against PIRLNav's frozen actor (points) |" if frozen else ""),
        "| --- | ---: | ---: | --- |" + (" ---: |" if frozen else ""),
        *[
            f"| {r['method']} | {_ci(r['early_training_success'], 'start')} | "
            f"{_ci(r['early_training_success'], 'early')} | "
            + " / ".join(f"{100 * v:.1f}" for v in r["early_training_success"]["early_per_seed"])
            + " |"
            + (f" {_ci(r['early_training_success'], 'vs_frozen', sign=True)} |" if frozen else "")
            for r in early
        ],
        "",
    ]
    return lines


def _test_heading(res: dict) -> list[str]:
    """The heading of a v2 reproduction's test section, which comes first."""
    return [f"## On {house_presets(res)[0]} test (for reporting)", ""]


def _val_heading(res: dict) -> list[str]:
    """The heading of the val tables after a test section (none without one)."""
    return [f"## On {house_presets(res)[0]} val (for choosing)", ""] if res.get("test") else []


def _table2_rows(rows: list[dict]) -> list[str]:
    """Each method's success and SPL over seeds beside the paper's."""
    return [
        "| method | runs | success (%) | SPL (%) | eval 95% CI of success (±) | paper success "
        "| paper SPL |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        *[
            f"| {r['method']} | {r['runs']} | {_pm(r, 'success')} | {_pm(r, 'spl')} | "
            + ("—" if r["success_ci95"] is None else f"{100 * r['success_ci95']:.1f}")
            + f" | {r['paper_success']} | {r['paper_spl']} |"
            for r in rows
        ],
    ]


def _table2_test(res: dict) -> list[str]:
    """The test split's section (v2 reproductions; none before they had one): every method
    over seeds, then paired against PIRLNav with what each comparison can detect."""
    from pirlnav.evaluate.compare import to_markdown

    test = res.get("test")
    if not test:
        return []
    n = test["rows"][0]["episodes"]
    return [
        *_test_heading(res),
        f"Every run evaluated on the same {n} test episodes of unseen houses, none of them "
        "seen in choosing anything; ± is over seeds (t), the interval of one evaluation is "
        "clustered by house.",
        "",
        *_table2_rows(test["rows"]),
        "",
        "Paired against PIRLNav on the same test episodes (each recipe's per-episode success "
        "averaged over its seeds); a difference inside its interval is smaller than the "
        "comparison's detectable size, which is the finding to quote.",
        "",
        to_markdown(test["paired"]),
        "",
        *_table2_steps(test.get("steps", []), "test"),
    ]


def _table2_steps(steps: list[dict], split: str) -> list[str]:
    """The paper's steps (TABLE2_STEPS), each recipe against the one it adds to, with what
    each finding reads (none when the table has fewer recipes)."""
    from pirlnav.evaluate.compare import detectable_text, points_text

    if not steps:
        return []
    return [
        f"The paper's steps on {split}, each recipe against the one it adds to (both on the "
        "same episodes): the difference of the seed means with its interval over seeds and "
        "houses (paired only where a recipe has one seed), the paired one, and what the "
        "finding reads: holds (above zero), does not hold (below) or smaller than the "
        "comparison's detectable size.",
        "",
        "| step | paper (points) | over seeds and houses (points) | paired (points) | "
        "detectable (points) | finding |",
        "| --- | ---: | ---: | ---: | ---: | --- |",
        *[
            f"| {TABLE2_NAMES[st['to']]} − {TABLE2_NAMES[st['from']]} | {st['paper']:+.1f} | "
            f"{points_text(st['total'])} | {points_text(st['paired'])} | "
            f"{detectable_text(st['total'] or st['paired'])} | {st['finding']} |"
            for st in steps
        ],
        "",
    ]


def _ci(d: dict, k: str, sign: bool = False) -> str:
    """'mean ± 95% half-width' in percent (just the mean without an interval; '+' before a
    positive difference with `sign`)."""
    half = d[f"{k}_ci95"]
    mean = f"{100 * d[k]:+.1f}" if sign else f"{100 * d[k]:.1f}"
    return mean + (f" ± {100 * half:.1f}" if half is not None else "")


def _sources(res: dict) -> list[str]:
    rows = res["rows"]
    tgt = res["train_success_target"]
    lines = [
        "# Demonstration sources: "
        + " against ".join(r["source"].upper() for r in rows)
        + f" (embedded {houses(res)} houses)",
        "",
        f"BC on {res['sizes']['demos']} demos of each source, then RL finetuning (PIRLNav "
        "recipe); success on val (on v2 test first, for reporting), BC → RL's mean ± 95% "
        "interval over seeds (t).",
        "",
        *([f"{res['hd']}.", ""] if res.get("hd") else []),
        *_setup(res),
        *_sources_test(res),
        *_val_heading(res),
        "## Equal BC steps",
        "",
        "Both sources' final BC checkpoints, after the same number of BC steps.",
        "",
        "| source | BC val success (%) | BC val SPL (%) | BC train success (%) | BC → RL val "
        "success (%) | BC → RL val SPL (%) | paper BC | paper RL-FT* |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        *[
            f"| {r['source'].upper()} | {100 * r['bc']['success']:.1f} | {100 * r['bc']['spl']:.1f}"
            f" | {100 * r['bc_train_success']:.1f} | {_pm(r['rl_equal_steps'], 'success')} | "
            f"{_pm(r['rl_equal_steps'], 'spl')} | {r['paper_bc_success']} | "
            f"{r['paper_rl_success']} |"
            for r in rows
        ],
        "",
        "\\* The paper's RL-FT column starts from checkpoints of equal BC *train* success "
        "(~48%), which is the variant below, not this one.",
        "",
        "## Equal BC train success",
        "",
        f"Each BC run kept {res['sizes']['bc_keeps']} checkpoints along one schedule (the run "
        "is trained in resumed pieces and the checkpoint after each piece is kept); each was "
        f"evaluated on {res['sizes']['train_eval_episodes']} train-split episodes (the houses "
        "the demos come from). The common target is the highest train success every source "
        f"reaches, {100 * tgt:.1f}%; per source the checkpoint closest to it is finetuned "
        "(the later one on ties; the paper's target is ~48%).",
        "",
        "| source | BC checkpoint (steps) | BC train success (%) | BC → RL val success (%) | "
        "BC → RL val SPL (%) | paper RL-FT |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
        *[
            f"| {r['source'].upper()} | {r['equal_train_success']['bc_step']:,} | "
            f"{100 * r['equal_train_success']['bc_train_success']:.1f} | "
            f"{_pm(r['equal_train_success']['rl'], 'success')} | "
            f"{_pm(r['equal_train_success']['rl'], 'spl')} | {r['paper_rl_success']} |"
            for r in rows
        ],
        "",
        "Train success along BC:",
        "",
        "| source | "
        + " | ".join(f"{t['step']:,}" for t in rows[0]["train_success_along_bc"])
        + " |",
        "| --- |" + " ---: |" * len(rows[0]["train_success_along_bc"]),
        *[
            f"| {r['source'].upper()} | "
            + " | ".join(f"{100 * t['success']:.1f}" for t in r["train_success_along_bc"])
            + " |"
            for r in rows
        ],
        "",
        f"Paper: SP {PAPER_SOURCES['sp']['paper_bc_success']}% / FE "
        f"{PAPER_SOURCES['fe']['paper_bc_success']}% BC success (~12M steps each), then "
        f"{PAPER_SOURCES['sp']['paper_rl_success']}% / {PAPER_SOURCES['fe']['paper_rl_success']}%"
        " after RL-FT from equal train success.",
        "",
        *(
            line
            for f in res.get("figures", [])  # reports before the figure have none
            for line in (f"![val success per source, and train success along BC]({f})", "")
        ),
    ]
    from pirlnav.evaluate.compare import to_markdown

    if res.get("paired"):  # reports written before the paired tables existed have none
        lines += [
            "## Paired against FE, per category",
            "",
            "Each source's per-episode success (mean over its seeds) against FE's on the "
            "same val episodes; per-category columns are success (%).",
            "",
        ]
        for what, paired in res["paired"].items():
            lines += [f"### {what}", "", to_markdown(paired), ""]
    return lines + _gains(res, "RL's gain over its own BC, equal BC steps, paired")


def _sources_test(res: dict) -> list[str]:
    """sources' test section (v2 reproductions): BC and both variants of BC -> RL per source,
    each stage paired against FE, and RL's gains over its own BC, with what each detects."""
    from pirlnav.evaluate.compare import gains_markdown, to_markdown

    test = res.get("test")
    if not test:
        return []
    lines = [
        *_test_heading(res),
        f"Every policy on the same {test['rows'][0]['bc']['episodes']} test episodes of unseen "
        "houses, none of them seen in choosing anything (the equal-train-success checkpoints "
        "are picked on train episodes); BC → RL's ± is over seeds (t).",
        "",
        "| source | BC test success (%) | BC test SPL (%) | BC → RL, equal BC steps (%) | "
        "BC → RL, equal BC train success (%) |",
        "| --- | ---: | ---: | ---: | ---: |",
        *[
            f"| {r['source'].upper()} | {100 * r['bc']['success']:.1f} | "
            f"{100 * r['bc']['spl']:.1f} | {_pm(r['rl_equal_steps'], 'success')} | "
            f"{_pm(r['rl_equal_train_success'], 'success')} |"
            for r in test["rows"]
        ],
        "",
        "Each source paired against FE on the same test episodes (per-episode success averaged "
        "over the seeds); a difference inside its interval is smaller than the comparison's "
        "detectable size, which is the finding to quote.",
        "",
    ]
    for what, paired in test["paired"].items():
        lines += [f"### {what}, test", "", to_markdown(paired), ""]
    return lines + [
        "### RL's gain over its own BC, equal BC steps, test",
        "",
        gains_markdown(test["gains"]),
        "",
    ]


def _scaling(res: dict) -> list[str]:
    rows = res["rows"]
    lines = [
        "# Scaling: success against the number of FE demonstrations (embedded "
        f"{houses(res)} houses)",
        "",
        "BC on the first n demos of one FE dataset (same BC steps for every n), then RL "
        "finetuning (PIRLNav recipe) of each; success on val, BC → RL's mean ± 95% interval "
        "over seeds (t).",
        "",
        *_setup(res),
        *_scaling_test(res),
        *_val_heading(res),
        "| demos | BC val success (%) | BC → RL val success (%) | RL gain (points) | BC val SPL "
        "(%) | BC → RL val SPL (%) |",
        "| ---: | ---: | ---: | ---: | ---: | ---: |",
        *[
            f"| {r['demos']} | {100 * r['bc']['success']:.1f} | {_pm(r['rl'], 'success')} | "
            f"{100 * r['gain']:+.1f} | {100 * r['bc']['spl']:.1f} | {_pm(r['rl'], 'spl')} |"
            for r in rows
        ],
        "",
        "Paper (human demos, HM3D): the RL gain shrinks as the demos grow: "
        + ", ".join(f"+{p['gain']} points at {p['demos'] // 1000}k" for p in PAPER_SCALING)
        + ".",
        "",
        "![val success against demos](scaling.png)",
        "",
        "## Over seeds, paired against BC, per category",
        "",
        "Each BC → RL arm's per-episode success (mean over its seeds) against its BC's on "
        "the same val episodes; per-category columns are success (%).",
        "",
    ]
    from pirlnav.evaluate.compare import to_markdown

    for r in rows:
        lines += [f"### {r['demos']} demos", "", to_markdown(r["paired"]), ""]
    return lines + _gains(res, "Does the RL gain shrink as the demos grow? Paired")


def _scaling_test(res: dict) -> list[str]:
    """scaling's test section (v2 reproductions): BC and BC -> RL per demo count, and RL's
    paired gains with what each comparison detects."""
    from pirlnav.evaluate.compare import gains_markdown

    test = res.get("test")
    if not test:
        return []
    return [
        *_test_heading(res),
        f"Every policy on the same {test['rows'][0]['bc']['episodes']} test episodes of unseen "
        "houses; BC → RL's ± is over seeds (t).",
        "",
        "| demos | BC test success (%) | BC → RL test success (%) | BC test SPL (%) | "
        "BC → RL test SPL (%) |",
        "| ---: | ---: | ---: | ---: | ---: |",
        *[
            f"| {r['demos']} | {100 * r['bc']['success']:.1f} | {_pm(r['rl'], 'success')} | "
            f"{100 * r['bc']['spl']:.1f} | {_pm(r['rl'], 'spl')} |"
            for r in test["rows"]
        ],
        "",
        gains_markdown(test["gains"]),
    ]


def _stairs(res: dict) -> list[str]:
    """The stairs levers: S and M val success, success on M's cross-storey val episodes and
    what the agent did on the flight, each lever against the baseline."""
    from pirlnav.evaluate.compare import to_markdown

    pct = lambda x: "—" if x is None or x != x else f"{100 * x:.0f}%"  # noqa: E731
    mean = lambda rs, k: sum(r[k] for r in rs) / len(rs)  # noqa: E731 -- over seeds
    first, *others = house_presets(res)
    lines = [
        f"# Levers for the stairs (embedded {houses(res)} houses)",
        "",
        "One FE BC, then PIRLNav finetuning and each lever for the stairs from it "
        "(experiments/stairs.py says what each changes). Success on "
        f"{first} val, on M val, and on {res['cross_episodes']} M val episodes whose nearest "
        "goal is on another storey than the start (`goal_floor` other); on those, the share "
        "of episodes in which the agent came to the flight, stepped onto it and reached the "
        "goal's storey (means over seeds; ± over seeds).",
        "",
        *_setup(res),
        f"| arm | runs | {first} val success (%) | M cross-storey success (%) | approached the "
        "flight | stepped on it | reached the goal's storey |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in res["rows"]:
        st = r["stairs"]
        lines.append(
            f"| {r['method']} | {r['runs']} | {_pm(r, 'success')} | {_pm(r['cross'], 'success')} "
            f"| {pct(mean(st, 'approached'))} | {pct(mean(st, 'attempted'))} | "
            f"{pct(mean(st, 'reached'))} |"
        )
    lines += [
        "",
        "## On M's cross-storey val episodes, paired against the baseline",
        "",
        to_markdown(res["cross_paired"]),
        "",
    ]
    return lines


def _gains(res: dict, title: str) -> list[str]:
    """A section of RL's paired gains over its own BC on the val episodes (earlier
    results.json have none)."""
    from pirlnav.evaluate.compare import gains_markdown

    return [f"## {title}", "", gains_markdown(res["gains"])] if res.get("gains") else []


def _presets(res: dict) -> list[str]:
    """Each preset after the first: every arm on its val episodes, paired against the first."""
    from pirlnav.evaluate.compare import to_markdown

    lines = []
    for h, paired in res.get("presets", {}).items():
        lines += [
            f"## On {h} val houses",
            "",
            f"The same runs, each evaluated on {h} val episodes (evaluation folders "
            f"EVAL-{h}); over seeds and paired against the first arm on the same "
            "episodes; per-category columns are success (%).",
            "",
            to_markdown(paired),
            "",
        ]
    return lines


def write(root: Path, res: dict) -> None:
    """report.md and results.json of one experiment."""
    bodies = {"table2": _table2, "sources": _sources, "scaling": _scaling, "stairs": _stairs}
    body = bodies[res["experiment"]](res)
    write_text_atomic(root / "report.md", "\n".join([*body, *_presets(res), *_footer(res)]))
    write_text_atomic(root / "results.json", json.dumps(res, indent=1))


def write_failures(root: Path, res: dict) -> None:
    """report.md and results.json of `reproduce failures`: our shares beside the paper's,
    and the failure chart with the paper's figure as one more bar group."""
    from pirlnav.evaluate.failures_report import plot_modes

    evals = res["failures"]
    names = list(evals)
    dataset = sum(v for k, v in PAPER_FAILURES.items() if not PAPER_FAILURE_MODES[k])
    lines = [
        f"# Failure modes: the paper's section 7 on embedded {res.get('houses', 'S')} houses",
        "",
        "Every failed val episode of each evaluation labelled automatically from the "
        "simulator's ground truth (`pirlnav failures`; definitions in docs/failures.md), beside "
        "the paper's hand annotation of 592 failed HM3D val episodes of its best agent.",
        "",
        f"Missing annotations and navmesh failures ({dataset}% of the paper's failures) cannot "
        "happen here by construction, so the last column renormalises the paper's shares "
        f"over its other {100 - dataset}%. The paper's exploration failure is a catch-all that "
        "includes early termination; ours splits early stop from it, so the two are summed "
        "for the comparison.",
        "",
        "| paper mode | " + " | ".join(f"{n} (%)" for n in names) + " | paper (%) | paper "
        "without dataset issues (%) |",
        "| --- |" + " ---: |" * (len(names) + 2),
    ]
    for mode, share in PAPER_FAILURES.items():
        ours = PAPER_FAILURE_MODES[mode]
        cells = [
            f"{100 * sum(evals[n]['modes'][m]['share'] for m in ours):.1f}"
            if ours
            else "— (cannot happen)"
            for n in names
        ]
        renorm = f"{100 * share / (100 - dataset):.1f}" if ours else "—"
        lines.append(f"| {mode} | " + " | ".join(cells) + f" | {share} | {renorm} |")
    lines += [
        "| failed / episodes | "
        + " | ".join(f"{evals[n]['failed']} / {evals[n]['episodes']}" for n in names)
        + " | 592 / — | |",
        "",
        "With few failed episodes a share moves by 100 / failed points per episode; read "
        "differences against that.",
        "",
        "![failure modes](failures_vs_paper.png)",
        "",
        "Per-category, start-distance and floor breakdowns, flags and one GIF per mode: "
        "[failures.md](failures.md). Evaluations: "
        + ", ".join(f"`{p}`" for p in res["evaluations"].values())
        + ".",
        "",
    ]
    groups = {n: {m: v["share"] for m, v in evals[n]["modes"].items()} for n in names}
    paper = {m: 0.0 for m in next(iter(groups.values()))}
    for mode, share in PAPER_FAILURES.items():
        if PAPER_FAILURE_MODES[mode]:  # into our first mode of it (early stop stays 0)
            paper[PAPER_FAILURE_MODES[mode][0]] += share / (100 - dataset)
    groups["paper (HM3D, without dataset issues)"] = paper
    plot_modes(groups, root / "failures_vs_paper.png", "failure modes: ours and the paper's")
    write_text_atomic(root / "report.md", "\n".join(lines))
    write_text_atomic(root / "results.json", json.dumps(res, indent=1))
