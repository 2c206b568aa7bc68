"""MaskedAdam: torch's Adam numbers bit for bit, on a DIET-M with its connection masks."""

from __future__ import annotations

import copy

import pytest
import torch

from mmintent.models.inputs import collate
from mmintent.optim import MaskedAdam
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


def test_masked_adam_equals_torch_adam_bit_for_bit(tiny_frames):
    _, _, encoded, _, model = _setup(tiny_frames["train"], "diet-m", rows=30)
    batch, targets = collate(encoded), torch.from_numpy(encoded.labels)
    twin = copy.deepcopy(model)
    masks = model.connection_masks()
    assert len(masks) == 2 + 1 + 4 * 2  # sparse layers, input projection, 4 per encoder layer
    reference = torch.optim.Adam(model.parameters(), lr=0.003)
    masked = MaskedAdam(twin.parameters(), lr=0.003, masks=twin.connection_masks())
    _train(model, reference, batch, targets, steps=12)
    _train(twin, masked, batch, targets, steps=12)
    for (name, expected), actual in zip(model.state_dict().items(), twin.state_dict().values()):
        assert torch.equal(expected, actual), name
    for p, q in zip(model.parameters(), twin.parameters()):
        for key in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(reference.state[p][key], masked.state[q][key])
    weight = twin.token_sparse.weight
    assert torch.equal(masked.state[weight]["exp_avg_sq"][twin.token_sparse.mask == 0],
                       torch.zeros(int((twin.token_sparse.mask == 0).sum())))


def test_masked_adam_rejects_a_mask_of_the_wrong_shape():
    weight = torch.nn.Parameter(torch.zeros(3, 4))
    with pytest.raises(ValueError, match=r"mask of shape \(4, 3\)"):
        MaskedAdam([weight], masks={weight: torch.ones(4, 3)})
