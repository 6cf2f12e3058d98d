"""Typed configuration: nested dataclasses whose defaults are the paper's and Habitat's numbers.

Every number REFERENCE.md fixes is a default here (tests/test_config.py checks them).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class SimConfig:
    """The embedded simulator: camera and body."""

    height: int = 64
    """Rendered image height in pixels (the paper renders 640x480 and crops 256x256)."""
    width: int = 64
    """Rendered image width in pixels."""
    hfov: float = 79.0
    """Horizontal field of view of RGB and depth, degrees (REFERENCE.md)."""
    camera_height: float = 0.88
    """Camera height above the walking plane, metres (REFERENCE.md)."""
    agent_radius: float = 0.18
    """Body cylinder radius, metres (REFERENCE.md)."""
    agent_height: float = 0.88
    """Body cylinder height, metres (REFERENCE.md)."""
    max_climb: float = 0.2
    """Largest step the body climbs, metres (habitat-sim navmesh default)."""
    forward_step: float = 0.25
    """MOVE_FORWARD distance, metres (REFERENCE.md)."""
    turn_angle: float = 30.0
    """TURN_LEFT / TURN_RIGHT angle, degrees (REFERENCE.md)."""
    tilt_angle: float = 30.0
    """LOOK_UP / LOOK_DOWN angle, degrees (REFERENCE.md)."""
    depth_min: float = 0.5
    """Depth sensor minimum range, metres (REFERENCE.md)."""
    depth_max: float = 5.0
    """Depth sensor maximum range, metres (REFERENCE.md)."""
    normalize_depth: bool = True
    """Return depth normalised to [0, 1] over [depth_min, depth_max], as Habitat's ObjectNav."""


@dataclass
class TaskConfig:
    """ObjectNav's episode rules, measures and reward."""

    max_episode_steps: int = 500
    """Episode step limit (REFERENCE.md)."""
    success_distance: float = 0.1
    """STOP within this geodesic distance (m) of a view point succeeds (REFERENCE.md)."""
    view_point_radius: float = 1.0
    """View points lie within this distance (m) of their goal object (REFERENCE.md)."""
    success_reward: float = 1.0
    """Reward on success; the paper's reward is sparse success (REFERENCE.md)."""
    slack_reward: float = 0.0
    """Reward added every step (0: the public code never reads its -1e-3 setting)."""
    distance_reward_scale: float = 0.0
    """Weight of the decrease in geodesic distance to the goal, a shaping term off by default."""


@dataclass
class EpisodeConfig:
    """How episodes are sampled in a house (the defaults: Habitat's ObjectNav and PointNav
    generators, habitat-lab `datasets/pointnav/pointnav_generator.py`)."""

    episodes_per_house: int = 20
    """Episodes sampled per house."""
    sampler: str = "habitat"
    """`habitat`: Habitat's generator rules (distance range, straightness rejection, island
    radius) with goal categories balanced over the split (benchmark v2); `v1`: benchmark v1's
    sampler (a uniform start among those within the distance range, a uniform category of the
    house's), kept to make v1's files again bit for bit."""
    min_distance: float = 1.0
    """Smallest start geodesic distance to the nearest view point, metres (Habitat: 1)."""
    max_distance: float = 30.0
    """Largest start geodesic distance, metres (Habitat: 30)."""
    straightness_ratio: float = 1.1
    """A start whose geodesic / Euclidean distance ratio is below this is kept only with
    probability 20 * (ratio - 0.98)^2 (Habitat's `geodesic_to_euclid_min_ratio` and
    `_ratio_sample_rate`); `habitat` sampler only."""
    island_radius: float = 1.5
    """Starts lie on navigable islands at least this wide, metres (Habitat's
    ISLAND_RADIUS_LIMIT); `habitat` sampler only."""
    goal_floor: str = "any"
    """Where the nearest goal lies against the start: `any` (Habitat's sampling), `other` (on
    another storey: the episodes that need the stairs; houses of one storey give none) or
    `same` (on the start's storey). The nearest goal is the geodesically nearest view point."""


@dataclass
class EnvConfig:
    """A batched ObjectNav environment."""

    sim: SimConfig = field(default_factory=SimConfig)
    """Simulator settings."""
    task: TaskConfig = field(default_factory=TaskConfig)
    """Task settings."""
    num_envs: int = 32
    """Environments stepped together."""
    seed: int = 0
    """Seed of the episode order."""


PAPER_CRITIC_FRACTION = 8e6 / 300e6
"""PIRLNav's critic-only phase ends at 8M of its 300M RL steps; as a fraction of the run, the
default of `PPOConfig.critic_until` and `finetune --critic-until` at any run length."""
PAPER_WARMUP_FRACTION = 12e6 / 300e6
"""Its transition window ends at 12M of 300M steps (`warmup_until`, `--warmup-until`)."""
