"""Seeded perturbations of commands and scenes: what a speech recogniser and a robot's
perception do to the input a model sees (docs/robustness.md).

Text, as a recogniser writes it down:
- ``recogniser_form``: lower case, no punctuation, single spaces;
- ``recogniser_errors``: on top of that, errors at a rate of the words: fillers inserted
  ("uh", "um"), words repeated, words dropped, words replaced by words that sound alike
  (``SoundAlike``: same or one-phoneme-different pronunciations in CMUdict, the dictionary
  of the pocketsphinx recogniser).

Scenes, as a robot perceives them:
- ``perceived_features``: Gaussian noise on every position (agent, target, receptacle) and
  on the agent's heading, then the 4 scene features of the noisy scene. Labels stay those of
  the true scene, so a perturbed row asks: does the model still choose what the true scene
  needs?

Each random choice comes from a generator seeded by a SHA-256 digest of the perturbation,
its strength, the seed and the item's content (the text, or the row's id), so a text is
perturbed the same way wherever and in whatever order it occurs.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from mmintent.core import geometry
from mmintent.core.errors import DataError, MmintentError

FILLERS: tuple[str, ...] = ("uh", "um", "er", "hmm", "like", "you know")
ERROR_KINDS: tuple[str, ...] = ("filler", "repeat", "drop", "sound_alike")
_WORD = re.compile(r"[^\W_]+(?:'[^\W_]+)*")  # letters/digits, with inner apostrophes (don't)


def content_rng(*parts: object) -> np.random.Generator:
    """A generator that depends only on ``parts`` (their text, hashed with SHA-256)."""
    digest = hashlib.sha256("\x1f".join(str(p) for p in parts).encode()).digest()
    words = [int.from_bytes(digest[i:i + 4], "little") for i in range(0, 32, 4)]
    return np.random.default_rng(np.random.SeedSequence(words))


# -- the recogniser's form ---------------------------------------------------------------------
def recogniser_words(text: str) -> list[str]:
    """The words of ``text`` as a recogniser writes them: lower case, punctuation gone
    (inner apostrophes kept: "don't"); hyphens and slashes separate words."""
    return _WORD.findall(text.lower())


def recogniser_form(text: str) -> str:
    """``text`` lower-cased, without punctuation, words separated by single spaces.

    >>> recogniser_form("Pick up the pen. Walk to the desk, then stop!")
    'pick up the pen walk to the desk then stop'
    """
    return " ".join(recogniser_words(text))


# -- words that sound alike --------------------------------------------------------------------
def cmudict_path() -> Path:
    """The CMUdict-format pronouncing dictionary that the pocketsphinx package ships."""
    try:
        import pocketsphinx
    except ImportError:
        raise MmintentError("sound-alike substitutions need the pronouncing dictionary of "
                            "pocketsphinx: pip install pocketsphinx") from None
    path = Path(pocketsphinx.get_model_path()) / "en-us" / "cmudict-en-us.dict"
    if not path.is_file():
        raise MmintentError(f"{path}: the pocketsphinx pronouncing dictionary is missing")
    return path


class SoundAlike:
    """Words that a recogniser may write instead of a word: those with the same pronunciation
    (homophones: to / two / too), else those one phoneme away (near-homophones: mug / mud),
    from a CMUdict-format dictionary. Stress marks are ignored; every pronunciation of a word
    counts. Only plain words (letters, inner apostrophes) are offered."""

    def __init__(self, pronunciations: dict[str, list[tuple[str, ...]]]) -> None:
        self.pronunciations = pronunciations  # word -> its pronunciations (phoneme tuples)
        self._by_sound: dict[tuple[str, ...], list[str]] = {}
        for word, sounds in pronunciations.items():
            for sound in sounds:
                self._by_sound.setdefault(sound, []).append(word)
        self.phonemes = sorted({p for sounds in pronunciations.values()
                                for sound in sounds for p in sound})
        self._alternatives: dict[str, list[str]] = {}

    @classmethod
    def read(cls, path: Path) -> SoundAlike:
        """Parse a CMUdict-format file: ``word[(n)] PH1 PH2 ...`` per line."""
        pronunciations: dict[str, list[tuple[str, ...]]] = {}
        try:
            lines = Path(path).read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError as error:
            raise DataError(f"{path}: cannot read the pronouncing dictionary ({error})") from None
        for number, line in enumerate(lines, 1):
            parts = line.split("#")[0].split()
            if not parts:
                continue
            if len(parts) < 2:
                raise DataError(f"{path}: line {number}: expected a word and its phonemes")
            word = re.sub(r"\(\d+\)$", "", parts[0]).lower()
            if not re.fullmatch(r"[a-z]+(?:'[a-z]+)*", word):
                continue
            sound = tuple(re.sub(r"\d", "", p).upper() for p in parts[1:])
            entry = pronunciations.setdefault(word, [])
            if sound not in entry:
                entry.append(sound)
        if not pronunciations:
            raise DataError(f"{path}: no pronunciations found")
        return cls(pronunciations)

    def homophones(self, word: str) -> list[str]:
        """Other words pronounced exactly like ``word`` (sorted)."""
        found = {w for sound in self.pronunciations.get(word.lower(), [])
                 for w in self._by_sound.get(sound, [])}
        found.discard(word.lower())
        return sorted(found)

    def near_homophones(self, word: str) -> list[str]:
        """Other words whose pronunciation differs from one of ``word``'s by one phoneme
        replaced (sorted)."""
        found: set[str] = set()
        for sound in self.pronunciations.get(word.lower(), []):
            for position in range(len(sound)):
                for phoneme in self.phonemes:
                    if phoneme == sound[position]:
                        continue
                    variant = sound[:position] + (phoneme,) + sound[position + 1:]
                    found.update(self._by_sound.get(variant, ()))
        found.discard(word.lower())
        return sorted(found)

    def alternatives(self, word: str) -> list[str]:
        """What a recogniser may write instead of ``word``: its homophones, or if it has
        none, its near-homophones; empty for words not in the dictionary."""
        found = self._alternatives.get(word)
        if found is None:
            found = self.homophones(word) or self.near_homophones(word)
            self._alternatives[word] = found
        return found


@lru_cache(maxsize=1)
def default_sound_alike() -> SoundAlike:
    """``SoundAlike`` of the pocketsphinx dictionary, read once per process."""
    return SoundAlike.read(cmudict_path())


# -- recogniser errors -------------------------------------------------------------------------
@dataclass(frozen=True)
class WordErrors:
    """What ``recogniser_errors`` did to one text."""

    text: str  # the perturbed text (recogniser form)
    words: int  # words of the text in recogniser form before the errors
    errors: dict[str, int]  # kind -> how many errors of that kind were made


def recogniser_errors(
    text: str, rate: float, seed: int = 0, kinds: Sequence[str] = ERROR_KINDS,
    sound_alike: SoundAlike | None = None,
) -> WordErrors:
    """``text`` in recogniser form with errors at ``rate`` of its words.

    The number of errors is ``rate * words`` rounded stochastically (so the mean over texts is
    exactly ``rate`` of the words); distinct words are chosen uniformly; each gets one error of
    a kind drawn uniformly from ``kinds``: a filler inserted before it, the word said twice,
    the word dropped, or the word replaced by a word that sounds alike (a word without one in
    the dictionary gets another kind instead; with ``kinds=("sound_alike",)`` only words that
    have one are chosen, at most all of them). A text never loses all of its words.
    """
    if not 0.0 <= rate <= 1.0:
        raise MmintentError(f"word error rate must be in [0, 1], got {rate!r}")
    unknown = [k for k in kinds if k not in ERROR_KINDS]
    if unknown or not kinds:
        raise MmintentError(f"unknown error kind(s) {unknown or kinds!r}: expected some of "
                            f"{', '.join(ERROR_KINDS)}")
    words = recogniser_words(text)
    rng = content_rng("recogniser_errors", f"{rate:g}", ",".join(kinds), seed, text)
    exact = rate * len(words)
    count = int(exact) + int(rng.random() < exact - int(exact))
    if "sound_alike" in kinds and sound_alike is None:
        sound_alike = default_sound_alike()
    candidates = np.arange(len(words))
    if tuple(kinds) == ("sound_alike",):  # substitutions only: among words that have one
        candidates = np.array([i for i, w in enumerate(words) if sound_alike.alternatives(w)],
                              dtype=np.int64)
        count = min(count, len(candidates))
    chosen = set(rng.choice(candidates, size=count, replace=False).tolist()) if count else set()
    made = {kind: 0 for kind in kinds}
    out: list[str] = []
    for position, word in enumerate(words):
        if position not in chosen:
            out.append(word)
            continue
        kind = kinds[int(rng.integers(len(kinds)))]
        alternatives = sound_alike.alternatives(word) if kind == "sound_alike" else []
        if kind == "sound_alike" and not alternatives:
            others = [k for k in kinds if k != "sound_alike"] or ["repeat"]
            kind = others[int(rng.integers(len(others)))]
        if kind == "drop" and len(out) + (len(words) - position - 1) == 0:
            kind = "repeat"  # the last remaining word is kept
        made[kind] = made.get(kind, 0) + 1
        if kind == "filler":
            out.extend((FILLERS[int(rng.integers(len(FILLERS)))], word))
        elif kind == "repeat":
            out.extend((word, word))
        elif kind == "sound_alike":
            out.append(alternatives[int(rng.integers(len(alternatives)))])
        # drop: nothing
    return WordErrors(" ".join(out), len(words), made)


# -- perception noise --------------------------------------------------------------------------
POSITION_COLUMNS: tuple[str, ...] = (
    "agent_x", "agent_z", "agent_heading", "target_x", "target_z", "receptacle_x",
    "receptacle_z", "holding",
)


@dataclass(frozen=True)
class SceneRows:
    """The true scenes of N rows (ALFRED coordinates, metres and degrees)."""

    ids: list[str]  # N row ids (they seed the noise)
    agent: np.ndarray  # (N, 2) x, z
    heading_deg: np.ndarray  # (N,)
    target: np.ndarray  # (N, 2)
    receptacle: np.ndarray  # (N, 2)
    holding: np.ndarray  # (N,) bool

    @classmethod
    def from_frame(cls, frame, source: str) -> SceneRows:
        """The scenes of a dataset frame (the row schema's position columns)."""
        missing = [c for c in (*POSITION_COLUMNS, "id") if c not in frame.columns]
        if missing:
            raise DataError(f"{source}: perception noise needs the scene's positions: missing "
                            f"column(s) {', '.join(missing)} (the columns `mmintent prepare` "
                            "writes)")
        numbers = frame[[c for c in POSITION_COLUMNS if c != "holding"]].to_numpy(np.float64)
        if not np.isfinite(numbers).all():
            row = int(np.flatnonzero(~np.isfinite(numbers).all(axis=1))[0])
            raise DataError(f"{source}: row {row} (id {frame['id'].iloc[row]!r}): positions "
                            "must be finite numbers")
        return cls([str(i) for i in frame["id"]], numbers[:, 0:2], numbers[:, 2],
                   numbers[:, 3:5], numbers[:, 5:7], frame["holding"].to_numpy(bool))

    def __len__(self) -> int:
        return len(self.ids)

    def features(self) -> np.ndarray:
        """(N, 4) scene features of these scenes, by ``geometry.scene_features``."""
        return np.array([
            geometry.scene_features(tuple(a), float(h), tuple(t), tuple(r), bool(hold))
            for a, h, t, r, hold in zip(self.agent, self.heading_deg, self.target,
                                        self.receptacle, self.holding)], dtype=np.float64)

    def jittered(self, sigma_m: float, sigma_deg: float, seed: int = 0) -> SceneRows:
        """The scenes with independent Gaussian noise of ``sigma_m`` on each coordinate of
        every position and of ``sigma_deg`` on the heading (a held target stays in the
        agent's hands). Row ``i``'s noise depends only on its id, the sigmas and the seed."""
        if sigma_m < 0 or sigma_deg < 0:
            raise MmintentError(f"noise must be non-negative, got {sigma_m} m, {sigma_deg} deg")
        noise = np.empty((len(self), 7))
        for i, row_id in enumerate(self.ids):
            noise[i] = content_rng("perception", f"{sigma_m:g}", f"{sigma_deg:g}", seed,
                                   row_id).standard_normal(7)
        return SceneRows(self.ids, self.agent + sigma_m * noise[:, 0:2],
                         (self.heading_deg + sigma_deg * noise[:, 2]) % 360.0,
                         self.target + sigma_m * noise[:, 3:5],
                         self.receptacle + sigma_m * noise[:, 5:7], self.holding)


def perceived_features(scenes: SceneRows, sigma_m: float, sigma_deg: float,
                       seed: int = 0) -> np.ndarray:
    """(N, 4) scene features as a robot with that position and heading noise perceives them."""
    return scenes.jittered(sigma_m, sigma_deg, seed).features()
