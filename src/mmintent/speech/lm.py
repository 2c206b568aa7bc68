"""The domain language model: what people say to the robot, learnt from the train split.

Why an n-gram model and not a grammar: the commands are free English written by hundreds of
people (24,000 different ones in the train split), so a grammar either refuses the next
person's wording or has to be written by hand to the size of the data. A trigram model
learnt from the commands expects "pick up the", "garbage can" and "on the countertop" strongly
and still accepts any sequence of its words through its backoff. Smoothing: interpolated
modified Kneser-Ney (``mmintent.speech.ngram``), the standard for small n-gram models.

A language-model folder holds
- ``domain.lm``: the ARPA model (log10 probabilities, the format pocketsphinx reads);
- ``domain.dict``: the pronunciations of its words (``mmintent.speech.pronunciation``);
- ``lm.json``: format and version, the settings, the source file and its SHA-256, the sizes,
  the discounts, and every word that was spelled by a rule or left out, with its count.

Each distinct command of the train split is one sentence (rows repeat a command in several
scenes; counting it once per row would weigh commands by how many scenes they were placed in).
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mmintent import __version__
from mmintent.core.errors import DataError, ModelError
from mmintent.core.jsonfiles import read_json
from mmintent.speech.ngram import UNK, fit_kneser_ney
from mmintent.speech.pronunciation import (
    Pronouncer,
    cmu_dictionary_path,
    read_dictionary,
    write_dictionary,
)
from mmintent.speech.text import spoken_words

FORMAT = "mmintent-speech-lm"
FORMAT_VERSION = 1
LM_FILE, DICT_FILE, META_FILE = "domain.lm", "domain.dict", "lm.json"


@dataclass(frozen=True)
class LanguageModelSettings:
    """How the domain language model is built."""

    order: int = 3  # n-gram order; 4 was no better on the valid split's audio and twice the size


@dataclass
class LanguageModel:
    """A built language-model folder (``load``) or the general model pocketsphinx ships."""

    name: str  # "domain" or "general"
    lm_path: Path  # the n-gram file (ARPA or pocketsphinx binary)
    dict_path: Path  # the pronunciation dictionary
    meta: dict[str, Any] = field(default_factory=dict)  # lm.json (empty for "general")

    @classmethod
    def general(cls) -> LanguageModel:
        """pocketsphinx's general US English trigram and the full CMU dictionary."""
        from pocketsphinx import get_model_path

        return cls("general", Path(get_model_path("en-us")) / "en-us.lm.bin",
                   cmu_dictionary_path())

    @classmethod
    def load(cls, folder: str | Path) -> LanguageModel:
        """A folder written by ``build_language_model``; anything missing or foreign raises
        ModelError naming the file."""
        folder = Path(folder)
        if not folder.is_dir():
            raise ModelError(f"language model folder {folder} does not exist (build one with "
                             f"`mmintent build-lm --data DATA_DIR --out {folder}`)")
        meta = read_json(folder / META_FILE, "language model file", error=ModelError)
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ModelError(f"{folder / META_FILE}: not a mmintent language model "
                             f"(expected format {FORMAT!r})")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ModelError(f"{folder / META_FILE}: format_version "
                             f"{meta.get('format_version')!r}, this mmintent reads "
                             f"{FORMAT_VERSION}")
        for name in (LM_FILE, DICT_FILE):
            if not (folder / name).is_file():
                raise ModelError(f"language model folder {folder}: {name} is missing")
        return cls("domain", folder / LM_FILE, folder / DICT_FILE, meta)


