"""Adam for weights behind fixed connection masks, step for step the numbers of torch's Adam.

DIET's randomly connected transformer layers multiply each weight by a fixed 0/1 mask, so about
80 % of their entries never get a gradient and their second-moment estimate stays exactly 0.
torch's CPU square root is an order of magnitude slower on zeros than on other numbers (3.5 ms
against 0.3 ms for 664,576 entries on the development machine), so Adam spent much of its time on
entries it leaves unchanged. ``MaskedAdam`` computes what ``torch.optim.Adam`` (its defaults: no
weight decay, no AMSGrad) computes, with the same operations in the same order, except that
where a mask is 0 it takes the square root of 1 instead of 0: the update there is
0 / denominator = 0 either way, so weights, moments and hence the trained model are the same
bit for bit (a test compares them with torch's Adam).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import torch

from mmintent.core.errors import ModelError


class MaskedAdam(torch.optim.Optimizer):
    """Adam; ``masks`` maps a parameter to its fixed 0/1 mask (entries at 0 have no gradient)."""

    def __init__(self, params: Iterable[torch.nn.Parameter], lr: float = 0.001,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 masks: Mapping[torch.nn.Parameter, torch.Tensor] | None = None) -> None:
        super().__init__(params, {"lr": lr, "betas": betas, "eps": eps})
        # 1 where the mask is 0: added to the second moment there before the square root
        self._masked_out: dict[int, torch.Tensor] = {}
        for p, mask in (masks or {}).items():
            if mask.shape != p.shape:
                raise ValueError(f"mask of shape {tuple(mask.shape)} for a parameter of shape "
                                 f"{tuple(p.shape)}")
            self._masked_out[id(p)] = (mask == 0).to(p.dtype)

    @torch.no_grad()
    def step(self, closure=None):  # noqa: ANN001, ANN201 - torch's signature
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            lr, eps = group["lr"], group["eps"]
            for param in group["params"]:
                if param.grad is None:
                    continue
                grad = param.grad
                state = self.state[param]
                if not state:
                    state["step"] = 0.0
                    state["exp_avg"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                    state["exp_avg_sq"] = torch.zeros_like(param,
                                                           memory_format=torch.preserve_format)
                state["step"] += 1.0
                step = state["step"]
                exp_avg, exp_avg_sq = state["exp_avg"], state["exp_avg_sq"]
                exp_avg.lerp_(grad, 1 - beta1)
                exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                bias_correction1 = 1 - beta1 ** step
                bias_correction2 = 1 - beta2 ** step
                step_size = lr / bias_correction1
                bias_correction2_sqrt = bias_correction2 ** 0.5
                fill = self._masked_out.get(id(param))
                root = exp_avg_sq.sqrt() if fill is None else exp_avg_sq.add(fill).sqrt_()
                denom = (root / bias_correction2_sqrt).add_(eps)
                param.addcdiv_(exp_avg, denom, value=-step_size)
        return loss


def make_optimizer(parameters: list[torch.nn.Parameter], name: str, learning_rate: float,
                   masks: Mapping[torch.nn.Parameter, torch.Tensor] | None = None
                   ) -> torch.optim.Optimizer:
    """The optimiser called ``name``: "adam" (``MaskedAdam``, torch's Adam in numbers, faster
    on weights behind ``masks``) or "sgd" (plain SGD)."""
    if name == "adam":
        return MaskedAdam(parameters, lr=learning_rate, masks=masks or {})
    if name == "sgd":
        return torch.optim.SGD(parameters, lr=learning_rate)
    raise ModelError(f"training.optimizer: unknown optimizer {name!r} (expected 'adam' or 'sgd')")
