"""Behaviour cloning with inflection weighting, on demonstrations replayed through the simulator.

Each update (REFERENCE.md, Behaviour cloning): N envs replay their demos for `rollout_length`
steps (teacher forcing: the env takes the demo's action, whatever the policy would do); the
policy then reads those observations as sequences, its recurrent state carried from the last
rollout and reset where a demo starts, and minimises the inflection-weighted cross-entropy
per env, sum(w * CE) / sum(w), averaged over the envs of each of `num_minibatches` groups.
The inflection flag sits on the step whose label changed (the public code's is one late).

Devices: the demo replayer renders on the CPU; the policy, its optimiser, the recurrent state
and the updates live on `device`, and each rollout goes there once per update (through pinned
buffers on CUDA, `pirlnav.policy.transfer`). `amp` runs the forward passes under bf16 autocast
on CUDA (a no-op on the CPU). Checkpoints load onto whichever device the trainer has.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import asdict

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from pirlnav.config import EnvConfig, SimConfig
from pirlnav.devices import autocast, resolve_device
from pirlnav.experts.demos import DemoDataset
from pirlnav.experts.replay import DemoReplayer
from pirlnav.learn.configs import BCConfig
from pirlnav.learn.demo_frames import CachedReplayer, FrameCache, demo_frame, frame_names
from pirlnav.learn.distance_aux import distance_loss
from pirlnav.learn.runs import RunDir
from pirlnav.learn.semantic_aux import SemanticHead, semantic_loss
from pirlnav.policy.net import OBS_DTYPES, OBS_KEYS
from pirlnav.policy.transfer import HostToDevice
from pirlnav.sim.agent import STOP
from pirlnav.sim.house import House


def weighted_cross_entropy(logits: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor):
    """Per-env sum(w * CE) / sum(w) over time, averaged over envs: (T, N, A), (T, N), (T, N)."""
    ce = F.cross_entropy(logits.flatten(0, 1), labels.flatten(), reduction="none").view_as(labels)
    per_env = (weights * ce).sum(0) / weights.sum(0).clamp_min(1e-8)
    return per_env.mean()


def inflection_coefficient(demos: DemoDataset, override: float | None = None) -> float:
    """The weight of inflection steps: `override`, else the dataset's all-steps /
    inflection-steps ratio (meta.json), else 1."""
    return override or float(demos.meta.get("inflection_coefficient", 1.0))


def step_weights(
    first: np.ndarray,
    labels: np.ndarray,
    prev_labels: np.ndarray,
    coef: float,
    stop_weight: float | None = None,
) -> np.ndarray:
    """Loss weights (N,) of one step: `coef` on an episode's first step and where the label
    changes (an inflection), 1 elsewhere; `stop_weight`, when given, on STOP labels."""
    w = np.where(first | (labels != prev_labels), coef, 1.0)
    return w if stop_weight is None else np.where(labels == STOP, stop_weight, w)


def replay_rollout(
    replayer: DemoReplayer | CachedReplayer,
    steps: int,
    coef: float,
    stop_weight: float | None = None,
    semantic: bool = False,
    keys: tuple[str, ...] = OBS_KEYS,
    distance: bool = False,
) -> dict[str, np.ndarray]:
    """`steps` steps of teacher-forced demo replay: observations `keys` (T, N, ...; give the
    policy's `obs_keys` to keep only what it reads), labels, previous actions, masks (0 where a
    demo starts) and inflection weights (coef on the first step of a demo and where the action
    changes; `stop_weight`, when given, on the expert's STOPs); with `semantic`, the frames'
    `semantic_targets` too, with `distance` the `distance_targets`. A CachedReplayer gives the
    same batch as a DemoReplayer, reading its frames instead of rendering them."""
    obs_t, labels, prev, masks, weights = [], [], [], [], []
    for _ in range(steps):
        a, p = replayer.actions(), replayer.previous_actions()
        first = replayer.step_in_demo == 0
        # Before the step: a demo that ends restarts its env in another house.
        obs_t.append(demo_frame(replayer, keys, semantic, distance))
        replayer.step()
        labels.append(a)
        prev.append(np.maximum(p, 0))  # the policy embeds "start" itself where masks == 0
        masks.append(~first)
        weights.append(step_weights(first, a, p, coef, stop_weight))
    batch = {k: np.stack([o[k] for o in obs_t]) for k in obs_t[0]}
    batch.update(
        labels=np.stack(labels),
        prev_actions=np.stack(prev),
        masks=np.stack(masks).astype(np.float32),
        weights=np.stack(weights).astype(np.float32),
    )
    return batch


BATCH_DTYPES = {
    **OBS_DTYPES,
    "labels": torch.int64,
    "prev_actions": torch.int64,
    "masks": torch.float32,
    "weights": torch.float32,
    "semantic_targets": torch.float32,
    "distance_targets": torch.float32,
}
"""The tensor dtype of each key of a replayed batch (`replay_rollout`) that `bc_loss` reads."""


def batch_keys(policy, semantic: bool = False, distance: bool = False) -> tuple[str, ...]:
    """The keys of a replayed batch that `bc_loss` reads for `policy` (its inputs and the
    labels, previous actions, masks and weights; with `semantic`, the semantic targets; with
    `distance`, the distance targets)."""
    extra = frame_names((), semantic, distance)
    return (*policy.obs_keys, "labels", "prev_actions", "masks", "weights", *extra)


def _columns(value: np.ndarray | Tensor, envs: np.ndarray, key: str, device) -> Tensor:
    """Columns `envs` (axis 1) of one batch entry as a tensor of its dtype on `device`."""
    if isinstance(value, np.ndarray):
        # No contiguous copy: numpy's column layout fixes the order of the loss's sums, and
        # CPU runs stay bit-identical to those before devices.
        value = torch.from_numpy(value[:, envs])
    else:
        value = value[:, torch.as_tensor(envs, device=value.device)]
    return value.to(device=device, dtype=BATCH_DTYPES[key])


def bc_loss(
    policy,
    batch: Mapping[str, np.ndarray | Tensor],
    envs: np.ndarray,
    hidden: torch.Tensor,
    generator: torch.Generator | None = None,
    amp: bool = False,
    semantic_head: SemanticHead | None = None,
    distance: bool = False,
):
    """Inflection-weighted cross-entropy of `policy` on the envs `envs` of a replayed batch,
    from recurrent state `hidden`: (loss, logits (T, n, A), labels (T, n), final hidden,
    auxiliary losses). The last is a dict the caller weighs and adds: with `semantic_head`,
    "semantic" (the batch's `semantic_targets` predicted from the visual features); with
    `distance`, "distance" (the policy's distance head against `distance_targets`) and
    "distance_error_m", its mean absolute error in metres (a metric, no gradient).

    `batch` holds numpy arrays (copied to the policy's device here) or tensors (already on it,
    as `BCTrainer.learn` sends them); `amp`: bf16 autocast on CUDA for the forward pass.
    """
    device = hidden.device
    semantic = semantic_head is not None
    t = {k: _columns(batch[k], envs, k, device) for k in batch_keys(policy, semantic, distance)}
    aux: dict[str, Tensor] = {}
    with autocast(device, amp):
        obs = {k: t[k] for k in policy.obs_keys}
        x = policy.embed_sequence(obs, t["prev_actions"], t["masks"], generator)
        logits, _, hidden, state = policy.heads_and_state(x, t["masks"], hidden)
        if semantic:
            features = x[..., : policy.cfg.visual_size].flatten(0, 1)
            aux["semantic"] = semantic_loss(
                semantic_head, features, t["semantic_targets"].flatten(0, 1)
            )
        if distance:
            aux["distance"], aux["distance_error_m"] = distance_loss(
                policy.goal_distance(state), t["distance_targets"]
            )
    logits = logits.float()
    loss = weighted_cross_entropy(logits, t["labels"], t["weights"])
    return loss, logits, t["labels"], hidden, aux


def sim_config(policy_cfg) -> SimConfig:
    """The simulator BC replays demos in: the policy's image size, defaults otherwise."""
    return SimConfig(height=policy_cfg.image_size, width=policy_cfg.image_size)


def bc_frame_cache(
    cfg: BCConfig, demos: DemoDataset, houses: list[House], root
) -> FrameCache | None:
    """The frame cache BC with `cfg` reads (under `root`, built when missing); None when
    `cfg.frame_cache` is off or the cache would not fit on the disk (BC then replays)."""
    from pirlnav.learn.demo_frames import frame_cache
    from pirlnav.policy.config import preset
    from pirlnav.policy.net import obs_keys_of

    if not cfg.frame_cache:
        return None
    pcfg = preset(cfg.policy_preset, cfg.policy)  # its image size and inputs (no head changes them)
    return frame_cache(
        demos,
        houses,
        sim_config(pcfg),
        obs_keys_of(pcfg),
        cfg.semantic_aux > 0,
        cfg.distance_aux > 0,
        root,
    )


class BCTrainer:
    """Replays demos and trains a policy by inflection-weighted behaviour cloning."""

    progress_name = "bc"

    def __init__(
        self,
        cfg: BCConfig,
        demos: DemoDataset,
        houses: list[House],
        run: RunDir | None = None,
        frames: FrameCache | None = None,
    ):
        """`frames`: the demos' frame cache (`demo_frames.frame_cache`, made for this policy's
        image size and `frame_names`); None replays the demos through the simulator."""
        self._setup(cfg, run)
        if frames is None:
            self.replayer = DemoReplayer(
                demos, houses, self.env_config(), shuffle=cfg.shuffle_demos
            )
        else:
            self.replayer = CachedReplayer(
                demos, frames, cfg.num_envs, cfg.seed, shuffle=cfg.shuffle_demos
            )
        self.coef = inflection_coefficient(demos, cfg.inflection_coef)

    def _setup(self, cfg: BCConfig, run: RunDir | None) -> None:
        """The policy, its optimiser and schedule, the recurrent state and the RNGs: all but
        where the batches come from (demo replay here, the expert's relabelling in DAgger)."""
        from pirlnav.policy.config import preset
        from pirlnav.policy.net import ObjectNavPolicy

        cfg.validate()
        self.cfg, self.run = cfg, run
        self.device = resolve_device(cfg.device)
        torch.manual_seed(cfg.seed)
        overrides = {**cfg.policy, **({"distance_head": True} if cfg.distance_aux > 0 else {})}
        self.policy_cfg = preset(cfg.policy_preset, overrides)
        # Built on the CPU from a CPU generator: the same initial weights on every device.
        self.policy = ObjectNavPolicy(self.policy_cfg, torch.Generator().manual_seed(cfg.seed))
        self.encoder_report = None
        if cfg.encoder:  # the paper's OVRL initialisation, here from our own pretraining
            from pirlnav.policy.net import load_pretrained_encoder

            self.encoder_report = load_pretrained_encoder(self.policy, cfg.encoder)
        self.policy.to(self.device)
        self.semantic_head = None
        params = list(self.policy.parameters())
        if cfg.semantic_aux > 0:  # drawn after the policy: its weights stay as without it
            g = torch.Generator().manual_seed(cfg.seed + 1)
            self.semantic_head = SemanticHead(self.policy_cfg.visual_size, g).to(self.device)
            params += list(self.semantic_head.parameters())
        self.to_device = HostToDevice(self.device)
        opt = torch.optim.AdamW if cfg.optimizer == "adamw" else torch.optim.Adam
        # fused: one kernel for all parameters, ~6 ms less per step on CPU for small models
        self.optimizer = opt(
            params, lr=cfg.lr, eps=cfg.eps, weight_decay=cfg.weight_decay, fused=True
        )
        self.num_updates = math.ceil(cfg.total_steps / (cfg.num_envs * cfg.rollout_length))
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda u: max(0.0, 1.0 - u / self.num_updates)
        )
        self.hidden = self.policy.initial_hidden(cfg.num_envs)
        # On the CPU on every device: the augmentations draw the same parameters everywhere.
        self.augment_rng = torch.Generator().manual_seed(cfg.seed)
        self.update = 0
        self.steps = 0

    def env_config(self) -> EnvConfig:
        """The envs' settings: the policy's image size, cfg.num_envs envs, cfg.seed."""
        return EnvConfig(
            sim=sim_config(self.policy_cfg), num_envs=self.cfg.num_envs, seed=self.cfg.seed
        )

    @property
    def steps_per_update(self) -> int:
        """Environment steps of experience in one update."""
        return self.cfg.num_envs * self.cfg.rollout_length

    def collect(self) -> dict[str, np.ndarray]:
        """One rollout of demo replay: observations, labels, previous actions, masks, weights."""
        return replay_rollout(
            self.replayer,
            self.cfg.rollout_length,
            self.coef,
            self.cfg.stop_weight,
            self.semantic_head is not None,
            self.policy.obs_keys,
            self.cfg.distance_aux > 0,
        )

    def learn(self, batch: Mapping[str, np.ndarray | Tensor]) -> dict[str, float]:
        """Gradient steps on one rollout, one per minibatch of envs."""
        cfg = self.cfg
        envs = np.arange(cfg.num_envs)
        head = self.semantic_head
        distance = cfg.distance_aux > 0
        weights = {"semantic": cfg.semantic_aux, "distance": cfg.distance_aux}
        if self.device.type == "cuda":  # the whole rollout in one go; minibatches slice it there
            keys = batch_keys(self.policy, head is not None, distance)
            batch = self.to_device({k: batch[k] for k in keys})
        params = [p for group in self.optimizer.param_groups for p in group["params"]]
        losses, accs, auxes = [], [], []
        for mb in np.array_split(envs, cfg.num_minibatches):
            loss, logits, labels, hidden, aux = bc_loss(
                self.policy,
                batch,
                mb,
                self.hidden[:, mb],
                self.augment_rng,
                cfg.amp,
                head,
                distance,
            )
            self.optimizer.zero_grad(set_to_none=True)
            total = loss
            for k, w in weights.items():
                if k in aux:
                    total = total + w * aux[k]
            total.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            self.optimizer.step()
            self.hidden[:, mb] = hidden.detach().to(self.hidden.dtype)
            losses.append(loss.detach())
            auxes.append({k: v.detach() for k, v in aux.items()})
            accs.append((logits.argmax(-1) == labels).float().mean())
        # One device-to-host sync per update, not two per minibatch.
        losses_ = torch.stack(losses).cpu().numpy().astype(np.float64)
        accs_ = torch.stack(accs).cpu().numpy().astype(np.float64)
        self.scheduler.step()
        self.update += 1
        self.steps += self.steps_per_update
        out = {
            "loss": float(np.mean(losses_)),
            "accuracy": float(np.mean(accs_)),
            "lr": float(self.optimizer.param_groups[0]["lr"]),
        }
        names = {
            "semantic": "semantic_loss",
            "distance": "distance_loss",
            "distance_error_m": "distance_error_m",
        }
        for k in auxes[0]:
            out[names[k]] = float(torch.stack([a[k] for a in auxes]).mean())
        return out

    def source_state_dict(self) -> dict:
        """The state of where the batches come from: the demo replayer."""
        return {"replayer": self.replayer.state_dict()}

    def load_source_state_dict(self, state: dict) -> None:
        """Continue the demo replay from what source_state_dict saved."""
        self.replayer.load_state_dict(state["replayer"])

    def state_dict(self) -> dict:
        """Everything needed to continue exactly: weights, optimiser, schedule, env, RNGs."""
        return {
            "policy": self.policy.state_dict(),
            "policy_config": asdict(self.policy_cfg),
            **(
                {"semantic_head": self.semantic_head.state_dict()}
                if self.semantic_head is not None
                else {}
            ),
            "bc_config": asdict(self.cfg),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "hidden": self.hidden.cpu().clone(),
            **self.source_state_dict(),
            "update": self.update,
            "steps": self.steps,
            "torch_rng": torch.get_rng_state(),
            "augment_rng": self.augment_rng.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Continue from a state_dict (same demos and config), written on any device: weights,
        optimiser moments and recurrent state are moved to this trainer's device."""
        self.policy.load_state_dict(state["policy"])  # copies into the weights where they are
        if self.semantic_head is not None:
            self.semantic_head.load_state_dict(state["semantic_head"])
        self.optimizer.load_state_dict(state["optimizer"])  # casts moments to each param's device
        self.scheduler.load_state_dict(state["scheduler"])
        self.hidden = state["hidden"].to(self.device, torch.float32).clone()
        self.load_source_state_dict(state)
        self.update, self.steps = int(state["update"]), int(state["steps"])
        torch.set_rng_state(state["torch_rng"])
        self.augment_rng.set_state(state["augment_rng"])

    def train(self, progress: bool = True, max_updates: int | None = None) -> dict[str, float]:
        """Train to total_steps (or `max_updates` more updates), logging and checkpointing."""
        from tqdm import tqdm

        bar = tqdm(
            total=self.num_updates * self.steps_per_update,
            initial=self.steps,
            unit="step",
            unit_scale=True,
            desc=self.progress_name,
            dynamic_ncols=True,
            disable=None if progress else True,
        )
        metrics: dict[str, float] = {}
        stop = (
            self.num_updates
            if max_updates is None
            else min(self.num_updates, self.update + max_updates)
        )
        while self.update < stop:
            t0 = time.perf_counter()
            metrics = self.learn(self.collect())
            metrics["steps_per_s"] = self.steps_per_update / (time.perf_counter() - t0)
            bar.update(self.steps_per_update)
            bar.set_postfix(loss=f"{metrics['loss']:.3f}", sps=f"{metrics['steps_per_s']:.0f}")
            if self.run is not None:
                self.run.log(self.steps, metrics)
                last = self.update == self.num_updates
                if last or self.update % self.cfg.checkpoint_every == 0:
                    keep = bool(self.cfg.keep_every) and self.update % self.cfg.keep_every == 0
                    self.run.save(self.state_dict(), self.steps, keep=keep or last)
        bar.close()
        return metrics
