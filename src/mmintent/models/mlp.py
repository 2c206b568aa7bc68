"""MLP and MLP-M: one hidden ReLU layer over the sentence-level language features (docs/models.md).

Input: the mean over tokens of the sparse token features (word + char n-gram counts), the mean
of the dense tok2vec vectors when the featurizer has them, and for MLP-M the standardised
scene features, all concatenated. The first layer is an ``EmbeddingBag`` over the sparse ids,
which is the same linear map as a dense layer on the (huge, mostly zero) count vector.
Softmax output, cross-entropy; the trainer uses plain SGD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from mmintent.core.scene_features import SCENE_DIM
from mmintent.models.base import IntentModel
from mmintent.models.inputs import Batch


@dataclass
class MLPConfig:
    """Settings of the MLP baselines."""

    num_features: int = 0  # size of the sparse feature space (from the vocabularies)
    dense_dim: int = 0  # width of the dense token vectors (0: none)
    num_intents: int = 16  # size of the label space
    scene: bool = False  # MLP-M: concatenate the scene features to the language input
    hidden_size: int = 256  # width of the hidden ReLU layer


class MLP(IntentModel):
    """input (B, F) -> hidden ReLU (B, H) -> logits (B, K)."""

    @classmethod
    def data_settings(cls, num_features: int, dense_dim: int, seed: int,
                      given: dict[str, Any]) -> dict[str, Any]:
        return {"num_features": num_features, "dense_dim": dense_dim}

    def __init__(self, config: MLPConfig) -> None:
        super().__init__()
        self.config = config
        hidden = config.hidden_size
        bound = 1.0 / math.sqrt(64)  # a token touches ~20-60 sparse entries
        self.sparse_weight = nn.Parameter(torch.empty(max(config.num_features, 1), hidden)
                                          .uniform_(-bound, bound))
        self.dense_in = nn.Linear(config.dense_dim, hidden, bias=False) if config.dense_dim else None
        self.scene_in = nn.Linear(SCENE_DIM, hidden, bias=False) if config.scene else None
        self.hidden_bias = nn.Parameter(torch.zeros(hidden))
        self.output = nn.Linear(hidden, config.num_intents)

    def forward(self, batch: Batch, targets: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """logits (B, K); the mean cross-entropy against ``targets`` (B,) only with targets."""
        lengths = batch.text_lengths.clamp(min=1).float()  # (U,)
        per_entry_length = torch.repeat_interleave(lengths, _entries_per_text(batch))  # (I,)
        text_hidden = F.embedding_bag(batch.ids, self.sparse_weight, batch.text_offsets,
                                      mode="sum",
                                      per_sample_weights=batch.counts / per_entry_length)  # (U, H)
        if self.dense_in is not None and batch.dense is not None:
            dense_sum = torch.zeros(batch.num_texts, batch.dense.shape[1])
            dense_sum.index_add_(0, batch.token_text, batch.dense)  # (U, D)
            text_hidden = text_hidden + self.dense_in(dense_sum / lengths[:, None])
        hidden = text_hidden[batch.text_index]  # (B, H)
        if self.scene_in is not None:
            hidden = hidden + self.scene_in(batch.scene)
        logits = self.output(F.relu(hidden + self.hidden_bias))  # (B, K)
        loss = F.cross_entropy(logits, targets) if targets is not None else None
        return logits, loss


def _entries_per_text(batch: Batch) -> torch.Tensor:
    """(U,) number of sparse entries of each text."""
    ends = torch.cat([batch.text_offsets[1:], torch.tensor([batch.ids.shape[0]])])
    return ends - batch.text_offsets
