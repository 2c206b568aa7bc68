"""The weights file: the compact layout of format 2, format 1 folders, identical predictions."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from mmintent.core.errors import ModelError
from mmintent.models.classifier import IntentClassifier
from mmintent.models.folder import FORMAT_VERSION
from mmintent.models.weights import compact_tensors, dense_tensors, masked_weights
from mmintent.training.training import train

FIXTURES = Path(__file__).parent / "fixtures" / "models"
sys.path.insert(0, str(FIXTURES))  # make_fixtures: the fixed inputs of the fixture folders


@pytest.fixture(scope="module")
def diet_m_dir(tiny_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("diet_m_weights")
    train("diet-m", tiny_data_dir, out, epochs=2, progress=False,
          overrides={"model": {"transformer_size": 32, "num_heads": 2}})
    return out


def _rankings(classifier: IntentClassifier, texts: list[str], features: np.ndarray) -> list:
    return [p.ranking for p in classifier.predict_batch(texts, features)]


def _rows(frame) -> tuple[list[str], np.ndarray]:
    return list(frame["text"]), np.stack(frame["features"].to_numpy())


def write_dense_copy(source: Path, target: Path) -> None:
    """``source`` rewritten in format 2: every tensor of the state dict stored as it is."""
    shutil.copytree(source, target)
    model = IntentClassifier.load(source).model
    state = {k: v.detach().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(target / "model.safetensors"), metadata={"format": "mmintent-model"})
    config = json.loads((target / "config.json").read_text())
    config["format_version"] = 2
    (target / "config.json").write_text(json.dumps(config))


@pytest.mark.parametrize("name", ["v1-diet-m", "v2-diet-m", "v2-mlp-m"])
def test_saving_a_dense_folder_writes_the_compact_format_with_identical_predictions(
        tmp_path, name):
    from make_fixtures import FEATURES, TEXTS

    dense = IntentClassifier.load(FIXTURES / name)
    dense.save(tmp_path / "compact")
    config = json.loads((tmp_path / "compact" / "config.json").read_text())
    assert config["format_version"] == FORMAT_VERSION == 3
    compact = IntentClassifier.load(tmp_path / "compact")
    assert _rankings(compact, TEXTS, FEATURES) == _rankings(dense, TEXTS, FEATURES)
    if name.endswith("diet-m"):
        assert (tmp_path / "compact" / "model.safetensors").stat().st_size < \
            0.6 * (FIXTURES / name / "model.safetensors").stat().st_size


def test_compact_and_dense_folders_of_one_model_predict_identically(diet_m_dir, tmp_path,
                                                                   tiny_frames):
    write_dense_copy(diet_m_dir, tmp_path / "dense")
    compact, dense = IntentClassifier.load(diet_m_dir), IntentClassifier.load(tmp_path / "dense")
    for split in ("valid", "test"):
        texts, features = _rows(tiny_frames[split])
        assert _rankings(compact, texts, features) == _rankings(dense, texts, features)
    for text, row in zip(texts[:5], features[:5]):
        assert compact.predict(text, row) == dense.predict(text, row)
    compact_bytes = (diet_m_dir / "model.safetensors").stat().st_size
    dense_bytes = (tmp_path / "dense" / "model.safetensors").stat().st_size
    assert compact_bytes < 0.3 * dense_bytes


def test_the_compact_file_holds_kept_entries_and_bits(diet_m_dir):
    model = IntentClassifier.load(diet_m_dir).model
    pairs = masked_weights(model)
    assert pairs["token_sparse.weight"] == "token_sparse.mask"
    assert pairs["layers.0.qkv.linear.weight"] == "layers.0.qkv.mask"
    assert pairs["entity_layers.0.qkv.linear.weight"] == "entity_layers.0.qkv.mask"
    layers = model.config.transformer_layers + model.config.entity_layers
    assert len(pairs) == 2 + 1 + 4 * layers  # two sparse layers, the input projection, 4 per
    # encoder layer (the entity head's own included)
    stored = load_file(str(diet_m_dir / "model.safetensors"))
    state = model.state_dict()
    for weight_key, mask_key in pairs.items():
        mask = state[mask_key]
        assert stored[mask_key].dtype == torch.uint8
        assert stored[mask_key].numel() == (mask.numel() + 7) // 8
        assert torch.equal(stored[weight_key], state[weight_key].flatten()[mask.flatten() != 0])
    assert torch.equal(stored["intent_embed.weight"], state["intent_embed.weight"])


def test_the_same_model_gives_the_same_bytes(diet_m_dir, tmp_path):
    classifier = IntentClassifier.load(diet_m_dir)
    for name in ("a", "b"):
        classifier.save(tmp_path / name)
    for path in (tmp_path / "a").iterdir():
        assert path.read_bytes() == (tmp_path / "b" / path.name).read_bytes(), path.name


def test_compact_and_back_gives_the_same_masked_tables():
    generator = torch.Generator().manual_seed(3)
    weight = torch.randn(37, 11, generator=generator)  # junk where the mask is 0
    mask = (torch.rand(37, 11, generator=generator) < 0.2).float()
    state = {"layer.weight": weight, "layer.mask": mask, "bias": torch.ones(11)}
    tensors, metadata = compact_tensors(state, {"layer.weight": "layer.mask"})
    assert tensors["layer.mask"].shape == ((37 * 11 + 7) // 8,)
    stored = {key: value.numpy() for key, value in tensors.items()}  # as the file reads
    again, layout = dense_tensors(stored, metadata, Path("w.safetensors"))
    assert layout == "compact"
    assert np.array_equal(again["layer.mask"], mask.numpy())
    assert np.array_equal(again["bias"], state["bias"].numpy())
    assert np.array_equal(again["layer.weight"], (weight * mask).numpy())
    with pytest.raises(ValueError, match="only 0 and 1"):
        compact_tensors({**state, "layer.mask": mask * 2}, {"layer.weight": "layer.mask"})


def test_an_mlp_folder_is_written_and_read_in_the_compact_format(tiny_data_dir, tmp_path,
                                                                 tiny_frames):
    train("mlp-m", tiny_data_dir, tmp_path / "mlp", epochs=1, progress=False)
    classifier = IntentClassifier.load(tmp_path / "mlp")
    assert masked_weights(classifier.model) == {}
    texts, features = _rows(tiny_frames["test"])
    write_dense_copy(tmp_path / "mlp", tmp_path / "dense")
    assert _rankings(classifier, texts, features) == \
        _rankings(IntentClassifier.load(tmp_path / "dense"), texts, features)


def _rewrite(folder: Path, change) -> None:
    path = folder / "model.safetensors"
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as file:
        metadata = file.metadata()
        tensors = {key: file.get_tensor(key) for key in file.keys()}
    tensors, metadata = change(tensors, metadata)
    save_file(tensors, str(path), metadata=metadata)


@pytest.mark.parametrize("change, message", [
    (lambda t, m: ({**t, "token_sparse.mask": t["token_sparse.mask"][:-1]}, m),
     "mask 'token_sparse.mask' has shape"),
    (lambda t, m: ({**t, "token_sparse.weight": t["token_sparse.weight"][:-1]}, m),
     "its mask keeps"),
    (lambda t, m: ({k: v for k, v in t.items() if k != "layers.0.qkv.mask"}, m),
     "'layers.0.qkv.linear.weight' or its mask"),
    (lambda t, m: (t, {"mmintent": '{"layout": "compact", "masked": [1, 2]}'}),
     "'masked' metadata"),
    (lambda t, m: (t, {"mmintent": "{not json"}), "'mmintent' metadata is not a JSON object"),
    (lambda t, m: (t, {"mmintent": '{"layout": "sparse"}'}), "unknown weights layout 'sparse'"),
    (lambda t, m: (t, {}), "dense layout, but config.json's format version implies the compact"),
])
def test_a_damaged_compact_file_gives_a_clear_model_error(diet_m_dir, tmp_path, change, message):
    folder = tmp_path / "damaged"
    shutil.copytree(diet_m_dir, folder)
    _rewrite(folder, change)
    with pytest.raises(ModelError, match=message):
        IntentClassifier.load(folder)
