"""Self-supervised pretraining of the policy's visual encoder on frames of the embedded houses.

The paper starts from OVRL's encoder (REFERENCE.md "Policy"): DINO, self-supervised, on frames
of the training scenes. This is the CPU-sized analogue. Frames are rendered once, from random
navigable poses in train-split houses at the policy's resolution, into a uint8 array; then
BYOL (Grill et al. 2020) trains the encoder: two augmented views of each frame go through
the online encoder + projector + predictor and through a target encoder + projector that is
an exponential moving average of the online one (stop-gradient), and the loss is the cosine
distance between them. A momentum of 0 makes the target the online network itself, which is
SimSiam. No labels are used anywhere.

Collapse (every frame mapped to one point) also gives a zero loss, so each logged step carries
the per-dimension std of the L2-normalised projections: about 1/sqrt(dim) when the embeddings
spread over the sphere, 0 when collapsed.

The file written is `{"state_dict": encoder weights, "meta": ...}`, the layout
`pirlnav.policy.net.load_pretrained_encoder` reads, and a json beside it says what made it.

Measured (tiny preset, 1,500 FE demos, seed 0): BC from these encoders (with or without flips,
with or without crops) stayed at the majority action for 1M steps (training accuracy 0.41,
random init 0.67), though the same file path with random-init weights trains as random init
does. Not yet a lever: the cause is open.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from pirlnav.config import SimConfig
from pirlnav.layout import houses_dir
from pirlnav.learn.configs import PretrainConfig
from pirlnav.policy.augment import augment
from pirlnav.policy.config import PolicyConfig
from pirlnav.policy.config import preset as policy_preset
from pirlnav.policy.encoders import VisualEncoder, init_encoder, make_encoder
from pirlnav.policy.fused_augment import augment_frames, can_fuse
from pirlnav.sim.house import House

# -- frames -----------------------------------------------------------------------------------


def sample_poses(
    node_pos: list[np.ndarray],
    n: int,
    rng: np.random.Generator,
    camera_height: float,
    pitch_prob: float,
    voxel_size: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """n random camera poses over houses whose navigable node positions are `node_pos[k]`
    (m_k, 3): house index (n,), camera position (n, 3), yaw (n,) uniform, pitch (n,) 0 or
    +-30 degrees with probability `pitch_prob`. Houses are drawn uniformly, then a node."""
    counts = np.array([len(p) for p in node_pos], np.int64)
    if (counts == 0).any():
        raise ValueError(f"house {int(np.argmin(counts))} has no navigable node")
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    every = np.concatenate(node_pos)
    house = rng.integers(len(node_pos), size=n)
    node = offsets[house] + np.floor(rng.random(n) * counts[house]).astype(np.int64)
    pos = every[node].copy()
    pos[:, [0, 2]] += rng.uniform(-0.45, 0.45, (n, 2)) * voxel_size  # within the node's column
    pos[:, 1] += camera_height
    yaw = rng.uniform(-math.pi, math.pi, n)
    tilt = rng.random(n) < pitch_prob
    angle = math.radians(SimConfig.tilt_angle)
    pitch = np.where(tilt, np.where(rng.random(n) < 0.5, angle, -angle), 0.0)
    return house, pos, yaw, pitch


def render_frames(
    houses: list[House],
    n: int,
    size: int,
    rng: np.random.Generator,
    sim: SimConfig | None = None,
    pitch_prob: float = 0.1,
    chunk: int = 1024,
    progress: bool = True,
) -> np.ndarray:
    """n RGB frames uint8 (n, size, size, 3) from random navigable poses in `houses`, rendered
    by the batched renderer, `chunk` cameras per call."""
    from tqdm import tqdm

    from pirlnav.sim.navmesh import build_navgrid
    from pirlnav.sim.render import Renderer
    from pirlnav.sim.world import build_world_bank

    sim = sim or SimConfig()
    if not houses:
        raise ValueError("no houses to render frames in")
    navs = [build_navgrid(h, sim.agent_radius, sim.agent_height, sim.max_climb) for h in houses]
    node_pos = [nav.node_positions(np.flatnonzero(nav.navigable.ravel())) for nav in navs]
    house, pos, yaw, pitch = sample_poses(
        node_pos, n, rng, sim.camera_height, pitch_prob, navs[0].voxel_size
    )
    renderer = Renderer(build_world_bank(houses), size, size, sim.hfov)
    frames = np.empty((n, size, size, 3), np.uint8)
    out = None
    for lo in tqdm(range(0, n, chunk), desc="render", unit="chunk", disable=not progress):
        hi = min(n, lo + chunk)
        out = renderer.render(
            house[lo:hi],
            pos[lo:hi],
            yaw[lo:hi],
            pitch[lo:hi],
            out if out is not None and len(out["rgb"]) == hi - lo else None,
        )
        frames[lo:hi] = out["rgb"]
    return frames


# -- augmentation -----------------------------------------------------------------------------


def random_resized_crop(
    x: Tensor, min_scale: float, generator: torch.Generator, flip: bool = True
) -> Tensor:
    """Per-image random crop of area fraction in [min_scale, 1] and aspect ratio in [3/4, 4/3],
    mirrored left-right half the time when `flip`, resized back to x's size (bilinear):
    (B, C, H, W) float."""
    n = x.shape[0]
    r = torch.rand(n, 5, generator=generator)
    area = min_scale + (1.0 - min_scale) * r[:, 0]
    ratio = torch.exp(math.log(3 / 4) + (math.log(4 / 3) - math.log(3 / 4)) * r[:, 1])
    sx = (area * ratio).sqrt().clamp(max=1.0)
    sy = (area / ratio).sqrt().clamp(max=1.0)
    tx = (2 * r[:, 2] - 1) * (1 - sx)
    ty = (2 * r[:, 3] - 1) * (1 - sy)
    flip = torch.where(r[:, 4] < 0.5, -1.0, 1.0) if flip else torch.ones(n)
    theta = torch.zeros(n, 2, 3)
    theta[:, 0, 0], theta[:, 0, 2] = sx * flip, tx
    theta[:, 1, 1], theta[:, 1, 2] = sy, ty
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)


def random_grayscale(x: Tensor, p: float, generator: torch.Generator) -> Tensor:
    """RGB (B, 3, H, W) replaced by its luma in each channel with probability p per image."""
    gray = (x * torch.tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)).sum(1, keepdim=True)
    pick = (torch.rand(x.shape[0], generator=generator) < p).view(-1, 1, 1, 1)
    return torch.where(pick, gray.expand_as(x), x)


def make_view(
    frames: Tensor,
    cfg: PolicyConfig,
    encoder: VisualEncoder,
    crop_scale: float,
    g: torch.Generator,
    flip: bool = False,
) -> Tensor:
    """One augmented view of uint8 frames (B, H, W, 3), ready for `encoder.encode`: random
    resized crop (+ flip) and random grayscale, then the policy's own colour jitter and random
    shift and the encoder's normalisation (one fused numba pass on CPU, as in BC)."""
    x = frames.permute(0, 3, 1, 2).float().div_(255.0)
    x = random_grayscale(random_resized_crop(x, crop_scale, g, flip), 0.2, g)
    u8 = x.mul_(255.0).round_().clamp_(0, 255).to(torch.uint8).permute(0, 2, 3, 1)
    if can_fuse(u8, encoder.image_size):
        return augment_frames(
            u8, g, cfg.jitter, cfg.shift_pad_px, encoder.scale, encoder.shift, channels_last=True
        )
    x = augment(u8.permute(0, 3, 1, 2).float().div_(255.0), g, cfg.jitter, cfg.shift_pad_px)
    return encoder.prepare(x)


