"""Every number REFERENCE.md fixes is the default in config."""

from pirlnav.config import EnvConfig, SimConfig, TaskConfig
from pirlnav.sim import agent
from pirlnav.sim.categories import GOAL_CATEGORIES


def test_task_defaults_match_reference():
    t = TaskConfig()
    assert t.max_episode_steps == 500
    assert t.success_distance == 0.1
    assert t.view_point_radius == 1.0
    assert t.success_reward == 1.0 and t.slack_reward == 0.0 and t.distance_reward_scale == 0.0


def test_sim_defaults_match_reference():
    s = SimConfig()
    assert (s.hfov, s.camera_height, s.agent_radius, s.agent_height) == (79.0, 0.88, 0.18, 0.88)
    assert (s.forward_step, s.turn_angle, s.tilt_angle) == (0.25, 30.0, 30.0)
    assert (s.depth_min, s.depth_max, s.normalize_depth) == (0.5, 5.0, True)
    assert s.max_climb == 0.2  # habitat-sim's navmesh agent_max_climb


def test_goal_category_ids():
    assert GOAL_CATEGORIES == ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")
    assert agent.ACTION_NAMES == (
        "STOP",
        "MOVE_FORWARD",
        "TURN_LEFT",
        "TURN_RIGHT",
        "LOOK_UP",
        "LOOK_DOWN",
    )
    assert EnvConfig().sim == SimConfig()
