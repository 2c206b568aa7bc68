"""The CRF entity layer and the BILOU tags, checked against brute force."""

from __future__ import annotations

import itertools

import pytest
import torch

from mmintent.data.object_names import token_spans
from mmintent.models.bilou import TagSet, spans_from_tags, tags_from_spans
from mmintent.models.crf import CRF

TAGS = TagSet(("target", "receptacle", "origin"))


def _crf(num_tags=4, seed=0):
    torch.manual_seed(seed)
    crf = CRF(num_tags)
    with torch.no_grad():
        crf.transitions.normal_()
    return crf


@torch.no_grad()
def _all_paths_scores(crf, emissions, n):
    scores = {}
    for path in itertools.product(range(crf.num_tags), repeat=n):
        score = sum(emissions[t, path[t]] for t in range(n))
        score += sum(crf.transitions[path[t], path[t + 1]] for t in range(n - 1))
        scores[path] = float(score)
    return scores


def test_likelihood_decoding_and_marginals_equal_brute_force():
    crf = _crf()
    emissions = torch.randn(2, 4, 4)
    mask = torch.tensor([[True] * 4, [True, True, True, False]])
    tags = torch.tensor([[0, 1, 2, 3], [3, 3, 1, 0]])
    log_likelihood = crf.log_likelihood(emissions, tags, mask).detach()
    paths, confidences = crf.decode(emissions, mask)
    for b, n in enumerate((4, 3)):
        scores = _all_paths_scores(crf, emissions[b], n)
        log_z = torch.logsumexp(torch.tensor(list(scores.values())), dim=0)
        true = tuple(tags[b, :n].tolist())
        assert float(log_likelihood[b]) == pytest.approx(scores[true] - float(log_z), abs=1e-5)
        assert tuple(paths[b]) == max(scores, key=scores.get)
        for t in range(n):
            marginal = sum(torch.exp(torch.tensor(s) - log_z) for p, s in scores.items()
                           if p[t] == paths[b][t])
            assert confidences[b][t] == pytest.approx(float(marginal), abs=1e-5)


def test_training_the_crf_learns_a_transition_rule():
    """Tags that always follow each other: the CRF learns it from emissions that say nothing."""
    crf = CRF(3)
    optimizer = torch.optim.Adam(crf.parameters(), lr=0.1)
    emissions = torch.zeros(8, 5, 3)
    tags = torch.tensor([[0, 1, 2, 1, 2]] * 8)
    mask = torch.ones(8, 5, dtype=torch.bool)
    first = float(-crf.log_likelihood(emissions, tags, mask).mean().detach())
    for _ in range(100):
        optimizer.zero_grad()
        loss = -crf.log_likelihood(emissions, tags, mask).mean()
        loss.backward()
        optimizer.step()
    assert float(loss.detach()) < first / 4
    (path,), _ = crf.decode(emissions[:1] + torch.tensor([[[0.0, 0.0, 0.0]] * 5]),
                            mask[:1])
    assert path[1:] == [1, 2, 1, 2] or path[1:] == [2, 1, 2, 1]


def test_bilou_round_trip_on_character_spans():
    text = "Put the butter knife in the trash can."
    spans = [(s, e) for _, s, e in token_spans(text)]
    entities = [{"entity": "target", "start": 8, "end": 20},
                {"entity": "receptacle", "start": 28, "end": 37}]
    tags = tags_from_spans(spans, entities, TAGS)
    assert [TAGS.tags[t] for t in tags] == [
        "O", "O", "B-target", "L-target", "O", "O", "B-receptacle", "L-receptacle", "O"]
    assert spans_from_tags(tags, TAGS) == [("target", 2, 4), ("receptacle", 6, 8)]
    assert len(TAGS) == 13 and TAGS.tags[0] == "O"


def test_single_tokens_longer_mentions_and_ill_formed_tags():
    text = "take the kitchen counter top mug"
    spans = [(s, e) for _, s, e in token_spans(text)]
    tags = tags_from_spans(spans, [{"entity": "origin", "start": 9, "end": 27},
                                   {"entity": "target", "start": 28, "end": 31},
                                   {"entity": "unknown", "start": 0, "end": 4}], TAGS)
    assert [TAGS.tags[t] for t in tags] == ["O", "O", "B-origin", "I-origin", "L-origin",
                                            "U-target"]
    index = TAGS.index
    # a B never closed runs to the token before the next O; an I after O opens a mention
    assert spans_from_tags([index("B-target"), index("I-target"), 0], TAGS) == [
        ("target", 0, 2)]
    assert spans_from_tags([0, index("I-receptacle"), index("L-receptacle")], TAGS) == [
        ("receptacle", 1, 3)]
    assert spans_from_tags([index("B-target"), index("U-origin")], TAGS) == [
        ("target", 0, 1), ("origin", 1, 2)]
