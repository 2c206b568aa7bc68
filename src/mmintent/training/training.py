"""Training: the model-agnostic training loop, and ``train`` behind ``mmintent train``.

The ``Trainer`` knows only that a model maps a ``Batch`` (and targets) to (scores, loss): it
runs epochs of batches, evaluates validation accuracy after each, keeps the best state and stops
early when validation accuracy has not improved for ``patience`` epochs. Batches
(``mmintent.training.batching``) follow Rasa: the batch size grows linearly from
``batch_size_start`` to ``batch_size_end`` over the epochs; "balanced" batches mix all
intents in every batch, "texts" batches hold whole texts with all their rows.
"""

from __future__ import annotations

import hashlib
import random
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mmintent.core.errors import DataError, ModelError
from mmintent.core.intents import INTENTS
from mmintent.core.jsonfiles import read_json
from mmintent.data.rows import LabelledRows, read_labelled_rows
from mmintent.models.base import IntentModel
from mmintent.models.classifier import IntentClassifier
from mmintent.models.folder import resolved_config
from mmintent.models.features import FeatureConfig, SceneScaler, TextFeaturizer
from mmintent.models.inputs import EncodedRows, collate, encode_rows
from mmintent.models.registry import PAPER_PRESET, PRESET_NAMES, get_model
from mmintent.core.outputs import check_out_dir
from mmintent.models.settings import check_section
from mmintent.training.batching import epoch_learning_rate, linear_batch_size, make_batches
from mmintent.training.config import ADDED_TRAIN_SETTINGS, TrainConfig


def train_defaults(model: str) -> TrainConfig:
    """The training settings ``model`` trains with unless told otherwise (its registry
    entry's over TrainConfig's defaults); ModelError if the entry names unknown settings."""
    spec = get_model(model)
    unknown = sorted(set(spec.training) - {f.name for f in fields(TrainConfig)})
    if unknown:
        raise ModelError(f"model {model!r}: training names unknown setting(s) "
                         f"{', '.join(unknown)} of TrainConfig")
    return replace(TrainConfig(), **spec.training)


PAPER = PAPER_PRESET  # the paper's settings: what ``mmintent reproduce`` trains


def feature_defaults(model: str) -> FeatureConfig:
    """The feature settings ``model`` trains with unless told otherwise."""
    return replace(FeatureConfig(), **get_model(model).features)


def preset_settings(model: str, preset: str | None) -> dict[str, dict[str, Any]]:
    """The settings preset ``preset`` gives ``model`` (sections features/model/training, from
    its registry entry); empty for no preset or a model whose defaults are the preset's.
    ModelError for an unknown preset."""
    if preset is None:
        return {}
    if preset not in PRESET_NAMES:
        raise ModelError(f"unknown preset {preset!r}: expected one of {', '.join(PRESET_NAMES)}")
    return get_model(model).presets.get(preset, {})


def resolved_defaults(model: str, preset: str | None = None
                      ) -> tuple[FeatureConfig, dict[str, Any], TrainConfig]:
    """The feature settings, model-setting updates and training settings of ``model`` under
    ``preset`` (None: the defaults), before any settings file."""
    spec = get_model(model)
    settings = preset_settings(model, preset)
    features = _updated(feature_defaults(model), settings.get("features", {}),
                        f"preset {preset}: features")
    model_updates = {**spec.defaults, **settings.get("model", {})}
    training = _updated(train_defaults(model), settings.get("training", {}),
                        f"preset {preset}: training")
    return features, model_updates, training


