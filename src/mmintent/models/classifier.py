"""A trained intent classifier: prediction, and the model folder it lives in.

A model folder holds
- ``config.json``: format and version, the model's name, the intents, the scene features it
  reads, and the resolved settings (features, model, training);
- ``vocabulary.json``: the word and character n-gram vocabularies;
- ``scene_stats.json``: mean and std of the train scene features;
- ``model.safetensors``: the weights and the fixed connection masks; since format 3 the masked
  weights as their kept entries and the masks as bits (``mmintent.models.weights``); folders
  of formats 1 and 2 (every table stored dense) load as before and predict the same.
- optionally (``mmintent calibrate``) ``calibration.json`` (temperature, ask and refuse
  thresholds) and ``out_of_scope.json`` / ``.safetensors`` (the out-of-scope detector); a
  folder without them has temperature 1 and no thresholds.
Nothing is pickled and loading never runs code from the folder; anything missing, damaged or
foreign raises ``ModelError`` naming the file and what is wrong.

Format versions: every change to what ``config.json`` holds raises ``FORMAT_VERSION`` and adds
a step to ``MIGRATIONS`` that brings a folder of the version before up to it, filling what that
version lacked with the value that reproduces its behaviour (never today's default unless that
is the same). A folder of an older version is migrated on load and predicts as before; one of
a newer version is refused. A setting missing from a folder of its own version is damage, and
refused. The versions are listed in docs/models.md ("The model folder").
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mmintent import __version__
from mmintent.core.errors import DataError, ModelError
from mmintent.core.intents import INTENTS
from mmintent.core.jsonfiles import read_json
from mmintent.core.outputs import partial_folder, replace_folder
from mmintent.core.scene_features import FEATURE_NAMES, check_feature_matrix
from mmintent.models.features import (
    ADDED_FEATURE_SETTINGS, FeatureConfig, SceneScaler, TextFeaturizer,
)
from mmintent.models.inputs import EncodedRows, collate, encode_rows
from mmintent.models.registry import MODELS, get_model
from mmintent.models.weights import COMPACT, DENSE, compact_tensors, dense_tensors, masked_weights
from mmintent.models.settings import check_section
from mmintent.scope.decisions import ACT, Calibration, Thresholds, decide
from mmintent.scope.detector import OutOfScopeDetector

FORMAT = "mmintent-model"
FORMAT_VERSION = 3  # 1: the first; 2: adds "scene_features"; 3: compact weights file
COMPACT_SINCE = 3  # the first format version whose weights file is compact
CONFIG_FILE = "config.json"
VOCABULARY_FILE = "vocabulary.json"
SCENE_STATS_FILE = "scene_stats.json"
WEIGHTS_FILE = "model.safetensors"
MODEL_FILES = (CONFIG_FILE, VOCABULARY_FILE, SCENE_STATS_FILE, WEIGHTS_FILE, "calibration.json",
               "out_of_scope.json", "calibration.png")  # what a model folder holds of ours
RANKING_LENGTH = 10  # intents listed in a prediction's ranking [Rasa ranking_length 10]
# torch threads of ``load`` and ``predict``: one command is far too small to gain from more,
# and on a busy machine their spinning costs many times the work (DIET-M on 2 cores at load
# average 10: 0.8 s an answer with torch's default of 2 threads, 0.02-0.05 s with 1)
SINGLE_THREADS = 1
CONFIG_KEYS = ("format", "format_version", "mmintent_version", "model", "intents",
               "scene_features", "features", "model_config", "training")
# The scene features of format version 1, in order (version 1 did not write them down).
V1_SCENE_FEATURES = ("agent_target_m", "agent_receptacle_m", "target_receptacle_m", "bearing_deg")


def _v1_to_v2(config: dict[str, Any]) -> dict[str, Any]:
    """Version 2 names the scene features the model reads; version 1 read these four."""
    return {**config, "format_version": 2, "scene_features": list(V1_SCENE_FEATURES)}


def _v2_to_v3(config: dict[str, Any]) -> dict[str, Any]:
    """Version 3 changes the weights file only (compact); config.json holds the same."""
    return {**config, "format_version": 3}


# MIGRATIONS[v] turns the config.json content of version v - 1 into that of version v.
MIGRATIONS: dict[int, Callable[[dict[str, Any]], dict[str, Any]]] = {2: _v1_to_v2,
                                                                     3: _v2_to_v3}


@dataclass(frozen=True)
class Prediction:
    """The answer for one command in its scene: what to do, and the intents behind it."""

    intent: str  # e.g. "RotateAgent+PickUpObject"; nlu_fallback, out_of_scope or stop
    # when the decision is ask, refuse or stop
    confidence: float  # in [0, 1]: calibrated; for refuse the out-of-scope score
    ranking: list[tuple[str, float]]  # (intent, calibrated confidence), best first, top 10
    decision: str = ACT  # act | ask | refuse | stop (mmintent.scope.decisions)
    reason: str = ""  # why not act ('' for act)
    out_of_scope_score: float | None = None  # the detector's score; None without one

    @property
    def top_intent(self) -> str:
        """The best of the 16 intents, whatever the decision."""
        return self.ranking[0][0]


class IntentClassifier:
    """A trained model with its featurizer and scene statistics.

    ``IntentClassifier.load(model_dir).predict(text, features)`` -> ``Prediction``.
    """

    def __init__(self, name: str, config: dict[str, Any], featurizer: TextFeaturizer,
                 scaler: SceneScaler, model: torch.nn.Module,
                 calibration: Calibration | None = None,
                 detector: OutOfScopeDetector | None = None) -> None:
        self.name = name
        self.calibration = calibration or Calibration()
        self.detector = detector
        self.config = config
        self.featurizer = featurizer
        self.scaler = scaler
        self.model = model.eval()
        self.uses_scene = get_model(name).uses_scene
        self.intents: tuple[str, ...] = tuple(config["intents"])

    # -- prediction ----------------------------------------------------------------------------
    def encode(self, texts: Sequence[str], features: np.ndarray,
               labels: np.ndarray | None = None) -> EncodedRows:
        """Rows -> model input (the same path for training, evaluation and prediction)."""
        try:
            return encode_rows(self.featurizer, self.scaler, texts, features, labels)
        except ValueError as error:
            raise DataError(str(error)) from None

    def scores(self, rows: EncodedRows, batch_size: int = 512) -> np.ndarray:
        """(N, K) raw intent scores (before temperature and softmax), in batches of similar
        length."""
        order = np.argsort(rows.row_lengths(), kind="stable")
        result = np.empty((len(rows), len(self.intents)), dtype=np.float32)
        was_training = self.model.training
        self.model.eval()
        with torch.inference_mode():
            for start in range(0, len(order), batch_size):
                chunk = order[start:start + batch_size]
                scores, _ = self.model(collate(rows, chunk))
                result[chunk] = scores.numpy()
        self.model.train(was_training)
        return result

    def probabilities(self, rows: EncodedRows, batch_size: int = 512) -> np.ndarray:
        """(N, K) calibrated confidences of every intent for every row."""
        return self.calibration.probabilities(self.scores(rows, batch_size)).astype(np.float32)

    def out_of_scope_scores(self, texts: Sequence[str], rows: EncodedRows) -> np.ndarray | None:
        """(N,) the detector's score of each of ``texts`` (rows = their encoding), or None
        without a detector."""
        if self.detector is None:
            return None
        unique = list(dict.fromkeys(texts))  # the order of rows.texts (encode_rows)
        dense = None
        if self.detector.dense_dim:
            dense = np.stack([_mean_dense(features) for features in rows.texts])
        return self.detector.score(unique, dense)[rows.text_index]

    def predict_batch(self, texts: Sequence[str], features: np.ndarray,
                      ask_threshold: float | None = None,
                      refuse_threshold: float | None = None) -> list[Prediction]:
        """Predictions for ``texts`` (N,) in scenes ``features`` (N, SCENE_DIM); thresholds
        given here replace the folder's for these texts."""
        thresholds = self.calibration.thresholds.with_overrides(ask_threshold, refuse_threshold)
        rows = self.encode(_check_texts(texts), _check_features(features, len(texts)))
        oos = self.out_of_scope_scores(texts, rows)
        return [self._prediction(text, p, None if oos is None else float(oos[i]), thresholds)
                for i, (text, p) in enumerate(zip(texts, self.probabilities(rows)))]

    def predict(self, text: str, features: Sequence[float], ask_threshold: float | None = None,
                refuse_threshold: float | None = None) -> Prediction:
        """The prediction for one command ``text`` in the scene ``features`` (SCENE_DIM
        values), with SINGLE_THREADS torch threads (the process's setting is restored after)."""
        thresholds = self.calibration.thresholds.with_overrides(ask_threshold, refuse_threshold)
        rows = self.encode(_check_texts([text]), _check_features([features], 1))
        with torch.inference_mode(), torch_threads(SINGLE_THREADS):
            scores, _ = self.model(collate(rows))
            oos = self.out_of_scope_scores([text], rows)
        probabilities = self.calibration.probabilities(scores.numpy())[0]
        return self._prediction(text, probabilities, None if oos is None else float(oos[0]),
                                thresholds)

    def _prediction(self, text: str, probabilities: np.ndarray, oos: float | None,
                    thresholds: Thresholds) -> Prediction:
        if not np.isfinite(probabilities).all():  # never a NaN confidence, whatever the input
            raise DataError(f"{text[:40]!r}: the model's confidences are not finite numbers "
                            "for this input (scene features far outside the trained range)")
        top = np.argsort(-probabilities, kind="stable")[:RANKING_LENGTH]
        ranking = [(self.intents[i], float(probabilities[i])) for i in top]
        decision = decide(text, ranking[0][0], ranking[0][1],
                          ranking[1] if len(ranking) > 1 else None, oos, thresholds)
        return Prediction(decision.intent, decision.confidence, ranking, decision.decision,
                          decision.reason, oos)

    # -- the model folder ----------------------------------------------------------------------
    def save(self, model_dir: str | Path) -> None:
        """Write the model folder, the weights in the compact layout: built under a
        temporary sibling name, then renamed into place, so a folder at its name is always
        complete (a kill while saving leaves the old folder, or none, never new settings
        beside old weights). An existing folder is replaced; files in it that are not the
        model's are kept."""
        from safetensors.torch import save_file

        final = Path(model_dir)
        folder = partial_folder(final)
        try:
            _write_json(folder / CONFIG_FILE, self.config)
            _write_json(folder / VOCABULARY_FILE, self.featurizer.state())
            _write_json(folder / SCENE_STATS_FILE, self.scaler.state())
            tensors, metadata = compact_tensors(self.model.state_dict(),
                                                masked_weights(self.model))
            save_file(tensors, str(folder / WEIGHTS_FILE), metadata=metadata)
            if self.calibration.details is not None:
                self.calibration.save(folder)
            if self.detector is not None:
                self.detector.save(folder)
            replace_folder(folder, final, owned=MODEL_FILES)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise

    @classmethod
    def load(cls, model_dir: str | Path | None = None) -> IntentClassifier:
        """Load a model folder written by ``save`` (None: the model bundled with the package,
        ``mmintent.bundled``); ModelError if it is missing or damaged. The spaCy pipeline of
        dense features loads here too, so that the first answer does not wait for it."""
        from mmintent.bundled import BUNDLED_DIR

        folder = BUNDLED_DIR if model_dir is None else Path(model_dir)
        if not folder.is_dir():
            raise ModelError(f"{folder}: no such model folder (train one with 'mmintent train')")
        stored = _read_json(folder / CONFIG_FILE)
        config = migrate_config(stored, str(folder / CONFIG_FILE))
        name = check_config(config, str(folder / CONFIG_FILE))
        featurizer = TextFeaturizer.from_state(_read_json(folder / VOCABULARY_FILE),
                                               str(folder / VOCABULARY_FILE))
        if featurizer.config != FeatureConfig(**config["features"]):
            raise ModelError(f"{folder / VOCABULARY_FILE}: its feature settings differ from "
                             f"those in {CONFIG_FILE}")
        scaler = SceneScaler.from_state(_read_json(folder / SCENE_STATS_FILE),
                                        str(folder / SCENE_STATS_FILE))
        _check_vocabulary(config["model_config"], featurizer, folder)
        featurizer.load_dense()  # a missing spaCy package fails here, not per request
        layout = COMPACT if stored["format_version"] >= COMPACT_SINCE else DENSE
        with torch_threads(SINGLE_THREADS):
            model = build_model(name, config["model_config"])
            _load_weights(model, folder / WEIGHTS_FILE, featurizer, layout)
        featurizer.load_dense()
        detector = OutOfScopeDetector.load(folder)
        if detector is not None and detector.dense_dim not in (0, featurizer.dense_dim):
            raise ModelError(f"{folder}: the out-of-scope detector reads {detector.dense_dim}-d "
                             f"dense vectors, the model's features are {featurizer.dense_dim}-d")
        return cls(name, config, featurizer, scaler, model, Calibration.load(folder), detector)


