"""The action vocabulary and the paper's 16 intents.

An intent is an ordered sequence of atomic actions; its name is the actions joined by '+',
e.g. ``GoToLocation+PickUpObject`` (docs/dataset.md, "Labels").
"""

from __future__ import annotations

from collections.abc import Sequence

GO_TO = "GoToLocation"
ROTATE = "RotateAgent"
PICK_UP = "PickUpObject"
PUT = "PutObject"

ACTIONS: tuple[str, ...] = (GO_TO, ROTATE, PICK_UP, PUT)

# The 16 intents of the paper's Table 5, in its order.
INTENT_ACTIONS: tuple[tuple[str, ...], ...] = (
    (GO_TO,),
    (PICK_UP,),
    (PUT,),
    (GO_TO, PICK_UP),
    (PICK_UP, GO_TO),
    (GO_TO, PUT),
    (PICK_UP, PUT),
    (ROTATE, PICK_UP),
    (ROTATE, PUT),
    (GO_TO, PICK_UP, GO_TO),
    (PICK_UP, GO_TO, PUT),
    (GO_TO, PICK_UP, PUT),
    (ROTATE, PICK_UP, PUT),
    (ROTATE, PICK_UP, GO_TO),
    (GO_TO, PICK_UP, GO_TO, PUT),
    (ROTATE, PICK_UP, GO_TO, PUT),
)

SEPARATOR = "+"


def intent_name(actions: Sequence[str]) -> str:
    """The name of the intent made of ``actions``, e.g. ``GoToLocation+PutObject``."""
    return SEPARATOR.join(actions)


def intent_actions(name: str) -> tuple[str, ...]:
    """The actions of intent ``name``; raises ValueError for a name that is not an intent."""
    if name not in INTENTS:
        raise ValueError(f"unknown intent {name!r}: expected one of {', '.join(INTENTS)}")
    return tuple(name.split(SEPARATOR))


INTENTS: tuple[str, ...] = tuple(intent_name(actions) for actions in INTENT_ACTIONS)

# The intent name of every out-of-scope row and of a refusal (none of the 16).
OUT_OF_SCOPE = "out_of_scope"
