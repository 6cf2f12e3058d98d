"""The evaluator against hand-scripted agents whose results are known."""

import math

import numpy as np
import pytest

from pirlnav.config import EnvConfig
from pirlnav.evaluate.evaluator import (
    ForwardAgent,
    OracleAgent,
    RandomAgent,
    evaluate,
    mean_ci,
    summarise,
)


def test_mean_ci_by_hand():
    m, c = mean_ci(np.array([0.0, 1.0]))
    assert m == 0.5 and c == pytest.approx(1.96 * math.sqrt(0.5) / math.sqrt(2))
    assert mean_ci(np.array([0.3])) == (0.3, 0.0)


def test_stop_at_once_fails_with_known_metrics(room, room_dataset):
    results = evaluate(ForwardAgent(0), room_dataset, [room], EnvConfig(num_envs=4))
    assert len(results) == len(room_dataset.episodes)
    for r, ep in zip(results, room_dataset.episodes, strict=True):
        assert r.episode_id == ep.episode_id and r.num_steps == 1
        assert r.success == 0.0 and r.spl == 0.0 and r.soft_spl == pytest.approx(0.0, abs=1e-6)
        assert r.distance_to_goal == pytest.approx(ep.geodesic_distance, abs=0.02)


def test_oracle_succeeds_and_random_rarely(room, room_dataset):
    oracle = summarise(evaluate(OracleAgent(), room_dataset, [room], EnvConfig(num_envs=3)))
    assert oracle.overall["success"][0] == 1.0
    assert 0.8 < oracle.overall["spl"][0] <= 1.0
    rnd = summarise(evaluate(RandomAgent(0), room_dataset, [room], EnvConfig(num_envs=5)))
    assert rnd.overall["success"][0] < oracle.overall["success"][0]


def test_summary_tables(room, room_dataset):
    results = evaluate(
        OracleAgent(), room_dataset, [room], EnvConfig(num_envs=5), record_paths=True
    )
    s = summarise(results)
    js = s.to_json()
    assert js["episodes"] == len(results) and set(js["overall"]) >= {"success", "spl", "soft_spl"}
    assert sum(v["episodes"] for v in js["per_category"].values()) == len(results)
    md = s.to_markdown("oracle")
    assert md.count("\n| ") >= 2 and "success (%)" in md
    assert all(r.path.shape == (r.num_steps + 1, 3) for r in results)


def test_cli_eval_writes_results_and_videos(tmp_path, capsys):
    import json

    from pirlnav.cli import main

    d = ["--data-dir", str(tmp_path)]
    main(["episodes", *d, "--split", "val", "--houses", "1", "--per-house", "3"])
    main(
        ["eval", "oracle", *d, "--video", "1", "--resolution", "16", "--out", str(tmp_path / "ev")]
    )
    out = capsys.readouterr().out
    assert "| all | 3 | 100.0" in out
    res = json.loads((tmp_path / "ev" / "results.json").read_text())
    assert res["overall"]["success"]["mean"] == 1.0 and len(res["episodes_detail"]) == 3
    gifs = list((tmp_path / "ev" / "videos").glob("*.gif"))
    assert len(gifs) == 1 and gifs[0].read_bytes()[:3] == b"GIF"
    with pytest.raises(SystemExit) as exc:
        main(["eval", "nonexistent.pt", *d])
    assert exc.value.code == 2 and "nonexistent.pt: no such checkpoint" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["eval", "teleporter", *d])
    assert exc.value.code == 2 and "not an agent" in capsys.readouterr().err


def tiny_checkpoint(path):
    """A tiny policy's random init saved as a checkpoint (as BC writes one)."""
    from dataclasses import asdict

    import torch

    from pirlnav.layout import save_atomic
    from pirlnav.policy.config import preset
    from pirlnav.policy.net import ObjectNavPolicy

    policy = ObjectNavPolicy(preset("tiny"), torch.Generator().manual_seed(1))
    save_atomic({"policy": policy.state_dict(), "policy_config": asdict(policy.cfg)}, path)
    return path


