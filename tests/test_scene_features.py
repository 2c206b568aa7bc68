import numpy as np
import pytest

from mmintent.core import geometry
from mmintent.core.errors import DataError
from mmintent.core.scene_features import (
    FEATURE_NAMES,
    SCENE_DIM,
    SCENE_FEATURES,
    SceneFeatureValues,
    check_feature_matrix,
    check_feature_values,
    feature,
    feature_index,
)


def test_names_dimension_and_vector_come_from_the_table():
    assert FEATURE_NAMES == tuple(f.name for f in SCENE_FEATURES)
    assert SCENE_DIM == len(SCENE_FEATURES) == len(SceneFeatureValues._fields)
    assert SceneFeatureValues._fields == FEATURE_NAMES
    for position, name in enumerate(FEATURE_NAMES):
        assert feature_index(name) == position
        assert feature(name).unit in ("m", "deg")
        assert feature(name).computed
    with pytest.raises(KeyError, match="no scene feature 'height_m'"):
        feature("height_m")


def test_geometry_returns_the_features_by_name():
    values = geometry.scene_features((0.0, 0.0), 0.0, (0.0, 1.0), (3.0, 4.0), holding=False)
    assert isinstance(values, SceneFeatureValues)
    assert values.agent_target_m == 1.0 and values.agent_receptacle_m == 5.0
    assert values.bearing_deg == 0.0
    held = geometry.scene_features((0.0, 0.0), 90.0, (0.0, 1.0), (3.0, 0.0), holding=True)
    assert held.agent_target_m == 0.0 and held.target_receptacle_m == 3.0
    assert held.bearing_deg == pytest.approx(0.0)


@pytest.mark.parametrize(("values", "words"), [
    ([1, 2, 3], "expected exactly 4 numbers"),
    ("1,2,3,4", "expected a list of 4 numbers"),
    ([1, 2, None, 4], "target_receptacle_m must be a number, got None"),
    ([False, 2, 3, 4], "agent_target_m must be a number, got False"),
    ([1, float("nan"), 3, 4], "agent_receptacle_m must be a finite number"),
    ([1, 2, -0.5, 4], "target_receptacle_m is a distance and cannot be negative"),
    ([1, 2, 3, 180.5], r"bearing_deg must be in [0, 180] deg, got 180.5"),
])
def test_one_vector_is_checked_against_the_table(values, words):
    with pytest.raises(DataError) as caught:
        check_feature_values(values, source="request.features")
    assert str(caught.value).startswith("request.features: ")
    assert words in str(caught.value)


def test_valid_vectors_pass_unchanged():
    values = check_feature_values([0, 2.5, np.float32(1.0), 180])
    assert values == (0.0, 2.5, 1.0, 180.0) and isinstance(values, SceneFeatureValues)


def test_a_matrix_is_checked_naming_row_and_feature():
    good = np.array([[0.1, 0.2, 0.3, 10.0], [1.0, 2.0, 3.0, 170.0]])
    assert check_feature_matrix(good).dtype == np.float64
    bad = good.copy()
    bad[1, 3] = 200.0
    with pytest.raises(DataError, match=r"data.parquet, row 1: bearing_deg must be in"):
        check_feature_matrix(bad, "data.parquet")
    bad[1, 3] = np.inf
    with pytest.raises(DataError, match=r"row 7 \(id 'x'\): bearing_deg must be a finite"):
        check_feature_matrix(bad, "f", row_name=lambda i: "row 7 (id 'x')")
    with pytest.raises(DataError, match=r"expected \(N, 4\) numbers"):
        check_feature_matrix(np.zeros((2, 3)))
