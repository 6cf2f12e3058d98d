"""PPO's device plumbing: an explicit CPU equals the default, bad devices are one line,
checkpoints move between devices, and (on a CUDA machine) a GPU run matches the CPU's."""

import io

import pytest
import torch

from pirlnav.devices import DeviceError
from pirlnav.learn.configs import PPOConfig
from pirlnav.learn.ppo import PPOTrainer


def small(**kw):
    base = dict(
        num_envs=4, rollout_length=8, total_steps=4 * 8 * 10, critic_until=0.1, warmup_until=0.2
    )
    return PPOConfig(**{**base, **kw})


def params(trainer):
    return torch.cat([p.detach().cpu().flatten() for p in trainer.policy.parameters()])


def test_explicit_cpu_equals_the_default_on_this_machine(ppo_world):
    w = ppo_world
    runs = {}
    for device in ("cpu", "auto"):
        tr = PPOTrainer(small(device=device, amp=True), w["dataset"], w["houses"], w["bc"])
        runs[device] = [tr.train_update()["value_loss"] for _ in range(2)], params(tr)
        assert tr.storage.rewards.device == tr.device
    if not torch.cuda.is_available():
        assert runs["cpu"][0] == runs["auto"][0] and torch.equal(runs["cpu"][1], runs["auto"][1])


def test_bad_devices_are_one_line_value_errors(ppo_world):
    w = ppo_world
    with pytest.raises(DeviceError, match="expected auto, cpu, cuda or cuda:N"):
        small(device="tpu").validate()
    if not torch.cuda.is_available():
        with pytest.raises(DeviceError, match="CUDA is not available") as exc:
            PPOTrainer(small(device="cuda"), w["dataset"], w["houses"], w["bc"])
        assert isinstance(exc.value, ValueError) and "\n" not in str(exc.value)


cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")


@cuda
def test_cuda_run_matches_the_cpu_and_resumes_on_either(ppo_world):
    """The same seed on the GPU: actions are sampled on the CPU generator, so one update
    ends close to the CPU run's weights (TF32 convolutions differ a little); a GPU checkpoint
    resumes on the CPU and on the GPU."""
    w = ppo_world
    cpu = PPOTrainer(small(device="cpu"), w["dataset"], w["houses"], w["bc"])
    gpu = PPOTrainer(small(device="cuda"), w["dataset"], w["houses"], w["bc"])
    assert next(gpu.policy.parameters()).is_cuda and gpu.storage.obs == {}  # cached features
    cpu.train_update()
    gpu.train_update()
    assert torch.allclose(params(cpu), params(gpu), atol=1e-3)
    blob = io.BytesIO()
    torch.save(gpu.state_dict(), blob)
    for device in ("cpu", "cuda"):
        blob.seek(0)
        tr = PPOTrainer(small(device=device), w["dataset"], w["houses"], w["bc"])
        tr.load_state_dict(torch.load(blob, map_location="cpu", weights_only=False))
        assert tr.steps == gpu.steps and next(tr.policy.parameters()).device.type == device
        tr.train_update()  # the optimiser's state moved with it


@cuda
def test_cuda_amp_and_scratch_encode_frames_on_the_gpu(ppo_world):
    w = ppo_world
    tr = PPOTrainer(small(recipe="scratch", device="cuda", amp=True), w["dataset"], w["houses"])
    m = tr.train_update()
    assert tr.storage.obs["rgb"].is_cuda and torch.isfinite(torch.tensor(m["value_loss"]))
    assert tr.collector.to_device.pinned["rgb"].is_pinned()
