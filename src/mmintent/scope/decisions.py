"""What the robot should do with an answer: ``act``, ``ask``, ``refuse`` or ``stop``.

- ``stop``: the command says stop or wait (``mmintent.scope.stop``, a rule), whatever else it holds;
  intent ``stop``, no plan.
- ``refuse``: the out-of-scope detector's score is at least the refuse threshold (another
  skill, not a command, noise); intent ``out_of_scope``, no plan.
- ``ask``: in scope, but the calibrated top confidence is below the ask threshold; intent
  ``nlu_fallback`` (as Rasa's FallbackClassifier), the ranking still lists the candidates, and
  ``reason`` says why; no plan.
- ``act``: the intent and its plan, as before.

In that order: a stop beats everything, a refusal beats a doubt. The temperature and the two
thresholds live in the model folder's ``calibration.json`` (written by ``mmintent calibrate``);
a folder without it has temperature 1 and no thresholds, so it acts on every in-scope command
as before (and still stops). A request may set either threshold for itself.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mmintent.core.errors import DataError, ModelError
from mmintent.core.jsonfiles import read_json
from mmintent.core.intents import OUT_OF_SCOPE
from mmintent.scope.stop import StopRule, default_rule

ACT, ASK, REFUSE, STOP = "act", "ask", "refuse", "stop"
DECISIONS = (ACT, ASK, REFUSE, STOP)
FALLBACK_INTENT = "nlu_fallback"  # Rasa's name for "not sure"
HANDS_FLOOR = 0.05  # ask where less than this share of the model's probability is on intents
# that fit the agent's hands: the words ask to pick up what it holds, or to put down what it
# does not (models.feasible)
STOP_INTENT = "stop"
CALIBRATION_FILE = "calibration.json"
CALIBRATION_FORMAT = "mmintent-calibration"
CALIBRATION_VERSION = 1


@dataclass(frozen=True)
class Thresholds:
    """When to ask and when to refuse; None: never."""

    ask: float | None = None  # ask when the calibrated top confidence is below this
    refuse: float | None = None  # refuse when the out-of-scope score is at least this

    def __post_init__(self) -> None:
        for name in ("ask", "refuse"):
            check_threshold(getattr(self, name), name)

    def with_overrides(self, ask: float | None = None, refuse: float | None = None
                       ) -> Thresholds:
        """These thresholds with those given (not None) replaced."""
        return Thresholds(self.ask if ask is None else ask,
                          self.refuse if refuse is None else refuse)


def check_threshold(value: Any, name: str) -> float | None:
    """``value`` if it is None or a number in [0, 1]; DataError naming ``name`` otherwise."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not 0.0 <= value <= 1.0:
        raise DataError(f"{name} threshold: expected a number in [0, 1], got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Calibration:
    """A model folder's calibration: its temperature, top-confidence map and default
    thresholds."""

    temperature: float = 1.0  # scores are divided by it before the softmax
    thresholds: Thresholds = Thresholds()
    details: dict[str, Any] | None = None  # how they were chosen and measured (the file)
    top_map: tuple[tuple[float, ...], tuple[float, ...]] | None = None  # isotonic knots of
    # the top confidence (mmintent.scope.calibration.fit_top_map); None: none

    def probabilities(self, scores: np.ndarray) -> np.ndarray:
        """(N, K) raw scores -> (N, K) calibrated confidences."""
        from mmintent.scope.calibration import apply_top_map, softmax

        probabilities = softmax(scores, self.temperature)
        return probabilities if self.top_map is None else apply_top_map(probabilities,
                                                                         self.top_map)

    @classmethod
    def load(cls, folder: Path) -> Calibration:
        """The calibration of ``folder``; the neutral one when the file is absent (folders
        written before calibration existed); ModelError if it is damaged."""
        path = Path(folder) / CALIBRATION_FILE
        if not path.exists():
            return cls()
        content = read_json(path, error=ModelError)
        if not isinstance(content, dict) or content.get("format") != CALIBRATION_FORMAT:
            raise ModelError(f"{path}: not a calibration file (format "
                             f"{content.get('format') if isinstance(content, dict) else None!r})")
        if content.get("format_version") != CALIBRATION_VERSION:
            raise ModelError(f"{path}: format_version {content.get('format_version')!r} is not "
                             f"supported (expected {CALIBRATION_VERSION})")
        temperature = content.get("temperature")
        if isinstance(temperature, bool) or not isinstance(temperature, (int, float)) \
                or not math.isfinite(temperature) or temperature <= 0:
            raise ModelError(f"{path}: temperature must be a positive number, got "
                             f"{temperature!r}")
        thresholds = content.get("thresholds")
        if not isinstance(thresholds, dict) or set(thresholds) != {"ask", "refuse"}:
            raise ModelError(f"{path}: 'thresholds' must be an object with 'ask' and 'refuse'")
        try:
            chosen = Thresholds(thresholds["ask"], thresholds["refuse"])
        except DataError as error:
            raise ModelError(f"{path}: {error}") from None
        return cls(float(temperature), chosen, content, _top_map(content.get("top_map"), path))

    def save(self, folder: Path) -> None:
        content = {**(self.details or {}), "format": CALIBRATION_FORMAT,
                   "format_version": CALIBRATION_VERSION, "temperature": self.temperature,
                   "thresholds": {"ask": self.thresholds.ask, "refuse": self.thresholds.refuse},
                   "top_map": None if self.top_map is None else
                   {"confidence": list(self.top_map[0]), "accuracy": list(self.top_map[1])}}
        (Path(folder) / CALIBRATION_FILE).write_text(
            json.dumps(content, indent=1, allow_nan=False) + "\n", encoding="utf-8")


def _top_map(raw: Any, path: Path) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """The ``top_map`` of a calibration file: null, or increasing knots in [0, 1]."""
    if raw is None:
        return None
    try:
        xs, ys = raw["confidence"], raw["accuracy"]
        knots = (tuple(float(x) for x in xs), tuple(float(y) for y in ys))
    except (KeyError, TypeError, ValueError):
        raise ModelError(f"{path}: 'top_map' must be null or an object with lists "
                         "'confidence' and 'accuracy'") from None
    values = knots[0] + knots[1]
    if (not knots[0] or len(knots[0]) != len(knots[1])
            or not all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in values)
            or any(b < a for a, b in zip(knots[0], knots[0][1:]))
            or any(b < a for a, b in zip(knots[1], knots[1][1:]))):
        raise ModelError(f"{path}: 'top_map' knots must be as many confidences as accuracies, "
                         "increasing, in [0, 1]")
    return knots


