"""Replaying demonstrations through the simulator: how BC gets its observations.

Only actions are stored; stepping an env with them from the episode's start regenerates every
observation (the simulator is deterministic), and the poses can be checked against the ones
recorded with the demo.
"""

from __future__ import annotations

import numpy as np

from pirlnav.config import EnvConfig
from pirlnav.experts.demos import DemoDataset, DemoFileError
from pirlnav.sim.agent import ACTION_NAMES
from pirlnav.sim.house import House
from pirlnav.task.env import ObjectNavEnv


class DemoCursor:
    """Where each of N envs is in its demo: `episode_index` (N,) the demo, `step_in_demo` (N,)
    the step; the demo actions there follow from them."""

    demos: DemoDataset
    episode_index: np.ndarray
    step_in_demo: np.ndarray

    def previous_actions(self) -> np.ndarray:
        """Each env's previous demo action, -1 at the first step of a demo."""
        d = self.demos
        idx = d.offsets[self.episode_index] + self.step_in_demo - 1
        return np.where(self.step_in_demo > 0, d.actions[np.maximum(idx, 0)], -1).astype(np.int64)

    def actions(self) -> np.ndarray:
        """The demo action each env takes next."""
        d = self.demos
        return d.actions[d.offsets[self.episode_index] + self.step_in_demo].astype(np.int64)


class DemoReplayer(DemoCursor):
    """N envs stepping through demos, each env taking its demo's next action.

    `step()` returns (obs before the action, the demo actions, done, info); with teacher
    forcing these are exactly BC's inputs and labels. With `shuffle` the demos come in a new
    seeded order every epoch (the env's episode queue, saved by state_dict), so the envs of one
    minibatch hold demos of many houses; without it they come in dataset order, which groups
    them by house.
    """

    def __init__(
        self,
        demos: DemoDataset,
        houses: list[House],
        config: EnvConfig | None = None,
        shuffle: bool = False,
    ):
        config = config or EnvConfig()
        self.demos = demos
        bad = np.flatnonzero(np.diff(demos.offsets) == 0)
        if len(bad):
            raise DemoFileError(f"demo {demos.episodes.episodes[bad[0]].episode_id} has no actions")
        if len(demos.actions) and int(demos.actions.max()) >= len(ACTION_NAMES):
            raise DemoFileError(f"a demo has action id {int(demos.actions.max())}, not an action")
        self.env = ObjectNavEnv(demos.episodes, houses, config, shuffle=shuffle)
        self.step_in_demo = np.zeros(self.env.num_envs, np.int64)
        self.obs = self.env.reset()

    def state_dict(self) -> dict:
        """The env's state and each env's place in its demo (resume)."""
        return {"env": self.env.state_dict(), "step_in_demo": self.step_in_demo.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Continue from a state_dict; the current observation is rendered again."""
        if "position" not in state["env"]:
            raise ValueError(
                "the replay state was saved by a frame-cache replayer (it holds no "
                "poses): resume with the frame cache on"
            )
        self.env.load_state_dict(state["env"])
        self.step_in_demo = np.asarray(state["step_in_demo"]).copy()
        self.obs = self.env.observe()

    @property
    def episode_index(self) -> np.ndarray:
        """Each env's demo (its env's episode)."""
        return self.env.episode_index

    def step(self) -> tuple[dict, np.ndarray, np.ndarray, dict]:
        """Take every env's next demo action; see the class docstring."""
        obs, actions = self.obs, self.actions()
        self.obs, _, done, info = self.env.step(actions)
        self.step_in_demo += 1
        length = np.diff(self.demos.offsets)[info["episode_index"]]
        ended = self.step_in_demo >= length
        if np.any(done != ended):
            e = int(np.flatnonzero(done != ended)[0])
            ep = self.demos.episodes.episodes[info["episode_index"][e]]
            raise DemoFileError(
                f"demo {ep.episode_id} ({ep.scene_id}) does not replay: the "
                f"episode {'ended' if done[e] else 'goes on'} at step "
                f"{self.step_in_demo[e]} of {length[e]}"
            )
        self.step_in_demo[done] = 0
        return obs, actions, done, info


def verify_replay(
    demos: DemoDataset, houses: list[House], config: EnvConfig | None = None, atol: float = 1e-4
) -> int:
    """Replay every demo once and check poses and success against the recorded ones.

    Returns the number of demos checked; DemoFileError names the first that differs.
    """
    rep = DemoReplayer(demos, houses, config)
    n = rep.env.num_envs
    trace = [[rep.env.position[e].copy()] for e in range(n)]
    checked: set[int] = set()
    while len(checked) < len(demos):
        _, _, done, info = rep.step()
        for e in range(n):
            trace[e].append(info["position"][e].copy())
        for e in np.flatnonzero(done):
            i = int(info["episode_index"][e])
            if i not in checked:
                want, _ = demos.poses_of(i)
                got = np.array(trace[e])
                ep = demos.episodes.episodes[i]
                if got.shape != want.shape or not np.allclose(got, want, atol=atol):
                    raise DemoFileError(
                        f"demo {ep.episode_id} ({ep.scene_id}): replayed poses "
                        "differ from the recorded ones"
                    )
                if bool(info["success"][e]) != bool(demos.success[i]):
                    raise DemoFileError(f"demo {ep.episode_id}: replay success differs")
                checked.add(i)
            trace[e] = [rep.env.position[e].copy()]
    return len(checked)
