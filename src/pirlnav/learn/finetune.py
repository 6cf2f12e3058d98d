"""Finetune recipes: what trains when, at which learning rate (REFERENCE.md "RL finetuning").

A recipe is data, not a trainer: where the weights come from, how the critic starts, whether
phase 1 (critic only) runs, how the critic and actor rates move over the transition window,
and whether VPT's KL term replaces the entropy bonus. `LRSchedule` is a recipe with its window
and rates resolved once; `learning_rates` turns it and the env steps done so far into one rate
per parameter group; a rate of 0 freezes the group.

The window is [critic_until, warmup_until] in env steps (paper: 8M, 12M). Values <= 1 are
fractions of the run's total steps, so short runs keep the paper's shape.

    pirlnav       critic phase, then critic 2.5e-4 -> 1.5e-5 and actor 0 -> 1.5e-5 over the window
    naive         random critic; actor, RNN and critic at 1.5e-5 from step 0
    critic-only   critic phase, then everything at 1.5e-5 at once   (Table 2 "+ critic learning")
    critic-decay  critic phase, critic decays over the window, actor at 1.5e-5 at once
    actor-warmup  critic phase, actor warms up over the window, critic at 1.5e-5 at once
    vpt           zero critic, everything at 1.5e-5, entropy -> rho * KL(pi_BC || pi)
    dapg          pirlnav's schedule + bc_loss_coef * BC loss on replayed demos (not the paper's)
    pirlnav-encoder  pirlnav's schedule, the encoder and embeddings training at the actor's
                  rate (an ablation of the paper's frozen encoder; not the paper's)
    scratch       random weights, everything trains (encoder included) at the PPO rate

Throughout every other BC recipe the visual encoder and the non-visual embeddings stay frozen
(paper footnote: more stable); the RNN, shared by actor and critic, takes the lower of their
rates. A trained encoder cannot reuse the rollout's stored features, so its updates encode the
frames again (slower).
"""

from __future__ import annotations

from dataclasses import dataclass

GROUPS = ("visual_encoder", "embeddings", "rnn", "actor", "critic")


@dataclass(frozen=True)
class Recipe:
    """One finetuning method of the paper's Table 2 (or PPO from scratch)."""

    name: str
    summary: str
    from_bc: bool = True
    critic_init: str = "near_zero"
    """`near_zero` (N(0, 1e-3^2), PIRLNav), `zero` (VPT) or `random` (the network's init)."""
    critic_phase: bool = True
    """Train only the critic until critic_until."""
    critic_decay: bool = True
    """Critic rate decays linearly over the window (else drops to the final rate at its start)."""
    actor_warmup: bool = True
    """Actor rate ramps linearly from 0 over the window (else jumps to the final rate)."""
    kl_to_bc: bool = False
    """VPT: replace the entropy bonus by rho * KL(pi_BC || pi)."""
    frozen: tuple[str, ...] = ("visual_encoder", "embeddings")
    bc_loss: bool = False
    """DAPG-style: add a BC loss on replayed demos to the PPO loss (not in the paper)."""


RECIPES = {
    r.name: r
    for r in (
        Recipe("pirlnav", "critic learning, then critic decay and actor warm-up (PIRLNav)"),
        Recipe(
            "naive",
            "random critic, everything trains from the start",
            critic_init="random",
            critic_phase=False,
        ),
        Recipe("critic-only", "+ critic learning", critic_decay=False, actor_warmup=False),
        Recipe("critic-decay", "+ critic learning, critic decay", actor_warmup=False),
        Recipe("actor-warmup", "+ critic learning, actor warm-up", critic_decay=False),
        Recipe(
            "vpt",
            "zero critic, KL to the BC policy instead of entropy (VPT)",
            critic_init="zero",
            critic_phase=False,
            kl_to_bc=True,
        ),
        Recipe(
            "dapg",
            "PIRLNav's schedule plus a decaying BC loss on replayed demos (DAPG-"
            "style; not in the paper)",
            bc_loss=True,
        ),
        Recipe(
            "pirlnav-encoder",
            "PIRLNav's schedule with the visual encoder and embeddings "
            "training at the actor's rate (an ablation of the paper's frozen encoder; not "
            "in the paper)",
            frozen=(),
        ),
        Recipe(
            "scratch",
            "PPO from random weights, every group trains",
            from_bc=False,
            critic_init="random",
            critic_phase=False,
            frozen=(),
        ),
    )
}


def recipe(name: str) -> Recipe:
    """The recipe called `name`; ValueError lists the known ones."""
    if name not in RECIPES:
        raise ValueError(f"unknown recipe {name!r}; expected one of {', '.join(RECIPES)}")
    return RECIPES[name]


def resolve_steps(value: float, total_steps: int) -> float:
    """A window boundary in env steps: values <= 1 are fractions of `total_steps`."""
    return value * total_steps if value <= 1 else value


@dataclass(frozen=True)
class LRSchedule:
    """A run's learning-rate schedule, resolved once: the recipe, the window in absolute env
    steps, and the three rates (paper: critic 2.5e-4, final 1.5e-5; scratch 2.5e-4)."""

    recipe: Recipe
    critic_until: float
    """End of phase 1 / start of the window, env steps."""
    warmup_until: float
    """End of the window, env steps (at least critic_until)."""
    critic_lr: float
    final_lr: float
    scratch_lr: float

    @classmethod
    def build(
        cls,
        recipe_name: str,
        total_steps: int,
        critic_until: float,
        warmup_until: float,
        critic_lr: float,
        final_lr: float,
        scratch_lr: float,
    ) -> LRSchedule:
        """A schedule whose fractional boundaries (<= 1) are resolved against total_steps."""
        c0 = resolve_steps(critic_until, total_steps)
        c1 = max(resolve_steps(warmup_until, total_steps), c0)
        return cls(recipe(recipe_name), c0, c1, critic_lr, final_lr, scratch_lr)

    @classmethod
    def from_config(cls, cfg) -> LRSchedule:
        """The schedule of a PPOConfig (or any object with its field names)."""
        return cls.build(
            cfg.recipe,
            cfg.total_steps,
            cfg.critic_until,
            cfg.warmup_until,
            cfg.critic_lr,
            cfg.final_lr,
            cfg.scratch_lr,
        )


def learning_rates(schedule: LRSchedule, step: float) -> dict[str, float]:
    """The learning rate of every parameter group after `step` env steps (0 = frozen)."""
    r, s = schedule.recipe, schedule
    if not r.from_bc:
        return {g: (0.0 if g in r.frozen else s.scratch_lr) for g in GROUPS}
    c0, c1 = s.critic_until, s.warmup_until
    if not r.critic_phase:
        actor = critic = s.final_lr
    elif step < c0:
        actor, critic = 0.0, s.critic_lr
    else:
        frac = 1.0 if c1 <= c0 else min(1.0, (step - c0) / (c1 - c0))
        critic = s.critic_lr * (1 - frac) + s.final_lr * frac if r.critic_decay else s.final_lr
        actor = s.final_lr * frac if r.actor_warmup else s.final_lr
    rates = {
        "actor": actor,
        "critic": critic,
        "rnn": min(actor, critic),
        "visual_encoder": actor,
        "embeddings": actor,
    }
    return {g: (0.0 if g in r.frozen else rates[g]) for g in GROUPS}
