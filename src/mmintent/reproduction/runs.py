"""The runs of a reproduction sweep: its settings, one run's specification, and the plan of
every run. ``reproduce``, ``parallel`` and ``report`` all read these."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from mmintent.core.errors import MmintentError
from mmintent.models.registry import PAPER_PRESET, get_model, paper_models  # noqa: F401
# (PAPER_PRESET: every run trains with the paper's settings)

MODELS: tuple[str, ...] = paper_models()  # majority, mlp, mlp-m, diet, diet-m
AUGMENT_PCTS: tuple[float, ...] = (100.0, 50.0, 10.0, 0.0)  # built in this order
ABLATED_MODEL = "diet-m"  # the model of Table 4
FULL_AUGMENT = 100.0  # the ratio every Table 3 model trains on
SPLITS = ("train", "valid", "test")


@dataclass(frozen=True)
class ReproduceSettings:
    """What the sweep does; ``quick_settings`` gives the small version."""

    seeds: int = 3  # seeds per setting: 0 .. seeds-1 (training seed; the data seed is fixed)
    quick: bool = False  # a small, labelled-quick version of the report
    data_seed: int = 0  # seed of ``prepare`` (scene split, conditions, augmentation choice)
    epochs: int | None = None  # maximum epochs of every learned model; None: the model's default
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)  # model -> train overrides
    train_fraction: float = 1.0  # share of train annotations kept (seeded, same for all ratios)
    eval_fraction: float = 1.0  # share of valid/test annotations kept (seeded)
    models: tuple[str, ...] = MODELS  # the models of Table 3 (registry names); the paper's
    augment_pcts: tuple[float, ...] = AUGMENT_PCTS  # ratios DIET-M trains at (Table 4)
    joint: bool = False  # also DIET-M with its defaults (the entity head trained jointly),
    # per seed at 100 %, beside the tables: how it compares with the intent-only model


def quick_settings(seeds: int = 1) -> ReproduceSettings:
    """The ``--quick`` sweep: one seed unless asked, a quarter of the train annotations, a
    tenth of valid and test, at most 12 epochs; it finishes in minutes on 2 cores."""
    return ReproduceSettings(seeds=seeds, quick=True, epochs=12, train_fraction=0.25,
                             eval_fraction=0.1)


@dataclass(frozen=True)
class RunSpec:
    """One training run of the sweep."""

    model: str  # a registered model, e.g. "diet-m"
    augment_pct: float  # share of train annotations with multi-intent commands
    seed: int  # training seed
    epochs: int | None = None  # maximum epochs; None: the model's default
    overrides: dict[str, Any] = field(default_factory=dict)  # settings passed to train()
    preset: str | None = PAPER_PRESET  # the settings preset; None: the model's defaults

    @property
    def paper(self) -> bool:
        """A run of the paper's tables (its settings), not one beside them."""
        return self.preset == PAPER_PRESET

    @property
    def run_id(self) -> str:
        suffix = "" if self.paper else f"-{self.preset or 'defaults'}"
        return f"{self.model}{suffix}-aug{self.augment_pct:g}-seed{self.seed}"

    def to_json(self) -> dict[str, Any]:
        spec = {**asdict(self), "run_id": self.run_id}
        if self.paper:  # as the records of runs made before presets were recorded
            del spec["preset"]
        return spec


def plan_runs(settings: ReproduceSettings) -> list[RunSpec]:
    """Every run of the sweep: the five models at 100 % augmentation and DIET-M at the other
    ratios, for seeds 0 .. settings.seeds-1, seed-major so that early stops still cover all
    models."""
    if settings.seeds < 1:
        raise MmintentError(f"--seeds must be at least 1, got {settings.seeds}")
    for model in settings.models:
        get_model(model)  # ModelError naming the registered models
    specs = []
    for seed in range(settings.seeds):
        settings_of = [(model, FULL_AUGMENT) for model in settings.models]
        settings_of += [(ABLATED_MODEL, pct) for pct in settings.augment_pcts
                        if pct != FULL_AUGMENT]
        for model, pct in settings_of:
            epochs = None if get_model(model).fitted_by_counting else settings.epochs
            specs.append(RunSpec(model, pct, seed, epochs, dict(settings.overrides.get(model, {}))))
        if settings.joint:
            specs.append(RunSpec(ABLATED_MODEL, FULL_AUGMENT, seed, settings.epochs,
                                 dict(settings.overrides.get(ABLATED_MODEL, {})), preset=None))
    return specs