# -- objective --------------------------------------------------------------------------------


def mlp(cin: int, hidden: int, cout: int) -> nn.Sequential:
    """Linear - BatchNorm - ReLU - Linear, BYOL's projector / predictor shape."""
    return nn.Sequential(
        nn.Linear(cin, hidden),
        nn.BatchNorm1d(hidden),
        nn.ReLU(inplace=True),
        nn.Linear(hidden, cout),
    )


def cosine_loss(p: Tensor, z: Tensor) -> Tensor:
    """1 - cos(p, z), averaged over the batch; z is a target (no gradient flows into it)."""
    return 1.0 - F.cosine_similarity(p, z.detach(), dim=1).mean()


def embedding_std(z: Tensor) -> float:
    """Mean over dimensions of the batch std of L2-normalised z: about 1/sqrt(dim) when spread
    over the sphere, 0 when collapsed."""
    return float(F.normalize(z.detach(), dim=1).std(0).mean())


class EncoderPretrainer:
    """BYOL (SimSiam at momentum 0) on a frame array, training a policy-shaped visual encoder."""

    def __init__(self, cfg: PretrainConfig, policy_cfg: PolicyConfig, frames: np.ndarray):
        cfg.validate()
        if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            raise ValueError(
                f"frames must be uint8 (N, H, W, 3), got {frames.dtype} {frames.shape}"
            )
        self.cfg, self.policy_cfg = cfg, policy_cfg
        self.frames = torch.from_numpy(frames)
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.encoder: VisualEncoder = make_encoder(policy_cfg)
        init_encoder(self.encoder, self.generator)
        d = self.encoder.output_size
        self.projector = mlp(d, cfg.proj_hidden, cfg.proj_dim)
        self.predictor = mlp(cfg.proj_dim, cfg.proj_hidden, cfg.proj_dim)
        for head in (self.projector, self.predictor):
            for m in head.modules():
                if isinstance(m, nn.Linear):  # seeded, not torch's global generator
                    nn.init.kaiming_uniform_(m.weight, a=math.sqrt(5), generator=self.generator)
                    nn.init.uniform_(
                        m.bias,
                        -1 / math.sqrt(m.in_features),
                        1 / math.sqrt(m.in_features),
                        generator=self.generator,
                    )
        self.online = nn.Sequential(self.encoder, self.projector)
        self.target = copy.deepcopy(self.online).requires_grad_(False)
        params = list(self.online.parameters()) + list(self.predictor.parameters())
        self.optimizer = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
        warm = max(1, cfg.steps // 20)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer,
            lambda s: (
                (s + 1) / warm
                if s < warm
                else 0.5 * (1 + math.cos(math.pi * (s - warm) / max(1, cfg.steps - warm)))
            ),
        )
        self.step_count = 0

    @torch.no_grad()
    def _update_target(self) -> None:
        """target <- m target + (1 - m) online (parameters; BN statistics copied)."""
        m = self.cfg.momentum
        for t, o in zip(self.target.parameters(), self.online.parameters()):
            t.mul_(m).add_(o.detach(), alpha=1 - m)
        for t, o in zip(self.target.buffers(), self.online.buffers()):
            t.copy_(o)

    def step(self) -> dict[str, float]:
        """One gradient step on a random batch of frames: {"loss", "std"}."""
        cfg, g = self.cfg, self.generator
        idx = torch.randint(0, len(self.frames), (cfg.batch,), generator=g)
        batch = self.frames[idx]
        views = torch.cat(
            [
                make_view(batch, self.policy_cfg, self.encoder, cfg.crop_scale, g, cfg.flip)
                for _ in "12"
            ]
        )
        views = views.contiguous(memory_format=torch.channels_last)  # faster convs on CPU
        self.online.train()
        z = self.projector(self.encoder.encode(views))
        p = self.predictor(z)
        with torch.no_grad():
            zt = self.target[1](self.target[0].encode(views)) if cfg.momentum > 0 else z
        b = cfg.batch
        # Symmetric: view 1's prediction of view 2's target and the other way round.
        loss = 0.5 * (cosine_loss(p[:b], zt[b:]) + cosine_loss(p[b:], zt[:b]))
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.scheduler.step()
        self._update_target()
        self.step_count += 1
        return {"loss": float(loss.detach()), "std": embedding_std(z[:b])}


