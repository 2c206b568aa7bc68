"""MaskedAdam: torch's Adam numbers bit for bit, on a DIET-M with its connection masks."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from mmintent.models.inputs import collate, encode_rows
from mmintent.models.optim import MaskedAdam
from tests.test_models import _setup


def _train(model, optimizer, batch, targets, steps: int) -> None:
    generator_state = torch.random.get_rng_state()
    torch.manual_seed(5)  # the same dropout masks for both optimisers
    model.train()
    for step in range(steps):
        for group in optimizer.param_groups:
            group["lr"] = 0.003 - 0.0001 * step  # as the trainer's decaying learning rate
        _, loss = model(batch, targets)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    torch.random.set_rng_state(generator_state)


def encoded_features(frame) -> np.ndarray:
    return np.stack(frame["features"].to_numpy())


def test_masked_adam_equals_torch_adam_bit_for_bit(tiny_frames):
    featurizer, scaler, encoded, _, model = _setup(tiny_frames["train"], "diet-m", rows=30)
    frame = tiny_frames["train"].head(30)  # with entity tags, so that every parameter learns
    encoded = encode_rows(featurizer, scaler, list(frame["text"]), encoded_features(frame),
                          encoded.labels, [list(e) for e in frame["entities"]],
                          model.config.entity_roles)
    assert any(t is not None and t.any() for t in encoded.tags)
    batch, targets = collate(encoded), torch.from_numpy(encoded.labels)
    twin = copy.deepcopy(model)
    masks = model.connection_masks()
    layers = model.config.transformer_layers + model.config.entity_layers
    assert model.config.entity_layers == 1  # DIET-M's defaults: the entity head's own layer
    assert len(masks) == 1 + 4 * layers  # input projection, 4 per encoder layer
    reference = torch.optim.Adam(model.parameters(), lr=0.003)
    masked = MaskedAdam(twin.parameters(), lr=0.003, masks=twin.connection_masks())
    _train(model, reference, batch, targets, steps=12)
    _train(twin, masked, batch, targets, steps=12)
    for (name, expected), actual in zip(model.state_dict().items(), twin.state_dict().values()):
        assert torch.equal(expected, actual), name
    for p, q in zip(model.parameters(), twin.parameters()):
        for key in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(reference.state[p][key], masked.state[q][key])
    weight, mask = twin.input_projection.linear.weight, twin.input_projection.mask
    assert torch.equal(masked.state[weight]["exp_avg_sq"][mask == 0],
                       torch.zeros(int((mask == 0).sum())))


def test_masked_adam_rejects_a_mask_of_the_wrong_shape():
    weight = torch.nn.Parameter(torch.zeros(3, 4))
    with pytest.raises(ValueError, match=r"mask of shape \(4, 3\)"):
        MaskedAdam([weight], masks={weight: torch.ones(4, 3)})


def test_adam_on_kept_entries_equals_adam_on_the_masked_table():
    """Packing a masked table's kept entries leaves Adam's numbers unchanged: its operations
    are elementwise, whatever the position of an entry."""
    generator = torch.Generator().manual_seed(0)
    mask = (torch.rand(301, 37, generator=generator) < 0.2).float()
    kept = mask.flatten().nonzero().flatten()
    table = torch.nn.Parameter(torch.randn(301, 37, generator=generator))
    values = torch.nn.Parameter(table.detach().flatten()[kept].clone())
    dense_adam = torch.optim.Adam([table], lr=0.01)
    packed_adam = torch.optim.Adam([values], lr=0.01)
    for _ in range(25):
        grad = torch.randn(301, 37, generator=generator) * mask
        table.grad, values.grad = grad, grad.flatten()[kept].clone()
        dense_adam.step()
        packed_adam.step()
    assert torch.equal(table.detach().flatten()[kept], values.detach())
