"""Numpy arrays from the simulator (always on the CPU) to tensors on the policy's device.

On CUDA each array is copied into a pinned (page-locked) host buffer kept for its key, then sent
with `non_blocking=True`, so the copy is a DMA the GPU queues behind its other work. On the CPU
the tensors are views of the arrays (no copy at all), and nothing is pinned: CPU-only torch
builds raise on `pin_memory`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import Tensor


class HostToDevice:
    """Copies dicts of numpy arrays to `device`, reusing one pinned host buffer per key (CUDA)."""

    def __init__(self, device: torch.device | str) -> None:
        self.device = torch.device(device)
        self._pinned: dict[str, Tensor] = {}
        self._copied = None  # a CUDA event after the last copies: the buffers are free again

    def __call__(
        self, arrays: Mapping[str, np.ndarray], dtypes: Mapping[str, torch.dtype] | None = None
    ) -> dict[str, Tensor]:
        """`arrays` as tensors on the device, each cast to `dtypes[key]` there when given
        (casting after the copy keeps RGB uint8 on the wire: 4x less than float)."""
        dtypes = dtypes or {}
        if self.device.type != "cuda":
            out = {k: torch.from_numpy(np.ascontiguousarray(a)) for k, a in arrays.items()}
            return {k: t.to(dtypes.get(k, t.dtype)) for k, t in out.items()}
        if self._copied is not None:
            self._copied.synchronize()  # never overwrite a buffer a copy may still be reading
        out = {}
        for key, a in arrays.items():
            host = torch.from_numpy(np.ascontiguousarray(a))
            buf = self._pinned.get(key)
            if buf is None or buf.shape != host.shape or buf.dtype != host.dtype:
                buf = torch.empty(host.shape, dtype=host.dtype, pin_memory=True)
                self._pinned[key] = buf
            buf.copy_(host)
            t = buf.to(self.device, non_blocking=True)
            out[key] = t.to(dtypes.get(key, t.dtype))
        self._copied = torch.cuda.Event()
        self._copied.record(torch.cuda.current_stream(self.device))
        return out
