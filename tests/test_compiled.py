"""The answer path's compiled encoder and tok2vec (``mmintent.models.compiled``): the NumPy
layers' numbers up to float32 rounding, the same answers, the same bits for the same input in
any order and in a forked process, and the NumPy layers when switched off."""

from __future__ import annotations

import multiprocessing

import numpy as np
import pytest

from mmintent.bundled import BUNDLED_DIR
from mmintent.models import compiled as compiled_module
from mmintent.models.answer import SWITCH
from mmintent.models.classifier import IntentClassifier
from mmintent.serving.predict import interpret
from mmintent.serving.scene import parse_scene


COMMANDS = [
    "", "a", "pick up the book", "Put the pen from the desk in the top drawer.",
    "Turn right and walk up to the couch. Pick up the red pillow off the couch. Turn around "
    "and walk across the room, then turn left and walk over to the black chair. Put the red "
    "pillow on the black chair.",
    "grab the mug and put it in the sink", "warm up the soup", "walk to the desk",
    "caf\u00e9 \u00fcber \u0434\u043e\u043c 2nd 3.5 !! _ " + "x" * 120,
    "put it there " * 30,
]
ROOM = {"agent": {"x": 0.0, "z": 0.0, "heading_deg": 90.0}, "holding": None, "objects": [
    {"id": "Pen_1", "type": "Pen", "x": 1.0, "z": 0.5}, {"id": "Desk_1", "type": "Desk",
                                                         "x": 1.2, "z": 0.6},
    {"id": "Drawer_1", "type": "Drawer", "x": 2.0, "z": -1.0, "y": 0.8},
    {"id": "Drawer_2", "type": "Drawer", "x": 2.0, "z": -1.0, "y": 0.3},
    {"id": "Book_1", "type": "Book", "x": -1.0, "z": 2.0}, {"id": "Mug_1", "type": "Mug",
                                                            "x": 0.5, "z": -0.5},
    {"id": "SinkBasin_1", "type": "SinkBasin", "x": 3.0, "z": 3.0},
    {"id": "Sofa_1", "type": "Sofa", "x": -2.0, "z": -2.0},
    {"id": "ArmChair_1", "type": "ArmChair", "x": 4.0, "z": 0.0}]}


@pytest.fixture(scope="module")
def both():
    """The bundled DIET-M with the compiled layers, and with the NumPy ones."""
    folder = BUNDLED_DIR
    compiled = IntentClassifier.load(folder)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(SWITCH, "numpy")
        numpy_only = IntentClassifier.load(folder)
    assert compiled.answer.model.compiled is not None
    assert compiled.answer.featurizer._tok2vec.compiled is not None
    assert numpy_only.answer.model.compiled is None
    assert numpy_only.answer.featurizer._tok2vec.compiled is None
    return compiled, numpy_only


def _encoded(classifier, text):
    features = classifier.answer.featurizer.transform_many([text])[0]
    return features, classifier.answer.model.encode_tokens(features)


def test_the_compiled_layers_give_the_numpy_numbers(both):
    compiled, numpy_only = both
    for text in COMMANDS:
        features, (sentence, tokens) = _encoded(compiled, text)
        reference_features, (reference, reference_tokens) = _encoded(numpy_only, text)
        np.testing.assert_allclose(features.dense, reference_features.dense, atol=1e-5)
        np.testing.assert_allclose(sentence, reference, atol=1e-5)
        np.testing.assert_allclose(tokens, reference_tokens, atol=1e-5)
        assert tokens.shape == (len(features.offsets) - 1, compiled.answer.model.size)
        # the intent-only encoding (models without an entity head) is the same sentence
        np.testing.assert_allclose(compiled.answer.model.encode(features), reference, atol=1e-5)


def test_the_answers_are_the_numpy_answers(both):
    compiled, numpy_only = both
    scene = parse_scene(ROOM)
    for text in [c for c in COMMANDS if c.strip()]:
        a, b = (interpret(model, text, scene) for model in both)
        assert (a.prediction.intent, a.decision, a.reason) == \
            (b.prediction.intent, b.decision, b.reason)
        assert [e.to_dict() | {"confidence_entity": 0} for e in a.entities] == \
            [e.to_dict() | {"confidence_entity": 0} for e in b.entities]
        np.testing.assert_allclose([e.confidence_entity for e in a.entities],
                                   [e.confidence_entity for e in b.entities], atol=1e-4)
        assert [s.text() for s in a.plan.actions] == [s.text() for s in b.plan.actions]
        assert a.prediction.confidence == pytest.approx(b.prediction.confidence, abs=1e-5)


def test_the_same_input_gives_the_same_bits_in_any_order(both):
    compiled, _ = both
    model = compiled.answer.model
    first = {text: _encoded(compiled, text)[1] for text in COMMANDS}
    for text in reversed(COMMANDS):  # after other texts, and the longest first
        sentence, tokens = model.encode_tokens(compiled.answer.featurizer.transform(text))
        assert sentence.tobytes() == first[text][0].tobytes()
        assert tokens.tobytes() == first[text][1].tobytes()


def _child_encoding(model, features, queue):
    queue.put([array.tobytes() for array in model.encode_tokens(features)])


def test_a_forked_process_runs_its_own_session_with_the_same_numbers(both):
    compiled, _ = both
    model = compiled.answer.model
    features = compiled.answer.featurizer.transform(COMMANDS[3])
    parent = [array.tobytes() for array in model.encode_tokens(features)]
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    child = context.Process(target=_child_encoding, args=(model, features, queue))
    child.start()
    got = queue.get(timeout=60)
    child.join(timeout=60)
    assert child.exitcode == 0 and got == parent


def test_the_written_graphs_are_valid_onnx(both):
    import onnx

    compiled, _ = both
    for model in (compiled_module.encoder_graph(compiled.answer.model),
                  compiled_module.tok2vec_graph(compiled.answer.featurizer._tok2vec)):
        proto = onnx.load_from_string(model)
        onnx.checker.check_model(proto, full_check=True)  # shapes inferred and consistent too
        assert proto.opset_import[0].version == compiled_module.OPSET
        assert {n.op_type for n in proto.graph.node} >= {"MatMul", "LayerNormalization"}
