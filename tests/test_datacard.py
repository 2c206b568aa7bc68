import json
from dataclasses import asdict

import pytest

from mmintent.core.intents import INTENTS
from mmintent.data.conditions import PlacementSettings
from mmintent.data.datacard import PAPER_SHARES_PCT, PAPER_TOTALS, DataCard, SplitStats, build_notes


def _stats(name, counts):
    return SplitStats(name=name, instances=sum(counts), annotations=1, trajectories=1,
                      multi_intent=0, scenes=["FloorPlan1"],
                      intent_counts=dict(zip(INTENTS, counts, strict=True)))


def _card(splits):
    return DataCard(
        alfred_dir="/alfred", out_dir="/out", seed=3, augment_pct=50.0, single_split=None,
        settings=asdict(PlacementSettings()), splits=splits, files={"train.parquet": "ab"},
        trajectories_found=5, trajectories_used=4, annotations_used=7, built_instances=28,
        written_instances=sum(s.instances for s in splits), start_pose_instances=2,
        build_seconds=1.5, skipped_trajectories={"other task type": 1},
        other_task_types={"look_at_obj_in_light": 1}, notes=build_notes(PlacementSettings()))


UNITS = [4, 1, 1, 2, 1, 2, 1, 1, 1, 2, 2, 2, 1, 1, 4, 2]  # the 28 instances of one annotation


def test_paper_tables():
    assert set(PAPER_SHARES_PCT) == set(PAPER_TOTALS) == {"train", "valid", "test"}
    for column in PAPER_SHARES_PCT.values():
        assert len(column) == 16
        assert sum(column) == pytest.approx(100.0, abs=0.5)
    assert PAPER_TOTALS == {"train": 104_669, "valid": 24_612, "test": 25_109}


def test_shares_and_deviation():
    stats = _stats("train", UNITS)
    assert stats.shares_pct()["GoToLocation"] == pytest.approx(100 * 4 / 28)
    assert stats.max_deviation_pp() == pytest.approx(
        max(abs(100 * u / 28 - p) for u, p in zip(UNITS, PAPER_SHARES_PCT["train"], strict=True)))
    skewed = _stats("valid", [u * (10 if i == 0 else 1) for i, u in enumerate(UNITS)])
    assert skewed.max_deviation_pp() > 10
    # A split of another name is compared with the paper's test split.
    unseen = _stats("unseen", UNITS)
    assert unseen.paper_shares_pct()["PickUpObject"] == PAPER_SHARES_PCT["test"][1]


def test_card_json_markdown_and_summary(tmp_path):
    card = _card([_stats("train", UNITS), _stats("valid", UNITS)])
    card.write(tmp_path)
    data = json.loads((tmp_path / "datacard.json").read_text())
    assert "out_dir" not in data
    assert data["splits"][0]["intents"]["GoToLocation"] == {
        "count": 4, "share_pct": round(100 * 4 / 28, 4), "paper_share_pct": 14.3,
        "deviation_pp": round(100 * 4 / 28 - 14.3, 4)}
    assert data["splits"][1]["share_of_instances_pct"] == 50.0
    assert data["splits"][0]["paper_commands"] == 104_669
    markdown = (tmp_path / "datacard.md").read_text()
    assert "| GoToLocation | 4 | 14.29 | 14.3 |" in markdown
    assert "look_at_obj_in_light" in markdown and "## Notes" in markdown
    summary = card.summary()
    assert "seed 3, augment 50 %" in summary and "skipped 1 trajectories" in summary