@dataclass
class BuildReport:
    """What ``build_language_model`` wrote, for the terminal."""

    folder: Path
    meta: dict[str, Any]

    def summary(self) -> str:
        m = self.meta
        grams = ", ".join(f"{count} {n + 1}-grams" for n, count in enumerate(m["ngrams"]))
        spelled = m["pronunciations"]
        lines = [
            f"language model written to {self.folder}",
            f"  from {m['source']['sentences']} distinct commands of {m['source']['file']} "
            f"({m['source']['words']} words)",
            f"  {m['vocabulary_size']} words, {grams} (order {m['settings']['order']}, "
            f"interpolated modified Kneser-Ney)",
            f"  pronunciations: {spelled['dictionary']} from the CMU dictionary, "
            f"{spelled['rules']} by rule (compounds, possessives, plurals, agent nouns)",
        ]
        dropped = m["dropped_words"]
        if dropped:
            shown = ", ".join(f"{word} ({count})" for word, count in list(dropped.items())[:12])
            more = f", and {len(dropped) - 12} more" if len(dropped) > 12 else ""
            lines.append(f"  left out (no pronunciation, counted as {UNK}): {shown}{more}")
        return "\n".join(lines)


def _train_file(data: Path) -> Path:
    path = data / "train.parquet" if data.is_dir() else data
    if not path.is_file():
        raise DataError(f"{path}: file not found (expected a dataset folder with "
                        f"train.parquet, or a Parquet file)")
    return path


def read_commands(path: str | Path) -> list[str]:
    """The distinct commands (``text`` column) of a Parquet file, in first-seen order."""
    import pandas as pd

    path = Path(path)
    try:
        frame = pd.read_parquet(path, columns=["text"])
    except (OSError, ValueError, KeyError) as fault:
        raise DataError(f"{path}: cannot read the text column of a Parquet file "
                        f"({fault})") from None
    texts = frame["text"]
    bad = [i for i, text in enumerate(texts) if not isinstance(text, str)]
    if bad:
        raise DataError(f"{path}: column text, row {bad[0]}: expected a string, got "
                        f"{type(texts.iloc[bad[0]]).__name__}")
    return list(dict.fromkeys(texts))


def build_language_model(
    data: str | Path,
    out_dir: str | Path,
    settings: LanguageModelSettings = LanguageModelSettings(),
    dictionary_path: str | Path | None = None,
) -> BuildReport:
    """Build the domain language model from the train split of ``data`` (a dataset folder or
    one Parquet file) into ``out_dir`` (created if needed; its three files are overwritten).
    Deterministic: the same commands give the same bytes."""
    if isinstance(settings.order, bool) or not isinstance(settings.order, int) \
            or not 1 <= settings.order <= 6:
        raise DataError(f"order must be an integer in 1..6, got {settings.order!r}")
    source = _train_file(Path(data))
    commands = read_commands(source)
    sentences = [words for words in (spoken_words(text) for text in commands) if words]
    if not sentences:
        raise DataError(f"{source}: no command with words to learn a language model from")
    counts = Counter(word for words in sentences for word in words)
    dictionary = read_dictionary(dictionary_path or cmu_dictionary_path())
    pronunciations, missing = Pronouncer(dictionary).pronounce_all(counts)
    unknown = set(missing)
    sentences = [[UNK if word in unknown else word for word in words] for words in sentences]
    model = fit_kneser_ney(sorted(map(tuple, sentences)), order=settings.order)

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    model.write_arpa(out_dir / LM_FILE)
    write_dictionary(pronunciations, out_dir / DICT_FILE)
    rules = {word: {"source": p.source, "parts": list(p.parts), "phones": p.phones[0],
                    "count": counts[word]}
             for word, p in sorted(pronunciations.items()) if p.source != "dictionary"}
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "mmintent_version": __version__,
        "settings": asdict(settings),
        "smoothing": "interpolated modified Kneser-Ney",
        "source": {"file": source.name, "sha256": hashlib.sha256(source.read_bytes()).hexdigest(),
                   "sentences": len(sentences), "words": sum(counts.values())},
        "vocabulary_size": len(pronunciations),
        "ngrams": model.sizes,
        "discounts": [asdict(d) for d in model.discounts],
        "pronunciations": {"dictionary": len(pronunciations) - len(rules), "rules": len(rules)},
        "spelled_by_rule": rules,
        "dropped_words": {word: counts[word] for word in
                          sorted(missing, key=lambda w: (-counts[w], w))},
    }
    (out_dir / META_FILE).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return BuildReport(out_dir, meta)
