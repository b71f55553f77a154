"""Adam for the map's parameters: torch's fused CPU kernel, without ``torch.optim``.

``torch.optim``'s optimisers import ``torch._dynamo`` the first time one is made (its
``add_param_group`` is wrapped to keep the compiler out): 1.3 s of the mapping process's
start on the 2-core development machine, before the first frame can be mapped. This
class runs the same kernel (``torch._fused_adam_``, after ``torch._foreach_add_`` on the
step counts, as ``torch.optim.Adam(fused=True)`` does for each parameter group), so its
updates are torch's to the bit, and its :meth:`state_dict` has torch's layout, so
checkpoints load either way (``tests/slam/mapping/test_adam.py`` holds both). Only what mapping
uses is here: no weight decay, AMSGrad, maximisation or closures.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch

_GROUP_DEFAULTS: dict[str, Any] = {
    "weight_decay": 0.0,
    "amsgrad": False,
    "maximize": False,
    "foreach": None,
    "capturable": False,
    "differentiable": False,
    "fused": True,
    "decoupled_weight_decay": False,
}
"""The keys torch's Adam keeps in each group beside lr, betas and eps (at the values this
class implements), so that a state dict reads the same in both."""


class FusedAdam:
    """Adam over parameter groups ``[{"params": [...], "lr": lr}, ...]`` (float32, CPU).

    Args:
        groups: each with ``params`` (tensors that require grad) and ``lr``.
        betas, eps: as torch's Adam.
    """

    def __init__(
        self,
        groups: Iterable[dict[str, Any]],
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ):
        self.param_groups: list[dict[str, Any]] = []
        for g in groups:
            params = list(g["params"])
            for p in params:
                if p.dtype != torch.float32 or p.device.type != "cpu":
                    raise ValueError(
                        f"FusedAdam takes float32 CPU tensors, not {p.dtype} on {p.device}"
                    )
            self.param_groups.append(
                {
                    "params": params,
                    "lr": float(g["lr"]),
                    "betas": betas,
                    "eps": eps,
                    **_GROUP_DEFAULTS,
                }
            )
        self.state: dict[torch.Tensor, dict[str, torch.Tensor]] = {}

    def _params(self) -> list[torch.Tensor]:
        return [p for g in self.param_groups for p in g["params"]]

    def zero_grad(self) -> None:
        """Drop every gradient (torch's ``set_to_none=True``)."""
        for p in self._params():
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        """One Adam update of every parameter that has a gradient."""
        for g in self.param_groups:
            params = [p for p in g["params"] if p.grad is not None]
            if not params:
                continue
            for p in params:
                if not self.state.get(p):  # lazily, as torch: step 0 and zero moments
                    self.state[p] = {
                        "step": torch.zeros((), dtype=torch.float32),
                        "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                        "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format),
                    }
            states = [self.state[p] for p in params]
            steps = [s["step"] for s in states]
            torch._foreach_add_(steps, 1)
            beta1, beta2 = g["betas"]
            torch._fused_adam_(
                params,
                [p.grad for p in params],
                [s["exp_avg"] for s in states],
                [s["exp_avg_sq"] for s in states],
                [],
                steps,
                amsgrad=False,
                lr=g["lr"],
                beta1=beta1,
                beta2=beta2,
                weight_decay=0.0,
                eps=g["eps"],
                maximize=False,
                grad_scale=None,
                found_inf=None,
            )

    def state_dict(self) -> dict[str, Any]:
        """``{"state": {index: {...}}, "param_groups": [...]}`` with parameters numbered
        in group order, as ``torch.optim.Optimizer.state_dict``."""
        index = {id(p): i for i, p in enumerate(self._params())}
        state = {index[id(p)]: dict(s) for p, s in self.state.items() if id(p) in index}
        groups = []
        for g in self.param_groups:
            packed = {k: v for k, v in g.items() if k != "params"}
            packed["params"] = [index[id(p)] for p in g["params"]]
            groups.append(packed)
        return {"state": state, "param_groups": groups}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Take a state from :meth:`state_dict` or from torch's Adam over parameters of the
        same shapes in the same order.

        Raises:
            ValueError: groups or parameters that do not match.
        """
        groups = state_dict["param_groups"]
        if [len(g["params"]) for g in groups] != [len(g["params"]) for g in self.param_groups]:
            raise ValueError("the optimiser state has other parameter groups than this map")
        params: dict[int, torch.Tensor] = {}
        for g, saved in zip(self.param_groups, groups, strict=True):
            params.update(zip(saved["params"], g["params"], strict=True))
        self.state = {}
        for i, s in state_dict["state"].items():
            p = params[int(i)]
            if s["exp_avg"].shape != p.shape:
                raise ValueError("the optimiser state's shapes are not this map's")
            self.state[p] = {
                "step": s["step"].to(torch.float32).reshape(()),
                "exp_avg": s["exp_avg"].to(p.dtype),
                "exp_avg_sq": s["exp_avg_sq"].to(p.dtype),
            }
        for g, saved in zip(self.param_groups, groups, strict=True):  # as torch: saved ones
            g.update(lr=float(saved["lr"]), betas=tuple(saved["betas"]), eps=saved["eps"])
