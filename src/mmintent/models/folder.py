"""The model folder on disk: its files, its format versions and their migrations, and the
checks that refuse a damaged or foreign folder (``mmintent.models.classifier`` saves and
loads through these).

A model folder holds
- ``config.json``: format and version, the model's name, the intents, the scene features it
  reads, and the resolved settings (features, model, training);
- ``vocabulary.json``: the word and character n-gram vocabularies;
- ``scene_stats.json``: mean and std of the train scene features;
- ``model.safetensors``: the weights and the fixed connection masks; since format 3 the masked
  weights as their kept entries and the masks as bits (``mmintent.models.weights``); folders
  of formats 1 and 2 (every table stored dense) load as before and predict the same.
- optionally (``mmintent calibrate``) ``calibration.json`` (temperature, ask and refuse
  thresholds) and ``out_of_scope.json`` with a ``.safetensors`` file for each of its member
  networks (the out-of-scope detector); a folder without them has temperature 1 and no
  thresholds.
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
from collections.abc import Callable, Sequence
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np

from mmintent import __version__
from mmintent.core.errors import ModelError
from mmintent.core.intents import INTENTS
from mmintent.core.jsonfiles import read_json
from mmintent.core.scene_features import FEATURE_NAMES
from mmintent.models.diet_config import ADDED_MODEL_SETTINGS
from mmintent.models.features import ADDED_FEATURE_SETTINGS, FeatureConfig, TextFeaturizer
from mmintent.models.registry import MODELS
from mmintent.models.settings import check_section
from mmintent.models.weights import dense_tensors

FORMAT = "mmintent-model"
FORMAT_VERSION = 3  # 1: the first; 2: adds "scene_features"; 3: compact weights file
COMPACT_SINCE = 3  # the first format version whose weights file is compact
CONFIG_FILE = "config.json"
VOCABULARY_FILE = "vocabulary.json"
SCENE_STATS_FILE = "scene_stats.json"
WEIGHTS_FILE = "model.safetensors"
MODEL_FILES = (CONFIG_FILE, VOCABULARY_FILE, SCENE_STATS_FILE, WEIGHTS_FILE, "calibration.json",
               "out_of_scope.json", "calibration.png")  # what a model folder holds of ours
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


def resolved_config(name: str, features: FeatureConfig, model_config: Any,
                    training: dict[str, Any]) -> dict[str, Any]:
    """The JSON-ready ``config.json`` content of a model."""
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
                source, "model_config.", optional=ADDED_MODEL_SETTINGS)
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


def load_state(path: Path, layout: str, expected: dict[str, tuple[tuple, str]]
               ) -> dict[str, np.ndarray]:
    """The dense state dict of a weights file (NumPy), checked against ``expected`` (key ->
    (shape, dtype name)): the keys, shapes, dtypes, finite values, 0/1 masks and no weight
    where a mask has no connection; ModelError naming the file and the tensor."""
    from safetensors import SafetensorError, safe_open

    if not path.is_file():
        raise ModelError(f"{path}: missing (expected the weights of the model)")
    try:
        with safe_open(str(path), framework="np") as file:
            metadata = file.metadata()
            stored = {key: file.get_tensor(key) for key in file.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as error:
        raise ModelError(f"{path}: not a readable safetensors file ({error})") from None
    tensors, found = dense_tensors(stored, metadata, path)
    if found != layout:
        raise ModelError(f"{path}: weights in the {found} layout, but config.json's format "
                         f"version implies the {layout} layout")
    missing = sorted(set(expected) - set(tensors))
    unknown = sorted(set(tensors) - set(expected))
    if missing or unknown:
        raise ModelError(f"{path}: weights do not match config.json (missing: "
                         f"{', '.join(missing) or '-'}; unexpected: {', '.join(unknown) or '-'})")
    for key, tensor in tensors.items():
        shape, dtype = expected[key]
        if tuple(tensor.shape) != tuple(shape) or tensor.dtype.name != dtype:
            raise ModelError(f"{path}: tensor {key!r} has shape {tuple(tensor.shape)} "
                             f"torch.{tensor.dtype.name}, config.json implies {tuple(shape)} "
                             f"torch.{dtype}")
        if tensor.dtype.kind == "f" and not np.isfinite(tensor).all():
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
    return tensors


def check_vocabulary(model_config: dict[str, Any], featurizer: TextFeaturizer,
                      folder: Path) -> None:
    """The vocabulary's sizes must be those the weights were built for (config.json)."""
    for key, size in (("num_features", featurizer.num_features),
                      ("dense_dim", featurizer.dense_dim)):
        if key in model_config and model_config[key] != size:
            raise ModelError(f"{folder / VOCABULARY_FILE}: gives {key} {size} but "
                             f"{CONFIG_FILE} says model_config.{key} {model_config[key]}")


def read_folder_json(path: Path) -> Any:
    if not path.exists() and not path.is_symlink():  # a FIFO or device is read_json's to refuse
        raise ModelError(f"{path}: missing (expected a model folder written by mmintent train)")
    return read_json(path, error=ModelError)


def write_json(path: Path, content: Any) -> None:
    path.write_text(json.dumps(content, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
