"""Compare arms of evaluations: each arm one or more seeds evaluated on the same episodes.

Every interval is 95% and respects the houses (evaluate/intervals.py): episodes of one house
are a cluster, not independent draws. For each arm: success per seed, their mean with an
interval over seeds (Student's t, seeds − 1 degrees of freedom), one over houses (the
per-episode success averaged over the seeds, clustered by house) and the two together (added
in quadrature: what another machine's seeds on another draw of houses would see), and
per-category success (mean over seeds). Against the first arm: the paired difference over the
same episodes, each episode's success first averaged over the arm's seeds, clustered by house,
which removes the episodes' own difficulty and the splits' category mix (docs/agent-v1.md). It
does not see how much a whole run varies with its seed (a seed that is better everywhere
shifts every episode alike), so when both arms have two or more seeds there is also the
difference of the seed means with Welch's interval (t, Welch–Satterthwaite degrees of
freedom) and both together: the test for "is this recipe better", where the paired one tests
"are these policies different on these episodes". Each difference also states the smallest
difference it could detect (80% power at 5%), so "inside the noise" has a number, and the
over-seeds difference the seeds per arm it would need (`intervals.seeds_to_detect`: the two
arms' pooled seed spread, the houses' part held fixed) to be found, were it the true one.

Gains (`gains`, `pirlnav compare --gain RL=BC`): an arm's per-episode success minus another
arm's, its starting point's (BC → RL minus its own BC), paired and clustered by house; and,
against the first gain, the per-episode difference of the two gains, which is how "RL gains
less from a stronger BC" is tested (a difference in differences, paired).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy import stats

from pirlnav.evaluate.intervals import (
    clustered_se,
    combined,
    detectable,
    json_safe,
    pooled_sd,
    seeds_to_detect,
    t_critical,
)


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
    return (
        {k: float(e["success"]) for k, e in zip(keys, detail)},
        {k: e.get("category", "") for k, e in zip(keys, detail)},
    )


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


def paired(d: np.ndarray, houses: np.ndarray) -> dict:
    """Mean, 95% half-width clustered by house, standard error, and the smallest detectable
    difference (80% power at 5%) of per-episode differences `d` in `houses`."""
    mean, se, groups = clustered_se(d, houses)
    return {
        "mean": mean,
        "ci95": t_critical(groups - 1) * se,
        "se": se,
        "houses": groups,
        "detectable": detectable(se, groups - 1),
    }


def welch_se(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(standard error, Welch–Satterthwaite degrees of freedom) of mean(b) − mean(a)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se2 = va + vb
    if se2 == 0:
        return 0.0, float("inf")
    return float(np.sqrt(se2)), float(se2**2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1)))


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
    episode_means, houses = {}, None
    for name, evals in arms.items():
        rows = []
        for path in evals:
            succ, cat = episode_successes(path)
            if keys is None:
                keys, category = sorted(succ), cat
                houses = np.array([k[0] for k in keys])
            if sorted(succ) != keys:
                raise ValueError(
                    f"{results_file(path)}: not the same episodes as "
                    f"{results_file(next(iter(arms.values()))[0])}"
                )
            rows.append([succ[k] for k in keys])
        m = np.array(rows)  # seeds x episodes
        per_seed = m.mean(1)
        mean, half = mean_ci_or_none(per_seed)
        episode_mean = episode_means[name] = m.mean(0)
        _, se_h, groups = clustered_se(episode_mean, houses)
        half_h = t_critical(groups - 1) * se_h
        cats = np.array([category[k] for k in keys])
        arm = {
            "evals": [str(results_file(p)) for p in evals],
            "seeds": len(evals),
            "success_per_seed": per_seed.tolist(),
            "success": mean,
            "success_ci95": half,  # one seed: None, no interval
            "success_ci95_houses": half_h,
            "success_ci95_total": combined(half if half is not None else float("nan"), half_h),
            "per_category": {c: float(episode_mean[cats == c].mean()) for c in sorted(set(cats))},
        }
        if first is None:
            first, first_seeds = episode_mean, per_seed
        else:
            p = arm["paired_vs_first"] = paired(episode_mean - first, houses)
            diff, half = welch_ci(first_seeds, per_seed)
            if half == half:
                arm["seeds_vs_first"] = {"mean": diff, "ci95": half}
                se_w, df_w = welch_se(first_seeds, per_seed)
                se = float(np.hypot(p["se"], se_w))
                sd, _ = pooled_sd(first_seeds, per_seed)
                arm["total_vs_first"] = {
                    "mean": diff,
                    "ci95": combined(p["ci95"], half),
                    "detectable": detectable(se, min(groups - 1, df_w)),
                    "seed_sd": sd,
                    # seeds per arm that would find this difference, were it the true one
                    "seeds_needed": seeds_to_detect(diff, sd, p["se"], groups - 1),
                }
        out[name] = arm
    result = {"episodes": len(keys), "houses": int(len(set(houses))), "arms": out}
    if gains:
        per_episode = [episode_means[to] - episode_means[frm] for to, frm in gains]
        result["gains"] = [
            {
                "to": to,
                "from": frm,
                **paired(g, houses),
                **({"vs_first": paired(g - per_episode[0], houses)} if i else {}),
            }
            for i, ((to, frm), g) in enumerate(zip(gains, per_episode))
        ]
    return json_safe(result)


def finding(d: dict | None) -> str:
    """What a difference (`total_vs_first` or `paired_vs_first`) says of a claim that it is
    positive: "holds" when its 95% interval lies above zero, "does not hold" when below,
    else "smaller than X points" with X its detectable size (the comparison's resolution);
    blank without an interval."""
    if not d or d.get("ci95") is None:
        return ""
    if d["mean"] - d["ci95"] > 0:
        return "holds"
    if d["mean"] + d["ci95"] < 0:
        return "does not hold"
    return f"smaller than {100 * d['detectable']:.1f} points" if d.get("detectable") else ""


def points_text(d: dict | None) -> str:
    """A difference in points, "+m ± h" ("+m" when its interval is unknown); blank when there
    is none."""
    if not d:
        return ""
    return f"{100 * d['mean']:+.1f}" + (
        f" ± {100 * d['ci95']:.1f}" if d.get("ci95") is not None else ""
    )


def detectable_text(d: dict | None) -> str:
    """A difference's smallest detectable size in points; blank when there is none."""
    return f"{100 * d['detectable']:.1f}" if d and d.get("detectable") is not None else ""


def _seeds_needed(d: dict | None) -> str:
    """Seeds per arm an over-seeds difference needs; "> 100" when more; blank with no test."""
    if not d:
        return ""
    return "> 100" if d.get("seeds_needed") is None else str(d["seeds_needed"])


def to_markdown(result: dict) -> str:
    """A table of the arms: seeds, success per seed, mean ± 95% (over seeds and houses),
    paired vs the first (clustered by house) with the smallest difference it detects, over
    seeds vs the first, and per-category success."""
    arms = result["arms"]
    names = list(arms)
    cats = sorted({c for a in arms.values() for c in a["per_category"]})
    pct = lambda x: "" if x is None or x != x else f"{100 * x:.1f}"  # noqa: E731 -- NaN: blank
    lines = [
        f"{result['episodes']} episodes in {result.get('houses', '?')} houses; every ± "
        "is a 95% interval that counts the houses (episodes of a house are one cluster: "
        "cluster-robust SE, t with houses − 1 df). mean: over seeds and houses together; "
        f"paired: per-episode success (mean over seeds) minus `{names[0]}`'s, clustered "
        "by house; detectable: the smallest true difference that comparison finds with "
        "80% power at 5%; over seeds: the difference of the seed means (Welch's t) and "
        "its interval with the paired one's added, which also counts how runs vary with "
        "their seed; seeds needed: seeds per arm at which that test finds this difference "
        "with 80% power, were it the true one (the arms' pooled seed spread; > 100: more).",
        "",
        "| arm | seeds | success per seed (%) | mean (%) | paired vs first (points) | "
        "detectable (points) | over seeds and houses vs first (points) | "
        "detectable (points) | seeds needed | " + " | ".join(cats) + " |",
        "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | "
        + " | ".join("---:" for _ in cats)
        + " |",
    ]
    for name, a in arms.items():
        total = a.get("success_ci95_total", a.get("success_ci95"))
        mean = pct(a["success"]) + (f" ± {pct(total)}" if total is not None else "")
        lines.append(
            f"| {name} | {a['seeds']} | "
            + " / ".join(pct(s) for s in a["success_per_seed"])
            + f" | {mean} | {points_text(a.get('paired_vs_first'))} | "
            + f"{detectable_text(a.get('paired_vs_first'))} | "
            + f"{points_text(a.get('total_vs_first'))} | "
            + f"{detectable_text(a.get('total_vs_first'))} | "
            + f"{_seeds_needed(a.get('total_vs_first'))} | "
            + " | ".join(pct(a["per_category"].get(c, float("nan"))) for c in cats)
            + " |"
        )
    if result.get("gains"):
        lines += ["", gains_markdown(result["gains"]).rstrip("\n")]
    return "\n".join(lines) + "\n"


def gains_markdown(gains: list[dict]) -> str:
    """The table of `compare`'s gains: each paired, and each against the first gain."""
    lines = [
        "Gains: per-episode success (mean over seeds) of one arm minus another's, paired "
        f"and clustered by house; vs first: the per-episode difference from "
        f"`{gains[0]['to']}` − `{gains[0]['from']}`'s gain.",
        "",
        "| gain | paired (points) | vs first (points) | detectable (points) |",
        "| --- | ---: | ---: | ---: |",
    ]
    lines += [
        f"| {g['to']} − {g['from']} | {points_text(g)} | {points_text(g.get('vs_first'))} | "
        f"{detectable_text(g.get('vs_first') or g)} |"
        for g in gains
    ]
    return "\n".join(lines) + "\n"
