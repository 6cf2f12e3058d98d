"""The learning half of PPO: the clipped surrogate with its value, entropy, KL-to-BC and DAPG
terms, the optimiser, gradient clipping and the per-group learning rates.

`PPOUpdater.learn` runs `ppo_epochs` passes over `num_minibatches` groups of envs of one stored
rollout. Each minibatch minimises

    -clipped surrogate + value_loss_coef * 0.5 (R - V)^2 - entropy_coef * H(pi)
    (VPT: + rho * KL(pi_BC || pi) instead of the entropy term; DAPG: + bc_coef * BC loss)

(REFERENCE.md "RL finetuning"). Under DD-PPO the gradients are averaged over workers weighted
by the steps each one collected (`learn/distributed.py`), then clipped, then applied.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from pirlnav.devices import autocast
from pirlnav.learn.bc import bc_loss
from pirlnav.learn.finetune import GROUPS
from pirlnav.learn.rollout import RolloutStorage, gae
from pirlnav.policy.net import ObjectNavPolicy

LOSS_METRICS = (
    "policy_loss",
    "value_loss",
    "entropy",
    "kl_bc",
    "clip_frac",
    "approx_kl",
    "grad_norm",
    "bc_loss",
)


def kl_divergence(bc_logits: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """KL(pi_BC || pi) per step over the last axis; differentiable in `logits` (VPT's term; the
    public code computes it under no_grad, so it never shapes the policy)."""
    bc_logp = F.log_softmax(bc_logits, -1)
    return (bc_logp.exp() * (bc_logp - F.log_softmax(logits, -1))).sum(-1)


def clipped_surrogate(
    logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor, clip: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """PPO's policy loss -mean(min(r A, clip(r, 1 - clip, 1 + clip) A)) and the ratios r."""
    ratio = torch.exp(logp - old_logp)
    surrogate = torch.min(ratio * adv, ratio.clamp(1 - clip, 1 + clip) * adv)
    return -surrogate.mean(), ratio


