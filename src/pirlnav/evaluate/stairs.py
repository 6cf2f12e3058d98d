"""What agents do on the stairs: for each episode whose nearest goal is on another storey, did
the agent approach the flight, step onto it, how far up (or down) it got, and did it reach the
goal's storey (docs/benchmark.md, "Stairs"). From an evaluation's trajectories and the houses.

`stairs_probe` looks inside the policy instead: along expert demos that change storey,
replayed with teacher forcing, its action distribution and its critic's value before, on and
after the flight.
"""

from __future__ import annotations

import numpy as np

from pirlnav.evaluate.trajectory import Trajectories
from pirlnav.sim.categories import CATEGORY_ID
from pirlnav.sim.house import House
from pirlnav.task.episodes import scene_name

APPROACH = 1.5
"""An agent approached the flight when it came within this horizontal distance (m) of the
flight's footprint on its start storey."""
FRACTION_BINS = (0.0, 0.25, 0.5, 0.75, 1.0)
"""Bins of how much of the rise a failed attempt covered."""


def flight_box(house: House) -> np.ndarray | None:
    """World [xmin, ymin, zmin, xmax, ymax, zmax] of a house's flight of stairs (None: none)."""
    ids = np.flatnonzero(house.instance_category == CATEGORY_ID["stairs"])
    return house.instance_bbox[ids[0]].astype(np.float64) if len(ids) else None


def flight_geometry(box: np.ndarray, pos: np.ndarray, y0: float, y1: float):
    """For poses pos (T, 3) going from the walking plane y0 towards y1: (horizontal gap (m) to
    the flight's footprint, on the flight between the storeys, share of the rise covered)."""
    gap = np.hypot(
        np.maximum(np.maximum(box[0] - pos[:, 0], pos[:, 0] - box[3]), 0.0),
        np.maximum(np.maximum(box[2] - pos[:, 2], pos[:, 2] - box[5]), 0.0),
    )
    lo, hi = min(y0, y1), max(y0, y1)
    on_flight = (gap <= 0.0) & (pos[:, 1] > lo + 0.05) & (pos[:, 1] < hi - 0.05)
    return gap, on_flight, np.clip((pos[:, 1] - y0) / (y1 - y0), 0.0, 1.0)


def stair_episodes(traj: Trajectories, houses: dict[str, House]) -> list[dict]:
    """One record per episode whose nearest goal lies on another storey than its start:
    approached, attempted (stood on a tread between the storeys), fraction of the rise
    covered towards the goal's storey (its largest), reached (stood on the goal's storey),
    success, and steps spent on the flight."""
    out = []
    other = np.flatnonzero(traj["goal_floor"] != traj["start_floor"])
    for i in other:
        house = houses[scene_name(str(traj["scene_id"][i]))]
        box = flight_box(house)
        if box is None:
            continue
        pos = traj["position"][traj.rows(i)].astype(np.float64)
        floor = traj["floor"][traj.rows(i)]
        start, goal = int(traj["start_floor"][i]), int(traj["goal_floor"][i])
        y0, y1 = house.floor_height(start), house.floor_height(goal)
        gap, on_flight, covered = flight_geometry(box, pos, y0, y1)
        out.append(
            {
                "index": int(i),
                "direction": "up" if y1 > y0 else "down",
                "approached": bool(np.any((gap <= APPROACH) & (floor == start))),
                "attempted": bool(on_flight.any()),
                "fraction": float(covered.max()),
                "reached": bool(np.any(floor == goal)),
                "success": bool(traj["success"][i] > 0),
                "steps_on_flight": int(on_flight.sum()),
            }
        )
    return out


def summarise_stairs(records: list[dict]) -> dict:
    """Shares over the cross-storey episodes (all, and per direction): approached, attempted,
    reached the goal's storey, solved; and where failed attempts stopped (FRACTION_BINS)."""

    def group(rs: list[dict]) -> dict:
        n = len(rs)
        share = lambda k: sum(r[k] for r in rs) / n if n else float("nan")  # noqa: E731
        stopped = [r["fraction"] for r in rs if r["attempted"] and not r["reached"]]
        hist = np.histogram(stopped, bins=FRACTION_BINS)[0].tolist() if stopped else [0] * 4
        return {
            "episodes": n,
            "approached": share("approached"),
            "attempted": share("attempted"),
            "reached": share("reached"),
            "success": share("success"),
            "failed_attempts": len(stopped),
            "failed_attempt_fraction_median": float(np.median(stopped)) if stopped else None,
            "failed_attempts_by_fraction": hist,
            "steps_on_flight_median": float(
                np.median([r["steps_on_flight"] for r in rs if r["attempted"]] or [0])
            ),
        }

    return {
        "all": group(records),
        "up": group([r for r in records if r["direction"] == "up"]),
        "down": group([r for r in records if r["direction"] == "down"]),
    }


