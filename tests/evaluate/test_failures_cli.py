"""`pirlnav failures` and `pirlnav reproduce failures` end to end on a tiny generated val split,
and their bad input (one line, exit 2)."""

import json
import shutil

import numpy as np
import pytest

from pirlnav.cli import main
from pirlnav.evaluate.failures import MODES
from pirlnav.experiments.reproduce import reproduce
from pirlnav.experiments.reproduce_report import PAPER_FAILURES


@pytest.fixture(scope="module")
def evals(tmp_path_factory):
    root = tmp_path_factory.mktemp("failures")
    d = ["--data-dir", str(root)]
    main(["episodes", *d, "--split", "val", "--houses", "1", "--per-house", "6"])
    for agent in ("random", "forward"):
        main(
            [
                "eval",
                agent,
                *d,
                "--resolution",
                "16",
                "--envs",
                "3",
                "--video",
                "3",
                "--out",
                str(root / "evals" / agent),
            ]
        )
    return root


def test_eval_records_trajectories_and_mixed_videos(evals):
    from pirlnav.evaluate.trajectory import load_trajectories

    res = json.loads((evals / "evals" / "random" / "results.json").read_text())
    traj = load_trajectories(evals / "evals" / "random" / "trajectories.npz")
    steps = [e["num_steps"] for e in res["episodes_detail"]]
    assert np.diff(traj["step_offset"]).tolist() == [s + 1 for s in steps]
    assert int(traj["image_height"]) == 16
    gifs = sorted(p.name for p in (evals / "evals" / "random" / "videos").glob("*.gif"))
    assert len(gifs) == 3 and all("failure-" in g or "success" in g for g in gifs)


def test_failures_command_writes_json_md_png(evals, capsys):
    ev = [str(evals / "evals" / a) for a in ("random", "forward")]
    out = evals / "report"
    main(["failures", *ev, "--data-dir", str(evals), "--out", str(out)])
    printed = capsys.readouterr().out
    assert "random: " in printed and "failures.md" in printed
    for e in ev:
        body = json.loads((evals / "evals" / e.rsplit("/", 1)[-1] / "failures.json").read_text())
        res = json.loads((evals / "evals" / e.rsplit("/", 1)[-1] / "results.json").read_text())
        failed = sum(1 for x in res["episodes_detail"] if not x["success"])
        assert body["episodes"] == len(res["episodes_detail"]) and body["failed"] == failed
        assert set(body["modes"]) == set(MODES)
        assert sum(m["count"] for m in body["modes"].values()) == failed
        assert len(body["per_episode"]) == failed
        shares = sum(m["share"] for m in body["modes"].values())
        assert shares == pytest.approx(1.0 if failed else 0.0)
    md = (out / "failures.md").read_text()
    assert "| mode | random | forward |" in md and "start distance" in md
    assert (out / "failures.png").read_bytes()[:4] == b"\x89PNG"
    for gif in out.glob("gifs/*/*.gif"):
        assert gif.read_bytes()[:3] == b"GIF" and gif.relative_to(out).as_posix() in md


@pytest.mark.parametrize("case", ["missing", "no_results", "no_trajectories", "corrupt"])
def test_bad_eval_folder_is_one_line_and_exit_2(evals, tmp_path, capsys, case):
    bad = tmp_path / "ev"
    if case != "missing":
        shutil.copytree(evals / "evals" / "random", bad)
    if case == "no_results":
        (bad / "results.json").unlink()
    if case == "no_trajectories":
        (bad / "trajectories.npz").unlink()
    if case == "corrupt":
        (bad / "trajectories.npz").write_bytes(b"not a zip")
    with pytest.raises(SystemExit) as exc:
        main(["failures", str(bad), "--no-gifs"])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and str(bad) in err


def test_reproduce_failures_beside_the_paper(evals, tmp_path, capsys):
    quick = tmp_path / "runs" / "quickstart" / "evals"
    with pytest.raises(ValueError, match="run `pirlnav quickstart"):
        reproduce("failures", str(tmp_path))
    for name, src in (("bc", "random"), ("pirlnav", "forward")):
        shutil.copytree(evals / "evals" / src, quick / name)
    res = reproduce("failures", str(tmp_path), evals=[str(evals / "evals" / "random")])
    assert list(res["failures"]) == ["BC", "BC -> RL", "random"]
    report = (tmp_path / "reproduce" / "failures" / "report.md").read_text()
    for mode, share in PAPER_FAILURES.items():
        assert f"| {mode} |" in report and f" | {share} | " in report
    assert sum(PAPER_FAILURES.values()) == 100
    assert (tmp_path / "reproduce" / "failures" / "failures_vs_paper.png").exists()
    (quick / "bc" / "trajectories.npz").unlink()
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "failures", "--data-dir", str(tmp_path)])
    assert exc.value.code == 2 and "before trajectories were recorded" in capsys.readouterr().err


def test_reproduce_failures_of_a_two_preset_quickstart(evals, tmp_path, capsys):
    """`--scale large` reads DATA/runs/quickstart-large: BC and BC -> RL on each preset's val."""
    quick = tmp_path / "runs" / "quickstart-large" / "evals"
    for name, src in (
        ("bc", "random"),
        ("pirlnav", "forward"),
        ("bc-M", "forward"),
        ("pirlnav-M", "random"),
    ):
        shutil.copytree(evals / "evals" / src, quick / name)
    res = reproduce("failures", str(tmp_path), scale="large")
    assert list(res["failures"]) == ["BC (S)", "BC -> RL (S)", "BC (M)", "BC -> RL (M)"]
    assert res["evaluations"]["BC (M)"] == str(quick / "bc-M")
    assert res["failures"]["BC (M)"] == res["failures"]["BC -> RL (S)"]  # both `forward`
    assert (tmp_path / "reproduce" / "failures-large" / "report.md").exists()
    shutil.rmtree(quick / "pirlnav-M")
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "failures", "--scale", "large", "--data-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "pirlnav-M" in err and "--scale large" in err
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "failures", "--scale", "huge", "--data-dir", str(tmp_path)])
    assert exc.value.code == 2 and "unknown quickstart scale 'huge'" in capsys.readouterr().err


def test_reproduce_failures_reads_the_quickstart_seed_it_is_given(evals, tmp_path, capsys):
    """`--seed 1` reads DATA/runs/quickstart-large-seed1 (quickstart --seed 1) and reports in
    failures-large-seed1; seed 0's folder is neither needed nor read."""
    quick = tmp_path / "runs" / "quickstart-large-seed1" / "evals"
    for name, src in (
        ("bc", "random"),
        ("pirlnav", "forward"),
        ("bc-M", "random"),
        ("pirlnav-M", "forward"),
    ):
        shutil.copytree(evals / "evals" / src, quick / name)
    with pytest.raises(ValueError, match="quickstart-large/evals"):
        reproduce("failures", str(tmp_path), scale="large")
    res = reproduce("failures", str(tmp_path), scale="large", seed=1)
    assert res["seed"] == 1 and res["evaluations"]["BC -> RL (M)"] == str(quick / "pirlnav-M")
    assert (tmp_path / "reproduce" / "failures-large-seed1" / "report.md").exists()
    shutil.rmtree(quick / "bc")
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "reproduce",
                "failures",
                "--scale",
                "large",
                "--seed",
                "1",
                "--data-dir",
                str(tmp_path),
            ]
        )
    assert exc.value.code == 2 and "--seed 1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "table2", "--seed", "1", "--data-dir", str(tmp_path)])
    assert (
        exc.value.code == 2 and "--seed is for `reproduce failures` only" in capsys.readouterr().err
    )