def encoder_file_state(encoder: VisualEncoder, meta: dict) -> dict:
    """What `save_encoder` writes: the encoder's weights under `state_dict`, keys as the
    policy's `visual_encoder` names them, and plain metadata."""
    return {
        "state_dict": {k: v.detach().clone() for k, v in encoder.state_dict().items()},
        "meta": meta,
    }


def save_encoder(path: str | Path, encoder: VisualEncoder, meta: dict) -> Path:
    """Write the encoder weights (atomically) and PATH.json with `meta` beside them."""
    from pirlnav.atomic import write_text_atomic
    from pirlnav.layout import save_atomic

    path = Path(path)
    save_atomic(encoder_file_state(encoder, meta), path)
    write_text_atomic(path.with_suffix(".json"), json.dumps(meta, indent=1) + "\n")
    return path


def check_encoder_file(path: str | Path, preset: str) -> None:
    """Load `path` onto a fresh policy of `preset`, so that a bad file fails before any work:
    ValueError in one line naming the file (torch's own messages run over many lines)."""
    from pirlnav.policy.net import ObjectNavPolicy, load_pretrained_encoder

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: encoder file is missing")
    try:
        load_pretrained_encoder(ObjectNavPolicy(policy_preset(preset)), path)
    except ValueError as e:
        if "\n" not in str(e):
            raise
        cause = type(e.__cause__).__name__ if e.__cause__ is not None else "error"
        raise ValueError(f"{path}: not a readable encoder checkpoint ({cause})") from e