def stairs_markdown(summaries: dict[str, dict]) -> list[str]:
    """Lines of a table: per evaluation and direction, the stairs shares."""
    pct = lambda x: "—" if x is None or x != x else f"{100 * x:.0f}%"  # noqa: E731
    bins = ", ".join(
        f"{100 * a:.0f}-{100 * b:.0f}%" for a, b in zip(FRACTION_BINS[:-1], FRACTION_BINS[1:])
    )
    lines = [
        "| evaluation | direction | episodes | approached the flight | stepped on it | "
        "reached the goal's storey | solved | failed attempts, by share of the rise "
        f"covered ({bins}) |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for name, s in summaries.items():
        for key in ("up", "down", "all"):
            g = s[key]
            if not g["episodes"]:
                continue
            lines.append(
                f"| {name} | {key} | {g['episodes']} | {pct(g['approached'])} | "
                f"{pct(g['attempted'])} | {pct(g['reached'])} | {pct(g['success'])} | "
                + " / ".join(str(c) for c in g["failed_attempts_by_fraction"])
                + " |"
            )
    return lines


PROBE_PHASES = ("start storey", "near the flight", "on the flight", "goal storey")
"""Where a demo step is: on the start storey (farther than APPROACH from the flight, then
within it), on the flight, on the goal's storey."""


def demo_phases(demos, houses: dict[str, House]) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """For each successful demo that changes storey (its house has a flight): (phase index
    into PROBE_PHASES, share of the rise covered) of each of its steps' poses."""
    out = {}
    for i, ep in enumerate(demos.episodes.episodes):
        if not demos.success[i]:
            continue
        house = houses[scene_name(ep.scene_id)]
        box = flight_box(house)
        pos = demos.poses_of(i)[0].astype(np.float64)
        start, goal = house.storey_at(pos[0, 1]), house.storey_at(pos[-1, 1])
        if box is None or start == goal:
            continue
        pos = pos[:-1]  # the pose each action was taken from
        gap, on_flight, covered = flight_geometry(
            box, pos, house.floor_height(start), house.floor_height(goal)
        )
        storey = house.storeys_at(pos[:, 1])
        phase = np.where(gap <= APPROACH, 1, 0)
        phase = np.where(on_flight, 2, np.where(storey == goal, 3, phase))
        out[i] = (phase, covered)
    return out


def stairs_probe(policy, demos, houses: list[House], num_envs: int = 16) -> dict:
    """Replay the demos that change storey with teacher forcing (learn.diagnose) and report,
    per phase (PROBE_PHASES): steps, agreement with the expert, the policy's mean probability
    of the expert's action, its mean action distribution, the expert's, the critic's mean
    value, and the mean steps left in the demo (what the value should discount); and on the
    flight, the value and P(MOVE_FORWARD) by share of the rise covered."""
    from pirlnav.learn.diagnose import NUM_POLICY_ACTIONS, teacher_forced
    from pirlnav.sim.agent import ACTION_NAMES, MOVE_FORWARD

    by_name = {h.name: h for h in houses}
    phases = demo_phases(demos, by_name)
    keep = sorted(phases)
    if not keep:
        raise ValueError(
            "no successful demo changes storey: give demos of M houses, e.g. "
            "`pirlnav demos --house-preset M --split val`"
        )
    sub = demos.subset(keep)
    lengths = np.diff(sub.offsets)
    # Each step's phase and share of the rise, flat in the subset's order (row offset + step).
    phase_of = np.concatenate([phases[i][0] for i in keep])
    covered_of = np.concatenate([phases[i][1] for i in keep])
    k = len(PROBE_PHASES)
    bins = len(FRACTION_BINS) - 1
    steps, hits, p_exp, value, left = (np.zeros(k) for _ in range(5))
    dist = np.zeros((k, NUM_POLICY_ACTIONS))
    expert = np.zeros((k, NUM_POLICY_ACTIONS))
    climb_n, climb_v, climb_fwd = np.zeros(bins), np.zeros(bins), np.zeros(bins)
    for f in teacher_forced(policy, sub, houses, num_envs):
        row = sub.offsets[f.demo] + f.step
        phase, covered, p = phase_of[row], covered_of[row], f.probabilities
        rows = np.arange(len(phase))
        np.add.at(steps, phase, 1)
        np.add.at(hits, phase, p.argmax(-1) == f.expert)
        np.add.at(p_exp, phase, p[rows, f.expert])
        np.add.at(value, phase, f.value)
        np.add.at(left, phase, lengths[f.demo] - f.step)
        np.add.at(dist, phase, p)
        np.add.at(expert, (phase, f.expert), 1)
        on = phase == 2
        b = np.minimum(np.digitize(covered[on], FRACTION_BINS) - 1, bins - 1)
        np.add.at(climb_n, b, 1)
        np.add.at(climb_v, b, f.value[on])
        np.add.at(climb_fwd, b, p[on, MOVE_FORWARD])
    n = np.maximum(steps, 1)
    dist /= n[:, None]
    expert /= n[:, None]
    return {
        "demos": len(keep),
        "phases": {
            name: {
                "steps": int(steps[j]),
                "agreement": float(hits[j] / n[j]),
                "p_expert_action": float(p_exp[j] / n[j]),
                "value": float(value[j] / n[j]),
                "steps_left": float(left[j] / n[j]),
                "policy": dict(zip(ACTION_NAMES, dist[j].round(4).tolist())),
                "expert": dict(zip(ACTION_NAMES, expert[j].round(4).tolist())),
            }
            for j, name in enumerate(PROBE_PHASES)
        },
        "climb": [
            {
                "from": FRACTION_BINS[j],
                "to": FRACTION_BINS[j + 1],
                "steps": int(climb_n[j]),
                "value": float(climb_v[j] / max(climb_n[j], 1)),
                "p_forward": float(climb_fwd[j] / max(climb_n[j], 1)),
            }
            for j in range(bins)
        ],
    }
