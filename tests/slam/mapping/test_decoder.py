"""The grids' decoders (nidtools/slam/mapping/maps/decoder.py) against torch's own layers."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from nidtools.slam.mapping.maps.decoder import Decoder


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


@pytest.mark.parametrize(
    ("n_in", "n_out", "columns"),
    [(8, 1, "all"), (16, 1, "leading"), (16, 3, "trailing"), (16, 3, "all")],
)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_decoder_is_torchs_two_layers(n_in, n_out, columns, dtype):
    """Same parameters from the same seed, the same forward, and autograd's gradients for
    weights, biases and input, also on column slices of a wider table (the colour level's
    geometry features lead, its colour features trail); float64 to 1e-12, float32 to
    rounding."""
    ours = Decoder(n_in, 32, n_out, torch.Generator().manual_seed(3)).to(dtype)
    ref = _reference(n_in, 32, n_out, torch.Generator().manual_seed(3)).to(dtype)
    assert ours.state_dict().keys() == ref.state_dict().keys()
    for a, b in zip(ours.state_dict().values(), ref.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    gen = torch.Generator().manual_seed(4)
    width = n_in if columns == "all" else 2 * n_in
    leaf = torch.randn(3000, width, generator=gen, dtype=dtype).requires_grad_()
    grad_y = torch.randn(3000, n_out, generator=gen, dtype=dtype)
    pick = {"all": slice(None), "leading": slice(0, n_in), "trailing": slice(n_in, None)}[columns]

    class Columns(nn.Module):
        def __init__(self, inner: nn.Module):
            super().__init__()
            self.inner = inner

        def forward(self, t):
            return self.inner(t[:, pick])

    assert torch.equal(Columns(ours)(leaf), Columns(ref)(leaf))
    got, want = _grads(Columns(ours), leaf, grad_y), _grads(Columns(ref), leaf, grad_y)
    tol = 1e-12 if dtype == torch.float64 else 1e-5
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, rtol=tol, atol=tol * float(w.abs().max()))


def test_decoder_gives_only_the_gradients_asked_for():
    """An input without gradient (mapping's features are table rows, but a caller's may
    not be) and frozen layers (neural tracking freezes the map): the others as autograd's."""
    gen = torch.Generator().manual_seed(5)
    ours = Decoder(8, 16, 1, torch.Generator().manual_seed(6))
    ref = _reference(8, 16, 1, torch.Generator().manual_seed(6))
    x = torch.randn(200, 8, generator=gen)
    for module in (ours, ref):
        module(x).sum().backward()
    for a, b in zip(ours.parameters(), ref.parameters(), strict=True):
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-5, atol=1e-6)
    xg = x.clone().requires_grad_()
    ours.zero_grad(set_to_none=True)
    ref.zero_grad(set_to_none=True)
    ours.requires_grad_(False)
    ref.requires_grad_(False)
    (grad_ours,) = torch.autograd.grad(ours(xg).sum(), xg)
    (grad_ref,) = torch.autograd.grad(ref(xg).sum(), xg)
    torch.testing.assert_close(grad_ours, grad_ref, rtol=1e-5, atol=1e-6)
    assert all(p.grad is None for p in ours.parameters())
    ours.last.requires_grad_(True)  # the second layer alone
    ref[2].requires_grad_(True)
    ours(x).sum().backward()
    ref(x).sum().backward()
    assert ours.first.weight.grad is None
    torch.testing.assert_close(ours.last.weight.grad, ref[2].weight.grad)
    torch.testing.assert_close(ours.last.bias.grad, ref[2].bias.grad)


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


def test_decoder_without_gradients_and_on_any_leading_shape():
    """Under no_grad (mesh extraction) the forward is torch's layers' and records no
    graph; an input (..., n_in) gives (..., n_out), as ``nn.Sequential`` does."""
    dec = Decoder(8, 32, 1, torch.Generator().manual_seed(1))
    ref = _reference(8, 32, 1, torch.Generator().manual_seed(1))
    x = torch.randn(100, 8)
    with torch.no_grad():
        y = dec(x)
    assert y.grad_fn is None
    assert torch.equal(y, ref(x).detach())
    x3 = x.reshape(4, 25, 8)
    assert torch.equal(dec(x3), ref(x3)) and dec(x3).shape == (4, 25, 1)
