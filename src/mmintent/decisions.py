"""What the robot should do with an answer: ``act``, ``ask``, ``refuse`` or ``stop``.

- ``stop``: the command says stop or wait (``mmintent.stop``, a rule), whatever else it holds;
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

from mmintent.core.errors import DataError, ModelError
from mmintent.core.jsonfiles import read_json
from mmintent.data.out_of_scope import OUT_OF_SCOPE
from mmintent.stop import StopRule, default_rule

ACT, ASK, REFUSE, STOP = "act", "ask", "refuse", "stop"
DECISIONS = (ACT, ASK, REFUSE, STOP)
FALLBACK_INTENT = "nlu_fallback"  # Rasa's name for "not sure"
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
    """A model folder's calibration: its temperature and default thresholds."""

    temperature: float = 1.0  # scores are divided by it before the softmax
    thresholds: Thresholds = Thresholds()
    details: dict[str, Any] | None = None  # how they were chosen and measured (the file)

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
        return cls(float(temperature), chosen, content)

    def save(self, folder: Path) -> None:
        content = {**(self.details or {}), "format": CALIBRATION_FORMAT,
                   "format_version": CALIBRATION_VERSION, "temperature": self.temperature,
                   "thresholds": {"ask": self.thresholds.ask, "refuse": self.thresholds.refuse}}
        (Path(folder) / CALIBRATION_FILE).write_text(
            json.dumps(content, indent=1, allow_nan=False) + "\n", encoding="utf-8")


@dataclass(frozen=True)
class Decision:
    """The decision for one command, with the intent name the answer carries."""

    decision: str  # act | ask | refuse | stop
    intent: str  # the top intent (act), nlu_fallback, out_of_scope or stop
    confidence: float  # act / ask: the calibrated top confidence; refuse: the out-of-scope
    # score; stop: 1
    reason: str  # why, in a sentence ('' for act)


def decide(text: str, top_intent: str, top_confidence: float, second: tuple[str, float] | None,
           out_of_scope_score: float | None, thresholds: Thresholds,
           stop_rule: StopRule | None = None) -> Decision:
    """The decision for ``text`` whose calibrated ranking starts with ``top_intent`` at
    ``top_confidence`` (then ``second``), with the detector's score (None without one)."""
    heard = (stop_rule or default_rule()).match(text)
    if heard is not None:
        return Decision(STOP, STOP_INTENT, 1.0, f"the command says {heard!r}: stop")
    if (thresholds.refuse is not None and out_of_scope_score is not None
            and out_of_scope_score >= thresholds.refuse):
        return Decision(REFUSE, OUT_OF_SCOPE, float(out_of_scope_score),
                        f"out of scope: score {out_of_scope_score:.3f} is at least the refuse "
                        f"threshold {thresholds.refuse:.3f} (another skill, not a command, or "
                        "noise)")
    if thresholds.ask is not None and top_confidence < thresholds.ask:
        candidates = f"{top_intent} ({top_confidence:.3f})"
        if second is not None:
            candidates += f" or {second[0]} ({second[1]:.3f})"
        return Decision(ASK, FALLBACK_INTENT, float(top_confidence),
                        f"not sure: top confidence {top_confidence:.3f} is below the ask "
                        f"threshold {thresholds.ask:.3f}; candidates {candidates}")
    return Decision(ACT, top_intent, float(top_confidence), "")