@dataclass(frozen=True)
class Decision:
    """The decision for one command, with the intent name the answer carries."""

    decision: str  # act | ask | refuse | stop
    intent: str  # the top intent (act), nlu_fallback, out_of_scope or stop
    confidence: float  # act / ask: the calibrated top confidence (an ask about the agent's
    # hands: the share of probability on intents that fit them); refuse: the out-of-scope
    # score; stop: 1
    reason: str  # why, in a sentence ('' for act)


def hands_reason(held: bool) -> str:
    """Why a command that does not fit the agent's hands is asked about."""
    if held:
        return ("the words ask to pick up, but the agent already holds the target: say where "
                "to take it or put it")
    return "the words ask to put down, but the agent holds nothing: say what to pick up first"


def decide(text: str, top_intent: str, top_confidence: float, second: tuple[str, float] | None,
           out_of_scope_score: float | None, thresholds: Thresholds,
           stop_rule: StopRule | None = None, hands: float | None = None,
           held: bool = False) -> Decision:
    """The decision for ``text`` whose calibrated ranking starts with ``top_intent`` at
    ``top_confidence`` (then ``second``), with the detector's score (None without one);
    ``hands`` the share of the model's probability on intents that fit the agent's hands
    (``models.feasible.hands_share``; None: not measured) and ``held`` whether it holds the
    target."""
    heard = (stop_rule or default_rule()).match(text)
    if heard is not None:
        return Decision(STOP, STOP_INTENT, 1.0, f"the command says {heard!r}: stop")
    if (thresholds.refuse is not None and out_of_scope_score is not None
            and out_of_scope_score >= thresholds.refuse):
        return Decision(REFUSE, OUT_OF_SCOPE, float(out_of_scope_score),
                        f"out of scope: score {out_of_scope_score:.3f} is at least the refuse "
                        f"threshold {thresholds.refuse:.3f} (another skill, not a command, or "
                        "noise)")
    if hands is not None and hands < HANDS_FLOOR:
        return Decision(ASK, FALLBACK_INTENT, float(hands), hands_reason(held))
    if thresholds.ask is not None and top_confidence < thresholds.ask:
        candidates = f"{top_intent} ({top_confidence:.3f})"
        if second is not None:
            candidates += f" or {second[0]} ({second[1]:.3f})"
        return Decision(ASK, FALLBACK_INTENT, float(top_confidence),
                        f"not sure: top confidence {top_confidence:.3f} is below the ask "
                        f"threshold {thresholds.ask:.3f}; candidates {candidates}")
    return Decision(ACT, top_intent, float(top_confidence), "")
