"""The answer path's dense layers as compiled graphs: DIET's encoder and spaCy's tok2vec
encoder, run by ONNX Runtime.

At the size of one command (about 20 tokens of 128 channels) NumPy's cost is mostly its own:
every operation is a call, a new array and a pass over memory, and an encoder layer is some
thirty of them. ONNX Runtime runs a graph of the same operations in one call, with fused
kernels (LayerNorm, GELU, the attention's products) and no Python between them. The graphs are
built when a model folder is loaded, from the very arrays the NumPy path multiplies (the masked
weights, already multiplied by their masks): nothing is written or downloaded.

- ``encoder_graph``: from a text's input rows (its tokens' sparse and dense features and the
  sentence row, as ``NumpyDIET.sequence`` builds them) and their positions, the projection
  and the shared encoder layers; outputs the sentence token's representation after the final
  LayerNorm and, with an entity head, the head's input at every token (its own layers and
  LayerNorm). Every layer runs at every row: one command's last layer at the sentence token
  alone saves nothing in one call.
- ``tok2vec_graph``: the window layers of spaCy's ``MaxoutWindowEncoder`` on a text's padded
  word embeddings (the embeddings stay NumPy's, cached per word).

A graph runs with one thread, sequentially: the same input gives the same output, bit for bit
on one machine, and a text's output depends on that text alone (no batch, no state). The
outputs are NumPy's up to float32 rounding, in other orders of summation: on 300 test commands
of the bundled DIET-M the sentence representation within 6e-7, the entity tags' scores within
7e-6, the dense vectors within 3e-6 (``tests/test_compiled.py`` holds every answer's intent,
tags and decision equal and the numbers within 1e-5).

A session is made in the process that first runs it (a worker of ``serve --workers`` forked
from the parent makes its own). Without ``onnxruntime`` and ``onnx`` installed, or with
``MMINTENT_ANSWER_PATH=numpy``, the NumPy layers run (``mmintent.models.answer``).
"""

from __future__ import annotations

import math
import os
import threading
from typing import Any

import numpy as np

OPSET = 18  # LayerNormalization (17), ReduceMax with its axes as an input (18)
_INT64_MAX = np.iinfo(np.int64).max


def available() -> bool:
    """Whether ONNX Runtime and the ONNX graph builder are installed."""
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


class Graph:
    """One ONNX graph under construction: ``op`` adds a node, ``const`` a weight."""

    def __init__(self) -> None:
        self.nodes: list[Any] = []
        self.weights: list[Any] = []
        self._count = 0

    def _name(self, kind: str) -> str:
        self._count += 1
        return f"{kind}_{self._count}"

    def const(self, value: Any) -> str:
        from onnx import numpy_helper

        name = self._name("w")
        self.weights.append(numpy_helper.from_array(np.asarray(value), name))
        return name

    def ints(self, *values: int) -> str:
        return self.const(np.array(values, dtype=np.int64))

    def scalar(self, value: float) -> str:
        return self.const(np.float32(value))

    def op(self, kind: str, inputs: list[str], outputs: int = 1, **attributes: Any
           ) -> Any:
        """The node's output name (a list of them with ``outputs`` > 1)."""
        from onnx import helper

        names = [self._name(kind.lower()) for _ in range(outputs)]
        self.nodes.append(helper.make_node(kind, inputs, names, **attributes))
        return names[0] if outputs == 1 else names

    def linear(self, x: str, weight_bias: tuple[np.ndarray, np.ndarray]) -> str:
        weight, bias = weight_bias
        return self.op("Add", [self.op("MatMul", [x, self.const(np.ascontiguousarray(weight))]),
                               self.const(bias)])

    def layer_norm(self, x: str, weight: np.ndarray, bias: np.ndarray, epsilon: float) -> str:
        return self.op("LayerNormalization", [x, self.const(weight), self.const(bias)],
                       axis=-1, epsilon=float(epsilon))

    def rows(self, x: str, start: int, end: int = _INT64_MAX) -> str:
        """x[start:end] along the first axis."""
        return self.op("Slice", [x, self.ints(start), self.ints(end), self.ints(0)])

    def model(self, inputs: list[tuple[str, list[Any]]], outputs: list[tuple[str, str, list[Any]]]
              ) -> bytes:
        """The serialised model: ``inputs`` (name, shape), ``outputs`` (name, the node output
        it is, shape), every tensor float32."""
        import onnx
        from onnx import TensorProto, helper

        nodes = self.nodes + [helper.make_node("Identity", [source], [name])
                              for name, source, _ in outputs]
        graph = helper.make_graph(
            nodes, "mmintent",
            [helper.make_tensor_value_info(name, TensorProto.FLOAT, shape)
             for name, shape in inputs],
            [helper.make_tensor_value_info(name, TensorProto.FLOAT, shape)
             for name, _, shape in outputs],
            self.weights)
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
        onnx.checker.check_model(model)
        return model.SerializeToString()


