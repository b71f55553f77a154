"""The map's Adam is torch's fused Adam to the bit, reads and writes its state dicts, and
does not import torch._dynamo (the point of it: 1.3 s of the mapping process's start)."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from nidtools.slam.mapping.adam import FusedAdam


def _params(seed: int) -> list[torch.nn.Parameter]:
    g = torch.Generator().manual_seed(seed)
    shapes = [(50, 16), (7,), (3, 4, 5)]
    return [torch.nn.Parameter(torch.randn(*s, generator=g)) for s in shapes]


def _groups(params):
    return [{"params": params[:2], "lr": 0.01}, {"params": params[2:], "lr": 0.005}]


def _loss(params, step: int) -> torch.Tensor:
    # Some parameters skip some steps (no gradient), as grid rows outside a round do not.
    used = params if step % 3 else params[:1]
    return sum(((p - 0.1 * step) ** 2).sum() * (i + 1) for i, p in enumerate(used))


def _run(opt, params, steps: range) -> None:
    for step in steps:
        opt.zero_grad()
        _loss(params, step).backward()
        opt.step()


def test_the_updates_are_torchs_fused_adam_to_the_bit():
    ours, theirs = _params(0), _params(0)
    _run(FusedAdam(_groups(ours)), ours, range(12))
    _run(torch.optim.Adam(_groups(theirs), fused=True), theirs, range(12))
    for a, b in zip(ours, theirs, strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize("saved_by", ["ours", "torch"])
def test_a_state_dict_carries_over_either_way(saved_by):
    first, reference = _params(1), _params(1)
    make = {
        "ours": lambda p: FusedAdam(_groups(p)),
        "torch": lambda p: torch.optim.Adam(_groups(p), fused=True),
    }
    opt = make[saved_by](first)
    _run(opt, first, range(5))
    state = opt.state_dict()
    # Continued in the other kind from the saved state, against torch throughout.
    other = make["torch" if saved_by == "ours" else "ours"](first)
    other.load_state_dict(state)
    _run(other, first, range(5, 10))
    ref = torch.optim.Adam(_groups(reference), fused=True)
    _run(ref, reference, range(10))
    for a, b in zip(first, reference, strict=True):
        assert torch.equal(a, b)


def test_a_state_of_other_parameters_is_refused():
    opt = FusedAdam(_groups(_params(2)))
    _run(opt, opt.param_groups[0]["params"] + opt.param_groups[1]["params"], range(2))
    fewer = FusedAdam([{"params": _params(2)[:2], "lr": 0.01}])
    with pytest.raises(ValueError, match="other parameter groups"):
        fewer.load_state_dict(opt.state_dict())


def test_a_mapping_round_does_not_import_torch_dynamo():
    code = (
        "import sys\n"
        "import numpy as np\n"
        "from nidtools.camera import PinholeCamera\n"
        "from nidtools.config import SlamConfig\n"
        "from nidtools.slam.mapping.map_server import MapServer, RoundRequest\n"
        "from nidtools.slam.mapping.remote_map import warm_up\n"
        "warm_up()\n"
        "server = MapServer(PinholeCamera(40, 30, 30.0, 30.0, 19.5, 14.5), SlamConfig())\n"
        "server.create(np.zeros(3), np.full(3, 3.0))\n"
        "depth, color = np.full((30, 40), 2.0, np.float32), np.zeros((30, 40, 3), np.uint8)\n"
        "server.round(RoundRequest([], (color, depth, np.eye(4)), iterations=3))\n"
        "print('torch._dynamo' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
