"""The time-left display and `plan_stages` count only the work a stage has left."""

import io
import json
from dataclasses import dataclass

from pirlnav.experiments.stages import (
    Call,
    Stage,
    plan_stages,
    stage_key,
    trained_fraction,
    write_stamp,
)


@dataclass
class Cfg:
    total_steps: int = 1000


def fake_train(cfg: Cfg, name: str, data_dir: str, resume: bool = False):
    raise AssertionError("a plan runs nothing")


def half_trained(tmp_path, call: Call, step: int):
    run = tmp_path / "runs" / "bc"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.pt").write_bytes(b"weights")
    (run / "metrics.jsonl").write_text(json.dumps({"step": step}) + "\n")
    write_stamp(run, stage_key(call))
    return run


def test_a_resumed_run_counts_only_its_steps_left(tmp_path):
    call = Call(fake_train, {"cfg": Cfg(), "name": "bc", "data_dir": str(tmp_path)})
    run = half_trained(tmp_path, call, 400)
    assert trained_fraction(run, call, 1000) == 0.4
    other = Call(
        fake_train, {"cfg": Cfg(total_steps=2000), "name": "bc", "data_dir": str(tmp_path)}
    )
    assert trained_fraction(run, other, 2000) == 0.0  # made otherwise: it starts afresh
    stage = Stage(
        "BC", 600.0, lambda: False, lambda: None, progress=lambda: trained_fraction(run, call, 1000)
    )
    fresh = Stage("RL", 300.0, lambda: False, lambda: None)
    assert stage.seconds_left() == 360.0 and fresh.seconds_left() == 300.0
    out = io.StringIO()
    assert plan_stages([stage, fresh], "test", out) == 660.0
    text = out.getvalue()
    assert "BC: to run, about 6.0 min (resumes 40% of the way)" in text
    assert "RL: to run, about 5.0 min\n" in text and "about 11.0 min left in all" in text


def test_a_stamp_written_before_the_preset_renames_still_matches(tmp_path):
    """The quickstart's recorded stamps, spelled as they were before `preset` became
    `house_preset` (API calls) and `policy_preset` (configs), match the keys made today, so
    finished stages stay done; a stamp of another preset does not."""
    from pathlib import Path

    from pirlnav.experiments.stages import stamp_matches, upgrade_stamp

    new = json.loads(Path(__file__).with_name("quickstart_tiny_stamps.json").read_text())

    def old_spelling(stamp: dict) -> dict:
        args = {("preset" if k == "house_preset" else k): v for k, v in stamp["args"].items()}
        if isinstance(args.get("cfg"), dict) and "policy_preset" in args["cfg"]:
            cfg = dict(args["cfg"])
            args["cfg"] = {("preset" if k == "policy_preset" else k): v for k, v in cfg.items()}
        return {**stamp, "args": args}

    olds = {folder: old_spelling(stamp) for folder, stamp in new.items()}
    assert sum(olds[f] != new[f] for f in new) >= 5  # episodes, demos, BC, RL were renamed
    for folder, stamp in new.items():
        assert upgrade_stamp(olds[folder]) == stamp, folder
    write_stamp(tmp_path / "bc", olds["runs/quickstart-tiny/bc"])
    assert stamp_matches(tmp_path / "bc", new["runs/quickstart-tiny/bc"])
    other = json.loads(json.dumps(new["runs/quickstart-tiny/bc"]))
    other["args"]["cfg"]["policy_preset"] = "small"
    assert not stamp_matches(tmp_path / "bc", other)
