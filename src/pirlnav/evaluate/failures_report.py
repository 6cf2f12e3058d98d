"""`pirlnav failures EVAL_DIR ...`: failures.json per evaluation, failures.md, a bar chart and
one GIF per failure mode.

Each evaluation folder (written by `pirlnav eval`) must hold results.json and
trajectories.npz. failures.json goes beside them; the report (failures.md, failures.png,
gifs/) goes to the output folder, one bar group per evaluation.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from pirlnav.atomic import write_text_atomic
from pirlnav.evaluate.failures import (
    MODE_NAMES,
    MODES,
    EpisodeLabel,
    FailureConfig,
    label_failures,
    summarise_failures,
)
from pirlnav.evaluate.trajectory import FILE_NAME, Trajectories, load_trajectories
from pirlnav.layout import houses_dir
from pirlnav.sim.categories import GOAL_CATEGORIES

DISTANCE_BINS = (0.0, 2.0, 4.0, 6.0, 8.0, np.inf)
"""Start geodesic distance bins (m) of the breakdown."""


class EvalFolderError(ValueError):
    """An evaluation folder is missing or lacks what failure analysis reads."""


def load_eval(folder: str | os.PathLike) -> tuple[dict, Trajectories]:
    """results.json and trajectories.npz of an evaluation folder (EvalFolderError names the
    file and what is wrong)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise EvalFolderError(f"{folder}: no such evaluation folder")
    res_path = folder / "results.json"
    if not res_path.is_file():
        raise EvalFolderError(f"{res_path}: no such file (not a `pirlnav eval` folder)")
    try:
        results = json.loads(res_path.read_text())
        n = int(results["episodes"])
    except (ValueError, KeyError, TypeError) as err:
        raise EvalFolderError(f"{res_path}: not a readable results file ({err})") from None
    traj = load_trajectories(folder / FILE_NAME)
    if traj.num_episodes != n:
        raise EvalFolderError(
            f"{folder / FILE_NAME}: {traj.num_episodes} episodes, but results.json has {n}"
        )
    return results, traj


def _group(success: np.ndarray, labels: list[EpisodeLabel], members: np.ndarray) -> dict:
    """Episodes, success share and failure-mode counts of a subset of episodes."""
    idx = set(np.flatnonzero(members).tolist())
    modes = {m: sum(1 for lab in labels if lab.mode == m and lab.index in idx) for m in MODES}
    n = len(idx)
    return {
        "episodes": n,
        "success": float(success[members].mean()) if n else float("nan"),
        "failed": sum(modes.values()),
        "modes": modes,
    }


GOAL_STOREYS = ("on the start's storey", "on another storey")
"""Rows of the goal-storey breakdown: where the nearest goal (`goal_floor`) lies."""


def breakdowns(traj: Trajectories, labels: list[EpisodeLabel]) -> dict:
    """Success and failure modes per goal category, start distance bin, floor count and the
    storey of the nearest goal against the start's (the episodes that need the stairs)."""
    success = traj["success"] > 0
    cat = traj["goal_category"]
    d0 = traj["d0"]
    floors = traj["num_floors"]
    other = traj["goal_floor"] != traj["start_floor"]
    out = {"category": {}, "start_distance": {}, "floors": {}, "goal_storey": {}}
    for key, members in zip(GOAL_STOREYS, (~other, other)):
        if members.any():
            out["goal_storey"][key] = _group(success, labels, members)
    for c, name in enumerate(GOAL_CATEGORIES):
        if np.any(cat == c):
            out["category"][name] = _group(success, labels, cat == c)
    for lo, hi in zip(DISTANCE_BINS[:-1], DISTANCE_BINS[1:]):
        m = (d0 >= lo) & (d0 < hi)
        if m.any():
            key = f"{lo:g}-{hi:g} m" if np.isfinite(hi) else f">= {lo:g} m"
            out["start_distance"][key] = _group(success, labels, m)
    for f in np.unique(floors):
        key = "1 floor" if f == 1 else f"{f} floors"
        out["floors"][key] = _group(success, labels, floors == f)
    return out


def analyse(
    folder: str | os.PathLike, cfg: FailureConfig | None = None
) -> tuple[dict, Trajectories, list[EpisodeLabel]]:
    """failures.json's content for one evaluation folder, its trajectories and labels."""
    results, traj = load_eval(folder)
    labels = label_failures(traj, cfg)
    body = summarise_failures(traj, labels, cfg=cfg)
    body["agent"] = results.get("agent", "")
    body["breakdowns"] = breakdowns(traj, labels)
    body["decisive_steps"] = {lab.key: lab.step for lab in labels}
    return body, traj, labels


