"""The model registry: every model the package can train, by name, with everything that is
particular to it. The CLI's choices, training, the model folder, the sweep and the report all
read this one table; adding a model is one new module and one ``register`` call.

An entry names its module and settings classes by import path ("package.module:Class"), so that
reading the registry (``mmintent --help``, the sweep's plan) imports no torch; the classes load
on first use. A model module subclasses ``mmintent.models.base.IntentModel``, which is how it
states its data-dependent settings and builds its own optimiser.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field, fields
from typing import Any

from mmintent.core.errors import ModelError
from mmintent.models.features import FeatureConfig


@dataclass(frozen=True)
class ModelSpec:
    """One registered model."""

    name: str  # what --model and config.json call it, e.g. "diet-m"
    label: str  # how tables and reports print it, e.g. "DIET-M"
    module_path: str  # "package.module:Class" of its nn.Module (an IntentModel)
    config_path: str  # "package.module:Class" of its settings dataclass
    uses_scene: bool  # whether the scene features reach the model
    defaults: dict[str, Any] = field(default_factory=dict)  # model settings that differ from
    # the settings class's defaults
    training: dict[str, Any] = field(default_factory=dict)  # training settings that differ
    # from TrainConfig's defaults
    features: dict[str, Any] = field(default_factory=dict)  # text feature settings that
    # differ from FeatureConfig's defaults
    fitted_by_counting: bool = False  # learns by counting in one pass (``fit(labels)``),
    # no gradient steps (the majority baseline)
    paper: bool = False  # one of the paper's five models (its Table 3 and the sweep)
    presets: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)  # named
    # settings (sections features / model / training) that replace the defaults; a preset a
    # model does not list is its defaults

    @property
    def module_class(self) -> type:
        return _resolve(self.module_path)

    @property
    def config_class(self) -> type:
        return _resolve(self.config_path)

    @property
    def text_only(self) -> bool:
        """A learned model that reads the text alone (the paper's MLP and DIET)."""
        return not self.uses_scene and not self.fitted_by_counting

    @property
    def fixed(self) -> dict[str, Any]:
        """Settings that make the model what its name says (they cannot be overridden)."""
        return {"scene": self.uses_scene} if "scene" in self.defaults else {}

    def build(self, model_config: dict[str, Any]) -> Any:
        """The untrained module with settings ``model_config`` (a dict of the settings
        class's fields)."""
        return self.module_class(self.config_class(**model_config))

    def check_settings(self) -> None:
        """ModelError if the entry names model or feature settings its classes do not have
        (its training settings are checked by ``mmintent.training.training.train_defaults``)."""
        for section, values, settings_class in (("defaults", self.defaults, self.config_class),
                                                ("features", self.features, FeatureConfig)):
            known = {f.name for f in fields(settings_class)}
            unknown = sorted(set(values) - known)
            if unknown:
                raise ModelError(f"model {self.name!r}: {section} names unknown setting(s) "
                                 f"{', '.join(unknown)} of {settings_class.__name__}")


MODELS: dict[str, ModelSpec] = {}
PAPER_PRESET = "paper"  # the paper's settings: what ``mmintent reproduce`` trains
NO_PUNCTUATION_PRESET = "no-punctuation"  # DIET-M's defaults, punctuation marks dropped
PRESET_NAMES: tuple[str, ...] = (PAPER_PRESET, NO_PUNCTUATION_PRESET)


def register(spec: ModelSpec) -> ModelSpec:
    """Add ``spec`` to the registry; ModelError if the name is taken."""
    if spec.name in MODELS:
        raise ModelError(f"a model named {spec.name!r} is already registered")
    MODELS[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    """Remove a registered model (for tests that register their own)."""
    MODELS.pop(name, None)


def get_model(name: str) -> ModelSpec:
    """The entry of ``name``; ModelError naming the registered models otherwise."""
    try:
        return MODELS[name]
    except KeyError:
        raise ModelError(f"unknown model {name!r}: expected one of "
                         f"{', '.join(MODELS)}") from None


def model_names() -> tuple[str, ...]:
    return tuple(MODELS)


def paper_models() -> tuple[str, ...]:
    """The paper's five models, in registration order."""
    return tuple(name for name, spec in MODELS.items() if spec.paper)


def _resolve(path: str) -> type:
    module, _, attribute = path.partition(":")
    try:
        return getattr(importlib.import_module(module), attribute)
    except (ImportError, AttributeError) as error:
        raise ModelError(f"cannot load {path!r}: {error}") from None


# The paper's models. The MLPs train with plain SGD; DIET and DIET-M with Adam, the batch size
# growing from 64 to 256 over the epochs and whole texts per batch. Rasa trains 300 epochs; on
# a 2-core CPU an epoch of whole-text batches takes ~45 s and validation accuracy levels off as
# the learning rate decays, after 13-16 epochs. DIET's transformer is 128 wide here, not Rasa's
# 256: a quarter of the work per token, so that DIET-M reaches its best validation accuracy
# within 15 minutes on 2 CPU cores. The DIET models read spaCy tok2vec vectors beside the
# sparse counts, as Rasa's DIET reads its pipeline's dense featurizer; the MLPs see the sparse
# counts only. Without the 'spacy' extra, train them with {"features": {"dense": false}}.
_MLP_TRAINING = {"epochs": 40, "patience": 6, "optimizer": "sgd", "learning_rate": 0.5,
                 "batch_strategy": "shuffled"}
_DIET_TRAINING = {"epochs": 16, "patience": 5, "batch_strategy": "texts", "learning_rate": 0.002,
                  "final_learning_rate": 0.0001}
register(ModelSpec("majority", "Majority", "mmintent.models.majority:Majority",
                   "mmintent.models.majority:MajorityConfig", uses_scene=False,
                   training={"epochs": 0, "patience": 0}, fitted_by_counting=True, paper=True))
register(ModelSpec("mlp", "MLP", "mmintent.models.mlp:MLP", "mmintent.models.mlp:MLPConfig",
                   uses_scene=False, defaults={"scene": False}, training=_MLP_TRAINING,
                   paper=True))
register(ModelSpec("mlp-m", "MLP-M", "mmintent.models.mlp:MLP", "mmintent.models.mlp:MLPConfig",
                   uses_scene=True, defaults={"scene": True}, training=_MLP_TRAINING,
                   paper=True))
register(ModelSpec("diet", "DIET", "mmintent.models.diet:DIET",
                   "mmintent.models.diet_config:DIETConfig", uses_scene=False,
                   defaults={"scene": False, "embedding_dimension": 20, "transformer_size": 128},
                   training=_DIET_TRAINING, features={"dense": True}, paper=True))
# DIET-M's defaults are made for speech as well as typed text (docs/robustness.md): half of
# the unique train texts are replaced by spoken variants of them (short spoken forms,
# re-wordings, the recogniser form) with recogniser errors on 10 % of their words, and the
# punctuation marks of typed text stay tokens. Its "paper" preset is the paper's settings (no
# augmentation), which ``mmintent reproduce`` trains; "no-punctuation" drops the punctuation
# marks as well, so typed and recognised text are the same tokens (on a quarter of the data it
# scores 1.4 points lower on typed and 1.0 on recogniser text than the defaults).
_SPOKEN_AUGMENTATION = {"augment_text_share": 0.5, "augment_short": 0.5,
                        "augment_paraphrase": 0.5, "augment_word_errors": 0.1,
                        "augment_unnamed_receptacle": 0.5}
_NO_AUGMENTATION = dict.fromkeys(_SPOKEN_AUGMENTATION, 0.0)  # the paper's: every one off
#
# Its defaults also train DIET's entity half jointly (docs/grounding.md): BILOU tags of the
# target, the receptacle and the origin over the tokens, by an encoder layer of the head's own
# and a CRF, its loss weighted 0.05 (on a quarter of the data, weight 1 costs 4.4 points of
# intent accuracy, 0.2 costs 1.3, 0.05 0.1); and half of the rows whose
# words name no receptacle see it placed as the grounding places an unnamed one. The paper's
# preset is the intent-only model the paper describes, on the rows as they are.
#
# And its defaults choose the intent among those the scene allows (``feasible_intents``,
# mmintent.models.feasible): no RotateAgent towards an object already in the field of action.
# On valid (3 seeds) it takes the typed accuracy from 0.9842 to 0.9900; the paper's preset
# scores all 16 intents, as the paper's models do.
_ENTITY_ROLES = ["target", "receptacle", "origin"]  # mmintent.data.mentions.ROLES
register(ModelSpec("diet-m", "DIET-M", "mmintent.models.diet:DIET",
                   "mmintent.models.diet_config:DIETConfig", uses_scene=True,
                   defaults={"scene": True, "embedding_dimension": 40, "transformer_size": 128,
                             "entity_roles": _ENTITY_ROLES, "entity_layers": 1,
                             "entity_loss_weight": 0.05, "feasible_intents": True},
                   training={**_DIET_TRAINING, **_SPOKEN_AUGMENTATION}, features={"dense": True},
                   paper=True,
                   presets={PAPER_PRESET: {"model": {"entity_roles": [], "entity_layers": 0,
                                                     "entity_loss_weight": 1.0,
                                                     "feasible_intents": False},
                                           "training": _NO_AUGMENTATION},
                            NO_PUNCTUATION_PRESET: {"features": {"punctuation": False}}}))