def short_episodes(size: int) -> EnvConfig:
    """Two envs, 64x64 frames, 40-step episodes: a policy evaluation in a second."""
    from pirlnav.config import SimConfig, TaskConfig

    return EnvConfig(
        sim=SimConfig(height=size, width=size), task=TaskConfig(max_episode_steps=40), num_envs=2
    )


def test_policy_agent_on_an_explicit_cpu_device_acts_as_the_default(room, room_dataset, tmp_path):
    from pirlnav.evaluate.policy_agent import PolicyAgent

    ckpt = tiny_checkpoint(tmp_path / "tiny.pt")
    runs = []
    for kw in ({}, {"device": "cpu"}):
        agent = PolicyAgent.from_checkpoint(ckpt, sample=True, seed=3, **kw)
        runs.append(
            evaluate(
                agent, room_dataset, [room], short_episodes(64), num_episodes=3, record_paths=True
            )
        )
    for a, b in zip(*runs, strict=True):
        assert a.num_steps == b.num_steps and np.array_equal(a.path, b.path)


def test_policy_agent_bad_device_is_one_line(tmp_path):
    import torch

    from pirlnav.devices import DeviceError
    from pirlnav.evaluate.policy_agent import PolicyAgent

    ckpt = tiny_checkpoint(tmp_path / "tiny.pt")
    with pytest.raises(DeviceError, match="expected auto, cpu, cuda or cuda:N"):
        PolicyAgent.from_checkpoint(ckpt, device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(DeviceError, match="CUDA is not available"):
            PolicyAgent.from_checkpoint(ckpt, device="cuda")


@pytest.mark.skipif(not __import__("torch").cuda.is_available(), reason="needs a CUDA device")
def test_policy_agent_runs_a_cpu_checkpoint_on_cuda(room, room_dataset, tmp_path):
    import torch

    from pirlnav.evaluate.policy_agent import PolicyAgent

    ckpt = tiny_checkpoint(tmp_path / "tiny.pt")
    cpu, gpu = (PolicyAgent.from_checkpoint(ckpt, device=d) for d in ("cpu", "cuda"))
    assert next(gpu.policy.parameters()).device.type == "cuda"
    from pirlnav.task.env import ObjectNavEnv

    env = ObjectNavEnv(room_dataset, [room], short_episodes(64), shuffle=False)
    obs = env.reset()
    logits = []
    for agent in (cpu, gpu):
        agent.reset(np.arange(2))
        assert agent.act(obs, env).dtype == np.int64
        keys = agent.policy.obs_keys
        t = agent.to_device({k: obs[k] for k in keys})
        with torch.no_grad():
            out, _, _ = agent.policy(
                t,
                agent.prev[:2],
                torch.zeros(2, device=agent.device),
                agent.policy.initial_hidden(2),
            )
        logits.append(out.cpu())
    torch.testing.assert_close(logits[0], logits[1], rtol=1e-3, atol=1e-4)
    results = evaluate(gpu, room_dataset, [room], short_episodes(64), num_episodes=2)
    assert len(results) == 2


def test_film_keeps_the_whole_path_and_its_dot_inside_the_map():
    from pirlnav.evaluate.video import EpisodeFilm
    from pirlnav.sim.generate import generate_house
    from pirlnav.sim.navmesh import build_navgrid

    house = generate_house("S", 3)
    film = EpisodeFilm(house, build_navgrid(house), "t")
    blue = (40, 90, 230)
    start = house.origin + np.array([3.0, 0.0, 3.0])
    path = [start + [0.05 * i, 0.0, 0.0] for i in range(40)] + [house.origin - 5.0]  # off the map
    for i, p in enumerate(path):
        film.add(np.zeros((16, 16, 3), np.uint8), p, 0.0, "stop" if i == len(path) - 1 else "")
    first, last = (np.all(f == blue, axis=-1) for f in (film.frames[10], film.frames[-1]))
    assert first.any() and not (first & ~last).any()  # every segment drawn stays drawn
    assert last.sum() > 3 * first.sum()  # and the later ones are added
    assert len(film.frames) == len(path)  # a pose off the map draws no dot (and no error)
