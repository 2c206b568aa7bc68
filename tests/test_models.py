"""Every model: output shapes, the loss only with targets, and the overfit-save-load check."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mmintent.core.intents import INTENTS
from mmintent.models.diet import DIETConfig
from mmintent.models.registry import MODELS
from mmintent.models.classifier import IntentClassifier, build_model
from mmintent.models.folder import resolved_config
from mmintent.models.diet import DIET, EncoderLayer, connection_mask
from mmintent.models.features import FeatureConfig, SceneScaler, TextFeaturizer
from mmintent.models.inputs import collate, encode_rows

SMALL = {"diet": {"transformer_size": 32, "num_heads": 2, "dense_dimension": 16},
         "diet-m": {"transformer_size": 32, "num_heads": 2, "dense_dimension": 16}}


def _setup(frame, name: str, rows: int = 8, distinct: bool = False):
    frame = (frame.drop_duplicates("text") if distinct else frame).head(rows)
    featurizer = TextFeaturizer().fit(frame["text"])
    features = np.stack(frame["features"].to_numpy())
    scaler = SceneScaler().fit(features)
    labels = frame["intent"].map(INTENTS.index).to_numpy()
    encoded = encode_rows(featurizer, scaler, list(frame["text"]), features, labels)
    spec = MODELS[name]
    settings = {**spec.defaults, **SMALL.get(name, {}), "num_intents": len(INTENTS)}
    if name != "majority":
        settings.update(num_features=featurizer.num_features, dense_dim=featurizer.dense_dim)
    torch.manual_seed(0)
    config = spec.config_class(**settings)
    return featurizer, scaler, encoded, config, spec.module_class(config)


@pytest.mark.parametrize("name", list(MODELS))
def test_output_shapes_and_loss_only_with_targets(name, tiny_frames):
    _, _, encoded, _, model = _setup(tiny_frames["train"], name, rows=30)
    batch = collate(encoded)
    assert batch.num_rows == 30 and batch.num_texts < 30  # texts repeat under several scenes
    scores, loss = model(batch)
    assert scores.shape == (30, len(INTENTS)) and loss is None
    scores, loss = model(batch, torch.from_numpy(encoded.labels))
    assert loss.shape == () and torch.isfinite(loss)


def test_diet_encodes_each_unique_text_once(tiny_frames):
    _, _, encoded, config, model = _setup(tiny_frames["train"], "diet-m", rows=30)
    batch = collate(encoded)
    assert model.eval().encode_texts(batch)[0].shape == (batch.num_texts, config.transformer_size)
    # the rows of one text differ only through the scene features
    first_text = torch.nonzero(batch.text_index == 0).flatten()
    assert len(first_text) > 1
    with torch.no_grad():
        scores, _ = model(batch)
    assert not torch.allclose(scores[first_text[0]], scores[first_text[1]])


def test_diet_without_scene_gives_one_answer_per_text(tiny_frames):
    _, _, encoded, _, model = _setup(tiny_frames["train"], "diet", rows=30)
    batch = collate(encoded)
    with torch.no_grad():
        scores, _ = model.eval()(batch)
    rows = torch.nonzero(batch.text_index == 0).flatten()
    torch.testing.assert_close(scores[rows[0]], scores[rows[1]])


def test_last_layer_computing_only_the_sentence_token_is_exact():
    layer = EncoderLayer(DIETConfig(transformer_size=32, num_heads=4),
                         torch.Generator().manual_seed(1)).eval()
    x, lengths = torch.randn(3, 7, 32), torch.tensor([6, 3, 4])
    key_mask = (torch.arange(7)[None, :] <= lengths[:, None])[:, None, None, :]
    full = layer(x, key_mask)[torch.arange(3), lengths]  # (3, 32)
    torch.testing.assert_close(layer(x, key_mask, query_pos=lengths)[:, 0], full)


def test_connection_mask_density_and_coverage():
    mask = connection_mask(300, 40, 0.2, torch.Generator().manual_seed(0))
    assert 0.18 < mask.mean() < 0.25
    assert (mask.sum(dim=0) > 0).all() and (mask.sum(dim=1) > 0).all()
    model = DIET(DIETConfig(num_features=50, transformer_size=32, num_heads=2, mask_seed=3))
    again = DIET(DIETConfig(num_features=50, transformer_size=32, num_heads=2, mask_seed=3))
    torch.testing.assert_close(model.token_sparse.mask, again.token_sparse.mask)


@pytest.mark.parametrize("name", list(MODELS))
def test_overfit_save_load_identical_predictions(name, tiny_frames, tmp_path):
    featurizer, scaler, encoded, config, model = _setup(tiny_frames["train"], name,
                                                        distinct=True)
    batch, targets = collate(encoded), torch.from_numpy(encoded.labels)
    if name == "majority":
        model.fit(targets)
    else:
        optimizer = (torch.optim.SGD(model.parameters(), lr=0.5) if name.startswith("mlp")
                     else torch.optim.Adam(model.parameters(), lr=0.003))
        model.train()
        first = float(model(batch, targets)[1].detach())
        for step in range(400):  # until it has learned its 8 rows
            _, loss = model.train()(batch, targets)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            if step % 20 == 19:
                with torch.no_grad():
                    scores, final = model.eval()(batch, targets)
                if (scores.argmax(1) == targets).all():
                    break
        assert float(final) < 0.5 * first, (first, float(final))
    config_json = resolved_config(name, FeatureConfig(), config, {"seed": 0})
    classifier = IntentClassifier(name, config_json, featurizer, scaler, model)
    frame = tiny_frames["train"].drop_duplicates("text").head(8)
    features = np.stack(frame["features"].to_numpy())
    before = classifier.predict_batch(list(frame["text"]), features)
    if name != "majority":  # it learned its 8 rows
        assert [p.intent for p in before] == list(frame["intent"])
    classifier.save(tmp_path)
    after = IntentClassifier.load(tmp_path).predict_batch(list(frame["text"]), features)
    assert [p.ranking for p in before] == [p.ranking for p in after]


def test_build_model_from_saved_settings():
    model = build_model("mlp-m", {"num_features": 10, "dense_dim": 0, "num_intents": 16,
                                  "scene": True, "hidden_size": 8})
    assert model.output.out_features == 16


def _sparse_reference(layer, junk_seed: int = 1):
    """The dense formulation the packed layer replaces: a full table (junk where masked) times
    the mask."""
    table = torch.randn(layer.mask.shape, generator=torch.Generator().manual_seed(junk_seed))
    table.view(-1)[layer.kept] = layer.values.detach()
    return torch.nn.Parameter(table)


def test_packed_sparse_layer_equals_dense_table_times_mask_bit_for_bit():
    from torch.nn import functional as F

    from mmintent.models.diet import SparseLinear
    layer = SparseLinear(200, 16, 0.2, torch.Generator().manual_seed(0))
    assert layer.values.numel() == int(layer.mask.sum()) < 0.3 * layer.mask.numel()
    dense = _sparse_reference(layer)
    ids = torch.randint(0, 200, (40,), generator=torch.Generator().manual_seed(2))
    counts, offsets = torch.rand(40), torch.tensor([0, 7, 19, 30])
    out = layer(ids, counts, offsets)
    expected = F.embedding_bag(ids, dense * layer.mask, offsets, mode="sum",
                               per_sample_weights=counts) + layer.bias
    assert torch.equal(out, expected)
    upstream = torch.randn(out.shape)
    ((out * upstream).sum() + 0.002 * layer.values.pow(2).sum()).backward()
    ((expected * upstream).sum() + 0.002 * (dense * layer.mask).pow(2).sum()).backward()
    assert torch.equal(layer.values.grad, dense.grad.view(-1)[layer.kept])
    assert (dense.grad[layer.mask == 0] == 0).all()


def test_packed_sparse_layer_saves_the_dense_table_and_loads_old_tables():
    from mmintent.models.diet import SparseLinear
    layer = SparseLinear(50, 8, 0.2, torch.Generator().manual_seed(0))
    state = layer.state_dict()
    assert set(state) == {"weight", "bias", "mask"} and state["weight"].shape == (50, 8)
    assert (state["weight"][layer.mask == 0] == 0).all()
    # a table written with other numbers where the mask is 0 loads to the same layer
    old = {**state, "weight": _sparse_reference(layer).detach()}
    again = SparseLinear(50, 8, 0.2, torch.Generator().manual_seed(0))
    torch.nn.init.zeros_(again.values)
    again.load_state_dict(old)
    assert torch.equal(again.values, layer.values) and torch.equal(again.table(), layer.table())
    with torch.no_grad():  # prediction forms the table once, until the values change
        table = again.table()
        assert again.table() is table
        again.values.add_(1.0)
        assert again.table() is not table and torch.equal(again.table(), table + again.mask)