@dataclass
class TrainResult:
    """What ``train`` did."""

    model_dir: Path
    model: str
    seed: int
    epochs_run: int
    best_epoch: int  # 1-based; 0 when the model has no epochs (majority)
    best_valid_accuracy: float
    train_seconds: float
    seconds_to_best: float
    history: list[dict[str, float]] = field(default_factory=list)  # epoch, loss, valid_accuracy, seconds

    def summary(self) -> str:
        lines = [f"model {self.model} (seed {self.seed}) saved to {self.model_dir}",
                 f"best valid accuracy {self.best_valid_accuracy:.4f} at epoch {self.best_epoch} "
                 f"of {self.epochs_run}; {self.train_seconds:.1f} s in all, "
                 f"{self.seconds_to_best:.1f} s to the best epoch"]
        for entry in self.history:
            lines.append(f"  epoch {int(entry['epoch']):3d}  loss {entry['loss']:.4f}  "
                         f"valid accuracy {entry['valid_accuracy']:.4f}  {entry['seconds']:.1f} s")
        return "\n".join(lines)


class Trainer:
    """Epochs of batches, validation accuracy after each epoch, the best state kept."""

    def __init__(self, config: TrainConfig, seed: int, progress: bool = True) -> None:
        self.config = config
        self.seed = seed
        self.progress = progress

    def fit(self, model: IntentModel, train_rows: EncodedRows, valid_rows: EncodedRows
            ) -> tuple[list[dict[str, float]], int, float, float]:
        """Train ``model`` in place; it ends holding the best state.

        Returns (history, best_epoch, best_valid_accuracy, seconds_to_best).
        """
        from tqdm.auto import tqdm

        config, rng = self.config, np.random.default_rng(self.seed)
        optimizer = model.configure_optimizer(config.optimizer, config.learning_rate)
        labels = torch.from_numpy(train_rows.labels)
        history: list[dict[str, float]] = []
        best_accuracy, best_epoch, best_state, seconds_to_best = -1.0, 0, None, 0.0
        start = time.perf_counter()
        for epoch in range(config.epochs):
            for group in optimizer.param_groups:
                group["lr"] = epoch_learning_rate(epoch, config)
            batch_size = linear_batch_size(epoch, config)
            batches = make_batches(train_rows, batch_size, config, rng)
            model.train()
            total_loss, seen = 0.0, 0
            bar = tqdm(batches, desc=f"epoch {epoch + 1}/{config.epochs}", unit="batch",
                       disable=not self.progress, leave=False, dynamic_ncols=True)
            for step, rows in enumerate(bar):
                _, loss = model(collate(train_rows, rows), labels[rows])
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                total_loss += float(loss.detach()) * len(rows)
                seen += len(rows)
                if step % 10 == 0:
                    bar.set_postfix(loss=f"{total_loss / seen:.4f}",
                                    valid_acc=f"{max(best_accuracy, 0):.4f}")
            bar.close()
            accuracy = accuracy_of(model, valid_rows, config.eval_batch_size)
            elapsed = time.perf_counter() - start
            history.append({"epoch": epoch + 1, "loss": total_loss / max(seen, 1),
                            "valid_accuracy": accuracy, "seconds": elapsed})
            if self.progress:
                tqdm.write(f"epoch {epoch + 1}/{config.epochs}: loss {total_loss / max(seen, 1):.4f}"
                           f"  valid accuracy {accuracy:.4f}  ({elapsed:.0f} s)")
            if accuracy > best_accuracy:
                best_accuracy, best_epoch, seconds_to_best = accuracy, epoch + 1, elapsed
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            elif epoch + 1 - best_epoch >= config.patience:
                break
        if best_state is not None:
            model.load_state_dict(best_state)
        model.eval()
        return history, best_epoch, max(best_accuracy, 0.0), seconds_to_best


def accuracy_of(model: torch.nn.Module, rows: EncodedRows, batch_size: int) -> float:
    """Share of ``rows`` whose top-scoring intent is their label."""
    order = np.argsort(rows.row_lengths(), kind="stable")
    correct = 0
    model.eval()
    with torch.inference_mode():
        for start in range(0, len(order), batch_size):
            chunk = order[start:start + batch_size]
            scores, _ = model(collate(rows, chunk))
            correct += int((scores.argmax(dim=1).numpy() == rows.labels[chunk]).sum())
    return correct / max(len(rows), 1)


