"""Feasible intents: a decoder that chooses only among the intents the scene allows.

The label rule (``mmintent.core.geometry.command_actions``) turns a command into actions
through the scene: a RotateAgent only where the next object is within reach and outside the
field of action, a GoToLocation before acting only where it is out of reach. So in any one
scene only some of the 16 intents can be the answer (``geometry.possible_intents``): 4 to 8
of them. A model with ``feasible_intents`` (DIET-M's default; off in the paper's preset)
scores every intent as before and then gives the others a score of ``INFEASIBLE_SCORE``, so
that their calibrated confidence is 0 and the ranking, the confidence and the decisions
are those of the feasible intents alone (docs/models.md, "Feasible intents"). Training does
not read the setting: the weights are the same either way.

Moving the probability of a ruled-out intent to a feasible one is right where the scene rules
out only a step before it (no RotateAgent at 59 degrees: the pick-up stays a pick-up). It is
wrong where the scene rules out the reading itself: "pick up the book" while the agent holds
the book has no feasible intent of its own (every intent with the agent's hands full is a go
or a put). So ``hands_share`` measures how much of the model's probability is on intents that
fit the agent's hands (a pick-up only with nothing held, a put without one only with the
target held), and below ``scope.decisions.HANDS_FLOOR`` the decision is ``ask``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from mmintent.core.geometry import (
    feasible_key,
    hands_intents,
    perceived_corners,
    possible_intents,
)
from mmintent.scope.calibration import softmax

INFEASIBLE_SCORE = -1.0e4  # a raw score whose softmax weight is 0 at any fitted temperature


def feasible_mask(features: np.ndarray, intents: Sequence[str], position_error_m: float = 0.0,
                  heading_error_deg: float = 0.0) -> np.ndarray:
    """(N, K) bool: which of ``intents`` the label rule can give in each of the N scenes
    ``features`` (N, 4), or in any scene within the perception's errors of it
    (``geometry.possible_intents``). Computed once for each of the few cases
    ``feasible_key`` tells apart (and kept)."""
    features = np.asarray(features, dtype=np.float64)
    intents = tuple(intents)
    mask = np.zeros((len(features), len(intents)), dtype=bool)
    for row, values in enumerate(features):
        key = (frozenset(feasible_key(corner) for corner in perceived_corners(
            values, position_error_m, heading_error_deg)), intents)
        allowed = _CASES.get(key)
        if allowed is None:
            possible = possible_intents(values, position_error_m, heading_error_deg)
            allowed = _CASES[key] = np.array([intent in possible for intent in intents])
        mask[row] = allowed
    return mask


_CASES: dict[tuple, np.ndarray] = {}  # (the corners' feasible_keys, intents) -> what they allow


def restrict(scores: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """``scores`` (N, K) with every infeasible intent's score set to ``INFEASIBLE_SCORE``
    (in place; ``mask`` None leaves them as they are)."""
    if mask is not None:
        scores[~mask] = INFEASIBLE_SCORE
    return scores


def fits_hands(intents: Sequence[str], held: np.ndarray) -> np.ndarray:
    """(N, K) bool: whether each of ``intents`` can be meant with the agent's hands as each of
    the N rows' ``held`` says: with the target held, the intents without a PickUpObject; with
    nothing held, those with one and GoToLocation (``geometry.hands_intents``)."""
    empty, full = _hands_masks(tuple(intents))
    return np.where(np.asarray(held, dtype=bool)[:, None], full, empty)


@functools.cache
def _hands_masks(intents: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(K,) bool each: the intents that fit empty hands, and those that fit a held target."""
    return tuple(np.array([intent in hands_intents(holding) for intent in intents])
                 for holding in (False, True))


def hands_share(scores: np.ndarray, held: np.ndarray, intents: Sequence[str]) -> np.ndarray:
    """(N,) the share of each row's softmax of raw ``scores`` (N, K), before ``restrict``,
    on the intents that fit the agent's hands (``fits_hands``)."""
    return (softmax(scores) * fits_hands(intents, held)).sum(axis=1)