class PPOUpdater:
    """The optimiser of one policy and the PPO update of a stored rollout; see the module doc.

    `cfg` is a PPOConfig; `generator` (CPU) shuffles the minibatches (the collector samples
    actions from the same one, so a run is one random stream per worker); `workers` is the
    data-parallel layer.
    """

    def __init__(
        self,
        cfg,
        policy: ObjectNavPolicy,
        bc_policy: ObjectNavPolicy | None,
        cache_features: bool,
        generator: torch.Generator,
        workers,
        device: torch.device,
        amp: bool = False,
    ):
        self.cfg, self.policy, self.bc_policy = cfg, policy, bc_policy
        self.cache_features, self.generator, self.workers = cache_features, generator, workers
        self.device, self.amp = device, amp
        groups = policy.parameter_groups()
        self.optimizer = torch.optim.Adam(
            [{"params": groups[g], "name": g, "lr": 0.0} for g in GROUPS], lr=0.0, eps=cfg.eps
        )
        self.rho = cfg.kl_coef  # VPT's KL weight, decayed after each update
        self.bc_coef = cfg.bc_loss_coef  # DAPG's BC-loss weight, decayed after each update

    def apply_rates(self, rates: dict[str, float]) -> None:
        """Set each group's learning rate; a group at rate 0 gets no gradient at all."""
        for group in self.optimizer.param_groups:
            lr = rates[group["name"]]
            group["lr"] = lr
            for p in group["params"]:
                p.requires_grad_(lr > 0)

    def evaluate_actions(self, st: RolloutStorage, envs: torch.Tensor, t_len: int):
        """Logits and values (T, n, .) of the stored steps of `envs`, with gradients (fp32)."""
        p = self.policy
        masks = st.masks[:t_len, envs]
        with autocast(self.device, self.amp):
            if self.cache_features:
                x = st.features[:t_len, envs]
            else:
                flat = {k: v[:t_len, envs].flatten(0, 1) for k, v in st.obs.items()}
                x = p.embed(flat, st.prev_actions[:t_len, envs].flatten(), masks.flatten())
                x = x.view(t_len, len(envs), -1)
            logits, values, _ = p.heads(x, masks, st.hidden0[:, envs])
        return logits.float(), values[..., 0].float()

    def learn(
        self,
        st: RolloutStorage,
        next_value: torch.Tensor,
        demo_batch: dict | None = None,
        demo_hidden: torch.Tensor | None = None,
    ) -> dict[str, float]:
        """PPO epochs over the rollout in `st` bootstrapped by `next_value` (N,), plus the
        DAPG BC loss on `demo_batch` from `demo_hidden` (updated in place with the last
        epoch's final states); returns this worker's mean losses."""
        cfg, p = self.cfg, self.policy
        demo_chunks = (
            np.array_split(np.arange(cfg.bc_envs), cfg.num_minibatches)
            if demo_batch is not None
            else []
        )
        t_len = st.t
        adv, returns = gae(
            st.rewards[:t_len],
            st.values[:t_len],
            st.dones[:t_len],
            next_value,
            cfg.gamma,
            cfg.gae_lambda,
        )
        if cfg.normalize_advantage:
            adv = (adv - adv.mean()) / (adv.std() + 1e-5)
        trainable = [q for q in p.parameters() if q.requires_grad]
        sums = dict.fromkeys(LOSS_METRICS, 0.0)
        count = 0
        for _ in range(cfg.ppo_epochs):
            order = torch.randperm(st.n, generator=self.generator)
            for envs in order.tensor_split(cfg.num_minibatches):
                envs = envs.to(self.device)
                logits, values = self.evaluate_actions(st, envs, t_len)
                logp_all = F.log_softmax(logits, -1)
                logp = logp_all.gather(-1, st.actions[:t_len, envs][..., None])[..., 0]
                old_logp = st.logprobs[:t_len, envs]
                policy_loss, ratio = clipped_surrogate(logp, old_logp, adv[:, envs], cfg.clip)
                value_loss = 0.5 * (returns[:, envs] - values).pow(2).mean()
                entropy = -(logp_all.exp() * logp_all).sum(-1).mean()
                loss = policy_loss + cfg.value_loss_coef * value_loss
                kl_bc = torch.zeros((), device=self.device)
                if self.bc_policy is not None:
                    kl_bc = kl_divergence(st.bc_logits[:t_len, envs], logits).mean()
                    loss = loss + self.rho * kl_bc
                else:
                    loss = loss - cfg.entropy_coef * entropy
                demo_loss = torch.zeros((), device=self.device)
                if demo_chunks:
                    chunk = demo_chunks[count % len(demo_chunks)]
                    demo_loss, _, _, h, _ = bc_loss(p, demo_batch, chunk, demo_hidden[:, chunk])
                    loss = loss + self.bc_coef * demo_loss
                    if count >= len(demo_chunks) * (cfg.ppo_epochs - 1):  # the last epoch's
                        demo_hidden[:, chunk] = h.detach()
                self.optimizer.zero_grad(set_to_none=True)
                if trainable:
                    loss.backward()
                    # the loss is a mean over this minibatch's steps: weight it by their count
                    self.workers.all_reduce_grads(trainable, float(t_len * len(envs)))
                    norm = torch.nn.utils.clip_grad_norm_(trainable, cfg.max_grad_norm)
                    self.optimizer.step()
                    sums["grad_norm"] += float(norm)
                with torch.no_grad():
                    sums["policy_loss"] += float(policy_loss)
                    sums["value_loss"] += float(value_loss)
                    sums["entropy"] += float(entropy)
                    sums["kl_bc"] += float(kl_bc)
                    sums["bc_loss"] += float(demo_loss)
                    sums["clip_frac"] += float(((ratio - 1).abs() > cfg.clip).float().mean())
                    sums["approx_kl"] += float((old_logp - logp).mean())
                count += 1
        return {k: v / count for k, v in sums.items()}

    def decay(self, kl: bool, bc: bool) -> None:
        """After an update: VPT's rho and (when its loss ran) DAPG's BC weight decay."""
        if kl:
            self.rho *= self.cfg.kl_decay
        if bc:
            self.bc_coef *= self.cfg.bc_loss_decay