@contextmanager
def torch_threads(count: int) -> Iterator[None]:
    """Run the block with ``count`` torch intra-op threads, then restore the setting."""
    previous = torch.get_num_threads()
    if previous == count:
        yield
        return
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def build_model(name: str, model_config: dict[str, Any]) -> torch.nn.Module:
    """The untrained module of model ``name`` with settings ``model_config``."""
    return get_model(name).build(model_config)


def resolved_config(name: str, features: FeatureConfig, model_config: Any,
                    training: dict[str, Any]) -> dict[str, Any]:
    """The JSON-ready ``config.json`` content of a model."""
    from dataclasses import asdict

    return {"format": FORMAT, "format_version": FORMAT_VERSION, "mmintent_version": __version__,
            "model": name, "intents": list(INTENTS), "scene_features": list(FEATURE_NAMES),
            "features": asdict(features), "model_config": asdict(model_config),
            "training": training}


def migrate_config(config: Any, source: str) -> Any:
    """``config.json`` content of any readable format version brought up to
    ``FORMAT_VERSION``; ModelError for a folder of a newer version (or no version)."""
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        return config  # check_config says what is wrong
    version = config.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ModelError(f"{source}: format_version {version!r} is not a format version "
                         f"(expected a whole number from 1 to {FORMAT_VERSION})")
    if version > FORMAT_VERSION:
        raise ModelError(
            f"{source}: written by a newer mmintent (model folder format version {version}, "
            f"from mmintent {config.get('mmintent_version', '?')}); this mmintent "
            f"{__version__} reads format versions 1 to {FORMAT_VERSION}: upgrade mmintent to "
            f"load it")
    for step in range(version + 1, FORMAT_VERSION + 1):
        config = MIGRATIONS[step](config)
    return config


