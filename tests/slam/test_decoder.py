"""The grids' decoders (nidtools/slam/maps/decoder.py) against torch's own layers."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from nidtools.slam.maps.decoder import Decoder


def _reference(n_in: int, hidden: int, n_out: int, generator: torch.Generator) -> nn.Sequential:
    """``nn.Sequential(Linear, ReLU, Linear)`` initialised as the grids' decoders were."""
    mlp = nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, n_out))
    with torch.no_grad():
        for layer in (mlp[0], mlp[2]):
            bound = 1 / math.sqrt(layer.in_features)
            layer.weight.uniform_(-bound, bound, generator=generator)
            layer.bias.uniform_(-bound, bound, generator=generator)
    return mlp


def _grads(module: nn.Module, x: torch.Tensor, grad_y: torch.Tensor) -> list[torch.Tensor]:
    """The gradients of every parameter and of the input leaf, after one backward."""
    module.zero_grad(set_to_none=True)
    x.grad = None
    module(x).backward(grad_y)
    return [p.grad for p in module.parameters()] + [x.grad]


@pytest.mark.parametrize(("n_in", "n_out", "sliced"), [(8, 1, False), (16, 1, True), (16, 3, True)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_decoder_is_torchs_two_layers(n_in, n_out, sliced, dtype):
    """Same parameters from the same seed, the same forward, and autograd's gradients for
    weights, biases and input, also on a column slice of a wider table (the colour
    level's features); float64 to 1e-12, float32 to rounding."""
    ours = Decoder(n_in, 32, n_out, torch.Generator().manual_seed(3)).to(dtype)
    ref = _reference(n_in, 32, n_out, torch.Generator().manual_seed(3)).to(dtype)
    assert ours.state_dict().keys() == ref.state_dict().keys()
    for a, b in zip(ours.state_dict().values(), ref.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    gen = torch.Generator().manual_seed(4)
    table = torch.randn(3000, 2 * n_in, generator=gen, dtype=dtype)
    leaf = table.requires_grad_()
    grad_y = torch.randn(3000, n_out, generator=gen, dtype=dtype)

    class Sliced(nn.Module):
        def __init__(self, inner: nn.Module):
            super().__init__()
            self.inner = inner

        def forward(self, t):
            return self.inner(t[:, :n_in] if sliced else t[:, n_in:].contiguous())

    assert torch.equal(Sliced(ours)(leaf), Sliced(ref)(leaf))
    got, want = _grads(Sliced(ours), leaf, grad_y), _grads(Sliced(ref), leaf, grad_y)
    tol = 1e-12 if dtype == torch.float64 else 1e-5
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, rtol=tol, atol=tol * float(w.abs().max()))


def test_decoder_relu_gradient_is_zero_where_the_unit_is_off():
    """A hidden unit at or below zero passes no gradient (autograd's ReLU: off at 0 too),
    so a decoder whose first layer is all off has no gradient below it."""
    dec = Decoder(4, 8, 1, torch.Generator().manual_seed(0))
    with torch.no_grad():
        dec.first.weight.zero_()
        dec.first.bias.fill_(0.0)  # every unit exactly at zero
    x = torch.randn(50, 4, requires_grad=True)
    dec(x).sum().backward()
    assert torch.count_nonzero(x.grad) == 0
    assert torch.count_nonzero(dec.first.weight.grad) == 0
    assert torch.count_nonzero(dec.last.weight.grad) == 0  # the activations are 0
    assert torch.equal(dec.last.bias.grad, torch.tensor([50.0]))


def test_decoder_loads_a_sequential_state_dict():
    """A checkpoint's decoder (written from ``nn.Sequential``) loads as it was."""
    ref = _reference(16, 32, 3, torch.Generator().manual_seed(7))
    ours = Decoder(16, 32, 3, torch.Generator().manual_seed(8))
    ours.load_state_dict(ref.state_dict())
    x = torch.randn(20, 16)
    assert torch.equal(ours(x), ref(x))


def test_decoder_without_gradients():
    """Under no_grad (mesh extraction) the forward is the same and nothing is kept."""
    dec = Decoder(8, 32, 1, torch.Generator().manual_seed(1))
    x = torch.randn(100, 8)
    with torch.no_grad():
        y = dec(x)
    assert y.grad_fn is None
    assert torch.equal(y, dec(x).detach())
