"""The five classifiers of the paper, by name: their settings classes and modules.

Every model is an ``nn.Module`` with ``forward(batch, targets=None) -> (scores, loss)``:
scores (B, K) whose softmax is the confidence per intent, and the loss only with targets.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from torch import nn

from mmintent.models.diet import DIET, DIETConfig
from mmintent.models.majority import Majority, MajorityConfig
from mmintent.models.mlp import MLP, MLPConfig


@dataclass(frozen=True)
class ModelSpec:
    """How to build one named model."""

    config_class: type
    module_class: type[nn.Module]
    defaults: dict[str, Any]  # settings that differ from the config class's defaults
    uses_scene: bool  # whether the scene features reach the model

    @property
    def fixed(self) -> dict[str, Any]:
        """Settings that make the model what its name says (they cannot be overridden)."""
        return {"scene": self.uses_scene} if "scene" in self.defaults else {}


# DIET's transformer is 128 wide here, not Rasa's 256: a quarter of the work per token, so that
# DIET-M reaches its best validation accuracy within 15 minutes on 2 CPU cores.
MODELS: dict[str, ModelSpec] = {
    "majority": ModelSpec(MajorityConfig, Majority, {}, False),
    "mlp": ModelSpec(MLPConfig, MLP, {"scene": False}, False),
    "mlp-m": ModelSpec(MLPConfig, MLP, {"scene": True}, True),
    "diet": ModelSpec(DIETConfig, DIET, {"scene": False, "embedding_dimension": 20,
                                         "transformer_size": 128}, False),
    "diet-m": ModelSpec(DIETConfig, DIET, {"scene": True, "embedding_dimension": 40,
                                           "transformer_size": 128}, True),
}
MODEL_NAMES: tuple[str, ...] = tuple(MODELS)

__all__ = ["DIET", "DIETConfig", "MLP", "MLPConfig", "MODELS", "MODEL_NAMES", "Majority",
           "MajorityConfig", "ModelSpec"]
