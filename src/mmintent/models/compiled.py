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
from the parent makes its own). The graphs are written in ONNX's file format by this module
(``Graph``), without the ``onnx`` package. Without ``onnxruntime`` installed, or with
``MMINTENT_ANSWER_PATH=numpy``, the NumPy layers run (``mmintent.models.answer``).
"""

from __future__ import annotations

import importlib.util
import math
import os
import struct
import threading
from typing import Any

import numpy as np

OPSET = 18  # LayerNormalization (17), ReduceMax with its axes as an input (18)
IR_VERSION = 8  # the ONNX file format of opset 18
_INT64_MAX = np.iinfo(np.int64).max
_FLOAT, _INT64 = 1, 7  # TensorProto.DataType
_ATTRIBUTE_FLOAT, _ATTRIBUTE_INT, _ATTRIBUTE_INTS = 1, 2, 7  # AttributeProto.AttributeType


def available() -> bool:
    """Whether ONNX Runtime is installed."""
    return importlib.util.find_spec("onnxruntime") is not None


# -- the ONNX file format (protocol buffers, onnx.proto), as much of it as the graphs use -----
# Written here rather than with the ``onnx`` package, whose import alone takes 0.6 s: a model
# is a few nested messages of strings, integers, floats and raw tensor bytes.

def _varint(value: int) -> bytes:
    value &= (1 << 64) - 1  # negative int64 as two's complement, as protobuf writes them
    out = bytearray()
    while True:
        low = value & 0x7F
        value >>= 7
        if value:
            out.append(low | 0x80)
        else:
            out.append(low)
            return bytes(out)


def _field(number: int, value: bytes | str | int | float) -> bytes:
    """One field: an int (varint), a float (32-bit) or bytes and strings (length-delimited)."""
    if isinstance(value, float):
        return _varint(number << 3 | 5) + struct.pack("<f", value)
    if isinstance(value, int):
        return _varint(number << 3) + _varint(value)
    data = value.encode("utf-8") if isinstance(value, str) else value
    return _varint(number << 3 | 2) + _varint(len(data)) + data


def _tensor(name: str, value: np.ndarray) -> bytes:
    """TensorProto: dims 1, data_type 2, name 8, raw_data 9 (little-endian)."""
    kind = {np.dtype(np.float32): _FLOAT, np.dtype(np.int64): _INT64}[value.dtype]
    raw = np.ascontiguousarray(value, dtype=value.dtype.newbyteorder("<")).tobytes()
    return (b"".join(_field(1, int(d)) for d in value.shape) + _field(2, kind)
            + _field(8, name) + _field(9, raw))


def _attribute(name: str, value: int | float | list[int]) -> bytes:
    """AttributeProto: name 1, f 2, i 3, ints 8, type 20."""
    if isinstance(value, float):
        return _field(1, name) + _field(2, value) + _field(20, _ATTRIBUTE_FLOAT)
    if isinstance(value, int):
        return _field(1, name) + _field(3, value) + _field(20, _ATTRIBUTE_INT)
    return (_field(1, name) + b"".join(_field(8, int(v)) for v in value)
            + _field(20, _ATTRIBUTE_INTS))


def _value_info(name: str, shape: list[int | str]) -> bytes:
    """ValueInfoProto of a float tensor: name 1, type 2 (TypeProto.tensor_type 1: elem_type 1,
    shape 2 of dims 1, each dim_value 1 or dim_param 2)."""
    dims = b"".join(_field(1, _field(1, d) if isinstance(d, int) else _field(2, d))
                    for d in shape)
    tensor_type = _field(1, _FLOAT) + _field(2, dims)
    return _field(1, name) + _field(2, _field(1, tensor_type))


class Graph:
    """One ONNX graph under construction: ``op`` adds a node, ``const`` a weight."""

    def __init__(self) -> None:
        self.nodes: list[bytes] = []
        self.weights: list[bytes] = []
        self._count = 0

    def _name(self, kind: str) -> str:
        self._count += 1
        return f"{kind}_{self._count}"

    def const(self, value: Any) -> str:
        name = self._name("w")
        self.weights.append(_tensor(name, np.asarray(value)))
        return name

    def ints(self, *values: int) -> str:
        return self.const(np.array(values, dtype=np.int64))

    def scalar(self, value: float) -> str:
        return self.const(np.float32(value))

    def op(self, kind: str, inputs: list[str], outputs: int = 1, **attributes: Any) -> Any:
        """The node's output name (a list of them with ``outputs`` > 1). NodeProto: input 1,
        output 2, name 3, op_type 4, attribute 5."""
        names = [self._name(kind.lower()) for _ in range(outputs)]
        self._node(kind, inputs, names, **attributes)
        return names[0] if outputs == 1 else names

    def _node(self, kind: str, inputs: list[str], outputs: list[str], **attributes: Any) -> None:
        self.nodes.append(b"".join(_field(1, i) for i in inputs)
                          + b"".join(_field(2, o) for o in outputs)
                          + _field(3, outputs[0]) + _field(4, kind)
                          + b"".join(_field(5, _attribute(k, v)) for k, v in attributes.items()))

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
        """The serialised ModelProto (ir_version 1, producer_name 2, graph 7, opset_import 8):
        ``inputs`` (name, shape), ``outputs`` (name, the node output it is, shape), every
        tensor float32. GraphProto: node 1, name 2, initializer 5, input 11, output 12."""
        for name, source, _ in outputs:
            self._node("Identity", [source], [name])
        graph = (b"".join(_field(1, node) for node in self.nodes) + _field(2, "mmintent")
                 + b"".join(_field(5, weight) for weight in self.weights)
                 + b"".join(_field(11, _value_info(n, shape)) for n, shape in inputs)
                 + b"".join(_field(12, _value_info(n, shape)) for n, _, shape in outputs))
        opset = _field(1, "") + _field(2, OPSET)
        return (_field(1, IR_VERSION) + _field(2, "mmintent") + _field(7, graph)
                + _field(8, opset))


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
                    # no memory patterns kept per input shape: a command's length is seldom
                    # the last one's, and what they keep grows with the lengths seen
                    options.enable_mem_pattern = False
                    self._session = onnxruntime.InferenceSession(
                        self.model, options, providers=["CPUExecutionProvider"])
                    self._pid = os.getpid()
        return self._session

    def run(self, **inputs: np.ndarray) -> list[np.ndarray]:
        """The outputs, as arrays of their own (not views of the runtime's memory, which a
        kept array would hold on to)."""
        return [np.array(output, copy=True) for output in self.session().run(None, inputs)]
