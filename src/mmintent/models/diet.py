"""DIET (intent part) and DIET-M, the paper's multi-modal extension (docs/models.md).

Per text: sparse token features -> randomly connected sparse layer (128) with sparse input
dropout; concatenated with the dense tok2vec vectors when present; a sentence token carrying the
sentence-level features (sum of the sparse features through its own layer, mean of the dense
vectors) is appended after the last token; a pre-norm transformer encoder (2 layers, 256,
4 heads, sinusoidal positions, randomly connected linear layers) reads the sequence; its output at
the sentence token is the text's representation.

DIET: that representation -> linear embedding (20); DIET-M: [representation, scene] -> dropout
0.1 -> 256 ReLU -> 128 ReLU -> 40. Every intent has a learned embedding of the same width; the
score of an intent is the dot product, the loss the softmax cross-entropy over the true intent
and all others (with 16 intents, Rasa's 20 sampled negatives are all of them); confidences are
the softmax over all intents. Defaults in brackets are Rasa 3.x ``DIETClassifier``'s.

The entity half (``entity_roles`` set, as the defaults of DIET-M): the transformer's output at
every token -> ``entity_layers`` encoder layers of the head's own and a LayerNorm (none: the
shared output's LayerNorm) -> linear -> a score per BILOU tag of the roles
(``mmintent.models.bilou``) -> a linear-chain CRF (``mmintent.models.crf``); the loss adds the
CRF's negative log-likelihood of the true tags (per text, averaged over the batch's texts whose
tags are known), times ``entity_loss_weight``, to the intent loss, so that one forward pass
gives the intent and the entities, as Rasa's DIET does. Adam scales each parameter's steps by
its own gradient's size, so the weight hardly slows the head's own layers; what it sets is how
much the entities pull on the encoder the intent shares (docs/grounding.md). The head's layers
are not L2-penalised. Without an entity head the last encoder layer computes the sentence
token only.

The text encoder runs once per unique text in a batch; rows of the same text (several scenes)
share its output, and so in training also its dropout masks. Of the sparse layers' masked
tables only the kept entries are parameters.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from mmintent.core.scene_features import SCENE_DIM
from mmintent.models.base import IntentModel
from mmintent.models.bilou import TagSet
from mmintent.models.crf import CRF
from mmintent.models.diet_config import DIETConfig
from mmintent.models.inputs import Batch
from mmintent.models.optim import make_optimizer


class RandomlyConnectedLinear(nn.Module):
    """A linear layer whose weight is multiplied by a fixed random 0/1 mask.

    The mask keeps about ``density`` of the weights, plus a tiled identity so that every input
    and every output keeps at least one connection (as Rasa's ``RandomlyConnectedDense``).
    """

    MASKED_WEIGHT = "linear.weight"  # stored as its kept entries (mmintent.models.weights)

    def __init__(self, in_features: int, out_features: int, density: float,
                 generator: torch.Generator, bias: bool = True) -> None:
        super().__init__()
        self.linear = nn.Linear(in_features, out_features, bias=bias)
        self.register_buffer("mask", connection_mask(out_features, in_features, density,
                                                     generator))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.linear(x, masked(self, self.linear.weight), self.linear.bias)


def masked(layer: nn.Module, weight: torch.Tensor) -> torch.Tensor:
    """``weight * layer.mask`` (cached without autograd, as ``formed``)."""
    return formed(layer, (weight, layer.mask), lambda: weight * layer.mask)


def formed(layer: nn.Module, sources: tuple[torch.Tensor, ...],
           form: Callable[[], torch.Tensor]) -> torch.Tensor:
    """``form()``, a tensor derived from ``sources``; without autograd it is kept on ``layer``
    until one of them changes (prediction then skips forming a large tensor per call)."""
    if torch.is_grad_enabled():
        return form()
    key = tuple((id(t), t._version) for t in sources)
    if getattr(layer, "_formed_key", None) != key:
        layer._formed = form()
        layer._formed_key = key
    return layer._formed


def connection_mask(rows: int, cols: int, density: float,
                    generator: torch.Generator) -> torch.Tensor:
    """(rows, cols) float 0/1: random entries below ``density`` or on the tiled identity."""
    random_part = torch.rand(rows, cols, generator=generator) < density
    index = torch.arange(max(rows, cols))
    random_part[index % rows, index % cols] = True
    return random_part.float()


class SparseLinear(nn.Module):
    """Sparse count features -> dense: a masked (num_features, out) table summed per bag.

    Only the entries the mask keeps are parameters (``values``, about a fifth of the table, in
    row-major order); the table is formed from them with zeros elsewhere. This computes what a
    dense weight times the mask computes, number for number, while the gradient, the L2 penalty
    and the optimiser touch the kept entries only. Saved and loaded as the dense ``weight``
    table (zeros where the mask is 0); the model folder stores its kept entries only
    (``mmintent.models.weights``).
    """

    MASKED_WEIGHT = "weight"

    def __init__(self, num_features: int, out_features: int, density: float,
                 generator: torch.Generator) -> None:
        super().__init__()
        rows = max(num_features, 1)
        weight = nn.init.xavier_uniform_(torch.empty(rows, out_features))
        self.bias = nn.Parameter(torch.zeros(out_features))
        self.register_buffer("mask", connection_mask(rows, out_features, density, generator))
        self.register_buffer("kept", self.mask.flatten().nonzero().flatten(), persistent=False)
        self.values = nn.Parameter(weight.flatten()[self.kept])

    def table(self) -> torch.Tensor:
        """(rows, out): the kept values in place, 0 elsewhere (cached without autograd)."""
        return formed(self, (self.values, self.kept), self._form_table)

    def _form_table(self) -> torch.Tensor:
        rows, out = self.mask.shape
        return self.values.new_zeros(rows * out).index_copy(0, self.kept, self.values) \
            .view(rows, out)

    def forward(self, ids: torch.Tensor, counts: torch.Tensor,
                offsets: torch.Tensor) -> torch.Tensor:
        """ids, counts (I,), offsets (G,) -> (G, out): sum of count x masked row per bag."""
        return F.embedding_bag(ids, self.table(), offsets, mode="sum",
                               per_sample_weights=counts) + self.bias

    def _save_to_state_dict(self, destination, prefix, keep_vars):  # noqa: ANN001 - torch's
        super()._save_to_state_dict(destination, prefix, keep_vars)
        del destination[prefix + "values"]
        if keep_vars:
            destination[prefix + "weight"] = self._form_table()
        else:  # a plain copy: no autograd graph (the trainer saves its best state per epoch)
            with torch.no_grad():
                destination[prefix + "weight"] = self._form_table()

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict,  # noqa: ANN001
                              missing_keys, unexpected_keys, error_msgs):
        weight, mask = state_dict.get(prefix + "weight"), state_dict.get(prefix + "mask")
        if weight is not None and mask is not None and weight.shape == mask.shape:
            state_dict = dict(state_dict)
            kept = mask.flatten().nonzero().flatten()
            state_dict[prefix + "values"] = weight.flatten()[kept]
            del state_dict[prefix + "weight"]
            if kept.shape != self.kept.shape:  # another mask: the parameter takes its size
                self.values.data = torch.empty(kept.shape, dtype=self.values.dtype)
            self.kept = kept
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict,
                                      missing_keys, unexpected_keys, error_msgs)


class EncoderLayer(nn.Module):
    """Pre-norm transformer layer: x + MHA(LN(x)), then x + FFN(LN(x)), GELU in the FFN."""

    def __init__(self, config: DIETConfig, generator: torch.Generator) -> None:
        super().__init__()
        size, density = config.transformer_size, config.connection_density
        self.heads = config.num_heads
        self.attention_dropout = config.attention_dropout
        self.norm_attention = nn.LayerNorm(size, eps=1e-6)
        self.qkv = RandomlyConnectedLinear(size, 3 * size, density, generator)
        self.attention_out = RandomlyConnectedLinear(size, size, density, generator)
        self.norm_ffn = nn.LayerNorm(size, eps=1e-6)
        self.ffn_in = RandomlyConnectedLinear(size, config.ffn_multiplier * size, density,
                                              generator)
        self.ffn_out = RandomlyConnectedLinear(config.ffn_multiplier * size, size, density,
                                               generator)
        self.dropout = nn.Dropout(config.drop_rate)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor,
                query_pos: torch.Tensor | None = None) -> torch.Tensor:
        """x (U, L, C), key_mask (U, 1, 1, L) True where a key is a real position.

        Returns (U, L, C); with ``query_pos`` (U,) only the output at that position of each
        sequence, (U, 1, C): the same numbers for a fraction of the work (the last layer).
        """
        batch, length, size = x.shape
        head_size = size // self.heads
        normed = self.norm_attention(x)
        if query_pos is None:
            q, k, v = self.qkv(normed).split(size, dim=-1)  # 3 x (U, L, C)
        else:
            x = x[torch.arange(batch), query_pos][:, None]  # (U, 1, C)
            weight, bias = masked(self.qkv, self.qkv.linear.weight), self.qkv.linear.bias
            q = F.linear(normed[torch.arange(batch), query_pos][:, None], weight[:size],
                         bias[:size])  # (U, 1, C)
            k, v = F.linear(normed, weight[size:], bias[size:]).split(size, dim=-1)
        q = q.view(batch, -1, self.heads, head_size).transpose(1, 2)  # (U, h, Lq, C/h)
        k, v = (t.view(batch, length, self.heads, head_size).transpose(1, 2)
                for t in (k, v))  # (U, h, L, C/h)
        attended = F.scaled_dot_product_attention(
            q, k, v, attn_mask=key_mask,
            dropout_p=self.attention_dropout if self.training else 0.0)  # (U, h, Lq, C/h)
        attended = attended.transpose(1, 2).reshape(batch, -1, size)  # (U, Lq, C)
        x = x + self.dropout(self.attention_out(attended))
        hidden = self.dropout(F.gelu(self.ffn_in(self.norm_ffn(x))))  # (U, Lq, 4C)
        return x + self.dropout(self.ffn_out(hidden))  # (U, Lq, C)


class DIET(IntentModel):
    """DIET / DIET-M over a ``Batch``: scores (B, K) are text-intent similarities."""

    def __init__(self, config: DIETConfig) -> None:
        super().__init__()
        self.config = config
        generator = torch.Generator().manual_seed(config.mask_seed)
        density, width = config.connection_density, config.dense_dimension
        self.token_sparse = SparseLinear(config.num_features, width, density, generator)
        self.sentence_sparse = SparseLinear(config.num_features, width, density, generator)
        self.dense_dropout = nn.Dropout(config.dense_input_dropout)
        size = config.transformer_size
        self.input_projection = RandomlyConnectedLinear(width + config.dense_dim, size,
                                                        density, generator)
        self.input_dropout = nn.Dropout(config.drop_rate)
        self.layers = nn.ModuleList(EncoderLayer(config, generator)
                                    for _ in range(config.transformer_layers))
        self.norm_out = nn.LayerNorm(size, eps=1e-6)
        if config.scene:
            sizes = [size + SCENE_DIM, *config.scene_hidden]
            self.joint_dropout = nn.Dropout(config.scene_dropout)
            head: list[nn.Module] = []
            for n_in, n_out in zip(sizes, sizes[1:]):
                head += [nn.Linear(n_in, n_out), nn.ReLU()]
            head.append(nn.Linear(sizes[-1], config.embedding_dimension))
            self.text_embed = nn.Sequential(*head)
        else:
            self.text_embed = nn.Sequential(nn.Linear(size, config.embedding_dimension))
        self.intent_embed = nn.Embedding(config.num_intents, config.embedding_dimension)
        self.tag_set = TagSet(tuple(config.entity_roles)) if config.entity_roles else None
        if self.tag_set is not None:
            self.entity_layers = nn.ModuleList(EncoderLayer(config, generator)
                                               for _ in range(config.entity_layers))
            if config.entity_layers:
                self.entity_norm = nn.LayerNorm(size, eps=1e-6)
            self.entity_tags = nn.Linear(size, len(self.tag_set))
            self.crf = CRF(len(self.tag_set))

    def encode_texts(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The transformer output at each unique text's sentence token (U, C), and with an
        entity head its output at every position (U, L, C), else None."""
        num_texts, lengths = batch.num_texts, batch.text_lengths
        counts = batch.counts
        if self.training and self.config.drop_rate > 0:  # sparse input dropout: drop entries
            counts = counts * (torch.rand_like(counts) >= self.config.drop_rate)
        tokens = self.token_sparse(batch.ids, counts, batch.token_offsets)  # (T, 128)
        sentence = self.sentence_sparse(batch.ids, counts, batch.text_offsets)  # (U, 128)
        if self.config.dense_dim:
            dense = self.dense_dropout(batch.dense)  # (T, D)
            dense_sum = torch.zeros(num_texts, dense.shape[1]).index_add_(0, batch.token_text,
                                                                           dense)
            dense_mean = dense_sum / lengths.clamp(min=1)[:, None].float()  # (U, D)
            tokens = torch.cat([tokens, dense], dim=1)  # (T, 128 + D)
            sentence = torch.cat([sentence, dense_mean], dim=1)  # (U, 128 + D)
        max_len = int(lengths.max()) + 1 if num_texts else 1
        sequence = tokens.new_zeros(num_texts, max_len, tokens.shape[1])  # (U, L, F)
        sequence[batch.token_text, batch.token_pos] = tokens
        sentence_pos = lengths  # the sentence token sits right after the last token
        sequence[torch.arange(num_texts), sentence_pos] = sentence
        positions = torch.arange(max_len)
        key_mask = (positions[None, :] <= sentence_pos[:, None])[:, None, None, :]  # (U,1,1,L)
        size = self.config.transformer_size
        x = self.input_projection(sequence) * math.sqrt(size)  # (U, L, C)
        x = self.input_dropout(x + sinusoidal_positions(max_len, size))
        every = self.tag_set is not None  # the entity head reads every position
        for i, layer in enumerate(self.layers):
            if i == len(self.layers) - 1 and not every:
                # only the sentence token's output is used: the last layer computes just it
                x = layer(x, key_mask, query_pos=sentence_pos)  # (U, 1, C)
                return self.norm_out(x[:, 0]), None  # (U, C)
            x = layer(x, key_mask)  # (U, L, C)
        out = self.norm_out(x)
        sentence = out[torch.arange(num_texts), sentence_pos]
        if not every:
            return sentence, None
        if not self.config.entity_layers:
            return sentence, out
        for layer in self.entity_layers:
            x = layer(x, key_mask)  # (U, L, C)
        return sentence, self.entity_norm(x)

    def forward(self, batch: Batch, targets: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """similarities (B, K); the loss (softmax cross-entropy + L2, plus the entity loss
        where the batch has tags) only with targets (B,)."""
        scores, emissions = self.outputs(batch)
        loss = None
        if targets is not None:
            loss = F.cross_entropy(scores, targets) + self.config.regularization_constant * \
                self.l2_penalty()
            if emissions is not None and batch.tags is not None:
                loss = loss + self.config.entity_loss_weight * self.entity_loss(emissions,
                                                                                batch)
        return scores, loss

    def outputs(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The intent similarities (B, K) and, with an entity head, each unique text's tag
        scores at its tokens (U, L, tags), from one pass of the encoder."""
        sentence, tokens = self.encode_texts(batch)
        emissions = None if tokens is None else self.entity_tags(tokens)  # (U, L, tags)
        return self.intent_scores(sentence, batch), emissions

    def entity_loss(self, emissions: torch.Tensor, batch: Batch) -> torch.Tensor:
        """The CRF's negative log-likelihood of the true tags, averaged over the texts whose
        tags are known (0 when none is)."""
        known = batch.tagged & (batch.text_lengths > 0)
        if not bool(known.any()):
            return emissions.new_zeros(())
        lengths = batch.text_lengths[known]
        width = batch.tags.shape[1]
        mask = torch.arange(width)[None, :] < lengths[:, None]  # (U', T)
        likelihood = self.crf.log_likelihood(emissions[known, :width], batch.tags[known], mask)
        return -likelihood.mean()

    def decode_entities(self, emissions: torch.Tensor, batch: Batch
                        ) -> list[tuple[list[int], list[float]]]:
        """Each unique text's best tag path (CRF Viterbi) and its tokens' marginal
        confidences; an empty path for a text without tokens."""
        lengths = batch.text_lengths
        result: list[tuple[list[int], list[float]]] = [([], [])] * batch.num_texts
        present = torch.nonzero(lengths > 0).flatten()
        if len(present):
            width = int(lengths.max())
            mask = torch.arange(width)[None, :] < lengths[present][:, None]
            paths, confidences = self.crf.decode(emissions[present, :width], mask)
            for index, path, confidence in zip(present.tolist(), paths, confidences):
                result[index] = (path, confidence)
        return result

    def intent_scores(self, sentence: torch.Tensor, batch: Batch) -> torch.Tensor:
        """(B, K): each row's text representation (with its scene for DIET-M) against every
        intent's embedding."""
        text = sentence[batch.text_index]  # (B, C)
        if self.config.scene:
            if self.config.drop_scene_features:
                text = self.joint_dropout(torch.cat([text, batch.scene], dim=1))  # (B, C + 4)
            else:
                text = torch.cat([self.joint_dropout(text), batch.scene], dim=1)  # (B, C + 4)
        return self.text_embed(text) @ self.intent_embed.weight.T  # (B, K)

    def l2_penalty(self) -> torch.Tensor:
        """Sum of squared kernels of the layers Rasa regularises: the sparse layers (their kept
        entries), the transformer's input projection (masked) and the embedding layers.
        DIET-M's joint ReLU layers are left free: they must place sharp thresholds on the scene
        features."""
        kernels = [self.token_sparse.values, self.sentence_sparse.values,
                   self.input_projection.linear.weight * self.input_projection.mask,
                   self.text_embed[-1].weight, self.intent_embed.weight]
        return sum(k.pow(2).sum() for k in kernels)

    @classmethod
    def data_settings(cls, num_features: int, dense_dim: int, seed: int,
                      given: dict[str, Any]) -> dict[str, Any]:
        """The featurizer's sizes; the connection masks follow the training seed unless a
        mask_seed is given."""
        return {"num_features": num_features, "dense_dim": dense_dim,
                "mask_seed": given.get("mask_seed", seed)}

    def configure_optimizer(self, name: str, learning_rate: float) -> torch.optim.Optimizer:
        """As every model, and Adam skips the entries its connection masks hold at 0."""
        return make_optimizer(self.trainable_parameters(), name, learning_rate,
                              self.connection_masks() if name == "adam" else None)

    def connection_masks(self) -> dict[nn.Parameter, torch.Tensor]:
        """Each masked weight with its fixed 0/1 mask: entries where the mask is 0 never get a
        gradient (``MaskedAdam`` spares itself the slow work there)."""
        masks: dict[nn.Parameter, torch.Tensor] = {}
        for module in self.modules():
            if isinstance(module, RandomlyConnectedLinear):
                masks[module.linear.weight] = module.mask
        return masks


def sinusoidal_positions(length: int, size: int) -> torch.Tensor:
    """(L, C) sine on even, cosine on odd channels (the original transformer's encoding)."""
    position = torch.arange(length, dtype=torch.float32)[:, None]  # (L, 1)
    rates = 1.0 / torch.pow(10000.0, (2 * (torch.arange(size) // 2)).float() / size)  # (C,)
    angles = position * rates  # (L, C)
    encoding = torch.zeros(length, size)
    encoding[:, 0::2] = torch.sin(angles[:, 0::2])
    encoding[:, 1::2] = torch.cos(angles[:, 1::2])
    return encoding