def plot_modes(groups: dict[str, dict[str, float]], out: Path, title: str = "") -> None:
    """Grouped horizontal bars of failure-mode shares (%), one group per evaluation, modes
    sorted by the first group's share, like the paper's failure-mode figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pirlnav.task.show import save_figure_atomic

    names = list(groups)
    modes = list(next(iter(groups.values())))
    modes.sort(key=lambda m: -groups[names[0]].get(m, 0.0))
    y = np.arange(len(modes))
    h = 0.8 / len(names)
    fig, ax = plt.subplots(figsize=(6.5, 0.5 + 0.42 * len(modes) * max(1, len(names) ** 0.5)))
    for k, name in enumerate(names):
        vals = [100 * groups[name].get(m, 0.0) for m in modes]
        pos = y - 0.4 + h * (k + 0.5)
        bars = ax.barh(pos, vals, height=h, label=name)
        for b, v in zip(bars, vals):
            ax.text(
                b.get_width() + 0.8,
                b.get_y() + b.get_height() / 2,
                f"{v:.0f}%",
                va="center",
                fontsize=7,
            )
    ax.set_yticks(y, [MODE_NAMES.get(m, m) for m in modes])
    ax.invert_yaxis()
    ax.set_xlabel("share of failed episodes (%)")
    top = max(100 * v for g in groups.values() for v in g.values()) if groups else 100
    ax.set_xlim(0, min(100, top + 12))
    ax.grid(axis="x", alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    save_figure_atomic(fig, out)
    plt.close(fig)


def episode_houses(traj: Trajectories, data_dir: str | os.PathLike, indices: list[int]) -> dict:
    """The houses of some episodes, from the house cache (generated again when absent)."""
    from pirlnav.sim.generate import load_or_generate
    from pirlnav.task.episodes import parse_scene, scene_name

    out = {}
    for i in indices:
        scene = str(traj["scene_id"][i])
        name = scene_name(scene)
        if name not in out:
            preset, seed, version = parse_scene(scene)
            out[name] = load_or_generate(houses_dir(data_dir), preset, seed, version=version)
    return out


def _table(rows: dict[str, dict], label: str) -> list[str]:
    """A Markdown breakdown table: episodes, success and mode counts per group."""
    head = (
        f"| {label} | episodes | success (%) | failed | "
        + " | ".join(MODE_NAMES[m] for m in MODES)
        + " |"
    )
    lines = [head, "| --- |" + " ---: |" * (3 + len(MODES))]
    for key, g in rows.items():
        lines.append(
            f"| {key} | {g['episodes']} | {100 * g['success']:.1f} | {g['failed']} | "
            + " | ".join(str(g["modes"][m]) for m in MODES)
            + " |"
        )
    return lines


def report_markdown(
    bodies: dict[str, dict], gifs: dict[str, dict[str, str]], chart: str = "failures.png"
) -> str:
    """failures.md: mode shares of each evaluation, the chart, breakdowns and a GIF per mode."""
    names = list(bodies)
    lines = [
        "# Failure modes",
        "",
        "Every failed episode labelled from the simulator's ground truth with the first "
        "mode whose test holds, in this order: "
        + ", ".join(MODE_NAMES[m] for m in MODES)
        + " (definitions and thresholds: "
        "docs/failures.md).",
        "",
        "| mode | " + " | ".join(names) + " |",
        "| --- |" + " ---: |" * len(names),
    ]
    lines.append(
        "| failed / episodes | "
        + " | ".join(f"{b['failed']} / {b['episodes']}" for b in bodies.values())
        + " |"
    )
    for m in MODES:
        lines.append(
            f"| {MODE_NAMES[m]} | "
            + " | ".join(
                f"{b['modes'][m]['count']} ({100 * b['modes'][m]['share']:.0f}%)"
                for b in bodies.values()
            )
            + " |"
        )
    lines += [
        "",
        f"![failure modes]({chart})",
        "",
        "Missing annotations and navmesh failures, 36% of the paper's failures, cannot "
        "happen here: goals and view points are computed from the same voxels the agent "
        "sees and walks in. Unreachable view points in these episodes: "
        + ", ".join(
            f"{n} {b['dataset_checks']['unreachable_view_points']} of "
            f"{b['dataset_checks']['view_points']}"
            for n, b in bodies.items()
        )
        + ".",
        "",
    ]
    stairs = {n: b["stairs"] for n, b in bodies.items() if "stairs" in b}
    if stairs:
        from pirlnav.evaluate.stairs import stairs_markdown

        lines += [
            "## Stairs",
            "",
            "Episodes whose nearest goal lies on another storey: how "
            "many approached the flight (came within 1.5 m of it on the start's storey), "
            "stepped onto it, reached the goal's storey, and were solved; and how far "
            "along the rise the attempts that never reached the other storey got.",
            "",
            *stairs_markdown(stairs),
            "",
        ]
    for n, b in bodies.items():
        lines += [f"## {n}", ""]
        if b["agent"]:
            lines += [f"Agent `{b['agent']}`.", ""]
        for key, label in (
            ("category", "goal"),
            ("start_distance", "start distance"),
            ("floors", "house"),
            ("goal_storey", "nearest goal"),
        ):
            lines += [*_table(b["breakdowns"][key], label), ""]
        flags: dict[str, int] = {}
        for e in b["per_episode"]:
            for f in e["flags"]:
                flags[f] = flags.get(f, 0) + 1
        if flags:
            lines += [
                "Secondary flags (failed episodes where the test also holds): "
                + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in sorted(flags.items()))
                + ".",
                "",
            ]
        for m, path in gifs.get(n, {}).items():
            lines += [
                f"**{MODE_NAMES[m]}** (the decisive step framed in red, the goal outlined "
                f"in green): ![{m}]({path})",
                "",
            ]
    return "\n".join(lines)


def failures_report(
    folders: list[str | os.PathLike],
    out: str | os.PathLike | None = None,
    data_dir: str | os.PathLike = "data",
    gifs: bool = True,
    cfg: FailureConfig | None = None,
    names: list[str] | None = None,
    houses: dict | None = None,
) -> dict[str, dict]:
    """Analyse evaluation folders: failures.json into each, failures.md, failures.png and one
    GIF per mode (houses from `houses` by name, else DATA/houses) into `out` (default: the
    folder itself when one is given). Returns the failures.json bodies by name."""
    from pirlnav.evaluate.run import write_videos

    if not folders:
        raise EvalFolderError("no evaluation folder given")
    folders = [Path(f) for f in folders]
    from pirlnav.evaluate.stairs import stair_episodes, summarise_stairs

    analysed = [analyse(f, cfg) for f in folders]  # every folder checked before writing
    out = Path(out) if out else (folders[0] if len(folders) == 1 else Path("failures"))
    names = names or _names(folders)
    bodies, gif_paths = {}, {}
    for name, folder, (body, traj, labels) in zip(names, folders, analysed):
        cross = np.flatnonzero(traj["goal_floor"] != traj["start_floor"]).tolist()
        if cross:  # what the agent did on the stairs (evaluate/stairs.py)
            hs = houses or episode_houses(traj, data_dir, cross)
            body["stairs"] = summarise_stairs(stair_episodes(traj, hs))
        write_text_atomic(folder / "failures.json", json.dumps(body, indent=1))
        bodies[name] = body
        if not gifs:
            continue
        first = {}
        for lab in labels:
            first.setdefault(lab.mode, lab)
        idx = [lab.index for lab in first.values()]
        hs = houses or episode_houses(traj, data_dir, idx)
        written = write_videos(traj, list(first.values()), idx, hs, out / "gifs" / name, name)
        gif_paths[name] = {m: p.relative_to(out).as_posix() for m, p in zip(first, written)}
    plot_modes(
        {
            f"{n} ({b['failed']} failed)": {m: b["modes"][m]["share"] for m in MODES}
            for n, b in bodies.items()
        },
        out / "failures.png",
        "failure modes of failed episodes",
    )
    write_text_atomic(out / "failures.md", report_markdown(bodies, gif_paths))
    return bodies


def _names(folders: list[Path]) -> list[str]:
    """Distinct short names of evaluation folders (their last path parts)."""
    for depth in range(1, 4):
        names = ["/".join(f.resolve().parts[-depth:]) for f in folders]
        if len(set(names)) == len(names):
            return names
    return [str(f) for f in folders]
