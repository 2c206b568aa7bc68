"""A model that is not part of the package, for the registry test: the summed sparse text
features and the scene features through one linear layer each. It is one module; registering
it (``test_registry.py``) is the one entry."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from mmintent.core.scene_features import SCENE_DIM
from mmintent.models.base import IntentModel
from mmintent.models.inputs import Batch


@dataclass
class TinyConfig:
    """Settings of the tiny model."""

    num_features: int = 0  # size of the sparse feature space (from the vocabularies)
    num_intents: int = 16  # size of the label space
    scene: bool = True  # add a linear map of the scene features


class Tiny(IntentModel):
    """text (U, F) sparse -> (U, K); scene (B, D) -> (B, K); logits their sum (B, K)."""

    @classmethod
    def data_settings(cls, num_features: int, dense_dim: int, seed: int,
                      given: dict[str, Any]) -> dict[str, Any]:
        return {"num_features": num_features}

    def __init__(self, config: TinyConfig) -> None:
        super().__init__()
        self.config = config
        self.text_weight = nn.Parameter(torch.zeros(max(config.num_features, 1),
                                                    config.num_intents))
        self.scene_in = nn.Linear(SCENE_DIM, config.num_intents) if config.scene else None

    def forward(self, batch: Batch, targets: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor | None]:
        text = F.embedding_bag(batch.ids, self.text_weight, batch.text_offsets, mode="sum",
                               per_sample_weights=batch.counts)  # (U, K)
        logits = text[batch.text_index]  # (B, K)
        if self.scene_in is not None:
            logits = logits + self.scene_in(batch.scene)
        loss = F.cross_entropy(logits, targets) if targets is not None else None
        return logits, loss
