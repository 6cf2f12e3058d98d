"""Visual-encoder pretraining: the SSL loss falls, the file loads whole, `bc --encoder` starts
from it, and bad files are one-line errors."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from pirlnav.cli import main
from pirlnav.learn.pretrain import (
    EncoderPretrainer,
    PretrainConfig,
    embedding_std,
    pretrain_encoder,
    random_resized_crop,
    render_frames,
)
from pirlnav.policy.config import tiny
from pirlnav.policy.net import ObjectNavPolicy, load_pretrained_encoder

SMALL = PretrainConfig(houses=1, frames=64, steps=3, batch=32, proj_hidden=64, proj_dim=32)


def small_policy():
    return replace(tiny(), image_size=32)


@pytest.fixture(scope="module")
def frames(room):
    return render_frames([room], 64, 32, np.random.default_rng(0), progress=False)


def test_frames_are_varied_views_of_the_house(room, frames):
    assert frames.shape == (64, 32, 32, 3) and frames.dtype == np.uint8
    # Random poses and yaws: no two frames alike, and each shows more than one colour.
    flat = frames.reshape(64, -1).astype(np.int64)
    assert len(np.unique(flat, axis=0)) == 64
    assert (flat.std(1) > 5).all()
    again = render_frames([room], 64, 32, np.random.default_rng(0), progress=False)
    assert np.array_equal(frames, again)  # seeded


def test_embedding_std_tells_spread_from_collapse():
    g = torch.Generator().manual_seed(0)
    spread = torch.randn(4096, 64, generator=g)
    assert embedding_std(spread) == pytest.approx(1 / 8, rel=0.05)
    assert embedding_std(torch.ones(16, 64) + 1e-3 * spread[:16]) < 1e-2


def test_crops_mirror_only_when_asked():
    ramp = torch.linspace(0, 1, 16).expand(64, 3, 16, 16).contiguous()  # brighter to the right
    for flip, want_mirrored in ((False, 0), (True, 32)):
        out = random_resized_crop(ramp, 0.35, torch.Generator().manual_seed(0), flip)
        d = out[:, 0, 8].diff(dim=-1)  # one row of each crop, left to right
        assert ((d >= -1e-6).all(1) | (d <= 1e-6).all(1)).all()  # a crop of the ramp stays monotone
        mirrored = int((d.sum(1) < 0).sum())
        assert abs(mirrored - want_mirrored) <= (12 if flip else 0), mirrored
        assert out.min() >= 0 and out.max() <= 1 and d.abs().sum(1).min() > 0.3  # >= 35% area


def test_ssl_loss_falls_and_does_not_collapse(frames):
    cfg = replace(SMALL, steps=24)
    tr = EncoderPretrainer(cfg, small_policy(), frames)
    logs = [tr.step() for _ in range(cfg.steps)]
    first, last = logs[0]["loss"], np.mean([m["loss"] for m in logs[-3:]])
    assert first > 0.8  # random networks: nearly orthogonal predictions and targets
    assert last < 0.75 * first, [round(m["loss"], 3) for m in logs]
    assert logs[-1]["std"] > 0.3 / np.sqrt(SMALL.proj_dim)  # far from collapse (0)


@pytest.fixture(scope="module")
def encoder_file(room, tmp_path_factory):
    out = tmp_path_factory.mktemp("enc") / "encoder.pt"
    meta = pretrain_encoder(SMALL, [room], out, progress=False, policy_cfg=small_policy())
    return out, meta


def test_written_file_loads_every_encoder_tensor(encoder_file):
    out, meta = encoder_file
    policy = ObjectNavPolicy(tiny())  # the tiny CNN's weights do not depend on resolution
    before = {k: v.clone() for k, v in policy.visual_encoder.state_dict().items()}
    report = load_pretrained_encoder(policy, out)
    assert report.loaded == sorted(before) and not report.missing
    assert not report.unexpected and not report.mismatched
    saved = torch.load(out, weights_only=True)["state_dict"]
    for k, v in policy.visual_encoder.state_dict().items():
        assert torch.equal(v, saved[k]) and not torch.equal(v, before[k]), k
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["steps"] == 3 and side["frames"] == 64
    assert side["house_names"] == ["handmade-000000"]
    assert side["final_loss"] == meta["final_loss"] and side["seconds"] > 0


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from pirlnav.experts.collect import collect_demos

    root = tmp_path_factory.mktemp("bcenc")
    return root, collect_demos("sp", "train", "S", 4, root, per_house=4, progress=False)


def test_cli_pretrain_then_bc_starts_from_the_encoder(demos, monkeypatch, capsys):
    from pirlnav.learn.bc import BCTrainer

    root, folder = demos
    enc = root / "enc" / "tiny.pt"
    main(
        [
            "pretrain-encoder",
            "--data-dir",
            str(root),
            "--houses",
            "1",
            "--frames",
            "64",
            "--steps",
            "2",
            "--batch",
            "16",
            "--out",
            str(enc),
        ]
    )
    assert "2 steps on 64 frames of 1 houses" in capsys.readouterr().out
    seen = {}

    def no_training(self, progress=True, max_updates=None):  # the weights BC would start from
        seen[self.run.path.name] = {
            k: v.clone() for k, v in self.policy.visual_encoder.state_dict().items()
        }
        return {}

    monkeypatch.setattr(BCTrainer, "train", no_training)
    bc = ["bc", "--data-dir", str(root), "--demos", str(folder), "--envs", "4", "--steps", "64"]
    for name, extra in (("enc-pre", ["--encoder", str(enc)]), ("enc-rand", [])):
        main([*bc, "--name", name, *extra])
    out = capsys.readouterr().out
    assert f"{enc}: loaded 6 encoder tensors, 0 missing, 0 unexpected, 0 misshapen" in out
    saved = torch.load(enc, weights_only=True)["state_dict"]
    assert all(torch.equal(seen["enc-pre"][k], saved[k]) for k in saved)
    assert not any(torch.equal(seen["enc-rand"][k], saved[k]) for k in saved if "weight" in k)
    cfg = json.loads((root / "runs" / "enc-pre" / "config.json").read_text())
    assert cfg["encoder"] == str(enc.resolve())
    assert json.loads((root / "runs" / "enc-rand" / "config.json").read_text())["encoder"] is None


def test_bad_encoder_files_are_one_line_errors(demos, tmp_path, capsys, bad):
    root, folder = demos

    def bad_encoder(path, match):
        bad(
            [
                "bc",
                "--data-dir",
                str(root),
                "--demos",
                str(folder),
                "--envs",
                "4",
                "--name",
                "enc-bad",
                "--encoder",
                str(path),
            ],
            match,
        )

    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a checkpoint")
    bad_encoder(corrupt, "corrupt.pt: not a readable encoder checkpoint (UnpicklingError)")
    bad_encoder(tmp_path / "none.pt", "none.pt: encoder file is missing")
    other = tmp_path / "other.pt"
    torch.save({"state_dict": {"fc.weight": torch.zeros(2, 2)}}, other)
    bad_encoder(other, "other.pt: no tensor matches")
    assert not (root / "runs" / "enc-bad").exists()  # failed before the run folder was made
    with pytest.raises(SystemExit) as exc:
        main(["pretrain-encoder", "--data-dir", str(root), "--houses", "1", "--batch", "1"])
    assert exc.value.code == 2 and "batch must be at least 2" in capsys.readouterr().err