def train_houses(
    data_dir: str | Path, house_preset: str, n: int, benchmark: str = "v2"
) -> list[House]:
    """The first n train-split houses of a preset made by `benchmark`'s house generator,
    generated into (or read from) DATA/houses."""
    from pirlnav.sim.generate import load_or_generate
    from pirlnav.task.benchmark import get_benchmark
    from pirlnav.task.episodes import split_seeds

    version = get_benchmark(benchmark).generator
    return [
        load_or_generate(houses_dir(data_dir), house_preset, s, version=version)
        for s in split_seeds("train", n)
    ]


def pretrain_encoder(
    cfg: PretrainConfig,
    houses: list[House],
    out: str | Path,
    progress: bool = True,
    policy_cfg: PolicyConfig | None = None,
) -> dict:
    """Render `cfg.frames` frames in `houses`, pretrain the visual encoder of
    `cfg.policy_preset` (or `policy_cfg`) for `cfg.steps` steps, write it to `out`; returns the
    metadata written."""
    from tqdm import tqdm

    cfg.validate()
    policy_cfg = policy_cfg or policy_preset(cfg.policy_preset)
    t0 = time.time()
    rng = np.random.default_rng(cfg.seed)
    frames = render_frames(
        houses, cfg.frames, policy_cfg.image_size, rng, pitch_prob=cfg.pitch_prob, progress=progress
    )
    t_render = time.time() - t0
    trainer = EncoderPretrainer(cfg, policy_cfg, frames)
    history, recent = [], []
    every = max(1, cfg.steps // 50)
    bar = tqdm(range(cfg.steps), desc="pretrain", unit="step", disable=not progress)
    for s in bar:
        m = trainer.step()
        recent = (recent + [m["loss"]])[-every:]
        if s % every == 0 or s == cfg.steps - 1:
            history.append({"step": s + 1, "loss": round(m["loss"], 5), "std": round(m["std"], 5)})
            bar.set_postfix(loss=f"{m['loss']:.4f}", std=f"{m['std']:.4f}")
    meta = {
        "objective": "simsiam" if cfg.momentum == 0 else "byol",
        **asdict(cfg),
        "house_names": [h.name for h in houses],
        "image_size": policy_cfg.image_size,
        "encoder": policy_cfg.encoder,
        "final_loss": float(np.mean(recent)),
        "final_std": history[-1]["std"],
        "std_if_spread": 1 / math.sqrt(cfg.proj_dim),
        "render_seconds": round(t_render, 2),
        "seconds": round(time.time() - t0, 2),
        "history": history,
    }
    save_encoder(out, trainer.encoder, meta)
    return meta
