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
    results = evaluate(OracleAgent(), room_dataset, [room], EnvConfig(num_envs=5),
                       record_paths=True)  # fmt: skip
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
    main(["eval", "oracle", *d, "--video", "1", "--resolution", "16", "--out", str(tmp_path / "ev")])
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