# -- train: data in, model folder out ---------------------------------------------------------
def train(model: str, data_dir: Path, out_dir: Path, seed: int = 0, epochs: int | None = None,
          config_file: Path | None = None, progress: bool = True,
          overrides: dict | None = None, preset: str | None = None,
          force: bool = False) -> TrainResult:
    """Train model ``model`` on ``data_dir``/{train,valid}.parquet and save it to ``out_dir``.

    Settings: the model's defaults, or those of ``preset`` (e.g. "paper"), then
    ``config_file`` (JSON with optional sections "features", "model", "training"), then
    ``overrides`` (same shape), then ``epochs``.
    ``out_dir`` must be new or empty unless ``force`` (a trained model is never replaced by
    accident); that is checked before anything is read.
    """
    check_out_dir(Path(out_dir), (), "train", force)
    spec = get_model(model)
    features_config, model_updates, train_config = resolved_defaults(model, preset)
    sources = [(str(config_file), _read_settings(config_file))] if config_file else []
    sources.append(("overrides", overrides or {}))
    for source, settings in sources:
        features_config = _updated(features_config, settings.get("features", {}),
                                   f"{source}: features")
        model_updates.update(settings.get("model", {}))
        train_config = _updated(train_config, settings.get("training", {}), f"{source}: training")
    if epochs is not None:
        train_config = replace(train_config, epochs=epochs)
    _check_train_config(train_config)
    if train_config.epochs == 0 and train_defaults(model).epochs > 0:
        raise ModelError(f"epochs 0: model {model!r} learns in epochs and needs at least 1 "
                         "(only majority trains without epochs)")
    check_section(model_updates, spec.config_class, "model settings", "model.")

    _seed_everything(seed)
    train_data, valid_data = _read_split(Path(data_dir), "train"), _read_split(Path(data_dir), "valid")
    featurizer = TextFeaturizer(features_config).fit(train_data.texts)
    scaler = SceneScaler().fit(train_data.features)
    train_texts, train_features, augmented, short_texts = _augmented(
        train_data, Path(data_dir), train_config, seed)
    for key, value in spec.fixed.items():
        if model_updates[key] != value:
            raise ModelError(f"model.{key}: model {model!r} needs {key} = {value}")
    model_updates.update(num_intents=len(INTENTS))
    model_updates.update(spec.module_class.data_settings(
        featurizer.num_features, featurizer.dense_dim, seed, model_updates))
    model_config = _updated(spec.config_class(), model_updates, "model")
    module = spec.module_class(model_config)

    roles = list(getattr(model_config, "entity_roles", None) or [])
    train_entities = None
    train_path = Path(data_dir) / "train.parquet"
    if roles or train_config.augment_unnamed_receptacle > 0:
        train_entities, labelled = _entity_labels(train_path, train_data.texts, train_texts,
                                                  short_texts)
        if roles:
            augmented["entity_labelled_texts"] = labelled
    if train_config.augment_unnamed_receptacle > 0:
        from mmintent.training.unnamed_objects import place_unnamed_receptacles

        train_features, moved = place_unnamed_receptacles(
            train_path, train_entities, train_features, train_config.augment_unnamed_receptacle,
            seed)
        augmented["unnamed_receptacle_rows"] = moved
    train_rows = encode_rows(featurizer, scaler, train_texts, train_features,
                             _labels(train_data.intents), train_entities, roles)
    valid_rows = encode_rows(featurizer, scaler, valid_data.texts, valid_data.features,
                             _labels(valid_data.intents))
    threads = torch.get_num_threads()
    torch.set_num_threads(train_config.threads or threads)
    start = time.perf_counter()
    try:
        if spec.fitted_by_counting:
            module.fit(torch.from_numpy(train_rows.labels))
            accuracy = accuracy_of(module, valid_rows, train_config.eval_batch_size)
            history, best_epoch, seconds_to_best = [], 0, time.perf_counter() - start
        else:
            trainer = Trainer(train_config, seed, progress)
            history, best_epoch, accuracy, seconds_to_best = trainer.fit(module, train_rows,
                                                                         valid_rows)
    finally:
        torch.set_num_threads(threads)
    train_seconds = time.perf_counter() - start
    training = {**asdict(train_config), "seed": seed, "best_epoch": best_epoch,
                "best_valid_accuracy": accuracy, "preset": preset, **augmented}
    config = resolved_config(model, features_config, model_config, training)
    IntentClassifier(model, config, featurizer, scaler, module).save(out_dir)
    return TrainResult(Path(out_dir), model, seed, len(history), best_epoch, accuracy,
                       train_seconds, seconds_to_best, history)


