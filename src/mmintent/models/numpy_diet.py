"""DIET and DIET-M in NumPy: the answer path of ``IntentClassifier.predict`` without torch.

The same computation as ``mmintent.models.diet.DIET`` in inference (no dropout), from the same
state dict, for one text at a time: the sparse layers (the masked tables' rows weighted by the
counts, summed per token and per sentence), the dense token vectors and their mean, the
sentence token after the last token, the input projection scaled by sqrt(C) plus sinusoidal
positions, the pre-norm encoder layers (the last one only at the sentence token), the final
LayerNorm, for DIET-M the scene features joined through the ReLU layers, and the dot products
with the intent embeddings. Masked weights are multiplied by their masks once, at load.

A text's scores do not depend on the other texts of a batch (keys past a text's sentence token
are masked out), so one text alone gives what the torch model gives it in any batch, up to
float32 rounding (a test holds every intent equal and the confidences within 1e-5 on real
model folders). ``expected_shapes`` is the state dict the settings imply, checked on load
without building the torch module. Where the answer path sets ``compiled``, the encoder from
the input rows (``sequence``) on runs as one ONNX Runtime graph of the same weights
(``mmintent.models.compiled``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mmintent.core.scene_features import SCENE_DIM

LAYER_NORM_EPS = 1e-6  # DIET's LayerNorms
_LINEAR_PARTS = ("qkv", "attention_out", "ffn_in", "ffn_out")


def expected_shapes(config: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    """The state dict of ``DIET(DIETConfig(**config))``: key -> shape (all float32)."""
    width, size = config["dense_dimension"], config["transformer_size"]
    rows = max(config["num_features"], 1)
    shapes: dict[str, tuple[int, ...]] = {}
    for name in ("token_sparse", "sentence_sparse"):
        shapes |= {f"{name}.bias": (width,), f"{name}.mask": (rows, width),
                   f"{name}.weight": (rows, width)}
    shapes |= _masked_linear("input_projection", width + config["dense_dim"], size)
    hidden = config["ffn_multiplier"] * size
    for i in range(config["transformer_layers"]):
        shapes |= _encoder_layer(f"layers.{i}.", size, hidden)
    shapes |= {"norm_out.weight": (size,), "norm_out.bias": (size,)}
    sizes = [size + SCENE_DIM, *config["scene_hidden"]] if config["scene"] else [size]
    sizes.append(config["embedding_dimension"])
    for i, (n_in, n_out) in enumerate(zip(sizes, sizes[1:])):
        shapes |= {f"text_embed.{2 * i}.weight": (n_out, n_in),
                   f"text_embed.{2 * i}.bias": (n_out,)}
    shapes["intent_embed.weight"] = (config["num_intents"], config["embedding_dimension"])
    roles = config.get("entity_roles") or []
    if roles:
        tags = 1 + 4 * len(roles)  # mmintent.models.bilou.TagSet
        shapes |= {"entity_tags.weight": (tags, size), "entity_tags.bias": (tags,),
                   "crf.transitions": (tags, tags)}
        for i in range(config.get("entity_layers", 0)):
            shapes |= _encoder_layer(f"entity_layers.{i}.", size, hidden)
        if config.get("entity_layers", 0):
            shapes |= {"entity_norm.weight": (size,), "entity_norm.bias": (size,)}
    return shapes


def _encoder_layer(prefix: str, size: int, hidden: int) -> dict[str, tuple[int, ...]]:
    shapes = {prefix + "norm_attention.weight": (size,), prefix + "norm_attention.bias": (size,)}
    shapes |= _masked_linear(prefix + "qkv", size, 3 * size)
    shapes |= _masked_linear(prefix + "attention_out", size, size)
    shapes |= {prefix + "norm_ffn.weight": (size,), prefix + "norm_ffn.bias": (size,)}
    shapes |= _masked_linear(prefix + "ffn_in", size, hidden)
    return shapes | _masked_linear(prefix + "ffn_out", hidden, size)


def _masked_linear(prefix: str, n_in: int, n_out: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.mask": (n_out, n_in), f"{prefix}.linear.weight": (n_out, n_in),
            f"{prefix}.linear.bias": (n_out,)}


class NumpyDIET:
    """``scores(features, scene)`` -> (K,) float32 intent similarities of one text."""

    def __init__(self, config: dict[str, Any], state: dict[str, np.ndarray]) -> None:
        self.config = config
        f32 = {key: np.asarray(value, dtype=np.float32) for key, value in state.items()}
        self.token_table = f32["token_sparse.weight"] * f32["token_sparse.mask"]
        self.token_bias = f32["token_sparse.bias"]
        self.sentence_table = f32["sentence_sparse.weight"] * f32["sentence_sparse.mask"]
        self.sentence_bias = f32["sentence_sparse.bias"]
        self.projection = _linear(f32, "input_projection")
        self.size = config["transformer_size"]
        self.heads = config["num_heads"]
        self.layers = [_encoder(f32, f"layers.{i}.")
                       for i in range(config["transformer_layers"])]
        self.norm_out = (f32["norm_out.weight"], f32["norm_out.bias"])
        count = len(config["scene_hidden"]) + 1 if config["scene"] else 1
        self.head = [(f32[f"text_embed.{2 * i}.weight"].T.copy(), f32[f"text_embed.{2 * i}.bias"])
                     for i in range(count)]
        self.intents = f32["intent_embed.weight"].T.copy()  # (E, K)
        self.entity_head = None  # (weight (C, tags), bias, transitions) with an entity head
        self.entity_layers = [_encoder(f32, f"entity_layers.{i}.")
                              for i in range(config.get("entity_layers", 0))]
        if config.get("entity_roles"):
            self.entity_head = (f32["entity_tags.weight"].T.copy(), f32["entity_tags.bias"],
                                f32["crf.transitions"])
        if self.entity_layers:
            self.entity_norm = (f32["entity_norm.weight"], f32["entity_norm.bias"])
        self._positions = np.zeros((0, self.size), dtype=np.float32)
        # the encoder as a compiled graph (``mmintent.models.compiled``), set by the answer
        # path where ONNX Runtime is installed; None: the layers below, in NumPy
        self.compiled: Any = None
        self._last: tuple[Any, np.ndarray] | None = None  # (features, their encoding)
        self._last_decoded: tuple[np.ndarray, Any] | None = None  # (tokens, their CRF path)

    def positions(self, length: int) -> np.ndarray:
        """(length, C) sinusoidal positions (as ``diet.sinusoidal_positions``), cached."""
        if len(self._positions) < length:
            self._positions = sinusoidal_positions(max(length, 2 * len(self._positions)),
                                                   self.size)
        return self._positions[:length]

    def encode(self, features: Any) -> np.ndarray:
        """The text's representation (C,): the encoder's output at its sentence token."""
        if self.compiled is not None:
            return self._run_compiled(features)[0][0]
        return _layer_norm(self.encode_all(features, every=False)[-1], *self.norm_out)

    def encode_tokens(self, features: Any) -> tuple[np.ndarray, np.ndarray]:
        """The text's representation (C,) and the entity head's input at its tokens (T, C)."""
        if self.compiled is not None and self.entity_head is not None:
            sentence, tokens = self._run_compiled(features)
            return sentence[0], tokens
        x = self.encode_all(features, every=True)  # (T + 1, C)
        sentence = _layer_norm(x[-1], *self.norm_out)
        if not self.entity_layers:
            return sentence, _layer_norm(x[:-1], *self.norm_out)
        for layer in self.entity_layers:
            x = self._layer(layer, x, last=False)
        return sentence, _layer_norm(x[:-1], *self.entity_norm)

    def _run_compiled(self, features: Any) -> list[np.ndarray]:
        sequence = self.sequence(features)
        return self.compiled.run(sequence=sequence, positions=self.positions(len(sequence)))

    def encode_all(self, features: Any, every: bool) -> np.ndarray:
        """The shared encoder's output before its LayerNorm (T + 1, C) at every token and the
        sentence token (last), or with ``every`` False at the sentence token only, (1, C)."""
        sequence = self.sequence(features)
        weight, bias = self.projection
        x = (sequence @ weight + bias) * np.float32(math.sqrt(self.size))
        x = x + self.positions(len(sequence))
        for i, layer in enumerate(self.layers):
            x = self._layer(layer, x, last=not every and i == len(self.layers) - 1)
        return x if every or not self.layers else x[-1:]

    def sequence(self, features: Any) -> np.ndarray:
        """The encoder's input rows (T + 1, F): each token's sparse layer output and dense
        vector, then the sentence row (the sentence layer, the dense vectors' mean)."""
        ids, counts, offsets = features.ids, features.counts, features.offsets
        length = len(offsets) - 1
        width = self.token_table.shape[1]
        weighted = self.token_table[ids] * counts[:, None]  # (I, W)
        tokens = np.zeros((length, width), dtype=np.float32)
        filled = offsets[:-1] < offsets[1:]
        if len(ids):
            tokens[filled] = np.add.reduceat(weighted, offsets[:-1][filled], axis=0)
        tokens += self.token_bias
        sentence = (self.sentence_table[ids] * counts[:, None]).sum(axis=0, dtype=np.float32)
        sentence = sentence + self.sentence_bias
        if self.config["dense_dim"]:
            dense = features.dense  # (T, D)
            mean = dense.sum(axis=0, dtype=np.float32) / np.float32(max(length, 1))
            tokens = np.concatenate([tokens, dense], axis=1)
            sentence = np.concatenate([sentence, mean])
        return np.concatenate([tokens, sentence[None, :]])  # (L, F), L = T + 1

    def _layer(self, layer: dict, x: np.ndarray, last: bool) -> np.ndarray:
        """One pre-norm encoder layer on x (L, C); with ``last`` only the sentence token's
        output (1, C). The sums are those of the plain expression, in place where a
        temporary would only be thrown away."""
        size, heads = self.size, self.heads
        head_size = size // heads
        normed = _layer_norm(x, *layer["norm_attention"])
        weight, bias = layer["qkv"]
        if last:
            q = normed[-1:] @ weight[:, :size] + bias[:size]  # (1, C)
            kv = normed @ weight[:, size:] + bias[size:]
            k, v = kv[:, :size], kv[:, size:]
            x = x[-1:]
        else:
            qkv = normed @ weight
            qkv += bias
            q, k, v = qkv[:, :size], qkv[:, size:2 * size], qkv[:, 2 * size:]
        q = q.reshape(len(q), heads, head_size).transpose(1, 0, 2)  # (h, Lq, d)
        k = k.reshape(len(k), heads, head_size).transpose(1, 2, 0)  # (h, d, L)
        v = v.reshape(len(v), heads, head_size).transpose(1, 0, 2)  # (h, L, d)
        attention = q @ k  # (h, Lq, L) logits
        attention *= np.float32(1.0 / math.sqrt(head_size))
        attention -= attention.max(axis=-1, keepdims=True)
        np.exp(attention, out=attention)
        attention /= attention.sum(axis=-1, keepdims=True)
        attended = (attention @ v).transpose(1, 0, 2).reshape(len(x), size)  # (Lq, C)
        weight, bias = layer["attention_out"]
        out = attended @ weight
        out += bias
        x = x + out
        weight, bias = layer["ffn_in"]
        hidden = _layer_norm(x, *layer["norm_ffn"]) @ weight
        hidden += bias
        weight, bias = layer["ffn_out"]
        out = gelu(hidden) @ weight
        out += bias
        out += x
        return out

    def scores(self, features: Any, scene: np.ndarray) -> np.ndarray:
        """(K,) float32 similarities of one text (``TextFeatures``) in one standardised
        ``scene`` (SCENE_DIM,)."""
        return self.intent_scores(self.encode(features), scene)

    def outputs(self, features: Any, scene: np.ndarray
                ) -> tuple[np.ndarray, tuple[list[int], list[float]] | None]:
        """The intent similarities (K,) and, with an entity head, the text's best tag path
        and its tokens' confidences (``numpy_crf.decode``), from one pass of the encoder."""
        if self.entity_head is None:
            return self.scores(features, scene), None
        sentence, tokens = self._encoded(features)
        return self.intent_scores(sentence, scene), self._decode(tokens)

    def tag_path(self, features: Any) -> tuple[list[int], list[float]] | None:
        """The text's best tag path and its tokens' confidences (None without an entity
        head); its encoding is kept for an ``outputs`` call on the same features that
        follows (a room's command: the entities first, the intent in the grounded scene)."""
        return None if self.entity_head is None else self._decode(self._encoded(features)[1])

    def _encoded(self, features: Any) -> tuple[np.ndarray, np.ndarray]:
        """``encode_tokens(features)``, kept for the last features object."""
        last = self._last
        if last is not None and last[0] is features:
            return last[1]
        encoded = self.encode_tokens(features)
        self._last = (features, encoded)
        return encoded

    def _decode(self, tokens: np.ndarray) -> tuple[list[int], list[float]]:
        """The CRF's decoding of the head's input ``tokens``, kept for the last one (a room's
        command decodes once for its entities and its prediction)."""
        from mmintent.models.numpy_crf import decode

        last = self._last_decoded
        if last is not None and last[0] is tokens:
            return last[1]
        weight, bias, transitions = self.entity_head
        decoded = decode(tokens @ weight + bias, transitions)  # emissions (T, tags)
        self._last_decoded = (tokens, decoded)
        return decoded

    def intent_scores(self, text: np.ndarray, scene: np.ndarray) -> np.ndarray:
        """(K,) from the text's representation (C,) and the standardised scene."""
        if self.config["scene"]:
            text = np.concatenate([text, np.asarray(scene, dtype=np.float32)])
        for i, (weight, bias) in enumerate(self.head):
            text = text @ weight + bias
            if i < len(self.head) - 1:
                text = np.maximum(text, 0)
        return text @ self.intents


def _encoder(f32: dict[str, np.ndarray], prefix: str) -> dict[str, Any]:
    """One encoder layer's weights (masked linear parts transposed, LayerNorms)."""
    layer: dict[str, Any] = {part: _linear(f32, prefix + part) for part in _LINEAR_PARTS}
    layer["norm_attention"] = (f32[prefix + "norm_attention.weight"],
                               f32[prefix + "norm_attention.bias"])
    layer["norm_ffn"] = (f32[prefix + "norm_ffn.weight"], f32[prefix + "norm_ffn.bias"])
    return layer


def _linear(state: dict[str, np.ndarray], prefix: str) -> tuple[np.ndarray, np.ndarray]:
    """A randomly connected layer's (masked weight transposed (in, out), bias)."""
    weight = state[f"{prefix}.linear.weight"] * state[f"{prefix}.mask"]
    return np.ascontiguousarray(weight.T), state[f"{prefix}.linear.bias"]


def _layer_norm(x: np.ndarray, weight: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """LayerNorm over the last axis: the mean and variance as ``np.mean`` computes them (the
    float32 sum divided by the count), in place after the centring."""
    count = np.float32(x.shape[-1])
    centred = x - np.add.reduce(x, axis=-1, keepdims=True) / count
    var = np.add.reduce(centred * centred, axis=-1, keepdims=True) / count
    var += np.float32(LAYER_NORM_EPS)
    np.sqrt(var, out=var)
    centred /= var
    centred *= weight
    centred += bias
    return centred


def sinusoidal_positions(length: int, size: int) -> np.ndarray:
    """(L, C) sine on even, cosine on odd channels, computed as ``diet.sinusoidal_positions``
    (float32 throughout)."""
    position = np.arange(length, dtype=np.float32)[:, None]
    exponent = (2 * (np.arange(size) // 2)).astype(np.float32) / np.float32(size)
    rates = np.float32(1.0) / np.power(np.float32(10000.0), exponent)
    angles = position * rates
    encoding = np.zeros((length, size), dtype=np.float32)
    encoding[:, 0::2] = np.sin(angles[:, 0::2])
    encoding[:, 1::2] = np.cos(angles[:, 1::2])
    return encoding


def gelu(x: np.ndarray) -> np.ndarray:
    """The exact GELU, x * Phi(x) (torch's default, not its tanh approximation), as
    x * (1 - erfc(x / sqrt 2) / 2) in float64 with ``erfc`` to float32's precision; the
    result float32. x >= 0: Phi(x) = 1 - tail / 2; x < 0: Phi(x) = tail / 2 (no cancellation
    for x << 0), chosen by arithmetic that is exact rather than by a masked operation, many
    times slower in NumPy: the tail times -1/2 or +1/2 (0.5 - [x >= 0], exact), plus
    [x >= 0]. Every pass is on float64 arrays (a ufunc that casts float32 or bool operands as
    it goes is twice as slow as a cast and a plain pass), in place where a temporary would
    only be thrown away."""
    x64 = x.astype(np.float64)
    z = x64 * (1.0 / math.sqrt(2.0))
    np.abs(z, out=z)  # |x| / sqrt 2, as |x / sqrt 2| is (the sign is exact)
    phi = _erfc_consuming(z)  # erfc(|x| / sqrt 2), z's memory reused
    positive = (x64 >= 0).astype(np.float64)  # 1 where x >= 0, else 0
    phi *= 0.5 - positive  # -tail / 2 where x >= 0, tail / 2 elsewhere
    phi += positive
    phi *= x64
    return phi.astype(np.float32)


_ERFC = (-0.82215223, 1.48851587, -1.13520398, 0.27886807, -0.18628806, 0.09678418,
         0.37409196, 1.00002368, -1.26551223)


def erfc(z: np.ndarray) -> np.ndarray:
    """erfc(z) for z >= 0 with a relative error below 1.2e-7 (float32's precision): the
    Chebyshev fit of Numerical Recipes (``erfcc``), ten coefficients and one exp, evaluated
    in place (z itself is left as it was)."""
    return _erfc_consuming(np.array(z, dtype=np.float64))


def _erfc_consuming(z: np.ndarray) -> np.ndarray:
    """``erfc`` of a float64 array z that it may overwrite (its memory holds z * z, then the
    result): one array fewer to allocate than a copy would take."""
    t = z * 0.5
    t += 1.0
    np.divide(1.0, t, out=t)
    poly = t * 0.17087277
    for c in _ERFC[:-1]:
        poly += c
        poly *= t
    poly += _ERFC[-1]
    np.multiply(z, z, out=z)
    np.subtract(poly, z, out=z)
    np.exp(z, out=z)
    z *= t
    return z
