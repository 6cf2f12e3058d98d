"""The training configs: BC, DAgger, PPO / RL finetuning and encoder pretraining.

Plain dataclasses with a docstring under every field and a `validate()` that names the first
bad one. They live apart from their trainers so that reading them imports no torch: the
command line makes its flags from these fields (`pirlnav.cli_flags`), defaults and help
included, and `pirlnav --help` stays fast. Defaults are the paper's where it fixes one
(REFERENCE.md; tests/test_config.py and the trainers' tests check them).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from pirlnav.config import PAPER_CRITIC_FRACTION, PAPER_WARMUP_FRACTION
from pirlnav.learn.finetune import recipe, resolve_steps

RENAMED_FIELDS = {"preset": "policy_preset"}
"""Config fields renamed since runs were saved: old name -> new. A run's config.json and its
stage stamp written before keep their old names; `upgrade_fields` reads them as new."""


def upgrade_fields(values: dict) -> dict:
    """A saved config dict (a run's config.json, a stamp's `cfg`) with RENAMED_FIELDS' old
    names given their new ones (a key saved under its new name wins)."""
    out = {k: v for k, v in values.items() if k not in RENAMED_FIELDS}
    for old, new in RENAMED_FIELDS.items():
        if old in values and new not in out:
            out[new] = values[old]
    return out


@dataclass
class BCConfig:
    """Behaviour-cloning hyperparameters; defaults are the paper's (REFERENCE.md)."""

    policy_preset: str = "tiny"
    """Policy preset (pirlnav.policy.config.PRESETS): tiny (64 px CNN, GRU 256), small
    (128 px, GRU 512) or paper (ResNet-50 GN, GRU 2x2048)."""
    policy: dict = field(default_factory=dict)
    """PolicyConfig fields that override the preset's (e.g. {"image_size": 96})."""
    num_envs: int = 16
    """Environments replaying demos together (paper: 8 per GPU on 64 GPUs)."""
    rollout_length: int = 64
    """Steps per env per update (paper: 64)."""
    num_minibatches: int = 2
    """Groups of envs, one gradient step each, per update (paper: 2)."""
    lr: float = 1e-3
    """Peak learning rate, decayed linearly to 0 (paper: 1e-3)."""
    eps: float = 1e-5
    """Adam epsilon (paper: 1e-5)."""
    weight_decay: float = 0.0
    """Weight decay (paper: 0)."""
    optimizer: str = "adam"
    """adam (paper) or adamw (public code)."""
    max_grad_norm: float = 0.2
    """Gradient-norm clip (public code: 0.2)."""
    total_steps: int = 200_000
    """Environment steps of experience to train on (paper: 500M)."""
    inflection_coef: float | None = None
    """Weight of inflection steps; None takes the dataset's all-steps / inflection-steps."""
    stop_weight: float | None = None
    """Weight of the expert's STOP steps; None weighs them as the inflection steps they are
    (the paper). Lower makes STOP less likely where the expert walks on (docs/agent-v1.md)."""
    checkpoint_every: int = 10
    """Updates between checkpoints (last.pt)."""
    keep_every: int = 0
    """Updates between kept checkpoints ckpt-STEP.pt (0: never)."""
    seed: int = 0
    """Seed of the weights, augmentations and demo order."""
    shuffle_demos: bool = True
    """Replay the demos in a new seeded order every epoch (False: dataset order, grouped by
    house, as before; measured in docs/agent-v1.md)."""
    device: str = "auto"
    """Where the policy and its updates run: auto (CUDA when available), cpu, cuda, cuda:N."""
    amp: bool = False
    """bf16 autocast of the forward passes on CUDA (no effect on the CPU)."""
    encoder: str | None = None
    """Pretrained visual-encoder file loaded before BC (`pirlnav pretrain-encoder`; OVRL-style
    layouts too); None starts from random weights."""
    semantic_aux: float = 0.0
    """Weight of the auxiliary loss that predicts, from the visual features, which objects each
    frame shows (`learn/semantic_aux.py`; not in the paper); 0 = off (the paper)."""
    distance_aux: float = 0.0
    """Weight of the auxiliary loss of the policy's goal-distance head (`learn/distance_aux.py`;
    the paper's section-7 guideline, not its agent); > 0 gives the policy the head
    (PolicyConfig.distance_head); 0 = off (the paper)."""
    frame_cache: bool = True
    """Render each demo frame once into DATA/frames and train from there (`learn/demo_frames.py`;
    the same batches bit for bit, so not part of a run's stamp); False replays the demos
    through the simulator on every pass, as before."""

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        for name in ("num_envs", "rollout_length", "num_minibatches", "total_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.num_envs % self.num_minibatches:
            raise ValueError(
                f"num_envs ({self.num_envs}) must be a multiple of "
                f"num_minibatches ({self.num_minibatches})"
            )
        if self.optimizer not in ("adam", "adamw"):
            raise ValueError(f"optimizer must be adam or adamw, got {self.optimizer!r}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        if self.stop_weight is not None and not self.stop_weight > 0:
            raise ValueError(f"stop_weight must be positive, got {self.stop_weight}")
        for name in ("semantic_aux", "distance_aux"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be at least 0, got {getattr(self, name)}")
        if self.seed < 0:  # numpy's generators refuse it later, without naming the field
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        from pirlnav.devices import resolve_device

        resolve_device(self.device)  # DeviceError (a ValueError): malformed, or no such device


@dataclass
class DaggerConfig(BCConfig):
    """BC's settings plus where DAgger starts and who drives; not in the paper."""

    init: str = ""
    """BC checkpoint .pt or run folder to start from, its network and policy preset ("" starts
    from random weights)."""
    total_steps: int = 1_000_000
    """Environment steps the learner drives (BC's default is for replaying demos)."""
    inflection_coef: float | None = None
    """Weight of the steps where the expert's label changes; None weighs them as any other
    (1: a driven episode's labels have no demo's inflection statistics)."""
    beta: float = 0.5
    """Probability that a step takes the expert's action instead of the policy's. 0 (the
    learner drives every step, as in DAgger's later iterations) made 83% of the labels turns
    towards a plan the policy cannot see, and the policy worse; 0.5 keeps the expert's plan
    coherent (docs/agent-v1.md)."""
    fe_style: str = "grid"
    """The labelling expert's settings (experts/frontier.FE_STYLES); `grid` made the demos."""
    lr: float = 2.5e-4
    """Peak learning rate, decayed linearly to 0 (lower than BC's 1e-3: it starts trained)."""

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        from pirlnav.experts.collect import check_fe_style

        super().validate()
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta must be in [0, 1], got {self.beta}")
        check_fe_style(self.fe_style)


@dataclass
class PPOConfig:
    """PPO / DD-PPO hyperparameters; defaults are the paper's (REFERENCE.md, paper Table 8)."""

    recipe: str = "pirlnav"
    """Finetune recipe (learn/finetune.py RECIPES): pirlnav, naive, critic-only, critic-decay,
    actor-warmup, vpt, dapg (pirlnav + a BC loss on `demos`; not in the paper) or
    pirlnav-encoder (the visual encoder trains too; not in the paper); `scratch` is PPO from
    random weights (`pirlnav ppo`)."""
    policy_preset: str = "tiny"
    """Policy preset when not loading BC weights (`scratch`; a BC checkpoint brings its own):
    tiny, small or paper (pirlnav.policy.config.PRESETS)."""
    num_envs: int = 16
    """Environments per worker (paper: 8 per GPU on 16 GPUs)."""
    rollout_length: int = 64
    """Steps per env per update (paper: 64)."""
    ppo_epochs: int = 2
    """Passes over each rollout (paper: 2; public code: 4)."""
    num_minibatches: int = 2
    """Groups of envs per epoch, one gradient step each (paper: 2)."""
    clip: float = 0.2
    """PPO ratio clip (paper: 0.2)."""
    gamma: float = 0.99
    """Discount (paper: 0.99)."""
    gae_lambda: float = 0.95
    """GAE lambda, the paper's tau (0.95)."""
    value_loss_coef: float = 0.5
    """Weight of 0.5 (R - V)^2 (paper: 0.5)."""
    entropy_coef: float = 0.01
    """Entropy bonus (public code: 0.01; VPT replaces it by the KL term)."""
    normalize_advantage: bool = False
    """Paper: no advantage normalisation."""
    max_grad_norm: float = 0.2
    """Gradient-norm clip (paper: 0.2)."""
    eps: float = 1e-5
    """Adam epsilon (paper: 1e-5)."""
    critic_lr: float = 2.5e-4
    """Critic rate in phase 1 and at the window's start (paper: 2.5e-4)."""
    final_lr: float = 1.5e-5
    """Actor and critic rate after the window; naive and VPT use it throughout (paper: 1.5e-5)."""
    scratch_lr: float = 2.5e-4
    """Rate of every group for PPO from scratch (habitat's PPO default)."""
    critic_until: float = PAPER_CRITIC_FRACTION
    """End of phase 1 / start of the window, env steps; <= 1 means a fraction of total_steps
    (default: the paper's 8M of 300M, as a fraction, so it holds at any run length)."""
    warmup_until: float = PAPER_WARMUP_FRACTION
    """End of the window, env steps, or a fraction (default: the paper's 12M of 300M)."""
    kl_coef: float = 0.2
    """VPT: rho at the start (paper: 0.2)."""
    kl_decay: float = 0.995
    """VPT: rho is multiplied by this after each update (paper: 0.995)."""
    sync_frac: float = 0.6
    """DD-PPO: preempt once this fraction of workers finished their rollout (paper: 0.6)."""
    demos: str | None = None
    """DAPG recipe: the demo dataset folder replayed for its BC loss."""
    bc_loss_coef: float = 0.1
    """DAPG: weight of the inflection-weighted BC loss at the start."""
    bc_loss_decay: float = 0.999
    """DAPG: the weight is multiplied by this after each update."""
    bc_envs: int = 16
    """DAPG: envs replaying demos, rollout_length steps per update, split into the PPO
    minibatches."""
    slack_reward: float = 0.0
    """Reward added every step (paper: none; the public code's -1e-3 is never read)."""
    distance_reward: float = 0.0
    """Weight of the decrease in geodesic distance to the goal per step (paper: 0, sparse
    success only; PPO from scratch here uses it as a reference, docs/agent-v1.md)."""
    elevation: bool = False
    """The policy also reads the `elevation` sensor (height above the start): a BC policy
    without it gains a zero-initialised GRU input (`policy.net.with_elevation`: it acts as
    before, and the GRU trains in every recipe); PPO from scratch gets its preset with it.
    Paper: off (Habitat's ObjectNav GPS is 2-D)."""
    total_steps: int = 1_000_000
    """Env steps of experience over all workers (paper: 300M)."""
    success_window: int = 100
    """Training episodes in the running success / SPL means."""
    checkpoint_every: int = 10
    """Updates between checkpoints (last.pt)."""
    keep_every: int = 0
    """Updates between kept checkpoints ckpt-STEP.pt (0: never)."""
    seed: int = 0
    """Seed of the weights (scratch), action sampling and episode order."""
    device: str = "auto"
    """Where the policy, rollouts and updates live: auto (CUDA when present), cpu, cuda or
    cuda:N; under DD-PPO auto and cuda mean cuda:LOCAL_RANK. The simulator renders on the CPU."""
    amp: bool = False
    """bf16 autocast of the forward passes on CUDA (losses in fp32); no effect on the CPU."""
    frame_cache: bool = True
    """DAPG: read the demos' frames from their frame cache (`learn/demo_frames.py`, as BC does;
    the same batches, so not part of a run's stamp) where the trainer is given a folder for it;
    False renders them by replay on every update."""

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        recipe(self.recipe)
        for name in (
            "num_envs",
            "rollout_length",
            "ppo_epochs",
            "num_minibatches",
            "total_steps",
            "success_window",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.seed < 0:  # numpy's generators refuse it later, without naming the field
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.num_envs < self.num_minibatches:
            raise ValueError(
                f"num_envs ({self.num_envs}) must be at least num_minibatches "
                f"({self.num_minibatches})"
            )
        from pirlnav.devices import device_name

        device_name(self.device)  # the name only: DD-PPO workers map it to their own GPU
        if not 0 < self.sync_frac <= 1:
            raise ValueError(f"sync_frac must be in (0, 1], got {self.sync_frac}")
        for name in ("gamma", "gae_lambda"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if min(self.critic_until, self.warmup_until) < 0:
            raise ValueError("critic_until and warmup_until must be >= 0")
        if recipe(self.recipe).critic_phase:
            for name in ("critic_until", "warmup_until"):
                at = resolve_steps(getattr(self, name), self.total_steps)
                if at >= self.total_steps:
                    raise ValueError(
                        f"{name} (--{name.replace('_', '-')}) is at step {at:,.0f}, at or past "
                        "the end of the run "
                        f"({self.total_steps:,} steps), so the actor would never train fully; "
                        f"give it as a fraction of the run (e.g. 0.1) or train longer"
                    )

    def resolved(self) -> PPOConfig:
        """A copy whose window boundaries are absolute env steps (fractions resolved against
        total_steps), as saved in a run's config.json, so a resume with other --steps keeps
        them where they were."""
        return replace(
            self,
            critic_until=resolve_steps(self.critic_until, self.total_steps),
            warmup_until=resolve_steps(self.warmup_until, self.total_steps),
        )


@dataclass
class PretrainConfig:
    """Encoder pretraining: frames, objective and optimiser."""

    policy_preset: str = "tiny"
    """Policy preset whose visual encoder (and resolution) is pretrained."""
    house_preset: str = "S"
    """House size preset of the train-split houses the frames come from."""
    houses: int = 100
    """Train-split houses to render frames in (the first N seeds of the split)."""
    frames: int = 16384
    """Frames rendered once and reused over the steps."""
    steps: int = 1000
    """Gradient steps."""
    batch: int = 256
    """Frames per step (each gives two views)."""
    lr: float = 1e-3
    """Peak Adam learning rate, cosine-decayed to 0 after a 5% warm-up."""
    weight_decay: float = 1e-5
    """Adam(W) weight decay."""
    momentum: float = 0.99
    """EMA rate of the target network (BYOL); 0 uses the online network itself (SimSiam)."""
    proj_hidden: int = 512
    """Hidden width of the projector and predictor MLPs."""
    proj_dim: int = 128
    """Output width of the projector and predictor."""
    crop_scale: float = 0.35
    """Smallest area fraction of the random resized crop."""
    flip: bool = False
    """Mirror half the views left-right (BYOL does). Off by default: navigation is not
    mirror-symmetric (TURN_LEFT vs TURN_RIGHT); measured, it did not change BC (both stuck)."""
    pitch_prob: float = 0.1
    """Fraction of frames with the camera tilted up or down by one LOOK step (30 degrees)."""
    seed: int = 0
    """Seed of the poses, weights, augmentations and batches."""

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        for name in ("houses", "frames", "steps", "batch", "proj_hidden", "proj_dim"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"pretrain {name} must be at least 1, got {getattr(self, name)}")
        if self.batch < 2:
            raise ValueError(f"pretrain batch must be at least 2 (batch norm), got {self.batch}")
        if not 0.0 <= self.momentum < 1.0:
            raise ValueError(f"pretrain momentum must be in [0, 1), got {self.momentum}")
        if not 0.0 < self.crop_scale <= 1.0 or not 0.0 <= self.pitch_prob <= 1.0:
            raise ValueError("pretrain crop_scale must be in (0, 1] and pitch_prob in [0, 1]")
        if not self.lr > 0:
            raise ValueError(f"pretrain lr must be positive, got {self.lr}")