def _augmented(train_data, data_dir: Path, config: TrainConfig, seed: int
               ) -> tuple[list[str], np.ndarray, dict[str, int]]:
    """The train texts and features after ``config``'s augmentation, and what it changed
    (for config.json); the rows as they are when it is off."""
    if not any(getattr(config, key) for key in ADDED_TRAIN_SETTINGS):
        return train_data.texts, train_data.features, {}, frozenset()
    from mmintent.data.perturbations import SceneRows
    from mmintent.training.augmentation import augment_rows

    import pandas as pd

    from mmintent.training.augmentation import RowContext, object_words

    path = data_dir / "train.parquet"
    frame = pd.read_parquet(path).reset_index(drop=True)
    scenes = SceneRows.from_frame(frame, str(path)) if config.augment_scene_share > 0 else None
    contexts = None
    if config.augment_short > 0:
        missing = [c for c in ("command", "target_type", "receptacle_type")
                   if c not in frame.columns]
        if missing:
            raise DataError(f"{path}: short spoken forms (training.augment_short) need the "
                            f"column(s) {', '.join(missing)}")
        contexts = [RowContext(c, object_words(t), object_words(r)) for c, t, r in
                    zip(frame["command"], frame["target_type"], frame["receptacle_type"])]
    heard, heard_sha256 = None, None
    if config.augment_heard > 0:
        from mmintent.speech.heard import HEARD_FILE, read_heard

        heard_path = data_dir / HEARD_FILE
        heard = read_heard(heard_path)
        heard_sha256 = hashlib.sha256(heard_path.read_bytes()).hexdigest()
    result = augment_rows(train_data.texts, train_data.features, scenes, config, seed,
                          contexts, heard)
    record = {"augmented_texts": result.texts_changed,
              "augmented_scene_rows": result.rows_jittered}
    if heard is not None:
        record |= {"heard_texts": result.texts_heard, "heard_file_sha256": heard_sha256}
    return result.texts, result.features, record, result.short_texts


def _entity_labels(path: Path, original: list[str], texts: list[str], short_texts: frozenset[str]
                   ) -> tuple[list[list[dict[str, Any]] | None], int]:
    """Each train row's entity spans in its (possibly augmented) text, None where they cannot
    be told (``mmintent.training.entity_labels``), and how many unique texts have them."""
    import pandas as pd

    from mmintent.training.entity_labels import project_entities

    columns = ("entities", "target_type", "receptacle_type", "origin_type")
    try:
        frame = pd.read_parquet(path, columns=list(columns))
    except (KeyError, ValueError) as error:
        raise DataError(f"{path}: the entity head (model.entity_roles) needs the columns "
                        f"{', '.join(columns)} ({error}); prepare the data again with "
                        "'mmintent prepare', or train without it: "
                        '{"model": {"entity_roles": []}}') from None
    if len(frame) != len(texts):
        raise DataError(f"{path}: {len(frame)} rows, but {len(texts)} were read for training")
    labels: list[list[dict[str, Any]] | None] = []
    projected: dict[tuple, list[dict[str, Any]] | None] = {}
    for i, (before, after) in enumerate(zip(original, texts)):
        raw = frame["entities"].iat[i]
        if raw is None:
            labels.append(None)
            continue
        entities = [dict(entity) for entity in raw]
        if after == before:
            labels.append(entities)
            continue
        roles = {"target": frame["target_type"].iat[i],
                 "receptacle": frame["receptacle_type"].iat[i],
                 "origin": frame["origin_type"].iat[i]}
        key = (before, after, tuple(roles.values()))
        if key not in projected:
            projected[key] = project_entities(before, entities, after, roles,
                                              short=after in short_texts)
        labels.append(projected[key])
    known = {text for text, label in zip(texts, labels) if label is not None}
    return labels, len(known)


