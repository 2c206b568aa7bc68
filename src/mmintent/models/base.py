"""What every model module is: ``forward(batch, targets=None) -> (scores, loss)``, scores
(B, K) whose softmax is the confidence per intent and the loss only with targets; plus the two
things the training loop asks of a model instead of inspecting it: the settings it takes from
the data, and the optimiser it trains with (nanoGPT's ``configure_optimizers``)."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from mmintent.models.optim import make_optimizer


class IntentModel(nn.Module):
    """The base of every model module."""

    @classmethod
    def data_settings(cls, num_features: int, dense_dim: int, seed: int,
                      given: dict[str, Any]) -> dict[str, Any]:
        """Settings that come from the data and the training seed: the sparse feature count
        and dense width of the fitted featurizer, for instance. ``given`` are the settings
        asked for; the result overrides them."""
        return {}

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def configure_optimizer(self, name: str, learning_rate: float) -> torch.optim.Optimizer:
        """The optimiser ``name`` ("adam" or "sgd") over the trainable parameters."""
        return make_optimizer(self.trainable_parameters(), name, learning_rate)
