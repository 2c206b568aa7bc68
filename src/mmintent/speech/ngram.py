"""An n-gram language model with interpolated modified Kneser-Ney smoothing, written as ARPA.

Kneser-Ney (Chen & Goodman 1998, "An empirical study of smoothing techniques for language
modeling") is the smoothing that SRILM's ``-kndiscount -interpolate`` and KenLM's ``lmplz``
use: each order subtracts a discount D1, D2 or D3+ from n-grams seen once, twice or more
(estimated from the count-of-counts), and gives the freed mass to the next lower order, whose
counts are *continuation* counts (in how many different contexts a word follows) rather than
raw counts, so "can" after "garbage" does not make "can" likely everywhere. The unigrams
interpolate with the uniform distribution over the vocabulary.

An interpolated model is exactly a backoff model (the ARPA format pocketsphinx reads) whose
probabilities for seen n-grams are the interpolated ones and whose backoff weight for a
context h is the interpolation weight gamma(h): with sum_w u(w|h) = 1 - gamma(h),
(1 - sum_seen p(w|h)) / (1 - sum_seen p(w|h')) = gamma(h).
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

BOS, EOS, UNK = "<s>", "</s>", "<unk>"
Gram = tuple[str, ...]
LOG_ZERO = -99.0  # ARPA's log10 probability of <s>, which is never predicted


@dataclass(frozen=True)
class Discounts:
    """Modified Kneser-Ney discounts of one order for n-grams of adjusted count 1, 2, 3+."""

    one: float
    two: float
    three_plus: float

    def of(self, count: int) -> float:
        return self.one if count == 1 else self.two if count == 2 else self.three_plus


def estimate_discounts(count_of_counts: Counter[int]) -> Discounts:
    """Chen & Goodman's estimates from t_k, the number of n-grams with (adjusted) count k:
    Y = t1 / (t1 + 2 t2), D_k = k - (k + 1) Y t_{k+1} / t_k. Orders too small for the
    estimate (a t_k of zero, or a discount outside (0, k)) fall back to the absolute
    discount Y, clamped into [0.1, 0.9]."""
    t = [count_of_counts.get(k, 0) for k in range(5)]
    fallback = min(0.9, max(0.1, t[1] / (t[1] + 2 * t[2]) if t[1] + t[2] else 0.5))
    if not all(t[1:5]):
        return Discounts(fallback, fallback, fallback)
    y = t[1] / (t[1] + 2 * t[2])
    values = [k - (k + 1) * y * t[k + 1] / t[k] for k in (1, 2, 3)]
    if not all(0.0 < value < k for k, value in zip((1, 2, 3), values)):
        return Discounts(fallback, fallback, fallback)
    return Discounts(*values)


@dataclass
class NgramModel:
    """A fitted model: ``logprob[n][gram]`` and ``backoff[n][gram]`` are log10 values, for
    n = 1..order (``backoff`` only for grams that are a context of a higher order)."""

    order: int
    vocabulary: list[str]  # the predicted words (</s>, <unk> included; <s> not), sorted
    logprob: list[dict[Gram, float]] = field(default_factory=list)  # index n-1
    backoff: list[dict[Gram, float]] = field(default_factory=list)  # index n-1
    discounts: list[Discounts] = field(default_factory=list)  # index n-1

    def prob(self, word: str, context: Sequence[str] = ()) -> float:
        """P(word | context) by the ARPA backoff rule (the model's own check of itself)."""
        context = tuple(context)[-(self.order - 1):] if self.order > 1 else ()
        log10 = 0.0
        while True:
            gram = (*context, word)
            table = self.logprob[len(gram) - 1]
            if gram in table:
                return 10 ** (log10 + table[gram])
            if not context:
                raise KeyError(f"{word!r} is not in the vocabulary")
            log10 += self.backoff[len(context) - 1].get(context, 0.0)
            context = context[1:]

    def write_arpa(self, path: str | Path) -> None:
        """The model as an ARPA text file, n-grams sorted within each order."""
        lines = ["\\data\\"]
        lines += [f"ngram {n}={len(self.logprob[n - 1])}" for n in range(1, self.order + 1)]
        for n in range(1, self.order + 1):
            lines += ["", f"\\{n}-grams:"]
            backoffs = self.backoff[n - 1]
            for gram in sorted(self.logprob[n - 1]):
                line = f"{self.logprob[n - 1][gram]:.6f}\t{' '.join(gram)}"
                if gram in backoffs:
                    line += f"\t{backoffs[gram]:.6f}"
                lines.append(line)
        lines += ["", "\\end\\", ""]
        Path(path).write_text("\n".join(lines), encoding="utf-8")

    @property
    def sizes(self) -> list[int]:
        return [len(table) for table in self.logprob]


def _log10(value: float) -> float:
    return math.log10(value) if value > 0 else LOG_ZERO


def fit_kneser_ney(sentences: Iterable[Sequence[str]], order: int = 3) -> NgramModel:
    """Fit an interpolated modified Kneser-Ney model of ``order`` on sentences of words
    (without <s>/</s>, which are added). Deterministic: the result does not depend on the
    order of the sentences."""
    if order < 1:
        raise ValueError(f"order must be at least 1, got {order}")
    raw: list[Counter[Gram]] = [Counter() for _ in range(order)]
    for sentence in sorted(map(tuple, sentences)):  # sums in one order: the same bits
        words = (BOS, *sentence, EOS)
        for n in range(1, order + 1):
            for start in range(len(words) - n + 1):
                raw[n - 1][tuple(words[start:start + n])] += 1
    if not raw[0]:
        raise ValueError("no sentences to fit a language model on")

    # adjusted counts: raw at the top order and for grams starting with <s>, else the number
    # of different words seen before the gram (its continuation count)
    adjusted: list[Counter[Gram]] = [Counter() for _ in range(order)]
    adjusted[order - 1] = Counter(raw[order - 1])
    for n in range(order - 1, 0, -1):
        for gram in raw[n]:  # grams of order n + 1
            if gram[1] != BOS:
                adjusted[n - 1][gram[1:]] += 1
        for gram, count in raw[n - 1].items():
            if gram[0] == BOS:
                adjusted[n - 1][gram] = count
    adjusted[0].pop((BOS,), None)

    vocabulary = sorted({gram[0] for gram in adjusted[0]} | {UNK})
    model = NgramModel(order=order, vocabulary=vocabulary)
    lower: dict[Gram, float] = {}  # probabilities of the order below, for interpolation
    uniform = 1.0 / len(vocabulary)
    for n in range(1, order + 1):
        counts = adjusted[n - 1]
        discounts = estimate_discounts(Counter(counts.values()))
        totals: defaultdict[Gram, int] = defaultdict(int)
        freed: defaultdict[Gram, float] = defaultdict(float)
        for gram, count in counts.items():
            totals[gram[:-1]] += count
            freed[gram[:-1]] += discounts.of(count)
        gammas = {context: freed[context] / totals[context] for context in totals}
        probs: dict[Gram, float] = {}
        for gram, count in counts.items():
            context = gram[:-1]
            below = uniform if n == 1 else lower[gram[1:]]
            probs[gram] = (count - discounts.of(count)) / totals[context] \
                + gammas[context] * below
        if n == 1:
            for word in vocabulary:  # <unk> when unseen: only the uniform share
                probs.setdefault((word,), gammas[()] * uniform)
        model.discounts.append(discounts)
        model.logprob.append({gram: _log10(p) for gram, p in probs.items()})
        if n > 1:  # the contexts of this order are grams of the order below
            model.backoff.append({context: _log10(gamma) for context, gamma in gammas.items()})
        lower = probs
    model.backoff.append({})  # the top order has no backoff weights
    # <s> is a context, never a prediction: listed with log10 -99 and its backoff weight
    model.logprob[0][(BOS,)] = LOG_ZERO
    return model