def _check_augmentation(config: TrainConfig) -> None:
    for key in ("augment_text_share", "augment_paraphrase", "augment_short",
                "augment_word_errors", "augment_scene_share", "augment_unnamed_receptacle",
                "augment_heard"):
        if not 0.0 <= getattr(config, key) <= 1.0:
            raise ModelError(f"training.{key}: must be in [0, 1], got {getattr(config, key)!r}")
    for key in ("augment_position_m", "augment_heading_deg"):
        if getattr(config, key) < 0:
            raise ModelError(f"training.{key}: must be >= 0, got {getattr(config, key)!r}")


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _read_settings(path: Path) -> dict[str, Any]:
    settings = read_json(path, what="settings file", error=ModelError)
    if not isinstance(settings, dict):
        raise ModelError(f"{path}: expected a JSON object with sections features/model/training")
    unknown = [k for k in settings if k not in ("features", "model", "training")]
    if unknown:
        raise ModelError(f"{path}: unknown section(s) {', '.join(unknown)} "
                         "(expected features, model, training)")
    return settings


def _updated(settings: Any, updates: dict[str, Any], source: str) -> Any:
    """``settings`` (a dataclass) with ``updates``; ModelError for unknown keys or wrong types."""
    if not isinstance(updates, dict):
        raise ModelError(f"{source}: expected a JSON object")
    known = {f.name: getattr(settings, f.name) for f in fields(settings)}
    for key, value in updates.items():
        if key not in known:
            raise ModelError(f"{source}: unknown setting {key!r} (known: {', '.join(known)})")
        default = known[key]
        ok = _same_kind(default, value)
        if not ok:
            raise ModelError(f"{source}: setting {key!r} must be {type(default).__name__}, "
                             f"got {value!r}")
    updated = replace(settings, **updates)
    check_section(asdict(updated), type(settings), source, "")  # types, ranges, sizes
    return updated


def _same_kind(default: Any, value: Any) -> bool:
    """Whether ``value`` may replace a setting whose default is ``default``."""
    is_number = isinstance(value, int | float) and not isinstance(value, bool)
    if default is None:  # an optional number
        return value is None or is_number
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, float):
        return is_number
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, type(default))


def _check_train_config(config: TrainConfig) -> None:
    if config.epochs < 0 or config.patience < 0:
        raise ModelError("training: epochs and patience must be >= 0")
    if config.batch_strategy not in ("balanced", "shuffled", "texts"):
        raise ModelError(f"training.batch_strategy: {config.batch_strategy!r} is not "
                         "'balanced', 'shuffled' or 'texts'")
    if min(config.batch_size_start, config.batch_size_end, config.eval_batch_size) < 1:
        raise ModelError("training: batch sizes must be >= 1")
    _check_augmentation(config)


def _read_split(data_dir: Path, split: str) -> LabelledRows:
    """The rows of ``data_dir/<split>.parquet``, validated by the same reader as evaluation
    (DataError naming the file, column and row at fault)."""
    path = data_dir / f"{split}.parquet"
    if not path.is_file():
        raise DataError(f"{path}: missing (run 'mmintent prepare' to build the dataset)")
    return read_labelled_rows(path)


def _labels(intents: list[str]) -> np.ndarray:
    """Intent names (all validated) as indices into INTENTS, (N,) int64."""
    index = {name: i for i, name in enumerate(INTENTS)}
    return np.fromiter((index[name] for name in intents), dtype=np.int64, count=len(intents))
