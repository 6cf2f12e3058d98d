"""A hand-written GRU for `nn.GRU`'s weights, with episode resets inside the time loop.

`ObjectNavPolicy.run_rnn` uses it on the CPU (`impl="loop"`, what "auto" picks there). Why it
is hand-written: rollouts reset the state where an episode starts, which `nn.GRU` cannot do
mid-sequence, so habitat's RNNStateEncoder runs `nn.GRU` chunk by chunk between the steps where
any env resets; here the reset is a mask multiply inside the loop, and the backward pass is
derived by hand (`_GRULayer`), so there are no per-step autograd nodes: the input gates of
every step come from one matmul, the weight gradients from one matmul, and each step of the
recurrence is one small matmul forward and one backward. That made it the fastest choice on
CPUs. On GPUs "auto" runs `nn.GRU` (cuDNN) in chunks instead. `tests/policy/test_policy.py`
checks outputs and gradients against `nn.GRU` with resets.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def _gru_steps(
    gi: Tensor, masks: Tensor, h: Tensor, w_hh: Tensor, b_hh: Tensor, reset: list[bool]
) -> tuple[Tensor, Tensor, list[Tensor], list[Tensor]]:
    """The GRU recurrence given input gates gi (T, N, 3H): outputs, last state, and per step the
    (masked) previous state and the hidden gates, in nn.GRU's gate order (r, z, n)."""
    hsz = h.shape[-1]
    wt = w_hh.t()
    prev, gates, outs = [], [], []
    for t in range(gi.shape[0]):
        if reset[t]:
            h = h * masks[t].unsqueeze(1)
        gh = torch.addmm(b_hh, h, wt)
        g = gi[t]
        rz = torch.sigmoid(g[:, : 2 * hsz] + gh[:, : 2 * hsz])
        n = torch.tanh(torch.addcmul(g[:, 2 * hsz :], rz[:, :hsz], gh[:, 2 * hsz :]))
        prev.append(h)
        gates.append(gh)
        h = torch.addcmul(n, rz[:, hsz:], h - n)  # (1 - z) n + z h
        outs.append(h)
    return torch.stack(outs), h, prev, gates


class _GRULayer(torch.autograd.Function):
    """One GRU layer over a sequence with in-loop resets and a hand-derived backward pass."""

    @staticmethod
    def forward(
        ctx, gi: Tensor, masks: Tensor, h0: Tensor, w_hh: Tensor, b_hh: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Outputs (T, N, H) and final state; saves the gate derivatives, vectorised over T."""
        reset = masks.eq(0).any(1).tolist()
        out, h, prev, gates = _gru_steps(gi, masks, h0, w_hh, b_hh, reset)
        hp, gh = torch.stack(prev), torch.stack(gates)
        hsz = h0.shape[-1]
        rz = torch.sigmoid(gi[..., : 2 * hsz] + gh[..., : 2 * hsz])
        r, z, ghn = rz[..., :hsz], rz[..., hsz:], gh[..., 2 * hsz :]
        n = torch.tanh(gi[..., 2 * hsz :] + r * ghn)
        a = (1 - z) * (1 - n * n)  # d h_t / d pre-activation of n
        b = (hp - n) * z * (1 - z)  # d h_t / d pre-activation of z
        c = ghn * r * (1 - r)  # d pre-activation of n / d pre-activation of r
        ctx.save_for_backward(masks, w_hh, hp, r, z, a, b, c)
        ctx.reset = reset
        return out, h

    @staticmethod
    def backward(ctx, dout: Tensor, dh_last: Tensor | None):  # type: ignore[override]
        """Back through time one small matmul per step; weight gradients in one matmul."""
        masks, w_hh, hp, r, z, a, b, c = ctx.saved_tensors
        t_len, n, hsz = hp.shape
        dh = dout.new_zeros(n, hsz) if dh_last is None else dh_last
        dgh_l: list[Tensor] = [dh] * t_len
        dan_l: list[Tensor] = [dh] * t_len
        for t in range(t_len - 1, -1, -1):
            dh = dh + dout[t]
            dan = dh * a[t]
            dgh = torch.cat([dan * c[t], dh * b[t], dan * r[t]], 1)
            dgh_l[t], dan_l[t] = dgh, dan
            dh = torch.addmm(dh * z[t], dgh, w_hh)
            if ctx.reset[t]:
                dh = dh * masks[t].unsqueeze(1)
        dgh = torch.stack(dgh_l)
        dgi = torch.cat([dgh[..., : 2 * hsz], torch.stack(dan_l)], -1)
        flat = dgh.reshape(-1, 3 * hsz)
        return dgi, None, dh, flat.t() @ hp.reshape(-1, hsz), flat.sum(0)


def gru_loop(rnn: nn.GRU, x: Tensor, masks: Tensor, hidden: Tensor) -> tuple[Tensor, Tensor]:
    """`rnn`'s layers over x (T, N, F) with the state zeroed where masks (T, N) == 0."""
    masks = masks.to(x.dtype)
    grad = torch.is_grad_enabled()
    finals = []
    for layer in range(rnn.num_layers):
        w_ih, b_ih, w_hh, b_hh = (
            getattr(rnn, f"{k}_l{layer}") for k in ("weight_ih", "bias_ih", "weight_hh", "bias_hh")
        )
        gi = F.linear(x, w_ih, b_ih)  # input gates for every step in one matmul
        if grad and (gi.requires_grad or hidden.requires_grad or w_hh.requires_grad):
            x, h = _GRULayer.apply(gi, masks, hidden[layer], w_hh, b_hh)
        else:
            x, h, _, _ = _gru_steps(
                gi, masks, hidden[layer], w_hh, b_hh, masks.eq(0).any(1).tolist()
            )
        finals.append(h)
    return x, torch.stack(finals)