def check_config(config: Any, source: str) -> str:
    """Validate ``config.json`` content; returns the model's name or raises ModelError."""
    if not isinstance(config, dict):
        raise ModelError(f"{source}: expected a JSON object")
    if config.get("format") != FORMAT:
        raise ModelError(f"{source}: not an mmintent model (format {config.get('format')!r}, "
                         f"expected {FORMAT!r})")
    if config.get("format_version") != FORMAT_VERSION:
        raise ModelError(f"{source}: format_version {config.get('format_version')!r} is not "
                         f"supported (expected {FORMAT_VERSION})")
    _check_keys(config, CONFIG_KEYS, source, "")
    name = config["model"]
    if name not in MODELS:
        raise ModelError(f"{source}: unknown model {name!r}: expected one of "
                         f"{', '.join(MODELS)}")
    if list(config["intents"]) != list(INTENTS):
        raise ModelError(f"{source}: 'intents' differ from the 16 intents of this version")
    if config["scene_features"] != list(FEATURE_NAMES):
        raise ModelError(f"{source}: the model reads the scene features "
                         f"{config['scene_features']!r}; this version computes "
                         f"{list(FEATURE_NAMES)!r}")
    _check_keys(config["features"], [f.name for f in fields(FeatureConfig)], source,
                "features.", optional=ADDED_FEATURE_SETTINGS)
    _check_keys(config["model_config"], [f.name for f in fields(MODELS[name].config_class)],
                source, "model_config.")
    check_section(config["features"], FeatureConfig, source, "features.")
    check_section(config["model_config"], MODELS[name].config_class, source, "model_config.")
    if config["model_config"]["num_intents"] != len(INTENTS):
        raise ModelError(f"{source}: model_config.num_intents is "
                         f"{config['model_config']['num_intents']}, expected {len(INTENTS)}")

    for key, value in MODELS[name].fixed.items():
        if config["model_config"][key] != value:
            raise ModelError(f"{source}: model {name!r} needs model_config.{key} = "
                             f"{json.dumps(value)}, not {json.dumps(config['model_config'][key])}")
    if not isinstance(config["training"], dict):
        raise ModelError(f"{source}: 'training' must be a JSON object")
    return name


