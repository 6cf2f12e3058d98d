"""What a demo step shows the learner: rendered by replaying the demo, or read from a frame cache.

BC trains on many passes over the same demos (the quickstart's 3M samples are about 20 passes
over 1,500 demos), and replay renders every frame again on every pass. The frame cache renders
each demo step once, keeps what a batch reads of it (the policy's observations, and the
semantic and distance targets when BC uses them) in memory-mapped .npy files, and
`CachedReplayer` then walks the demos exactly as `DemoReplayer` does (the same episode queue,
`task.env.EpisodeQueue`, so the same demos in the same envs at the same steps) reading frames
instead of rendering them. Frames are bit-identical to replayed ones
(tests/learn/test_demo_frames.py), so a BC run is the same with or without the cache.

A cache lives in DATA/frames/DIGEST/, shared by every run (and seed) on the same demos. Its key
(key.json) is what made its frames: the demos' content, the simulator's settings, the keys
kept, and a digest of the simulator's and task's source code, so a change to the renderer makes
a new cache instead of reading a stale one. Written into a temporary folder and renamed when
complete; a cache that would not fit on the disk is not built (BC replays, and says so).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path

import numpy as np

from pirlnav.config import EnvConfig, SimConfig
from pirlnav.experts.demos import DemoDataset
from pirlnav.experts.replay import DemoCursor, DemoReplayer
from pirlnav.learn.semantic_aux import object_pixel_counts, semantic_targets
from pirlnav.sim.house import House
from pirlnav.task.env import EpisodeQueue

BUILD_ENVS = 32
"""Envs rendering together while a cache is built (any number gives the same frames)."""
DISK_MARGIN = 1 << 30
"""Free disk space a cache leaves (bytes): one that would leave less is not built."""
CODE_PACKAGES = ("sim", "task")
"""The subpackages whose source makes the frames (renderer, motion, sensors, goals)."""


def observed(
    env,
    obs: Mapping[str, np.ndarray],
    semantic: bool,
    keys: tuple[str, ...],
    distance: bool = False,
) -> dict[str, np.ndarray]:
    """What a batch keeps of one step's observations: `keys` (the policy's), with `semantic`
    the frames' `semantic_targets` (from the env's instance-to-category tables), and with
    `distance` the `distance_targets`: each env's geodesic distance (m) to the goal from the
    pose it observes from."""
    out = {k: obs[k] for k in keys}
    if distance:
        out["distance_targets"] = env.distance.astype(np.float32)
    if semantic:
        sem = obs["semantic"]
        out["semantic_targets"] = semantic_targets(object_pixel_counts(env, sem), sem[0].size)
    return out


def frame_names(keys: tuple[str, ...], semantic: bool, distance: bool) -> tuple[str, ...]:
    """The arrays a frame holds: the observation keys, then the targets asked for."""
    return (*keys, *("semantic_targets",) * semantic, *("distance_targets",) * distance)


def demo_frame(replayer, keys: tuple[str, ...], semantic: bool, distance: bool) -> dict:
    """The current frame of every env of a replayer: read from its cache (CachedReplayer) or
    from what its env rendered (DemoReplayer)."""
    if isinstance(replayer, CachedReplayer):
        return replayer.frame(frame_names(keys, semantic, distance))
    return observed(replayer.env, replayer.obs, semantic, keys, distance)


# -- the key ------------------------------------------------------------------------------


def code_digest() -> str:
    """SHA-256 of the source of the subpackages that make frames (CODE_PACKAGES)."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for pkg in CODE_PACKAGES:
        for path in sorted((root / pkg).glob("*.py")):
            h.update(path.name.encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def demos_digest(demos: DemoDataset) -> str:
    """SHA-256 of what replaying the demos depends on: their actions and recorded poses, and
    each episode's scene, start, heading, goal category and goals."""
    h = hashlib.sha256()
    for a in (demos.actions, demos.offsets, demos.positions, demos.yaws):
        h.update(np.ascontiguousarray(a).tobytes())
    eps = demos.episodes
    episodes = [
        [e.scene_id, [float(x) for x in e.start_position], float(e.start_yaw), e.object_category]
        for e in eps.episodes
    ]
    h.update(json.dumps(episodes).encode())
    for e in {(e.scene_id, e.object_category): e for e in eps.episodes}.values():
        for g in eps.goals_of(e):
            for a in (g.position, g.view_points):
                h.update(np.ascontiguousarray(a, np.float64).tobytes())
    return h.hexdigest()


def frames_key(demos: DemoDataset, sim: SimConfig, names: tuple[str, ...]) -> dict:
    """What a cache's frames are made from (its key.json)."""
    return {
        "demos": demos_digest(demos),
        "frames": int(demos.offsets[-1]),
        "sim": asdict(sim),
        "arrays": list(names),
        "code": code_digest(),
    }


def key_digest(key: dict) -> str:
    """The cache folder's name: the first 16 hex digits of the key's SHA-256."""
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


# -- the cache ----------------------------------------------------------------------------


class FrameCache:
    """A finished cache: one memory-mapped array per name, (total demo steps, ...), the frame
    of demo i's step s at row offsets[i] + s."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        self.key = json.loads((self.folder / "key.json").read_text())
        self.arrays = {
            n: np.load(self.folder / f"{n}.npy", mmap_mode="r") for n in self.key["arrays"]
        }

    @property
    def nbytes(self) -> int:
        """Bytes of all its arrays (what wants to stay in the page cache while BC reads it)."""
        return sum(a.nbytes for a in self.arrays.values())

    def read(self, rows: np.ndarray, names: tuple[str, ...]) -> dict[str, np.ndarray]:
        """The frames at `rows` (N,), as arrays of their own (N, ...)."""
        return {n: np.asarray(self.arrays[n][rows]) for n in names}


def _sample_frame(
    demos: DemoDataset,
    houses: list[House],
    sim: SimConfig,
    keys: tuple[str, ...],
    semantic: bool,
    distance: bool,
) -> dict:
    rep = DemoReplayer(demos.subset([0]), houses, EnvConfig(sim=sim, num_envs=1))
    return demo_frame(rep, keys, semantic, distance)


def cache_bytes(frame: Mapping[str, np.ndarray], total: int) -> int:
    """Bytes of a cache of `total` frames like `frame` (one env's arrays, leading axis 1)."""
    return total * sum(a[0].nbytes for a in frame.values())


def build_frame_cache(
    demos: DemoDataset,
    houses: list[House],
    sim: SimConfig,
    keys: tuple[str, ...],
    semantic: bool,
    distance: bool,
    folder: Path,
    key: dict,
    progress: bool = True,
) -> FrameCache:
    """Render every step of every demo once into `folder` (made complete or not at all);
    `key`: its `frames_key`, written as key.json."""
    from tqdm import tqdm

    names = frame_names(keys, semantic, distance)
    total = int(demos.offsets[-1])
    folder = Path(folder)
    tmp = folder.with_name(f".{folder.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        rep = DemoReplayer(demos, houses, EnvConfig(sim=sim, num_envs=min(BUILD_ENVS, len(demos))))
        first = demo_frame(rep, keys, semantic, distance)
        out = {
            n: np.lib.format.open_memmap(
                tmp / f"{n}.npy",
                mode="w+",
                dtype=first[n].dtype,
                shape=(total, *first[n].shape[1:]),
            )
            for n in names
        }
        filled = np.zeros(total, bool)
        bar = tqdm(
            total=total,
            unit="frame",
            unit_scale=True,
            desc="frame cache",
            dynamic_ncols=True,
            disable=None if progress else True,
        )
        frame = first
        while True:
            rows = demos.offsets[rep.episode_index] + rep.step_in_demo
            new = ~filled[rows]
            for n in names:
                out[n][rows[new]] = frame[n][new]
            filled[rows[new]] = True
            bar.update(int(np.unique(rows[new]).size))
            if filled.all():
                break
            rep.step()
            frame = demo_frame(rep, keys, semantic, distance)
        bar.close()
        for a in out.values():
            a.flush()
        del out
        (tmp / "key.json").write_text(json.dumps(key, indent=1))
        try:
            tmp.rename(folder)
        except OSError:  # another run finished the same cache first: keep that one
            if not (folder / "key.json").is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return FrameCache(folder)


def frame_cache(
    demos: DemoDataset,
    houses: list[House],
    sim: SimConfig,
    keys: tuple[str, ...],
    semantic: bool,
    distance: bool,
    root: str | os.PathLike,
    out=None,
    progress: bool = True,
) -> FrameCache | None:
    """The cache of these demos' frames under `root`: opened when made already, built when not;
    None (with one line on `out` saying why) when it would not fit on the disk."""
    out = out or sys.stdout
    names = frame_names(keys, semantic, distance)
    key = frames_key(demos, sim, names)  # hashes every demo and the source: made once here
    folder = Path(root) / key_digest(key)
    if (folder / "key.json").is_file():
        return FrameCache(folder)
    need = cache_bytes(
        _sample_frame(demos, houses, sim, keys, semantic, distance), int(demos.offsets[-1])
    )
    Path(root).mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(root).free
    if need + DISK_MARGIN > free:
        print(
            f"frame cache: {need / 2**30:.1f} GiB would not fit in {root} "
            f"({free / 2**30:.1f} GiB free); BC replays the demos instead",
            file=out,
        )
        return None
    print(
        f"frame cache: rendering {int(demos.offsets[-1]):,} demo frames once into {folder} "
        f"({need / 2**30:.2f} GiB)",
        file=out,
    )
    t0 = time.perf_counter()
    cache = build_frame_cache(demos, houses, sim, keys, semantic, distance, folder, key, progress)
    print(f"frame cache: made in {time.perf_counter() - t0:.0f} s", file=out)
    return cache


class CachedReplayer(DemoCursor):
    """N envs walking through demos as `DemoReplayer` does (same episode queue, same order),
    reading each step's frame from a FrameCache instead of rendering it."""

    def __init__(
        self,
        demos: DemoDataset,
        cache: FrameCache,
        num_envs: int,
        seed: int | None,
        shuffle: bool = False,
    ):
        if cache.key["frames"] != int(demos.offsets[-1]):
            raise ValueError(f"{cache.folder}: a cache of other demos")
        self.demos, self.cache = demos, cache
        self.queue = EpisodeQueue(len(demos), seed, shuffle)
        self.episode_index = np.array([self.queue.next() for _ in range(num_envs)], np.int64)
        self.step_in_demo = np.zeros(num_envs, np.int64)
        self.lengths = np.diff(demos.offsets)

    def frame(self, names: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Every env's current frame: the arrays `names`, (N, ...)."""
        return self.cache.read(self.demos.offsets[self.episode_index] + self.step_in_demo, names)

    def step(self) -> np.ndarray:
        """Take every env's next demo action; returns which envs finished their demo (they
        start the next one, in env order)."""
        self.step_in_demo += 1
        done = self.step_in_demo >= self.lengths[self.episode_index]
        for e in np.flatnonzero(done):
            self.episode_index[e] = self.queue.next()
        self.step_in_demo[done] = 0
        return done

    def state_dict(self) -> dict:
        """DemoReplayer's state keys that say where each env is (resume, with or without env)."""
        return {
            "env": {"episode_index": self.episode_index.copy(), **self.queue.state_dict()},
            "step_in_demo": self.step_in_demo.copy(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Continue from a state_dict of either replayer."""
        env = state["env"]
        index = np.asarray(env["episode_index"], np.int64)
        if index.shape != self.episode_index.shape:
            raise ValueError(
                f"replayer state has {len(index)} envs, expected {len(self.episode_index)}"
            )
        self.episode_index = index.copy()
        self.queue.load_state_dict(env)
        self.step_in_demo = np.asarray(state["step_in_demo"], np.int64).copy()
