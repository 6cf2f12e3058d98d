"""A training run on disk: resolved config, metrics (JSON lines + TensorBoard), checkpoints.

Checkpoints are written to a temporary file and renamed, so a run killed at any moment keeps
its last complete checkpoint; on resume, metrics lines past that checkpoint are dropped.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from pirlnav.atomic import write_bytes_atomic
from pirlnav.layout import (
    LAST,
    RunError,
    checkpoint_file,
    checkpoints_dir,
    kept_checkpoint,
    load_checkpoint,
    save_atomic,
)

RESUME_OVERRIDES = ("total_steps", "device", "amp")
"""Config keys a resumed run takes from the new invocation rather than its config.json: how
long to train, and the machine's device and precision (a run may move from CPU to GPU)."""


def resumed_config(path: str | os.PathLike, config: dict) -> dict:
    """The config a resumed run continues with: its saved config.json, with the
    RESUME_OVERRIDES keys taken from `config` (the new invocation's); `config` as it is when
    the folder has no config.json yet."""
    saved_path = Path(path) / "config.json"
    if not saved_path.exists():
        return config
    from pirlnav.learn.configs import upgrade_fields

    saved = upgrade_fields(json.loads(saved_path.read_text()))  # a run saved before a rename
    return {**saved, **{k: v for k, v in config.items() if k in RESUME_OVERRIDES}}


class RunDir:
    """data/runs/{name}: config.json, metrics.jsonl, tb/, checkpoints/last.pt (+ ckpt-N.pt)."""

    def __init__(self, path: str | os.PathLike, config: dict, resume: bool):
        self.path = Path(path)
        self.ckpt_dir = checkpoints_dir(self.path)
        exists = (self.ckpt_dir / LAST).exists()
        if exists and not resume:
            raise RunError(
                f"{self.path}: a run is already there; pass --resume to continue it "
                "or choose another --name"
            )
        if resume:
            config = resumed_config(self.path, config)
        self.config = config
        self.path.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(
            self.path / "config.json", json.dumps(config, indent=1, default=str).encode()
        )
        self._tb = None

    def tensorboard(self):
        """The run's TensorBoard writer (created on first use)."""
        if self._tb is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(self.path / "tb"))
        return self._tb

    def close(self) -> None:
        """Close the TensorBoard writer (its thread and file): a pipeline that trains many
        runs in one process, or one run in resumed pieces, would otherwise keep one open per
        run. Logging again opens a new one."""
        if self._tb is not None:
            self._tb.close()
            self._tb = None

    def log(self, step: int, metrics: dict) -> None:
        """Append one metrics line and the scalars to TensorBoard."""
        with open(self.path / "metrics.jsonl", "a") as fh:
            fh.write(json.dumps({"step": step, **metrics}) + "\n")
        tb = self.tensorboard()
        for k, v in metrics.items():
            if isinstance(v, (int, float)):
                tb.add_scalar(k, v, step)
        tb.flush()

    def truncate_metrics(self, step: int) -> None:
        """Drop metrics lines logged after `step` (and any half-written last line)."""
        path = self.path / "metrics.jsonl"
        if not path.exists():
            return
        keep = []
        for line in path.read_text().splitlines():
            try:
                if json.loads(line)["step"] <= step:
                    keep.append(line)
            except (ValueError, KeyError):
                continue
        write_bytes_atomic(path, ("\n".join(keep) + ("\n" if keep else "")).encode())

    def save(self, state: dict, step: int, keep: bool = False) -> Path:
        """Write checkpoints/last.pt atomically (and ckpt-STEP.pt when `keep`)."""
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        path = self.ckpt_dir / LAST
        save_atomic(state, path)
        if keep:
            save_atomic(state, kept_checkpoint(self.path, step))
        return path

    def load_last(self) -> dict | None:
        """The last checkpoint, or None when there is none."""
        path = self.ckpt_dir / LAST
        return load_checkpoint(path) if path.exists() else None


def policy_digest(path: str | os.PathLike) -> str | None:
    """SHA-256 of the policy a checkpoint (or a run folder's last.pt) holds: its config and
    weights, what RL finetuning starts from. Two copies of one BC checkpoint, or two BC runs
    that trained bit for bit alike, have the same digest; None when it is unreadable."""
    import hashlib

    try:
        state = load_checkpoint(checkpoint_file(path))
    except RunError:
        return None
    from dataclasses import asdict

    from pirlnav.policy.config import PolicyConfig

    # the config with every field filled in: a checkpoint saved before a field existed has
    # the same policy as one saved after with the field at its default
    config = state.get("policy_config")
    try:
        config = asdict(PolicyConfig(**config))
    except (TypeError, ValueError):  # not a config this version can build: hashed as it is
        pass
    h = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode())
    for name, tensor in sorted(state["policy"].items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()
