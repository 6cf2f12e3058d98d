"""Which torch device a trainer or evaluator runs on: `auto`, `cpu`, `cuda` or `cuda:N`.

The simulator always renders on the CPU; the policy, rollouts and updates live on this device.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # torch loads when a device is resolved: the command line's --help stays fast
    import torch

DEVICE_CHOICES = "auto, cpu, cuda or cuda:N"


class DeviceError(ValueError):
    """A device that is malformed or not present on this machine."""


def device_name(spec) -> str:
    """`spec` as auto, cpu, cuda or cuda:N (lower case), without asking torch whether it
    exists; DeviceError (one line) for a malformed name."""
    text = str(spec).strip().lower()
    if text in ("auto", "cpu", "cuda") or (text.startswith("cuda:") and text[5:].isdigit()):
        return text
    raise DeviceError(f"device {spec!r}: expected {DEVICE_CHOICES}")


def resolve_device(spec: str | torch.device = "auto") -> torch.device:
    """The torch.device for `spec`; `auto` is CUDA when available, else the CPU.

    DeviceError (one line) for a malformed name, CUDA asked for where there is none, or a GPU
    index past the last one.
    """
    import torch

    text = device_name(spec)
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if text == "cpu":
        return torch.device("cpu")
    index = text.partition(":")[2]  # cuda or cuda:N from here on
    if not torch.cuda.is_available():
        raise DeviceError(
            f"device {spec!r}: CUDA is not available on this machine (use --device cpu or auto)"
        )
    if index and int(index) >= torch.cuda.device_count():
        raise DeviceError(
            f"device {spec!r}: this machine has {torch.cuda.device_count()} CUDA device(s)"
        )
    return torch.device(text if index else "cuda")


def autocast(device: torch.device, amp: bool):
    """bf16 autocast on CUDA when `amp`, else a no-op context (CPU runs stay in fp32)."""
    import torch

    return torch.autocast("cuda", dtype=torch.bfloat16, enabled=amp and device.type == "cuda")
