"""Majority: always the most frequent train intent (the paper's baseline).

Its only state is the count of each intent in train; the confidence of an intent is its train
share, so the ranking lists the intents by frequency.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from mmintent.models.base import IntentModel
from mmintent.models.inputs import Batch


@dataclass
class MajorityConfig:
    """Settings of the majority baseline."""

    num_intents: int = 16  # size of the label space


class Majority(IntentModel):
    """Scores every row with log(train share of each intent)."""

    def __init__(self, config: MajorityConfig) -> None:
        super().__init__()
        self.config = config
        self.register_buffer("intent_counts", torch.zeros(config.num_intents))

    def fit(self, labels: torch.Tensor) -> None:
        """Count the intents ``labels`` (N,) of the train split."""
        self.intent_counts = torch.bincount(labels, minlength=self.config.num_intents).float()

    def forward(self, batch: Batch, targets: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """scores (B, K) = log share; the loss (NLL of ``targets`` (B,)) only with targets."""
        share = self.intent_counts / self.intent_counts.sum().clamp(min=1.0)
        scores = torch.log(share.clamp(min=1e-12)).expand(batch.num_rows, -1)  # (B, K)
        loss = None
        if targets is not None:
            loss = nn.functional.cross_entropy(scores, targets)
        return scores, loss
