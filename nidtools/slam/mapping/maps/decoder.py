"""The grids' decoders: two linear layers around a ReLU, with a hand-written backward.

``Decoder`` holds the parameters as ``nn.Sequential(Linear, ReLU, Linear)`` does (its
state-dict keys ``0.weight``, ``0.bias``, ``2.weight``, ``2.bias``, so checkpoints load
either way) and computes the same function, in one autograd node (:class:`_TwoLayer`).

Why not autograd's own Linear backward: it takes the first layer's weight gradient as
``grad_h^T @ x``, which MKL computes slowly on the development machine (a 2-core AMD
EPYC VM, AVX2) when the input has 8
features (the coarse level's, ``slam.map.feature_dims[0]``): 1.9-2.1 ms for 32,000
points against 0.30 ms as ``(x^T @ grad_h)^T``, the same products in another layout
(0.51 against 0.51 ms with 16 features). The node also applies the ReLU in place and
takes its backward from the saved activation (``threshold_backward``, as autograd's
ReLU does), one temporary fewer. A decoder's forward and backward for 32,000 points
(a mapping step's samples; median of 60, one thread, 2026-12-22): 8 features 5.43 ->
3.27 ms, 16 features 3.42 -> 3.04, colour (16 -> 3) 3.82 -> 3.75, and on a column slice
of a wider table (the colour level's geometry and colour) 3.72 -> 3.37 and 4.61 -> 4.46.
The result is autograd's to rounding (float32 gradients within 1e-5, float64 within
1e-12 of the largest: ``tests/slam/mapping/test_decoder.py``). First derivatives only: under
``create_graph`` the second-order terms through the saved activation are dropped (nothing
here differentiates twice).
"""

from __future__ import annotations

import math
from typing import cast

import torch
from torch import nn

_threshold_backward = torch.ops.aten.threshold_backward
"""ReLU's backward from its output (autograd's own for ``relu``): zero where out <= 0."""


class _TwoLayer(torch.autograd.Function):
    """``relu(x @ W1^T + b1) @ W2^T + b2`` for x (N, d), W1 (H, d), W2 (O, H)."""

    @staticmethod
    def forward(
        ctx,
        x: torch.Tensor,
        w1: torch.Tensor,
        b1: torch.Tensor,
        w2: torch.Tensor,
        b2: torch.Tensor,
    ) -> torch.Tensor:
        h = torch.addmm(b1, x, w1.t()).clamp_(min=0)
        ctx.save_for_backward(x, w1, w2, h)
        return torch.addmm(b2, h, w2.t())

    @staticmethod
    def backward(ctx, grad_y: torch.Tensor):
        x, w1, w2, h = ctx.saved_tensors
        need = ctx.needs_input_grad
        grad_x = grad_w1 = grad_b1 = None
        if need[0] or need[1] or need[2]:
            grad_h = _threshold_backward(grad_y @ w2, h, 0)
            grad_x = grad_h @ w1 if need[0] else None
            grad_w1 = (x.t() @ grad_h).t() if need[1] else None  # (the module docstring)
            grad_b1 = grad_h.sum(0) if need[2] else None
        grad_w2 = grad_y.t() @ h if need[3] else None
        grad_b2 = grad_y.sum(0) if need[4] else None
        return grad_x, grad_w1, grad_b1, grad_w2, grad_b2


class Decoder(nn.Sequential):
    """Features (..., n_in) -> (..., n_out): ``Linear(n_in, hidden)``, ReLU,
    ``Linear(hidden, n_out)``, initialised as torch's Linear (uniform in +-1/sqrt(fan_in))
    from ``generator``, so that a run does not depend on torch's global random state.

    A Sequential for its parameters' names only: :meth:`forward` is :class:`_TwoLayer`,
    so replacing a layer in place or slicing the module is not supported."""

    def __init__(self, n_in: int, hidden: int, n_out: int, generator: torch.Generator):
        super().__init__(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, n_out))
        with torch.no_grad():
            for layer in (self.first, self.last):
                bound = 1 / math.sqrt(layer.in_features)
                layer.weight.uniform_(-bound, bound, generator=generator)
                layer.bias.uniform_(-bound, bound, generator=generator)

    @property
    def first(self) -> nn.Linear:
        return cast(nn.Linear, self[0])

    @property
    def last(self) -> nn.Linear:
        return cast(nn.Linear, self[2])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a, b = self.first, self.last
        flat = x.reshape(-1, x.shape[-1])  # (a view of a 2-D input, sliced or not)
        y = _TwoLayer.apply(flat, a.weight, a.bias, b.weight, b.bias)
        return y.reshape(*x.shape[:-1], y.shape[-1])