def _encoder_layer(graph: Graph, x: str, layer: dict[str, Any], size: int, heads: int,
                   epsilon: float) -> str:
    """One pre-norm encoder layer (``NumpyDIET._layer``) on rows x (L, C)."""
    head_size = size // heads
    by_head = graph.ints(-1, heads, head_size)
    normed = graph.layer_norm(x, *layer["norm_attention"], epsilon)
    q, k, v = graph.op("Split", [graph.linear(normed, layer["qkv"]),
                                 graph.ints(size, size, size)], outputs=3, axis=1)
    q = graph.op("Transpose", [graph.op("Reshape", [q, by_head])], perm=[1, 0, 2])  # (h, L, d)
    k = graph.op("Transpose", [graph.op("Reshape", [k, by_head])], perm=[1, 2, 0])  # (h, d, L)
    v = graph.op("Transpose", [graph.op("Reshape", [v, by_head])], perm=[1, 0, 2])  # (h, L, d)
    logits = graph.op("Mul", [graph.op("MatMul", [q, k]), graph.scalar(1.0 / math.sqrt(head_size))])
    attention = graph.op("Softmax", [logits], axis=-1)
    attended = graph.op("Reshape", [graph.op("Transpose", [graph.op("MatMul", [attention, v])],
                                             perm=[1, 0, 2]), graph.ints(-1, size)])
    x = graph.op("Add", [x, graph.linear(attended, layer["attention_out"])])
    hidden = graph.linear(graph.layer_norm(x, *layer["norm_ffn"], epsilon), layer["ffn_in"])
    # the exact GELU, x * (1 + erf(x / sqrt 2)) / 2 (fused into one kernel by the runtime)
    erf = graph.op("Erf", [graph.op("Mul", [hidden, graph.scalar(1.0 / math.sqrt(2.0))])])
    gelu = graph.op("Mul", [graph.op("Mul", [hidden, graph.scalar(0.5)]),
                            graph.op("Add", [erf, graph.scalar(1.0)])])
    return graph.op("Add", [graph.linear(gelu, layer["ffn_out"]), x])


def encoder_graph(model: Any) -> bytes:
    """The encoder of a ``NumpyDIET``: inputs ``sequence`` (L, F) and ``positions`` (L, C);
    outputs ``sentence`` (1, C) and, with an entity head, ``tokens`` (L - 1, C)."""
    from mmintent.models.numpy_diet import LAYER_NORM_EPS

    graph = Graph()
    size = model.size
    x = graph.op("Mul", [graph.linear("sequence", model.projection), graph.scalar(math.sqrt(size))])
    x = graph.op("Add", [x, "positions"])
    for layer in model.layers:
        x = _encoder_layer(graph, x, layer, size, model.heads, LAYER_NORM_EPS)
    outputs = [("sentence", graph.layer_norm(graph.rows(x, -1), *model.norm_out,
                                             LAYER_NORM_EPS), [1, size])]
    if model.entity_head is not None:
        tokens = x
        for layer in model.entity_layers:
            tokens = _encoder_layer(graph, tokens, layer, size, model.heads, LAYER_NORM_EPS)
        norm = model.entity_norm if model.entity_layers else model.norm_out
        outputs.append(("tokens", graph.layer_norm(graph.rows(tokens, 0, -1), *norm,
                                                   LAYER_NORM_EPS), ["T", size]))
    width = model.projection[0].shape[0]
    return graph.model([("sequence", ["L", width]), ("positions", ["L", size])], outputs)


def tok2vec_graph(tok2vec: Any) -> bytes:
    """The window layers of a ``NumpyTok2Vec``: input ``words`` (N, W), a text's word
    embeddings with the zero rows around them; output ``vectors`` (N, W), every row (the
    caller keeps the text's own)."""
    from mmintent.models.tok2vec import LAYERNORM_EPS

    graph = Graph()
    x = "words"
    for weight, bias, gain, shift in tok2vec._layers:
        n_out = len(gain)
        pieces = len(bias) // n_out
        padded = graph.op("Pad", [x, graph.ints(1, 0, 1, 0)])  # a zero row above and below
        window = graph.op("Concat", [graph.rows(padded, 0, -2), x, graph.rows(padded, 2)], axis=1)
        pieces_of = graph.op("Reshape", [graph.linear(window, (weight, bias)),
                                         graph.ints(-1, n_out, pieces)])
        best = graph.op("ReduceMax", [pieces_of, graph.ints(2)], keepdims=0)  # Maxout
        x = graph.op("Add", [x, graph.layer_norm(best, gain, shift, LAYERNORM_EPS)])
    width = tok2vec.width
    return graph.model([("words", ["N", width])], [("vectors", x, ["N", width])])


class Compiled:
    """A graph and its ONNX Runtime session, made in the process that first runs it."""

    def __init__(self, model: bytes) -> None:
        self.model = model
        self._session: Any = None
        self._pid = -1
        self._lock = threading.Lock()

    def __getstate__(self) -> dict[str, Any]:
        return {"model": self.model}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["model"])

    def session(self) -> Any:
        if self._session is None or self._pid != os.getpid():
            with self._lock:
                if self._session is None or self._pid != os.getpid():
                    import onnxruntime

                    options = onnxruntime.SessionOptions()
                    options.intra_op_num_threads = 1
                    options.inter_op_num_threads = 1
                    options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
                    options.log_severity_level = 3  # errors only
                    self._session = onnxruntime.InferenceSession(
                        self.model, options, providers=["CPUExecutionProvider"])
                    self._pid = os.getpid()
        return self._session

    def run(self, **inputs: np.ndarray) -> list[np.ndarray]:
        return self.session().run(None, inputs)
