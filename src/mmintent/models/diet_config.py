"""The settings of DIET and DIET-M (``mmintent.models.diet``), in a module of their own: reading
a model folder's settings imports no torch."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class DIETConfig:
    """Settings of DIET and DIET-M."""

    num_features: int = 0  # size of the sparse feature space (from the vocabularies)
    dense_dim: int = 0  # width of the dense token vectors (0: none)
    num_intents: int = 16  # size of the label space
    scene: bool = False  # DIET-M: join the scene features after the transformer
    dense_dimension: int = 128  # width of the sparse -> dense layers [128]
    connection_density: float = 0.2  # share of weights kept by the fixed random masks [0.2]
    drop_rate: float = 0.2  # dropout in the transformer and on sparse inputs [0.2]
    dense_input_dropout: float = 0.2  # dropout on the dense token vectors [0.2]
    attention_dropout: float = 0.0  # dropout on attention weights [0.0]
    transformer_layers: int = 2  # encoder layers [2]
    transformer_size: int = 256  # encoder width [256]
    num_heads: int = 4  # attention heads [4]
    ffn_multiplier: int = 4  # feed-forward width = this x transformer_size [4]
    embedding_dimension: int = 20  # width of text and intent embeddings [20]; DIET-M 40
    scene_dropout: float = 0.1  # DIET-M: dropout before the joint layers (the paper: 0.1)
    drop_scene_features: bool = False  # apply that dropout to the 4 scene features too (the
    # paper's literal layout); off, it acts on the text part only, because inverted dropout
    # scales kept inputs by 1/(1-p) in training and so moves the learned 0.5 m / 60 degree
    # thresholds at test time
    scene_hidden: list[int] = field(default_factory=lambda: [256, 128])  # DIET-M ReLU layers
    regularization_constant: float = 0.002  # L2 on input, embedding and head kernels [0.002]
    mask_seed: int = 0  # seed of the fixed connection masks (set from the training seed)
    # DIET's entity half: BILOU tags of these roles over the tokens, by a linear layer on the
    # transformer's token outputs and a CRF, trained jointly with the intent (empty: none)
    entity_roles: list[str] = field(default_factory=list)
    entity_loss_weight: float = 1.0  # the CRF's negative log-likelihood's weight in the loss
    entity_layers: int = 0  # encoder layers of the entity head's own on the shared output
    feasible_intents: bool = False  # choose the intent among those the scene features allow
    # (mmintent.models.feasible); read at prediction only, so it leaves training as it is
    position_error_m: float = 0.0  # the perception's error in a distance: feasible_intents
    # keeps the intents of every scene within it (read at prediction only)
    heading_error_deg: float = 0.0  # the same in the bearing


# Settings added after model folders were first written, with the value that gives the
# behaviour from before them: a folder without them has no entity head and scores every intent.
ADDED_MODEL_SETTINGS: dict[str, Any] = {"entity_roles": [], "entity_loss_weight": 1.0,
                                        "entity_layers": 0, "feasible_intents": False,
                                        "position_error_m": 0.0, "heading_error_deg": 0.0}
