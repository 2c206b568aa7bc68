"""The scene features: one table names each feature, its unit, its valid range and how it is
computed from a scene. Everything else derives from it: the dimension (``SCENE_DIM``), the
names and their order (``FEATURE_NAMES``), the named vector (``SceneFeatureValues``), and the
one validation of feature values where they enter (an HTTP request, ``--features``, a Parquet
file, a call of the classifier).

Positions are in ALFRED's horizontal plane (see ``mmintent.core.geometry``, which computes the
values: ``geometry.scene_features``). The "next object" is the object the agent acts on next:
the receptacle when it holds the target, else the target.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from mmintent.core.errors import DataError
from mmintent.core.inputs import MAX_DISTANCE_M  # no two in-range positions are farther apart


@dataclass(frozen=True)
class SceneFeature:
    """One scene feature."""

    name: str  # the feature's name, used in files, messages and code
    unit: str  # "m" (metres) or "deg" (degrees)
    minimum: float  # smallest valid value
    maximum: float | None  # largest valid value; None: no upper bound
    computed: str  # how the value comes from a scene

    def problem(self, value: float) -> str | None:
        """What is wrong with ``value`` for this feature (a finite number is assumed), or
        None."""
        if self.unit == "m" and value < self.minimum:
            bound = "negative" if self.minimum == 0 else f"below {self.minimum:g} {self.unit}"
            return f"{self.name} is a distance and cannot be {bound}, got {value}"
        if self.maximum is not None and not self.minimum <= value <= self.maximum:
            return (f"{self.name} must be in [{self.minimum:g}, {self.maximum:g}] {self.unit}, "
                    f"got {value}")
        return None


SCENE_FEATURES: tuple[SceneFeature, ...] = (
    SceneFeature("agent_target_m", "m", 0.0, MAX_DISTANCE_M,
                 "distance from the agent to the target; 0 when the agent holds the target"),
    SceneFeature("agent_receptacle_m", "m", 0.0, MAX_DISTANCE_M,
                 "distance from the agent to the receptacle"),
    SceneFeature("target_receptacle_m", "m", 0.0, MAX_DISTANCE_M,
                 "distance from the target to the receptacle (a held target is at the agent)"),
    SceneFeature("bearing_deg", "deg", 0.0, 180.0,
                 "angle between the agent's heading and the direction to the next object "
                 "(0 if the next object is at the agent's position)"),
)
FEATURE_NAMES: tuple[str, ...] = tuple(feature.name for feature in SCENE_FEATURES)
SCENE_DIM = len(SCENE_FEATURES)
_BY_NAME = {feature.name: feature for feature in SCENE_FEATURES}

# The feature values of one scene, by name and in the table's order (a tuple of floats).
SceneFeatureValues = NamedTuple(  # type: ignore[misc]
    "SceneFeatureValues", [(feature.name, float) for feature in SCENE_FEATURES])


def feature(name: str) -> SceneFeature:
    """The feature called ``name``; KeyError naming the known ones otherwise."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no scene feature {name!r}: expected one of "
                       f"{', '.join(FEATURE_NAMES)}") from None


def feature_index(name: str) -> int:
    """The column of feature ``name`` in a feature vector."""
    return FEATURE_NAMES.index(feature(name).name)


def features_text() -> str:
    """``[agent_target_m, agent_receptacle_m, ...]`` for messages and descriptions."""
    return f"[{', '.join(FEATURE_NAMES)}]"


def range_problem(values: Sequence[float]) -> str | None:
    """The first out-of-range value of ``SCENE_DIM`` finite numbers, as a message, or None."""
    for spec, value in zip(SCENE_FEATURES, values):
        problem = spec.problem(value)
        if problem is not None:
            return problem
    return None


def check_feature_values(values: Any, source: str = "features") -> SceneFeatureValues:
    """Validate the features of one scene: ``SCENE_DIM`` finite numbers (not booleans or
    strings), each in its range. DataError names ``source``, the feature and the value."""
    if isinstance(values, str | bytes) or not isinstance(values, Sequence | np.ndarray):
        raise DataError(f"{source}: expected a list of {SCENE_DIM} numbers "
                        f"{features_text()}, got {values!r}")
    if len(values) != SCENE_DIM:
        raise DataError(f"{source}: expected exactly {SCENE_DIM} numbers {features_text()}, "
                        f"got {len(values)}")
    numbers = []
    for spec, value in zip(SCENE_FEATURES, values):
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
            raise DataError(f"{source}: {spec.name} must be a number, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise DataError(f"{source}: {spec.name} must be a finite number, got {value!r}")
        numbers.append(number)
    problem = range_problem(numbers)
    if problem is not None:
        raise DataError(f"{source}: {problem}")
    return SceneFeatureValues(*numbers)


def check_feature_matrix(features: Any, source: str = "scene features",
                         row_name: Any = None) -> np.ndarray:
    """Validate the features of N scenes: an (N, ``SCENE_DIM``) array of finite numbers, each
    in its range; returns it as float64. DataError names ``source``, the row (``row_name(i)``
    gives its name, default ``row i``) and the feature."""
    name_of = row_name or (lambda i: f"row {i}")
    try:
        array = np.asarray(features, dtype=np.float64)
    except (TypeError, ValueError):
        array = None
    if array is None or array.ndim != 2 or array.shape[1] != SCENE_DIM:
        shape = "not numbers" if array is None else f"shape {array.shape}"
        raise DataError(f"{source}: expected (N, {SCENE_DIM}) numbers {features_text()}, "
                        f"got {shape}")
    finite = np.isfinite(array)
    if not finite.all():
        row, column = np.argwhere(~finite)[0]
        raise DataError(f"{source}, {name_of(int(row))}: {FEATURE_NAMES[column]} must be a "
                        f"finite number, got {array[row, column]}")
    for column, spec in enumerate(SCENE_FEATURES):
        bad = array[:, column] < spec.minimum
        if spec.maximum is not None:
            bad |= array[:, column] > spec.maximum
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise DataError(f"{source}, {name_of(row)}: {spec.problem(array[row, column])}")
    return array
