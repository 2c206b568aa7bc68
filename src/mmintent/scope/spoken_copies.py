"""Spoken copies of the out-of-scope detector's training texts.

The in-scope train texts are ALFRED's typed instructions: capitals, full stops, long
sentences. Many out-of-scope lines (the written non-commands and noise) are lower case and
unpunctuated, as a speech recogniser writes. Trained on those alone, a detector learns the
form and refuses the recogniser's "grab the mug" or "pick up the keys" (before these copies,
the bundled detector refused 41 % of the everyday set and 5.7 % of the test commands in
recogniser form). So each in-scope text also appears as DIET-M's augmentation speaks it
(``mmintent.training.augmentation.text_variant`` with DIET-M's settings: short spoken forms,
re-wordings, the recogniser form, recogniser errors on 10 % of the words) and each
out-of-scope text in recogniser form with the same errors: the form is then on both sides and
says nothing, and short commands are in scope. A copy takes ``share`` of its text's weight.

A share of the whole-task copies (``REQUEST_SHARE``) is a request for the target instead (the
lexicon's ``requests``: "give me the book", "hand me my glasses"), which DIET-M's augmentation
does not say (so they change the detector's training only): the detector had seen "give me"
only in out-of-scope lines ("give me my medication") and refused "give me the book".
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from mmintent.data.perturbations import content_rng, recogniser_errors, recogniser_form
from mmintent.scope.substitution import with_copies

_WORD_ERRORS = 0.1  # as DIET-M's training (models.registry)
_SHORT = _PARAPHRASE = 0.5
REQUEST_SHARE = 0.25  # whole-task (H) copies said as a request for the target
WHOLE_TASK = "H"


def with_spoken_copies(texts: list[str], labels: np.ndarray, weights: np.ndarray,
                       train: pd.DataFrame, share: float, seed: int
                       ) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The texts, then each one's spoken copy where it is a new text; ``train`` the in-scope
    train rows (for the short forms' command types and objects)."""
    from mmintent.training.augmentation import RowContext, object_words, text_variant
    from mmintent.training.spoken_forms import spoken_forms

    requests = spoken_forms().requests
    objects: dict[str, tuple[str, str, str]] = {}  # text -> command, target and receptacle types
    if {"command", "target_type", "receptacle_type"} <= set(train.columns):
        for text, command, target, receptacle in zip(
                train["text"], train["command"], train["target_type"], train["receptacle_type"]):
            if text not in objects and isinstance(target, str) and isinstance(receptacle, str):
                objects[text] = (command, target, receptacle)

    def copy_of(i: int) -> str:
        if labels[i] == 1:
            return recogniser_errors(recogniser_form(texts[i]), _WORD_ERRORS, seed=seed).text
        if texts[i] not in objects:
            return text_variant(texts[i], seed, _PARAPHRASE, _WORD_ERRORS, _SHORT)
        command, target, receptacle = objects[texts[i]]
        context = RowContext(command, object_words(target), object_words(receptacle))
        if command == WHOLE_TASK and \
                content_rng("detector-request", seed, texts[i]).random() < REQUEST_SHARE:
            rng = content_rng("detector-request-form", seed, texts[i])
            request = requests[int(rng.integers(len(requests)))].format(t=context.target)
            return recogniser_errors(request, _WORD_ERRORS, seed=seed).text
        return text_variant(texts[i], seed, _PARAPHRASE, _WORD_ERRORS, _SHORT, context)

    return with_copies(texts, labels, weights, share, copy_of)
