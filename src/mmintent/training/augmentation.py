"""Training-time augmentation: train rows as a speech recogniser and a robot's perception
would deliver them, so that the model learns to read them (docs/robustness.md).

- Text: a seeded share of the unique train texts is replaced, for all its rows, by a variant:
  a short spoken form built from the command type and object words (``short_variant``) or
  the text re-worded as people speak (``spoken_variant``: instructions joined by "and" /
  "then" instead of full stops, the verbs people use, navigation preambles left out, an
  opening), both drawing on the lexicon ``data/resources/spoken_forms.json``; then in
  recogniser form with recogniser errors at a word rate (``perturbations.recogniser_errors``). Replacing rather than adding keeps the number of
  unique texts, and with it the training time, the same.
- Scene: a seeded share of the train rows gets the features of its scene perceived with
  Gaussian position and heading noise (``perturbations.perceived_features``); its label stays
  that of the true scene.

The settings are ``TrainConfig``'s ``augment_*`` fields; all zero (the paper's preset) leaves
the rows untouched and draws no random numbers. Every choice is seeded by the training seed
and the item's content (text, row id), so it does not depend on the order of the rows.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mmintent.data.perturbations import SceneRows, content_rng, recogniser_errors, recogniser_form
from mmintent.training.spoken_forms import spoken_forms

# What people say (verbs, short forms of each instruction, connectors, openings) is data:
# data/resources/spoken_forms.json, read by mmintent.training.spoken_forms.
_PREAMBLE = re.compile(r"^(?:turn (?:to the )?(?:left|right|around)|go (?:straight|forward)|"
                       r"walk (?:straight|forward))(?: \w+)?? and ")
_SENTENCE_END = re.compile(r"(?<=[.!?;])\s+")
_LAST_PLACE = re.compile(r"\bthe ((?:[a-z]+ ){0,2}[a-z]+)$")


def _pick(options: Sequence[str], rng: np.random.Generator) -> str:
    return options[int(rng.integers(len(options)))]


@dataclass(frozen=True)
class RowContext:
    """What a short spoken form of a text needs: its command type and object words."""

    command: str  # G1, P, ..., H
    target: str  # e.g. "tea kettle"
    receptacle: str  # e.g. "shelf"


def object_words(object_type: str) -> str:
    """``CoffeeTable`` -> ``coffee table``."""
    return re.sub(r"(?<=[a-z])(?=[A-Z])", " ", object_type).lower()


def short_variant(text: str, context: RowContext, rng: np.random.Generator) -> str:
    """A short spoken form of a command: each instruction as a few words ("grab the mug",
    "toss it in the bin", "bring me the remote"), joined by "and" / "then" or nothing, a carry
    between a pick-up and a put sometimes left unsaid, sometimes an opening ("could you") or a
    closing ("please"); in recogniser form. The forms are the lexicon's
    (``spoken_forms.spoken_forms``)."""
    from mmintent.core.geometry import command_segments

    lexicon = spoken_forms()
    segments = command_segments(context.command)
    pieces = [recogniser_form(p) for p in _SENTENCE_END.split(text.strip())]
    place = None
    if segments[0] == "G1" and pieces:
        match = _LAST_PLACE.search(pieces[0])
        place = match.group(1) if match else None
    words = {"t": context.target, "r": context.receptacle, "p": place or context.target,
             "d": _pick(lexicon.target_determiners, rng)}
    out: list[str] = []
    for position, segment in enumerate(segments):
        if (segment == "G2" and 0 < position < len(segments) - 1
                and segments[position - 1] == "P" and segments[position + 1] == "U"
                and rng.random() < lexicon.unsaid_carry_share):
            continue  # "grab the mug and put it in the sink": the carry goes unsaid
        if out:
            connector = _pick(lexicon.connectors, rng)
            if connector:
                out.append(connector)
        tier = lexicon.common_forms if rng.random() < lexicon.common_share else lexicon.more_forms
        form = _pick(tier[segment], rng).replace("the {t}", "{d} {t}")
        out.append(form.format(**words))
    if len(segments) > 1 and rng.random() < lexicon.opening_share:
        out.insert(0, _pick(lexicon.first_step_openings, rng))
    if rng.random() < lexicon.opening_share:
        out.insert(0, _pick(lexicon.openings, rng))
    if rng.random() < lexicon.closing_share:
        out.append(_pick(lexicon.closings, rng))
    return " ".join(out)


@dataclass(frozen=True)
class AugmentedRows:
    """Train rows after augmentation: N texts and (N, 4) features, labels unchanged."""

    texts: list[str]
    features: np.ndarray
    texts_changed: int  # unique texts replaced by a variant
    rows_jittered: int  # rows whose scene features were perceived with noise
    short_texts: frozenset[str] = frozenset()  # the variants that are short spoken forms
    texts_heard: int = 0  # unique texts replaced by the recogniser's transcript of them


def spoken_variant(text: str, rng: np.random.Generator) -> str:
    """``text`` re-worded as spoken: its instructions (sentences) joined by a connector,
    verbs swapped for the alternatives people use (the lexicon's ``verb_alternatives``), a
    leading "turn left and" left out, sometimes an opening ("could you"); in recogniser
    form."""
    lexicon = spoken_forms()
    pieces = [recogniser_form(p) for p in _SENTENCE_END.split(text.strip())]
    pieces = [p for p in pieces if p] or [recogniser_form(text)]
    out: list[str] = []
    for position, piece in enumerate(pieces):
        if rng.random() < 0.5:
            piece = _PREAMBLE.sub("", piece)
        for pattern, alternatives in lexicon.verb_alternatives:
            if rng.random() < 0.5:
                piece = re.sub(rf"\b(?:{pattern})\b", _pick(alternatives, rng), piece, count=1)
        if position > 0:
            connector = _pick(lexicon.connectors, rng)
            if connector:
                out.append(connector)
        out.append(piece)
    if rng.random() < lexicon.opening_share:
        out.insert(0, _pick(lexicon.openings, rng))
    return " ".join(" ".join(out).split())


def text_variant(text: str, seed: int, paraphrase: float, word_errors: float,
                 short: float = 0.0, context: RowContext | None = None) -> str:
    """The augmented form of ``text``: a short spoken form with probability ``short`` (given
    the row's ``context``), else a spoken re-wording with probability ``paraphrase``, else
    the recogniser form; then recogniser errors at ``word_errors`` of the words."""
    rng = content_rng("augment-text", seed, text)
    kind = _kind(rng.random(), paraphrase, short, context)
    if kind == SHORT:
        variant = short_variant(text, context, rng)
    elif kind == SPOKEN:
        variant = spoken_variant(text, rng)
    else:
        variant = recogniser_form(text)
    if word_errors > 0 and variant:
        variant = recogniser_errors(variant, word_errors, seed=seed).text
    return variant or text


SHORT, SPOKEN, RECOGNISED = "short", "spoken", "recognised"  # the kinds of text variant


def variant_kind(text: str, seed: int, paraphrase: float, short: float,
                 context: RowContext | None = None) -> str:
    """Which kind of variant ``text_variant`` makes of ``text`` with these settings."""
    return _kind(content_rng("augment-text", seed, text).random(), paraphrase, short, context)


def _kind(draw: float, paraphrase: float, short: float, context: RowContext | None) -> str:
    if context is not None and draw < short:
        return SHORT
    if draw < short + (1.0 - short) * paraphrase:
        return SPOKEN
    return RECOGNISED


def augment_rows(texts: Sequence[str], features: np.ndarray, scenes: SceneRows | None,
                 config, seed: int, contexts: Sequence[RowContext] | None = None,
                 heard: dict[str, str] | None = None) -> AugmentedRows:
    """Apply ``config``'s (a ``TrainConfig``) augmentation to train rows ``texts`` (N) and
    ``features`` (N, 4); ``scenes`` gives the true positions (needed for scene jitter),
    ``contexts`` each row's command type and objects (needed for short forms), ``heard``
    the recogniser's transcripts of some texts (``mmintent.speech.heard.read_heard``; needed
    for ``augment_heard``). A text replaced by its transcript gets no other variant."""
    texts = list(texts)
    features = np.array(features, dtype=np.float64)
    short_texts: set[str] = set()
    replacement: dict[str, str] = {}
    if config.augment_heard > 0:
        if heard is None:
            raise ValueError("heard augmentation needs the recogniser's transcripts")
        present = set(texts)
        replacement = {text: transcript for text, transcript in heard.items()
                       if text in present and content_rng("augment-heard", seed, text).random()
                       < config.augment_heard}
    heard_count = len(replacement)
    if config.augment_text_share > 0:
        context_of: dict[str, RowContext] = {}
        if contexts is not None:
            for text, context in zip(texts, contexts):
                context_of.setdefault(text, context)
        for text in dict.fromkeys(texts):
            if text in replacement:
                continue
            if content_rng("augment-choice", seed, text).random() < config.augment_text_share:
                replacement[text] = text_variant(
                    text, seed, config.augment_paraphrase, config.augment_word_errors,
                    config.augment_short, context_of.get(text))
                if variant_kind(text, seed, config.augment_paraphrase, config.augment_short,
                                context_of.get(text)) == SHORT:
                    short_texts.add(replacement[text])
    changed = len(replacement)
    texts = [replacement.get(t, t) for t in texts]
    jittered = 0
    if config.augment_scene_share > 0:
        if scenes is None:
            raise ValueError("scene augmentation needs the rows' positions")
        chosen = np.array([content_rng("augment-scene", seed, row_id).random()
                           < config.augment_scene_share for row_id in scenes.ids])
        if chosen.any():
            subset = SceneRows([scenes.ids[i] for i in np.flatnonzero(chosen)],
                               scenes.agent[chosen], scenes.heading_deg[chosen],
                               scenes.target[chosen], scenes.receptacle[chosen],
                               scenes.holding[chosen])
            features[chosen] = subset.jittered(config.augment_position_m,
                                               config.augment_heading_deg, seed).features()
        jittered = int(chosen.sum())
    return AugmentedRows(texts, features, changed, jittered, frozenset(short_texts),
                         heard_count)
