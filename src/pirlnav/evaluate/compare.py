"""Compare arms of evaluations: each arm one or more seeds evaluated on the same episodes.

For each arm: val success per seed, their mean with a 95% interval over seeds (Student's t,
seeds − 1 degrees of freedom), and per-category success (mean over seeds). Against the first
arm: the paired difference over the same episodes, each episode's success first averaged over
the arm's seeds (mean ± 1.96 standard errors over episodes), which removes the episodes' own
difficulty and the splits' category mix (docs/agent.md). It does not see how much a whole run
varies with its RL seed (a seed that is better everywhere shifts every episode alike), so when
both arms have two or more seeds there is also the difference of the seed means with Welch's
95% interval (t, Welch–Satterthwaite degrees of freedom): the test for "is this recipe
better", where the paired one tests "are these policies different on these episodes".

Gains (`gains`, `pirlnav compare --gain RL=BC`): an arm's per-episode success minus another
arm's, its starting point's (BC → RL minus its own BC), mean ± 1.96 standard errors over
episodes; and, against the first gain, the per-episode difference of the two gains, which is
how "RL gains less from a stronger BC" is tested (a difference in differences, paired).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy import stats


def results_file(path: str | Path) -> Path:
    """An evaluation's results.json: the file, or the folder holding it (an eval folder, or a
    run folder with eval-val/results.json)."""
    p = Path(path)
    for candidate in (p, p / "results.json", p / "eval-val" / "results.json"):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"{path}: no results.json (an evaluation folder or its file)")


def episode_successes(path: str | Path) -> tuple[dict, dict]:
    """({(scene_id, episode_id): success}, {(scene_id, episode_id): category}) of one eval."""
    f = results_file(path)
    try:
        detail = json.loads(f.read_text())["episodes_detail"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ValueError(f"{f}: not a `pirlnav eval` results.json ({e})") from None
    keys = [(e["scene_id"], e["episode_id"]) for e in detail]
    return ({k: float(e["success"]) for k, e in zip(keys, detail)},
            {k: e.get("category", "") for k, e in zip(keys, detail)})  # fmt: skip


def mean_ci(values: np.ndarray) -> tuple[float, float]:
    """Mean and 95% half-width over seeds (t with n − 1 degrees of freedom; NaN for one)."""
    v = np.asarray(values, np.float64)
    if len(v) < 2:
        return float(v.mean()), float("nan")
    return float(v.mean()), float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v)))


def mean_ci_or_none(values) -> tuple[float, float | None]:
    """`mean_ci` with None for the half-width of one seed (JSON null, not NaN)."""
    mean, half = mean_ci(values)
    return mean, (None if half != half else half)


def welch_ci(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """mean(b) − mean(a) and its 95% half-width (Welch's t); NaN with fewer than 2 in either."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    diff = float(b.mean() - a.mean())
    if len(a) < 2 or len(b) < 2:
        return diff, float("nan")
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se2 = va + vb
    if se2 == 0:
        return diff, 0.0
    df = se2**2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    return diff, float(stats.t.ppf(0.975, df) * np.sqrt(se2))


def paired(d: np.ndarray) -> dict:
    """Mean and 95% half-width (1.96 standard errors) of per-episode differences."""
    return {"mean": float(d.mean()), "ci95": float(1.96 * d.std(ddof=1) / np.sqrt(len(d)))}


def compare(arms: dict[str, list[str | Path]], gains: list[tuple[str, str]] = ()) -> dict:
    """Statistics of every arm and its paired difference against the first, and each gain
    (to, from): arm `to`'s per-episode success minus arm `from`'s, with each gain's paired
    difference against the first gain (module docstring).

    ValueError when the evaluations of the arms are not of the same episodes, or a gain names
    an arm that is not given."""
    if not arms or any(not evals for evals in arms.values()):
        raise ValueError("give at least one arm with at least one evaluation")
    for pair in gains:
        for name in pair:
            if name not in arms:
                raise ValueError(f"gain {pair[0]}={pair[1]}: no arm named {name!r}")
    out, keys, category, first = {}, None, {}, None
    episode_means = {}
    for name, evals in arms.items():
        rows = []
        for path in evals:
            succ, cat = episode_successes(path)
            if keys is None:
                keys, category = sorted(succ), cat
            if sorted(succ) != keys:
                raise ValueError(f"{results_file(path)}: not the same episodes as "
                                 f"{results_file(next(iter(arms.values()))[0])}")  # fmt: skip
            rows.append([succ[k] for k in keys])
        m = np.array(rows)  # seeds x episodes
        per_seed = m.mean(1)
        mean, half = mean_ci_or_none(per_seed)
        episode_mean = episode_means[name] = m.mean(0)
        cats = np.array([category[k] for k in keys])
        arm = {"evals": [str(results_file(p)) for p in evals], "seeds": len(evals),
               "success_per_seed": per_seed.tolist(), "success": mean,
               "success_ci95": half,  # one seed: None, no interval
               "per_category": {c: float(episode_mean[cats == c].mean())
                                for c in sorted(set(cats))}}  # fmt: skip
        if first is None:
            first, first_seeds = episode_mean, per_seed
        else:
            arm["paired_vs_first"] = paired(episode_mean - first)
            diff, half = welch_ci(first_seeds, per_seed)
            if half == half:
                arm["seeds_vs_first"] = {"mean": diff, "ci95": half}
        out[name] = arm
    result = {"episodes": len(keys), "arms": out}
    if gains:
        per_episode = [episode_means[to] - episode_means[frm] for to, frm in gains]
        result["gains"] = [{"to": to, "from": frm, **paired(g),
                            **({"vs_first": paired(g - per_episode[0])} if i else {})}
                           for i, ((to, frm), g) in enumerate(zip(gains, per_episode))]  # fmt: skip
    return result


def _points(d: dict | None) -> str:
    """A difference in points, "+m ± h"; blank when there is none."""
    return f"{100 * d['mean']:+.1f} ± {100 * d['ci95']:.1f}" if d else ""


def to_markdown(result: dict) -> str:
    """A table of the arms: seeds, success per seed, mean ± 95%, paired vs the first, and
    per-category success."""
    arms = result["arms"]
    names = list(arms)
    cats = sorted({c for a in arms.values() for c in a["per_category"]})
    pct = lambda x: "" if x != x else f"{100 * x:.1f}"  # noqa: E731 -- NaN: blank
    lines = [f"{result['episodes']} episodes; ± is the 95% interval over seeds (t); paired: "
             f"per-episode success (mean over seeds) minus `{names[0]}`'s; over seeds: the "
             "difference of the seed means (Welch's t), which also counts how runs vary with "
             "their seed.", "",
             "| arm | seeds | success per seed (%) | mean (%) | paired vs first (points) | "
             "over seeds vs first (points) | " + " | ".join(cats) + " |",
             "| --- | ---: | --- | ---: | ---: | ---: | " + " | ".join("---:" for _ in cats) + " |"]
    for name, a in arms.items():
        mean = pct(a["success"]) + (f" ± {pct(a['success_ci95'])}" if a["seeds"] > 1 else "")
        lines.append(f"| {name} | {a['seeds']} | "
                     + " / ".join(pct(s) for s in a["success_per_seed"])
                     + f" | {mean} | {_points(a.get('paired_vs_first'))} | "
                     + f"{_points(a.get('seeds_vs_first'))} | "
                     + " | ".join(pct(a["per_category"].get(c, float("nan"))) for c in cats)
                     + " |")  # fmt: skip
    if result.get("gains"):
        lines += ["", gains_markdown(result["gains"]).rstrip("\n")]
    return "\n".join(lines) + "\n"


def gains_markdown(gains: list[dict]) -> str:
    """The table of `compare`'s gains: each paired, and each against the first gain."""
    lines = ["Gains: per-episode success (mean over seeds) of one arm minus another's, paired; "
             f"vs first: the per-episode difference from `{gains[0]['to']}` − "
             f"`{gains[0]['from']}`'s gain.", "",
             "| gain | paired (points) | vs first (points) |", "| --- | ---: | ---: |"]
    lines += [f"| {g['to']} − {g['from']} | {_points(g)} | {_points(g.get('vs_first'))} |"
              for g in gains]  # fmt: skip
    return "\n".join(lines) + "\n"
