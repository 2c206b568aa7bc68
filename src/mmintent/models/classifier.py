"""A trained intent classifier: prediction, and saving and loading its model folder (the
folder's files, format versions and checks are ``mmintent.models.folder``'s).
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mmintent.core.errors import DataError, ModelError
from mmintent.core.outputs import partial_folder, replace_folder
from mmintent.core.scene_features import SCENE_DIM, check_feature_matrix
from mmintent.models.answer import DIET_MODULE, AnswerPath, answer_path
from mmintent.models.bilou import TagSet, TaggedEntity, entities_from_path
from mmintent.models.feasible import feasible_mask, hands_share, restrict
from mmintent.models.features import FeatureConfig, SceneScaler, TextFeaturizer
from mmintent.models.folder import (
    COMPACT_SINCE, CONFIG_FILE, MODEL_FILES, SCENE_STATS_FILE, VOCABULARY_FILE, WEIGHTS_FILE,
    check_config, check_vocabulary, load_state, migrate_config, read_folder_json, write_json,
)
from mmintent.models.inputs import EncodedRows, collate, encode_rows
from mmintent.models.numpy_diet import expected_shapes
from mmintent.models.registry import get_model
from mmintent.models.weights import COMPACT, DENSE, compact_tensors, masked_weights
from mmintent.scope.decisions import ACT, Calibration, Thresholds, decide
from mmintent.scope.detector import DETECTOR_WEIGHTS, OutOfScopeDetector, stale_member_files

if TYPE_CHECKING:  # torch loads with the first batch: ``predict`` on the answer path needs none
    import torch

RANKING_LENGTH = 10  # intents listed in a prediction's ranking [Rasa ranking_length 10]
# torch threads of ``load`` and ``predict``: one command is far too small to gain from more,
# and on a busy machine their spinning costs many times the work (DIET-M on 2 cores at load
# average 10: 0.8 s an answer with torch's default of 2 threads, 0.02-0.05 s with 1)
SINGLE_THREADS = 1


@dataclass(frozen=True)
class Prediction:
    """The answer for one command in its scene: what to do, and the intents behind it."""

    intent: str  # e.g. "RotateAgent+PickUpObject"; nlu_fallback, out_of_scope or stop
    # when the decision is ask, refuse or stop
    confidence: float  # in [0, 1]: calibrated; for refuse the out-of-scope score
    ranking: list[tuple[str, float]]  # (intent, calibrated confidence), best first, top 10
    # (with feasible_intents, of the intents the scene allows: 4 to 8)
    decision: str = ACT  # act | ask | refuse | stop (mmintent.scope.decisions)
    reason: str = ""  # why not act ('' for act)
    out_of_scope_score: float | None = None  # the detector's score; None without one
    entities: tuple[TaggedEntity, ...] = ()  # what the entity head found (none without one)

    @property
    def top_intent(self) -> str:
        """The best of the 16 intents, whatever the decision."""
        return self.ranking[0][0]


class IntentClassifier:
    """A trained model with its featurizer and scene statistics.

    ``IntentClassifier.load(model_dir).predict(text, features)`` -> ``Prediction``.
    """

    def __init__(self, name: str, config: dict[str, Any], featurizer: TextFeaturizer,
                 scaler: SceneScaler, model: torch.nn.Module | None,
                 calibration: Calibration | None = None,
                 detector: OutOfScopeDetector | None = None,
                 state: dict[str, np.ndarray] | None = None,
                 answer: AnswerPath | None = None) -> None:
        """``model`` the torch module, or None to build it from the dense ``state`` dict when
        first used; ``answer`` what ``predict`` runs without torch (``mmintent.models.answer``;
        None: the torch model)."""
        if model is None and state is None:
            raise ValueError("give the torch model or its state dict")
        self.name = name
        self.calibration = calibration or Calibration()
        self.detector = detector
        self.config = config
        self.featurizer = featurizer
        self.scaler = scaler
        self._model = None if model is None else model.eval()
        self._state = state
        self.answer = answer
        self.uses_scene = get_model(name).uses_scene
        self.intents: tuple[str, ...] = tuple(config["intents"])
        decoding = config["model_config"]
        self.feasible_intents = bool(decoding.get("feasible_intents", False))
        self.perception_error = (float(decoding.get("position_error_m", 0.0)),
                                 float(decoding.get("heading_error_deg", 0.0)))
        roles = config["model_config"].get("entity_roles") or []
        self.tag_set = TagSet(tuple(roles)) if roles else None  # None: no entity head

    @property
    def model(self) -> torch.nn.Module:
        """The torch module (built from the folder's weights at the first use)."""
        if self._model is None:
            self._model = torch_model(self.name, self.config["model_config"], self._state)
        return self._model

    @model.setter
    def model(self, module: torch.nn.Module) -> None:
        self._model = module

    def load_batch_path(self) -> None:
        """Build the torch model and load spaCy now (``predict_batch`` and ``scores`` use
        them; a service calls this at start-up so that its first answer does not wait)."""
        self.model  # noqa: B018 - built on access
        self.featurizer.load_dense()

    def clear_caches(self) -> None:
        """Forget every featurised text and word (of both paths and of the detector)."""
        self.featurizer.clear_caches()
        if self.answer is not None:
            self.answer.featurizer.clear_caches()
        if self.detector is not None:
            self.detector.featurizer.clear_caches()

    # -- prediction ----------------------------------------------------------------------------
    def encode(self, texts: Sequence[str], features: np.ndarray,
               labels: np.ndarray | None = None) -> EncodedRows:
        """Rows -> model input (the same path for training, evaluation and prediction), with
        the intents each row's scene allows where the model chooses among them."""
        try:
            rows = encode_rows(self.featurizer, self.scaler, texts, features, labels)
        except ValueError as error:
            raise DataError(str(error)) from None
        rows.feasible = self.feasible(features)
        return rows

    def feasible(self, features: np.ndarray) -> np.ndarray | None:
        """(N, K) the intents the scenes ``features`` (N, 4) allow, for a model with
        ``feasible_intents`` (``mmintent.models.feasible``); None for the others."""
        if not self.feasible_intents:
            return None
        return feasible_mask(features, self.intents, *self.perception_error)

    def scores(self, rows: EncodedRows, batch_size: int = 512) -> np.ndarray:
        """(N, K) raw intent scores (before temperature and softmax), in batches of similar
        length; for a model with ``feasible_intents``, the scene's infeasible intents at
        ``INFEASIBLE_SCORE``."""
        return restrict(self.scores_and_tags(rows, batch_size, entities=False)[0],
                        rows.feasible)

    def scores_and_hands(self, rows: EncodedRows, features: np.ndarray, batch_size: int = 512
                         ) -> tuple[np.ndarray, np.ndarray | None]:
        """``scores`` of ``rows`` (encoded from scenes ``features``) and, for a model with
        ``feasible_intents``, each row's share of probability on intents that fit the
        agent's hands (``feasible.hands_share``; None for the others)."""
        raw = self.scores_and_tags(rows, batch_size, entities=False)[0]
        hands = self._hands(raw, features)
        return restrict(raw, rows.feasible), None if hands is None else hands[0]

    def _hands(self, raw: np.ndarray, features: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray] | None:
        """(N,) each row's ``hands_share`` of the raw scores and (N,) whether it holds the
        target, for a model with ``feasible_intents`` (None for the others)."""
        if not self.feasible_intents:
            return None
        held = np.asarray(features)[:, 0] == 0.0
        return hands_share(raw, held, self.intents), held

    def scores_and_tags(self, rows: EncodedRows, batch_size: int = 512, entities: bool = True
                        ) -> tuple[np.ndarray, list[tuple[list[int], list[float]]] | None]:
        """The raw intent scores (N, K) of every intent (``restrict`` them to the feasible
        ones) and, with an entity head (and ``entities``), each unique text's best tag path
        and its tokens' confidences, from one pass."""
        import torch

        order = np.argsort(rows.row_lengths(), kind="stable")
        result = np.empty((len(rows), len(self.intents)), dtype=np.float32)
        tagged = entities and self.tag_set is not None
        paths: list = [None] * len(rows.texts) if tagged else None
        was_training = self.model.training
        self.model.eval()
        with torch.inference_mode():
            for start in range(0, len(order), batch_size):
                chunk = order[start:start + batch_size]
                batch = collate(rows, chunk)
                if not tagged:
                    scores, _ = self.model(batch)
                else:
                    scores, emissions = self.model.outputs(batch)
                    decoded = self.model.decode_entities(emissions, batch)
                    for text, path in zip(np.unique(rows.text_index[chunk]), decoded):
                        paths[text] = path
                result[chunk] = scores.numpy()
        self.model.train(was_training)
        return result, paths

    def entities_of(self, text: str, path: tuple[list[int], list[float]] | None
                    ) -> tuple[TaggedEntity, ...]:
        """The mentions a tag path (``scores_and_tags``) finds in ``text``."""
        if path is None or self.tag_set is None:
            return ()
        return tuple(entities_from_path(text, self.featurizer.token_spans(text), path[0],
                                        path[1], self.tag_set))

    def extract_entities(self, texts: Sequence[str]) -> list[tuple[TaggedEntity, ...]]:
        """The mentions the entity head finds in each of ``texts`` (() each without one):
        the words alone decide them, so a room's objects can be grounded before the intent
        is scored in the features they give. On the answer path the encoding is kept for the
        ``predict`` of the same text that follows."""
        if self.tag_set is None:
            return [() for _ in texts]
        _check_texts(texts)
        if self.answer is not None:
            found = []
            with self.answer.one_thread():
                for text in texts:
                    features = self.answer.featurizer.transform_many([text])[0]
                    found.append(self.entities_of(text, self.answer.model.tag_path(features)))
            return found
        rows = self.encode(texts, np.zeros((len(texts), SCENE_DIM)))
        _, paths = self.scores_and_tags(rows)
        return [self.entities_of(text, paths[rows.text_index[i]])
                for i, text in enumerate(texts)]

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
        features = _check_features(features, len(texts))
        rows = self.encode(_check_texts(texts), features)
        oos = self.out_of_scope_scores(texts, rows)
        raw, paths = self.scores_and_tags(rows)
        hands = self._hands(raw, features)
        probabilities = self.calibration.probabilities(
            restrict(raw, rows.feasible)).astype(np.float32)
        return [self._prediction(text, p, None if oos is None else float(oos[i]), thresholds,
                                 self.entities_of(text, None if paths is None
                                                  else paths[rows.text_index[i]]),
                                 None if rows.feasible is None else rows.feasible[i],
                                 _row_hands(hands, i))
                for i, (text, p) in enumerate(zip(texts, probabilities))]

    def predict(self, text: str, features: Sequence[float], ask_threshold: float | None = None,
                refuse_threshold: float | None = None) -> Prediction:
        """The prediction for one command ``text`` in the scene ``features`` (SCENE_DIM
        values): on the answer path (NumPy) where the model has one, else with the torch model
        and SINGLE_THREADS torch threads (the process's setting is restored after)."""
        thresholds = self.calibration.thresholds.with_overrides(ask_threshold, refuse_threshold)
        if self.answer is not None:
            with self.answer.one_thread():
                checked = _check_features([features], 1)
                try:
                    rows = encode_rows(self.answer.featurizer, self.scaler,
                                       _check_texts([text]), checked)
                except ValueError as error:
                    raise DataError(str(error)) from None
                raw, path = self.answer.model.outputs(rows.texts[0], rows.scene[0])
                raw = np.array(raw[None, :])
                rows.feasible = self.feasible(checked)
                hands = self._hands(raw, checked)
                oos = self.out_of_scope_scores([text], rows)
            return self._prediction(
                text, self.calibration.probabilities(restrict(raw, rows.feasible))[0],
                None if oos is None else float(oos[0]), thresholds, self.entities_of(text, path),
                None if rows.feasible is None else rows.feasible[0], _row_hands(hands, 0))
        import torch

        checked = _check_features([features], 1)
        rows = self.encode(_check_texts([text]), checked)
        with torch_threads(SINGLE_THREADS):
            raw, paths = self.scores_and_tags(rows)
            with torch.inference_mode():
                oos = self.out_of_scope_scores([text], rows)
        hands = self._hands(raw, checked)
        probabilities = self.calibration.probabilities(restrict(raw, rows.feasible))[0]
        return self._prediction(text, probabilities, None if oos is None else float(oos[0]),
                                thresholds, self.entities_of(text, paths and paths[0]),
                                None if rows.feasible is None else rows.feasible[0],
                                _row_hands(hands, 0))

    def _prediction(self, text: str, probabilities: np.ndarray, oos: float | None,
                    thresholds: Thresholds, entities: tuple[TaggedEntity, ...] = (),
                    allowed: np.ndarray | None = None,
                    hands: tuple[float, bool] | None = None) -> Prediction:
        """The prediction of one row from its calibrated ``probabilities`` (K,); ``allowed``
        (K,) the intents its scene allows, the only ones ranked (None: all); ``hands`` its
        share of probability on intents that fit the agent's hands and whether it holds the
        target (None: not measured)."""
        if not np.isfinite(probabilities).all():  # never a NaN confidence, whatever the input
            raise DataError(f"{text[:40]!r}: the model's confidences are not finite numbers "
                            "for this input (scene features far outside the trained range)")
        order = np.argsort(-probabilities, kind="stable")
        if allowed is not None:
            order = order[allowed[order]]
        top = order[:RANKING_LENGTH]
        ranking = [(self.intents[i], float(probabilities[i])) for i in top]
        decision = decide(text, ranking[0][0], ranking[0][1],
                          ranking[1] if len(ranking) > 1 else None, oos, thresholds,
                          hands=None if hands is None else hands[0],
                          held=hands is not None and hands[1])
        return Prediction(decision.intent, decision.confidence, ranking, decision.decision,
                          decision.reason, oos, entities)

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
            write_json(folder / CONFIG_FILE, self.config)
            write_json(folder / VOCABULARY_FILE, self.featurizer.state())
            write_json(folder / SCENE_STATS_FILE, self.scaler.state())
            tensors, metadata = compact_tensors(self.model.state_dict(),
                                                masked_weights(self.model))
            save_file(tensors, str(folder / WEIGHTS_FILE), metadata=metadata)
            if self.calibration.details is not None:
                self.calibration.save(folder)
            if self.detector is not None:
                self.detector.save(folder)
            # the detector's weights are the model's too, every member's of an earlier one
            detector_files = [DETECTOR_WEIGHTS, *(p.name for p in stale_member_files(final, 0))]
            replace_folder(folder, final, owned=(*MODEL_FILES, *detector_files))
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise

    @classmethod
    def load(cls, model_dir: str | Path | None = None) -> IntentClassifier:
        """Load a model folder written by ``save`` (None: the model bundled with the package,
        ``mmintent.bundled``); ModelError if it is missing or damaged. The weights are read
        and checked here; a model with an answer path (``mmintent.models.answer``) answers
        ``predict`` without torch and spaCy, which load with the first batch
        (``load_batch_path``); without one, the torch model and the spaCy pipeline of dense
        features load here, so that the first answer does not wait for them."""
        from mmintent.bundled import BUNDLED_DIR

        folder = BUNDLED_DIR if model_dir is None else Path(model_dir)
        if not folder.is_dir():
            raise ModelError(f"{folder}: no such model folder (train one with 'mmintent train')")
        stored = read_folder_json(folder / CONFIG_FILE)
        config = migrate_config(stored, str(folder / CONFIG_FILE))
        name = check_config(config, str(folder / CONFIG_FILE))
        featurizer = TextFeaturizer.from_state(read_folder_json(folder / VOCABULARY_FILE),
                                               str(folder / VOCABULARY_FILE))
        if featurizer.config != FeatureConfig(**config["features"]):
            raise ModelError(f"{folder / VOCABULARY_FILE}: its feature settings differ from "
                             f"those in {CONFIG_FILE}")
        scaler = SceneScaler.from_state(read_folder_json(folder / SCENE_STATS_FILE),
                                        str(folder / SCENE_STATS_FILE))
        check_vocabulary(config["model_config"], featurizer, folder)
        layout = COMPACT if stored["format_version"] >= COMPACT_SINCE else DENSE
        spec = get_model(name)
        shapes = None
        if spec.module_path == DIET_MODULE:  # the settings imply the state, without torch
            shapes = {key: (shape, "float32")
                      for key, shape in expected_shapes(config["model_config"]).items()}
        state = load_state(folder / WEIGHTS_FILE, layout, shapes or _torch_shapes(name, config))
        answer = answer_path(spec.module_path, config["model_config"], featurizer, state)
        model = None
        if answer is None:
            featurizer.load_dense()  # a missing spaCy package fails here, not per request
            model = torch_model(name, config["model_config"], state)
        detector = OutOfScopeDetector.load(folder)
        if detector is not None and detector.dense_dim not in (0, featurizer.dense_dim):
            raise ModelError(f"{folder}: the out-of-scope detector reads {detector.dense_dim}-d "
                             f"dense vectors, the model's features are {featurizer.dense_dim}-d")
        return cls(name, config, featurizer, scaler, model, Calibration.load(folder), detector,
                   state, answer)


@contextmanager
def torch_threads(count: int) -> Iterator[None]:
    """Run the block with ``count`` torch intra-op threads, then restore the setting."""
    import torch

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


def torch_model(name: str, model_config: dict[str, Any],
                state: dict[str, np.ndarray]) -> torch.nn.Module:
    """The torch module of model ``name`` with the (checked) dense ``state`` dict."""
    import torch

    # never inference tensors, even when first used inside inference_mode: the masked layers
    # cache their formed tables by the tensors' version counters
    with torch_threads(SINGLE_THREADS), torch.inference_mode(False):
        model = build_model(name, model_config)
        model.load_state_dict({key: torch.from_numpy(np.array(value))
                               for key, value in state.items()}, strict=True)
    return model.eval()


def _torch_shapes(name: str, config: dict[str, Any]) -> dict[str, tuple[tuple, str]]:
    """The state dict's shapes and dtypes, from the torch module the settings build."""
    with torch_threads(SINGLE_THREADS):
        expected = build_model(name, config["model_config"]).state_dict()
    return {key: (tuple(value.shape), str(value.dtype).removeprefix("torch."))
            for key, value in expected.items()}


def _row_hands(hands: tuple[np.ndarray, np.ndarray] | None, row: int
               ) -> tuple[float, bool] | None:
    """Row ``row`` of ``IntentClassifier._hands``: its share and whether it holds the target."""
    return None if hands is None else (float(hands[0][row]), bool(hands[1][row]))


def _mean_dense(features: Any) -> np.ndarray:
    """The mean of a text's dense token vectors (zeros for a text without tokens)."""
    if features.dense is None or len(features.dense) == 0:
        width = 0 if features.dense is None else features.dense.shape[1]
        return np.zeros(width, dtype=np.float32)
    return features.dense.mean(axis=0)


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
