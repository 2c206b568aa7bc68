import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmintent.core.errors import DataError
from mmintent.data.splits import SPLIT_NAMES, assign_scenes, choose_augmented

# Scene sizes like ALFRED's: 106 scenes of 6 to 114 annotations, 28 instances each.
RNG = np.random.default_rng(7)
SIZES = {f"FloorPlan{i}": 28 * int(n) for i, n in enumerate(RNG.integers(6, 115, size=106))}


def _totals(assignment, sizes):
    totals = dict.fromkeys(SPLIT_NAMES, 0)
    for scene, split in assignment.items():
        totals[split] += sizes[scene]
    return totals


def test_every_scene_in_exactly_one_split_close_to_70_15_15():
    assignment = assign_scenes(SIZES, seed=0)
    assert set(assignment) == set(SIZES)
    assert set(assignment.values()) == set(SPLIT_NAMES)
    totals = _totals(assignment, SIZES)
    total = sum(SIZES.values())
    for split, fraction in zip(SPLIT_NAMES, (0.70, 0.15, 0.15), strict=True):
        assert abs(totals[split] - fraction * total) <= 28  # within one annotation's instances


def test_same_seed_same_split_other_seed_other_split():
    assert assign_scenes(SIZES, seed=3) == assign_scenes(SIZES, seed=3)
    assert assign_scenes(SIZES, seed=3) != assign_scenes(SIZES, seed=4)


def test_split_does_not_depend_on_the_order_of_scenes():
    reversed_sizes = dict(reversed(list(SIZES.items())))
    assert assign_scenes(reversed_sizes, seed=1) == assign_scenes(SIZES, seed=1)


@settings(max_examples=30, deadline=None)
@given(sizes=st.lists(st.integers(1, 60), min_size=3, max_size=25), seed=st.integers(0, 1000))
def test_any_sizes_give_three_nonempty_disjoint_splits(sizes, seed):
    scenes = {f"S{i}": size for i, size in enumerate(sizes)}
    assignment = assign_scenes(scenes, seed)
    assert set(assignment) == set(scenes)
    assert set(assignment.values()) == set(SPLIT_NAMES)


def test_too_few_scenes():
    with pytest.raises(DataError, match="at least 3 scenes, found 2"):
        assign_scenes({"A": 10, "B": 5}, seed=0)


def test_choose_augmented_counts_nesting_and_order():
    keys = [(f"trial_{i}", j) for i in range(40) for j in range(3)]
    assert choose_augmented(keys, 0, 0) == set()
    assert choose_augmented(keys, 100, 0) == set(keys)
    ten, fifty = choose_augmented(keys, 10, 0), choose_augmented(keys, 50, 0)
    assert len(ten) == 12 and len(fifty) == 60
    assert ten <= fifty
    assert choose_augmented(list(reversed(keys)), 50, 0) == fifty
    assert choose_augmented(keys, 50, 1) != fifty
    assert len(choose_augmented(keys[:5], 50, 0)) == 3  # 2.5 rounds half up
