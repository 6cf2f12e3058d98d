"""The HD demo dataset, rebuilt from the journal's ended attempts with the SP / FE writers.

`data/demos/hd/<preset>/<split>` gets the same files as `pirlnav demos` makes (one
`content/<house>.json.gz` shard per house, index.npz, goals, meta.json; experts/demos.py), so
`pirlnav demos stats`, `show` and `bc` read it unchanged. Every ended attempt is kept, found
or not, with its success and step count (`keep_failed` is true in meta.json); `attempted`
counts them, so meta's success rate is the people's.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pirlnav.experts.demos import Demo, Shard, shard_paths, write_index, write_shard
from pirlnav.task.dataset import EpisodeDataset, goal_key
from pirlnav.task.episodes import parse_scene_id
from pirlnav.teleop.journal import Attempt


class Recorder:
    """Writes the demos of ended attempts into one HD dataset folder (atomically, per house)."""

    def __init__(
        self, folder: str | os.PathLike, split: str, episodes: EpisodeDataset, extra: dict
    ):
        self.folder, self.split, self.extra = Path(folder), split, extra
        self.episodes = episodes
        self.by_key = {(e.scene_id, e.episode_id): e for e in episodes.episodes}
        self.shards: dict[str, Shard] = {}
        self.pending: set[str] = set()
        """Houses whose last write failed."""

    def demo(self, att: Attempt) -> Demo:
        """The demo of an ended attempt."""
        ep = self.by_key[att.key]
        pos, yaw = att.poses(ep.start_position, ep.start_yaw)
        return Demo(ep, np.asarray(att.actions, np.uint8), pos, yaw, att.success)

    def write(self, attempts: list[Attempt], scenes: set[str] | None = None) -> None:
        """Rewrite the shards of `scenes` (default: every house with an ended attempt) and of
        any house a failed write left behind, from the ended attempts, then the index;
        nothing is written while no attempt has ended. OSError if a write fails (the house
        is written again next time)."""
        ended = [a for a in attempts if a.status == "ended"]
        todo = set(scenes if scenes is not None else {a.scene_id for a in ended})
        self.pending |= todo
        for scene in sorted(self.pending):
            mine = [a for a in ended if a.scene_id == scene]
            if not mine:
                continue
            demos = [self.demo(a) for a in mine]
            goals = {
                goal_key(scene, d.episode.object_category): self.episodes.goals_of(d.episode)
                for d in demos
            }
            _, seed = parse_scene_id(scene)
            shard = Shard(os.path.basename(scene), seed, demos, goals, len(mine))
            write_shard(self.folder, shard)
            self.shards[scene] = shard
        if self.shards:
            shards = sorted(self.shards.values(), key=lambda s: s.seed)
            write_index(self.folder, self.split, "hd", shards, self.extra)
        self.pending = set()

    def rebuild(self, attempts: list[Attempt]) -> None:
        """Write every house's shard from the journal, and remove the shards (and, with none
        left, the index) of houses the journal no longer records: the dataset is the journal's
        after a crash between an `end` line and its dataset write, or a journal repair."""
        self.write(attempts)
        keep = {f"{shard.scene}.json.gz" for shard in self.shards.values()}
        for path in shard_paths(self.folder):
            if path.name not in keep:
                path.unlink()
        if not self.shards:
            for name in ("index.npz", "meta.json"):
                (self.folder / name).unlink(missing_ok=True)