def _check_keys(section: Any, expected: Sequence[str], source: str, prefix: str,
                optional: Sequence[str] = ()) -> None:
    """``section`` must hold exactly ``expected`` (those in ``optional`` may be missing: they
    were added later and default to the behaviour from before)."""
    if not isinstance(section, dict):
        raise ModelError(f"{source}: '{prefix.rstrip('.')}' must be a JSON object")
    missing = [k for k in expected if k not in section and k not in optional]
    unknown = [k for k in section if k not in expected]
    if missing:
        raise ModelError(f"{source}: missing key(s) {', '.join(prefix + k for k in missing)}")
    if unknown:
        raise ModelError(f"{source}: unknown key(s) {', '.join(prefix + k for k in unknown)}")


def _load_weights(model: torch.nn.Module, path: Path, featurizer: TextFeaturizer,
                  layout: str) -> None:
    from safetensors import SafetensorError, safe_open

    if not path.is_file():
        raise ModelError(f"{path}: missing (expected the weights of the model)")
    try:
        with safe_open(str(path), framework="pt") as file:
            metadata = file.metadata()
            stored = {key: file.get_tensor(key) for key in file.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as error:
        raise ModelError(f"{path}: not a readable safetensors file ({error})") from None
    tensors, found = dense_tensors(stored, metadata, path)
    if found != layout:
        raise ModelError(f"{path}: weights in the {found} layout, but config.json's format "
                         f"version implies the {layout} layout")
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unknown = sorted(set(tensors) - set(expected))
    if missing or unknown:
        raise ModelError(f"{path}: weights do not match config.json (missing: "
                         f"{', '.join(missing) or '-'}; unexpected: {', '.join(unknown) or '-'})")
    for key, tensor in tensors.items():
        if tensor.shape != expected[key].shape or tensor.dtype != expected[key].dtype:
            raise ModelError(f"{path}: tensor {key!r} has shape {tuple(tensor.shape)} "
                             f"{tensor.dtype}, config.json implies {tuple(expected[key].shape)} "
                             f"{expected[key].dtype}")
        if not torch.isfinite(tensor).all():
            raise ModelError(f"{path}: tensor {key!r} contains NaN or infinite values")
    for key, tensor in tensors.items():
        if key.endswith("mask") and not ((tensor == 0) | (tensor == 1)).all():
            raise ModelError(f"{path}: tensor {key!r} is a connection mask but holds values "
                             "other than 0 and 1")
        table = key.removesuffix("mask") + "weight"
        if key.endswith("mask") and table in tensors and tensors[table].shape == tensor.shape \
                and bool((tensors[table][tensor == 0] != 0).any()):
            raise ModelError(f"{path}: tensor {table!r} has weights where its mask "
                             f"{key!r} has no connection")
    model.load_state_dict(tensors, strict=True)


def _check_vocabulary(model_config: dict[str, Any], featurizer: TextFeaturizer,
                      folder: Path) -> None:
    """The vocabulary's sizes must be those the weights were built for (config.json)."""
    for key, size in (("num_features", featurizer.num_features),
                      ("dense_dim", featurizer.dense_dim)):
        if key in model_config and model_config[key] != size:
            raise ModelError(f"{folder / VOCABULARY_FILE}: gives {key} {size} but "
                             f"{CONFIG_FILE} says model_config.{key} {model_config[key]}")


def _mean_dense(features: Any) -> np.ndarray:
    """The mean of a text's dense token vectors (zeros for a text without tokens)."""
    if features.dense is None or len(features.dense) == 0:
        width = 0 if features.dense is None else features.dense.shape[1]
        return np.zeros(width, dtype=np.float32)
    return features.dense.mean(axis=0)


def _read_json(path: Path) -> Any:
    if not path.exists() and not path.is_symlink():  # a FIFO or device is read_json's to refuse
        raise ModelError(f"{path}: missing (expected a model folder written by mmintent train)")
    return read_json(path, error=ModelError)


def _write_json(path: Path, content: Any) -> None:
    path.write_text(json.dumps(content, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


def _check_texts(texts: Sequence[str]) -> Sequence[str]:
    for i, text in enumerate(texts):
        if not isinstance(text, str):
            raise DataError(f"text {i}: expected a string, got {type(text).__name__}")
    return texts


def _check_features(features: Any, count: int) -> np.ndarray:
    array = check_feature_matrix(features, "scene features")
    if len(array) != count:
        raise DataError(f"scene features: {len(array)} rows for {count} texts")
    return array
